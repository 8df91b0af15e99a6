"""The motor-side PD controller against the engine's own quantities, runs that diverge,
the fastest elastic mode against the plant's linearisation, and the command line's units,
warnings and progress (issue 17)."""
import subprocess
import sys

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import ejnea_cli
from ejnea_cli.app.cli import main
from ejnea_cli.control import (PD, Diverged, elastic_modes, initial_state,
                               plant_derivative, run)
from ejnea_cli.core.engine import rigid_torque
from ejnea_cli.core.nominal import feedforward
from ejnea_cli.io.reading import read_result

from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ, on_a_terminal, random_robot

DEG = np.pi / 180


@pytest.fixture(scope="module")
def planar():
    return ejnea_cli.load_robot(PLANAR), ejnea_cli.load_trajectory(PLANAR_TRAJ)


def heavier(path, factor=1.1):
    """The spec of `path` with every link `factor` times heavier."""
    spec = yaml.safe_load(path.read_text())
    for j in spec["joints"]:
        j["link"]["mass"] *= factor
    return spec


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, code):
    assert r.exit_code == code, r.output
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: "), r.stderr
    return lines[-1]


# ---- the PD controller ---------------------------------------------------------------

def test_elastic_pd_on_the_exact_model_is_the_open_loop_run(planar):
    """From the exact initial state the plant under tau_d alone (open loop) keeps
    theta_m = theta_m,d, so the PD terms vanish: the PD run is the open-loop run, and its
    motor positions are the feedforward's theta_m,d (computed by the engine)."""
    robot, traj = planar
    open_loop = run(robot, traj, None, max_step=5e-4)
    pd = run(robot, traj, PD(300.0, 20.0), max_step=5e-4)
    np.testing.assert_allclose(pd.q, open_loop.q, rtol=0, atol=1e-8)   # both drift ~1e-10
    np.testing.assert_allclose(pd.tau, open_loop.tau, rtol=0, atol=1e-6)
    np.testing.assert_allclose(pd.theta_m, feedforward(robot, traj).theta_m, rtol=0, atol=1e-9)


@pytest.mark.parametrize("ff", ["elastic", "rigid", "none"])
def test_pd_torque_is_the_feedforward_plus_the_pd_terms(planar, ff):
    """The first applied torque against the formula, from the engine: tau_ff(q_d) (tau_d,
    or the rigid RNEA; for `none` the rigid RNEA at the measured q at rest) plus
    KP (theta_m,ref - theta_m) + KD (theta_m,ref' - theta_m') at the initial state."""
    robot, traj = planar
    kp, kd, E = np.array([400.0, 250.0]), np.array([30.0, 12.0]), np.array([0.02, -0.03])
    res = run(robot, traj, PD(kp, kd, ff), initial_error=E, max_step=5e-4)
    q, th, dq, dth = np.split(initial_state(robot, traj, E), 4)
    nominal = feedforward(robot, traj)
    qd = traj.evaluate(traj.times[:1], traj.si_scale(robot))[:, 0]
    zero = np.zeros(2)
    tau_ff, ref, dref = {
        "elastic": (nominal.tau[0], nominal.theta_m[0], nominal.dtheta_m[0]),
        "rigid": (rigid_torque(robot, qd[0], qd[1], qd[2]), qd[0], qd[1]),
        "none": (rigid_torque(robot, q, zero, zero), qd[0], qd[1])}[ff]
    np.testing.assert_allclose(res.tau[0], tau_ff + kp * (ref - th) + kd * (dref - dth),
                               rtol=1e-12, atol=1e-10)


