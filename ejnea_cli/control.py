"""Feedback linearization of elastic-joint robots (seed Sec. IV) and the plant (4a)-(4b).

Control step, from the measured q, q', tau_e, tau_e' (seed 12-15, 45-52):

    A = M(q) = CRBA(q),  A = L D L^T                               (46)
    b1 = tau_e - EJNEA_2^*(q, q', 0)          q''  = A^-1 b1        (47, 49, 51; 14)
    b2 = tau_e' - EJNEA_3^*(q, q', q'', 0)    q''' = A^-1 b2        (48, 50, 52; 15)
    v = q_d'''' + K3 (q_d''' - q''') + K2 (q_d'' - q'') + K1 (q_d' - q') + K0 (q_d - q)   (13)
    tau = EJNEA(q, q', q'', q''', v)                                 (45)

which gives q'''' = v: per joint, s^4 + K3 s^3 + K2 s^2 + K1 s + K0 acting on the error.

Plant, state x = (q, theta_m, q', theta_m'):

    M(q) q'' + n(q, q') = K (theta_m - q)                            (4a)
    B theta_m'' + K (theta_m - q) = tau                              (4b)

integrated by fixed-step RK4 in compiled code.  All dynamics come from the one EJNEA
kernel (`kernels.tau_e_kernel`, orders 0-2) and the CRBA below.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .engine import spring_torque, tip_wrench_in_last_joint
from .kernels import _deflection, _motor, _spring, tau_e_samples
from .model import PRISMATIC, Robot


def model_tuple(robot: Robot, tip_wrench=None):
    """The model's constant arrays, as compiled code takes them, and the constant wrench
    the tip exerts on the environment (in joint frame N, see `engine`)."""
    return (robot.joint_type, robot.R_tree, robot.p_tree, robot.mass, robot.com, robot.inertia,
            robot.gravity, robot.B, robot.K, robot.F, robot.spring,
            tip_wrench_in_last_joint(robot, tip_wrench))


# ---- CRBA ------------------------------------------------------------------------------

@njit(cache=True)
def _crba_kernel(jtype, R_tree, p_tree, mass, com, inertia, Q, M):
    """M(q) for every sample by the Composite Rigid Body Algorithm (Featherstone 6.2),
    spatial vectors [angular; linear] in each joint frame.  Q: (T, N); M: (T, N, N)."""
    T, N = Q.shape
    X = np.zeros((N, 6, 6))          # ^iX_{i-1}, motion transform parent -> body i
    Ic = np.zeros((N, 6, 6))         # composite inertia of the subtree at i
    XI = np.zeros((6, 6))
    F = np.zeros(6)
    G = np.zeros(6)
    for t in range(T):
        for i in range(N):
            R = R_tree[i]
            if jtype[i] == PRISMATIC:
                cq, sq = 1.0, 0.0
                r0 = p_tree[i, 0] + Q[t, i] * R[0, 2]
                r1 = p_tree[i, 1] + Q[t, i] * R[1, 2]
                r2 = p_tree[i, 2] + Q[t, i] * R[2, 2]
            else:
                cq, sq = np.cos(Q[t, i]), np.sin(Q[t, i])
                r0, r1, r2 = p_tree[i, 0], p_tree[i, 1], p_tree[i, 2]
            for b in range(3):      # E = Rz(q)^T R^T: rows of R^T rotated
                y0, y1, y2 = R[b, 0], R[b, 1], R[b, 2]
                X[i, 0, b] = cq * y0 + sq * y1
                X[i, 1, b] = cq * y1 - sq * y0
                X[i, 2, b] = y2
            for a in range(3):      # lower-left block -E r x
                e0, e1, e2 = X[i, a, 0], X[i, a, 1], X[i, a, 2]
                X[i, 3 + a, 0] = -(e1 * r2 - e2 * r1)
                X[i, 3 + a, 1] = -(e2 * r0 - e0 * r2)
                X[i, 3 + a, 2] = -(e0 * r1 - e1 * r0)
                for b in range(3):
                    X[i, a, 3 + b] = 0.0
                    X[i, 3 + a, 3 + b] = X[i, a, b]
            # body inertia about the joint-frame origin: [[Ic + m cx cx^T, m cx], [m cx^T, m 1]]
            m, c = mass[i], com[i]
            for a in range(3):
                for b in range(3):
                    cc = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) * (a == b) - c[a] * c[b]
                    Ic[i, a, b] = inertia[i, a, b] + m * cc
                    Ic[i, a, 3 + b] = Ic[i, 3 + a, b] = 0.0
                    Ic[i, 3 + a, 3 + b] = m * (a == b)
            Ic[i, 0, 4], Ic[i, 0, 5], Ic[i, 1, 5] = -m * c[2], m * c[1], -m * c[0]
            Ic[i, 1, 3], Ic[i, 2, 3], Ic[i, 2, 4] = m * c[2], -m * c[1], m * c[0]
            for a in range(3):
                for b in range(3):
                    Ic[i, 3 + b, a] = Ic[i, a, 3 + b]
        for i in range(N - 1, -1, -1):
            if i > 0:               # Ic_{i-1} += X_i^T Ic_i X_i
                for a in range(6):
                    for b in range(6):
                        s = 0.0
                        for k in range(6):
                            s += X[i, k, a] * Ic[i, k, b]
                        XI[a, b] = s
                for a in range(6):
                    for b in range(6):
                        s = 0.0
                        for k in range(6):
                            s += XI[a, k] * X[i, k, b]
                        Ic[i - 1, a, b] += s
            si = 5 if jtype[i] == PRISMATIC else 2
            for a in range(6):      # F = Ic_i S_i
                F[a] = Ic[i, a, si]
            M[t, i, i] = F[si]
            j = i
            while j > 0:            # F = X_j^T F, M_ij = S_{j-1}^T F
                for a in range(6):
                    s = 0.0
                    for k in range(6):
                        s += X[j, k, a] * F[k]
                    G[a] = s
                F[:] = G
                j -= 1
                sj = 5 if jtype[j] == PRISMATIC else 2
                M[t, i, j] = F[sj]
                M[t, j, i] = F[sj]


def crba(robot: Robot, q) -> np.ndarray:
    """Joint-space link inertia M(q): (N,) -> (N, N), (T, N) -> (T, N, N)."""
    q = np.asarray(q, float)
    Q = np.ascontiguousarray(np.atleast_2d(q))
    M = np.empty(Q.shape + (Q.shape[1],))
    _crba_kernel(robot.joint_type, robot.R_tree, robot.p_tree, robot.mass, robot.com,
                 robot.inertia, Q, M)
    return M[0] if q.ndim == 1 else M


# ---- LDL^T -----------------------------------------------------------------------------
# A hand-written LDL^T rather than LAPACK's Cholesky: for the N <= ~20 of an arm it runs
# inside the compiled control step with no call overhead and no square roots, and the
# factor is reused for the two solves (49)-(50).

@njit(cache=True)
def _ldl(A, L, D):
    """A = L D L^T for symmetric positive definite A (unit lower-triangular L)."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k] * D[k]
        D[j] = d
        L[j, j] = 1.0
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k] * D[k]
            L[i, j] = s / d
            L[j, i] = 0.0


