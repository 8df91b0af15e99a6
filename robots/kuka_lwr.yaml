# KUKA LWR with elastic joints: Table I of Buondonno & De Luca (IROS 2015).
# Standard DH frames; the table's cm and g m^2 are converted to m and kg m^2.
# The table's six inertia rows are read as ixx, ixy, ixz, iyy, iyz, izz (see the
# README: read with their printed labels the tensors are not positive definite).
# Link masses, CoMs and inertias are those of the augmented links (link + the motor
# it carries); drive inertias B are reflected through the gears.
# Limits: the seed gives none.  These are the KUKA LWR 4+'s commonly published
# specification figures (KUKA's LWR 4+ data sheet; also Bischoff et al., "The KUKA-DLR
# Lightweight Robot arm", ISR 2010): axis ranges A1..A7 +-170, 120, 170, 120, 170, 120,
# 170 deg, joint speeds 110, 110, 128, 128, 204, 184, 184 deg/s, joint torques 176, 176,
# 100, 100, 100, 38, 38 N m (taken here as the drives' torque limits).  Spec numbers
# are in rad and rad/s, hence d*pi/180.
name: kuka-lwr
gravity: [0, 0, -9.81]
joints:
  - name: j1
    type: revolute
    dh: {alpha: pi/2, a: 0.0, d: 0.0, theta: 0.0}
    link:
      mass: 2.7
      com: [0.00134, 0.087777, 0.02622]
      inertia: [0.016341, 3.0e-6, 1.0e-6, 0.005026, 0.003533, 0.016173]
    limits: {position: [-170*pi/180, 170*pi/180], velocity: 110*pi/180}
    drive: {inertia: 3.20, stiffness: 1000, limits: {torque: 176}}
  - name: j2
    type: revolute
    dh: {alpha: -pi/2, a: 0.0, d: 0.0, theta: 0.0}
    link:
      mass: 2.7
      com: [0.00134, 0.02622, 0.087777]
      inertia: [0.016341, 1.0e-6, 3.0e-6, 0.016173, 0.003533, 0.005026]
    limits: {position: [-120*pi/180, 120*pi/180], velocity: 110*pi/180}
    drive: {inertia: 3.05, stiffness: 1000, limits: {torque: 176}}
  - name: j3
    type: revolute
    dh: {alpha: -pi/2, a: 0.0, d: 0.40, theta: 0.0}
    link:
      mass: 2.7
      com: [0.00134, 0.087777, 0.02622]
      inertia: [0.016341, 3.0e-6, 1.0e-6, 0.005026, 0.003533, 0.016173]
    limits: {position: [-170*pi/180, 170*pi/180], velocity: 128*pi/180}
    drive: {inertia: 1.98, stiffness: 1000, limits: {torque: 100}}
  - name: j4
    type: revolute
    dh: {alpha: pi/2, a: 0.0, d: 0.0, theta: 0.0}
    link:
      mass: 2.7
      com: [0.00134, 0.02622, 0.087777]
      inertia: [0.016341, 1.0e-6, 3.0e-6, 0.016173, 0.003533, 0.005026]
    limits: {position: [-120*pi/180, 120*pi/180], velocity: 128*pi/180}
    drive: {inertia: 2.06, stiffness: 1000, limits: {torque: 100}}
  - name: j5
    type: revolute
    dh: {alpha: pi/2, a: 0.0, d: 0.39, theta: 0.0}
    link:
      mass: 1.7
      com: [0.000993, 0.11165, 0.026958]
      inertia: [0.009818, 1.0e-6, 1.0e-6, 0.003708, 0.003094, 0.009092]
    limits: {position: [-170*pi/180, 170*pi/180], velocity: 204*pi/180}
    drive: {inertia: 0.801, stiffness: 1000, limits: {torque: 100}}
  - name: j6
    type: revolute
    dh: {alpha: -pi/2, a: 0.0, d: 0.0, theta: 0.0}
    link:
      mass: 1.6
      com: [0.000259, 0.005956, 0.005328]
      inertia: [0.003012, 0.0, 0.0, 0.003023, 1.9e-5, 0.003414]
    limits: {position: [-120*pi/180, 120*pi/180], velocity: 184*pi/180}
    drive: {inertia: 0.48, stiffness: 1000, limits: {torque: 38}}
  - name: j7
    type: revolute
    dh: {alpha: 0, a: 0.0, d: 0.0, theta: 0.0}
    link:
      mass: 0.3
      com: [0.0, 0.0, 0.063]
      inertia: [0.000102, 0.0, 0.0, 0.000102, 0.0, 0.000158]
    limits: {position: [-170*pi/180, 170*pi/180], velocity: 184*pi/180}
    drive: {inertia: 0.381, stiffness: 1000, limits: {torque: 38}}
