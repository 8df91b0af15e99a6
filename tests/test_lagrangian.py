"""EJNEA against an independent symbolic Lagrangian model (sympy).

Independence of the reference
-----------------------------
Nothing in this module's reference model uses project code: it never imports
``ejnea_cli.model`` internals (no ``Robot`` fields, no joint-frame placements,
no ``rot_x``/``rot_z``) nor any ``ejnea_cli.engine`` routine.  It starts again
from the raw standard Denavit-Hartenberg rows,

    ^{i-1}T_i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)        (revolute)
    ^{i-1}T_i = Rz(theta_i) Tz(d_i + q_i) Tx(a_i) Rx(alpha_i)        (prismatic)

and builds, symbolically in the joint variables q:

* the base-frame pose ^0T_i of every DH frame, the CoM position
  p_ci = ^0R_i c_i + ^0o_i (c_i given in DH frame i),
* the CoM velocity v_ci = d p_ci / dt and the body angular velocity w_i,
  extracted from the skew matrix ^0R_i^T (d ^0R_i / dt) (so the inertia I_i,
  given in DH frame i, is used as is),
* the kinetic energy  T = sum 1/2 m_i |v_ci|^2 + 1/2 w_i^T I_i w_i
  and the potential energy  U = - sum m_i g . p_ci,
* the link-side torque by Lagrange's equations,
  tau_e = d/dt (dL/dq') - dL/dq,  L = T - U, which equals M(q) q'' + n(q, q')
  with M = d^2 T / dq'^2 (also checked against sum m Jv^T Jv + Jw^T I Jw).

All of this is exact polynomial algebra in sympy's sparse polynomial ring over
QQ, with generators cos q_i, sin q_i (revolute), q_i (prismatic) and the rate
symbols q', q'', q''', q'''' (see the comment above `LagrangianReference`).
Time derivatives are total derivatives along the motion, by the chain rule
d/dt f = sum_k df/dq^(k) q^(k+1), d(cos q_i)/dt = -sin q_i q'_i, etc.
tau_e' and tau_e'' (seed eq. 6 in its corrected form) are obtained by
differentiating tau_e once and twice, and, as a cross-check of the reference
itself, also by the structured form M q'''' + 2 M' q''' + M'' q'' + n''.
The motor layer follows the seed's eqs. (7)-(11): theta_m = q + K^-1 tau_e,
tau_d = B K^-1 tau_e'' + (M + B) q'' + n; the rigid torque is eq. (2).
The whole module runs in a few seconds.

The engine (numba Newton-Euler recursion with Leibniz-differentiated
quantities, joint frames re-derived from DH inside ``from_dh``) shares neither
the formulation (Newton-Euler vs. energy) nor the frame bookkeeping with this
reference, so agreement to 1e-9 relative (observed: a few 1e-16) is strong
evidence that both are right.
"""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from sympy.polys.domains import QQ
from sympy.polys.rings import xring

from ejnea_cli.core.engine import ejnea, elastic_torques, motor_side, rigid_torque
from ejnea_cli.core.model import from_dh

RTOL = 1e-9
N_SAMPLES = 20
SEED = 20150928


def _spd(rng_seed, diag):
    """A full (non-diagonal) symmetric positive definite inertia, deterministic."""
    rng = np.random.default_rng(rng_seed)
    A = rng.normal(size=(3, 3))
    Q, _ = np.linalg.qr(A)
    I = Q @ np.diag(diag) @ Q.T
    I = 0.5 * (I + I.T)
    assert np.all(np.linalg.eigvalsh(I) > 0)
    assert abs(I[0, 1]) > 1e-4 and abs(I[0, 2]) > 1e-4 and abs(I[1, 2]) > 1e-4
    return I


# ---------------------------------------------------------------------------
# Robot parameter sets (raw DH rows, shared by the engine and the reference)
# ---------------------------------------------------------------------------

PLANAR_2R = dict(
    name="planar2R",
    joint_names=("j1", "j2"),
    joint_type=[0, 0],
    alpha=[0.0, 0.0],
    a=[0.8, 0.6],
    d=[0.0, 0.0],
    theta=[0.0, 0.0],
    mass=[3.0, 2.0],
    com_dh=[[-0.4, 0.02, 0.0], [-0.25, 0.03, 0.01]],
    inertia_dh=[_spd(1, [0.05, 0.20, 0.22]), _spd(2, [0.02, 0.07, 0.08])],
    B=[0.5, 0.3],
    K=[800.0, 500.0],
    gravity=(0.0, -9.81, 0.0),
)

