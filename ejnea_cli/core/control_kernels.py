"""The compiled kernels of the control layer (seed Sec. IV): the CRBA, LDL^T, the control
step (12)-(15), (45)-(52), the plant (4a)-(4b) and its RK4 integration.

All dynamics come from EJNEA's recursion (`kernels`, orders 0-2) and the CRBA below,
which moves its spatial quantities with the same joint transform E = Rz(q)^T R_tree^T.
Every kernel takes the robot's constants whole, packed (`model.pack`), unpacks them once
(`kernels.unpack`) and trusts its inputs (the API checks them).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import (_entries, _finite, _motor, _rz_t, _spring, _tree_t, tau_e_samples,
                      unpack)
from .model import PRISMATIC
from .registry import (MODE_OPEN_LOOP as OPEN_LOOP, MODE_PD as PD,
                       MODE_PD_GRAVITY as PD_GRAVITY)


# ---- CRBA (46) ------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _motion_transform(R, p, prismatic, q, X):
    """X = ^iX_{i-1} (6x6, [angular; linear]): [[E, 0], [-E [r]x, E]], E = Rz(q)^T R^T,
    r = p + d R z the origin of joint frame i in body i-1."""
    c, s = (1.0, 0.0) if prismatic else (np.cos(q), np.sin(q))
    d = q if prismatic else 0.0
    r0, r1, r2 = p[0] + d * R[0, 2], p[1] + d * R[1, 2], p[2] + d * R[2, 2]
    Rs = _entries(R)
    for b in range(3):                     # column b of E = Rz^T R^T e_b
        y0, y1, y2 = _tree_t(Rs, 1.0 if b == 0 else 0.0, 1.0 if b == 1 else 0.0,
                             1.0 if b == 2 else 0.0)
        X[0, b], X[1, b] = _rz_t(c, s, y0, y1)
        X[2, b] = y2
    for a in range(3):                     # lower-left block -E [r]x
        e0, e1, e2 = X[a, 0], X[a, 1], X[a, 2]
        X[3 + a, 0] = -(e1 * r2 - e2 * r1)
        X[3 + a, 1] = -(e2 * r0 - e0 * r2)
        X[3 + a, 2] = -(e0 * r1 - e1 * r0)
        for b in range(3):
            X[a, 3 + b] = 0.0
            X[3 + a, 3 + b] = X[a, b]


@njit(cache=True, inline="always")
def _spatial_inertia(m, c, I, out):
    """The body's inertia about its frame's origin: [[I + m [c]x [c]x^T, m [c]x],
    [m [c]x^T, m 1]]."""
    for a in range(3):
        for b in range(3):
            cc = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) * (a == b) - c[a] * c[b]
            out[a, b] = I[a, b] + m * cc
            out[a, 3 + b] = out[3 + a, b] = 0.0
            out[3 + a, 3 + b] = m * (a == b)
    out[0, 4], out[0, 5], out[1, 5] = -m * c[2], m * c[1], -m * c[0]
    out[1, 3], out[2, 3], out[2, 4] = m * c[2], -m * c[1], m * c[0]
    for a in range(3):
        for b in range(3):
            out[3 + b, a] = out[a, 3 + b]


@njit(cache=True, nogil=True)
def crba_kernel(packed, Q, M):
    """M(q) for every sample (46).  Q: (T, N); M: (T, N, N)."""
    _crba(unpack(packed), Q, M)


@njit(cache=True)
def _crba(model, Q, M):
    """M(q) for every sample by the Composite Rigid Body Algorithm (Featherstone 6.2)."""
    T, N = Q.shape
    jtype, R_tree, p_tree = model.jtype, model.R_tree, model.p_tree   # once, not in loops
    mass, com, inertia = model.mass, model.com, model.inertia
    X = np.zeros((N, 6, 6))          # ^iX_{i-1}
    Ic = np.zeros((N, 6, 6))         # composite inertia of the subtree at i
    XI = np.zeros((6, 6))
    F = np.zeros(6)
    G = np.zeros(6)
    for t in range(T):
        for i in range(N):
            _motion_transform(R_tree[i], p_tree[i], jtype[i] == PRISMATIC, Q[t, i], X[i])
            _spatial_inertia(mass[i], com[i], inertia[i], Ic[i])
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


# ---- LDL^T ------------------------------------------------------------------------------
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


@njit(cache=True, nogil=True)
def ldl_kernel(A, L, D):
    """L D L^T = A for every matrix of A (T, N, N)."""
    for t in range(A.shape[0]):
        _ldl(A[t], L[t], D[t])


@njit(cache=True, nogil=True)
def ldl_solve_kernel(L, D, b, x):
    """x[t] = (L D L^T)^-1 b[t] for every t."""
    for t in range(b.shape[0]):
        _ldl_solve(L[t], D[t], b[t], x[t])


# ---- the control step, one sample (12)-(15), (45)-(52) --------------------------------

@njit(cache=True)
def _tau_e_one(model, wrench, cols, P, out):
    """tau_e derivatives 0..P at one sample; cols: (N, P+3) = q, q', ... ."""
    tau_e_samples(model, wrench, cols.reshape((1,) + cols.shape), P,
                  out.reshape((1,) + out.shape))


