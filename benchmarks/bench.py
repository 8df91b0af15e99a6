"""Speed of ejnea on this machine: throughput, latency, scaling, whole commands, long runs.

    pip install ".[bench]" && python benchmarks/bench.py [--quick]

Every figure is a median over repeats.  Pinocchio (the `pin` package, a benchmark-only
extra) computes the rigid RNEA of the same LWR model side by side, as the reference for
"compiled rigid dynamics"; its torque is also checked against ours (tau_e).  The API's
figures are measured as a user gets them: in a fresh Python that imports only
`ejnea_cli` (nothing loads numba or anything else first) and then Pinocchio, the two timed
alternately in short rounds.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import ejnea_cli as ej                                        # noqa: E402
from ejnea_cli.control import FeedbackLinearization, Gains  # noqa: E402

# The API against Pinocchio in a fresh process: it imports ejnea_cli alone and sets up the
# API's calls (so nothing loads numba, or anything else, before ejnea_cli), then
# Pinocchio, and times the two alternately in short rounds: the machine's speed drifts
# (a neighbour's load), and each round's ratio is then of two figures measured within
# milliseconds of each other.  Seconds per sample or call, per round, as JSON.
FRESH_API = r"""
import json, os, sys
sys.path.insert(0, sys.argv[4])
import numpy as np
import ejnea_cli as ej
from ejnea_cli.control import FeedbackLinearization, Gains
from bench import median_time, pinocchio_model   # this file: it imports no more than the above

robot = ej.load_robot(sys.argv[1])
T, rounds = int(sys.argv[2]), int(sys.argv[3])
qs = np.random.default_rng(0).uniform(-1.5, 1.5, (5, T, robot.N))
one = [np.random.default_rng(1).uniform(-1, 1, robot.N) for _ in range(5)]
fl = FeedbackLinearization(robot, Gains.from_poles(20.0, robot.N))
tau_e, dtau_e, _ = ej.elastic_torques(robot, *one)
desired = np.array(one)
ours = {"batched": (lambda: ej.ejnea(robot, *qs), T, 5, 1),
        "one": (lambda: ej.ejnea(robot, *one), 1, 50, 20),
        "step": (lambda: fl.torque(0.0, one[0], one[1], tau_e, dtau_e, desired), 1, 50, 20)}
numba_loaded = "numba" in sys.modules
theirs = {}
try:
    import pinocchio as pin
    model = pinocchio_model(robot)
    data = model.createData()
    q, v, a = (np.ascontiguousarray(x) for x in qs[:3])
    qT, vT, aT = (np.asfortranarray(x.T) for x in (q, v, a))
    tau = np.empty((robot.N, T))
    threads = os.cpu_count() or 1
    pool = pin.ModelPool(model, threads)

    def loop():
        for k in range(T):
            pin.rnea(model, data, q[k], v[k], a[k])
    theirs = {"parallel": (lambda: pin.rneaInParallel(threads, pool, qT, vT, aT, tau), T, 5, 1),
              "loop": (loop, T, 1, 1),
              "one": (lambda: pin.rnea(model, data, one[0], one[1], one[2]), 1, 50, 20)}
except ImportError:
    pass
out = {"numba loaded": numba_loaded, "ejnea": {k: [] for k in ours},
       "pinocchio": {k: [] for k in theirs}}
for _ in range(rounds):
    for side, calls in (("ejnea", ours), ("pinocchio", theirs)):
        for key, (fn, n, repeats, inner) in calls.items():
            out[side][key].append(median_time(fn, repeats, inner) / n)
