"""Shared fixtures: the bundled specs and random robots for algorithm-vs-algorithm tests."""
import os
from pathlib import Path

import numpy as np
import pytest

from ejnea_cli.core.model import PRISMATIC, REVOLUTE, from_dh

ROOT = Path(__file__).resolve().parents[1]
# The processes the tests start (`python -m ejnea_cli`, the installed `ejnea` command) run
# the tree's code too, installed or not, editable or not.
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [
    p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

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


def shown(quoted, printed) -> bool:
    """Whether `quoted` is one of the lines `printed`, where `< X` in it stands for a
    number at most X (a figure at the level of rounding, which no machine need repeat)."""
    import re
    parts = re.split(r"< ([0-9.]+(?:e[+-]?[0-9]+)?)", quoted)
    pattern = re.compile("".join(re.escape(p) if k % 2 == 0 else r"([0-9.]+(?:e[+-]?[0-9]+)?)"
                                 for k, p in enumerate(parts)))
    bounds = [float(b) for b in parts[1::2]]
    for line in printed:
        m = pattern.fullmatch(line)
        if m and all(float(v) <= b for v, b in zip(m.groups(), bounds)):
            return True
    return False


def on_a_terminal(cmd, **kw):
    """(the finished process, what it wrote to stderr) of `cmd` whose stderr is a
    pseudo-terminal."""
    import pty
    import subprocess
    master, slave = pty.openpty()
    p = subprocess.run(cmd, stderr=slave, stdout=subprocess.PIPE, timeout=300, **kw)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:              # the terminal's other side is closed: all read
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    return p, seen
