"""Nominal feedforward along a desired link trajectory: tau_d, theta_m,d, phi_d, ...

`feedforward(robot, trajectory)` returns every quantity as (T, N) arrays;
`feedforward_chunks` yields the same in pieces of bounded size, for long runs.
"""
from __future__ import annotations

import queue
import threading
from dataclasses import dataclass

import numpy as np

from .engine import PARALLEL_FROM, cores, motor_side, set_cores, tau_e_derivatives, use_threads
from .model import Robot
from .trajectory import Trajectory

# Output quantities, in output order: (name, description, revolute unit, prismatic unit)
QUANTITIES = (
    ("q", "desired link position", "rad", "m"),
    ("dq", "desired link velocity", "rad/s", "m/s"),
    ("ddq", "desired link acceleration", "rad/s^2", "m/s^2"),
    ("d3q", "desired link jerk", "rad/s^3", "m/s^3"),
    ("d4q", "desired link snap", "rad/s^4", "m/s^4"),
    ("tau", "nominal motor torque tau_d (seed 43)", "N m", "N"),
    ("theta_m", "motor position", "rad", "m"),
    ("dtheta_m", "motor velocity", "rad/s", "m/s"),
    ("ddtheta_m", "motor acceleration (seed 42)", "rad/s^2", "m/s^2"),
    ("phi", "joint deflection theta_m - q", "rad", "m"),
    ("tau_e", "elastic torque K (theta_m - q) (seed 39)", "N m", "N"),
    ("dtau_e", "first derivative of tau_e (seed 40)", "N m/s", "N/s"),
    ("ddtau_e", "second derivative of tau_e (seed 41)", "N m/s^2", "N/s^2"),
    ("tau_rigid", "rigid-robot torque (M + B) q'' + n (seed 2)", "N m", "N"),
    ("tau_diff", "tau - tau_rigid", "N m", "N"),
)
NAMES = tuple(q[0] for q in QUANTITIES)
CHUNK = 10_000


@dataclass(frozen=True, eq=False)
class FeedforwardResult:
    """t (T,) and every quantity of QUANTITIES as a (T, N) array."""
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    d3q: np.ndarray
    d4q: np.ndarray
    tau: np.ndarray
    theta_m: np.ndarray
    dtheta_m: np.ndarray
    ddtheta_m: np.ndarray
    phi: np.ndarray
    tau_e: np.ndarray
    dtau_e: np.ndarray
    ddtau_e: np.ndarray
    tau_rigid: np.ndarray
    tau_diff: np.ndarray

    def table(self) -> np.ndarray:
        """(T, 1 + 15 N): t, then each quantity's N columns, in output order."""
        return np.column_stack([self.t] + [getattr(self, n) for n in NAMES])

    @staticmethod
    def concatenate(parts) -> "FeedforwardResult":
        parts = list(parts)
        return FeedforwardResult(**{k: np.concatenate([getattr(p, k) for p in parts])
                                    for k in ("t",) + NAMES})


def feedforward_at(robot: Robot, t, qs, tip_wrench=None, threads=None) -> FeedforwardResult:
    """The result at times t (T,) for link motion qs = (q, q', q'', q''', q'''') (5, T, N), SI."""
    q, dq, ddq, d3q, d4q = qs
    tau_e, dtau_e, ddtau_e = tau_e_derivatives(robot, qs, tip_wrench, threads)
    theta_m, dtheta_m, ddtheta_m, tau, phi = motor_side(robot, q, dq, ddq, tau_e, dtau_e, ddtau_e)
    tau_rigid = tau_e + robot.B * ddq + robot.F * dq                       # (2)
    return FeedforwardResult(t=t, q=q, dq=dq, ddq=ddq, d3q=d3q, d4q=d4q, tau=tau,
                             theta_m=theta_m, dtheta_m=dtheta_m, ddtheta_m=ddtheta_m,
                             phi=phi, tau_e=tau_e, dtau_e=dtau_e, ddtau_e=ddtau_e,
                             tau_rigid=tau_rigid, tau_diff=tau - tau_rigid)


