"""The kernels compiled ahead of time, when the package is installed.

Loading numba costs about half a second before the first compiled call, even with its
on-disk cache, which is most of a short `ejnea feedforward`.  So `pip install` also
compiles the serial kernels in EXPORTS, from the same source in `kernels` and `textfmt`,
into the extension module `ejnea_cli._aot` with numba's ahead-of-time compiler
(numba.pycc, run by setup.py).  `kernel()` hands out that module's functions when it is
there: it loads in about a millisecond and needs no numba.  Batches spread over the
cores (the threads need numba's GIL-free build), text formatted on all cores, the
controller and the plant stay with numba's just-in-time compiler (their cost is per call,
not start-up), and so does everything when the extension was not built (the build is
optional, e.g. without a C compiler).

Every array is typed with layout 'A' (any strides), so the build takes whatever views
the Python side passes.
"""
from __future__ import annotations

import importlib
import sys

try:
    from . import _aot as BUILT
except ImportError:
    BUILT = None

MODULE = "_aot"

_A1, _A2, _A3 = "float64[:]", "float64[:, :]", "float64[:, :, :]"
_MODEL = f"int64[:], {_A3}, {_A2}, {_A1}, {_A2}, {_A3}, {_A1}, {_A1}"   # joint_type .. wrench
_MOTOR = f"{_A1}, {_A1}, {_A1}, {_A2}"                                   # B, F, K, spring

# name: (module of kernels, signature)
EXPORTS = {
    "tau_e_kernel": ("kernels", f"void({_MODEL}, {_A3}, int64, {_A3})"),
    "ejnea_kernel": ("kernels", f"void({_MODEL}, {_MOTOR}, {', '.join([_A2] * 6)})"),
    "motor_layer_kernel": ("kernels", f"void({_MOTOR}, {', '.join([_A2] * 6)}, {_A3})"),
    "format_kernel": ("textfmt", "void(uint64[:, :], uint8[:], int64[:], uint8[:], int64[:])"),
    "scatter_records": ("textfmt", "void(uint8[:], int64[:], uint8[:, :], uint8[:], int64[:], "
                                   "int64[:])"),
}


def jit(module: str):
    """A module of kernels as numba compiles it just in time (imported on first use)."""
    return sys.modules.get(f"{__package__}.{module}") or importlib.import_module(f".{module}",
                                                                               __package__)


def numba_loaded() -> bool:
    """Whether numba's compiled code is at hand at no start-up cost: there is no
    ahead-of-time build, or numba has been imported already."""
    return BUILT is None or "numba" in sys.modules


def kernel(module: str, name: str):
    """The compiled function `name` of `module`: from the ahead-of-time build when that
    exists and exports it (numba stays unloaded), else numba's."""
    if BUILT is not None and name in EXPORTS:
        return getattr(BUILT, name)
    return getattr(jit(module), name)


def extension():
    """The setuptools Extension that compiles EXPORTS into ejnea_cli._aot."""
    from numba.pycc import CC

    cc = CC(MODULE)
    cc.target_cpu = "host"      # built where it runs (pip builds from source)
    for name, (module, signature) in EXPORTS.items():
        cc.export(name, signature)(getattr(jit(module), name).py_func)
    return cc.distutils_extension(optional=True)
