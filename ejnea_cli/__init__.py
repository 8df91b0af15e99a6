"""ejnea: exact feedforward and feedback linearization for robots with elastic joints.

Python API (the same names as the command line):

    robot = load_robot("robots/kuka_lwr.yaml")
    traj = load_trajectory("trajectories/lwr_rest_to_rest.yaml")
    result = feedforward(robot, traj)          # result.t, result.tau, result.phi, ... (T, N)
    tau_d = ejnea(robot, q, dq, ddq, d3q, d4q)  # (N,) or (T, N)
"""
__version__ = "0.1.0"

_LAZY = {
    "load_robot": "specs", "load_trajectory": "specs", "SpecError": "specs",
    "Robot": "model", "from_dh": "model", "Trajectory": "trajectory",
    "ejnea": "engine", "ejnea2": "engine", "ejnea3": "engine", "elastic_torques": "engine",
    "rigid_torque": "engine", "tau_e_derivatives": "engine", "motor_layer": "engine",
    "feedforward": "nominal", "feedforward_chunks": "nominal",
    "FeedforwardResult": "nominal", "QUANTITIES": "nominal",
}
__all__ = sorted(_LAZY)


def __getattr__(name):
    # Lazy imports keep `ejnea --help` fast: numba and numpy load only when used.
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value       # once: later lookups are plain attribute reads
        return value
    raise AttributeError(f"module 'ejnea_cli' has no attribute {name!r}")