@njit(cache=True)
def _ldl_solve(L, D, b, x):
    """x = (L D L^T)^-1 b."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s
    for i in range(n):
        x[i] /= D[i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s


@njit(cache=True)
def _ldl_batch(A, L, D):
    for t in range(A.shape[0]):
        _ldl(A[t], L[t], D[t])


@njit(cache=True)
def _ldl_solve_batch(L, D, b, x):
    for t in range(b.shape[0]):
        _ldl_solve(L[t], D[t], b[t], x[t])


def ldl(A):
    """(L, D) with A = L diag(D) L^T; A (N, N) or (T, N, N), symmetric positive definite."""
    A = np.asarray(A, float)
    A3 = np.ascontiguousarray(A.reshape((-1,) + A.shape[-2:]))
    L, D = np.zeros_like(A3), np.zeros(A3.shape[:2])
    _ldl_batch(A3, L, D)
    return (L[0], D[0]) if A.ndim == 2 else (L, D)


def ldl_solve(L, D, b):
    """x with L diag(D) L^T x = b; b shaped (N,) or (T, N) like D."""
    L, D, b = (np.ascontiguousarray(np.asarray(a, float)) for a in (L, D, b))
    single = b.ndim == 1
    L3, D2, b2 = (L[None], D[None], b[None]) if single else (L, D, b)
    x = np.empty_like(b2)
    _ldl_solve_batch(L3, D2, b2, x)
    return x[0] if single else x


# ---- the control step and the plant, one sample --------------------------------------

@njit(cache=True)
def _tau_e_one(model, cols, P, out):
    """tau_e derivatives 0..P at one sample; cols: (N, P+3) = q, q', ... ."""
    jtype, R_tree, p_tree, mass, com, inertia, gravity, B, K, Fv, ks, wrench = model
    tau_e_samples(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench,
                  cols.reshape((1,) + cols.shape), P, out.reshape((1,) + out.shape))


