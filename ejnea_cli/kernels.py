"""The compiled kernels of the engine: the EJNEA recursion (seed Sec. III), batched over
samples, and the motor side.

These are the functions numba compiles; `engine` is their Python API.  The same source
is compiled in two ways (see `aot`): ahead of time when the package is installed (the
extension module `ejnea_cli._aot`, which loads without numba), and by numba just in time
(cached on disk) for the parallel kernel and wherever that build is absent.

How the recursions are obtained
-------------------------------
The seed's eqs. (17)-(41) are the first and second time derivatives of the rigid
Newton-Euler recursions (the link accelerations up to snap, the link wrenches up
to their second derivative).  Here they are produced by one code path: every
quantity of the rigid RNEA is carried as its *derivative sequence*
x^(0), x^(1), ..., x^(P) (component-wise time derivatives in the moving frame),
and every product is differentiated by the Leibniz rule

    (a b)^(k) = sum_j C(k, j) a^(j) b^(k-j).

Order P = 0 is the plain rigid RNEA (tau_e, the seed's EJNEA_2^*), P = 1 adds
tau_e' (EJNEA_3^*), P = 2 adds tau_e'' (the full EJNEA); the motor layer
(42)-(43) is applied afterwards, outside the link recursion.

Frames: body i is attached to joint frame J_i (see `model.py`); all vectors of
body i are in J_i.  With E_i = ^iR_{i-1} = Rz(theta_i)^T R_tree_i^T and
r_i = p_tree_i + d_i R_tree_i z (origin of J_i in body i-1):

    w_i  = E_i w_{i-1} + theta_i' z                                         (17)
    al_i = E_i al_{i-1} + theta_i'' z + (E_i w_{i-1}) x theta_i' z          (18)
    a_i  = E_i [a_{i-1} + al_{i-1} x r_i + w_{i-1} x (w_{i-1} x r_i)]
           + d_i'' z + 2 w_i x d_i' z                                      (21)
    a_ci = a_i + al_i x p_ci + w_i x (w_i x p_ci)               (22, as corrected)
    F_i  = m_i a_ci                                                        (27)
    N_i  = I_i al_i + w_i x (I_i w_i)                                      (30)
    f_i  = E_{i+1}^T f_{i+1} + F_i                                          (33)
    n_i  = E_{i+1}^T n_{i+1} + r_{i+1} x E_{i+1}^T f_{i+1} + p_ci x F_i + N_i   (36)
    tau_e,i = n_i . z (revolute) | f_i . z (prismatic)                     (39)

theta_i = q_i, d_i = 0 for a revolute joint; theta_i = 0, d_i = q_i for a
prismatic one; a_0 = -g (gravity as a base acceleration).  Their derivatives
(seed 19-20, 23-26, 28-29, 31-32, 34-35, 37-38, 40-41) follow by Leibniz; the
derivative of E_i comes from those of cos(theta_i) and sin(theta_i).
"""
from __future__ import annotations
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .model import PRISMATIC

_BINOM = np.array([[1.0, 0.0, 0.0, 0.0],
                   [1.0, 1.0, 0.0, 0.0],
                   [1.0, 2.0, 1.0, 0.0],
                   [1.0, 3.0, 3.0, 1.0]])
LANES = 32   # samples processed side by side: every helper loops over them innermost (SIMD)


@njit(cache=True, inline="always")
def _cross(a, b, out, K, L):
    """out^(k) += (a x b)^(k) = sum_j C(k, j) a^(j) x b^(k-j)   (Leibniz)."""
    for k in range(K):
        for j in range(k + 1):
            c = _BINOM[k, j]
            m = k - j
            for l in range(L):
                out[k, 0, l] += c * (a[j, 1, l] * b[m, 2, l] - a[j, 2, l] * b[m, 1, l])
                out[k, 1, l] += c * (a[j, 2, l] * b[m, 0, l] - a[j, 0, l] * b[m, 2, l])
                out[k, 2, l] += c * (a[j, 0, l] * b[m, 1, l] - a[j, 1, l] * b[m, 0, l])


