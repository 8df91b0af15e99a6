"""EJNEA: the Elastic Joints Newton-Euler Algorithm (seed Sec. III), batched over samples.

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
    a_ci = a_i + al_i x p_ci + w_i x (w_i x p_ci)                   (22, ERRATA)
    F_i  = m_i a_ci                                                        (27)
    N_i  = I_i al_i + w_i x (I_i w_i)                                      (30)
    f_i  = E_{i+1}^T f_{i+1} + F_i                                          (33)
    n_i  = E_{i+1}^T n_{i+1} + r_{i+1} x E_{i+1}^T f_{i+1} + p_ci x F_i + N_i   (36)
    tau_e,i = n_i . z (revolute) | f_i . z (prismatic)                     (39)

theta_i = q_i, d_i = 0 for a revolute joint; theta_i = 0, d_i = q_i for a
prismatic one; a_0 = -g (gravity as a base acceleration).  Their derivatives
(seed 19-20, 23-26, 28-29, 31-32, 34-35, 37-38, 40-41) follow by Leibniz; the
derivative of E_i comes from those of cos(theta_i) and sin(theta_i).

Shape rule: joint series are (T, N); a single sample may be passed as (N,) and
comes back as (N,).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .model import PRISMATIC, Robot

_BINOM = np.array([[1.0, 0.0, 0.0, 0.0],
                   [1.0, 1.0, 0.0, 0.0],
                   [1.0, 2.0, 1.0, 0.0],
                   [1.0, 3.0, 3.0, 1.0]])


@njit(cache=True)
def _cross(a, b, out, K, scale):
    """out^(k) += scale * (a x b)^(k), k < K (Leibniz)."""
    for k in range(K):
        for j in range(k + 1):
            c = scale * _BINOM[k, j]
            m = k - j
            out[k, 0] += c * (a[j, 1] * b[m, 2] - a[j, 2] * b[m, 1])
            out[k, 1] += c * (a[j, 2] * b[m, 0] - a[j, 0] * b[m, 2])
            out[k, 2] += c * (a[j, 0] * b[m, 1] - a[j, 1] * b[m, 0])


@njit(cache=True)
def _to_child(R, c, s, x, out, K):
    """out^(k) = (E x)^(k), E = Rz(theta)^T R^T, theta's cos/sin sequences c, s."""
    for k in range(K):
        out[k, 0] = out[k, 1] = out[k, 2] = 0.0
    for m in range(K):
        y0 = R[0, 0] * x[m, 0] + R[1, 0] * x[m, 1] + R[2, 0] * x[m, 2]
        y1 = R[0, 1] * x[m, 0] + R[1, 1] * x[m, 1] + R[2, 1] * x[m, 2]
        y2 = R[0, 2] * x[m, 0] + R[1, 2] * x[m, 1] + R[2, 2] * x[m, 2]
        out[m, 2] += y2
        for j in range(K - m):
            b = _BINOM[m + j, j]
            out[m + j, 0] += b * (c[j] * y0 + s[j] * y1)
            out[m + j, 1] += b * (c[j] * y1 - s[j] * y0)


@njit(cache=True)
def _to_parent(R, c, s, x, out, K):
    """out^(k) = (E^T x)^(k), E^T = R Rz(theta)."""
    for k in range(K):
        y0 = y1 = 0.0
        for j in range(k + 1):
            b = _BINOM[k, j]
            m = k - j
            y0 += b * (c[j] * x[m, 0] - s[j] * x[m, 1])
            y1 += b * (s[j] * x[m, 0] + c[j] * x[m, 1])
        y2 = x[k, 2]
        for r in range(3):
            out[k, r] = R[r, 0] * y0 + R[r, 1] * y1 + R[r, 2] * y2