@njit(cache=True)
def _link_acc_jerk(model, q, dq, tau_e, dtau_e, ddq, d3q):
    """(14)-(15): q'' and q''' from q, q', tau_e, tau_e' (CRBA, LDL^T, EJNEA_2^*, EJNEA_3^*)."""
    jtype, R_tree, p_tree, mass, com, inertia, gravity, B, K, Fv, ks, wrench = model
    N = q.shape[0]
    M = np.empty((1, N, N))
    _crba_kernel(jtype, R_tree, p_tree, mass, com, inertia, q.reshape((1, N)), M)
    L, D = np.empty((N, N)), np.empty(N)
    _ldl(M[0], L, D)
    c2, o2 = np.zeros((N, 3)), np.empty((N, 1))
    c2[:, 0], c2[:, 1] = q, dq
    _tau_e_one(model, c2, 0, o2)                              # n(q, q') = EJNEA_2^*(q, q', 0)
    _ldl_solve(L, D, tau_e - o2[:, 0], ddq)                   # (49), (51)
    c3, o3 = np.zeros((N, 4)), np.empty((N, 2))
    c3[:, 0], c3[:, 1], c3[:, 2] = q, dq, ddq
    _tau_e_one(model, c3, 1, o3)                              # EJNEA_3^*(q, q', q'', 0)
    _ldl_solve(L, D, dtau_e - o3[:, 1], d3q)                  # (50), (52)


@njit(cache=True)
def _fl_torque(model, gains, q, dq, tau_e, dtau_e, qd, tau):
    """The feedback-linearizing torque (12)-(13), (45).  qd: (5, N) desired q_d..q_d''''."""
    N = q.shape[0]
    B, K, Fv, ks = model[7], model[8], model[9], model[10]
    ddq, d3q = np.empty(N), np.empty(N)
    _link_acc_jerk(model, q, dq, tau_e, dtau_e, ddq, d3q)
    c = np.empty((N, 5))
    c[:, 0], c[:, 1], c[:, 2], c[:, 3] = q, dq, ddq, d3q
    c[:, 4] = (qd[4] + gains[3] * (qd[3] - d3q) + gains[2] * (qd[2] - ddq)     # (13)
               + gains[1] * (qd[1] - dq) + gains[0] * (qd[0] - q))
    o = np.empty((N, 3))
    _tau_e_one(model, c, 2, o)                                # (45)
    for i in range(N):                                        # (42)-(43)
        tau[i] = _motor(B[i], Fv[i], K[i], ks[i], q[i], dq[i], ddq[i], o[i, 0], o[i, 1], o[i, 2])[3]


@njit(cache=True)
def _plant_rhs(model, x, tau, dx):
    """(4a)-(4b): dx/dt for x = (q, theta_m, q', theta_m'), with the motor friction
    B theta_m'' + F theta_m' + tau_e = tau and tau_e = psi(theta_m - q)."""
    jtype, R_tree, p_tree, mass, com, inertia, gravity, B, K, Fv, ks, wrench = model
    N = tau.shape[0]
    q, th, dq, dth = x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N:]
    tau_e = np.empty(N)
    for i in range(N):
        tau_e[i] = _spring(K[i], ks[i], th[i] - q[i])[0]
    M = np.empty((1, N, N))
    _crba_kernel(jtype, R_tree, p_tree, mass, com, inertia, q.reshape((1, N)), M)
    L, D = np.empty((N, N)), np.empty(N)
    _ldl(M[0], L, D)
    c = np.zeros((N, 3))
    c[:, 0], c[:, 1] = q, dq
    o = np.empty((N, 1))
    _tau_e_one(model, c, 0, o)
    dx[:N] = dq
    dx[N:2 * N] = dth
    _ldl_solve(L, D, tau_e - o[:, 0], dx[2 * N:3 * N])
    dx[3 * N:] = (tau - Fv * dth - tau_e) / B