def test_pd_on_the_lwr_elastic_tracks_rigid_and_none_do_not():
    """Issue 17's figures, as relations: kp 2000, kd 60, exact model: `elastic` tracks to
    integration accuracy, `rigid` and `none` leave errors of the order of the
    deflections phi_d (the engine's feedforward); a 10 % heavier plant: `elastic` still
    well ahead of `rigid`."""
    robot, traj = ejnea_cli.load_robot(LWR), ejnea_cli.load_trajectory(LWR_TRAJ)
    heavy = ejnea_cli.load_robot(heavier(LWR))
    phi = np.abs(feedforward(robot, traj).phi).max()
    err = {ff: np.abs(run(robot, traj, PD(2000.0, 60.0, ff), max_step=5e-4).e).max()
           for ff in ("elastic", "rigid", "none")}
    assert err["elastic"] <= 1e-6
    assert err["rigid"] >= 100 * err["elastic"] and err["none"] >= 100 * err["elastic"]
    assert 0.3 * phi < err["rigid"] < 3 * phi and 0.3 * phi < err["none"] < 3 * phi
    e_heavy = {ff: np.abs(run(robot, traj, PD(2000.0, 60.0, ff), plant=heavy,
                              max_step=5e-4).e).max() for ff in ("elastic", "rigid")}
    assert 5 * e_heavy["elastic"] < e_heavy["rigid"]


def test_pd_gains_are_checked():
    with pytest.raises(ValueError, match="kp: must be finite numbers >= 0"):
        PD(-1.0, 2.0)
    with pytest.raises(ValueError, match="feedforward: must be one of elastic, rigid, none"):
        PD(1.0, 2.0, "exact")


# ---- divergence ----------------------------------------------------------------------

def test_a_run_stops_at_the_first_step_beyond_max_error(planar):
    """A 30 % heavier plant under PD without feedforward, the limit 0.5 deg: the run stops
    between the samples where the unlimited run first exceeds it, on that joint, and
    what it kept is the unlimited run's start, bit for bit."""
    robot, traj = planar
    heavy = ejnea_cli.load_robot(heavier(PLANAR, 1.3))
    gains, limit = PD(200.0, 20.0, "none"), 0.5 * DEG
    full = run(robot, traj, gains, plant=heavy, max_step=5e-4, max_error=np.inf)
    over = np.abs(full.e) > limit
    k = int(np.flatnonzero(over.any(axis=1))[0])
    with pytest.raises(Diverged) as info:
        run(robot, traj, gains, plant=heavy, max_step=5e-4, max_error=limit)
    d = info.value
    assert full.t[k - 1] < d.t <= full.t[k] and d.joint == int(np.argmax(np.abs(full.e[k])))
    assert abs(d.error) > limit and d.max_error == limit
    assert len(d.result.t) == k
    for name in ("q", "tau", "theta_m", "e"):
        np.testing.assert_array_equal(getattr(d.result, name), getattr(full, name)[:k])


def test_an_unstable_step_gives_a_non_finite_state_and_no_nan_in_the_result():
    """RK4 at h omega = 3.1 > 2.83 on the LWR's wrist mode blows up."""
    robot, traj = ejnea_cli.load_robot(LWR), ejnea_cli.load_trajectory(LWR_TRAJ)
    with pytest.raises(Diverged) as info:
        run(robot, traj, None, max_step=1.25e-3, max_error=np.inf)
    d = info.value
    assert d.error is None and "not finite" in str(d) and d.t < 1.0
    assert np.isfinite(d.result.table()).all()


def test_diverged_runs_exit_4_and_write_only_with_keep_partial(tmp_path):
    plant = tmp_path / "heavier.yaml"
    plant.write_text(yaml.safe_dump(heavier(PLANAR, 1.3)))
    args = ["track", PLANAR, PLANAR_TRAJ, "--plant", plant, "--controller", "pd", "--kp", 200,
            "--kd", 20, "--feedforward", "none", "--max-error", 0.5, "--max-step", 5e-4]
    out = tmp_path / "t.csv"
    line = one_error_line(cli(*args, "-o", out), 4)
    assert "track diverged at t = " in line and " s: joint shoulder: " in line
    assert "exceeded 0.5 deg (--max-error)" in line and "no output written" in line
    assert not out.exists()
    out = tmp_path / "t.mcap"
    line = one_error_line(cli(*args, "-o", out, "--keep-partial"), 4)
    t, series, meta = read_result(out)
    assert f"wrote the {len(t)} samples before it" in line and 0 < len(t) < 701
    assert meta["diverged"] in line and meta["samples"] == str(len(t))
    assert np.isfinite(series["e"]).all() and np.abs(series["e"]).max() <= 0.5 * DEG