@njit(cache=True)
def _tau_e_kernel(jtype, R_tree, p_tree, mass, com, inertia, gravity, wrench_tip, Q, P, out):
    """Derivatives 0..P of tau_e for every sample.  Q: (T, N, P+3) with q^(0..P+2);
    out: (T, N, P+1).  wrench_tip: (f, n) the tip exerts on the environment,
    in joint frame N about its origin."""
    T, N = Q.shape[0], Q.shape[1]
    K = P + 1
    th = np.zeros((N, K + 2))        # theta^(k)
    dd = np.zeros((N, K + 2))        # d^(k)
    cs = np.zeros((N, 2, K))         # cos(theta)^(k), sin(theta)^(k)
    r = np.zeros((N, K, 3))          # r_i^(k), origin of J_i in body i-1
    w = np.zeros((N + 1, K, 3))      # index 0 = base
    al = np.zeros((N + 1, K, 3))
    acc = np.zeros((N + 1, K, 3))
    F = np.zeros((N, K, 3))
    Nm = np.zeros((N, K, 3))
    f = np.zeros((N + 1, K, 3))      # index N = tip
    n = np.zeros((N + 1, K, 3))
    t1 = np.zeros((K, 3))
    t2 = np.zeros((K, 3))
    ew = np.zeros((K, 3))
    pc = np.zeros((K, 3))
    Iw = np.zeros((K, 3))
    acc[0, 0, :] = -gravity
    f[N, 0, :] = wrench_tip[:3]
    n[N, 0, :] = wrench_tip[3:]
    for t in range(T):
        # ---- forward recursion, base to tip: (17)-(26) -----------------------
        for i in range(N):
            for k in range(K + 2):
                if jtype[i] == PRISMATIC:
                    dd[i, k] = Q[t, i, k]
                else:
                    th[i, k] = Q[t, i, k]
            c, s = cs[i, 0], cs[i, 1]
            c[0], s[0] = np.cos(th[i, 0]), np.sin(th[i, 0])
            for k in range(K - 1):          # c' = -s theta', s' = c theta'
                c[k + 1] = s[k + 1] = 0.0
                for j in range(k + 1):
                    b = _BINOM[k, j] * th[i, k - j + 1]
                    c[k + 1] -= b * s[j]
                    s[k + 1] += b * c[j]
            for k in range(K):
                for e in range(3):
                    r[i, k, e] = R_tree[i, e, 2] * dd[i, k]
            r[i, 0, :] += p_tree[i]
            # parent side of (21): a + al x r + w x (w x r), in body i-1
            t1[:] = 0.0
            _cross(w[i], r[i], t1, K, 1.0)
            t2[:] = acc[i]
            _cross(al[i], r[i], t2, K, 1.0)
            _cross(w[i], t1, t2, K, 1.0)
            _to_child(R_tree[i], c, s, t2, acc[i + 1], K)
            _to_child(R_tree[i], c, s, w[i], ew, K)
            _to_child(R_tree[i], c, s, al[i], al[i + 1], K)
            for k in range(K):
                w[i + 1, k, :] = ew[k]
                w[i + 1, k, 2] += th[i, k + 1]                       # (17)
                al[i + 1, k, 2] += th[i, k + 2]                      # (18)
                acc[i + 1, k, 2] += dd[i, k + 2]                     # (21)
                for j in range(k + 1):
                    b = _BINOM[k, j]
                    bt, bd = b * th[i, k - j + 1], 2.0 * b * dd[i, k - j + 1]
                    al[i + 1, k, 0] += bt * ew[j, 1]                  # (E w) x theta' z
                    al[i + 1, k, 1] -= bt * ew[j, 0]
                    acc[i + 1, k, 0] += bd * w[i + 1, j, 1]           # 2 w x d' z
                    acc[i + 1, k, 1] -= bd * w[i + 1, j, 0]
            # (22) CoM acceleration and (27) force, (30) moment, with derivatives
            for k in range(K):
                pc[k, :] = 0.0
            pc[0, :] = com[i]
            t1[:] = 0.0
            _cross(w[i + 1], pc, t1, K, 1.0)
            t2[:] = acc[i + 1]
            _cross(al[i + 1], pc, t2, K, 1.0)
            _cross(w[i + 1], t1, t2, K, 1.0)
            for k in range(K):
                F[i, k, :] = mass[i] * t2[k]                          # (27)-(29)
                Nm[i, k, :] = inertia[i] @ al[i + 1, k]
                Iw[k, :] = inertia[i] @ w[i + 1, k]
            _cross(w[i + 1], Iw, Nm[i], K, 1.0)                       # (30)-(32)
        # ---- backward recursion, tip to base: (33)-(41) ----------------------
        for i in range(N - 1, -1, -1):
            if i == N - 1:
                t1[:] = f[N]
                t2[:] = n[N]
            else:
                _to_parent(R_tree[i + 1], cs[i + 1, 0], cs[i + 1, 1], f[i + 1], t1, K)
                _to_parent(R_tree[i + 1], cs[i + 1, 0], cs[i + 1, 1], n[i + 1], t2, K)
                _cross(r[i + 1], t1, t2, K, 1.0)
            for k in range(K):
                pc[k, :] = 0.0
            pc[0, :] = com[i]
            for k in range(K):
                f[i, k, :] = t1[k] + F[i, k]                          # (33)-(35)
                n[i, k, :] = t2[k] + Nm[i, k]                         # (36)-(38)
            _cross(pc, F[i], n[i], K, 1.0)
            for k in range(K):
                out[t, i, k] = f[i, k, 2] if jtype[i] == PRISMATIC else n[i, k, 2]   # (39)-(41)


