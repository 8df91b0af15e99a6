"""Feedback linearization (seed Sec. IV) against independent facts: CRBA against RNEA
columns, the factorisation against the matrix, (14)-(15) against the plant's own motion,
and the closed loop against the analytic error solution of (s + P)^4."""
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import ejnea_cli
from ejnea_cli.app.cli import main
from ejnea_cli.control import (FeedbackLinearization, Gains, crba, hurwitz, initial_state, ldl,
                               ldl_solve, link_acc_jerk, plant_derivative, run)
from ejnea_cli.core.engine import ejnea, ejnea2, elastic_torques

from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ, random_motion, random_robot


@pytest.fixture(scope="module")
def lwr():
    return ejnea_cli.load_robot(LWR), ejnea_cli.load_trajectory(LWR_TRAJ)


@pytest.mark.parametrize("prismatic", [(), (0, 3), (5,)])
def test_crba_equals_rnea_columns_without_gravity(rng, prismatic):
    robot = random_robot(rng, 6, prismatic)
    q = rng.uniform(-2, 2, (4, 6))
    M = crba(robot, q)
    r0 = robot.replace(gravity=np.zeros(3))
    for k in range(4):
        cols = np.stack([ejnea2(r0, q[k], np.zeros(6), e) for e in np.eye(6)], axis=1)
        np.testing.assert_allclose(M[k], cols, rtol=0, atol=1e-13 * np.abs(cols).max())
        np.testing.assert_array_equal(M[k], M[k].T)
        assert np.linalg.eigvalsh(M[k]).min() > 0
    assert crba(robot, q[0]).shape == (6, 6)


def _crba_extended(robot, q):
    """M(q) by Featherstone's CRBA written with dense 6x6 spatial matrices, in numpy's
    extended precision (80-bit on x86): the reference for the compiled CRBA's rounding."""
    ld = np.longdouble

    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=ld)

    N, X, Ic = robot.N, [], []
    for i in range(N):
        qi = ld(q[i])
        c, s = (ld(1), ld(0)) if robot.prismatic[i] else (np.cos(qi), np.sin(qi))
        R = robot.R_tree[i].astype(ld)
        E = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=ld).T @ R.T
        r = robot.p_tree[i].astype(ld) + (qi if robot.prismatic[i] else 0) * R[:, 2]
        Xi = np.zeros((6, 6), ld)
        Xi[:3, :3] = Xi[3:, 3:] = E
        Xi[3:, :3] = -E @ skew(r)
        m, C = ld(robot.mass[i]), skew(robot.com[i].astype(ld))
        Ii = np.zeros((6, 6), ld)
        Ii[:3, :3] = robot.inertia[i].astype(ld) - m * C @ C
        Ii[:3, 3:], Ii[3:, :3], Ii[3:, 3:] = m * C, m * C.T, m * np.eye(3, dtype=ld)
        X.append(Xi)
        Ic.append(Ii)
    S = [np.eye(6, dtype=ld)[:, 5 if robot.prismatic[i] else 2] for i in range(N)]
    M = np.zeros((N, N), ld)
    for i in range(N - 1, -1, -1):
        if i > 0:
            Ic[i - 1] = Ic[i - 1] + X[i].T @ Ic[i] @ X[i]
        F = Ic[i] @ S[i]
        M[i, i] = S[i] @ F
        for j in range(i, 0, -1):
            F = X[j].T @ F
            M[i, j - 1] = M[j - 1, i] = S[j - 1] @ F
    return M


@pytest.mark.parametrize("N, prismatic", [(7, ()), (12, (0, 5)), (30, (3, 17))])
def test_crba_rounds_like_extended_precision(rng, N, prismatic):
    """The compiled CRBA carries the subtrees' inertias as (m, m c, I) and moves forces
    by rotations: its M(q) is within a few rounding errors of the dense CRBA computed in
    extended precision."""
    robot = random_robot(rng, N, prismatic)
    q = rng.uniform(-2, 2, (5, N))
    M = crba(robot, q)
    for k in range(5):
        ref = _crba_extended(robot, q[k])
        assert np.abs(M[k] - ref).max() <= 4e-16 * N * float(np.abs(ref).max())