def test_unstable_step_warns_then_diverges_on_the_command_line(tmp_path):
    """The fastest elastic mode (the wrist's, ~2500 rad/s) against an RK4 step of
    1.25 ms: a warning, then exit status 4 and no file."""
    out = tmp_path / "s.csv"
    r = cli("simulate", LWR, LWR_TRAJ, "-o", out, "--max-step", 1.25e-3)
    line = one_error_line(r, 4)
    assert "simulate diverged at t = " in line and "joint j7" in line
    warning = [x for x in r.stderr.splitlines() if x.startswith("warning: ")]
    assert len(warning) == 1 and "fastest elastic mode" in warning[0]
    assert "mostly joint j7" in warning[0] and "--max-step" in warning[0]
    assert not out.exists()


def test_the_fastest_elastic_mode_is_the_plants_linearisation(rng):
    """Without gravity or friction, at rest, the Jacobian of (4a)-(4b) (by central
    differences of the plant) has eigenvalues +-i omega for the elastic modes and 0
    for the rigid motions."""
    robot = random_robot(rng, 4, gravity=np.zeros(3))
    q = rng.uniform(-1, 1, 4)
    x0, tau, h = np.concatenate([q, q, np.zeros(8)]), np.zeros(4), 1e-6
    J = np.stack([(plant_derivative(robot, x0 + h * e, tau)
                   - plant_derivative(robot, x0 - h * e, tau)) / (2 * h) for e in np.eye(16)],
                 axis=1)
    lam = np.linalg.eigvals(J)
    omega = elastic_modes(robot, q)[0]
    np.testing.assert_allclose(np.sort(np.abs(lam.imag))[-8::2], omega, rtol=1e-6)
    np.testing.assert_allclose(lam.real, 0, atol=1e-6 * omega.max())


def test_sampled_feedback_linearization_warns_about_the_fast_mode(tmp_path):
    """The planar arm's fastest mode is 122 rad/s: a 5 ms control period holds 0.61 rad
    of it (> 0.5); the PD controller is not warned about."""
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", tmp_path / "t.csv", "--control-period", 0.005,
            "--max-step", 5e-4)
    assert r.exit_code == 0, r.output
    (warning,) = r.stderr.strip().splitlines()
    assert warning.startswith("warning: the fastest elastic mode at the start pose (121.8 "
                              "rad/s") and "--control-period 0.005 s (omega DT = 0.61" in warning
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", tmp_path / "p.csv", "--control-period", 0.005,
            "--controller", "pd", "--kp", 300, "--kd", 20, "--max-step", 5e-4)
    assert r.exit_code == 0 and r.stderr == ""


# ---- units, options ---------------------------------------------------------------------

def test_errors_print_and_initial_errors_read_in_the_trajectorys_unit(tmp_path):
    out = tmp_path / "t.csv"
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", out, "--initial-error", "0.5,-0.25",
            "--max-step", 5e-4)
    assert r.exit_code == 0, r.output
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    e = data[:, 5:7]                                          # rad, as every output
    np.testing.assert_allclose(e[0], [-0.5 * DEG, 0.25 * DEG], atol=1e-12)
    largest, final = np.abs(e).max() / DEG, np.abs(e[-1]).max() / DEG
    assert f"largest |e| {largest:.3g} deg, final |e| {final:.3g} deg" in r.stdout
    r = cli("simulate", PLANAR, PLANAR_TRAJ, "-o", out)
    drift = np.abs(np.loadtxt(out, delimiter=",", skiprows=1)[:, 5:7]).max(axis=0) / DEG
    assert "drift max |q - q_d| per joint (deg): " + " ".join(f"{d:.3g}" for d in drift) \
        in r.stdout


