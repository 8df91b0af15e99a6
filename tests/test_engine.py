"""The EJNEA engine against independent computations.

- tau_e against a textbook rigid RNEA in DH frames (Siciliano et al., eqs. 7.107-7.112),
  written here sample by sample in plain Python, with moments about O_{i-1};
- tau_e' and tau_e'' against finite differences of the engine's own order-0 path (the
  rigid RNEA) along smooth motions;
- the inertia matrix built from RNEA columns is symmetric positive definite;
- K -> infinity recovers the rigid torque (seed 2);
- the recursion's cos and sin against libm's.
"""
import ctypes
import ctypes.util
import platform
import sys

import numpy as np
import pytest
from numba import njit

from ejnea_cli.core.engine import (ejnea, ejnea2, ejnea3, elastic_torques, motor_side, rigid_torque,
                              tau_e_derivatives)
from ejnea_cli.core.kernels import LANES, REDUCED, STRETCH, _cos_sin_lanes, cos_sin
from ejnea_cli.core.model import PRISMATIC, rot_x, rot_z

from conftest import random_motion, random_robot, smooth_path


def dh_rnea(robot_rows, q, dq, ddq, gravity):
    """Textbook RNEA in standard DH frames for one sample (independent of the engine)."""
    types, alpha, a, d, theta, m, com, I = robot_rows
    N = len(types)
    z0 = np.array([0.0, 0.0, 1.0])
    w, dw, acc = np.zeros(3), np.zeros(3), -np.asarray(gravity, float)
    Rs, rs, ws, dws, accs = [], [], [], [], []
    for i in range(N):
        pr = types[i] == PRISMATIC
        th = theta[i] + (0.0 if pr else q[i])
        di = d[i] + (q[i] if pr else 0.0)
        R = rot_z(th) @ rot_x(alpha[i])                 # ^{i-1}R_i
        r = np.array([a[i], di * np.sin(alpha[i]), di * np.cos(alpha[i])])
        td, tdd = (0.0, 0.0) if pr else (dq[i], ddq[i])
        dd, ddd = (dq[i], ddq[i]) if pr else (0.0, 0.0)
        w_new = R.T @ (w + td * z0)
        dw = R.T @ (dw + tdd * z0 + td * np.cross(w, z0))
        w = w_new
        acc = R.T @ (acc + ddd * z0) + 2 * dd * np.cross(w, R.T @ z0) \
            + np.cross(dw, r) + np.cross(w, np.cross(w, r))
        Rs.append(R); rs.append(r); ws.append(w); dws.append(dw); accs.append(acc)
    tau = np.zeros(N)
    f_next, mu_next, R_next = np.zeros(3), np.zeros(3), np.eye(3)
    for i in reversed(range(N)):
        w, dw, r, rc = ws[i], dws[i], rs[i], com[i]
        ac = accs[i] + np.cross(dw, rc) + np.cross(w, np.cross(w, rc))
        f = R_next @ f_next + m[i] * ac
        mu = (-np.cross(f, r + rc) + R_next @ mu_next + np.cross(R_next @ f_next, rc)
              + I[i] @ dw + np.cross(w, I[i] @ w))
        axis = Rs[i].T @ z0
        tau[i] = (f if types[i] == PRISMATIC else mu) @ axis
        f_next, mu_next, R_next = f, mu, Rs[i]
    return tau


def random_dh(rng, N, prismatic):
    from ejnea_cli.core.model import REVOLUTE
    from conftest import random_inertia
    types = [PRISMATIC if i in prismatic else REVOLUTE for i in range(N)]
    rows = (types, rng.uniform(-np.pi, np.pi, N), rng.uniform(-0.5, 0.5, N),
            rng.uniform(-0.5, 0.5, N), rng.uniform(-np.pi, np.pi, N), rng.uniform(0.5, 3, N),
            rng.uniform(-0.2, 0.2, (N, 3)), [random_inertia(rng) for _ in range(N)])
    return rows


@pytest.mark.parametrize("N,prismatic", [(1, ()), (2, (1,)), (6, (0, 3)), (7, ())])
def test_tau_e_matches_textbook_dh_rnea(rng, N, prismatic):
    from ejnea_cli.core.model import from_dh
    rows = random_dh(rng, N, prismatic)
    g = rng.normal(size=3) * 5
    robot = from_dh("r", [f"j{i}" for i in range(N)], rows[0], *rows[1:5], rows[5], rows[6],
                    rows[7], B=np.ones(N), K=np.ones(N), gravity=g)
    q, dq, ddq = random_motion(rng, N, 25)[:3]
    got = ejnea2(robot, q, dq, ddq)
    want = np.array([dh_rnea(rows, q[k], dq[k], ddq[k], g) for k in range(len(q))])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def motion_along(path, t):
    return [path(t, k) for k in range(5)]