print(json.dumps(out))
"""

LWR = ROOT / "robots" / "kuka_lwr.yaml"
LWR_TRAJ = ROOT / "trajectories" / "lwr_rest_to_rest.yaml"


def median_time(fn, repeats=30, inner=1):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        ts.append((time.perf_counter() - t0) / inner)
    return statistics.median(ts)


def pinocchio_model(robot):
    """The same chain for Pinocchio: joint frames, z-axis joints, body inertias."""
    import pinocchio as pin
    model = pin.Model()
    parent = 0
    for i in range(robot.N):
        jm = pin.JointModelPZ() if robot.prismatic[i] else pin.JointModelRZ()
        parent = model.addJoint(parent, jm, pin.SE3(robot.R_tree[i], robot.p_tree[i]),
                                robot.joint_names[i])
        model.appendBodyToJoint(parent, pin.Inertia(robot.mass[i], robot.com[i],
                                                    robot.inertia[i]), pin.SE3.Identity())
    model.gravity.linear = robot.gravity
    return model


def fresh_api(T=4001, rounds=61) -> dict:
    """The API's and Pinocchio's figures, round by round, in a fresh process (FRESH_API)."""
    import json
    p = subprocess.run([sys.executable, "-c", FRESH_API, str(LWR), str(T), str(rounds),
                        str(Path(__file__).parent)], check=True,
                       capture_output=True, text=True, cwd=tempfile.gettempdir())
    return json.loads(p.stdout)


def pinocchio_check(robot):
    """Prints how far Pinocchio's rnea of the same model is from tau_e (or that pin is not
    installed: then there are no Pinocchio figures)."""
    try:
        import pinocchio as pin
    except ImportError:
        print("  (pinocchio not installed: pip install pin)")
        return
    model = pinocchio_model(robot)
    data = model.createData()
    q, v, a = np.random.default_rng(0).uniform(-1.5, 1.5, (3, 50, robot.N))
    ref = np.array([pin.rnea(model, data, q[k], v[k], a[k]).copy() for k in range(50)])
    err = np.abs(ej.ejnea2(robot, q, v, a) - ref).max() / np.abs(ref).max()
    print(f"  check: tau_e vs pinocchio rnea, max relative difference {err:.1e}")


def api_against_pinocchio(robot, T=4001, rounds=61) -> list:
    """(figure, ejnea, Pinocchio's, ratio, target ratio) rows, and Pinocchio's figures: the
    API and Pinocchio timed alternately in `rounds` short rounds in one fresh process
    (FRESH_API); medians over the rounds, the ratio the median of the rounds' ratios."""
    pinocchio_check(robot)
    fig = fresh_api(T, rounds)
    ours, theirs = fig["ejnea"], fig["pinocchio"]
    if fig["numba loaded"]:
        print("  note: the fresh process loaded numba (the kernels ran just in time)")
    names = [("ejnea, batched T = %d, per sample" % T, "batched", 0.5),
             ("ejnea, one sample", "one", 2.5),
             ("control step (CRBA + LDL^T + EJNEA_2^* + EJNEA_3^* + EJNEA)", "step", 5.0)]
    rows = []
    for name, key, target in names:
        api = ours[key]
        if not theirs:
            ref = [np.nan] * len(api)
        elif key == "batched":                     # Pinocchio's best: threads or a loop
            ref = [min(p, lo) for p, lo in zip(theirs["parallel"], theirs["loop"])]
        else:
            ref = theirs["one"]
        rows.append((name, statistics.median(api), statistics.median(ref),
                     statistics.median(a / r for a, r in zip(api, ref)), target))
    return rows, {k: statistics.median(v) for k, v in theirs.items()}


def scaling(rounds=25):
    """Per-sample cost and control step for random chains of N = 7 .. 112 joints.  The
    chains are timed in interleaved rounds (each N once per round), so that the machine's
    drift in speed during the run falls on all of them alike; medians over the rounds."""
    from conftest import random_robot
    rng = np.random.default_rng(2)
    cases = []
    for N in (7, 14, 28, 56, 112):
        robot = random_robot(rng, N)
        T = 2000
        qs = rng.uniform(-1, 1, (5, T, N))
        fl = FeedbackLinearization(robot, Gains.from_poles(20.0, N))
        one = qs[:, 0]
        tau_e, dtau_e, _ = ej.elastic_torques(robot, *one)
        cases.append((N, T, lambda robot=robot, qs=qs: ej.ejnea(robot, *qs),
                      lambda fl=fl, one=one, e=tau_e, de=dtau_e: fl.torque(0.0, one[0], one[1],
                                                                           e, de, one)))
    times = {N: ([], []) for N, *_ in cases}
    for _ in range(rounds):
        for N, T, batch, step in cases:
            times[N][0].append(median_time(batch, 1) / T)
            times[N][1].append(median_time(step, 5, 5))
    return [(N, statistics.median(times[N][0]), statistics.median(times[N][1]))
            for N, *_ in cases]


def command_times():
    """Wall times of whole commands, with their modules' bytecode cached as an installed
    package has it (`pip install` compiles it; PYTHONDONTWRITEBYTECODE, if this shell
    sets it, would have every run compile the sources again)."""
    exe = Path(sys.executable).with_name("ejnea")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}

    def run(cmd):
        subprocess.run(cmd, check=True, capture_output=True, env=env)

    with tempfile.TemporaryDirectory() as d:
        ff = [str(exe), "feedforward", str(LWR), str(LWR_TRAJ), "-o", str(Path(d) / "o.csv")]
        t_ff = median_time(lambda: run(ff), 7)
    t_help = median_time(lambda: run([str(exe), "--help"]), 7)
    return {"ejnea feedforward (bundled LWR, wall)": t_ff, "ejnea --help (wall)": t_help}