def feedforward_chunks(robot: Robot, trajectory: Trajectory, chunk: int = CHUNK):
    """Yield FeedforwardResult pieces of at most `chunk` samples, in time order."""
    from .specs import SpecError, check_pair

    check_pair(robot, trajectory)
    scale = trajectory.si_scale(robot)
    # threads or not, decided once for the whole run (numba's start-up pays off over it)
    threads = chunk >= PARALLEL_FROM and use_threads(trajectory.num_samples)
    for start in range(0, trajectory.num_samples, chunk):
        t = trajectory.sample_times(start, start + chunk)
        with np.errstate(all="ignore"):
            part = feedforward_at(robot, t, trajectory.evaluate(t, scale), trajectory.tip_wrench,
                                  threads)
        bad = [n for n in NAMES if not np.isfinite(getattr(part, n)).all()]
        if bad:   # overflow from extreme values: refuse, so no nan/inf reaches a file
            k = np.flatnonzero(~np.isfinite(getattr(part, bad[0])).all(axis=1))[0]
            raise SpecError(trajectory.source.get("file", "<trajectory>"), None,
                            f"{bad[0]} is not finite at t = {t[k]:g} s (values too large "
                            "or segments too short for double precision)")
        yield part


def computed_ahead(chunks):
    """The items of `chunks`, each computed in a background thread while the caller
    uses the one before (the engine and numpy release the GIL: writing a chunk overlaps
    computing the next).  At most two items wait; the thread keeps the caller's engine
    core limit, and an error it meets is raised here, in order."""
    ready, stop, limit, end = queue.Queue(maxsize=1), threading.Event(), cores(), object()

    def hand_over(item):
        while not stop.is_set():
            try:
                ready.put(item, timeout=0.05)
                return True
            except queue.Full:
                pass
        return False

    def produce():
        set_cores(limit)
        try:
            for part in chunks:
                if not hand_over((part, None)):
                    return
        except BaseException as e:     # raised in the caller's thread instead
            hand_over((None, e))
            return
        hand_over((end, None))

    worker = threading.Thread(target=produce, name="ejnea-ahead", daemon=True)
    worker.start()
    try:
        while True:
            part, error = ready.get()
            if error is not None:
                raise error
            if part is end:
                return
            yield part
    finally:
        stop.set()
        worker.join()


def feedforward(robot: Robot, trajectory: Trajectory) -> FeedforwardResult:
    """Every feedforward quantity along the trajectory's samples, (T, N) each."""
    return FeedforwardResult.concatenate(feedforward_chunks(robot, trajectory))


class Summary:
    """Running figures of a result, gathered while its chunks stream past: per joint the
    largest |phi|, the peak |tau| and the largest |tau - tau_rigid|."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.samples = 0
        self.max_phi = np.zeros(robot.N)
        self.peak_tau = np.zeros(robot.N)
        self.max_diff = np.zeros(robot.N)

    def watch(self, chunks):
        for part in chunks:
            self.samples += len(part.t)
            self.max_phi = np.maximum(self.max_phi, np.abs(part.phi).max(axis=0))
            self.peak_tau = np.maximum(self.peak_tau, np.abs(part.tau).max(axis=0))
            self.max_diff = np.maximum(self.max_diff, np.abs(part.tau_diff).max(axis=0))
            yield part

    @property
    def max_phi_deg(self) -> float:
        """Largest deflection of the revolute joints, deg (0 if none)."""
        rev = ~self.robot.prismatic
        return float(np.degrees(self.max_phi[rev]).max()) if rev.any() else 0.0

    @property
    def diff_percent(self) -> float:
        """Largest |tau - tau_rigid| as a percentage of the peak |tau| (over all joints)."""
        peak = self.peak_tau.max()
        return float(100.0 * self.max_diff.max() / peak) if peak > 0 else 0.0

    def line(self) -> str:
        pr = self.robot.prismatic
        phi = f"{self.max_phi_deg:.3g} deg" if (~pr).any() else ""
        if pr.any():
            phi += (", " if phi else "") + f"{1e3 * self.max_phi[pr].max():.3g} mm (prismatic)"
        return (f"{self.samples} samples, {self.robot.N} joints; largest |phi| {phi}, "
                f"peak |tau| {self.peak_tau.max():.4g}, "
                f"largest |tau - tau_rigid| {self.diff_percent:.3g} % of peak |tau|")