def test_ldl_rebuilds_M_and_solves(rng):
    robot = random_robot(rng, 7, (2,))
    M = crba(robot, rng.uniform(-2, 2, (3, 7)))
    L, D = ldl(M)
    np.testing.assert_allclose(L @ (D[..., None] * np.swapaxes(L, 1, 2)), M, atol=1e-14)
    assert np.all(D > 0) and np.allclose(np.triu(L[0], 1), 0) and np.allclose(np.diagonal(L[0]), 1)
    b = rng.normal(size=(3, 7))
    np.testing.assert_allclose(np.einsum("tij,tj->ti", M, ldl_solve(L, D, b)), b, atol=1e-12)


def test_link_acceleration_and_jerk_reproduce_the_plant(rng):
    """(14)-(15) from (q, q', tau_e, tau_e') against the plant (4a)-(4b): its q'' and the
    directional derivative of that q'' along the plant's own flow."""
    robot = random_robot(rng, 5, (1,))
    N = robot.N
    x = np.concatenate([rng.uniform(-1, 1, N), rng.uniform(-1, 1, N),
                        rng.uniform(-1, 1, N), rng.uniform(-1, 1, N)])
    tau = rng.normal(size=N)
    dx = plant_derivative(robot, x, tau)
    h = 1e-5
    acc = lambda y: plant_derivative(robot, y, tau)[2 * N:3 * N]
    jerk_fd = (acc(x + h * dx) - acc(x - h * dx)) / (2 * h)
    q, th, dq, dth = np.split(x, 4)
    ddq, d3q = link_acc_jerk(robot, q, dq, robot.K * (th - q), robot.K * (dth - dq))
    np.testing.assert_allclose(ddq, dx[2 * N:3 * N], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d3q, jerk_fd, rtol=1e-6, atol=1e-6 * np.abs(jerk_fd).max())


def test_controller_on_the_desired_state_gives_the_feedforward(rng):
    """With zero error v = q_d'''' and (45) is (44): the control torque equals tau_d."""
    robot = random_robot(rng, 4, (2,))
    qs = random_motion(rng, 4, 1)[:, 0]
    tau_e, dtau_e, _ = elastic_torques(robot, *qs)
    fl = FeedbackLinearization(robot, Gains.from_poles(15.0, 4))
    np.testing.assert_allclose(fl.torque(0.0, qs[0], qs[1], tau_e, dtau_e, qs),
                               ejnea(robot, *qs), rtol=1e-11)


def test_gains_from_poles_and_hurwitz():
    g = Gains.from_poles(3.0, 2)
    np.testing.assert_allclose([g.K3[0], g.K2[0], g.K1[0], g.K0[0]], [12, 54, 108, 81])
    roots = np.roots([1, g.K3[0], g.K2[0], g.K1[0], g.K0[0]])
    np.testing.assert_allclose(roots.real, -3.0, atol=1e-3)
    assert hurwitz(1, 4, 6, 4) and not hurwitz(1, 1, 1, 1) and not hurwitz(-1, 4, 6, 4)
    # the Routh conditions agree with the roots on random quartics
    rng = np.random.default_rng(3)
    for k in rng.uniform(0.01, 10, (200, 4)):
        stable = np.all(np.roots([1, k[3], k[2], k[1], k[0]]).real < 0)
        assert hurwitz(*k) == stable
    with pytest.raises(ValueError, match="not Hurwitz"):
        Gains(1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="> 0"):
        Gains.from_poles(0.0, 3)


def test_zero_initial_error_tracks_the_lwr_trajectory(lwr):
    robot, traj = lwr
    res = run(robot, traj, Gains.from_poles(20.0, robot.N), max_step=5e-4)
    assert np.abs(res.e).max() < 1e-7


def test_error_follows_the_analytic_solution(lwr):
    """Poles at -P, e(0) = e0, e'(0) = e''(0) = e'''(0) = 0:
    e(t) = e0 exp(-P t) (1 + P t + (P t)^2 / 2 + (P t)^3 / 6)."""
    robot, traj = lwr
    P, E = 12.0, 0.02
    res = run(robot, traj, Gains.from_poles(P, robot.N), initial_error=E, max_step=5e-4)
    t = res.t - res.t[0]
    e0 = -E                                     # q(0) = q_d(0) + E
    want = e0 * np.exp(-P * t) * (1 + P * t + (P * t) ** 2 / 2 + (P * t) ** 3 / 6)
    np.testing.assert_allclose(res.e, np.broadcast_to(want[:, None], res.e.shape),
                               rtol=0, atol=1e-4 * E)