# Some parameters cannot influence the dynamics of this R-P-R chain, so no
# comparison can test them: of link 1 only the inertia about z0 (= y1, since
# alpha_1 = pi/2) matters, of the prismatic link 2 only z0^T I_2 z0 (its angular
# velocity is always q1' z0).  theta_2 is generic (not -pi/2) so that no other
# parameter drops out by an accidental alignment of axes.
SPATIAL_RPR = dict(
    name="spatialRPR",
    joint_names=("r1", "p2", "r3"),
    joint_type=[0, 1, 0],
    alpha=[np.pi / 2, -np.pi / 2, 0.7],
    a=[0.15, 0.05, 0.3],
    d=[0.4, 0.2, 0.1],
    theta=[0.3, -1.2, 0.25],
    mass=[4.0, 2.5, 1.5],
    com_dh=[[-0.05, 0.1, 0.03], [0.02, -0.04, -0.15], [-0.12, 0.03, 0.02]],
    inertia_dh=[_spd(3, [0.08, 0.10, 0.05]), _spd(4, [0.04, 0.03, 0.02]),
                _spd(5, [0.01, 0.02, 0.015])],
    B=[0.4, 0.6, 0.2],
    K=[1500.0, 20000.0, 600.0],
    gravity=(0.0, 0.0, -9.81),
)

SPATIAL_RPR_TILTED = dict(SPATIAL_RPR, name="spatialRPR_tilted", gravity=(1.0, -2.0, -9.0))

ROBOTS = {p["name"]: p for p in (PLANAR_2R, SPATIAL_RPR, SPATIAL_RPR_TILTED)}


# ---------------------------------------------------------------------------
# Independent symbolic Lagrangian reference
# ---------------------------------------------------------------------------
#
# Representation: every quantity is an exact polynomial (sympy's sparse
# polynomial ring over QQ) in the generators
#     c_i = cos(q_i), s_i = sin(q_i)  (revolute i)   |   x_i = q_i  (prismatic i)
# and the joint-rate symbols q'_i, q''_i, q'''_i, q''''_i; the float parameters
# are converted to exact rationals.  This keeps the symbolic work canonical
# (like terms merge, nothing is ever simplified) and is orders of magnitude
# faster than differentiating nested trig expression trees.  Partial and total
# derivatives are the chain rule on these generators:
#     d/dq_i = -s_i d/dc_i + c_i d/ds_i            (revolute i)
#     d/dt   = sum_i (d/dq_i) q'_i + sum_{k=1..3} sum_i (d/dq^(k)_i) q^(k+1)_i.
# The polynomials are evaluated numerically by summing their monomials.

def _object_array(x):
    return np.array(x, dtype=object)


class _Poly:
    """Numerical evaluator of one ring polynomial: sum_k C_k prod_j X_j^E_kj."""

    def __init__(self, p):
        terms = list(p.terms()) or [((0,) * p.ring.ngens, 0)]
        self.E = np.array([m for m, _ in terms], dtype=np.int64)
        self.C = np.array([float(c) for _, c in terms])
        self.nterms = len(terms)

    def __call__(self, X):                       # X: (T, ngens)
        return np.prod(X[:, None, :] ** self.E[None, :, :], axis=2) @ self.C


