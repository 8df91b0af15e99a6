"""Peak memory and wall time of `ejnea plot` on long results (the KUKA LWR at 1 kHz).

    python benchmarks/plot_memory.py [--minutes 15 60] [--format mcap csv] [--keep DIR]

For each length it writes the LWR's rest-to-rest motion stretched over that many minutes
at 1 kHz with `ejnea feedforward` (skipped when DIR already holds the file), then runs
`ejnea plot FILE -o figs.pdf` in a child process and prints its wall time and peak
resident memory (the child's own, from wait4's rusage).  The targets (issue 17): a
15-minute 1 kHz MCAP in under 1.5 GB and 30 s, an hour in the same memory.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "robots" / "kuka_lwr.yaml"
EJNEA = [sys.executable, "-m", "ejnea_cli"]

SPEC = """name: lwr-{minutes}-min
unit: deg
duration: {seconds}
sample_time: 0.001
start: [-100, -90, 110, -100, -90, 90, -110]
goal: [100, 90, -100, 80, 100, -80, 105]
"""


def measured(cmd) -> tuple:
    """(wall s, peak RSS bytes) of a child process running cmd."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}: {proc.stderr.read().decode()}")
    return wall, usage.ru_maxrss * 1024          # ru_maxrss is in KiB on Linux


def result_file(d: Path, minutes: float, fmt: str) -> Path:
    out = d / f"lwr_{minutes:g}min.{fmt}"
    if not out.exists():
        spec = d / f"lwr_{minutes:g}min.yaml"
        spec.write_text(SPEC.format(minutes=f"{minutes:g}", seconds=60 * minutes))
        print(f"writing {out.name} ...", flush=True)
        subprocess.run(EJNEA + ["feedforward", str(ROBOT), str(spec), "-o", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[15, 60])
    ap.add_argument("--format", nargs="+", default=["mcap"], choices=["mcap", "csv"])
    ap.add_argument("--keep", type=Path, help="a directory for the results (kept)")
    args = ap.parse_args()
    d = args.keep or Path(tempfile.mkdtemp(prefix="ejnea-plot-"))
    d.mkdir(parents=True, exist_ok=True)
    try:
        print(f"{'file':<22} {'size':>9} {'samples':>9} {'wall':>8} {'peak memory':>12}")
        for fmt in args.format:
            for minutes in args.minutes:
                path = result_file(d, minutes, fmt)
                wall, peak = measured(EJNEA + ["plot", str(path), "-o", str(d / "figs.pdf")])
                print(f"{path.name:<22} {path.stat().st_size / 1e9:7.2f} GB "
                      f"{int(60_000 * minutes) + 1:>9} {wall:6.1f} s {peak / 1e6:9.0f} MB",
                      flush=True)
    finally:
        if args.keep is None:
            shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
