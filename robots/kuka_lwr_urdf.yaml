# KUKA LWR with elastic joints from a URDF: the same robot as robots/kuka_lwr.yaml
# (Table I of Buondonno & De Luca, IROS 2015), its kinematics and augmented links in
# robots/kuka_lwr.urdf (converted exactly from the DH rows; see that file's header) and
# its drives here.  Gives the same results as kuka_lwr.yaml (to rounding error).
name: kuka-lwr
urdf: kuka_lwr.urdf           # relative to this file
base_link: lwr_base           # DH frame 0
tip_link: lwr_link7           # DH frame 7
gravity: [0, 0, -9.81]
drives:                       # B_i reflected through the gears (kg m^2), K_i (Nm/rad)
  default: {stiffness: 1000}
  j1: {inertia: 3.20}
  j2: {inertia: 3.05}
  j3: {inertia: 1.98}
  j4: {inertia: 2.06}
  j5: {inertia: 0.801}
  j6: {inertia: 0.48}
  j7: {inertia: 0.381}