class LagrangianReference:
    """Symbolic M(q), n(q, q'), tau_e, tau_e', tau_e'' of one robot, from DH rows."""

    def __init__(self, p):
        jt = [int(x) for x in p["joint_type"]]
        n = self.n = len(jt)
        self.jt = jt
        names = []
        for i in range(n):
            names += [f"c{i + 1}", f"s{i + 1}"] if jt[i] == 0 else [f"x{i + 1}"]
        for k in range(1, 5):
            names += [f"q{k}_{i + 1}" for i in range(n)]
        ring, gens = xring(names, QQ)
        self.ring = ring
        g = dict(zip(names, gens))
        # rate symbols: D[0] = q', D[1] = q'', D[2] = q''', D[3] = q''''
        D = [[g[f"q{k}_{i + 1}"] for i in range(n)] for k in range(1, 5)]
        dq, ddq, d3q, d4q = D
        zero = ring.zero

        def num(x):
            """Exact rational ring constant from a float (or a ring element as is)."""
            return x if isinstance(x, type(zero)) else ring(sp.Rational(float(x)))

        def mat(rows):
            return _object_array([[num(x) for x in row] for row in rows])

        def d_dq(f, i):
            """Partial derivative w.r.t. the joint variable q_i."""
            if jt[i] == 0:
                c, s = g[f"c{i + 1}"], g[f"s{i + 1}"]
                return -s * f.diff(c) + c * f.diff(s)
            return f.diff(g[f"x{i + 1}"])

        def Dt(f):
            """Total time derivative along the motion (chain rule), elementwise."""
            if isinstance(f, np.ndarray):
                return np.vectorize(Dt, otypes=[object])(f)
            out = zero
            for i in range(n):
                out += d_dq(f, i) * dq[i]
                for k in range(3):
                    out += f.diff(D[k][i]) * D[k + 1][i]
            return out

        def partial(A, j):
            return np.vectorize(lambda f: d_dq(f, j), otypes=[object])(A)

        def vee(W):
            return _object_array([[W[2, 1]], [W[0, 2]], [W[1, 0]]])

        def rot_z(c, s):
            return mat([[c, -s, 0], [s, c, 0], [0, 0, 1]])

        # ---- forward kinematics: T <- T Rz(theta) Tz(d) Tx(a) Rx(alpha) -------
        Rot, pos = mat(np.eye(3)), mat([[0], [0], [0]])
        Rs, pcs = [], []
        for i in range(n):
            th0, d0 = float(p["theta"][i]), float(p["d"][i])
            Rz = rot_z(np.cos(th0), np.sin(th0))
            if jt[i] == 0:                               # Rz(th0 + q) = Rz(th0) Rz(q)
                Rz = Rz @ rot_z(g[f"c{i + 1}"], g[f"s{i + 1}"])
                dz = num(d0)
            else:                                        # Tz(d0 + q)
                dz = num(d0) + g[f"x{i + 1}"]
            al, ai = float(p["alpha"][i]), float(p["a"][i])
            Rx = mat([[1, 0, 0], [0, np.cos(al), -np.sin(al)], [0, np.sin(al), np.cos(al)]])
            pos = pos + Rot @ (mat([[0], [0], [dz]]) + Rz @ mat([[ai], [0], [0]]))
            Rot = Rot @ Rz @ Rx
            Rs.append(Rot)
            pcs.append(Rot @ mat([[x] for x in p["com_dh"][i]]) + pos)

        # ---- energies, Lagrange's equations ------------------------------------
        grav = mat([[x] for x in p["gravity"]])
        half = num(0.5)
        KE, PE = zero, zero
        self.body_skew = []
        M_jac = mat(np.zeros((n, n)))
        for i in range(n):
            m = num(p["mass"][i])
            Ri, pc = Rs[i], pcs[i]
            I = mat(np.asarray(p["inertia_dh"][i], float))
            v = Dt(pc)                                   # CoM velocity, base frame
            W = Ri.T @ Dt(Ri)                            # skew(w), DH frame i (body)
            self.body_skew.append(W)
            w = vee(W)
            KE += half * m * (v.T @ v)[0, 0] + half * (w.T @ I @ w)[0, 0]
            PE += -m * (grav.T @ pc)[0, 0]
            # Jacobian form of M (only to cross-check the energy route)
            Jv = np.hstack([partial(pc, j) for j in range(n)])
            Jw = np.hstack([vee(Ri.T @ partial(Ri, j)) for j in range(n)])
            M_jac = M_jac + (Jv.T @ Jv) * m + Jw.T @ I @ Jw

        Lag = KE - PE
        tau_e = _object_array([Dt(Lag.diff(dq[i])) - d_dq(Lag, i) for i in range(n)])
        M = _object_array([[KE.diff(dq[r]).diff(dq[c]) for c in range(n)] for r in range(n)])
        nvec = tau_e - M @ _object_array(ddq)          # n(q, q'): no q'' left
        dtau_e = Dt(tau_e)
        ddtau_e = Dt(dtau_e)
        dM = Dt(M)
        ddtau_e_eq6 = (M @ _object_array(d4q) + 2 * (dM @ _object_array(d3q))
                       + Dt(dM) @ _object_array(ddq) + Dt(Dt(nvec)))      # seed eq. (6)

        self.gens = g
        self.rate_syms = D
        self.poly = dict(M=M, M_jac=M_jac, n=nvec, tau_e=tau_e, dtau_e=dtau_e,
                         ddtau_e=ddtau_e, ddtau_e_eq6=ddtau_e_eq6)
        self.KE = KE
        self._ev = {k: np.vectorize(_Poly, otypes=[object])(v) for k, v in self.poly.items()}
        self._ev["body_skew"] = [np.vectorize(_Poly, otypes=[object])(W)
                                 for W in self.body_skew]
        self.B = np.asarray(p["B"], float)
        self.K = np.asarray(p["K"], float)

    # ---- numerical evaluation ----------------------------------------------
    def _X(self, qs):
        q = qs[0]
        cols = []
        for i in range(self.n):
            cols += [np.cos(q[:, i]), np.sin(q[:, i])] if self.jt[i] == 0 else [q[:, i]]
        for x in qs[1:]:
            cols += [x[:, i] for i in range(self.n)]
        return np.stack(cols, axis=1)

    @staticmethod
    def _eval(ev, X):
        """Evaluate an object array of _Poly on X -> (T,) + ev.shape."""
        flat = np.stack([e(X) for e in ev.ravel()], axis=-1)
        return flat.reshape((X.shape[0],) + ev.shape)

    def raw(self, key, qs):
        return self._eval(self._ev[key], self._X(qs))

    def skew(self, i, qs):
        return self._eval(self._ev["body_skew"][i], self._X(qs))

    def __call__(self, key, q, dq, ddq, d3q, d4q):
        """Quantity `key` on (T, N) or (N,) arrays (seed eqs. 2, 6, 7, 11)."""
        single = np.ndim(q) == 1
        qs = [np.atleast_2d(np.asarray(x, float)) for x in (q, dq, ddq, d3q, d4q)]
        if key in ("tau_e", "dtau_e", "ddtau_e", "ddtau_e_eq6", "n"):
            out = self.raw(key, qs)
        else:
            Mq2 = np.einsum("tij,tj->ti", self.raw("M", qs), qs[2])
            nv = self.raw("n", qs)
            if key == "theta_m":                                   # (7), (4a)
                out = qs[0] + (Mq2 + nv) / self.K
            elif key == "tau_rigid":                               # (2)
                out = Mq2 + self.B * qs[2] + nv
            elif key == "tau_d":                                   # (11)
                out = self.B / self.K * self.raw("ddtau_e", qs) + Mq2 + self.B * qs[2] + nv
            else:
                raise KeyError(key)
        return out[0] if single else out

    def mass_matrix(self, q, key="M"):
        z = np.zeros((1, self.n))
        return self.raw(key, [np.atleast_2d(np.asarray(q, float)), z, z, z, z])[0]


