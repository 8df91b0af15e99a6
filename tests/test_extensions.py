"""Beyond the seed's model: tip wrench, payload, motor friction, nonlinear springs; each
against an independent computation (virtual work with a finite-difference Jacobian, a
hand-merged link, sympy's implicit differentiation, the plant's own motion)."""
import copy

import numpy as np
import pytest
import sympy as sp
import yaml
from click.testing import CliRunner

import ejnea_cli
from ejnea_cli.app.cli import main
from ejnea_cli.control import Gains, run
from ejnea_cli.core.engine import elastic_torques, motor_side, spring_torque
from ejnea_cli.core.model import rot_x, rot_z

from conftest import LWR, LWR_TRAJ, PLANAR, PLANAR_TRAJ, random_motion

RPR = {"name": "rpr", "gravity": [0.5, -1.0, -9.81], "joints": [
    {"type": "revolute", "dh": {"alpha": "pi/2", "a": 0.1, "d": 0.3, "theta": 0.2},
     "link": {"mass": 2.0, "com": [0.02, -0.1, 0.03], "inertia": [0.03, 0.001, 0.002, 0.04, 0.003, 0.035]},
     "drive": {"inertia": 0.5, "stiffness": 800}},
    {"type": "prismatic", "dh": {"alpha": "-pi/2", "a": 0.05, "d": 0.2, "theta": -1.2},
     "link": {"mass": 1.5, "com": [0.01, 0.02, -0.1], "inertia": [0.02, 0.0, 0.001, 0.02, 0.0, 0.01]},
     "drive": {"inertia": 2.0, "stiffness": 5000}},
    {"type": "revolute", "dh": {"alpha": 0.7, "a": 0.3, "d": 0.05, "theta": 0.4},
     "link": {"mass": 0.8, "com": [-0.1, 0.01, 0.02], "inertia": [0.004, 0.0, 0.0, 0.01, 0.001, 0.01]},
     "drive": {"inertia": 0.2, "stiffness": 300}}]}


def dh_tip_pose(spec, q):
    """Tip frame (DH frame N) in the base: product of standard DH transforms."""
    from ejnea_cli.io.specs import parse_number, Node
    T = np.eye(4)
    for j, qi in zip(spec["joints"], q):
        dh = {k: parse_number(v, Node({}, "t"), k) for k, v in j["dh"].items()}
        th = dh["theta"] + (qi if j["type"] == "revolute" else 0.0)
        d = dh["d"] + (qi if j["type"] == "prismatic" else 0.0)
        A = np.eye(4)
        A[:3, :3] = rot_z(th) @ rot_x(dh["alpha"])
        A[:3, 3] = [dh["a"] * np.cos(th), dh["a"] * np.sin(th), d]
        T = T @ A
    return T


def test_tip_wrench_adds_J_transpose_w():
    """Virtual work: the torque for the tip to exert (f, n) (tip frame) is J_v^T f_0 +
    J_w^T n_0 with the Jacobian by central differences of the DH forward kinematics."""
    robot = ejnea_cli.load_robot(RPR)
    rng = np.random.default_rng(5)
    w = np.array([3.0, -2.0, 1.5, 0.4, -0.3, 0.8])
    for q in rng.uniform(-1, 1, (4, 3)):
        qs = [q] + [rng.uniform(-1, 1, 3) for _ in range(2)]
        free = ejnea_cli.ejnea2(robot, *qs)
        loaded = ejnea_cli.ejnea2(robot, *qs, tip_wrench=w)
        T = dh_tip_pose(RPR, q)
        f0, n0 = T[:3, :3] @ w[:3], T[:3, :3] @ w[3:]
        J = np.zeros((6, 3))
        h = 1e-6
        for j in range(3):
            e = np.eye(3)[j] * h
            Tp, Tm = dh_tip_pose(RPR, q + e), dh_tip_pose(RPR, q - e)
            J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T      # skew(J_w)
            J[3:, j] = [dR[2, 1], dR[0, 2], dR[1, 0]]
        np.testing.assert_allclose(loaded - free, J.T @ np.concatenate([f0, n0]), atol=1e-8)


