"""Edges a probe found (issue 14), each reproduced in a real process of the installed
command or through the loader, as a user meets them."""
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ejnea_cli
from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ

EJNEA = [sys.executable, "-m", "ejnea_cli"]


def test_a_closed_pipe_ends_validate_quietly(tmp_path):
    """`ejnea validate a b c | head -1`: once the reader has gone, no 'internal error:
    BrokenPipeError' for the later files; the exit status is that of SIGPIPE."""
    files = [str(LWR)] * 2000          # far more than a pipe holds
    p = subprocess.Popen(EJNEA + ["validate"] + files, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=tmp_path)
    first = p.stdout.readline()
    p.stdout.close()                   # what `head -1` does after its line
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert first.startswith(str(LWR).encode())
    assert err == "" and p.returncode == 141, (p.returncode, err[:300])


MERGE = """
name: merged
joints:
  - name: j1
    type: revolute
    dh: {alpha: 0, a: 0.5, d: 0, theta: 0}
    link: {mass: 1.0, com: [-0.25, 0, 0], inertia: [0.01, 0, 0, 0.02, 0, 0.02]}
    drive: &drive {inertia: 0.5, stiffness: 500}
  - name: j2
    type: revolute
    dh: {alpha: 0, a: 0.4, d: 0, theta: 0}
    link: {mass: 0.8, com: [-0.2, 0, 0], inertia: [0.01, 0, 0, 0.02, 0, 0.02]}
    drive: {<<: *drive, stiffness: 250}
"""


def test_a_yaml_merge_key_with_an_override_is_the_standard_idiom(tmp_path):
    spec = tmp_path / "merged.yaml"
    spec.write_text(MERGE)
    robot = ejnea_cli.load_robot(spec)
    assert robot.K.tolist() == [500.0, 250.0] and robot.B.tolist() == [0.5, 0.5]
    twice = MERGE.replace("{<<: *drive, stiffness: 250}", "{inertia: 0.5, stiffness: 250, "
                                                          "stiffness: 300}")
    spec.write_text(twice)
    with pytest.raises(ejnea_cli.SpecError, match="duplicate key 'stiffness'"):
        ejnea_cli.load_robot(spec)


def test_more_workers_than_cores_is_said_and_capped_at_the_jobs(tmp_path):
    p = subprocess.run(EJNEA + ["batch", "--robot", str(LWR), str(LWR_TRAJ), "-o",
                                str(tmp_path / "out"), "-j", "200"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "warning: -j 200 is more than the" in p.stderr
    assert "(at most 1, one per job, start)" in p.stderr
    assert (tmp_path / "out" / f"kuka_lwr__lwr_rest_to_rest.csv").is_file()


URDF = """<robot name="one">
  <link name="base"/>
  <link name="arm"><inertial><mass value="1.5"/><origin xyz="0.2 0.1 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="AXIS"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>
</robot>
"""


def _urdf_robot(tmp_path, axis):
    (tmp_path / "one.urdf").write_text(URDF.replace("AXIS", axis))
    spec = tmp_path / "one.yaml"
    spec.write_text("urdf: one.urdf\nbase_link: base\ntip_link: arm\n"
                    "drives: {default: {inertia: 0.1, stiffness: 100}}\n")
    return spec


@pytest.mark.parametrize("axis", ["1e300 1e300 1e300", "3 3 3",
                                  "1.7e308 1.7e308 1.7e308"])
def test_a_huge_urdf_axis_is_its_direction(tmp_path, axis):
    """Normalised after scaling, so it is the axis 1 1 1 exactly, and nothing overflows
    (no warning reaches stderr): in a real process, as the command reads it."""
    traj = tmp_path / "t.yaml"
    traj.write_text("duration: 1.0\nsample_time: 0.1\nstart: [0]\ngoal: [1]\n")
    outs = []
    for name, a in (("big", axis), ("ones", "1 1 1")):
        d = tmp_path / name
        d.mkdir()
        p = subprocess.run(EJNEA + ["feedforward", str(_urdf_robot(d, a)), str(traj), "-o",
                                    str(d / "o.csv")], capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
        assert p.returncode == 0 and p.stderr == "", p.stderr
        outs.append((d / "o.csv").read_bytes())
    assert outs[0] == outs[1]


def _feedforward(tmp_path, out, *extra):
    return subprocess.run(EJNEA + ["feedforward", str(PLANAR), str(PLANAR_TRAJ), "-o", str(out)]
                          + list(extra), capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)


def test_a_device_or_fifo_is_written_into_never_replaced(tmp_path):
    """-o onto a character device (here /dev/null through a link, and a node of our own
    where we may make one) or a FIFO writes into it; the node itself stays."""
    import os
    import stat
    import threading
    link = tmp_path / "mynull"
    link.symlink_to("/dev/null")
    p = _feedforward(tmp_path, link, "--format", "csv")
    assert p.returncode == 0, p.stderr
    assert link.is_symlink() and os.readlink(link) == "/dev/null"
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo, "rb").read()))
    reader.start()
    p = _feedforward(tmp_path, fifo)
    reader.join(60)
    assert p.returncode == 0, p.stderr
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert got and got[0].startswith(b"t,q_1,q_2,")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["mynull", "pipe.csv"]


