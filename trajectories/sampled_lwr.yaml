# The motion of lwr_rest_to_rest.yaml as a planner hands it over: 401 samples at 100 Hz
# in sampled_lwr.csv (columns t, j1..j7, deg). The degree-7 spline through every sample,
# at rest at both ends, gives back the polynomial's tau_d (see the README).
name: sampled-lwr
unit: deg
samples: sampled_lwr.csv
fit: {tolerance: 0.0, boundary: rest}
