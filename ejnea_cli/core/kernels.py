"""The compiled kernels: EJNEA (seed Sec. III) batched over samples, the motor side, the
CRBA and LDL^T, the control step and the plant (seed Sec. IV).

These are the functions numba compiles.  `compiled` hands them out (ahead of time when
the package is installed, else just in time); `engine` and `control` are their array API.
Every kernel takes the robot's `Model` whole (see `model`) and trusts its inputs: shapes
are checked once, where arrays come in.

How EJNEA is written
--------------------
The seed's (17)-(41) are the rigid Newton-Euler recursion and its first and second time
derivatives.  Here every quantity is carried as its *derivative sequence*
x = (x, x', x'', ...) of K orders (component-wise derivatives in the moving frame), and
each statement of the rigid recursion is applied to whole sequences, products by the
Leibniz rule (a b)^(k) = sum_j C(k, j) a^(j) b^(k-j).  So one statement is one equation
of the seed together with its derivatives: K = 1 is the rigid RNEA (tau_e, EJNEA_2^*),
K = 2 adds tau_e' (EJNEA_3^*), K = 3 adds tau_e'' (EJNEA).

Frames (Pinocchio's convention, body 0 the base): body i moves with joint frame i, whose
placement in body i-1 is (R_tree_i, p_tree_i) followed by the joint's motion along z:

    E_i = Rz(theta_i)^T R_tree_i^T     rotation from body i-1 to body i
    r_i = p_tree_i + d_i R_tree_i z    origin of body i in body i-1

theta_i = q_i, d_i = 0 for a revolute joint; theta_i = 0, d_i = q_i for a prismatic one.
Gravity enters as the base's acceleration a_0 = -g.

Glossary (seed symbol: name here, each a derivative sequence of body i):
    omega_i, gamma_i, nu_i, varsigma_i   w[i] = (omega, gamma, nu), al[i] = (gamma, nu, varsigma)
    a_i, j_i, s_i                        a[i]      linear acceleration, jerk, snap of the origin
    a_ci, j_ci, s_ci                     the CoM's, scaled by m_i into F[i]
    F_i, N_i                             F[i], Nm[i]   force and moment of the body's motion
    f_i, n_i                             f[i], n[i]    wrench on body i from body i-1

Equations and where they are (the table `EQUATIONS` below lists them all):
    (17)-(20)  w_i  = E_i w_{i-1} + theta_i' z;  al_i = E_i al_{i-1} + theta_i'' z
                      + (E_i w_{i-1}) x theta_i' z                       `_forward_step`
    (21), (23), (25)  a_i = E_i [a_{i-1} + al_{i-1} x r_i + w_{i-1} x (w_{i-1} x r_i)]
                      + d_i'' z + 2 w_i x d_i' z                         `_forward_step`
    (22), (24), (26)  a_ci = a_i + al_i x p_ci + w_i x (w_i x p_ci)      `_forward_step`
    (27)-(29)  F_i = m_i a_ci                                            `_forward_step`
    (30)-(32)  N_i = I_i al_i + w_i x (I_i w_i)                          `_forward_step`
    (33)-(35)  f_i = E_{i+1}^T f_{i+1} + F_i                             `_backward_step`
    (36)-(38)  n_i = E_{i+1}^T n_{i+1} + r_{i+1} x E_{i+1}^T f_{i+1} + p_ci x F_i + N_i
    (39)-(41)  tau_e,i = n_i . z (revolute) | f_i . z (prismatic)        `_backward_step`
    (42)-(43)  theta_m'' = q'' + phi'';  tau = B theta_m'' + F theta_m' + tau_e   `_motor`
    (44)       tau_d = EJNEA(q_d, ..., q_d'''')                          `ejnea_kernel`
    (45)-(52)  the control step                                          `_fl_torque`

(22) is read as corrected in the seed's errata (the transcription mixes in the jerk
terms of (23)).  The seed's derived equations (19)-(20), (23)-(26), (28)-(29), (31)-(32),
(34)-(35), (37)-(38), (40)-(41) are the orders k > 0 of the statements above; the
derivatives of E_i come from those of cos(theta_i) and sin(theta_i).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .cores import LANES
from .model import PRISMATIC

# Where each of the seed's equations is computed: number -> (function, what).
EQUATIONS = {
    17: ("_forward_step", "angular velocity w_i = E_i w_{i-1} + theta_i' z"),
    18: ("_forward_step", "angular acceleration al_i (order 0 of al; order 1 of w)"),
    19: ("_forward_step", "angular jerk: order 1 of al, order 2 of w"),
    20: ("_forward_step", "angular snap: order 2 of al"),
    21: ("_forward_step", "linear acceleration a_i (order 0 of a)"),
    22: ("_forward_step", "CoM acceleration a_ci (order 0 of F / m_i), as corrected"),
    23: ("_forward_step", "linear jerk: order 1 of a"),
    24: ("_forward_step", "CoM jerk: order 1 of F / m_i"),
    25: ("_forward_step", "linear snap: order 2 of a"),
    26: ("_forward_step", "CoM snap: order 2 of F / m_i"),
    27: ("_forward_step", "F_i = m_i a_ci (order 0 of F)"),
    28: ("_forward_step", "F_i': order 1 of F"),
    29: ("_forward_step", "F_i'': order 2 of F"),
    30: ("_forward_step", "N_i = I_i al_i + w_i x (I_i w_i) (order 0 of Nm)"),
    31: ("_forward_step", "N_i': order 1 of Nm"),
    32: ("_forward_step", "N_i'': order 2 of Nm"),
    33: ("_backward_step", "f_i = E_{i+1}^T f_{i+1} + F_i (order 0 of f)"),
    34: ("_backward_step", "f_i': order 1 of f"),
    35: ("_backward_step", "f_i'': order 2 of f"),
    36: ("_backward_step", "n_i = E^T n_{i+1} + r_{i+1} x E^T f_{i+1} + p_ci x F_i + N_i"),
    37: ("_backward_step", "n_i': order 1 of n"),
    38: ("_backward_step", "n_i'': order 2 of n"),
    39: ("_backward_step", "tau_e,i = z . n_i | z . f_i (order 0)"),
    40: ("_backward_step", "tau_e,i': order 1"),
    41: ("_backward_step", "tau_e,i'': order 2"),
    42: ("_motor", "theta_m'' = q'' + phi''  (phi'' = tau_e'' / K for a linear spring)"),
    43: ("_motor", "tau = B theta_m'' + F theta_m' + tau_e"),
    44: ("ejnea_kernel", "tau_d = EJNEA(q_d, q_d', q_d'', q_d''', q_d'''')"),
    45: ("_fl_torque", "tau = EJNEA(q, q', q'', q''', v)"),
    46: ("_link_acc_jerk", "A = M(q) by the CRBA, factored A = L D L^T"),
    47: ("_link_acc_jerk", "b1 = tau_e - n(q, q')"),
    48: ("_link_acc_jerk", "b2 = tau_e' - (M' q' + n')"),
    49: ("_link_acc_jerk", "A q'' = b1"),
    50: ("_link_acc_jerk", "A q''' = b2"),
    51: ("_link_acc_jerk", "b1 = tau_e - EJNEA_2^*(q, q', 0)"),
    52: ("_link_acc_jerk", "b2 = tau_e' - EJNEA_3^*(q, q', q'', 0)"),
}

STRETCH = 4 * LANES   # samples that ejnea_kernel takes through the recursion at a time


class Body(NamedTuple):
    """The derivative sequences of one body, views of a block's work array: each
    (K, 3, lanes), order k = derivative k."""
    w: np.ndarray       # angular velocity omega (17)-(19)
    al: np.ndarray      # angular acceleration gamma (18)-(20)
    a: np.ndarray       # linear acceleration of the origin (21), (23), (25)
    F: np.ndarray       # m a_c (27)-(29)
    Nm: np.ndarray      # I al + w x (I w) (30)-(32)
    r: np.ndarray       # r_i, origin of this body in its parent (moves if prismatic)
    f: np.ndarray       # force on this body from its parent (33)-(35)
    n: np.ndarray       # moment on this body from its parent, about its origin (36)-(38)
    t1: np.ndarray      # scratch
    t2: np.ndarray      # scratch


# The work array of a block is (N+1, len(Body), K, 3, lanes): body 0 is the base.  Its
# shape is a compile-time constant apart from N, so the distance between any two
# sequences a helper touches is a constant: the compiler then knows they do not overlap
# and vectorises over the lanes without run-time checks.
SEQUENCES = len(Body._fields)

_BINOM = np.array([[1.0, 0.0, 0.0, 0.0],
                   [1.0, 1.0, 0.0, 0.0],
                   [1.0, 2.0, 1.0, 0.0],
                   [1.0, 3.0, 3.0, 1.0]])


# ---- the joint transform, written once ------------------------------------------------
# x in body i-1 is E x in body i, E = Rz(theta)^T R_tree^T.  EJNEA applies it to
# derivative sequences (Leibniz over the derivatives of cos, sin theta), the CRBA to the
# blocks of its 6x6 motion transform.

@njit(cache=True, forceinline=True)
def _tree_t(R, x0, x1, x2):
    """R_tree^T x."""
    return (R[0, 0] * x0 + R[1, 0] * x1 + R[2, 0] * x2,
            R[0, 1] * x0 + R[1, 1] * x1 + R[2, 1] * x2,
            R[0, 2] * x0 + R[1, 2] * x1 + R[2, 2] * x2)


@njit(cache=True, forceinline=True)
def _tree(R, x0, x1, x2):
    """R_tree x."""
    return (R[0, 0] * x0 + R[0, 1] * x1 + R[0, 2] * x2,
            R[1, 0] * x0 + R[1, 1] * x1 + R[1, 2] * x2,
            R[2, 0] * x0 + R[2, 1] * x1 + R[2, 2] * x2)


@njit(cache=True, forceinline=True)
def _rz_t(c, s, y0, y1):
    """The x, y components of Rz(theta)^T y, c = cos theta, s = sin theta (or, in a
    Leibniz sum, their derivatives)."""
    return c * y0 + s * y1, c * y1 - s * y0


@njit(cache=True, forceinline=True)
def _rz(c, s, y0, y1):
    """The x, y components of Rz(theta) y."""
    return c * y0 - s * y1, s * y0 + c * y1


# ---- operations on derivative sequences (K orders, L lanes) ---------------------------

@njit(cache=True, inline="always")
def _to_child(R, cs, x, out, K, L):
    """out = E x, E = Rz(theta)^T R^T; cs (2, K, lanes): cos theta, sin theta and their
    derivatives."""
    for l in range(L):
        for k in range(K):
            o0 = o1 = 0.0
            for m in range(k + 1):                    # (Rz^T)^(k-m) (R^T x)^(m)
                y0, y1, _y2 = _tree_t(R, x[m, 0, l], x[m, 1, l], x[m, 2, l])
                b = _BINOM[k, m]
                z0, z1 = _rz_t(cs[0, k - m, l], cs[1, k - m, l], y0, y1)
                o0 += b * z0
                o1 += b * z1
            out[k, 0, l] = o0
            out[k, 1, l] = o1
            out[k, 2, l] = R[0, 2] * x[k, 0, l] + R[1, 2] * x[k, 1, l] + R[2, 2] * x[k, 2, l]


@njit(cache=True, inline="always")
def _to_parent(R, cs, x, out, K, L):
    """out = E^T x = R Rz(theta) x."""
    for l in range(L):
        for k in range(K):
            y0 = y1 = 0.0
            for j in range(k + 1):                    # (Rz x)^(k) by Leibniz
                b = _BINOM[k, j]
                z0, z1 = _rz(cs[0, j, l], cs[1, j, l], x[k - j, 0, l], x[k - j, 1, l])
                y0 += b * z0
                y1 += b * z1
            out[k, 0, l], out[k, 1, l], out[k, 2, l] = _tree(R, y0, y1, x[k, 2, l])


@njit(cache=True, inline="always")
def _cross(a, b, out, K, L):
    """out += a x b (Leibniz)."""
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
    """out += sign * a x c, c a constant vector (sign = -1: out += c x a)."""
    c0, c1, c2 = sign * c[0], sign * c[1], sign * c[2]
    for l in range(L):
        for k in range(K):
            a0, a1, a2 = a[k, 0, l], a[k, 1, l], a[k, 2, l]
            out[k, 0, l] += a1 * c2 - a2 * c1
            out[k, 1, l] += a2 * c0 - a0 * c2
            out[k, 2, l] += a0 * c1 - a1 * c0


@njit(cache=True, inline="always")
def _cross_z(a, rate, scale, out, K, L):
    """out += scale * a x (rate z), rate (K+, lanes) a joint rate sequence (Leibniz)."""
    for l in range(L):
        for k in range(K):
            for j in range(k + 1):
                b = scale * _BINOM[k, j] * rate[k - j, l]
                out[k, 0, l] += b * a[j, 1, l]
                out[k, 1, l] -= b * a[j, 0, l]


@njit(cache=True, forceinline=True)
def _add_z(out, rate, K, L):
    """out += rate z."""
    for l in range(L):
        for k in range(K):
            out[k, 2, l] += rate[k, l]


@njit(cache=True, forceinline=True)
def _times(I, x, out, K, L):
    """out = I x, I a constant 3x3."""
    for l in range(L):
        for k in range(K):
            out[k, 0, l], out[k, 1, l], out[k, 2, l] = _tree(I, x[k, 0, l], x[k, 1, l], x[k, 2, l])


@njit(cache=True, forceinline=True)
def _scale(x, m, K, L):
    """x = m x."""
    for l in range(L):
        for k in range(K):
            for e in range(3):
                x[k, e, l] *= m


@njit(cache=True, forceinline=True)
def _copy(x, out, K, L):
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] = x[k, e, l]


@njit(cache=True, forceinline=True)
def _add(x, out, K, L):
    """out += x."""
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] += x[k, e, l]


@njit(cache=True, forceinline=True)
def _constant(out, v, K, L):
    """out = (v, 0, 0, ...), the sequence of a constant vector."""
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] = v[e] if k == 0 else 0.0


@njit(cache=True, forceinline=True)
def _zero(out, K, L):
    for l in range(L):
        for k in range(K):
            for e in range(3):
                out[k, e, l] = 0.0


@njit(cache=True, forceinline=True)
def _body(S, i):
    return Body(S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5], S[i, 6], S[i, 7],
                S[i, 8], S[i, 9])


# ---- EJNEA: the forward and the backward step of one body -----------------------------

@njit(cache=True, inline="always")
def _joint_motion(prismatic, Q, lo, i, qd, cs, K, L):
    """theta^(k) (revolute) or d^(k) (prismatic) of joint i into qd (2, K+2, lanes), the
    other zero; cos theta, sin theta and their derivatives into cs (2, K, lanes)."""
    qd[:] = 0.0
    cs[:] = 0.0
    q = qd[1] if prismatic else qd[0]
    for k in range(K + 2):
        for l in range(L):
            q[k, l] = Q[lo + l, i, k]
    th, c, s = qd[0], cs[0], cs[1]
    for l in range(L):
        c[0, l], s[0, l] = np.cos(th[0, l]), np.sin(th[0, l])
    for k in range(K - 1):                          # c' = -s theta', s' = c theta'
        for j in range(k + 1):
            b = _BINOM[k, j]
            for l in range(L):
                c[k + 1, l] -= b * th[k - j + 1, l] * s[j, l]
                s[k + 1, l] += b * th[k - j + 1, l] * c[j, l]


@njit(cache=True, inline="always")
def _forward_step(model, i, p, b, th, d, cs, K, L):
    """Body b = i+1 (joint i) from its parent p: (17)-(32).  th, d (K+2, lanes): theta
    and d of the joint and their derivatives."""
    R, m, c, I = model.R_tree[i], model.mass[i], model.com[i], model.inertia[i]
    prismatic = model.jtype[i] == PRISMATIC
    # the parent's side of (21): t2 = a_{i-1} + al_{i-1} x r_i + w_{i-1} x (w_{i-1} x r_i)
    _zero(b.t1, K, L)
    _copy(p.a, b.t2, K, L)
    if prismatic:                                   # r_i = p_tree + d_i R_tree z moves
        for e in range(3):
            for l in range(L):
                for k in range(K):
                    b.r[k, e, l] = R[e, 2] * d[k, l] + (model.p_tree[i, e] if k == 0 else 0.0)
        _cross(p.w, b.r, b.t1, K, L)                              # w x r
        _cross(p.al, b.r, b.t2, K, L)                             # + al x r
    else:
        _cross_c(p.w, model.p_tree[i], b.t1, K, L, 1.0)
        _cross_c(p.al, model.p_tree[i], b.t2, K, L, 1.0)
    _cross(p.w, b.t1, b.t2, K, L)                                 # + w x (w x r)
    _to_child(R, cs, p.w, b.w, K, L); _add_z(b.w, th[1:], K, L)                 # (17)-(19)
    _to_child(R, cs, p.al, b.al, K, L); _add_z(b.al, th[2:], K, L)              # (18)-(20)
    _cross_z(b.w, th[1:], 1.0, b.al, K, L)     # + (E w_{i-1}) x theta' z = w_i x theta' z
    _to_child(R, cs, b.t2, b.a, K, L); _add_z(b.a, d[2:], K, L)                 # (21)
    _cross_z(b.w, d[1:], 2.0, b.a, K, L)                          # + 2 w_i x d' z (23, 25)
    # (22), (24), (26): a_c = a + al x p_c + w x (w x p_c), then F = m a_c (27)-(29)
    _zero(b.t1, K, L)
    _cross_c(b.w, c, b.t1, K, L, 1.0)                             # w x p_c
    _copy(b.a, b.F, K, L)
    _cross_c(b.al, c, b.F, K, L, 1.0)
    _cross(b.w, b.t1, b.F, K, L)
    _scale(b.F, m, K, L)                                                        # (27)-(29)
    _times(I, b.al, b.Nm, K, L); _times(I, b.w, b.t1, K, L)
    _cross(b.w, b.t1, b.Nm, K, L)                                               # (30)-(32)


@njit(cache=True, inline="always")
def _backward_step(model, i, b, child, cs_child, f_tip, n_tip, out_tau, K, L):
    """The wrench on body b = i+1 (joint i) from its parent, (33)-(38), and the joint's
    tau_e and derivatives (39)-(41) into out_tau (K, lanes).  child: body i+2 (None at
    the tip, where f_{N+1}, n_{N+1} are the wrench the tip exerts, in frame N)."""
    N = model.jtype.shape[0]
    c = model.com[i]
    if i == N - 1:
        _constant(b.f, f_tip, K, L)
        _constant(b.n, n_tip, K, L)
    else:
        R = model.R_tree[i + 1]
        _to_parent(R, cs_child, child.f, b.f, K, L)                # E^T f_{i+1}
        _to_parent(R, cs_child, child.n, b.n, K, L)                # E^T n_{i+1}
        if model.jtype[i + 1] == PRISMATIC:
            _cross(child.r, b.f, b.n, K, L)                        # + r_{i+1} x E^T f_{i+1}
        else:
            _cross_c(b.f, model.p_tree[i + 1], b.n, K, L, -1.0)
    _add(b.F, b.f, K, L)                                                        # (33)-(35)
    _add(b.Nm, b.n, K, L)
    _cross_c(b.F, c, b.n, K, L, -1.0)                              # + p_c x F   (36)-(38)
    side = b.f if model.jtype[i] == PRISMATIC else b.n
    for k in range(K):
        for l in range(L):
            out_tau[k, l] = side[k, 2, l]                                       # (39)-(41)


@njit(cache=True)
def _blocks(model, wrench, Q, K, lanes, out):
    """tau_e and its derivatives up to order K-1 for every sample of Q (T, N, K+2: q and
    its derivatives) into out (T, N, K), in blocks of `lanes` samples.  K and lanes are
    compile-time constants (numba compiles one version of each), so the work arrays
    have constant strides."""
    T, N = Q.shape[0], Q.shape[1]
    S = np.empty((N + 1, SEQUENCES, K, 3, lanes))      # the bodies' sequences, 0 the base
    QD = np.empty((N, 2, K + 2, lanes))                # theta, d of each joint
    CS = np.empty((N, 2, K, lanes))                    # cos, sin theta of each joint
    tau = np.empty((K, lanes))
    f_tip, n_tip, minus_g = wrench[:3], wrench[3:], -model.gravity
    base = _body(S, 0)
    for lo in range(0, T, lanes):
        L = 1 if lanes == 1 else min(lanes, T - lo)      # one lane: a constant, no loops
        _zero(base.w, K, L)
        _zero(base.al, K, L)
        _constant(base.a, minus_g, K, L)                                 # a_0 = -g
        for i in range(N):
            _joint_motion(model.jtype[i] == PRISMATIC, Q, lo, i, QD[i], CS[i], K, L)
        for i in range(N):                                # forward, base to tip
            _forward_step(model, i, _body(S, i), _body(S, i + 1), QD[i, 0], QD[i, 1], CS[i],
                          K, L)
        for i in range(N - 1, -1, -1):                    # backward, tip to base
            j = min(i + 2, N)                             # the child (unused at the tip)
            _backward_step(model, i, _body(S, i + 1), _body(S, j), CS[min(i + 1, N - 1)],
                           f_tip, n_tip, tau, K, L)
            for k in range(K):
                for l in range(L):
                    out[lo + l, i, k] = tau[k, l]


@njit(cache=True)
def _by_order(model, wrench, Q, P, lanes, out):
    """`_blocks` with the order P as a constant: each order is compiled on its own, its
    Leibniz sums unrolled.  `lanes` is a constant of the caller's."""
    if P == 2:
        _blocks(model, wrench, Q, 3, lanes, out)
    elif P == 1:
        _blocks(model, wrench, Q, 2, lanes, out)
    else:
        _blocks(model, wrench, Q, 1, lanes, out)