def test_a_link_to_a_file_replaces_the_target_and_keeps_the_link(tmp_path):
    import os
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(real.name)
    p = _feedforward(tmp_path, link)
    assert p.returncode == 0, p.stderr
    assert link.is_symlink() and os.readlink(link) == "real.csv"
    assert real.read_text().startswith("t,q_1")


@pytest.mark.parametrize("mode", [0o600, 0o444, 0o640])
def test_a_rerun_keeps_the_existing_files_mode(tmp_path, mode):
    import os
    import stat
    out = tmp_path / "r.csv"
    out.write_text("old")
    os.chmod(out, mode)
    p = _feedforward(tmp_path, out)
    assert p.returncode == 0, p.stderr
    assert stat.S_IMODE(os.stat(out).st_mode) == mode
    assert out.read_text().startswith("t,q_1")


def test_a_long_output_name_that_the_file_system_takes_is_written(tmp_path):
    out = tmp_path / ("r" * 246 + ".csv")          # 250 characters: NAME_MAX is 255
    p = _feedforward(tmp_path, out)
    assert p.returncode == 0, p.stderr
    assert out.is_file() and [x.name for x in tmp_path.iterdir()] == [out.name]


def test_an_output_that_is_an_input_or_another_output_is_refused(tmp_path):
    """By inode, not by name: the robot spec through another name (a hard link), the
    trajectory itself, and the figures' file as the result file; nothing is changed."""
    import os
    import shutil
    robot, traj = tmp_path / "r.yaml", tmp_path / "t.yaml"
    shutil.copy(PLANAR, robot)
    shutil.copy(PLANAR_TRAJ, traj)
    alias = tmp_path / "alias.csv"
    os.link(robot, alias)
    before = {p: p.read_bytes() for p in (robot, traj)}
    for out, extra, says in [(alias, [], "is an input of this run"),
                             (traj, ["--format", "csv"], "is an input of this run"),
                             (tmp_path / "x.pdf", ["--format", "csv", "--plot",
                                                   str(tmp_path / "x.pdf")],
                              "is also where this run writes")]:
        p = subprocess.run(EJNEA + ["feedforward", str(robot), str(traj), "-o", str(out)]
                           + extra, capture_output=True, text=True, cwd=tmp_path, timeout=300)
        assert p.returncode == 1 and p.stderr.startswith("error: ") and says in p.stderr, p.stderr
        assert p.stderr.count("\n") == 1
    assert {p: p.read_bytes() for p in (robot, traj)} == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["alias.csv", "r.yaml", "t.yaml"]
    p = subprocess.run(EJNEA + ["track", str(robot), str(traj), "-o", str(robot), "--format",
                                "csv"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 1 and "is an input of this run" in p.stderr
    assert robot.read_bytes() == before[robot]


def test_a_failing_plot_writes_no_result_and_keeps_an_old_one(tmp_path):
    """The result and its figures succeed or fail together: figures that cannot be
    written (under /proc, where no directory can be made) leave no result, and an
    existing result is kept byte for byte."""
    out = tmp_path / "res.csv"
    for plot in ("/proc/ejnea-figs", "/proc/ejnea-figs.pdf"):
        p = _feedforward(tmp_path, out, "--plot", plot)
        assert p.returncode == 1 and p.stderr.startswith(f"error: {plot}"), p.stderr
        assert not out.exists()
    out.write_bytes(b"precious")
    p = _feedforward(tmp_path, out, "--plot", "/proc/ejnea-figs")
    assert p.returncode == 1 and out.read_bytes() == b"precious"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["res.csv"]


def test_a_partly_failing_plot_leaves_no_mix_of_old_and_new_figures(tmp_path):
    out = tmp_path / "res.csv"
    assert _feedforward(tmp_path, out).returncode == 0
    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "fig1_positions.png").write_bytes(b"old figure")
    (figs / "fig4_motor_torques.png").mkdir()          # this one cannot be written
    p = subprocess.run(EJNEA + ["plot", str(out), "-o", str(figs)], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 1 and "fig4_motor_torques.png: is a directory" in p.stderr, p.stderr
    assert (figs / "fig1_positions.png").read_bytes() == b"old figure"
    assert sorted(x.name for x in figs.iterdir()) == ["fig1_positions.png",
                                                       "fig4_motor_torques.png"]


# ---- signals and what a killed run leaves (point 3) ----------------------------------

LONG = """name: long
unit: rad
sample_time: 0.0001
duration: 120
start: [0, 0, 0, 0, 0, 0, 0]
goal: [1, 1, 1, 1, 1, 1, 1]
"""


def _parts(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.endswith(".part"))


def _wait_for(predicate, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _started_feedforward(tmp_path, out="big.csv"):
    (tmp_path / "long.yaml").write_text(LONG)
    p = subprocess.Popen(EJNEA + ["feedforward", str(LWR), "long.yaml", "-o", out],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: _parts(tmp_path)), "no temporary file appeared"
    time.sleep(0.3)
    return p


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_term_and_hup_stop_like_ctrl_c(tmp_path, sig):
    """One line, exit 128 + the signal, the temporary file removed, no result."""
    signum = getattr(signal, sig)
    p = _started_feedforward(tmp_path)
    p.send_signal(signum)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 128 + signum, err
    assert err == f"error: stopped by {sig}; no output written\n"
    assert _parts(tmp_path) == [] and not (tmp_path / "big.csv").exists()


def test_a_killed_runs_temporary_file_goes_with_the_next_run(tmp_path):
    """SIGKILL cannot be caught: its `.part` stays until the same output is written
    again.  A temporary file whose writer still runs (here: this process), or that
    someone holds locked, is never touched."""
    p = _started_feedforward(tmp_path, "r.csv")
    p.kill()
    p.wait(timeout=30)
    (stale,) = _parts(tmp_path)
    assert stale.startswith(f".r.csv.{p.pid}.")
    alive = tmp_path / f".r.csv.{os.getpid()}.abcdefgh.part"       # a run in progress
    alive.write_text("x")
    dead = _dead_pid()
    locked = tmp_path / f".r.csv.{dead}.lockedxy.part"              # e.g. another host's
    locked.write_text("x")
    other = tmp_path / f".other.csv.{dead}.abcdefgh.part"           # not this output's
    other.write_text("x")
    with open(locked) as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        r = subprocess.run(EJNEA + ["feedforward", str(PLANAR), str(PLANAR_TRAJ), "-o", "r.csv"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert _parts(tmp_path) == sorted([alive.name, locked.name, other.name])


def _dead_pid():
    """The pid of a process that has ended."""
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def _manifest(tmp_path, jobs=4):
    (tmp_path / "t").mkdir()
    for k in range(jobs):
        (tmp_path / "t" / f"l{k}.yaml").write_text(LONG)
    (tmp_path / "m.yaml").write_text(f"output_dir: out\njobs:\n  - {{robot: '{LWR}', "
                                     "trajectory: 't/*.yaml'}\n")


def _children(pid):
    kids = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat_file.parent.name))
    return kids


def _gone(pids):
    return all(not Path(f"/proc/{k}").exists() or
               Path(f"/proc/{k}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
               for k in pids)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_batch_workers_end_with_their_batch(tmp_path, sig):
    """SIGTERM: the batch stops like on Ctrl-C (one line, exit 143).  SIGKILL: nothing
    can be said, but the workers still stop their jobs (no `.part` left) and exit, and so
    does the resource tracker."""
    _manifest(tmp_path)
    p = subprocess.Popen(EJNEA + ["batch", "m.yaml", "-j", "2"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = tmp_path / "out"
    assert _wait_for(lambda: out.is_dir() and len(_parts(out)) == 2)
    kids = _children(p.pid)
    assert len(kids) >= 2
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=30)
    assert _wait_for(lambda: _gone(kids), 15), [Path(f"/proc/{k}/cmdline").read_bytes()
                                                 for k in kids if Path(f"/proc/{k}").exists()]
    assert _wait_for(lambda: _parts(out) == [], 5)
    if sig == "SIGTERM":
        assert p.returncode == 143
        assert err.endswith("(rerun with --skip-existing to resume)\n")
        assert err.startswith("error: stopped by SIGTERM after 0 of 4 jobs") and err.count("\n") == 1
    else:
        assert p.returncode == -signal.SIGKILL and "Traceback" not in err


def test_skip_existing_removes_what_a_killed_run_left(tmp_path):
    _manifest(tmp_path, jobs=1)
    (tmp_path / "t" / "l0.yaml").write_text(PLANAR_TRAJ.read_text())
    (tmp_path / "m.yaml").write_text(f"output_dir: out\njobs:\n  - {{robot: '{PLANAR}', "
                                     "trajectory: 't/*.yaml'}\n")
    r = subprocess.run(EJNEA + ["batch", "m.yaml"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (result,) = (tmp_path / "out").glob("*__*.csv")
    stale = tmp_path / "out" / f".{result.name}.{_dead_pid()}.abcdefgh.part"
    stale.write_text("half")
    r = subprocess.run(EJNEA + ["batch", "m.yaml", "--skip-existing"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stdout and not stale.exists()
