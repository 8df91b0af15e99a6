"""EJNEA: the Elastic Joints Newton-Euler Algorithm (seed Sec. III), the Python API.

The recursions themselves, and how they are derived, are in `kernels`.  Here they are
called on arrays: tau_e and its derivatives (EJNEA_2^*, EJNEA_3^*), the motor side
(42)-(43), tau_d (44) and the rigid torque.

Shape rule: joint series are (T, N); a single sample may be passed as (N,) and
comes back as (N,).
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np

from .aot import jit, kernel, numba_loaded
from .model import Robot

PARALLEL_FROM = 2048          # samples from which parts of a batch run on all cores
COLD_PARALLEL_FROM = 200_000  # the same while numba is not loaded yet (loading it costs ~0.5 s)
BLOCK = 16                    # parts begin at whole blocks of kernels.LANES samples
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
_POOL = []
_POOL_LOCK = threading.Lock()
_LOCAL = threading.local()    # .cores: this thread's limit, see set_cores


def set_cores(n: int) -> int:
    """Spread this thread's batches over at most n cores from now on (a batch worker runs
    one core's worth); returns the previous limit."""
    old = cores()
    _LOCAL.cores = max(1, int(n))
    return old


def cores() -> int:
    """The cores this thread spreads its work over: its limit (see set_cores), at most
    the machine's."""
    return min(getattr(_LOCAL, "cores", CORES), CORES)


def use_threads(T: int) -> bool:
    """Whether T samples are spread over the cores: from PARALLEL_FROM samples, or, while
    the ahead-of-time build has kept numba unloaded, from COLD_PARALLEL_FROM."""
    return T >= (PARALLEL_FROM if numba_loaded() else COLD_PARALLEL_FROM)


_NO_WRENCH = np.zeros(6)


def tip_wrench_in_last_joint(robot: Robot, tip_wrench) -> np.ndarray:
    """(f, n) the tip exerts on the environment, from the tip frame (seed f_{N+1},
    n_{N+1}) to joint frame N about its origin."""
    if tip_wrench is None:
        return _NO_WRENCH
    w = np.asarray(tip_wrench, float).reshape(6)
    f = robot.R_tip @ w[:3]
    return np.concatenate([f, robot.R_tip @ w[3:] + np.cross(robot.p_tip, f)])


def tau_e_derivatives(robot: Robot, qs, tip_wrench=None, threads=None) -> np.ndarray:
    """tau_e and its first P time derivatives, (P+1, T, N), from qs = (q, q', ..., q^(P+2)),
    each (T, N).  P = len(qs) - 3 is 0 (RNEA), 1 (EJNEA_3^*) or 2 (EJNEA).  `threads`:
    spread the samples over the cores (default: `use_threads(T)`)."""
    Q = np.ascontiguousarray(np.stack([np.asarray(x, float) for x in qs], axis=-1))
    P = Q.shape[-1] - 3
    out = np.empty(Q.shape[:2] + (P + 1,))
    model = _link_model(robot, tip_wrench)
    if use_threads(Q.shape[0]) if threads is None else threads:
        _on_all_cores("tau_e_kernel", Q.shape[0],
                      lambda run, a, b: run(*model, Q[a:b], P, out[a:b]))
    else:
        kernel("kernels", "tau_e_kernel")(*model, Q, P, out)
    return np.moveaxis(out, -1, 0)


def _link_model(robot: Robot, tip_wrench):
    """The link side's constant arrays and the tip wrench, as the kernels take them."""
    return (robot.joint_type, robot.R_tree, robot.p_tree, robot.mass, robot.com,
            robot.inertia, robot.gravity, tip_wrench_in_last_joint(robot, tip_wrench))