@pytest.mark.parametrize("args,fragment", [
    (["--controller", "pd", "--kp", "100"], "--controller pd needs --kp and --kd"),
    (["--kp", "100", "--kd", "3"], "are for --controller pd"),
    (["--controller", "pd", "--kp", "100", "--kd", "3", "--poles", "5"], "for --controller fl"),
    (["--controller", "pd", "--kp", "-1", "--kd", "3"], "--kp: must be >= 0, got '-1'"),
    (["--controller", "pd", "--kp", "1,2,3", "--kd", "3"], "--kp: expected a finite number or 2"),
    (["--initial-error", "1,x"], "--initial-error: expected a finite number or 2"),
    (["--initial-error", "nan"], "--initial-error: expected a finite number"),
    (["--initial-error", "60"], "60 deg on joint shoulder exceeds --max-error 57.3 deg"),
    (["--max-error", "0"], "--max-error: must be > 0"),
    (["--controller", "pid"], "'pid' is not one of 'fl', 'pd'"),
])
def test_bad_pd_and_divergence_options(tmp_path, args, fragment):
    out = tmp_path / "out.csv"
    r = cli("track", PLANAR, PLANAR_TRAJ, "-o", out, *args)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], r.stderr
    assert not out.exists()


# ---- first use and long runs ---------------------------------------------------------

def _on_a_terminal(args):
    """(the finished process, what it wrote to stderr) of `ejnea ARGS` whose stderr is a
    pseudo-terminal."""
    return on_a_terminal([sys.executable, "-m", "ejnea_cli"] + args)


def test_progress_bar_on_a_terminal_only(tmp_path):
    """A run of more than one compiled call (here 35 000 RK4 steps) draws a bar on a
    terminal's stderr, and nothing elsewhere."""
    args = ["simulate", str(PLANAR), str(PLANAR_TRAJ), "-o", str(tmp_path / "s.csv")]
    p, seen = _on_a_terminal(args)
    assert p.returncode == 0
    assert b"simulate" in seen and b"100%" in seen
    r = cli(*args)
    assert r.exit_code == 0 and r.stderr == ""


# ---- the README ------------------------------------------------------------------------

def test_a_long_feedforward_shows_its_progress_on_a_terminal_only(tmp_path):
    """More than ten chunks of samples: a bar on a terminal's stderr, nothing in a pipe."""
    (tmp_path / "long.yaml").write_text("name: long\nunit: rad\nsample_time: 0.0005\n"
                                        "duration: 60\nstart: [0, 0]\ngoal: [1, 1]\n")
    args = ["feedforward", str(PLANAR), str(tmp_path / "long.yaml"), "-o", str(tmp_path / "f.csv")]
    p, seen = _on_a_terminal(args)
    assert p.returncode == 0 and b"feedforward" in seen and b"100%" in seen
    r = subprocess.run([sys.executable, "-m", "ejnea_cli"] + args, capture_output=True)
    assert r.returncode == 0 and r.stderr == b""


def test_plot_of_a_large_result_shows_its_reading_on_a_terminal(tmp_path, monkeypatch):
    """A result above the size from which `plot` shows progress (made small here): a bar
    while it is read, on a terminal only."""
    from ejnea_cli.app import commands
    r = subprocess.run([sys.executable, "-m", "ejnea_cli", "feedforward", str(PLANAR),
                        str(PLANAR_TRAJ), "-o", str(tmp_path / "f.csv")], capture_output=True)
    assert r.returncode == 0
    seen = []
    monkeypatch.setattr(commands, "PLOT_BAR_BYTES", 1000)
    monkeypatch.setattr(commands.sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(commands.click, "progressbar", _RecordingBar.make(seen))
    commands.plot(str(tmp_path / "f.csv"), str(tmp_path / "figs"), None, (), None)
    assert seen and seen[-1] == 1000 and (tmp_path / "figs").is_dir()


class _RecordingBar:
    """click.progressbar's stand-in: records the position after each update."""

    @staticmethod
    def make(seen):
        class Bar:
            def __init__(self, length, label, file):
                self.pos = 0

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                return False

            def update(self, n):
                self.pos += n
                seen.append(self.pos)
        return Bar