@njit(cache=True)
def _torque(mode, ctrl, plant, gains, x, qd, tau_ff, tau):
    """The torque at state x: feedback linearization (mode 0) or feedforward (mode 1)."""
    if mode == 1:
        tau[:] = tau_ff
        return
    N = tau.shape[0]
    K, ks = plant[8], plant[10]
    q, th, dq, dth = x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N:]
    tau_e, dtau_e = np.empty(N), np.empty(N)
    for i in range(N):                                        # sensed from the plant
        p, d1, _d2 = _spring(K[i], ks[i], th[i] - q[i])
        tau_e[i], dtau_e[i] = p, d1 * (dth[i] - dq[i])
    _fl_torque(ctrl, gains, q, dq, tau_e, dtau_e, qd, tau)


@njit(cache=True)
def _rk4(mode, ctrl, plant, gains, x, desired, tau_ff, end, tau_ff_end, h, n_steps, hold, every,
         xs, taus):
    """n_steps RK4 steps of size h from x (updated in place).  desired, tau_ff: (2 n + 1, ...)
    at half steps; end, tau_ff_end: the same at each step's end as left limits (the snap
    may jump at a waypoint).  hold > 0: the torque is sampled every `hold` steps and held.
    Records x and the applied torque every `every` steps (before the step) into xs, taus."""
    N = gains.shape[1]
    k1, k2, k3, k4 = np.empty(4 * N), np.empty(4 * N), np.empty(4 * N), np.empty(4 * N)
    xt = np.empty(4 * N)
    tau = np.empty(N)
    held = np.empty(N)
    for s in range(n_steps):
        j = 2 * s
        if hold > 0 and s % hold == 0:
            _torque(mode, ctrl, plant, gains, x, desired[j], tau_ff[j], held)
        if hold > 0:
            tau[:] = held
        else:
            _torque(mode, ctrl, plant, gains, x, desired[j], tau_ff[j], tau)
        if s % every == 0:
            xs[s // every] = x
            taus[s // every] = tau
        _plant_rhs(plant, x, tau, k1)
        xt[:] = x + 0.5 * h * k1
        if hold == 0:
            _torque(mode, ctrl, plant, gains, xt, desired[j + 1], tau_ff[j + 1], tau)
        _plant_rhs(plant, xt, tau, k2)
        xt[:] = x + 0.5 * h * k2
        if hold == 0:
            _torque(mode, ctrl, plant, gains, xt, desired[j + 1], tau_ff[j + 1], tau)
        _plant_rhs(plant, xt, tau, k3)
        xt[:] = x + h * k3
        if hold == 0:
            _torque(mode, ctrl, plant, gains, xt, end[s], tau_ff_end[s], tau)
        _plant_rhs(plant, xt, tau, k4)
        x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ---- Python API --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Gains:
    """Per-joint gains of (13); each (N,).  p(s) = s^4 + K3 s^3 + K2 s^2 + K1 s + K0."""
    K0: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    K3: np.ndarray

    @staticmethod
    def from_poles(P, N: int) -> "Gains":
        """All four poles of every joint at -P: (s + P)^4."""
        P = np.broadcast_to(np.asarray(P, float), (N,)).copy()
        if not np.all(np.isfinite(P)) or np.any(P <= 0):
            raise ValueError(f"poles must be > 0, got {P.tolist()}")
        return Gains(P**4, 4 * P**3, 6 * P**2, 4 * P)

    def __post_init__(self):
        for k in ("K0", "K1", "K2", "K3"):
            object.__setattr__(self, k, np.atleast_1d(np.asarray(getattr(self, k), float)))
        bad = np.flatnonzero(~hurwitz(self.K0, self.K1, self.K2, self.K3))
        if bad.size:
            raise ValueError(f"gains of joint(s) {', '.join(str(i + 1) for i in bad)} are not "
                             "Hurwitz: s^4 + K3 s^3 + K2 s^2 + K1 s + K0 needs all K > 0, "
                             "K3 K2 > K1 and K3 K2 K1 > K1^2 + K3^2 K0")

    @property
    def array(self) -> np.ndarray:
        return np.ascontiguousarray(np.stack([self.K0, self.K1, self.K2, self.K3]))


def hurwitz(K0, K1, K2, K3) -> np.ndarray:
    """Routh-Hurwitz for s^4 + K3 s^3 + K2 s^2 + K1 s + K0, per joint."""
    K0, K1, K2, K3 = (np.asarray(k, float) for k in (K0, K1, K2, K3))
    with np.errstate(invalid="ignore"):
        return ((K0 > 0) & (K1 > 0) & (K2 > 0) & (K3 > 0) & (K3 * K2 > K1)
                & (K3 * K2 * K1 > K1**2 + K3**2 * K0) & np.isfinite(K0 + K1 + K2 + K3))


def link_acc_jerk(robot: Robot, q, dq, tau_e, dtau_e, tip_wrench=None):
    """(14)-(15): the link acceleration q'' and jerk q''' from q, q', tau_e, tau_e' (N,),
    with a constant wrench the tip exerts (tip frame) if given."""
    q, dq, tau_e, dtau_e = (np.ascontiguousarray(np.asarray(a, float)) for a in (q, dq, tau_e, dtau_e))
    ddq, d3q = np.empty_like(q), np.empty_like(q)
    _link_acc_jerk(model_tuple(robot, tip_wrench), q, dq, tau_e, dtau_e, ddq, d3q)
    return ddq, d3q


class FeedbackLinearization:
    """The seed's feedback-linearizing tracking controller for elastic joints."""

    def __init__(self, robot: Robot, gains: Gains, tip_wrench=None):
        """`tip_wrench`: a constant (force, moment) the tip exerts on the environment, in
        the tip frame (as a trajectory's `tip_wrench`)."""
        if gains.array.shape[1] != robot.N:
            gains = Gains(*(np.broadcast_to(k, (robot.N,)) for k in
                            (gains.K0, gains.K1, gains.K2, gains.K3)))
        self.robot, self.gains = robot, gains
        self._model, self._gains = model_tuple(robot, tip_wrench), gains.array

    def torque(self, t, q, dq, tau_e, dtau_e, desired) -> np.ndarray:
        """Motor torque (N,) from one measurement.  `desired` is a Trajectory (evaluated at
        t, in SI) or a (5, N) array of q_d, q_d', q_d'', q_d''', q_d'''' at t."""
        if hasattr(desired, "evaluate"):
            qd = desired.evaluate([t], desired.si_scale(self.robot))[:, 0]
        else:
            qd = np.asarray(desired, float)
        tau = np.empty(self.robot.N)
        args = (np.ascontiguousarray(np.asarray(a, float)) for a in (q, dq, tau_e, dtau_e, qd))
        _fl_torque(self._model, self._gains, *args, tau)
        return tau


def plant_derivative(robot: Robot, x, tau) -> np.ndarray:
    """(4a)-(4b): dx/dt for the state x = (q, theta_m, q', theta_m') (4N,)."""
    dx = np.empty(4 * robot.N)
    _plant_rhs(model_tuple(robot), np.ascontiguousarray(x, dtype=float),
               np.ascontiguousarray(tau, dtype=float), dx)
    return dx


# ---- closed-loop tracking and open-loop simulation ----------------------------------

TRACK_QUANTITIES = (
    ("q_d", "desired link position", "rad", "m"),
    ("q", "simulated link position", "rad", "m"),
    ("e", "tracking error q_d - q", "rad", "m"),
    ("tau", "applied motor torque", "N m", "N"),
    ("theta_m", "simulated motor position", "rad", "m"),
    ("tau_e", "elastic torque K (theta_m - q)", "N m", "N"),
)
TRACK_NAMES = tuple(q[0] for q in TRACK_QUANTITIES)
MAX_STEP = 1e-4          # default largest RK4 step, s
_CHUNK_SAMPLES = 200     # samples simulated per compiled call (bounds the desired-motion buffer)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """t (T,) and every quantity of TRACK_QUANTITIES as (T, N)."""
    t: np.ndarray
    q_d: np.ndarray
    q: np.ndarray
    e: np.ndarray
    tau: np.ndarray
    theta_m: np.ndarray
    tau_e: np.ndarray
    step: float = 0.0

    def table(self) -> np.ndarray:
        return np.column_stack([self.t] + [getattr(self, n) for n in TRACK_NAMES])


def integration_step(sample_time, control_period=None, max_step=MAX_STEP):
    """RK4 step h <= max_step dividing the control period (or else the sample time)."""
    base = control_period or sample_time
    return base / max(1, int(np.ceil(base / max_step - 1e-9)))


def initial_state(plant: Robot, traj, initial_error=0.0):
    """x0 = (q, theta_m, q', theta_m') at t_0 with q = q_d + E and the link velocity,
    acceleration and jerk equal to the desired ones: theta_m from (4a), theta_m' from (5)."""
    from .engine import tau_e_derivatives
    qd = traj.evaluate(traj.times[:1], traj.si_scale(plant))[:, 0]
    q0 = qd[0] + np.broadcast_to(np.asarray(initial_error, float), (plant.N,))
    tau_e, dtau_e = tau_e_derivatives(plant, [q0[None], qd[1][None], qd[2][None], qd[3][None]],
                                      traj.tip_wrench)[:, 0]
    phi = [_deflection(plant.K[i], plant.spring[i], tau_e[i], dtau_e[i], 0.0)[:2]
           for i in range(plant.N)]
    phi, dphi = np.array(phi).T
    return np.concatenate([q0, q0 + phi, qd[1], qd[1] + dphi])


def run(robot: Robot, traj, gains=None, initial_error=0.0, control_period=None, plant=None,
        max_step=MAX_STEP) -> TrackResult:
    """Simulate the elastic-joint plant along `traj`.  With `gains`: closed loop under
    feedback linearization computed on `robot` (continuously, or sampled and held every
    `control_period`).  Without: open loop under the feedforward tau_d of `robot`."""
    from .engine import ejnea

    plant = plant or robot
    mode = 1 if gains is None else 0
    fl = None if gains is None else FeedbackLinearization(robot, gains, traj.tip_wrench)
    g = np.zeros((4, robot.N)) if fl is None else fl._gains
    dt = traj.sample_time
    h = integration_step(dt, control_period, max_step)
    per_sample = int(round(dt / h))
    hold = int(round(control_period / h)) if control_period else 0
    scale = traj.si_scale(robot)
    x = initial_state(plant, traj, initial_error)
    K_total = traj.num_samples
    xs, taus = np.empty((K_total, 4 * robot.N)), np.empty((K_total, robot.N))
    ctrl_m = model_tuple(robot, traj.tip_wrench) if fl is None else fl._model
    plant_m = model_tuple(plant, traj.tip_wrench)
    t0 = traj.times[0]
    for k0 in range(0, K_total - 1, _CHUNK_SAMPLES):
        k1 = min(k0 + _CHUNK_SAMPLES, K_total - 1)
        n = (k1 - k0) * per_sample
        th = t0 + (k0 * per_sample + 0.5 * np.arange(2 * n + 1)) * h
        th[-1] = traj.sample_times(k1, k1 + 1)[0]
        des = traj.evaluate(th, scale)                                  # (5, 2n+1, N)
        end = traj.evaluate(th[2::2], scale, left=True)                 # (5, n, N)
        ff, ff_end = ((ejnea(robot, *des, traj.tip_wrench), ejnea(robot, *end, traj.tip_wrench))
                      if mode == 1 else
                      (np.zeros((2 * n + 1, robot.N)), np.zeros((n, robot.N))))
        _rk4(mode, ctrl_m, plant_m, g, x, np.ascontiguousarray(des.transpose(1, 0, 2)), ff,
             np.ascontiguousarray(end.transpose(1, 0, 2)), ff_end, h, n, hold, per_sample,
             xs[k0:k1], taus[k0:k1])
    # the last sample: state and the torque that would be applied there
    tlast = traj.sample_times(K_total - 1)
    des = traj.evaluate(tlast, scale)
    xs[-1] = x
    tau = np.empty(robot.N)
    ff = ejnea(robot, *des, traj.tip_wrench)[0] if mode == 1 else np.zeros(robot.N)
    _torque(mode, ctrl_m, plant_m, g, x, np.ascontiguousarray(des[:, 0]), ff, tau)
    taus[-1] = tau           # t_end is a sampling instant too
    t = traj.sample_times()
    N = robot.N
    q_d = traj.evaluate(t, scale)[0]
    q, th_m = xs[:, :N], xs[:, N:2 * N]
    return TrackResult(t=t, q_d=q_d, q=q, e=q_d - q, tau=taus, theta_m=th_m,
                       tau_e=spring_torque(plant, th_m - q), step=h)