def _on_all_cores(name: str, T: int, call) -> None:
    """call(run, a, b) computes samples a..b-1 with `run`, numba's build of the kernel
    `name` (it releases the GIL): one part of the T samples per core at once, cut at whole
    blocks."""
    run = getattr(jit("kernels"), name)
    n = cores()
    cuts = [min(T, T * k // n // BLOCK * BLOCK) for k in range(n)] + [T]
    on_all_cores([partial(call, run, a, b) for a, b in zip(cuts, cuts[1:]) if b > a]
                 or [partial(call, run, 0, T)])


def on_all_cores(calls) -> list:
    """The results of the calls (functions of no arguments that release the GIL while
    they work), at most this thread's cores of them at once (see set_cores): each core
    takes every n-th call, on a shared pool of threads, this thread taking the last."""
    n = min(len(calls), cores())
    if n < 2:
        return [call() for call in calls]
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(max(1, CORES - 1), thread_name_prefix="ejnea"))

    def run(k):
        return [call() for call in calls[k::n]]
    jobs = [_POOL[0].submit(run, k) for k in range(n - 1)]
    last = run(n - 1)
    results = [None] * len(calls)
    for k, part in enumerate([job.result() for job in jobs] + [last]):
        results[k::n] = part
    return results


def _batched(qs):
    """Stack single samples (N,) as T = 1; return the arrays and whether to squeeze."""
    arrs = [np.asarray(x, float) for x in qs]
    single = arrs[0].ndim == 1
    return [a[None, :] if single else a for a in arrs], single


def ejnea2(robot: Robot, q, dq, ddq, tip_wrench=None) -> np.ndarray:
    """EJNEA_2^*(q, q', q'') = tau_e = M(q) q'' + n(q, q') (rigid RNEA without B)."""
    qs, single = _batched((q, dq, ddq))
    tau_e = tau_e_derivatives(robot, qs, tip_wrench)[0]
    return tau_e[0] if single else tau_e


def ejnea3(robot: Robot, q, dq, ddq, d3q, tip_wrench=None) -> np.ndarray:
    """EJNEA_3^*(q, q', q'', q''') = tau_e' (seed Sec. IV); (52)."""
    qs, single = _batched((q, dq, ddq, d3q))
    dtau_e = tau_e_derivatives(robot, qs, tip_wrench)[1]
    return dtau_e[0] if single else dtau_e


def elastic_torques(robot: Robot, q, dq, ddq, d3q, d4q, tip_wrench=None):
    """(tau_e, tau_e', tau_e''), each shaped like q: (39)-(41) along the link motion."""
    qs, single = _batched((q, dq, ddq, d3q, d4q))
    d = tau_e_derivatives(robot, qs, tip_wrench)
    return tuple(x[0] for x in d) if single else tuple(d)


# ---- the motor side (7)-(10), (42)-(43), outside the link recursion -------------------
# The spring is tau_e = psi(phi), phi = theta_m - q, psi(phi) = K phi + k3 phi^3 + k5 phi^5
# + ... (strictly increasing; linear when there are no k3, k5, ...), and the motor
# equation (4b) is  B theta_m'' + F theta_m' + tau_e = tau.

def spring_torque(robot: Robot, phi) -> np.ndarray:
    """tau_e = psi(phi) = K phi + k3 phi^3 + ... for deflections phi (..., N)."""
    phi = np.asarray(phi, float)
    tau = robot.K * phi
    for m in range(robot.spring.shape[1]):
        tau = tau + robot.spring[:, m] * phi ** (2 * m + 3)
    return tau


def motor_side(robot: Robot, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """Motor side (7)-(10), (42)-(43): theta_m, theta_m', theta_m'', tau and the
    deflection phi (from tau_e, without the cancellation of theta_m - q), shaped like q."""
    arrs = [np.ascontiguousarray(np.atleast_2d(np.asarray(x, float)))
            for x in (q, dq, ddq, tau_e, dtau_e, ddtau_e)]
    out = np.empty((5,) + arrs[0].shape)
    kernel("kernels", "motor_layer_kernel")(robot.B, robot.F, robot.K, robot.spring, *arrs, out)
    single = np.ndim(q) == 1
    return tuple(x[0] if single else x for x in out)


def motor_layer(robot: Robot, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """Motor side (7)-(10), (42)-(43): theta_m, theta_m', theta_m'' and tau, shaped like q."""
    return motor_side(robot, q, dq, ddq, tau_e, dtau_e, ddtau_e)[:4]


def ejnea(robot: Robot, q, dq, ddq, d3q, d4q, tip_wrench=None) -> np.ndarray:
    """tau_d = EJNEA(q_d, q_d', q_d'', q_d''', q_d'''') (44), shaped like q."""
    qs, single = _batched((q, dq, ddq, d3q, d4q))
    qs = [np.ascontiguousarray(x) for x in qs]
    tau = np.empty(qs[0].shape)
    args = _link_model(robot, tip_wrench) + (robot.B, robot.F, robot.K, robot.spring)
    if use_threads(tau.shape[0]):
        _on_all_cores("ejnea_kernel", tau.shape[0],
                      lambda run, a, b: run(*args, *(x[a:b] for x in qs), tau[a:b]))
    else:
        kernel("kernels", "ejnea_kernel")(*args, *qs, tau)
    return tau[0] if single else tau


def rigid_torque(robot: Robot, q, dq, ddq, tip_wrench=None) -> np.ndarray:
    """tau_r = RNEA(q, q', q'') = (M(q) + B) q'' + n(q, q') (seed 2), + F q' with motor
    friction (rigid joints: theta_m = q)."""
    return (ejnea2(robot, q, dq, ddq, tip_wrench) + robot.B * np.asarray(ddq, float)
            + robot.F * np.asarray(dq, float))

