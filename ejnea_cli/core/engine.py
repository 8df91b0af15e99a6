"""EJNEA's array API (seed Sec. III): tau_e and its derivatives (EJNEA_2^*, EJNEA_3^*), the
motor side (42)-(43), tau_d (44) and the rigid torque (2).

The recursions themselves are in `kernels`.  This is where arrays come in, so this is
where they are checked, once: every input is (N,) for one sample or (T, N) for T
samples, all alike, real and finite; the result has the same leading shape.  A bad
input raises ValueError naming the argument and the shape expected.
"""
from __future__ import annotations

import sys
from functools import partial

import numpy as np

from .compiled import (ejnea_kernel, ejnea_sample_kernel, motor_kernel, spring_kernel,
                       tau_e_kernel)
from .cores import LANES, cores, on_all_cores
from .model import Robot
from .registry import ANSWER_FINITE, ANSWER_OVERFLOW

PARALLEL_FROM = 2048          # samples from which a batch is spread over the cores
MOTION = ("q", "dq", "ddq", "d3q", "d4q")   # the link motion's argument names, by order


# ---- checking arrays, once ------------------------------------------------------------

_F64 = np.dtype(np.float64)
_NDARRAY, _EMPTY = np.ndarray, np.empty      # one lookup each on the one-sample paths


def _real(name, x) -> np.ndarray:
    """x as a float64 array: real numbers (or booleans, integers) only."""
    if "numpy.ma" in sys.modules and isinstance(x, sys.modules["numpy.ma"].MaskedArray):
        raise ValueError(f"{name}: a masked array, whose mask would be ignored: pass "
                         "its .filled() values")
    a = x if type(x) is np.ndarray else np.asarray(x)
    if a.dtype is not _F64 and a.dtype != _F64:
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{name}: must be real numbers, got dtype {a.dtype}")
        a = a.astype(np.float64)
    return a


def series(robot: Robot, names, values):
    """The arrays `values` (named `names`), each (N,) or (T, N) and all of one shape, as
    C-contiguous float64 (T, N); and whether they were single samples.  Finiteness is
    the caller's to check (where it costs nothing)."""
    N, shape, out, first = robot.N, None, [], None
    for name, x in zip(names, values):
        a = x if type(x) is np.ndarray and x.dtype is _F64 else _real(name, x)
        if shape is None:
            if a.ndim not in (1, 2) or a.shape[-1] != N:
                raise ValueError(f"{name}: expected shape ({N},) or (T, {N}) for the {N} "
                                 f"joints of {robot.name}, got {a.shape}")
            shape, first = a.shape, name
        elif a.shape != shape:
            raise ValueError(f"{name}: expected shape {shape} like {first}, got {a.shape}")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        out.append(a[None] if len(shape) == 1 else a)
    return out, len(shape) == 1


def finite(name, a) -> np.ndarray:
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: holds a value that is not finite (nan or inf)")
    return a


OVERFLOW = "{}: not finite: the inputs are too large for double precision"


def finite_result(name, a) -> np.ndarray:
    """A result computed from finite inputs must be finite: else they were too large."""
    if not np.isfinite(a).all():
        raise ValueError(OVERFLOW.format(name))
    return a


_NO_WRENCH = np.zeros(6)


def tip_wrench_in_last_joint(robot: Robot, tip_wrench) -> np.ndarray:
    """(f, n) the tip exerts on the environment, from the tip frame (seed f_{N+1},
    n_{N+1}) to joint frame N about its origin."""
    if tip_wrench is None:
        return _NO_WRENCH
    w = finite("tip_wrench", _real("tip_wrench", tip_wrench))
    if w.shape != (6,):
        raise ValueError(f"tip_wrench: expected shape (6,) (force, moment), got {w.shape}")
    f = robot.R_tip @ w[:3]
    return np.concatenate([f, robot.R_tip @ w[3:] + np.cross(robot.p_tip, f)])