@njit(cache=True, inline="always")
def _cross_c(a, c, out, K, L, sign):
    """out^(k) += sign * a^(k) x c, c a constant vector (sign = -1: c x a^(k))."""
    c0, c1, c2 = sign * c[0], sign * c[1], sign * c[2]
    for k in range(K):
        for l in range(L):
            out[k, 0, l] += a[k, 1, l] * c2 - a[k, 2, l] * c1
            out[k, 1, l] += a[k, 2, l] * c0 - a[k, 0, l] * c2
            out[k, 2, l] += a[k, 0, l] * c1 - a[k, 1, l] * c0


@njit(cache=True, inline="always")
def _to_child(R, c, s, x, out, y, K, L):
    """out^(k) = (E x)^(k), E = Rz(theta)^T R^T; c, s (K, L): derivatives of cos, sin theta."""
    for k in range(K):
        for l in range(L):
            out[k, 0, l] = out[k, 1, l] = 0.0
    for m in range(K):
        for l in range(L):
            x0, x1, x2 = x[m, 0, l], x[m, 1, l], x[m, 2, l]
            y[0, l] = R[0, 0] * x0 + R[1, 0] * x1 + R[2, 0] * x2
            y[1, l] = R[0, 1] * x0 + R[1, 1] * x1 + R[2, 1] * x2
            out[m, 2, l] = R[0, 2] * x0 + R[1, 2] * x1 + R[2, 2] * x2
        for j in range(K - m):
            b = _BINOM[m + j, j]
            for l in range(L):
                out[m + j, 0, l] += b * (c[j, l] * y[0, l] + s[j, l] * y[1, l])
                out[m + j, 1, l] += b * (c[j, l] * y[1, l] - s[j, l] * y[0, l])


@njit(cache=True, inline="always")
def _to_parent(R, c, s, x, out, y, K, L):
    """out^(k) = (E^T x)^(k), E^T = R Rz(theta)."""
    for k in range(K):
        for l in range(L):
            y[0, l] = y[1, l] = 0.0
        for j in range(k + 1):
            b = _BINOM[k, j]
            m = k - j
            for l in range(L):
                y[0, l] += b * (c[j, l] * x[m, 0, l] - s[j, l] * x[m, 1, l])
                y[1, l] += b * (s[j, l] * x[m, 0, l] + c[j, l] * x[m, 1, l])
        for l in range(L):
            y0, y1, y2 = y[0, l], y[1, l], x[k, 2, l]
            out[k, 0, l] = R[0, 0] * y0 + R[0, 1] * y1 + R[0, 2] * y2
            out[k, 1, l] = R[1, 0] * y0 + R[1, 1] * y1 + R[1, 2] * y2
            out[k, 2, l] = R[2, 0] * y0 + R[2, 1] * y1 + R[2, 2] * y2


@njit(cache=True, inline="always")
def _inertia_times(I, x, out, K, L):
    """out^(k) = I x^(k), I a constant 3x3."""
    for k in range(K):
        for l in range(L):
            x0, x1, x2 = x[k, 0, l], x[k, 1, l], x[k, 2, l]
            out[k, 0, l] = I[0, 0] * x0 + I[0, 1] * x1 + I[0, 2] * x2
            out[k, 1, l] = I[1, 0] * x0 + I[1, 1] * x1 + I[1, 2] * x2
            out[k, 2, l] = I[2, 0] * x0 + I[2, 1] * x1 + I[2, 2] * x2


@njit(cache=True, inline="always")
def _add(a, b, out, K, L, scale):
    """out^(k) = a^(k) + scale * b^(k)."""
    for k in range(K):
        for e in range(3):
            for l in range(L):
                out[k, e, l] = a[k, e, l] + scale * b[k, e, l]


