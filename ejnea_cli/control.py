"""`ejnea_cli.control`, as the README names it: the controller's public API, which lives
in `ejnea_cli.core.control`."""
from .core.control import (FeedbackLinearization, Gains, TrackResult, crba, hurwitz,  # noqa: F401
                           initial_state, integration_step, ldl, ldl_solve, link_acc_jerk,
                           plant_derivative, run)

__all__ = ["FeedbackLinearization", "Gains", "TrackResult", "crba", "hurwitz", "initial_state",
           "integration_step", "ldl", "ldl_solve", "link_acc_jerk", "plant_derivative", "run"]
