"""Robots from URDF (ejnea_cli/urdf.py, the `urdf:` form of a robot spec).

- the Franka panda URDF of the `example-robot-data` package against Pinocchio's `rnea`
  on the same URDF with the finger joints stripped: tau_e to 1e-9 relative; tau_e' and
  tau_e'' against 5-point finite differences of Pinocchio's rnea along smooth motions;
- random URDF chains (revolute, continuous, prismatic; arbitrary origins, axes, inertial
  frames; fixed links on, beside and beyond the chain; a moving branch beyond the tip)
  against Pinocchio, which merges fixed joints by its own code;
- the LWR written as URDF (robots/kuka_lwr.urdf) against robots/kuka_lwr.yaml to 1e-12;
- URDF joint names in MCAP metadata and plot legends; bad input as one error line.

The Pinocchio tests skip when `pin` or `example-robot-data` (test extras) are missing.
"""
from __future__ import annotations

import importlib.metadata
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import ejnea_cli as ej
from ejnea_cli.app.cli import main
from ejnea_cli.core.engine import ejnea2, elastic_torques
from ejnea_cli.core.model import PRISMATIC
from ejnea_cli.io.specs import SpecError
from ejnea_cli.io.urdf import axis_rotation, rpy_matrix

from conftest import LWR, LWR_TRAJ, ROOT, random_inertia, smooth_path

PANDA_SPEC = ROOT / "robots" / "panda_elastic.yaml"
PANDA_COPY = ROOT / "robots" / "panda.urdf"
LWR_URDF_SPEC = ROOT / "robots" / "kuka_lwr_urdf.yaml"
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_DRIVES = {"default": {"inertia": 0.3, "stiffness": 5000}}


# ---- helpers -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio")


@pytest.fixture(scope="module")
def panda_urdf() -> Path:
    """panda.urdf as shipped by the example-robot-data package."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install '.[test]')")
    for f in files:
        if str(f).endswith("robots/panda_description/urdf/panda.urdf"):
            return Path(f.locate())
    pytest.skip("example-robot-data has no panda_description/urdf/panda.urdf")


def strip_moving_branches(xml_text: str, joints) -> str:
    """The URDF without the named joints and every link below them."""
    root = ET.fromstring(xml_text)
    by_parent = {}
    for j in root.findall("joint"):
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
    doomed_links, stack = set(), [j.find("child").get("link") for j in root.findall("joint")
                                  if j.get("name") in joints]
    while stack:
        link = stack.pop()
        doomed_links.add(link)
        stack += [j.find("child").get("link") for j in by_parent.get(link, [])]
    for el in list(root):
        if (el.tag == "link" and el.get("name") in doomed_links) or (
                el.tag == "joint" and (el.get("name") in joints
                                       or el.find("child").get("link") in doomed_links)):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def pin_vectors(model, q):
    """Pinocchio's configuration of joint values q (continuous joints are cos, sin)."""
    out = np.zeros(model.nq)
    for k, jm in enumerate(model.joints[1:]):
        if jm.nq == 2:
            out[jm.idx_q:jm.idx_q + 2] = np.cos(q[k]), np.sin(q[k])
        else:
            out[jm.idx_q] = q[k]
    return out


def pin_rnea(pin, model, q, dq, ddq):
    """Pinocchio's rnea, sample by sample, (T, N) -> (T, N)."""
    data = model.createData()
    return np.array([pin.rnea(model, data, pin_vectors(model, a), b, c).copy()
                     for a, b, c in zip(np.atleast_2d(q), np.atleast_2d(dq), np.atleast_2d(ddq))])


def urdf_robot(urdf_path, base, tip, drives=None, gravity=None):
    spec = {"urdf": str(urdf_path), "base_link": base, "tip_link": tip,
            "drives": drives or {"default": {"inertia": 0.5, "stiffness": 1000}}}
    if gravity is not None:
        spec["gravity"] = [float(x) for x in gravity]
    return ej.load_robot(spec)


def assert_rel(a, b, rtol):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(np.abs(b).max(), 1e-300)
    err = np.abs(a - b).max() / scale
    assert err <= rtol, f"relative error {err:.3g} > {rtol:g}"


# ---- the panda against Pinocchio ----------------------------------------------------------