def test_tip_wrench_derivatives_match_finite_differences():
    robot = ejnea_cli.load_robot(RPR)
    w = np.array([1.0, 2.0, -3.0, 0.2, 0.1, -0.4])
    A, om = np.array([0.7, 0.2, 0.9]), np.array([1.3, 0.8, 2.1])
    path = lambda t, k: (A * om ** k * np.sin(om * np.asarray(t)[:, None] + k * np.pi / 2))
    t = np.linspace(0, 2, 7)
    h = 1e-3
    tau = {s: ejnea_cli.ejnea2(robot, *[path(t + s * h, k) for k in range(3)], tip_wrench=w)
           for s in (-2, -1, 0, 1, 2)}
    d1 = (tau[-2] - 8 * tau[-1] + 8 * tau[1] - tau[2]) / (12 * h)
    d2 = (-tau[-2] + 16 * tau[-1] - 30 * tau[0] + 16 * tau[1] - tau[2]) / (12 * h * h)
    _, dtau, ddtau = elastic_torques(robot, *[path(t, k) for k in range(5)], tip_wrench=w)
    np.testing.assert_allclose(dtau, d1, atol=1e-8 * np.abs(d1).max())
    np.testing.assert_allclose(ddtau, d2, atol=1e-6 * np.abs(d2).max())


def test_payload_equals_the_merged_link():
    """A payload in the tip frame (DH frame N, where link N's data are given) is link N
    merged by hand with the parallel-axis theorem."""
    m_p, c_p = 0.7, np.array([0.05, -0.02, 0.12])
    I_p = np.array([[0.002, 0.0001, 0.0], [0.0001, 0.003, 0.0002], [0.0, 0.0002, 0.0025]])
    spec = copy.deepcopy(RPR)
    spec["payload"] = {"mass": m_p, "com": c_p.tolist(), "inertia": I_p.tolist()}
    link = RPR["joints"][-1]["link"]
    m1, c1 = link["mass"], np.array(link["com"])
    xx, xy, xz, yy, yz, zz = link["inertia"]
    I1 = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    m = m1 + m_p
    c = (m1 * c1 + m_p * c_p) / m
    steiner = lambda mi, d: mi * (d @ d * np.eye(3) - np.outer(d, d))
    I = I1 + steiner(m1, c1 - c) + I_p + steiner(m_p, c_p - c)
    merged = copy.deepcopy(RPR)
    merged["joints"][-1]["link"] = {"mass": m, "com": c.tolist(), "inertia": I.tolist()}
    traj = {"duration": 1.0, "sample_time": 0.05, "start": [0, 0, 0], "goal": [1.0, 0.2, -0.8]}
    a = ejnea_cli.feedforward(ejnea_cli.load_robot(spec), ejnea_cli.load_trajectory(traj)).table()
    b = ejnea_cli.feedforward(ejnea_cli.load_robot(merged), ejnea_cli.load_trajectory(traj)).table()
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def with_drive(spec, i, **drive):
    s = copy.deepcopy(spec)
    s["joints"][i]["drive"].update(drive)
    return s


def test_friction_adds_F_times_motor_velocity():
    traj = ejnea_cli.load_trajectory(LWR_TRAJ)
    base = yaml.safe_load(LWR.read_text())
    spec = copy.deepcopy(base)
    Fv = [0.0, 1.5, 0.3, 2.0, 0.0, 0.1, 4.0]
    for j, f in zip(spec["joints"], Fv):
        j["drive"]["viscous_friction"] = f
    r0, r1 = ejnea_cli.load_robot(base), ejnea_cli.load_robot(spec)
    a, b = ejnea_cli.feedforward(r0, traj), ejnea_cli.feedforward(r1, traj)
    np.testing.assert_array_equal(b.theta_m, a.theta_m)
    np.testing.assert_allclose(b.tau - a.tau, np.array(Fv) * a.dtheta_m, rtol=1e-13, atol=1e-13)


