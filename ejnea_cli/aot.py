"""Builds the compiled kernels ahead of time, when the package is installed (setup.py).

Loading numba costs about half a second before the first compiled call, even with its
on-disk cache, which is most of a short `ejnea feedforward`.  So `pip install` compiles
every kernel of `core.kernels`, `core.control_kernels` and `io.kernels`, from the same
source, into the extension module `ejnea_cli._aot` with numba's ahead-of-time compiler
(numba.pycc).  `core.compiled` and `io.compiled` take the kernels from it when it is
there (it loads in about a millisecond and needs no numba), else from numba's
just-in-time build (for instance when the extension could not be built).

The extension's kernels release the GIL as the just-in-time ones do (each as its
`@njit(nogil=...)` says), so a batch spreads over the cores with either build.  Arrays
are typed with layout 'A' (any strides), so the build takes whatever views the Python
side passes.  Not imported at run time.
"""
from __future__ import annotations

MODULE = "_aot"


def _signatures():
    """{name: (function, signature)} of every exported kernel."""
    from numba import njit, types

    from .core import control_kernels as ck
    from .core import kernels as k
    from .core.compiled import BUILD
    from .io import kernels as io

    def array(nd, dtype=types.float64, layout="A"):
        return types.Array(dtype, nd, layout)

    # the control kernels reshape their arguments: they take C-contiguous arrays (as the
    # API passes them); the others, and a single sample's measurements and motion, any
    # views (so that the API need not check their strides)
    f1, f2, f3 = array(1), array(2), array(3)
    c1, c2, c3 = (array(n, layout="C") for n in (1, 2, 3))
    i64, f64, void = types.int64, types.float64, types.void
    model = cmodel = c1                 # the packed model (model.pack)

    @njit
    def build_version():
        return BUILD

    return {
        "build_version": (build_version, i64()),
        "tau_e_kernel": (k.tau_e_kernel, void(model, f1, f3, i64, f3)),
        "ejnea_kernel": (k.ejnea_kernel, i64(model, f1, f2, f2, f2, f2, f2, f2)),
        "ejnea_sample_kernel": (k.ejnea_sample_kernel, i64(model, c1, f1, f1, f1, f1, f1, c1)),
        "motor_kernel": (k.motor_kernel, void(model, f2, f2, f2, f2, f2, f2, f3)),
        "spring_kernel": (k.spring_kernel, void(model, f2, f2)),
        "crba_kernel": (ck.crba_kernel, void(cmodel, c2, c3)),
        "ldl_kernel": (ck.ldl_kernel, void(c3, c3, c2)),
        "ldl_solve_kernel": (ck.ldl_solve_kernel, void(c3, c2, c2, c2)),
        "link_acc_jerk_kernel": (ck.link_acc_jerk_kernel, i64(cmodel, c1, c1, c1, c1, c1, c1,
                                                              c1)),
        "fl_torque_kernel": (ck.fl_torque_kernel, i64(cmodel, c1, c2, f1, f1, f1, f1, f2, c1)),
        "plant_kernel": (ck.plant_kernel, i64(cmodel, c1, c1, c1, c1)),
        "rk4_kernel": (ck.rk4_kernel, i64(i64, cmodel, c1, cmodel, c1, c2, c1, c1, c3, c3, c2,
                                          c3, c3, c2, f64, i64, i64, i64, c2, c2)),
        "format_kernel": (io.format_kernel, void(array(2, types.uint64), array(1, types.uint8),
                                                 array(1, i64), array(1, types.uint8),
                                                 array(1, i64))),
        "scatter_records": (io.scatter_records, void(array(1, types.uint8), array(1, i64),
                                                     array(2, types.uint8),
                                                     array(1, types.uint8), array(1, i64),
                                                     array(1, i64))),
    }


def _gil_as_declared(kernels):
    """numba.pycc compiles every export with one set of flags, which keep the GIL in the
    wrapper.  Each kernel here is compiled to release it as its own `@njit(nogil=...)`
    says, so the two builds agree: the batch kernels release it (threads run their
    parts), the one-sample ones keep it (releasing and taking it back would cost a
    twentieth of their call, as numpy keeps it for small arrays)."""
    import numba.pycc.compiler as pycc
    nogil = {fn.py_func: fn.targetoptions.get("nogil", False) for fn in kernels}
    compile_extra = pycc.compile_extra

    def compile_as_declared(typingctx, targetctx, func, args, return_type, flags, *rest,
                            **kwargs):
        flags = flags.copy()
        flags.release_gil = nogil.get(func, False)
        return compile_extra(typingctx, targetctx, func, args, return_type, flags, *rest,
                             **kwargs)
    pycc.compile_extra = compile_as_declared


def extension():
    """The setuptools Extension that compiles every kernel into ejnea_cli._aot."""
    from numba.pycc import CC

    signatures = _signatures()
    _gil_as_declared([fn for fn, _ in signatures.values()])
    cc = CC(MODULE)
    cc.target_cpu = "host"      # built where it runs (pip builds from source)
    for name, (fn, signature) in signatures.items():
        cc.export(name, signature)(fn.py_func)
    return cc.distutils_extension(optional=True)