@pytest.fixture(scope="module")
def panda_pin(pin, panda_urdf):
    """Pinocchio's model of the panda arm + hand (finger joints and links stripped)."""
    xml = strip_moving_branches(panda_urdf.read_text(),
                                ("panda_finger_joint1", "panda_finger_joint2"))
    model = pin.buildModelFromXML(xml)
    assert model.nq == 7 and tuple(model.names[1:]) == PANDA_JOINTS
    return model, xml


def test_panda_tau_e_matches_pinocchio_rnea(pin, panda_urdf, panda_pin, rng):
    model, _ = panda_pin
    robot = urdf_robot(panda_urdf, "panda_link0", "panda_hand", PANDA_DRIVES,
                       model.gravity.linear)
    assert robot.joint_names == PANDA_JOINTS
    q, dq, ddq = rng.uniform(-2.5, 2.5, (3, 10, 7))
    ours, ref = ejnea2(robot, q, dq, ddq), pin_rnea(pin, model, q, dq, ddq)
    for a, b in zip(ours, ref):
        assert_rel(a, b, 1e-9)
    # gravity alone (q' = q'' = 0), where the hand's merged mass matters most
    z = np.zeros_like(q)
    assert_rel(ejnea2(robot, q, z, z), pin_rnea(pin, model, q, z, z), 1e-9)


def test_panda_with_fingers_stripped_is_the_same_model(panda_urdf, panda_pin, tmp_path):
    """The finger joints beyond the last arm joint are left out with their links: the full
    URDF and the stripped one give the same model, bit for bit."""
    _, stripped_xml = panda_pin
    stripped = tmp_path / "panda_no_fingers.urdf"
    stripped.write_text(stripped_xml)
    a = urdf_robot(panda_urdf, "panda_link0", "panda_hand", PANDA_DRIVES)
    b = urdf_robot(stripped, "panda_link0", "panda_hand", PANDA_DRIVES)
    for f in ("R_tree", "p_tree", "mass", "com", "inertia", "R_tip", "p_tip"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    # link7 + link8 (massless) + hand (0.73 kg) + hand_tcp (massless), no fingers
    assert a.mass[-1] == pytest.approx(0.735522 + 0.73, rel=1e-15)


def check_derivatives(pin, model, robot, rng):
    """tau_e', tau_e'' against 5-point central differences of Pinocchio's rnea along
    q(t) = sinusoids (exact derivatives)."""
    f = smooth_path(rng, robot.N)
    t0 = np.array([0.3, 1.1, 2.7])
    _, dtau, ddtau = elastic_torques(robot, *(f(t0, k) for k in range(5)))
    h = 2e-3
    vals = [pin_rnea(pin, model, f(t0 + s * h, 0), f(t0 + s * h, 1), f(t0 + s * h, 2))
            for s in (-2, -1, 0, 1, 2)]
    d1 = (vals[0] - 8 * vals[1] + 8 * vals[3] - vals[4]) / (12 * h)
    d2 = (-vals[0] + 16 * vals[1] - 30 * vals[2] + 16 * vals[3] - vals[4]) / (12 * h * h)
    assert_rel(dtau, d1, 1e-7)
    assert_rel(ddtau, d2, 1e-6)


def test_panda_derivatives_match_finite_differences_of_pinocchio(pin, panda_urdf, panda_pin, rng):
    model, _ = panda_pin
    robot = urdf_robot(panda_urdf, "panda_link0", "panda_hand", PANDA_DRIVES,
                       model.gravity.linear)
    check_derivatives(pin, model, robot, rng)


def test_bundled_panda_is_the_package_urdf(panda_urdf):
    """robots/panda.urdf is the package's file with only an attribution comment added,
    and robots/panda_elastic.yaml loads the same chain from it."""
    header = PANDA_COPY.read_text()[:1500]
    assert "Apache License" in header and "example-robot-data" in header
    copied = re.search(r"example-robot-data (\d\S*)", header)
    installed = importlib.metadata.version("example-robot-data")
    if copied is None or copied.group(1) != installed:
        pytest.skip(f"robots/panda.urdf is a copy from another example-robot-data version "
                    f"than the installed {installed}")
    ours = ET.tostring(ET.parse(PANDA_COPY).getroot())
    theirs = ET.tostring(ET.parse(panda_urdf).getroot())
    assert ours == theirs
    bundled = ej.load_robot(PANDA_SPEC)
    ref = urdf_robot(panda_urdf, "panda_link0", "panda_hand", PANDA_DRIVES)
    for f in ("R_tree", "p_tree", "mass", "com", "inertia", "R_tip", "p_tip"):
        np.testing.assert_array_equal(getattr(bundled, f), getattr(ref, f), err_msg=f)


def test_bundled_panda_spec():
    robot = ej.load_robot(PANDA_SPEC)
    assert robot.name == "panda-elastic" and robot.joint_names == PANDA_JOINTS
    assert robot.source == {"file": str(PANDA_SPEC), "urdf": str(PANDA_COPY)}
    np.testing.assert_array_equal(robot.B, [0.4, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1])
    np.testing.assert_array_equal(robot.K, [5000] * 4 + [2000] * 3)
    text = PANDA_SPEC.read_text()
    assert "illustrative" in text.lower() and "not Franka's data" in text


# ---- random URDF chains against Pinocchio -----------------------------------------------

def _vec(v):
    return " ".join(repr(float(x)) for x in v)


def _inertial(rng, mass=None):
    m = float(rng.uniform(0.3, 3.0) if mass is None else mass)
    I = random_inertia(rng, 0.05) if m > 0 else np.zeros((3, 3))
    six = " ".join(f'{k}="{float(I[r, c])!r}"' for k, (r, c) in zip(
        ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
        ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))))
    return (f'<inertial><origin xyz="{_vec(rng.uniform(-0.2, 0.2, 3))}" '
            f'rpy="{_vec(rng.uniform(-np.pi, np.pi, 3))}"/><mass value="{m!r}"/>'
            f'<inertia {six}/></inertial>')