@pytest.mark.parametrize("N,prismatic", [(3, (1,)), (7, ()), (5, (0, 4))])
def test_derivatives_match_finite_differences_of_rnea(rng, N, prismatic):
    """tau_e' and tau_e'' (seed 40-41) against 5-point central differences of the rigid
    RNEA tau_e(t) = RNEA(q(t), q'(t), q''(t)) along a smooth motion."""
    robot = random_robot(rng, N, prismatic)
    path = smooth_path(rng, N)
    t = np.linspace(0.0, 3.0, 11)
    h = 1e-3
    tau = {s: ejnea2(robot, *motion_along(path, t + s * h)[:3]) for s in (-2, -1, 0, 1, 2)}
    d1 = (tau[-2] - 8 * tau[-1] + 8 * tau[1] - tau[2]) / (12 * h)
    d2 = (-tau[-2] + 16 * tau[-1] - 30 * tau[0] + 16 * tau[1] - tau[2]) / (12 * h * h)
    tau_e, dtau_e, ddtau_e = elastic_torques(robot, *motion_along(path, t))
    np.testing.assert_allclose(tau_e, tau[0], rtol=0, atol=1e-13 * np.abs(tau[0]).max())
    np.testing.assert_allclose(dtau_e, d1, rtol=0, atol=1e-8 * np.abs(d1).max())
    np.testing.assert_allclose(ddtau_e, d2, rtol=0, atol=1e-6 * np.abs(d2).max())
    # the reduced variant EJNEA_3^* gives the same tau_e'
    np.testing.assert_allclose(ejnea3(robot, *motion_along(path, t)[:4]), dtau_e, rtol=1e-14,
                               atol=1e-14 * np.abs(dtau_e).max())


def inertia_from_rnea(robot, q):
    """M(q) column j = RNEA(q, 0, e_j) without gravity (seed Sec. IV)."""
    r0 = robot.replace(gravity=np.zeros(3))
    N = robot.N
    E = np.eye(N)
    return np.stack([ejnea2(r0, q, np.zeros(N), E[j]) for j in range(N)], axis=1)


@pytest.mark.parametrize("prismatic", [(), (2, 5)])
def test_inertia_from_rnea_is_symmetric_positive_definite(rng, prismatic):
    robot = random_robot(rng, 7, prismatic)
    for q in rng.uniform(-2, 2, (5, 7)):
        M = inertia_from_rnea(robot, q)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-13 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0


def test_tau_e_is_M_qdd_plus_n(rng):
    """RNEA is linear in q'': tau_e = M(q) q'' + n(q, q')."""
    robot = random_robot(rng, 5, (1,))
    q, dq, ddq = random_motion(rng, 5, 1)[:3, 0]
    M = inertia_from_rnea(robot, q)
    n = ejnea2(robot, q, dq, np.zeros(5))
    np.testing.assert_allclose(ejnea2(robot, q, dq, ddq), M @ ddq + n, rtol=1e-12, atol=1e-12)


def test_stiff_joints_give_the_rigid_torque(rng):
    """K -> infinity: tau_d -> tau_rigid = (M + B) q'' + n (seed 11 -> 2), as B K^-1 tau_e''."""
    robot = random_robot(rng, 6, (3,))
    qs = random_motion(rng, 6, 40)
    rigid = rigid_torque(robot, *qs[:3])
    errs = []
    for K in (1e3, 1e5, 1e7, 1e9):
        stiff = robot.replace(K=np.full(6, K))
        errs.append(np.abs(ejnea(stiff, *qs) - rigid).max())
    errs = np.array(errs)
    assert errs[-1] < 1e-6 * np.abs(rigid).max()
    np.testing.assert_allclose(errs[1:] / errs[:-1], 1e-2, rtol=1e-3)