@njit(cache=True)
def _block(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, lo, L, K, out):
    """tau_e^(0..K-1) for samples lo..lo+L-1 of Q (T, N, K+2) into out (T, N, K)."""
    N = Q.shape[1]
    V = K * 3 * L                    # one derivative sequence of a 3-vector
    buf = np.zeros(2 * N * (K + 2) * L + 2 * N * K * L + (8 * N + 8) * V + 2 * L)
    o = 0                            # (one allocation, carved into the buffers below)
    th = buf[o:o + N * (K + 2) * L].reshape((N, K + 2, L))   # theta^(k): revolute q^(k), else 0
    o += N * (K + 2) * L
    dd = buf[o:o + N * (K + 2) * L].reshape((N, K + 2, L))   # d^(k): prismatic q^(k), else 0
    o += N * (K + 2) * L
    cs = buf[o:o + 2 * N * K * L].reshape((N, 2, K, L))      # cos(theta)^(k), sin(theta)^(k)
    o += 2 * N * K * L
    r = buf[o:o + N * V].reshape((N, K, 3, L))               # r_i^(k), origin of J_i in i-1
    o += N * V
    w = buf[o:o + (N + 1) * V].reshape((N + 1, K, 3, L))     # angular velocity, 0 = base
    o += (N + 1) * V
    al = buf[o:o + (N + 1) * V].reshape((N + 1, K, 3, L))    # angular acceleration
    o += (N + 1) * V
    acc = buf[o:o + (N + 1) * V].reshape((N + 1, K, 3, L))   # origin acceleration (with -g)
    o += (N + 1) * V
    F = buf[o:o + N * V].reshape((N, K, 3, L))
    o += N * V
    Nm = buf[o:o + N * V].reshape((N, K, 3, L))
    o += N * V
    f = buf[o:o + (N + 1) * V].reshape((N + 1, K, 3, L))     # index N = tip
    o += (N + 1) * V
    n = buf[o:o + (N + 1) * V].reshape((N + 1, K, 3, L))
    o += (N + 1) * V
    t1 = buf[o:o + V].reshape((K, 3, L))
    t2 = buf[o + V:o + 2 * V].reshape((K, 3, L))
    ew = buf[o + 2 * V:o + 3 * V].reshape((K, 3, L))
    y = buf[o + 3 * V:o + 3 * V + 2 * L].reshape((2, L))
    for e in range(3):
        for l in range(L):
            acc[0, 0, e, l] = -gravity[e]                                  # a_0 = -g
            f[N, 0, e, l] = wrench_tip[e]
            n[N, 0, e, l] = wrench_tip[3 + e]
    for i in range(N):
        q = dd[i] if jtype[i] == PRISMATIC else th[i]
        for k in range(K + 2):
            for l in range(L):
                q[k, l] = Q[lo + l, i, k]
        c, s = cs[i, 0], cs[i, 1]
        for l in range(L):
            c[0, l], s[0, l] = np.cos(th[i, 0, l]), np.sin(th[i, 0, l])
        for k in range(K - 1):                        # c' = -s theta', s' = c theta'
            for j in range(k + 1):
                b = _BINOM[k, j]
                for l in range(L):
                    c[k + 1, l] -= b * th[i, k - j + 1, l] * s[j, l]
                    s[k + 1, l] += b * th[i, k - j + 1, l] * c[j, l]
    # ---- forward recursion, base to tip: (17)-(26) ---------------------------------
    for i in range(N):
        pris = jtype[i] == PRISMATIC
        c, s = cs[i, 0], cs[i, 1]
        # parent side of (21): a + al x r + w x (w x r), in body i-1
        _add(acc[i], acc[i], t2, K, L, 0.0)
        t1[:] = 0.0
        if pris:                                      # r_i = p_tree + d_i R_tree z moves
            for k in range(K):
                for e in range(3):
                    for l in range(L):
                        r[i, k, e, l] = R_tree[i, e, 2] * dd[i, k, l] + (p_tree[i, e] if k == 0 else 0.0)
            _cross(w[i], r[i], t1, K, L)
            _cross(al[i], r[i], t2, K, L)
        else:
            _cross_c(w[i], p_tree[i], t1, K, L, 1.0)
            _cross_c(al[i], p_tree[i], t2, K, L, 1.0)
        _cross(w[i], t1, t2, K, L)
        _to_child(R_tree[i], c, s, t2, acc[i + 1], y, K, L)
        _to_child(R_tree[i], c, s, w[i], ew, y, K, L)
        _to_child(R_tree[i], c, s, al[i], al[i + 1], y, K, L)
        _add(ew, ew, w[i + 1], K, L, 0.0)
        for k in range(K):
            for l in range(L):
                w[i + 1, k, 2, l] += th[i, k + 1, l]                      # (17)
                al[i + 1, k, 2, l] += th[i, k + 2, l]                     # (18)
                acc[i + 1, k, 2, l] += dd[i, k + 2, l]                    # (21)
            for j in range(k + 1):
                b = _BINOM[k, j]
                for l in range(L):
                    bt, bd = b * th[i, k - j + 1, l], 2.0 * b * dd[i, k - j + 1, l]
                    al[i + 1, k, 0, l] += bt * ew[j, 1, l]                # (E w) x theta' z
                    al[i + 1, k, 1, l] -= bt * ew[j, 0, l]
                    acc[i + 1, k, 0, l] += bd * w[i + 1, j, 1, l]         # 2 w x d' z
                    acc[i + 1, k, 1, l] -= bd * w[i + 1, j, 0, l]
        # (22) CoM acceleration, (27)-(29) force, (30)-(32) moment
        t1[:] = 0.0
        _cross_c(w[i + 1], com[i], t1, K, L, 1.0)
        _add(acc[i + 1], acc[i + 1], t2, K, L, 0.0)
        _cross_c(al[i + 1], com[i], t2, K, L, 1.0)
        _cross(w[i + 1], t1, t2, K, L)
        _add(t2, t2, F[i], K, L, mass[i] - 1.0)                           # F = m a_c
        _inertia_times(inertia[i], al[i + 1], Nm[i], K, L)
        _inertia_times(inertia[i], w[i + 1], t1, K, L)
        _cross(w[i + 1], t1, Nm[i], K, L)
    # ---- backward recursion, tip to base: (33)-(41) --------------------------------
    for i in range(N - 1, -1, -1):
        if i == N - 1:
            _add(f[N], f[N], t1, K, L, 0.0)
            _add(n[N], n[N], t2, K, L, 0.0)
        else:
            c, s = cs[i + 1, 0], cs[i + 1, 1]
            _to_parent(R_tree[i + 1], c, s, f[i + 1], t1, y, K, L)
            _to_parent(R_tree[i + 1], c, s, n[i + 1], t2, y, K, L)
            if jtype[i + 1] == PRISMATIC:
                _cross(r[i + 1], t1, t2, K, L)
            else:
                _cross_c(t1, p_tree[i + 1], t2, K, L, -1.0)
        _add(t1, F[i], f[i], K, L, 1.0)                                   # (33)-(35)
        _add(t2, Nm[i], n[i], K, L, 1.0)                                  # (36)-(38)
        _cross_c(F[i], com[i], n[i], K, L, -1.0)                          # + p_ci x F_i
        side = f[i] if jtype[i] == PRISMATIC else n[i]
        for k in range(K):
            for l in range(L):
                out[lo + l, i, k] = side[k, 2, l]                         # (39)-(41)


