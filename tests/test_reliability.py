"""Edges a probe found (issue 14), each reproduced in a real process of the installed
command or through the loader, as a user meets them."""
import subprocess
import sys
from pathlib import Path

import pytest

import ejnea_cli
from conftest import LWR, LWR_TRAJ, PLANAR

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