@pytest.fixture(scope="module")
def references():
    """Symbolic models, built once per module."""
    return {name: LagrangianReference(p) for name, p in ROBOTS.items()}


def _robot(p):
    return from_dh(p["name"], p["joint_names"], p["joint_type"], p["alpha"], p["a"], p["d"],
                   p["theta"], p["mass"], p["com_dh"], p["inertia_dh"], p["B"], p["K"],
                   gravity=p["gravity"])


def _states(p, T=N_SAMPLES, seed=SEED):
    """Random (q, q', q'', q''', q'''') batches, (T, N) each, fixed seed."""
    rng = np.random.default_rng(seed)
    jt = np.asarray(p["joint_type"])
    n = len(jt)
    q = np.where(jt == 1, rng.uniform(-0.3, 0.5, (T, n)), rng.uniform(-np.pi, np.pi, (T, n)))
    dq = rng.normal(0.0, 1.5, (T, n))
    ddq = rng.normal(0.0, 3.0, (T, n))
    d3q = rng.normal(0.0, 10.0, (T, n))
    d4q = rng.normal(0.0, 30.0, (T, n))
    return q, dq, ddq, d3q, d4q


def _close(actual, expected, what):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    scale = max(np.max(np.abs(expected)), 1e-300)
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def _engine_all(robot, q, dq, ddq, d3q, d4q):
    tau_e, dtau_e, ddtau_e = elastic_torques(robot, q, dq, ddq, d3q, d4q)
    theta_m, _, _, tau, _ = motor_side(robot, q, dq, ddq, tau_e, dtau_e, ddtau_e)
    return {
        "tau_e": tau_e,
        "dtau_e": dtau_e,
        "ddtau_e": ddtau_e,
        "tau_motor_side": tau,
        "tau_d": ejnea(robot, q, dq, ddq, d3q, d4q),
        "theta_m": theta_m,
        "tau_rigid": rigid_torque(robot, q, dq, ddq),
    }


