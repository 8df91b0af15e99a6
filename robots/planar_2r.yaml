# A planar two-link arm with elastic joints, for teaching and quick checks.
# Both joints turn about z; gravity acts in the plane of motion (-y).
# Links are slender rods of length a with the CoM at mid-length (in DH frame i,
# which sits at the distal end of link i, so the CoM is at x = -a/2).
name: planar-2r
gravity: [0, -9.81, 0]
joints:
  - name: shoulder
    type: revolute
    dh: {alpha: 0, a: 0.5, d: 0.0, theta: 0.0}
    link:
      mass: 2.0
      com: [-0.25, 0.0, 0.0]
      inertia: [0.0004, 0.0, 0.0, 0.0419, 0.0, 0.0419]   # rod: m a^2 / 12 about y and z
    drive: {inertia: 0.5, stiffness: 400}
  - name: elbow
    type: revolute
    dh: {alpha: 0, a: 0.4, d: 0.0, theta: 0.0}
    link:
      mass: 1.2
      com: [-0.2, 0.0, 0.0]
      inertia: [0.0002, 0.0, 0.0, 0.016, 0.0, 0.016]
    drive: {inertia: 0.2, stiffness: 250}
