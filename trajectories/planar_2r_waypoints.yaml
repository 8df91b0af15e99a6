# A waypoint trajectory for robots/planar_2r.yaml: consecutive waypoints are joined by
# degree-7 polynomials matching position, velocity, acceleration and jerk (missing: 0).
name: planar-2r-waypoints
unit: deg
sample_time: 0.005
waypoints:
  - {time: 0.0, position: [-90, 0]}
  - {time: 1.0, position: [0, 60], velocity: [120, 30]}
  - {time: 2.5, position: [45, 90], velocity: [0, -20], acceleration: [-50, 0]}
  - {time: 3.5, position: [0, 0]}