CUBIC = {"polynomial": [800.0, 4.0e6, 2.0e9]}     # k1, k3, k5


def test_nonlinear_spring_keeps_tau_e_and_inverts_psi():
    spec = with_drive(RPR, 0, stiffness=CUBIC)
    spec = with_drive(spec, 2, stiffness={"polynomial": {1: 300, 3: 5.0e5}})
    lin, nl = ejnea_cli.load_robot(RPR), ejnea_cli.load_robot(spec)
    traj = ejnea_cli.load_trajectory({"duration": 1.0, "sample_time": 0.001, "start": [0, 0, 0],
                                      "goal": [1.5, 0.3, -1.0]})
    a, b = ejnea_cli.feedforward(lin, traj), ejnea_cli.feedforward(nl, traj)
    np.testing.assert_array_equal(b.tau_e, a.tau_e)              # the link side is unchanged
    np.testing.assert_allclose(spring_torque(nl, b.phi), b.tau_e, rtol=1e-12,
                               atol=1e-12 * np.abs(b.tau_e).max())
    assert np.abs(b.phi[:, 0]).max() < np.abs(a.phi[:, 0]).max()      # it stiffens
    np.testing.assert_array_equal(b.phi[:, 1], a.phi[:, 1])           # linear joint untouched
    # theta_m', theta_m'' consistent with central differences of theta_m
    dt = traj.sample_time
    fd1 = (b.theta_m[2:] - b.theta_m[:-2]) / (2 * dt)
    fd2 = (b.theta_m[2:] - 2 * b.theta_m[1:-1] + b.theta_m[:-2]) / dt**2
    np.testing.assert_allclose(b.dtheta_m[1:-1], fd1, atol=1e-5 * np.abs(fd1).max())
    np.testing.assert_allclose(b.ddtheta_m[1:-1], fd2, atol=1e-4 * np.abs(fd2).max())