@njit(cache=True, inline="always")
def _first_not_finite(arrays):
    """-1 when every value of the 1-D arrays is finite, else the index of the first
    array that holds a nan or an inf."""
    for k, x in enumerate(arrays):
        for i in range(x.shape[0]):
            if not np.isfinite(x[i]):
                return k
    return -1


@njit(cache=True, nogil=True)
def link_acc_jerk_kernel(packed, wrench, q, dq, tau_e, dtau_e, ddq, d3q):
    """(14)-(15): the link acceleration and jerk, see `_link_acc_jerk`.  Returns -1, or
    the index of the first of q, dq, tau_e, dtau_e that is not finite (then nothing is
    computed)."""
    bad = _first_not_finite((q, dq, tau_e, dtau_e))
    if bad < 0:
        _link_acc_jerk(unpack(packed), wrench, q, dq, tau_e, dtau_e, ddq, d3q)
    return bad


@njit(cache=True)
def _link_acc_jerk(model, wrench, q, dq, tau_e, dtau_e, ddq, d3q):
    """(14)-(15): q'' and q''' from q, q', tau_e, tau_e' (CRBA, LDL^T, EJNEA_2^*, EJNEA_3^*)."""
    N = q.shape[0]
    M = np.empty((1, N, N))
    _crba(model, q.reshape((1, N)), M)                                    # (46)
    L, D = np.empty((N, N)), np.empty(N)
    _ldl(M[0], L, D)
    c2, o2 = np.zeros((N, 3)), np.empty((N, 1))
    c2[:, 0], c2[:, 1] = q, dq
    _tau_e_one(model, wrench, c2, 0, o2)                    # n(q, q') = EJNEA_2^*(q, q', 0)
    _ldl_solve(L, D, tau_e - o2[:, 0], ddq)                 # (47), (49), (51)
    c3, o3 = np.zeros((N, 4)), np.empty((N, 2))
    c3[:, 0], c3[:, 1], c3[:, 2] = q, dq, ddq
    _tau_e_one(model, wrench, c3, 1, o3)                    # EJNEA_3^*(q, q', q'', 0)
    _ldl_solve(L, D, dtau_e - o3[:, 1], d3q)                # (48), (50), (52)


@njit(cache=True, nogil=True)
def fl_torque_kernel(packed, wrench, gains, q, dq, tau_e, dtau_e, qd, tau):
    """The feedback-linearizing torque, see `_fl_torque`.  Returns -1, or the index of the
    first of q, dq, tau_e, dtau_e, qd that is not finite (then nothing is computed)."""
    bad = _first_not_finite((q, dq, tau_e, dtau_e))
    if bad < 0:
        if not _finite(qd):
            return 4
        _fl_torque(unpack(packed), wrench, gains, q, dq, tau_e, dtau_e, qd, tau)
    return bad


