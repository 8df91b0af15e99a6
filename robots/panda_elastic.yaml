# Franka Emika Panda arm (7 joints) with elastic joints, from a URDF.
#
# Kinematics and link inertias: robots/panda.urdf, an unchanged copy of the panda URDF of
# the example-robot-data package (from Franka's franka_ros; Apache-2.0, see its header).
# The chain is panda_link0 -> panda_hand: panda_joint1..7 move; the fixed panda_link8,
# panda_hand and panda_hand_tcp are merged into the body of panda_joint7. The two finger
# joints (prismatic, hanging off panda_hand beyond the last arm joint) are left out
# together with the fingers' masses (2 x 0.015 kg): the model is the arm with the hand,
# as if the finger joints were stripped from the URDF.
#
# Elastic parameters are ILLUSTRATIVE, not Franka's data (Franka publishes neither its
# joint stiffnesses nor its reflected motor inertias). They are of the usual order for
# harmonic-drive joints with a joint torque sensor: stiffness a few thousand Nm/rad
# (the seed's LWR uses 1000 Nm/rad), reflected rotor inertia B = gear ratio^2 x rotor
# inertia, about 0.1-0.5 kg m^2 for gear ratios near 100; the large drives of joints
# 1-4 (87 Nm peak) stiffer and heavier than the small ones of joints 5-7 (12 Nm).
name: panda-elastic
urdf: panda.urdf              # relative to this file
base_link: panda_link0
tip_link: panda_hand
gravity: [0, 0, -9.81]        # in the frame of base_link
drives:                       # by URDF joint name; `default` for the rest
  default: {inertia: 0.3, stiffness: 5000}     # joints 1-4
  panda_joint1: {inertia: 0.4}                 # stiffness from `default`
  panda_joint5: {inertia: 0.1, stiffness: 2000}
  panda_joint6: {inertia: 0.1, stiffness: 2000}
  panda_joint7: {inertia: 0.1, stiffness: 2000}