def _origin(rng):
    return (f'<origin xyz="{_vec(rng.uniform(-0.3, 0.3, 3))}" '
            f'rpy="{_vec(rng.uniform(-np.pi, np.pi, 3))}"/>')


AXES = ["1 0 0", "-1 0 0", "0 1 0", "0 -1 0", "0 0 1", "0 0 -1"]


def random_urdf(rng, N):
    """A random serial URDF chain 'world' -> 'tool' with fixed links on, beside and beyond
    it, and a prismatic 'finger' beyond the tip; (xml, moving joint names, types)."""
    parts = ['<robot name="random">', f'<link name="world">{_inertial(rng)}</link>',
             f'<link name="plate">{_inertial(rng)}</link>',
             f'<joint name="bolt" type="fixed"><parent link="world"/><child link="plate"/>'
             f'{_origin(rng)}</joint>']
    parent, names, types = "plate", [], []
    for i in range(1, N + 1):
        jtype = rng.choice(["revolute", "continuous", "prismatic"])
        if rng.uniform() < 0.5:
            axis = AXES[rng.integers(6)]
        else:
            a = rng.normal(size=3)
            axis = _vec(a / np.linalg.norm(a))
        limit = '<limit lower="-3" upper="3" effort="10" velocity="1"/>' if jtype != "continuous" else ""
        massless = rng.uniform() < 0.3
        parts += [f'<link name="b{i}">{_inertial(rng, 0.0 if massless else None)}</link>',
                  f'<joint name="q{i}" type="{jtype}"><parent link="{parent}"/>'
                  f'<child link="b{i}"/>{_origin(rng)}<axis xyz="{axis}"/>{limit}</joint>']
        names.append(f"q{i}")
        types.append(jtype)
        parent = f"b{i}"
        if massless or rng.uniform() < 0.5:      # a fixed link on the path
            parts += [f'<link name="b{i}x">{_inertial(rng)}</link>',
                      f'<joint name="f{i}" type="fixed"><parent link="b{i}"/>'
                      f'<child link="b{i}x"/>{_origin(rng)}</joint>']
            parent = f"b{i}x"
        if rng.uniform() < 0.5:                  # a fixed link beside the path
            parts += [f'<link name="s{i}">{_inertial(rng)}</link>',
                      f'<joint name="side{i}" type="fixed"><parent link="b{i}"/>'
                      f'<child link="s{i}"/>{_origin(rng)}</joint>']
    parts += [f'<link name="tool">{_inertial(rng)}</link>',
              f'<joint name="flange" type="fixed"><parent link="{parent}"/>'
              f'<child link="tool"/>{_origin(rng)}</joint>',
              f'<link name="beyond">{_inertial(rng)}</link>',
              f'<joint name="tcp" type="fixed"><parent link="tool"/>'
              f'<child link="beyond"/>{_origin(rng)}</joint>',
              f'<link name="finger">{_inertial(rng)}</link>',
              f'<joint name="finger_joint" type="prismatic"><parent link="beyond"/>'
              f'<child link="finger"/>{_origin(rng)}<axis xyz="0 1 0"/>'
              f'<limit lower="0" upper="0.04" effort="10" velocity="1"/></joint>',
              '</robot>']
    return "\n".join(parts), names, types