FIRST_RUN = """
import time, numpy as np
import ejnea_cli as ej
from ejnea_cli.control import FeedbackLinearization, Gains
r = ej.load_robot(%r)
t0 = time.perf_counter()
qs = np.zeros((5, 4001, r.N))
ej.ejnea(r, *qs); ej.ejnea(r, *qs[:, :100]); ej.ejnea(r, *qs[:, 0])
FeedbackLinearization(r, Gains.from_poles(20.0, r.N)).torque(0.0, qs[0, 0], qs[0, 0], qs[0, 0],
                                                             qs[0, 0], qs[:, 0])
print(time.perf_counter() - t0)
"""


def first_run_compile():
    """The first use on a machine: the kernels' build (all parts, in parallel) and the
    API's first calls (parallel, serial, single sample, control step), timed with an
    empty cache in a child process."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, EJNEA_CACHE_DIR=d)
        p = subprocess.run([sys.executable, "-c", FIRST_RUN % str(LWR)], env=env, check=True,
                           capture_output=True, text=True)
    return float(p.stdout.strip())


def long_runs():
    """1 h at 1 kHz (3.6 million samples, 7 joints) to CSV and MCAP, in a child process."""
    rows = []
    with tempfile.TemporaryDirectory() as d:
        traj = Path(d) / "hour.yaml"
        traj.write_text("unit: deg\nduration: 3600\nsample_time: 0.001\n"
                        "start: [-100, -90, 110, -100, -90, 90, -110]\n"
                        "goal: [100, 90, -100, 80, 100, -80, 105]\n")
        exe = Path(sys.executable).with_name("ejnea")
        engine = median_time(lambda: ej.feedforward(ej.load_robot(LWR), ej.load_trajectory(
            {"unit": "deg", "duration": 36, "sample_time": 0.001,
             "start": [0] * 7, "goal": [90] * 7})), 9) * 100
        for fmt in ("csv", "mcap"):
            out = Path(d) / f"hour.{fmt}"
            t0 = time.perf_counter()
            p = subprocess.run(["/usr/bin/time", "-f", "%M", str(exe), "feedforward", str(LWR),
                                str(traj), "-o", str(out)], capture_output=True, text=True)
            wall = time.perf_counter() - t0
            peak_mb = int(p.stderr.strip().splitlines()[-1]) / 1024
            rows.append((fmt, wall, peak_mb, out.stat().st_size / 1e6))
            out.unlink()
    return engine, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1-hour runs")
    args = ap.parse_args()
    from ejnea_cli.core.compiled import AHEAD_OF_TIME, FINGERPRINT
    print(f"ejnea {ej.__version__} benchmark: {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d')}; kernels: "
          f"{f'built ahead of time for this machine ({FINGERPRINT})' if AHEAD_OF_TIME else 'just in time (EJNEA_JIT, or no build could be made)'}")
    robot = ej.load_robot(LWR)
    print("\nThe API in a fresh process (imports only ejnea_cli) against Pinocchio's rnea, "
          "LWR (N = 7), us; medians of 61 alternating rounds:")
    rows, pin_ = api_against_pinocchio(robot)
    print(f"  {'':62s} {'ejnea':>8s} {'pin':>8s} {'ratio':>6s} {'target':>7s}")
    for name, t, ref, ratio, target in rows:
        print(f"  {name:62s} {t * 1e6:8.3f} {ref * 1e6:8.3f} {ratio:6.2f} {'<= %g' % target:>7s}")
    if pin_:
        print(f"  (Pinocchio: Python loop {pin_['loop'] * 1e6:.3f} us, rneaInParallel "
              f"{pin_['parallel'] * 1e6:.3f} us per sample; one call {pin_['one'] * 1e6:.2f} us)")
    print("\nScaling, random revolute chains:")
    print("     N   ejnea us/sample  per-joint ns   control step us")
    rows = scaling()
    for N, ps, st in rows:
        print(f"  {N:4d}   {ps * 1e6:14.3f}  {ps * 1e9 / N:12.1f}   {st * 1e6:15.1f}")
    base = rows[0]
    print(f"  per-sample cost N=112 / N=7: {rows[-1][1] / base[1]:.2f} (ideal 16)")
    print(f"  control step N=112 / N=7: {rows[-1][2] / base[2]:.1f} (O(N^3) bound 4096)")
    print("\nWhole commands, s:")
    for k, v in command_times().items():
        print(f"  {k:55s} {v:8.3f}")
    if not args.quick:
        print(f"\nFirst run of the API on a machine (empty cache: the kernels' build, then "
              f"the first calls): {first_run_compile():.1f} s")
        engine, rows = long_runs()
        print(f"\nLong runs: 1 h at 1 kHz = 3.6e6 samples x 7 joints (engine alone ~{engine:.1f} s):")
        for fmt, wall, peak, size in rows:
            print(f"  {fmt:5s} {wall:8.1f} s wall ({wall / engine:4.1f} x the engine), peak memory "
                  f"{peak:7.0f} MB, file {size:8.0f} MB")


if __name__ == "__main__":
    main()
