"""Throughput of `ejnea batch`: 1000 KUKA LWR jobs (401 samples each, CSV).

    python benchmarks/batch_throughput.py [--jobs 1000] [-j 2] [--repeat 1] [--keep DIR]

Makes N copies of trajectories/lwr_rest_to_rest.yaml with slightly different goals (so
each job computes something different) and a manifest pairing robots/kuka_lwr.yaml with
all of them, in a temporary directory; then

1. runs the batch through the Python API (`ejnea_cli.app.batch.run_batch`, workers=-j);
2. runs it again through the command line (`python -m ejnea_cli batch MANIFEST -j N`,
   i.e. with interpreter start, manifest parsing, progress lines and summary.csv);
3. times, in this process on one core, what a job costs without any batch machinery:
   parsing its trajectory file, the engine alone (`ejnea_cli.feedforward`), and writing
   its CSV (in memory, and atomically to a file) -- medians of many runs.

and prints jobs/s, the wall time per job and the per-job overhead: the workers' time per
job (wall x workers / jobs) minus the single-core cost of parsing + engine + writing.
"""
from __future__ import annotations

import argparse
import io
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ejnea_cli  # noqa: E402
from ejnea_cli.app.batch import load_manifest, run_batch  # noqa: E402
from ejnea_cli.app.pipeline import Summary, write_result  # noqa: E402
from ejnea_cli.core.cores import set_cores  # noqa: E402
from ejnea_cli.core.nominal import feedforward_chunks  # noqa: E402
from ejnea_cli.io.results import write_csv  # noqa: E402