@pytest.mark.parametrize("seed", range(6))
def test_random_urdf_chains_match_pinocchio(pin, tmp_path, seed):
    rng = np.random.default_rng(1000 + seed)
    N = int(rng.integers(1, 7))
    xml, names, types = random_urdf(rng, N)
    path = tmp_path / "random.urdf"
    path.write_text(xml)
    model = pin.buildModelFromXML(strip_moving_branches(xml, ("finger_joint",)))
    model.gravity.linear = rng.normal(size=3) * 5
    robot = urdf_robot(path, "world", "tool", gravity=model.gravity.linear)
    assert robot.joint_names == tuple(names) == tuple(model.names[1:])
    assert list(robot.prismatic) == [t == "prismatic" for t in types]
    q, dq, ddq = rng.uniform(-2, 2, (3, 8, N))
    for a, b in zip(ejnea2(robot, q, dq, ddq), pin_rnea(pin, model, q, dq, ddq)):
        assert_rel(a, b, 1e-9)
    check_derivatives(pin, model, robot, rng)
    # kinematics: the tool frame from the model's placements, against Pinocchio's
    data = model.createData()
    for qq in q[:3]:
        pin.framesForwardKinematics(model, data, pin_vectors(model, qq))
        tool = data.oMf[model.getFrameId("tool")]
        R, p = fk_tip(robot, qq)
        np.testing.assert_allclose(R, tool.rotation, atol=1e-12)
        np.testing.assert_allclose(p, tool.translation, atol=1e-12)


def fk_tip(robot, q):
    """The tip frame in the base frame, composed from the model's placements."""
    R, p = np.eye(3), np.zeros(3)
    for i in range(robot.N):
        p = p + R @ robot.p_tree[i]
        R = R @ robot.R_tree[i]
        if robot.joint_type[i] == PRISMATIC:
            p = p + R @ np.array([0.0, 0.0, q[i]])
        else:
            c, s = np.cos(q[i]), np.sin(q[i])
            R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R @ robot.R_tip, p + R @ robot.p_tip


def subtree(xml_text: str, top: str) -> str:
    """The URDF below link `top` (which becomes the root)."""
    root = ET.fromstring(xml_text)
    keep, grew = {top}, True
    while grew:
        grew = False
        for j in root.findall("joint"):
            if j.find("parent").get("link") in keep and j.find("child").get("link") not in keep:
                keep.add(j.find("child").get("link"))
                grew = True
    for el in list(root):
        if (el.tag == "link" and el.get("name") not in keep) or (
                el.tag == "joint" and el.find("parent").get("link") not in keep):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def test_random_urdf_from_another_base_link(pin, tmp_path):
    """base_link need not be the root: the chain b2 -> tool of a random URDF equals
    Pinocchio's model of the URDF below b2 (everything above b2 is ignored)."""
    rng = np.random.default_rng(77)
    xml, names, _ = random_urdf(rng, 5)
    path = tmp_path / "random.urdf"
    path.write_text(xml)
    robot = urdf_robot(path, "b2", "tool", gravity=[0.0, 0.0, -9.81])
    assert robot.joint_names == tuple(names[2:])
    model = pin.buildModelFromXML(strip_moving_branches(subtree(xml, "b2"), ("finger_joint",)))
    assert tuple(model.names[1:]) == robot.joint_names
    q, dq, ddq = rng.uniform(-2, 2, (3, 5, 3))
    for a, b in zip(ejnea2(robot, q, dq, ddq), pin_rnea(pin, model, q, dq, ddq)):
        assert_rel(a, b, 1e-9)


