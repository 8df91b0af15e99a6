"""Degree-7 trajectories against their defining conditions and closed forms."""
import numpy as np

from ejnea_cli.core.trajectory import FALL
from ejnea_cli.io.specs import load_robot, load_trajectory

from conftest import LWR, LWR_TRAJ, PLANAR_TRAJ

EPS = np.finfo(float).eps


def rounding(traj, k):
    """What rounding may leave in the k-th derivative, per joint: its polynomial
    h^-k sum_m m!/(m-k)! c_m u^(m-k) (u <= 1) is eight products summed, in any order and
    with or without FMA, from coefficients solved with a backward-stable 4x4 solve, so
    each term is off by a few eps of its size: 64 eps sum_m |m!/(m-k)! c_m| h^-k."""
    h = np.diff(traj.times)[:, None]
    return (64 * EPS * np.einsum("m,smn->sn", FALL[k], np.abs(traj.coeffs)) / h ** k).max(axis=0)


def test_rest_to_rest_is_the_closed_form_septic():
    traj = load_trajectory({"unit": "rad", "duration": 2.0, "sample_time": 0.1,
                            "start": [0.5, -1.0], "goal": [1.5, 2.0]})
    t = traj.sample_times()
    assert len(t) == 21 and t[0] == 0.0 and t[-1] == 2.0
    u = t / 2.0
    s = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    ds = (140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6) / 2.0
    qs = traj.evaluate(t)
    delta = np.array([1.0, 3.0])
    for k, exact in enumerate((np.array([0.5, -1.0]) + s[:, None] * delta,
                               ds[:, None] * delta)):   # the closed form, itself rounded
        assert np.all(np.abs(qs[k] - exact) <= 2 * rounding(traj, k)), k
    # rest at both ends: zero velocity, acceleration and jerk
    ends = traj.evaluate([0.0, 2.0])
    for k in (1, 2, 3):
        assert np.all(np.abs(ends[k]) <= rounding(traj, k)), (k, ends[k])
    # peak speed 35/16 |delta| / T at mid-time
    np.testing.assert_allclose(np.abs(qs[1]).max(axis=0), 35 / 16 * delta / 2.0, rtol=1e-12)


def test_waypoints_are_matched_and_the_path_is_C3():
    traj = load_trajectory(PLANAR_TRAJ)
    at = traj.evaluate(traj.times)                                  # (5, S+1, N)
    np.testing.assert_allclose(np.moveaxis(at[:4], 0, 1), traj.knots, rtol=1e-12, atol=1e-9)
    # position..jerk are continuous across interior waypoints; the snap may jump
    eps = 1e-7
    for tk in traj.times[1:-1]:
        left, right = traj.evaluate([tk - eps])[:, 0], traj.evaluate([tk + eps])[:, 0]
        scale = np.abs(traj.evaluate(traj.sample_times())).max(axis=(1, 2))
        for k in range(4):
            np.testing.assert_allclose(left[k], right[k], atol=1e-5 * scale[k])


def test_derivatives_are_consistent_with_finite_differences():
    traj = load_trajectory(PLANAR_TRAJ)
    t = np.linspace(0.05, 3.45, 30)
    h = 1e-5
    qs, plus, minus = traj.evaluate(t), traj.evaluate(t + h), traj.evaluate(t - h)
    for k in range(4):
        fd = (plus[k] - minus[k]) / (2 * h)
        np.testing.assert_allclose(qs[k + 1], fd, rtol=1e-6, atol=1e-6 * np.abs(qs[k + 1]).max())


def test_sample_on_a_waypoint_belongs_to_the_segment_starting_there():
    spec = {"sample_time": 0.5, "waypoints": [
        {"time": 0, "position": [0]}, {"time": 1, "position": [1]}, {"time": 2, "position": [0]}]}
    traj = load_trajectory(spec)
    seg2 = load_trajectory({"sample_time": 0.5, "waypoints": spec["waypoints"][1:]})
    np.testing.assert_array_equal(traj.evaluate([1.0])[4], seg2.evaluate([1.0])[4])


def test_degrees_apply_to_revolute_joints_only():
    robot = load_robot({"joints": [
        {"type": t, "dh": {"alpha": 0, "a": 0, "d": 0, "theta": 0},
         "link": {"mass": 1, "com": [0, 0, 0], "inertia": [1, 0, 0, 1, 0, 1]},
         "drive": {"inertia": 1, "stiffness": 1}} for t in ("revolute", "prismatic")]})
    traj = load_trajectory({"unit": "deg", "duration": 1, "sample_time": 0.5,
                            "start": [0, 0], "goal": [180, 0.3]})
    np.testing.assert_allclose(traj.si_scale(robot), [np.pi / 180, 1.0])


def test_bundled_lwr_trajectory_matches_the_seed_motion():
    traj, robot = load_trajectory(LWR_TRAJ), load_robot(LWR)
    qs = traj.evaluate(traj.sample_times(), traj.si_scale(robot))
    assert traj.num_samples == 401 and traj.sample_time == 0.01
    peak = np.degrees(np.abs(qs[1]).max(axis=0))
    assert np.all((peak >= 90) & (peak <= 120))
    limits = np.radians([170, 120, 170, 120, 170, 120, 170])
    assert np.all(np.abs(qs[0]) <= limits)
