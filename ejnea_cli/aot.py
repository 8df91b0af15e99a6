"""The kernels compiled ahead of time, when the package is installed.

Loading numba costs about half a second before the first compiled call, even with its
on-disk cache, which is most of a short `ejnea feedforward`.  So `pip install` also
compiles the serial kernels below, from the same source in `kernels`, into the extension
module `ejnea_cli._aot` with numba's ahead-of-time compiler (numba.pycc, run by
setup.py).  `engine` uses that module when it is there; it loads in about a millisecond
and needs no numba.  The parallel kernel, the controller and the plant stay with numba's
just-in-time compiler, and so does everything when the extension was not built (an
editable checkout, no C compiler: the build is optional).

Every array is typed with layout 'A' (any strides): the ahead-of-time wrappers check
types, not layouts, so that is the one safe choice.
"""
from __future__ import annotations

MODULE = "_aot"

_A1, _A2, _A3 = "float64[:]", "float64[:, :]", "float64[:, :, :]"
_MODEL = f"int64[:], {_A3}, {_A2}, {_A1}, {_A2}, {_A3}, {_A1}, {_A1}"   # joint_type .. wrench
_MOTOR = f"{_A1}, {_A1}, {_A1}, {_A2}"                                   # B, F, K, spring

# name in `kernels`: signature
EXPORTS = {
    "tau_e_kernel": f"void({_MODEL}, {_A3}, int64, {_A3})",
    "motor_layer_kernel": f"void({_MOTOR}, {', '.join([_A2] * 6)}, {_A3})",
    "ejnea_tau": f"void({_MODEL}, {_MOTOR}, {', '.join([_A2] * 5)}, {_A2})",
}


def extension():
    """The setuptools Extension that compiles EXPORTS into ejnea_cli._aot."""
    from numba.pycc import CC

    from . import kernels

    cc = CC(MODULE)
    cc.target_cpu = "host"      # built where it runs (pip builds from source)
    for name, signature in EXPORTS.items():
        cc.export(name, signature)(getattr(kernels, name).py_func)
    return cc.distutils_extension(optional=True)