@njit(cache=True)
def tau_e_kernel(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """Derivatives 0..P of tau_e for every sample.  Q: (T, N, P+3) with q^(0..P+2);
    out: (T, N, P+1).  wrench_tip: (f, n) the tip exerts on the environment, in joint
    frame N about its origin."""
    T = Q.shape[0]
    for lo in range(0, T, LANES):
        _block(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, lo,
               min(LANES, T - lo), P + 1, out)


@njit(cache=True, parallel=True)
def tau_e_kernel_parallel(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """The same, blocks of samples spread over the cores."""
    T = Q.shape[0]
    for b in prange((T + LANES - 1) // LANES):
        lo = b * LANES
        _block(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, lo,
               min(LANES, T - lo), P + 1, out)


@njit(cache=True)
def tau_e_samples(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """The same, one sample at a time (a controller's call).  For the full order P = 2,
    the lane count 1 and the order are given as constants, so numba compiles the recursion
    specialised for them (unrolled), which for one sample is about twice as fast as the
    general block; the cheaper orders 0 and 1 use the general block (one specialisation
    less to compile)."""
    for t in range(Q.shape[0]):
        if P == 2:
            _block(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, t, 1, 3, out)
        else:   # lanes min(1, ...) == 1 as a run-time value: the general block's compilation
            _block(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, t,
                   min(1, Q.shape[0] - t), P + 1, out)


# ---- the motor side (7)-(10), (42)-(43), outside the link recursion -------------------
# The spring is tau_e = psi(phi), phi = theta_m - q, psi(phi) = K phi + k3 phi^3 + k5 phi^5
# + ... (strictly increasing; linear when there are no k3, k5, ...), and the motor
# equation (4b) is  B theta_m'' + F theta_m' + tau_e = tau.

@njit(cache=True, inline="always")
def _spring(k1, ks, phi):
    """psi(phi), psi'(phi), psi''(phi) for psi = k1 phi + ks[0] phi^3 + ks[1] phi^5 + ..."""
    p, d1, d2 = k1 * phi, k1, 0.0
    for m in range(ks.shape[0]):
        e = 2 * m + 3
        p += ks[m] * phi ** e
        d1 += e * ks[m] * phi ** (e - 1)
        d2 += e * (e - 1) * ks[m] * phi ** (e - 2)
    return p, d1, d2


@njit(cache=True, inline="always")
def _deflection(k1, ks, tau_e, dtau_e, ddtau_e):
    """phi, phi', phi'' from tau_e, tau_e', tau_e'' (seed 7-8 for a linear spring):
    phi = psi^-1(tau_e) by Newton safeguarded by bisection, phi' = tau_e' / psi'(phi),
    phi'' = (tau_e'' - psi''(phi) phi'^2) / psi'(phi)."""
    linear = True
    for m in range(ks.shape[0]):
        linear = linear and ks[m] == 0.0
    if linear:
        return tau_e / k1, dtau_e / k1, ddtau_e / k1
    lo, hi = -abs(tau_e) / k1 - 1e-300, abs(tau_e) / k1 + 1e-300
    while _spring(k1, ks, lo)[0] > tau_e:
        lo *= 2.0
    while _spring(k1, ks, hi)[0] < tau_e:
        hi *= 2.0
    phi = tau_e / k1
    if phi < lo or phi > hi:
        phi = 0.5 * (lo + hi)
    for _ in range(200):
        p, d1, _d2 = _spring(k1, ks, phi)
        if p > tau_e:
            hi = phi
        else:
            lo = phi
        step = (p - tau_e) / d1
        nxt = phi - step
        if not (lo < nxt < hi):
            nxt = 0.5 * (lo + hi)
        if abs(nxt - phi) <= 1e-16 * abs(nxt) or hi - lo <= 1e-16 * max(abs(lo), abs(hi)):
            phi = nxt
            break
        phi = nxt
    _p, d1, d2 = _spring(k1, ks, phi)
    dphi = dtau_e / d1
    return phi, dphi, (ddtau_e - d2 * dphi * dphi) / d1


@njit(cache=True, inline="always")
def _motor(B, F, k1, ks, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """theta_m, theta_m', theta_m'' (9, 42), tau (10, 43) and phi of one joint."""
    phi, dphi, ddphi = _deflection(k1, ks, tau_e, dtau_e, ddtau_e)
    dtheta_m = dq + dphi
    ddtheta_m = ddq + ddphi
    return q + phi, dtheta_m, ddtheta_m, B * ddtheta_m + F * dtheta_m + tau_e, phi


@njit(cache=True)
def motor_layer_kernel(B, F, K, ks, q, dq, ddq, tau_e, dtau_e, ddtau_e, out):
    """out[0..4] = theta_m, theta_m', theta_m'', tau, phi for (T, N) series."""
    T, N = q.shape
    for t in range(T):
        for i in range(N):
            th, dth, ddth, tau, phi = _motor(B[i], F[i], K[i], ks[i], q[t, i], dq[t, i],
                                             ddq[t, i], tau_e[t, i], dtau_e[t, i], ddtau_e[t, i])
            out[0, t, i], out[1, t, i], out[2, t, i], out[3, t, i] = th, dth, ddth, tau
            out[4, t, i] = phi


@njit(cache=True)
def ejnea_tau(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, B, F, K, ks,
               q, dq, ddq, d3q, d4q, tau):
    """(44): tau_d for (T, N) link motion in one compiled call (the single-sample path)."""
    T, N = q.shape
    Q = np.empty((T, N, 5))
    for t in range(T):
        for i in range(N):
            Q[t, i, 0], Q[t, i, 1], Q[t, i, 2] = q[t, i], dq[t, i], ddq[t, i]
            Q[t, i, 3], Q[t, i, 4] = d3q[t, i], d4q[t, i]
    e = np.empty((T, N, 3))
    tau_e_samples(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, 2, e)
    for t in range(T):
        for i in range(N):
            tau[t, i] = _motor(B[i], F[i], K[i], ks[i], q[t, i], dq[t, i], ddq[t, i],
                               e[t, i, 0], e[t, i, 1], e[t, i, 2])[3]             # (42)-(43)