def test_motor_side_equations(rng):
    """(7)-(10), (42)-(43) with tau_e from the link side."""
    robot = random_robot(rng, 4)
    qs = random_motion(rng, 4, 10)
    tau_e, dtau_e, ddtau_e = elastic_torques(robot, *qs)
    theta_m, dtheta_m, ddtheta_m, tau, _ = motor_side(robot, *qs[:3], tau_e, dtau_e, ddtau_e)
    np.testing.assert_allclose(robot.K * (theta_m - qs[0]), tau_e, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(robot.B * ddtheta_m + robot.K * (theta_m - qs[0]), tau, rtol=1e-9)


def test_single_sample_shapes(rng):
    robot = random_robot(rng, 3, (0,))
    qs = random_motion(rng, 3, 4)
    batch = ejnea(robot, *qs)
    assert batch.shape == (4, 3)
    one = ejnea(robot, *(x[2] for x in qs))
    assert one.shape == (3,)
    np.testing.assert_array_equal(one, batch[2])
    assert tau_e_derivatives(robot, qs).shape == (3, 4, 3)
    assert ejnea2(robot, *(x[0] for x in qs[:3])).shape == (3,)


def test_batches_split_over_threads_equal_the_serial_kernel(rng, monkeypatch):
    """A batch cut into parts at whole blocks, one thread each (here 3 parts, the last one
    with a partly filled block), gives the serial kernel's result, for tau_e and tau_d."""
    import ejnea_cli.core.cores as cores
    import ejnea_cli.core.engine as engine
    monkeypatch.setattr(cores, "CORES", 3)
    robot = random_robot(rng, 5, (2,))
    qs = random_motion(rng, 5, 197)
    wrench = rng.normal(size=6)
    serial = tau_e_derivatives(robot, qs, wrench, threads=False)
    threaded = tau_e_derivatives(robot, qs, wrench, threads=True)
    np.testing.assert_allclose(threaded, serial, rtol=0, atol=1e-14 * np.abs(serial).max())
    tau = ejnea(robot, *qs, tip_wrench=wrench)
    monkeypatch.setattr(engine, "PARALLEL_FROM", 1)
    np.testing.assert_allclose(ejnea(robot, *qs, tip_wrench=wrench), tau, rtol=0,
                               atol=1e-14 * np.abs(tau).max())
    one = np.array([ejnea(robot, *(x[t] for x in qs), tip_wrench=wrench) for t in (0, 96, 196)])
    np.testing.assert_allclose(one, tau[[0, 96, 196]], rtol=0, atol=1e-14 * np.abs(tau).max())


@pytest.mark.parametrize("T", [1, 2, LANES - 1, STRETCH, STRETCH + 1, 2 * STRETCH + LANES + 3])
def test_tau_d_in_one_call_equals_the_two_stage_path(rng, T):
    """ejnea's single compiled call (taken in stretches of samples, blocks of lanes) gives
    what tau_e, tau_e', tau_e'' followed by the motor layer give, for every T around
    the stretch and block lengths."""
    robot = random_robot(rng, 5, (1,))
    qs = random_motion(rng, 5, T)
    wrench = rng.normal(size=6)
    two_stage = motor_side(robot, *qs[:3], *elastic_torques(robot, *qs, tip_wrench=wrench))[3]
    np.testing.assert_allclose(ejnea(robot, *qs, tip_wrench=wrench), two_stage, rtol=0,
                               atol=1e-13 * np.abs(two_stage).max())


@njit
def _cos_sin_both(x, c, s, c1, s1):
    _cos_sin_lanes(x, c, s, x.shape[0])
    for l in range(x.shape[0]):
        c1[l], s1[l] = cos_sin(x[l])


def test_cos_sin_of_the_recursion_is_within_2_ulp_of_libm(rng):
    """The recursion's own cos and sin (fdlibm's, vectorisable) against numpy's (libm's),
    over joint ranges, long reductions, near the zeros, and beyond the reduction's range
    (libm's own) and non-finite angles (nan)."""
    zeros = np.arange(-70000, 70000) * (np.pi / 2)
    x = np.concatenate([rng.uniform(-4, 4, 200000), rng.uniform(-REDUCED, REDUCED, 200000),
                        rng.uniform(-1e-6, 1e-6, 1000), zeros, np.nextafter(zeros, np.inf),
                        [0.0, -0.0, 5e-324, REDUCED, -REDUCED, np.nextafter(REDUCED, 1e6),
                         3e5, -1e22, 1e300, np.inf, -np.inf, np.nan]])
    c, s, c1, s1 = (np.empty_like(x) for _ in range(4))
    _cos_sin_both(x, c, s, c1, s1)
    assert np.array_equal(c, c1, equal_nan=True) and np.array_equal(s, s1, equal_nan=True)
    with np.errstate(invalid="ignore"):
        libm_c, libm_s = np.cos(x), np.sin(x)
    for mine, libm in ((c, libm_c), (s, libm_s)):
        assert np.array_equal(np.isnan(mine), np.isnan(libm))
        ok = ~np.isnan(libm)
        ulp = np.spacing(np.maximum(np.abs(libm[ok]), np.finfo(float).tiny))
        assert (np.abs(mine[ok] - libm[ok]) <= 2 * ulp).all()
    beyond = ~(np.abs(x) <= REDUCED)
    assert np.array_equal(c[beyond], libm_c[beyond], equal_nan=True)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64") or sys.platform != "linux",
                    reason="fesetround's constants are x86-64 glibc's")
def test_cos_sin_of_the_recursion_hold_in_every_rounding_mode(rng):
    """The reduction rounds x 2/pi by floor, not by adding 1.5 2^52 (which assumes
    round-to-nearest): in a directed rounding mode cos and sin stay within a few ulp."""
    x = np.concatenate([rng.uniform(-4, 4, 100000), rng.uniform(-REDUCED, REDUCED, 100000),
                        np.arange(-2000, 2000) * (np.pi / 4)])
    libm_c, libm_s = np.cos(x), np.sin(x)
    ulp = np.spacing(np.maximum(np.maximum(np.abs(libm_c), np.abs(libm_s)), 1e-300))
    fe = ctypes.CDLL(ctypes.util.find_library("m"))
    c, s, c1, s1 = (np.empty_like(x) for _ in range(4))
    worst = {}
    for mode in (0x400, 0x800, 0xC00):            # FE_DOWNWARD, FE_UPWARD, FE_TOWARDZERO
        assert fe.fesetround(mode) == 0
        try:
            _cos_sin_both(x, c, s, c1, s1)
        finally:
            fe.fesetround(0)
        worst[mode] = max(np.max(np.abs(c - libm_c) / ulp), np.max(np.abs(s - libm_s) / ulp))
    assert max(worst.values()) <= 4, worst
