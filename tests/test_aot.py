"""The ahead-of-time build of the kernels (ejnea_cli._aot, made by `pip install`) against
numba's just-in-time compilation of the same source, in the installed package.

The tests import the package from the source tree, where that extension is usually not
built, so a child Python started outside the tree finds the installed one, as the `ejnea`
command does.
"""
import subprocess
import sys

import numpy as np
import pytest

from conftest import LWR, LWR_TRAJ, random_robot
from ejnea_cli.core import control_kernels, kernels
from ejnea_cli.core.engine import tip_wrench_in_last_joint

COLD_COMMAND = r"""
import sys
from ejnea_cli.app.cli import main
sys.argv = ["ejnea", "feedforward", sys.argv[1], sys.argv[2], "-o", sys.argv[3]]
try:
    main()
except SystemExit as e:
    assert not e.code, e.code
print("numba loaded" if "numba" in sys.modules else "numba not loaded")
"""


def installed_aot(tmp_path):
    """The installed package's ahead-of-time build, loaded into this process (whose
    ejnea_cli is the source tree's, compiled just in time)."""
    import importlib.util

    probe = subprocess.run([sys.executable, "-c", "from ejnea_cli.core import compiled; "
                            "import ejnea_cli; print(ejnea_cli._aot.__file__ "
                            "if compiled.AHEAD_OF_TIME else '')"], cwd=tmp_path,
                           capture_output=True, text=True)
    path = probe.stdout.strip()
    if probe.returncode != 0 or not path:
        pytest.skip("the installed ejnea_cli has no ahead-of-time build")
    spec = importlib.util.spec_from_file_location("ejnea_cli._aot", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_aot_kernels_equal_the_jit_kernels(tmp_path, rng):
    """Random chains with prismatic joints, tip wrenches and polynomial springs, sample
    counts that fill lanes partly: the two compilations of one source agree to rounding,
    for every exported kernel."""
    aot = installed_aot(tmp_path)
    worst = 0.0

    def same(a, b):
        nonlocal worst
        worst = max(worst, np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))

    for N, prismatic, T in [(7, (), 1), (3, (1,), 31), (6, (0, 4), 33), (12, (5,), 100)]:
        r = random_robot(rng, N, prismatic=prismatic)
        r = r.replace(spring=np.abs(rng.normal(size=(N, 2))) * 1e3,    # k3, k5 > 0: monotone
                      F=rng.uniform(0, 1, N))
        m, w = r.model, tip_wrench_in_last_joint(r, rng.normal(size=6))
        for P in (0, 1, 2):
            Q = rng.uniform(-1.5, 1.5, (T, N, P + 3))
            a, b = np.empty((T, N, P + 1)), np.empty((T, N, P + 1))
            aot.tau_e_kernel(m, w, Q, P, a)
            kernels.tau_e_kernel(m, w, Q, P, b)
            same(a, b)
        x = [rng.uniform(-1, 1, (T, N)) for _ in range(6)]
        a, b = np.empty((5, T, N)), np.empty((5, T, N))
        aot.motor_kernel(m, *x, a)
        kernels.motor_kernel(m, *x, b)
        same(a, b)
        a, b = np.empty((T, N)), np.empty((T, N))               # tau_d (44) in one call
        assert aot.ejnea_kernel(m, w, *x[:5], a) == kernels.ejnea_kernel(m, w, *x[:5], b) == -1
        same(a, b)
        one = [np.ascontiguousarray(v[0]) for v in x[:5]]
        a, b = np.empty(N), np.empty(N)                         # tau_d of one sample
        assert (aot.ejnea_sample_kernel(m, w, *one, a)
                == kernels.ejnea_sample_kernel(m, w, *one, b) == -1)
        same(a, b)
        a, b = np.empty((T, N, N)), np.empty((T, N, N))
        aot.crba_kernel(m, x[0], a)
        control_kernels.crba_kernel(m, x[0], b)
        same(a, b)
        q, dq, tau_e, dtau_e = (v[0].copy() for v in x[:4])
        qd = np.ascontiguousarray(rng.uniform(-1, 1, (5, N)))
        gains = np.ascontiguousarray(np.tile([[1.6e5], [3.2e4], [2.4e3], [80.0]], (1, N)))
        a, b = np.empty(N), np.empty(N)
        aot.fl_torque_kernel(m, w, gains, q, dq, tau_e, dtau_e, qd, a)
        control_kernels.fl_torque_kernel(m, w, gains, q, dq, tau_e, dtau_e, qd, b)
        same(a, b)
        state, tau = rng.uniform(-0.1, 0.1, 4 * N), rng.uniform(-1, 1, N)
        a, b = np.empty(4 * N), np.empty(4 * N)
        aot.plant_kernel(m, w, state, tau, a)
        control_kernels.plant_kernel(m, w, state, tau, b)
        same(a, b)
    assert worst <= 1e-13


def test_a_short_feedforward_runs_without_loading_numba(tmp_path):
    """The point of the build: `ejnea feedforward` on the bundled example, in a Python that
    imports the installed package, never imports numba (whose start-up is ~0.5 s)."""
    installed_aot(tmp_path)
    p = subprocess.run([sys.executable, "-c", COLD_COMMAND, str(LWR), str(LWR_TRAJ),
                        str(tmp_path / "o.csv")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().endswith("numba not loaded"), p.stdout


FRESH_BATCH = r"""
import sys
import numpy as np
import ejnea_cli as ej
from ejnea_cli.core import cores
robot = ej.load_robot(sys.argv[1])
qs = np.random.default_rng(0).uniform(-1, 1, (5, 4001, robot.N))
tau = ej.ejnea(robot, *qs)
print("numba" in sys.modules, bool(cores._POOL) or cores.CORES == 1)
"""


def test_a_fresh_process_spreads_a_batch_over_the_cores_without_numba(tmp_path):
    """The API's full speed whatever was imported before: in a Python that imports only
    ejnea_cli, a batch of 4001 samples runs on the thread pool (the ahead-of-time
    kernels release the GIL), and numba is never loaded."""
    installed_aot(tmp_path)
    p = subprocess.run([sys.executable, "-c", FRESH_BATCH, str(LWR)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "True"], p.stdout


def _main_thread_progress_during(call) -> int:
    """How many times this thread got the GIL back while `call` ran in another one."""
    import threading
    started, done, count = threading.Event(), threading.Event(), 0

    def work():
        started.set()
        call()
        done.set()
    worker = threading.Thread(target=work)
    worker.start()
    started.wait()
    while not done.is_set():
        count += 1
    worker.join()
    return count


def test_both_builds_release_the_gil_in_a_batch_kernel(tmp_path):
    """A batch kernel (@njit(nogil=True)) lets other threads run while it works, in the
    ahead-of-time build as in the just-in-time one (`ejnea_cli.aot` compiles each kernel
    as its decorator says): the main thread counts while the other computes."""
    aot = installed_aot(tmp_path)
    import ejnea_cli as ej
    robot = ej.load_robot(LWR)
    wrench = tip_wrench_in_last_joint(robot, None)
    qs = np.random.default_rng(0).uniform(-1, 1, (5, 400000, 7))
    tau = np.empty((400000, 7))
    assert kernels.ejnea_kernel.targetoptions.get("nogil")
    for build in (aot, kernels):
        build.ejnea_kernel(robot.model, wrench, *(x[:16] for x in qs), tau[:16])  # compiled
        assert _main_thread_progress_during(
            lambda: build.ejnea_kernel(robot.model, wrench, *qs, tau)) > 500000