def test_axis_rotation():
    z = np.array([0.0, 0.0, 1.0])
    for s in AXES:
        a = np.array([float(x) for x in s.split()])
        R = axis_rotation(a)
        assert np.array_equal(R @ z, a)                       # exact on coordinate axes
        assert np.array_equal(R.T @ R, np.eye(3)) and np.linalg.det(R) == 1.0
    rng = np.random.default_rng(5)
    for _ in range(50):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        R = axis_rotation(a)
        np.testing.assert_allclose(R @ z, a, atol=1e-15)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_rpy_is_fixed_axes_xyz():
    r, p, y = 0.3, -1.1, 2.0
    Rx = rpy_matrix(r, 0, 0)
    Ry = rpy_matrix(0, p, 0)
    Rz = rpy_matrix(0, 0, y)
    np.testing.assert_allclose(rpy_matrix(r, p, y), Rz @ Ry @ Rx, atol=1e-15)
    np.testing.assert_allclose(Rx @ [0, 1, 0], [0, np.cos(r), np.sin(r)], atol=1e-15)


# ---- the LWR as URDF --------------------------------------------------------------------

def test_lwr_urdf_gives_the_dh_results():
    dh, urdf = ej.load_robot(LWR), ej.load_robot(LWR_URDF_SPEC)
    assert urdf.joint_names == dh.joint_names and urdf.name == dh.name
    traj = ej.load_trajectory(LWR_TRAJ)
    a, b = ej.feedforward(dh, traj).table(), ej.feedforward(urdf, traj).table()
    assert a.shape == b.shape
    assert_rel(b, a, 1e-12)
    for q in range(a.shape[1]):            # column by column, too
        scale = max(np.abs(a[:, q]).max(), 1e-300)
        assert np.abs(a[:, q] - b[:, q]).max() <= 1e-12 * scale + 1e-300


def test_lwr_urdf_is_table_one():
    """kuka_lwr.urdf carries Table I's augmented links in DH frames, one fixed joint per
    DH row after each revolute joint."""
    root = ET.parse(ROOT / "robots" / "kuka_lwr.urdf").getroot()
    joints = root.findall("joint")
    assert [j.get("type") for j in joints] == ["revolute", "fixed"] * 7
    dh = yaml.safe_load(LWR.read_text())
    for i, jd in enumerate(dh["joints"], start=1):
        link = root.find(f"link[@name='lwr_link{i}']/inertial")
        assert float(link.find("mass").get("value")) == jd["link"]["mass"]
        com = [float(x) for x in link.find("origin").get("xyz").split()]
        assert com == jd["link"]["com"]


# ---- names in outputs --------------------------------------------------------------------

def _panda_traj(tmp_path):
    p = tmp_path / "panda_traj.yaml"
    p.write_text(yaml.safe_dump({
        "name": "panda-small", "unit": "deg", "duration": 1.0, "sample_time": 0.05,
        "start": [0, -30, 0, -120, 0, 90, 45], "goal": [20, 0, 10, -90, 10, 100, 30]}))
    return p


def test_mcap_metadata_and_plot_legends_use_urdf_joint_names(tmp_path):
    out = tmp_path / "panda.mcap"
    result = CliRunner().invoke(main, ["feedforward", str(PANDA_SPEC), str(_panda_traj(tmp_path)),
                                       "-o", str(out)])
    assert result.exit_code == 0, result.output
    from ejnea_cli.io.reading import read_result
    t, series, meta = read_result(out)
    assert tuple(meta["joint_names"]) == PANDA_JOINTS
    assert meta["robot"] == "panda-elastic" and series["tau"].shape == (len(t), 7)
    plotting = pytest.importorskip("ejnea_cli.io.plot")
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt
    figs = plotting.figures(t, series, meta)
    try:
        labels = {txt.get_text() for fig in figs for ax in fig.axes
                  for leg in [ax.get_legend()] if leg for txt in leg.get_texts()}
        labels |= {ln.get_label() for fig in figs for ax in fig.axes for ln in ax.get_lines()}
        assert any("panda_joint1" in s for s in labels), labels
    finally:
        for fig in figs:
            plt.close(fig)


