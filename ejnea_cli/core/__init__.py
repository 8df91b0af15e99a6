"""The core layer: the robot model, trajectories, the compiled kernels and their array
API (EJNEA, CRBA, LDL^T, the controller and the plant).  Arrays in, arrays out: no
files, no YAML, nothing from `io` or `app`."""
