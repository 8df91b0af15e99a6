"""Edge cases found in review: each must be one line `error: ...`, nothing written."""
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import ejnea_cli
from ejnea_cli.app.cli import main

from conftest import PLANAR, PLANAR_TRAJ


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, fragment):
    assert r.exit_code != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], r.stderr
    assert "Traceback" not in r.output


@pytest.mark.parametrize("spec,fragment", [
    ("duration: 1\nsample_time: 0.5\nstart: [-1e308, 0]\ngoal: [1e308, 0]\n", "too large"),
    ("duration: 1.0e-80\nsample_time: 0.5e-80\nstart: [0, 0]\ngoal: [1, 1]\n",
     "is not finite at t = "),
], ids=["overflowing-spec", "non-finite-result"])
def test_extreme_trajectories_are_refused_not_written(tmp_path, spec, fragment):
    traj = tmp_path / "extreme.yaml"
    traj.write_text(spec)
    out = tmp_path / "o.mcap"
    one_error_line(cli("feedforward", PLANAR, traj, "-o", out), fragment)
    assert not out.exists()


@pytest.mark.parametrize("args,fragment", [
    (["--poles", "inf"], "--poles"),
    (["--poles", "1e80"], "--poles"),
    (["--initial-error", "nan"], "--initial-error"),
    (["--max-step", "1e-12"], "--max-step"),
    (["--control-period", "1e-9"], "--control-period"),
])
def test_bad_track_options(tmp_path, args, fragment):
    out = tmp_path / "t.csv"
    one_error_line(cli("track", PLANAR, PLANAR_TRAJ, "-o", out, *args), fragment)
    assert not out.exists()


def test_a_large_max_step_means_one_step_per_sample(tmp_path):
    r = cli("simulate", PLANAR, PLANAR_TRAJ, "-o", tmp_path / "s.csv", "--max-step", "1e9")
    assert r.exit_code == 0 and "RK4 step 0.005 s" in r.stdout


def test_sample_and_hold_records_a_fresh_last_torque():
    from ejnea_cli.control import Gains, run
    robot, traj = ejnea_cli.load_robot(PLANAR), ejnea_cli.load_trajectory(PLANAR_TRAJ)
    res = run(robot, traj, Gains.from_poles(20.0, 2), control_period=traj.sample_time,
              max_step=5e-4)
    assert not np.array_equal(res.tau[-1], res.tau[-2])


def test_a_bad_plot_target_fails_before_writing_the_result(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    out = tmp_path / "o.csv"
    r = cli("feedforward", PLANAR, PLANAR_TRAJ, "-o", out, "--plot", blocker / "figs")
    one_error_line(r, "is not a directory")
    assert not out.exists()


def test_yaml_merge_keys_are_understood(tmp_path):
    src = tmp_path / "t.yaml"
    src.write_text("<<: {unit: deg, sample_time: 0.01}\nduration: 1\nstart: [0, 0]\n"
                   "goal: [10, 20]\n")
    r = cli("validate", src)
    assert r.exit_code == 0 and "unit deg" in r.stdout, r.output


@pytest.mark.parametrize("poly,fragment", [
    ({}, "must not be empty"),
    ({1: 100, 23: 1.0}, "power 23 is above 21"),
    ([100] + [1.0] * 11, "powers above 21"),
])
def test_spring_polynomials_are_bounded(tmp_path, poly, fragment):
    spec = yaml.safe_load(PLANAR.read_text())
    spec["joints"][0]["drive"]["stiffness"] = {"polynomial": poly}
    src = tmp_path / "r.yaml"
    src.write_text(yaml.safe_dump(spec))
    one_error_line(cli("validate", src), fragment)


def test_batch_manifest_in_a_directory_with_glob_characters(tmp_path):
    d = tmp_path / "run[1]"
    d.mkdir()
    (d / "r.yaml").write_text(PLANAR.read_text())
    (d / "t.yaml").write_text(PLANAR_TRAJ.read_text())
    (d / "m.yaml").write_text("output_dir: out\njobs:\n  - {robot: r.yaml, trajectory: t*.yaml}\n")
    r = cli("batch", d / "m.yaml", "-j", "1")
    assert r.exit_code == 0, r.output
    assert (d / "out" / "r__t.csv").exists()


def test_prismatic_deflections_appear_in_the_summary(tmp_path):
    spec = yaml.safe_load(PLANAR.read_text())
    spec["joints"][1]["type"] = "prismatic"
    src = tmp_path / "rp.yaml"
    src.write_text(yaml.safe_dump(spec))
    traj = tmp_path / "t.yaml"
    traj.write_text("duration: 1\nsample_time: 0.01\nstart: [0, 0]\ngoal: [1, 0.1]\n")
    r = cli("feedforward", src, traj, "-o", tmp_path / "o.csv")
    assert r.exit_code == 0 and "mm (prismatic)" in r.stdout