_COMPARED = [("tau_e", "tau_e"), ("dtau_e", "dtau_e"), ("ddtau_e", "ddtau_e"),
             ("tau_d", "tau_d"), ("tau_motor_side", "tau_d"), ("theta_m", "theta_m"),
             ("tau_rigid", "tau_rigid")]

ROBOT_NAMES = list(ROBOTS)


# ---------------------------------------------------------------------------
# Checks of the reference itself
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_mass_matrix_symmetric_positive_definite(references, name):
    """M = d^2 T / dq'^2 is exactly symmetric, depends on q only, equals the Jacobian
    form sum m Jv^T Jv + Jw^T I Jw, and is positive definite at random poses."""
    ref = references[name]
    M, M_jac = ref.poly["M"], ref.poly["M_jac"]
    rates = {x for row in ref.rate_syms for x in row}
    for r in range(ref.n):
        for c in range(ref.n):
            assert M[r, c] == M[c, r]                       # exact polynomial identity
            assert M[r, c] == M_jac[r, c]
            used = {ref.ring.gens[j] for m in M[r, c].monoms() for j, e in enumerate(m) if e}
            assert not (used & rates)
    for qt in _states(ROBOTS[name])[0]:
        Mt = ref.mass_matrix(qt)
        np.testing.assert_allclose(Mt, Mt.T, rtol=0, atol=1e-14 * np.max(np.abs(Mt)))
        assert np.all(np.linalg.eigvalsh(Mt) > 0)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_n_has_no_acceleration_terms(references, name):
    """Lagrange's tau_e is affine in q'' with slope exactly M: n = tau_e - M q'' has no q''."""
    ref = references[name]
    idx = {ref.ring.gens.index(x) for x in ref.rate_syms[1] + ref.rate_syms[2] + ref.rate_syms[3]}
    for f in ref.poly["n"]:
        assert all(m[j] == 0 for m in f.monoms() for j in idx)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_angular_velocity_is_skew(references, name):
    """R^T dR/dt must be skew-symmetric (on cos^2 + sin^2 = 1), else the extracted w
    would be meaningless."""
    ref = references[name]
    s = _states(ROBOTS[name])
    for i in range(ref.n):
        W = ref.skew(i, s)
        np.testing.assert_allclose(W, -np.swapaxes(W, 1, 2), rtol=0,
                                   atol=1e-12 * (1 + np.max(np.abs(W))))


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_eq6_structured_form_matches_direct_differentiation(references, name):
    """tau_e'' as d^2/dt^2 of Lagrange's tau_e equals M q'''' + 2 M' q''' + M'' q'' + n''."""
    ref = references[name]
    s = _states(ROBOTS[name])
    _close(ref("ddtau_e_eq6", *s), ref("ddtau_e", *s), "eq. (6) structured vs direct")


def test_reference_finite_difference_of_tau_e_along_polynomial_path(references):
    """tau_e' and tau_e'' of the reference agree with central differences in time."""
    ref = references["spatialRPR_tilted"]
    rng = np.random.default_rng(7)
    c = rng.normal(0.0, 1.0, (6, 3))                      # degree-5 polynomial q(t)

    P = np.polynomial.polynomial

    def qs(t):
        return [P.polyval(t, P.polyder(c, k, axis=0) if k else c) for k in range(5)]

    t0, h = 0.3, 1e-4
    f = lambda t: ref("tau_e", *qs(t))
    d1 = ref("dtau_e", *qs(t0))
    d2 = ref("ddtau_e", *qs(t0))
    np.testing.assert_allclose((f(t0 + h) - f(t0 - h)) / (2 * h), d1, rtol=1e-6,
                               atol=1e-6 * np.max(np.abs(d1)))
    np.testing.assert_allclose((f(t0 + h) - 2 * f(t0) + f(t0 - h)) / h**2, d2, rtol=1e-4,
                               atol=1e-4 * np.max(np.abs(d2)))


# ---------------------------------------------------------------------------
# Hand checks
# ---------------------------------------------------------------------------