@njit(cache=True)
def _fl_torque(model, wrench, gains, q, dq, tau_e, dtau_e, qd, tau):
    """The feedback-linearizing torque (12)-(13), (45).  qd: (5, N) desired q_d..q_d''''."""
    N = q.shape[0]
    ddq, d3q = np.empty(N), np.empty(N)
    _link_acc_jerk(model, wrench, q, dq, tau_e, dtau_e, ddq, d3q)
    c = np.empty((N, 5))
    c[:, 0], c[:, 1], c[:, 2], c[:, 3] = q, dq, ddq, d3q
    c[:, 4] = (qd[4] + gains[3] * (qd[3] - d3q) + gains[2] * (qd[2] - ddq)     # (13)
               + gains[1] * (qd[1] - dq) + gains[0] * (qd[0] - q))
    o = np.empty((N, 3))
    _tau_e_one(model, wrench, c, 2, o)                                  # (45)
    B, F, K, ks = model.B, model.F, model.K, model.spring
    for i in range(N):                                                  # (42)-(43)
        tau[i] = _motor(B[i], F[i], K[i], ks[i], q[i], dq[i], ddq[i], o[i, 0], o[i, 1],
                        o[i, 2])[3]


# ---- the plant (4a)-(4b) and its integration -------------------------------------------

@njit(cache=True, nogil=True)
def plant_kernel(packed, wrench, x, tau, dx):
    """(4a)-(4b), see `_plant`."""
    _plant(unpack(packed), wrench, x, tau, dx)


@njit(cache=True)
def _plant(model, wrench, x, tau, dx):
    """dx/dt for x = (q, theta_m, q', theta_m'):
        M(q) q'' + n(q, q') = tau_e                                  (4a)
        B theta_m'' + F theta_m' + tau_e = tau                       (4b)
    with tau_e = psi(theta_m - q) (linear or polynomial spring) and the tip's wrench."""
    N = tau.shape[0]
    q, th, dq, dth = x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N:]
    tau_e = np.empty(N)
    K, ks = model.K, model.spring
    for i in range(N):
        tau_e[i] = _spring(K[i], ks[i], th[i] - q[i])[0]
    M = np.empty((1, N, N))
    _crba(model, q.reshape((1, N)), M)
    L, D = np.empty((N, N)), np.empty(N)
    _ldl(M[0], L, D)
    c = np.zeros((N, 3))
    c[:, 0], c[:, 1] = q, dq
    o = np.empty((N, 1))
    _tau_e_one(model, wrench, c, 0, o)
    dx[:N] = dq
    dx[N:2 * N] = dth
    _ldl_solve(L, D, tau_e - o[:, 0], dx[2 * N:3 * N])                  # (4a)
    dx[3 * N:] = (tau - model.F * dth - tau_e) / model.B                 # (4b)


@njit(cache=True)
def _torque(mode, ctrl, wrench, plant, gains, x, qd, ref, tau_ff, tau):
    """The torque at state x: feedback linearization (FL: gains K0..K3), the feedforward
    alone (OPEN_LOOP), or the motor-side PD with feedforward (PD, PD_GRAVITY: gains[0] =
    KP, gains[1] = KD, ref = theta_m,ref and its derivative)
        tau = tau_ff + KP (theta_m,ref - theta_m) + KD (theta_m,ref' - theta_m')
    with tau_ff given (PD) or the gravity torque g(q) = tau_e(q, 0, 0) of the controller's
    model at the measured q (PD_GRAVITY)."""
    N = tau.shape[0]
    if mode == OPEN_LOOP:
        tau[:] = tau_ff
        return
    q, th, dq, dth = x[:N], x[N:2 * N], x[2 * N:3 * N], x[3 * N:]
    if mode == PD or mode == PD_GRAVITY:
        if mode == PD_GRAVITY:
            c, o = np.zeros((N, 3)), np.empty((N, 1))
            c[:, 0] = q
            _tau_e_one(ctrl, wrench, c, 0, o)                  # g(q): (4a) at rest
            tau[:] = o[:, 0]
        else:
            tau[:] = tau_ff
        for i in range(N):
            tau[i] += gains[0, i] * (ref[0, i] - th[i]) + gains[1, i] * (ref[1, i] - dth[i])
        return
    tau_e, dtau_e = np.empty(N), np.empty(N)
    K, ks = plant.K, plant.spring
    for i in range(N):                                        # sensed from the plant
        p, d1, _d2 = _spring(K[i], ks[i], th[i] - q[i])
        tau_e[i], dtau_e[i] = p, d1 * (dth[i] - dq[i])
    _fl_torque(ctrl, wrench, gains, q, dq, tau_e, dtau_e, qd, tau)


