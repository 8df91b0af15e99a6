"""The compiled kernels of the engine: the EJNEA recursion (seed Sec. III), batched over
samples, and the motor side.

These are the functions numba compiles; `engine` is their Python API.  The same source
is compiled in two ways (see `aot`): ahead of time when the package is installed (the
extension module `ejnea_cli._aot`, which loads without numba), and by numba just in time
(cached on disk) for batches spread over threads (that build releases the GIL) and
wherever the extension is absent.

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

import numpy as np
from numba import njit

from .model import PRISMATIC

_BINOM = np.array([[1.0, 0.0, 0.0, 0.0],
                   [1.0, 1.0, 0.0, 0.0],
                   [1.0, 2.0, 1.0, 0.0],
                   [1.0, 3.0, 3.0, 1.0]])
LANES = 16   # samples processed side by side: every helper loops over them (SIMD)
STRETCH = 4 * LANES   # samples that ejnea_kernel takes through the recursion at a time

# The work array of a block, S[j, slot] = one derivative sequence (K, 3, lanes) of body j
# (j = 0 the base, j = N the tip): w, al, a (17)-(21); F, N (27), (30); r_j; a scratch
# sequence.  The backward pass reuses the slots that the forward pass no longer needs:
# f, n (33)-(36) take the places of w, al, and its second scratch sequence that of a.
# Its shape is a compile-time constant apart from N, so the distance between any two
# sequences a helper touches is a constant: the compiler then knows they do not overlap
# and vectorises over the lanes without run-time checks.  The helpers below are inlined
# into `_blocks`: the Leibniz sums by numba (their unrolled sums vectorise best that
# way), the plain maps by LLVM (forceinline; cheaper to compile).
SLOTS = 7
W, AL, A, FC, NC, R, T1 = range(SLOTS)
FJ, NJ, T2 = W, AL, A              # the backward pass's f, n and scratch


@njit(cache=True, inline="always")
def _cross(a, b, out, K, L):
    """out^(k) += (a x b)^(k) = sum_j C(k, j) a^(j) x b^(k-j)   (Leibniz)."""
    for l in range(L):
        for k in range(K):
            s0 = s1 = s2 = 0.0
            for j in range(k + 1):
                c = _BINOM[k, j]
                m = k - j
                s0 += c * (a[j, 1, l] * b[m, 2, l] - a[j, 2, l] * b[m, 1, l])
                s1 += c * (a[j, 2, l] * b[m, 0, l] - a[j, 0, l] * b[m, 2, l])
                s2 += c * (a[j, 0, l] * b[m, 1, l] - a[j, 1, l] * b[m, 0, l])
            out[k, 0, l] += s0
            out[k, 1, l] += s1
            out[k, 2, l] += s2


@njit(cache=True, inline="always")
def _cross_c(a, c, out, K, L, sign):
    """out^(k) += sign * a^(k) x c, c a constant vector (sign = -1: c x a^(k))."""
    c0, c1, c2 = sign * c[0], sign * c[1], sign * c[2]
    for l in range(L):
        for k in range(K):
            a0, a1, a2 = a[k, 0, l], a[k, 1, l], a[k, 2, l]
            out[k, 0, l] += a1 * c2 - a2 * c1
            out[k, 1, l] += a2 * c0 - a0 * c2
            out[k, 2, l] += a0 * c1 - a1 * c0


@njit(cache=True, forceinline=True)
def _matrix(M):
    return M[0, 0], M[0, 1], M[0, 2], M[1, 0], M[1, 1], M[1, 2], M[2, 0], M[2, 1], M[2, 2]


@njit(cache=True, inline="always")
def _to_child(R, c, s, x, out, K, L):
    """out^(k) = (E x)^(k), E = Rz(theta)^T R^T; c, s (K, lanes): derivatives of cos,
    sin theta."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _matrix(R)
    for l in range(L):
        for k in range(K):
            o0 = o1 = 0.0
            for m in range(k + 1):                    # (Rz^T)^(k-m) (R^T x)^(m)
                x0, x1, x2 = x[m, 0, l], x[m, 1, l], x[m, 2, l]
                y0 = r00 * x0 + r10 * x1 + r20 * x2
                y1 = r01 * x0 + r11 * x1 + r21 * x2
                b = _BINOM[k, m]
                o0 += b * (c[k - m, l] * y0 + s[k - m, l] * y1)
                o1 += b * (c[k - m, l] * y1 - s[k - m, l] * y0)
            out[k, 0, l] = o0
            out[k, 1, l] = o1
            out[k, 2, l] = r02 * x[k, 0, l] + r12 * x[k, 1, l] + r22 * x[k, 2, l]


