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
* the CoM velocity v_ci = (d p_ci / d q) q' and the angular velocity w_i,
  extracted from the skew matrix (d ^0R_i / dt) ^0R_i^T,
* the kinetic energy  T = sum 1/2 m_i |v_ci|^2 + 1/2 w_i^T (R_i I_i R_i^T) w_i
  and the potential energy  U = - sum m_i g . p_ci,
* the link-side torque by Lagrange's equations,
  tau_e = d/dt (dL/dq') - dL/dq,  L = T - U, which equals M(q) q'' + n(q, q')
  with M = d^2 T / dq'^2.

Time derivatives are total derivatives along the motion, applied with the chain
rule d/dt f = sum_k df/dq^(k) q^(k+1) on expressions in the symbols
q, q', q'', q''', q''''.  tau_e' and tau_e'' (seed eq. 6) are obtained by
differentiating tau_e once and twice, and, as a cross-check of the reference
itself, also by the structured form M q'''' + 2 M' q''' + M'' q'' + n''.
The motor layer follows the seed's eqs. (7)-(11): theta_m = q + K^-1 tau_e,
tau_d = B K^-1 tau_e'' + (M + B) q'' + n; the rigid torque is eq. (2).

The engine (numba Newton-Euler recursion with Leibniz-differentiated
quantities, joint frames re-derived from DH inside ``from_dh``) shares neither
the formulation (Newton-Euler vs. energy) nor the frame bookkeeping with this
reference, so agreement to ~1e-9 relative is strong evidence that both are right.
"""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from ejnea_cli.engine import ejnea, elastic_torques, motor_layer, rigid_torque
from ejnea_cli.model import from_dh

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

SPATIAL_RPR = dict(
    name="spatialRPR",
    joint_names=("r1", "p2", "r3"),
    joint_type=[0, 1, 0],
    alpha=[np.pi / 2, -np.pi / 2, 0.7],
    a=[0.15, 0.05, 0.3],
    d=[0.4, 0.2, 0.1],
    theta=[0.3, -np.pi / 2, 0.25],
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

def _sym_rz(t):
    c, s = sp.cos(t), sp.sin(t)
    return sp.Matrix([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def _sym_rx(t):
    c, s = sp.cos(t), sp.sin(t)
    return sp.Matrix([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _sym_tz(x):
    return sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, x], [0, 0, 0, 1]])


def _sym_tx(x):
    return sp.Matrix([[1, 0, 0, x], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


class LagrangianReference:
    """Symbolic M(q), n(q, q'), tau_e and its time derivatives, lambdified."""

    def __init__(self, p):
        n = len(p["joint_type"])
        self.n = n
        F = sp.Float
        # derivative symbols q^(k), k = 0..4
        self.Q = [sp.Matrix(sp.symbols(f"q{k}_1:{n + 1}", real=True)) for k in range(5)]
        q, dq, ddq = self.Q[0], self.Q[1], self.Q[2]

        def Dt(expr):
            """Total time derivative by the chain rule over q, q', ..., q'''."""
            out = sp.zeros(*expr.shape) if isinstance(expr, sp.MatrixBase) else sp.S.Zero
            for k in range(4):
                for j in range(n):
                    out = out + sp.diff(expr, self.Q[k][j]) * self.Q[k + 1][j]
            return out

        # forward kinematics from the raw DH rows
        T = sp.eye(4)
        Rs, pcs = [], []
        for i in range(n):
            th = F(p["theta"][i]) + (q[i] if p["joint_type"][i] == 0 else 0)
            di = F(p["d"][i]) + (q[i] if p["joint_type"][i] == 1 else 0)
            T = T * _sym_rz(th) * _sym_tz(di) * _sym_tx(F(p["a"][i])) * _sym_rx(F(p["alpha"][i]))
            R, o = T[:3, :3], T[:3, 3]
            c = sp.Matrix([F(x) for x in p["com_dh"][i]])
            Rs.append(R)
            pcs.append(R * c + o)

        g = sp.Matrix([F(x) for x in p["gravity"]])
        KE, PE = sp.S.Zero, sp.S.Zero
        self._omega = []
        for i in range(n):
            m = F(p["mass"][i])
            R, pc = Rs[i], pcs[i]
            v = pc.jacobian(q) * dq                       # CoM velocity, base frame
            W = Dt(R) * R.T                               # skew(w), base frame
            w = sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])
            self._omega.append((W, w))
            I_base = R * sp.Matrix(np.asarray(p["inertia_dh"][i], float).tolist()) * R.T
            KE += F(0.5) * m * (v.T * v)[0] + F(0.5) * (w.T * I_base * w)[0]
            PE += -m * (g.T * pc)[0]

        Lag = KE - PE
        dL_ddq = sp.Matrix([sp.diff(Lag, x) for x in dq])
        dL_dq = sp.Matrix([sp.diff(Lag, x) for x in q])
        tau_e = Dt(dL_ddq) - dL_dq                         # Lagrange's equations

        M = sp.Matrix(n, n, lambda r, c: sp.diff(KE, dq[r], dq[c]))
        nvec = tau_e - M * ddq                            # n(q, q') (no q'' left)
        # seed eq. (6) structured form (cross-check of the reference)
        dM, dn = Dt(M), Dt(nvec)
        ddM, ddn = Dt(dM), Dt(dn)
        dtau_e = Dt(tau_e)
        ddtau_e = Dt(dtau_e)
        ddtau_e_eq6 = M * self.Q[4] + 2 * dM * self.Q[3] + ddM * ddq + ddn

        B = sp.diag(*[F(x) for x in p["B"]])
        Kinv = sp.diag(*[1 / F(x) for x in p["K"]])
        tau_d = B * Kinv * ddtau_e + (M + B) * ddq + nvec  # seed eq. (11)
        theta_m = q + Kinv * tau_e                         # seed eq. (7)
        tau_rigid = (M + B) * ddq + nvec                   # seed eq. (2)

        args = [list(x) for x in self.Q]
        lam = lambda e: sp.lambdify(args, e, modules="numpy", cse=True)
        self.M = lam(M)
        self.n_fn = lam(nvec)
        self.funcs = {
            "tau_e": lam(tau_e),
            "dtau_e": lam(dtau_e),
            "ddtau_e": lam(ddtau_e),
            "ddtau_e_eq6": lam(ddtau_e_eq6),
            "tau_d": lam(tau_d),
            "theta_m": lam(theta_m),
            "tau_rigid": lam(tau_rigid),
        }
        self.W_fns = [lam(W) for W, _ in self._omega]
        self.sym = dict(M=M, q=q, dq=dq)

    def __call__(self, key, q, dq, ddq, d3q, d4q):
        """Evaluate quantity `key` on (T, N) or (N,) arrays."""
        f = self.funcs[key]
        arrs = [np.atleast_2d(np.asarray(x, float)) for x in (q, dq, ddq, d3q, d4q)]
        out = np.array([np.asarray(f(*[a[t] for a in arrs]), float).reshape(self.n)
                        for t in range(arrs[0].shape[0])])
        return out[0] if np.ndim(q) == 1 else out

    def mass_matrix(self, q):
        z = np.zeros(self.n)
        return np.asarray(self.M(q, z, z, z, z), float)


@pytest.fixture(scope="module")
def references():
    """Lambdified symbolic models, built once per module."""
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
    theta_m, _, _, tau = motor_layer(robot, q, dq, ddq, tau_e, dtau_e, ddtau_e)
    return {
        "tau_e": tau_e,
        "dtau_e": dtau_e,
        "ddtau_e": ddtau_e,
        "tau_motor_layer": tau,
        "tau_d": ejnea(robot, q, dq, ddq, d3q, d4q),
        "theta_m": theta_m,
        "tau_rigid": rigid_torque(robot, q, dq, ddq),
    }


_COMPARED = [("tau_e", "tau_e"), ("dtau_e", "dtau_e"), ("ddtau_e", "ddtau_e"),
             ("tau_d", "tau_d"), ("tau_motor_layer", "tau_d"), ("theta_m", "theta_m"),
             ("tau_rigid", "tau_rigid")]

ROBOT_NAMES = list(ROBOTS)


# ---------------------------------------------------------------------------
# Checks of the reference itself
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_mass_matrix_symmetric_positive_definite(references, name):
    ref = references[name]
    M = ref.sym["M"]
    # symbolically symmetric: the difference vanishes identically (checked at random
    # points, since a full simplify of the trig expressions is needlessly slow)
    asym = [sp.lambdify(list(ref.sym["q"]), M[r, c] - M[c, r], "numpy")
            for r in range(ref.n) for c in range(r + 1, ref.n)]
    q = _states(ROBOTS[name])[0]
    for qt in q:
        Mt = ref.mass_matrix(qt)
        scale = np.max(np.abs(Mt))
        for f in asym:
            assert abs(f(*qt)) <= 1e-13 * scale
        np.testing.assert_allclose(Mt, Mt.T, rtol=0, atol=1e-13 * scale)
        assert np.all(np.linalg.eigvalsh(Mt) > 0)
        # M must not depend on q' (kinetic energy is quadratic in q')
        assert not (M.free_symbols & set(ref.sym["dq"]))


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_reference_angular_velocity_is_skew(references, name):
    """(dR/dt) R^T must be skew-symmetric, else the extracted w is meaningless."""
    ref = references[name]
    q, dq, ddq, d3q, d4q = _states(ROBOTS[name])
    for t in range(q.shape[0]):
        for Wf in ref.W_fns:
            W = np.asarray(Wf(q[t], dq[t], ddq[t], d3q[t], d4q[t]), float)
            np.testing.assert_allclose(W, -W.T, atol=1e-12 * (1 + np.max(np.abs(W))))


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
        g_ref = np.asarray(ref.n_fn(qt, z, z, z, z), float).reshape(n)
        _close(g_engine, g_ref, f"{name}: gravity")
        cols = np.stack([elastic_torques(robot, qt, z, e, z, z)[0] - g_engine
                         for e in np.eye(n)], axis=1)
        _close(cols, ref.mass_matrix(qt), f"{name}: mass matrix")