def test_validate_and_csv_run(tmp_path):
    result = CliRunner().invoke(main, ["validate", str(PANDA_SPEC), str(LWR_URDF_SPEC)])
    assert result.exit_code == 0, result.output
    assert "robot 'panda-elastic', 7 joints (7 revolute)" in result.stdout
    out = tmp_path / "p.csv"
    result = CliRunner().invoke(main, ["feedforward", str(PANDA_SPEC), str(_panda_traj(tmp_path)),
                                       "-o", str(out)])
    assert result.exit_code == 0 and out.exists()


def test_api_mapping_urdf_is_relative_to_cwd(monkeypatch):
    monkeypatch.chdir(ROOT / "robots")
    spec = yaml.safe_load(PANDA_SPEC.read_text())
    robot = ej.load_robot(spec)
    assert robot.joint_names == PANDA_JOINTS and robot.source["file"] == "<robot>"
    assert Path(robot.source["urdf"]).resolve() == PANDA_COPY.resolve()


def test_default_name_is_the_urdf_robot_name():
    spec = yaml.safe_load(PANDA_SPEC.read_text())
    del spec["name"]
    spec["urdf"] = str(PANDA_COPY)
    assert ej.load_robot(spec).name == "panda"


def test_prismatic_units_and_types(tmp_path):
    rng = np.random.default_rng(3)
    for _ in range(20):
        xml, names, types = random_urdf(rng, 4)
        if "prismatic" in types:
            break
    path = tmp_path / "r.urdf"
    path.write_text(xml)
    robot = urdf_robot(path, "world", "tool")
    assert [t == PRISMATIC for t in robot.joint_type] == [t == "prismatic" for t in types]


# ---- bad input: one line `error: FILE: field: message`, nothing written ------------------

def _write_panda(tmp_path, spec_edit=None, urdf_edit=None):
    urdf = tmp_path / "panda.urdf"
    text = PANDA_COPY.read_text()
    if urdf_edit is not None:
        text = urdf_edit(text)
    urdf.write_text(text)
    spec = yaml.safe_load(PANDA_SPEC.read_text())
    if spec_edit is not None:
        spec = spec_edit(spec) or spec
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path, urdf


def setk(key, value):
    def edit(spec):
        box = spec
        *head, last = key.split(".")
        for k in head:
            box = box[k]
        box[last] = value
    return edit


def delk(key):
    def edit(spec):
        box = spec
        *head, last = key.split(".")
        for k in head:
            box = box[k]
        del box[last]
    return edit


def xml_edit(fn):
    """Edit the URDF as an element tree: fn(root) changes it in place."""
    def edit(text):
        root = ET.fromstring(text.encode())
        fn(root)
        return ET.tostring(root, encoding="unicode")
    return edit


def _el(root, xpath):
    el = root.find(xpath)
    assert el is not None, xpath
    return el


def set_attr(xpath, attr, value):
    return xml_edit(lambda r: _el(r, xpath).set(attr, value))


def add_xml(xpath, snippet):
    return xml_edit(lambda r: _el(r, xpath).append(ET.fromstring(snippet)))


BRANCH = ('<robot><link name="extra"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" '
          'ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
          '<joint name="extra_joint" type="revolute"><parent link="panda_link4"/>'
          '<child link="extra"/><axis xyz="0 0 1"/></joint></robot>')


def add_branch(root):
    for el in ET.fromstring(BRANCH):
        root.append(el)


def second_parent(root):
    root.append(ET.fromstring('<joint name="loop" type="fixed"><parent link="panda_link0"/>'
                              '<child link="panda_link3"/></joint>'))