@njit(cache=True, inline="always")
def _diverged(x, tau, q_d, max_error):
    """Whether the state x or the torque is not finite, or some |q_d - q| > max_error."""
    N = tau.shape[0]
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return True
    for i in range(N):
        if not np.isfinite(tau[i]) or abs(q_d[i] - x[i]) > max_error[i]:
            return True
    return False


@njit(cache=True, nogil=True)
def rk4_kernel(mode, ctrl, ctrl_wrench, plant, plant_wrench, gains, max_error, x, desired,
               ref, tau_ff, end, ref_end, tau_ff_end, h, n_steps, hold, every, xs, taus):
    """n_steps RK4 steps of size h from x (updated in place) under the controller `mode`
    (see `_torque`).  desired (2 n + 1, 5, N), ref (2 n + 1, 2, N), tau_ff (2 n + 1, N):
    at half steps; end, ref_end, tau_ff_end: the same at each step's end as left limits
    (the snap may jump at a waypoint).  hold > 0: the torque is sampled every `hold`
    steps and held.  Records x and the applied torque every `every` steps (before the
    step) into xs, taus.  The controller's model (ctrl) and the plant's each come with
    the tip's wrench in their own last joint frame.
    Returns -1, or the first step s whose state or torque is not finite or whose error
    |q_d - q| exceeds max_error (N,): the run stops there, x is that state and nothing
    from s on is recorded."""
    N = gains.shape[1]
    ctrl, plant = unpack(ctrl), unpack(plant)
    k1, k2, k3, k4 = np.empty(4 * N), np.empty(4 * N), np.empty(4 * N), np.empty(4 * N)
    xt = np.empty(4 * N)
    tau = np.empty(N)
    held = np.empty(N)
    for s in range(n_steps):
        j = 2 * s
        if hold > 0 and s % hold == 0:
            _torque(mode, ctrl, ctrl_wrench, plant, gains, x, desired[j], ref[j], tau_ff[j],
                    held)
        if hold > 0:
            tau[:] = held
        else:
            _torque(mode, ctrl, ctrl_wrench, plant, gains, x, desired[j], ref[j], tau_ff[j],
                    tau)
        if _diverged(x, tau, desired[j, 0], max_error):
            return s
        if s % every == 0:
            xs[s // every] = x
            taus[s // every] = tau
        _plant(plant, plant_wrench, x, tau, k1)
        xt[:] = x + 0.5 * h * k1
        if hold == 0:
            _torque(mode, ctrl, ctrl_wrench, plant, gains, xt, desired[j + 1], ref[j + 1],
                    tau_ff[j + 1], tau)
        _plant(plant, plant_wrench, xt, tau, k2)
        xt[:] = x + 0.5 * h * k2
        if hold == 0:
            _torque(mode, ctrl, ctrl_wrench, plant, gains, xt, desired[j + 1], ref[j + 1],
                    tau_ff[j + 1], tau)
        _plant(plant, plant_wrench, xt, tau, k3)
        xt[:] = x + h * k3
        if hold == 0:
            _torque(mode, ctrl, ctrl_wrench, plant, gains, xt, end[s], ref_end[s],
                    tau_ff_end[s], tau)
        _plant(plant, plant_wrench, xt, tau, k4)
        x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return -1