@njit(cache=True, inline="always")
def _to_parent(R, c, s, x, out, K, L):
    """out^(k) = (E^T x)^(k), E^T = R Rz(theta)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _matrix(R)
    for l in range(L):
        for k in range(K):
            y0 = y1 = 0.0
            for j in range(k + 1):                    # (Rz x)^(k) by Leibniz
                b = _BINOM[k, j]
                m = k - j
                y0 += b * (c[j, l] * x[m, 0, l] - s[j, l] * x[m, 1, l])
                y1 += b * (s[j, l] * x[m, 0, l] + c[j, l] * x[m, 1, l])
            y2 = x[k, 2, l]
            out[k, 0, l] = r00 * y0 + r01 * y1 + r02 * y2
            out[k, 1, l] = r10 * y0 + r11 * y1 + r12 * y2
            out[k, 2, l] = r20 * y0 + r21 * y1 + r22 * y2


@njit(cache=True, forceinline=True)
def _inertia_times(I, x, out, K, L):
    """out^(k) = I x^(k), I a constant 3x3."""
    i00, i01, i02, i10, i11, i12, i20, i21, i22 = _matrix(I)
    for l in range(L):
        for k in range(K):
            x0, x1, x2 = x[k, 0, l], x[k, 1, l], x[k, 2, l]
            out[k, 0, l] = i00 * x0 + i01 * x1 + i02 * x2
            out[k, 1, l] = i10 * x0 + i11 * x1 + i12 * x2
            out[k, 2, l] = i20 * x0 + i21 * x1 + i22 * x2


@njit(cache=True, forceinline=True)
def _add(a, b, out, K, L, scale):
    """out^(k) = a^(k) + scale * b^(k)."""
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] = a[k, e, l] + scale * b[k, e, l]


@njit(cache=True, forceinline=True)
def _set(out, v, K, L):
    """out^(0) = v, out^(k) = 0 for k > 0 (a constant vector)."""
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] = v[e] if k == 0 else 0.0


@njit(cache=True)
def _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, K, lanes, out):
    """tau_e^(0..K-1) for every sample of Q (T, N, K+2) into out (T, N, K), in blocks of
    `lanes` samples.  K and lanes are compile-time constants (numba compiles one version
    for each), so the work arrays have constant strides.  S: the work array; QD (N, 2, K+2,
    lanes): theta^(k) (revolute q^(k), else 0) and d^(k) (prismatic q^(k), else 0); CS
    (N, 2, K, lanes): cos(theta)^(k), sin(theta)^(k)."""
    T, N = Q.shape[0], Q.shape[1]
    S = np.empty((N + 1, SLOTS, K, 3, lanes))
    QD = np.empty((N, 2, K + 2, lanes))
    CS = np.empty((N, 2, K, lanes))
    zero, minus_g = np.zeros(3), -gravity
    f_tip, n_tip = wrench_tip[:3], wrench_tip[3:]
    for lo in range(0, T, lanes):
        L = 1 if lanes == 1 else min(lanes, T - lo)      # one lane: a constant, no loops
        _set(S[0, W], zero, K, L)
        _set(S[0, AL], zero, K, L)
        _set(S[0, A], minus_g, K, L)                                         # a_0 = -g
        for i in range(N):
            QD[i] = 0.0
            CS[i] = 0.0
            q = QD[i, 1] if jtype[i] == PRISMATIC else QD[i, 0]
            for k in range(K + 2):
                for l in range(L):
                    q[k, l] = Q[lo + l, i, k]
            th, c, s = QD[i, 0], CS[i, 0], CS[i, 1]
            for l in range(L):
                c[0, l], s[0, l] = np.cos(th[0, l]), np.sin(th[0, l])
            for k in range(K - 1):                        # c' = -s theta', s' = c theta'
                for j in range(k + 1):
                    b = _BINOM[k, j]
                    for l in range(L):
                        c[k + 1, l] -= b * th[k - j + 1, l] * s[j, l]
                        s[k + 1, l] += b * th[k - j + 1, l] * c[j, l]
        # ---- forward recursion, base to tip: (17)-(26) ---------------------------------
        for i in range(N):
            th, dd, c, s = QD[i, 0], QD[i, 1], CS[i, 0], CS[i, 1]
            w, al, acc = S[i, W], S[i, AL], S[i, A]                       # body i-1
            w1, al1, acc1 = S[i + 1, W], S[i + 1, AL], S[i + 1, A]        # body i
            r, t1 = S[i, R], S[i, T1]
            t2 = acc                # a_{i-1} is needed no more: the scratch in its place
            ew = t1                 # E w_{i-1}, once t1 is free
            # parent side of (21): a + al x r + w x (w x r), in body i-1
            _set(t1, zero, K, L)
            if jtype[i] == PRISMATIC:                     # r_i = p_tree + d_i R_tree z moves
                for e in range(3):
                    rz, pe = R_tree[i, e, 2], p_tree[i, e]
                    for l in range(L):
                        for k in range(K):
                            r[k, e, l] = rz * dd[k, l] + (pe if k == 0 else 0.0)
                _cross(w, r, t1, K, L)
                _cross(al, r, t2, K, L)
            else:
                _cross_c(w, p_tree[i], t1, K, L, 1.0)
                _cross_c(al, p_tree[i], t2, K, L, 1.0)
            _cross(w, t1, t2, K, L)
            _to_child(R_tree[i], c, s, t2, acc1, K, L)
            _to_child(R_tree[i], c, s, w, ew, K, L)
            _to_child(R_tree[i], c, s, al, al1, K, L)
            _add(ew, ew, w1, K, L, 0.0)
            for l in range(L):
                for k in range(K):
                    w1[k, 2, l] += th[k + 1, l]                               # (17)
                    al1[k, 2, l] += th[k + 2, l]                              # (18)
                    acc1[k, 2, l] += dd[k + 2, l]                             # (21)
                    for j in range(k + 1):
                        b = _BINOM[k, j]
                        bt, bd = b * th[k - j + 1, l], 2.0 * b * dd[k - j + 1, l]
                        al1[k, 0, l] += bt * ew[j, 1, l]                      # (E w) x theta' z
                        al1[k, 1, l] -= bt * ew[j, 0, l]
                        acc1[k, 0, l] += bd * w1[j, 1, l]                     # 2 w x d' z
                        acc1[k, 1, l] -= bd * w1[j, 0, l]
            # (22) CoM acceleration, (27)-(29) force, (30)-(32) moment
            _set(t1, zero, K, L)
            _cross_c(w1, com[i], t1, K, L, 1.0)
            _add(acc1, acc1, t2, K, L, 0.0)
            _cross_c(al1, com[i], t2, K, L, 1.0)
            _cross(w1, t1, t2, K, L)
            _add(t2, t2, S[i, FC], K, L, mass[i] - 1.0)                      # F = m a_c
            _inertia_times(inertia[i], al1, S[i, NC], K, L)
            _inertia_times(inertia[i], w1, t1, K, L)
            _cross(w1, t1, S[i, NC], K, L)
        # ---- backward recursion, tip to base: (33)-(41) --------------------------------
        _set(S[N, FJ], f_tip, K, L)                   # in place of the tip's w, al
        _set(S[N, NJ], n_tip, K, L)
        for i in range(N - 1, -1, -1):
            t1, t2 = S[i, T1], S[i, T2]                   # E_{i+1}^T f_{i+1}, ... n_{i+1}
            if i == N - 1:
                _add(S[N, FJ], S[N, FJ], t1, K, L, 0.0)
                _add(S[N, NJ], S[N, NJ], t2, K, L, 0.0)
            else:
                c, s = CS[i + 1, 0], CS[i + 1, 1]
                _to_parent(R_tree[i + 1], c, s, S[i + 1, FJ], t1, K, L)
                _to_parent(R_tree[i + 1], c, s, S[i + 1, NJ], t2, K, L)
                if jtype[i + 1] == PRISMATIC:
                    _cross(S[i + 1, R], t1, t2, K, L)
                else:
                    _cross_c(t1, p_tree[i + 1], t2, K, L, -1.0)
            _add(t1, S[i, FC], S[i, FJ], K, L, 1.0)                          # (33)-(35)
            _add(t2, S[i, NC], S[i, NJ], K, L, 1.0)                          # (36)-(38)
            _cross_c(S[i, FC], com[i], S[i, NJ], K, L, -1.0)                 # + p_ci x F_i
            side = S[i, FJ] if jtype[i] == PRISMATIC else S[i, NJ]
            for k in range(K):
                for l in range(L):
                    out[lo + l, i, k] = side[k, 2, l]                         # (39)-(41)


@njit(cache=True)
def _by_order(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, lanes, out):
    """`_blocks` with the order P as a constant: each order is compiled on its own, its
    Leibniz sums unrolled.  `lanes` is a constant of the caller's."""
    if P == 2:
        _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, 3, lanes, out)
    elif P == 1:
        _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, 2, lanes, out)
    else:
        _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, 1, lanes, out)


