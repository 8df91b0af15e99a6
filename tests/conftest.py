"""Shared fixtures: the bundled specs and random robots for algorithm-vs-algorithm tests."""
import importlib.machinery
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _test_the_installed_build():
    """CI installs the package, its kernels compiled ahead of time, then runs the suite
    from the clone, whose kernels numba would compile just in time (minutes).  When the
    installed package is this very source, file for file, the suite tests it instead;
    otherwise (not installed, installed from other source, editable) the source tree."""
    source = ROOT / "ejnea_cli"
    others = [p for p in sys.path if Path(os.path.abspath(p or os.curdir)) != ROOT]
    spec = importlib.machinery.PathFinder.find_spec("ejnea_cli", others)
    if spec is None or not spec.submodule_search_locations:
        return
    installed = Path(list(spec.submodule_search_locations)[0])
    if installed.resolve() == source.resolve() or not list(installed.glob("_aot*")):
        return
    for file in source.rglob("*.py"):
        twin = installed / file.relative_to(source)
        if not twin.is_file() or twin.read_bytes() != file.read_bytes():
            return
    sys.path[:] = others


_test_the_installed_build()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from ejnea_cli.core.model import PRISMATIC, REVOLUTE, from_dh  # noqa: E402

LWR = ROOT / "robots" / "kuka_lwr.yaml"
PLANAR = ROOT / "robots" / "planar_2r.yaml"
LWR_TRAJ = ROOT / "trajectories" / "lwr_rest_to_rest.yaml"
PLANAR_TRAJ = ROOT / "trajectories" / "planar_2r_waypoints.yaml"


def random_inertia(rng, scale=0.05):
    """A random central inertia: principal moments in [1, 2] x scale (so the triangle
    inequality holds) in a random orientation."""
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag(scale * rng.uniform(1.0, 2.0, 3)) @ Q.T


def random_robot(rng, N, prismatic=(), gravity=None):
    """A random standard-DH chain; joints whose index is in `prismatic` slide."""
    types = [PRISMATIC if i in prismatic else REVOLUTE for i in range(N)]
    return from_dh(
        f"random-{N}", [f"j{i + 1}" for i in range(N)], types,
        alpha=rng.uniform(-np.pi, np.pi, N), a=rng.uniform(-0.5, 0.5, N),
        d=rng.uniform(-0.5, 0.5, N), theta=rng.uniform(-np.pi, np.pi, N),
        mass=rng.uniform(0.5, 3.0, N), com_dh=rng.uniform(-0.2, 0.2, (N, 3)),
        inertia_dh=[random_inertia(rng) for _ in range(N)],
        B=rng.uniform(0.1, 2.0, N), K=rng.uniform(200.0, 2000.0, N),
        gravity=rng.normal(size=3) * 5 if gravity is None else gravity)


def random_motion(rng, N, T):
    """Random joint values q, q', ..., q'''' as a (5, T, N) array."""
    return rng.uniform(-1.5, 1.5, (5, T, N))


def smooth_path(rng, N):
    """q(t) = c + sum_j A_j sin(w_j t + p_j): returns f(t, order) -> (T, N), exact derivatives."""
    A = rng.uniform(0.2, 1.0, (3, N))
    w = rng.uniform(0.5, 2.5, (3, N))
    p = rng.uniform(0, 2 * np.pi, (3, N))
    c = rng.uniform(-1, 1, N)

    def f(t, k):
        t = np.asarray(t, float)[:, None, None]
        val = (A * w ** k * np.sin(w * t + p + k * np.pi / 2)).sum(axis=1)
        return val + (c if k == 0 else 0.0)
    return f


@pytest.fixture
def rng():
    return np.random.default_rng(20151001)


def readme_section(title) -> str:
    """The README's section `## title`, up to the next one."""
    text = (ROOT / "README.md").read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else None]


def readme_shell(tmp_path):
    """A copy of the bundled specs in tmp_path, and a function that runs a README block
    there: bash (`-euo pipefail`, `ejnea` and `python` being this interpreter, the
    package run as `python -m ejnea_cli`) or Python.  Returns the CompletedProcess."""
    import shutil
    import subprocess
    shutil.copytree(ROOT / "robots", tmp_path / "robots")
    shutil.copytree(ROOT / "trajectories", tmp_path / "trajectories")
    bindir = tmp_path / ".bin"
    bindir.mkdir()
    (bindir / "ejnea").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m ejnea_cli "$@"\n')
    (bindir / "ejnea").chmod(0o755)
    (bindir / "python").symlink_to(sys.executable)
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}"}

    def run(code, lang="bash"):
        cmd = ["bash", "-euo", "pipefail", "-c", code] if lang == "bash" else \
            [sys.executable, "-c", code]
        return subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=300)
    return run