def make_jobs(base: Path, n: int) -> Path:
    """N trajectories t/lwr_00000.yaml..., the goal of joint 1 moved by k * 0.01 deg."""
    text = (ROOT / "trajectories" / "lwr_rest_to_rest.yaml").read_text()
    assert "goal: [100," in text
    (base / "t").mkdir(parents=True)
    for k in range(n):
        (base / "t" / f"lwr_{k:05d}.yaml").write_text(
            text.replace("goal: [100,", f"goal: [{100 - 0.01 * k:.2f},"))
    shutil.copy(ROOT / "robots" / "kuka_lwr.yaml", base / "kuka_lwr.yaml")
    manifest = base / "manifest.yaml"
    manifest.write_text("output_dir: out\nformat: csv\njobs:\n"
                        "  - {robot: kuka_lwr.yaml, trajectory: 't/*.yaml'}\n")
    return manifest


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def single_job_costs(base: Path, repeat: int = 50) -> dict:
    """Median seconds of each part of one job, in this process, one engine thread."""
    robot = ejnea_cli.load_robot(base / "kuka_lwr.yaml")
    tpath = base / "t" / "lwr_00000.yaml"
    traj = ejnea_cli.load_trajectory(tpath)
    ejnea_cli.feedforward(robot, traj)                      # load the compiled kernels
    res = ejnea_cli.feedforward(robot, traj)
    costs = {}
    costs["parse robot"] = median_time(lambda: ejnea_cli.load_robot(base / "kuka_lwr.yaml"), repeat)
    costs["parse trajectory"] = median_time(lambda: ejnea_cli.load_trajectory(tpath), repeat)
    threads = set_cores(1)
    set_cores(threads)
    costs[f"engine ({threads} threads)"] = median_time(lambda: ejnea_cli.feedforward(robot, traj),
                                                     repeat)
    set_cores(1)                                            # as in a batch worker
    costs["engine (1 thread)"] = median_time(lambda: ejnea_cli.feedforward(robot, traj), repeat)
    costs["CSV text (in memory)"] = median_time(lambda: write_csv(io.BytesIO(), [res], robot.N),
                                                max(5, repeat // 5))
    out = base / "single.csv"

    def whole_job():        # what a worker does for one job, minus the batch machinery
        s = Summary(robot)
        write_result(out, "csv", s.watch(feedforward_chunks(robot, traj)), robot, traj)
    costs["engine + CSV file (atomic)"] = median_time(whole_job, max(5, repeat // 5))
    set_cores(threads)
    return costs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1000)
    ap.add_argument("-j", "--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="batch runs of each kind")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR (kept) instead of a temp dir")
    args = ap.parse_args(argv)

    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="ejnea-bench-"))
    if base.exists() and any(base.iterdir()):
        sys.exit(f"{base} is not empty")
    try:
        manifest = make_jobs(base, args.jobs)
        n = args.jobs
        print(f"{n} jobs: robots/kuka_lwr.yaml x {n} LWR rest-to-rest trajectories "
              f"(401 samples, 7 joints, CSV); {args.workers} workers; "
              f"{os.cpu_count()} cores; Python {sys.version.split()[0]}")

        api, cli = [], []
        for _ in range(args.repeat):
            shutil.rmtree(base / "out", ignore_errors=True)
            t0 = time.perf_counter()
            batch = load_manifest(manifest)
            (base / "out").mkdir()
            results = run_batch(batch, workers=args.workers)
            api.append(time.perf_counter() - t0)
            bad = [r for r in results if r.status != "ok"]
            assert not bad, bad[:3]

            shutil.rmtree(base / "out")
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "ejnea_cli", "batch", str(manifest),
                                "-j", str(args.workers)], cwd=base, capture_output=True, text=True)
            cli.append(time.perf_counter() - t0)
            assert p.returncode == 0, p.stderr[-2000:]
            assert len(list((base / "out").glob("*.csv"))) == n + 1        # + summary.csv

        # 200 of the jobs: the slope between the two runs is the marginal wall time
        # of a job, the rest the fixed start-up (spawning the workers, loading the engine)
        small = base / "small.yaml"
        small.write_text("output_dir: out_small\nformat: csv\njobs:\n"
                         "  - {robot: kuka_lwr.yaml, trajectory: 't/lwr_00[01]*.yaml'}\n")
        part = []
        for _ in range(args.repeat if n > 400 else 0):
            shutil.rmtree(base / "out_small", ignore_errors=True)
            t0 = time.perf_counter()
            b = load_manifest(small)
            (base / "out_small").mkdir()
            run_batch(b, workers=args.workers)
            part.append(time.perf_counter() - t0)
        m = 200

        costs = single_job_costs(base)
        serial = (costs["parse trajectory"] + costs["engine + CSV file (atomic)"])

        print("\nbatch                      wall s   jobs/s   wall ms/job   worker ms/job")
        for label, times in (("run_batch (Python API)", api), ("ejnea batch (CLI)", cli)):
            w = min(times)
            print(f"{label:<26} {w:7.2f}  {n / w:7.1f}  {1e3 * w / n:11.2f}  "
                  f"{1e3 * w * args.workers / n:13.2f}")
        print("\none job, single core, no batch machinery (median)          ms")
        for k, v in costs.items():
            print(f"  {k:<56} {1e3 * v:6.2f}")
        print(f"  {'parse trajectory + engine + CSV file = one job':<56} {1e3 * serial:6.2f}")
        w = min(api)
        per_worker = w * args.workers / n
        print(f"\nideal with {args.workers} workers: {args.workers / serial:.1f} jobs/s; "
              f"measured {n / w:.1f} jobs/s (API), {n / min(cli):.1f} jobs/s (CLI)")
        print(f"per-job overhead of the batch (API), start-up included: "
              f"{1e3 * (per_worker - serial):.2f} ms of worker time per job "
              f"({100 * (per_worker - serial) / serial:.0f} % of the job's own "
              f"{1e3 * serial:.2f} ms)")
        if not part:
            return
        slope = (w - min(part)) / (n - m)
        print(f"{m} jobs take {min(part):.2f} s: marginal {1e3 * slope:.2f} ms wall per job "
              f"({1e3 * slope * args.workers:.2f} ms worker time, overhead "
              f"{1e3 * (slope * args.workers - serial):.2f} ms beside the engine's "
              f"{1e3 * costs['engine (1 thread)']:.2f} ms), start-up "
              f"{w - n * slope:.2f} s")
    finally:
        if not args.keep:
            shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