@njit(cache=True, nogil=True)
def tau_e_kernel(model, wrench, Q, P, out):
    """tau_e and its derivatives 0..P for every sample: Q (T, N, P+3) holds q^(0..P+2),
    out (T, N, P+1).  wrench: (f, n) the tip exerts on the environment, in joint frame N
    about its origin.  Releases the GIL: threads run it on parts of a batch."""
    _by_order(model, wrench, Q, P, LANES, out)


@njit(cache=True)
def tau_e_samples(model, wrench, Q, P, out):
    """The same, one sample at a time (a controller's call): blocks of one lane, so the
    work array is small and no lane is idle."""
    _by_order(model, wrench, Q, P, 1, out)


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
def _motor(model, i, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """theta_m, theta_m', theta_m'' (9, 42), tau (10, 43) and phi of joint i."""
    phi, dphi, ddphi = _deflection(model.K[i], model.spring[i], tau_e, dtau_e, ddtau_e)
    dtheta_m = dq + dphi
    ddtheta_m = ddq + ddphi                                                     # (42)
    tau = model.B[i] * ddtheta_m + model.F[i] * dtheta_m + tau_e                # (43)
    return q + phi, dtheta_m, ddtheta_m, tau, phi


@njit(cache=True, nogil=True)
def motor_kernel(model, q, dq, ddq, tau_e, dtau_e, ddtau_e, out):
    """out[0..4] = theta_m, theta_m', theta_m'', tau, phi for (T, N) series."""
    T, N = q.shape
    for t in range(T):
        for i in range(N):
            th, dth, ddth, tau, phi = _motor(model, i, q[t, i], dq[t, i], ddq[t, i],
                                             tau_e[t, i], dtau_e[t, i], ddtau_e[t, i])
            out[0, t, i], out[1, t, i], out[2, t, i], out[3, t, i] = th, dth, ddth, tau
            out[4, t, i] = phi


@njit(cache=True, nogil=True)
def spring_kernel(model, phi, out):
    """out = psi(phi) = K phi + k3 phi^3 + ... for deflections phi (T, N)."""
    T, N = phi.shape
    for t in range(T):
        for i in range(N):
            out[t, i] = _spring(model.K[i], model.spring[i], phi[t, i])[0]


@njit(cache=True, nogil=True)
def ejnea_kernel(model, wrench, q, dq, ddq, d3q, d4q, tau):
    """(44): tau_d for the link motion q, q', .., q'''' (T, N each) in one compiled call,
    STRETCH samples at a time (their recursion inputs and outputs stay in the cache); a
    single sample (T = 1) goes through blocks of one lane.  Returns -1, or the index
    0..4 of an input that holds a value that is not finite (tau is then not
    computed)."""
    T, N = q.shape
    for t in range(T):
        for i in range(N):
            for k, x in enumerate((q, dq, ddq, d3q, d4q)):
                if not np.isfinite(x[t, i]):
                    return k
    Q = np.empty((min(T, STRETCH), N, 5))
    e = np.empty((min(T, STRETCH), N, 3))
    for lo in range(0, T, STRETCH):
        n = min(STRETCH, T - lo)
        for t in range(n):
            for i in range(N):
                Q[t, i, 0], Q[t, i, 1], Q[t, i, 2] = q[lo + t, i], dq[lo + t, i], ddq[lo + t, i]
                Q[t, i, 3], Q[t, i, 4] = d3q[lo + t, i], d4q[lo + t, i]
        if T == 1:
            _blocks(model, wrench, Q, 3, 1, e)
        else:
            _blocks(model, wrench, Q[:n], 3, LANES, e[:n])
        for t in range(n):
            for i in range(N):
                tau[lo + t, i] = _motor(model, i, q[lo + t, i], dq[lo + t, i], ddq[lo + t, i],
                                        e[t, i, 0], e[t, i, 1], e[t, i, 2])[3]  # (42)-(43)
    return -1