def _parts(T: int, threads=None):
    """(a, b) ranges that cut T samples into one part per core at whole blocks: from
    PARALLEL_FROM samples (threads None), always (True) or never (False)."""
    n = cores() if (T >= PARALLEL_FROM if threads is None else threads) else 1
    cuts = [min(T, T * k // n // LANES * LANES) for k in range(n)] + [T]
    return [(a, b) for a, b in zip(cuts, cuts[1:]) if b > a] or [(0, T)]


# ---- the link side: tau_e and its derivatives ---------------------------------------

def tau_e_derivatives(robot: Robot, qs, tip_wrench=None, threads=None) -> np.ndarray:
    """tau_e and its first P time derivatives, (P+1, T, N), from qs = (q, q', ..., q^(P+2)),
    each (T, N) (or (N,): then T = 1).  P = len(qs) - 3 is 0 (RNEA), 1 (EJNEA_3^*) or 2
    (EJNEA).  `threads`: spread the samples over the cores (True), keep them on this
    thread (False), or decide by their number (None)."""
    qs = tuple(qs)
    if not 3 <= len(qs) <= 5:
        raise ValueError(f"qs: expected q, q', q'' and up to two more derivatives, got {len(qs)}")
    arrays, _ = series(robot, MOTION, qs)
    Q = np.stack(arrays, axis=-1)
    if not np.isfinite(Q).all():
        for name, a in zip(MOTION, arrays):
            finite(name, a)                     # names the argument
    out = _tau_e(robot, Q, tip_wrench_in_last_joint(robot, tip_wrench), threads)
    return finite_result("tau_e", out)


def _tau_e(robot: Robot, Q, wrench, threads=None) -> np.ndarray:
    """tau_e_derivatives for Q (T, N, P+3) checked already."""
    order = Q.shape[-1] - 3
    out = np.empty(Q.shape[:2] + (order + 1,))
    on_all_cores([partial(tau_e_kernel, robot.model, wrench, Q[a:b], order, out[a:b])
                  for a, b in _parts(Q.shape[0], threads)])
    return np.moveaxis(out, -1, 0)


def ejnea2(robot: Robot, q, dq, ddq, tip_wrench=None) -> np.ndarray:
    """EJNEA_2^*(q, q', q'') = tau_e = M(q) q'' + n(q, q') (rigid RNEA without B)."""
    tau_e = tau_e_derivatives(robot, (q, dq, ddq), tip_wrench)[0]
    return tau_e[0] if np.ndim(q) == 1 else tau_e


def ejnea3(robot: Robot, q, dq, ddq, d3q, tip_wrench=None) -> np.ndarray:
    """EJNEA_3^*(q, q', q'', q''') = tau_e' (seed Sec. IV); (52)."""
    dtau_e = tau_e_derivatives(robot, (q, dq, ddq, d3q), tip_wrench)[1]
    return dtau_e[0] if np.ndim(q) == 1 else dtau_e


def elastic_torques(robot: Robot, q, dq, ddq, d3q, d4q, tip_wrench=None):
    """(tau_e, tau_e', tau_e''), each shaped like q: (39)-(41) along the link motion."""
    d = tau_e_derivatives(robot, (q, dq, ddq, d3q, d4q), tip_wrench)
    return tuple(d[:, 0].copy()) if np.ndim(q) == 1 else tuple(d)


# ---- the motor side (7)-(10), (42)-(43), outside the link recursion -------------------
# (the spring and the motor equation as `kernels` writes them, beside `_spring`)

def spring_torque(robot: Robot, phi) -> np.ndarray:
    """tau_e = psi(phi) for deflections phi, (N,) or (T, N)."""
    (p,), single = series(robot, ("phi",), (phi,))
    out = np.empty_like(p)
    spring_kernel(robot.model, finite("phi", p), out)
    finite_result("tau_e", out)
    return out[0] if single else out


def motor_side(robot: Robot, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """(theta_m, theta_m', theta_m'', tau, phi), each shaped like q: the motor side
    (7)-(10), (42)-(43) from the link motion and the elastic torques (phi from tau_e,
    without the cancellation of theta_m - q)."""
    names = ("q", "dq", "ddq", "tau_e", "dtau_e", "ddtau_e")
    arrays, single = series(robot, names, (q, dq, ddq, tau_e, dtau_e, ddtau_e))
    for name, a in zip(names, arrays):
        finite(name, a)
    out = finite_result("theta_m", _motor_side(robot, *arrays))
    return tuple(x[0] if single else x for x in out)


def _motor_side(robot: Robot, *arrays) -> np.ndarray:
    """motor_side for (T, N) C-contiguous float64 arrays checked already: (5, T, N)."""
    out = np.empty((5,) + arrays[0].shape)
    motor_kernel(robot.model, *arrays, out)
    return out


def ejnea(robot: Robot, q, dq, ddq, d3q, d4q, tip_wrench=None) -> np.ndarray:
    """tau_d = EJNEA(q_d, q_d', q_d'', q_d''', q_d'''') (44), shaped like q."""
    N = robot.N
    if (_NDARRAY is type(q) is type(dq) is type(ddq) is type(d3q) is type(d4q)
            and _F64 is q.dtype is dq.dtype is ddq.dtype is d3q.dtype is d4q.dtype
            and (N,) == q.shape == dq.shape == ddq.shape == d3q.shape == d4q.shape):
        # one sample as the kernel takes it: float64 (N,) ndarrays of any strides, checked
        # in one expression (no loop, no call; nor for the common case of no wrench): the
        # API's hottest path, with FeedbackLinearization.torque's (0.3 us of 2.5 saved).
        # Anything else goes the general way (`series`), which converts or refuses it.
        tau = _EMPTY(N)
        k = ejnea_sample_kernel(robot.model, _NO_WRENCH if tip_wrench is None else
                                tip_wrench_in_last_joint(robot, tip_wrench),
                                q, dq, ddq, d3q, d4q, tau)
        if k != ANSWER_FINITE:
            check_answer(k, MOTION, "tau")
        return tau
    qs, single = series(robot, MOTION, (q, dq, ddq, d3q, d4q))
    wrench = tip_wrench_in_last_joint(robot, tip_wrench)
    T = qs[0].shape[0]
    tau = np.empty(qs[0].shape)
    if T < PARALLEL_FROM:                         # one part: no threads to hand it to
        bad = [ejnea_kernel(robot.model, wrench, *qs, tau)]
    else:
        bad = on_all_cores([partial(ejnea_kernel, robot.model, wrench, *(x[a:b] for x in qs),
                                    tau[a:b]) for a, b in _parts(T)])
    for k in bad:
        check_answer(k, MOTION, "tau")
    return tau[0] if single else tau


def check_answer(k, names, result):
    """A compiled kernel's answer k (see `registry.ANSWER_FINITE`) as the error it stands
    for: the input names[k] holds a nan or an inf, or `result` overflowed."""
    if k == ANSWER_OVERFLOW:
        raise ValueError(OVERFLOW.format(result))
    if k >= 0:
        raise ValueError(f"{names[k]}: holds a value that is not finite (nan or inf)")


def rigid_from_tau_e(robot: Robot, tau_e, dq, ddq) -> np.ndarray:
    """(2) from tau_e = M(q) q'' + n(q, q'): tau_rigid = tau_e + B q'' + F q' (rigid
    joints: theta_m = q, so the motor's inertia and friction move with the link)."""
    return tau_e + robot.B * ddq + robot.F * dq


def rigid_torque(robot: Robot, q, dq, ddq, tip_wrench=None) -> np.ndarray:
    """tau_r = RNEA(q, q', q'') = (M(q) + B) q'' + n(q, q') + F q' (seed 2)."""
    (q, dq, ddq), single = series(robot, MOTION[:3], (q, dq, ddq))
    tau_e = tau_e_derivatives(robot, (q, dq, ddq), tip_wrench)[0]
    with np.errstate(over="ignore", invalid="ignore"):
        tau = finite_result("tau", rigid_from_tau_e(robot, tau_e, dq, ddq))
    return tau[0] if single else tau