@njit(cache=True, nogil=True)
def tau_e_kernel(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """Derivatives 0..P of tau_e for every sample.  Q: (T, N, P+3) with q^(0..P+2);
    out: (T, N, P+1).  wrench_tip: (f, n) the tip exerts on the environment, in joint
    frame N about its origin.  Releases the GIL: threads run it on parts of a batch."""
    _by_order(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, LANES, out)


@njit(cache=True)
def tau_e_samples(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """The same, one sample at a time (a controller's call): blocks of one lane, so the
    work array is small and no lane is idle."""
    _by_order(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, 1, out)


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


@njit(cache=True, nogil=True)
def ejnea_kernel(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, B, F, K, ks,
                 q, dq, ddq, d3q, d4q, tau):
    """(44): tau_d for the link motion q, q', .., q'''' (T, N each) in one compiled call,
    STRETCH samples at a time (their recursion inputs and outputs stay in the cache); a
    single sample (T = 1) goes through blocks of one lane."""
    T, N = q.shape
    Q = np.empty((min(T, STRETCH), N, 5))
    e = np.empty((min(T, STRETCH), N, 3))
    for lo in range(0, T, STRETCH):
        n = min(STRETCH, T - lo)
        for t in range(n):
            for i in range(N):
                Q[t, i, 0], Q[t, i, 1], Q[t, i, 2] = q[lo + t, i], dq[lo + t, i], ddq[lo + t, i]
                Q[t, i, 3], Q[t, i, 4] = d3q[lo + t, i], d4q[lo + t, i]
        if T == 1:
            _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, 3, 1, e)
        else:
            _blocks(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q[:n], 3,
                    LANES, e[:n])
        for t in range(n):
            for i in range(N):
                tau[lo + t, i] = _motor(B[i], F[i], K[i], ks[i], q[lo + t, i], dq[lo + t, i],
                                        ddq[lo + t, i], e[t, i, 0], e[t, i, 1],
                                        e[t, i, 2])[3]                          # (42)-(43)