def tip_wrench_in_last_joint(robot: Robot, tip_wrench) -> np.ndarray:
    """(f, n) the tip exerts on the environment, from the tip frame (seed f_{N+1},
    n_{N+1}) to joint frame N about its origin."""
    w = np.zeros(6) if tip_wrench is None else np.asarray(tip_wrench, float).reshape(6)
    f = robot.R_tip @ w[:3]
    return np.concatenate([f, robot.R_tip @ w[3:] + np.cross(robot.p_tip, f)])


def tau_e_derivatives(robot: Robot, qs, tip_wrench=None) -> np.ndarray:
    """tau_e and its first P time derivatives, (P+1, T, N), from qs = (q, q', ..., q^(P+2)),
    each (T, N).  P = len(qs) - 3 is 0 (RNEA), 1 (EJNEA_3^*) or 2 (EJNEA)."""
    Q = np.ascontiguousarray(np.stack([np.asarray(x, float) for x in qs], axis=-1))
    P = Q.shape[-1] - 3
    out = np.empty(Q.shape[:2] + (P + 1,))
    _tau_e_kernel(robot.joint_type, robot.R_tree, robot.p_tree, robot.mass, robot.com,
                  robot.inertia, robot.gravity, tip_wrench_in_last_joint(robot, tip_wrench),
                  Q, P, out)
    return np.moveaxis(out, -1, 0)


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


def motor_layer(robot: Robot, q, dq, ddq, tau_e, dtau_e, ddtau_e):
    """Motor side (7)-(10), (42)-(43): theta_m, theta_m', theta_m'' and tau."""
    theta_m = q + tau_e / robot.K
    dtheta_m = dq + dtau_e / robot.K
    ddtheta_m = ddq + ddtau_e / robot.K                                    # (42)
    tau = robot.B * ddtheta_m + tau_e                                      # (43)
    return theta_m, dtheta_m, ddtheta_m, tau


def ejnea(robot: Robot, q, dq, ddq, d3q, d4q, tip_wrench=None) -> np.ndarray:
    """tau_d = EJNEA(q_d, q_d', q_d'', q_d''', q_d'''') (44), shaped like q."""
    tau_e, dtau_e, ddtau_e = elastic_torques(robot, q, dq, ddq, d3q, d4q, tip_wrench)
    return motor_layer(robot, np.asarray(q, float), np.asarray(dq, float),
                       np.asarray(ddq, float), tau_e, dtau_e, ddtau_e)[3]


def rigid_torque(robot: Robot, q, dq, ddq, tip_wrench=None) -> np.ndarray:
    """tau_r = RNEA(q, q', q'') = (M(q) + B) q'' + n(q, q') (seed 2)."""
    return ejnea2(robot, q, dq, ddq, tip_wrench) + robot.B * np.asarray(ddq, float)
