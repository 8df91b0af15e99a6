"""The benchmark's measuring code runs (tiny sizes, no figure checked: speed is not tested)."""
import importlib.util
from pathlib import Path

import numpy as np

import ejnea_cli

from conftest import LWR

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench.py"


def _bench():
    spec = importlib.util.spec_from_file_location("ejnea_bench", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmark_parts_run():
    bench = _bench()
    robot = ejnea_cli.load_robot(LWR)
    rows, _ = bench.api_against_pinocchio(robot, T=64, rounds=1)
    assert all(np.isfinite(t) and t > 0 for _, t, *_ in rows)
    rows = bench.scaling(rounds=1)
    assert [N for N, *_ in rows] == [7, 14, 28, 56, 112]
    assert all(per_sample > 0 and step > 0 for _, per_sample, step in rows)


def test_fit_benchmark_parts_run():
    spec = importlib.util.spec_from_file_location(
        "ejnea_fit_bench", BENCH.with_name("fit_quality.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    seconds, knots, interp = module.fit_100k(n=2000, repeats=1)
    assert seconds > 0 and interp > 0 and knots >= 2
    assert module.peak_memory(1000) > 0