def test_planar_2R_gravity_torque_at_zero_by_hand(references):
    """At q = 0 both links lie along x0, gravity is -9.81 y0: only the x coordinate
    of each CoM (in the base) gives a lever arm, the CoM y offsets give none.
    CoM of link 1 at x = a1 + c1x = 0.4; link 2 at x = a1 + a2 + c2x = 1.15."""
    p = PLANAR_2R
    m1, m2 = p["mass"]
    x1 = p["a"][0] + p["com_dh"][0][0]
    x2 = p["a"][0] + p["a"][1] + p["com_dh"][1][0]
    x2_rel = p["a"][1] + p["com_dh"][1][0]
    expected = np.array([9.81 * (m1 * x1 + m2 * x2), 9.81 * m2 * x2_rel])
    z = np.zeros(2)
    np.testing.assert_allclose(rigid_torque(_robot(p), z, z, z), expected, rtol=1e-12)
    np.testing.assert_allclose(references["planar2R"]("tau_rigid", z, z, z, z, z), expected,
                               rtol=1e-12)
    # at rest the elastic torque equals the gravity torque and its derivatives vanish
    tau_e, dtau_e, ddtau_e = elastic_torques(_robot(p), z, z, z, z, z)
    np.testing.assert_allclose(tau_e, expected, rtol=1e-12)
    np.testing.assert_allclose(dtau_e, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddtau_e, 0.0, atol=1e-12)


def test_planar_2R_mass_matrix_entry_M22_by_hand(references):
    """M22 = I2zz + m2 |c2|^2 (distance of CoM 2 from joint 2, in the plane)."""
    p = PLANAR_2R
    cx = p["a"][1] + p["com_dh"][1][0]
    cy = p["com_dh"][1][1]
    expected = p["inertia_dh"][1][2, 2] + p["mass"][1] * (cx**2 + cy**2)
    for q in ([0.0, 0.0], [0.7, -1.3]):
        M = references["planar2R"].mass_matrix(np.array(q))
        np.testing.assert_allclose(M[1, 1], expected, rtol=1e-12)
        # engine: tau_e,2 response to a unit q''_2, gravity removed
        z, e2 = np.zeros(2), np.array([0.0, 1.0])
        robot = _robot(p)
        col = (elastic_torques(robot, np.array(q), z, e2, z, z)[0]
               - elastic_torques(robot, np.array(q), z, z, z, z)[0])
        np.testing.assert_allclose(col[1], expected, rtol=1e-12)


# ---------------------------------------------------------------------------
# Engine vs. reference
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("engine_key,ref_key", _COMPARED)
def test_engine_matches_lagrangian_batched(references, name, engine_key, ref_key):
    p = ROBOTS[name]
    s = _states(p)
    got = _engine_all(_robot(p), *s)[engine_key]
    assert got.shape == (N_SAMPLES, len(p["joint_type"]))
    _close(got, references[name](ref_key, *s), f"{name}: {engine_key}")


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("engine_key,ref_key", _COMPARED)
def test_engine_matches_lagrangian_single_sample(references, name, engine_key, ref_key):
    p = ROBOTS[name]
    s = [x[3] for x in _states(p, seed=SEED + 1)]
    got = _engine_all(_robot(p), *s)[engine_key]
    assert got.shape == (len(p["joint_type"]),)
    _close(got, references[name](ref_key, *s), f"{name} (single): {engine_key}")


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_engine_mass_matrix_and_gravity_from_unit_accelerations(references, name):
    """Columns of M from tau_e(q, 0, e_j) - tau_e(q, 0, 0) match the symbolic M,
    and tau_e(q, 0, 0) matches the symbolic gravity term n(q, 0)."""
    p = ROBOTS[name]
    ref = references[name]
    robot = _robot(p)
    n = len(p["joint_type"])
    z = np.zeros(n)
    for qt in _states(p)[0][:5]:
        g_engine = elastic_torques(robot, qt, z, z, z, z)[0]
        g_ref = ref("n", qt, z, z, z, z)
        _close(g_engine, g_ref, f"{name}: gravity")
        cols = np.stack([elastic_torques(robot, qt, z, e, z, z)[0] - g_engine
                         for e in np.eye(n)], axis=1)
        _close(cols, ref.mass_matrix(qt), f"{name}: mass matrix")