def test_nonlinear_spring_motor_side_against_sympy_2r():
    """2R arm with cubic springs: phi from tau_e = k1 phi + k3 phi^3 solved by sympy,
    phi'' by sympy's implicit differentiation of psi(phi(t)) = tau_e(t), then
    tau = B (q'' + phi'') + tau_e (4b)."""
    spec = yaml.safe_load(PLANAR.read_text())
    k = [(400.0, 3.0e6), (250.0, 8.0e5)]
    for j, (k1, k3) in zip(spec["joints"], k):
        j["drive"]["stiffness"] = {"polynomial": [k1, k3]}
    robot = ejnea_cli.load_robot(spec)
    qs = random_motion(np.random.default_rng(9), 2, 6)
    tau_e, dtau_e, ddtau_e = elastic_torques(robot, *qs)
    theta_m, dtheta_m, ddtheta_m, tau, _ = motor_side(robot, *qs[:3], tau_e, dtau_e, ddtau_e)
    t = sp.symbols("t")
    phi_f = sp.Function("phi")(t)
    k1s, k3s, T0, T1, T2 = sp.symbols("k1 k3 T0 T1 T2")
    psi = k1s * phi_f + k3s * phi_f**3
    d1, d2 = sp.diff(psi, t), sp.diff(psi, t, 2)
    P0, P1, P2 = sp.symbols("P0 P1 P2")
    sub = {sp.Derivative(phi_f, (t, 2)): P2, sp.Derivative(phi_f, t): P1}
    sol1 = sp.solve(sp.Eq(d1.subs(sub).subs(phi_f, P0), T1), P1)[0]
    sol2 = sp.solve(sp.Eq(d2.subs(sub).subs(phi_f, P0), T2), P2)[0]
    for s in range(6):
        for i, (k1, k3) in enumerate(k):
            x = sp.Symbol("x", real=True)
            roots = [r for r in sp.Poly(k1 * x + k3 * x**3 - sp.Float(tau_e[s, i], 30), x).nroots(n=30)
                     if abs(sp.im(r)) < 1e-20]
            phi = float(sp.re(roots[0]))
            vals = {k1s: k1, k3s: k3, P0: phi, T1: dtau_e[s, i], T2: ddtau_e[s, i]}
            dphi = float(sol1.subs(vals))
            ddphi = float(sol2.subs({**vals, P1: dphi}))
            np.testing.assert_allclose(theta_m[s, i], qs[0][s, i] + phi, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(dtheta_m[s, i], qs[1][s, i] + dphi, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(ddtheta_m[s, i], qs[2][s, i] + ddphi, rtol=1e-10, atol=1e-10)
            want = robot.B[i] * (qs[2][s, i] + ddphi) + tau_e[s, i]
            np.testing.assert_allclose(tau[s, i], want, rtol=1e-10, atol=1e-10)


def test_plant_with_all_extensions_follows_the_feedforward_and_the_controller():
    """Cubic springs, friction, payload and a tip wrench together: the open-loop feedforward
    keeps the plant on q_d, and the closed loop follows the analytic error decay."""
    spec = yaml.safe_load(PLANAR.read_text())
    spec["joints"][0]["drive"].update(stiffness={"polynomial": [400, 2e6]}, viscous_friction=0.8)
    spec["joints"][1]["drive"]["viscous_friction"] = 0.3
    spec["payload"] = {"mass": 0.4, "com": [0.03, 0, 0], "inertia": [1e-4, 0, 0, 2e-4, 0, 2e-4]}
    robot = ejnea_cli.load_robot(spec)
    tspec = yaml.safe_load(PLANAR_TRAJ.read_text())
    tspec["tip_wrench"] = {"force": [2.0, -1.0, 0.0], "moment": [0, 0, 0.3]}
    traj = ejnea_cli.load_trajectory(tspec)
    assert np.abs(run(robot, traj, None).e).max() < 1e-9
    P, E = 15.0, 0.01
    res = run(robot, traj, Gains.from_poles(P, 2), initial_error=E, max_step=5e-4)
    t = res.t
    want = -E * np.exp(-P * t) * (1 + P * t + (P * t) ** 2 / 2 + (P * t) ** 3 / 6)
    np.testing.assert_allclose(res.e, np.repeat(want[:, None], 2, axis=1), atol=1e-4 * E)


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def spring_spec(stiff):
    spec = yaml.safe_load(PLANAR.read_text())
    spec["joints"][1]["drive"]["stiffness"] = stiff
    return spec


BAD = [
    ("robot", lambda s: s["joints"][0]["drive"].update(viscous_friction=-0.1),
     "joints[0].drive.viscous_friction", "must be >= 0"),
    ("robot", lambda s: s.update(payload={"mass": 1, "com": [0, 0], "inertia": [1, 0, 0, 1, 0, 1]}),
     "payload.com", "expected 3 numbers"),
    ("robot", lambda s: s.update(payload={"mass": 1, "com": [0, 0, 0], "inertia": [1, 0, 0, 1]}),
     "payload.inertia", "expected 6 numbers"),
    ("robot", lambda s: s.update(payload={"mass": 0, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]}),
     "payload.mass", "must be > 0"),
    ("robot", lambda s: s.update(spring_spec({"polynomial": [0, 1e5]})),
     "joints[1].drive.stiffness.polynomial", "k1 must be > 0"),
    ("robot", lambda s: s.update(spring_spec({"polynomial": [100, 1e5, -1e3]})),
     "joints[1].drive.stiffness.polynomial", "negative leading coefficient"),
    ("robot", lambda s: s.update(spring_spec({"polynomial": [100, -1e5, 1e3]})),
     "joints[1].drive.stiffness.polynomial", "not strictly increasing"),
    ("robot", lambda s: s.update(spring_spec({"polynomial": {1: 100, 2: 5.0}})),
     "joints[1].drive.stiffness.polynomial.2", "even power"),
    ("robot", lambda s: s.update(spring_spec({"poly": [100]})),
     "joints[1].drive.stiffness.poly", "unknown field"),
    ("traj", lambda s: s.update(tip_wrench={"force": [1, 2], "moment": [0, 0, 0]}),
     "tip_wrench.force", "expected 3 numbers"),
    ("traj", lambda s: s.update(tip_wrench={"force": [1, 2, 3], "torque": [0, 0, 0]}),
     "tip_wrench.torque", "unknown field (valid: force, moment)"),
]


@pytest.mark.parametrize("which,edit,field,fragment", BAD, ids=[b[2] + ":" + b[3] for b in BAD])
def test_bad_extension_inputs(tmp_path, which, edit, field, fragment):
    robot, traj = yaml.safe_load(PLANAR.read_text()), yaml.safe_load(PLANAR_TRAJ.read_text())
    target = robot if which == "robot" else traj
    if which == "robot" and "spring_spec" in edit.__code__.co_names:
        target.clear()
    edit(target)
    rp, tp, out = tmp_path / "r.yaml", tmp_path / "t.yaml", tmp_path / "o.csv"
    rp.write_text(yaml.safe_dump(robot))
    tp.write_text(yaml.safe_dump(traj))
    r = cli("feedforward", rp, tp, "-o", out)
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f": {field}: " in lines[0] and fragment in lines[0], r.stderr
    assert not out.exists()


def test_ros2_joint_states_equal_the_json_channel(tmp_path):
    """/ejnea/joint_states (sensor_msgs/msg/JointState, CDR) decoded by mcap-ros2-support's
    decoder carries theta_m, theta_m', tau and the stamp t of the JSON channel."""
    import json
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = tmp_path / "lwr.mcap"
    assert cli("feedforward", LWR, LWR_TRAJ, "-o", out).exit_code == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        js = [c for c in summary.channels.values() if c.topic == "/ejnea/joint_states"][0]
        assert js.message_encoding == "cdr"
        assert summary.schemas[js.schema_id].name == "sensor_msgs/msg/JointState"
        assert summary.schemas[js.schema_id].encoding == "ros2msg"
        ref = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/ejnea/feedforward"])]
    with open(out, "rb") as f:
        msgs = [(m, ros) for _, _, m, ros in make_reader(f, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages(topics=["/ejnea/joint_states"])]
    assert len(msgs) == len(ref) == 401
    for (m, ros), r in zip(msgs, ref):
        assert list(ros.name) == [f"j{i}" for i in range(1, 8)]
        assert ros.header.stamp.sec + ros.header.stamp.nanosec * 1e-9 == pytest.approx(r["t"], abs=1e-9)
        assert m.log_time == m.publish_time == round(r["t"] * 1e9)
        assert list(ros.position) == r["theta_m"]
        assert list(ros.velocity) == r["dtheta_m"]
        assert list(ros.effort) == r["tau"]


def test_controller_with_a_tip_wrench_gives_the_feedforward_on_the_desired_state():
    from ejnea_cli.control import FeedbackLinearization
    robot = ejnea_cli.load_robot(RPR)
    w = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    qs = random_motion(np.random.default_rng(4), 3, 1)[:, 0]
    tau_e, dtau_e, _ = elastic_torques(robot, *qs, tip_wrench=w)
    fl = FeedbackLinearization(robot, Gains.from_poles(10.0, 3), tip_wrench=w)
    np.testing.assert_allclose(fl.torque(0.0, qs[0], qs[1], tau_e, dtau_e, qs),
                               ejnea_cli.ejnea(robot, *qs, tip_wrench=w), rtol=1e-11)