SPEC = "spec"
URDF = "urdf"
BAD = [
    # (id, spec edit, urdf edit, file named, field, fragment)
    ("missing-urdf-file", setk("urdf", "nothere.urdf"), None, SPEC, "urdf", "no such file"),
    ("urdf-is-a-directory", setk("urdf", "."), None, SPEC, "urdf", "is a directory"),
    ("urdf-not-a-string", setk("urdf", 5), None, SPEC, "urdf", "expected a non-empty string"),
    ("unknown-base-link", setk("base_link", "panda_link00"), None, SPEC, "base_link",
     "no link 'panda_link00'"),
    ("unknown-tip-link", setk("tip_link", "panda_hnd"), None, SPEC, "tip_link",
     "did you mean 'panda_hand'?"),
    ("no-path-reversed", lambda s: s.update(base_link="panda_link3", tip_link="panda_link1"),
     None, SPEC, "tip_link", "no path between them"),
    ("no-path-siblings", lambda s: s.update(base_link="panda_leftfinger",
                                            tip_link="panda_rightfinger"),
     None, SPEC, "tip_link", "no path between them"),
    ("base-is-tip", setk("tip_link", "panda_link0"), None, SPEC, "tip_link", "no joints"),
    ("only-fixed-joints", lambda s: s.update(base_link="panda_link8", tip_link="panda_hand"),
     None, SPEC, "tip_link", "no revolute, continuous or prismatic joint"),
    ("missing-tip-link", delk("tip_link"), None, SPEC, "tip_link", "missing required field"),
    ("unknown-spec-field", lambda s: s.update(tip_lnk=s.pop("tip_link")), None, SPEC, "tip_lnk",
     "did you mean 'tip_link'?"),
    ("joints-beside-urdf", setk("joints", []), None, SPEC, "joints", "not allowed beside 'urdf'"),
    ("drive-names-no-joint", setk("drives.panda_joint9", {"inertia": 1, "stiffness": 1}), None,
     SPEC, "drives.panda_joint9", "no joint 'panda_joint9'"),
    ("drive-names-off-chain-joint", setk("drives.panda_finger_joint1",
                                         {"inertia": 1, "stiffness": 1}),
     None, SPEC, "drives.panda_finger_joint1", "not on the chain"),
    ("drive-names-fixed-joint", setk("drives.panda_joint8", {"inertia": 1, "stiffness": 1}), None,
     SPEC, "drives.panda_joint8", "is fixed"),
    ("no-drive-no-default", setk("drives", {"panda_joint1": {"inertia": 1, "stiffness": 1}}),
     None, SPEC, "drives", "no drive for chain joint 'panda_joint2' and no 'default'"),
    ("entry-lacks-stiffness-no-default", delk("drives.default"), None, SPEC,
     "drives.panda_joint1.stiffness", "missing required field (and no drives.default.stiffness)"),
    ("default-lacks-stiffness", setk("drives", {"default": {"inertia": 0.3}}), None, SPEC,
     "drives.default.stiffness", "missing required field (chain joint 'panda_joint1'"),
    ("drives-empty", setk("drives", {}), None, SPEC, "drives", "must not be empty"),
    ("drive-negative-stiffness", setk("drives.default.stiffness", -5), None, SPEC,
     "drives.default.stiffness", "must be > 0"),
    ("drive-zero-inertia", setk("drives.panda_joint1.inertia", 0), None, SPEC,
     "drives.panda_joint1.inertia", "must be > 0"),
    ("drive-misspelt-field", setk("drives.default", {"inertia": 0.3, "stifness": 5}), None, SPEC,
     "drives.default.stifness", "did you mean 'stiffness'?"),
    ("drives-not-a-mapping", setk("drives", [1, 2]), None, SPEC, "drives", "expected a mapping"),
    ("malformed-xml", None, lambda t: t[: len(t) // 2], URDF, None, "not well-formed XML at line"),
    ("not-a-urdf", None, lambda t: '<?xml version="1.0"?><model name="x"/>', URDF, None,
     "not a URDF"),
    ("negative-mass", None, set_attr("link[@name='panda_link3']/inertial/mass", "value", "-3.2"),
     URDF, "link[panda_link3].inertial.mass", "must be >= 0"),
    ("zero-mass-body", None, set_attr("link[@name='panda_link3']/inertial/mass", "value", "0"),
     URDF, "link[panda_link3]", "has no mass"),
    ("negative-inertia", None, set_attr("link[@name='panda_link2']/inertial/inertia", "ixx",
                                        "-0.007962"),
     URDF, "link[panda_link2].inertial.inertia", "negative principal moment"),
    ("zero-inertia-body", None, xml_edit(lambda r: [
        _el(r, "link[@name='panda_link5']/inertial/inertia").set(k, "0")
        for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]),
     URDF, "link[panda_link5]", "not positive definite"),
    ("mass-not-a-number", None, set_attr("link[@name='panda_link4']/inertial/mass", "value",
                                          "heavy"),
     URDF, "link[panda_link4].inertial.mass", "not a number: 'heavy'"),
    ("mass-not-finite", None, set_attr("link[@name='panda_link4']/inertial/mass", "value", "nan"),
     URDF, "link[panda_link4].inertial.mass", "must be finite"),
    ("floating-on-chain", None, set_attr("joint[@name='panda_joint4']", "type", "floating"),
     URDF, "joint[panda_joint4].type", "a floating joint cannot be on the chain"),
    ("planar-on-chain", None, set_attr("joint[@name='panda_joint2']", "type", "planar"),
     URDF, "joint[panda_joint2].type", "a planar joint cannot be on the chain"),
    ("mimic-on-chain", None, add_xml("joint[@name='panda_joint3']",
                                     '<mimic joint="panda_joint1"/>'),
     URDF, "joint[panda_joint3].mimic", "mimic joints are not supported"),
    ("unknown-joint-type", None, set_attr("joint[@name='panda_joint2']", "type", "hinge"),
     URDF, "joint[panda_joint2].type", "unknown joint type 'hinge'"),
    ("joint-to-missing-link", None, set_attr("joint[@name='panda_joint2']/child", "link",
                                             "panda_lnk2"),
     URDF, "joint[panda_joint2].child", "no link 'panda_lnk2'"),
    ("zero-axis", None, set_attr("joint[@name='panda_joint2']/axis", "xyz", "0 0 0"),
     URDF, "joint[panda_joint2].axis", "must not be zero"),
    ("short-origin", None, set_attr("joint[@name='panda_joint1']/origin", "xyz", "0 0"),
     URDF, "joint[panda_joint1].origin.xyz", "expected 3 numbers"),
    ("branch-off-the-chain", None, xml_edit(add_branch), URDF, "joint[extra_joint]",
     "must be serial"),
    ("not-a-tree", None, xml_edit(second_parent), URDF, "link[panda_link3]", "not a tree"),
]


@pytest.mark.parametrize("spec_edit, urdf_edit, named, field, fragment",
                         [pytest.param(*c[1:], id=c[0]) for c in BAD])
def test_bad_input_gives_one_error_line(tmp_path, spec_edit, urdf_edit, named, field, fragment):
    spec, urdf = _write_panda(tmp_path, spec_edit, urdf_edit)
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, ["feedforward", str(spec), str(_panda_traj(tmp_path)),
                                       "-o", str(out)])
    assert result.exit_code == 1, result.output
    assert result.stdout == "" and "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    head = f"error: {spec if named == SPEC else urdf}: " + (f"{field}: " if field else "")
    assert lines[0].startswith(head), (lines[0], head)
    assert fragment in lines[0][len(head):], (lines[0], fragment)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == sorted(tmp_path.iterdir()) and {
        p.name for p in tmp_path.iterdir()} <= {"panda.urdf", "robot.yaml", "panda_traj.yaml"}


def test_api_errors_are_spec_errors(tmp_path):
    spec, urdf = _write_panda(tmp_path, setk("drives.panda_joint9", {"inertia": 1}))
    with pytest.raises(SpecError) as e:
        ej.load_robot(spec)
    assert e.value.source == str(spec) and e.value.field == "drives.panda_joint9"
    spec, urdf = _write_panda(tmp_path, None,
                              set_attr("link[@name='panda_link3']/inertial/mass", "value", "-1"))
    with pytest.raises(SpecError) as e:
        ej.load_robot(spec)
    assert e.value.source == str(urdf) and e.value.field == "link[panda_link3].inertial.mass"


def test_validate_reports_a_bad_urdf_spec(tmp_path):
    spec, _ = _write_panda(tmp_path, setk("base_link", "nowhere"))
    result = CliRunner().invoke(main, ["validate", str(spec)])
    assert result.exit_code == 1
    assert result.stderr.startswith(f"error: {spec}: base_link: no link 'nowhere'")