def test_initial_state_has_zero_velocity_acceleration_and_jerk_errors(lwr):
    robot, traj = lwr
    x0 = initial_state(robot, traj, 0.05)
    N = robot.N
    qd = traj.evaluate(traj.times[:1], traj.si_scale(robot))[:, 0]
    q, th, dq, dth = np.split(x0, 4)
    np.testing.assert_allclose(q - qd[0], 0.05)
    ddq, d3q = link_acc_jerk(robot, q, dq, robot.K * (th - q), robot.K * (dth - dq))
    np.testing.assert_allclose([dq, ddq, d3q], qd[1:4], atol=1e-10)


def test_open_loop_feedforward_keeps_the_lwr_on_the_trajectory(lwr):
    robot, traj = lwr
    res = run(robot, traj, None)
    assert np.abs(res.e).max() < 1e-9


def test_model_mismatch_and_sampled_control_stay_bounded(tmp_path):
    """A 10 % heavier plant under continuous control (poles at -40: at -10 this mismatch
    destabilises the loop), and a 5 kHz sampled controller on the planar arm: the error
    stays small (no exactness claim)."""
    spec = yaml.safe_load(PLANAR.read_text())
    for j in spec["joints"]:
        j["link"]["mass"] *= 1.1
    heavy = ejnea_cli.load_robot(spec)
    robot, traj = ejnea_cli.load_robot(PLANAR), ejnea_cli.load_trajectory(PLANAR_TRAJ)
    res = run(robot, traj, Gains.from_poles(40.0, 2), plant=heavy, max_step=5e-4)
    assert 1e-4 < np.abs(res.e).max() < 0.02
    res = run(robot, traj, Gains.from_poles(20.0, 2), control_period=2e-4, max_step=1e-4)
    assert np.abs(res.e).max() < 1e-3


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_track_and_simulate_commands_write_their_columns(tmp_path):
    out = tmp_path / "track.csv"
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", out, "--poles", 15, "--initial-error", 0.01,
            "--max-step", 5e-4)
    assert r.exit_code == 0, r.output
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["t"] + [f"{q}_{i}" for q in ("q_d", "q", "e", "tau", "theta_m", "tau_e")
                              for i in (1, 2)]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 5:7], data[:, 1:3] - data[:, 3:5], atol=1e-15)
    np.testing.assert_allclose(data[0, 5:7], -0.01 * np.pi / 180, atol=1e-12)   # unit: deg
    out2 = tmp_path / "sim.mcap"
    r = cli("simulate", PLANAR, PLANAR_TRAJ, "-o", out2)
    assert r.exit_code == 0, r.output
    assert "drift" in r.stdout
    from ejnea_cli.io.reading import read_result
    t, series, meta = read_result(out2)
    assert meta["kind"] == "track" and meta["mode"] == "open loop"
    assert np.abs(series["e"]).max() < 1e-8


@pytest.mark.parametrize("args,fragment", [
    (["--poles", "0"], "--poles: must be in [0.001, 10000]"),
    (["--poles", "-3"], "--poles: must be in [0.001, 10000]"),
    (["--poles", "1e-300"], "--poles: must be in [0.001, 10000] (1/s), got 1e-300"),
    (["--control-period", "0.003"], "does not divide the sample time"),
    (["--control-period", "-0.001"], "does not divide the sample time"),
    (["--plant", str(LWR)], "has 7 joints"),
    (["--gains", "GAINS"], "not Hurwitz"),
    (["--poles", "3", "--gains", "GAINS"], "not both"),
])
def test_bad_control_inputs_give_one_line_and_write_nothing(tmp_path, args, fragment):
    gains = tmp_path / "gains.yaml"
    gains.write_text("K0: 1\nK1: 1\nK2: 1\nK3: 1\n")
    out = tmp_path / "out.csv"
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", out, *[str(gains) if a == "GAINS" else a for a in args])
    assert r.exit_code != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], r.stderr
    assert not out.exists()
