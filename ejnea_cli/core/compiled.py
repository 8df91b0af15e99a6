"""The compiled kernels of the core, by name: from the ahead-of-time build when the
package was installed with it (the extension `ejnea_cli._aot`, which loads in about a
millisecond and needs no numba), else from numba's just-in-time build of `kernels`
(cached on disk).  Both release the GIL where a kernel's `@njit(nogil=True)` says so.
See `ejnea_cli.aot`."""
BUILD = 5   # the kernels' signatures; an ahead-of-time build of another is ignored

try:
    from .. import _aot
    if _aot.build_version() != BUILD:
        raise ImportError("an ahead-of-time build of other kernels")
    from .._aot import (crba_kernel, ejnea_kernel, ejnea_sample_kernel, fl_torque_kernel,
                        ldl_kernel, ldl_solve_kernel, link_acc_jerk_kernel, motor_kernel,
                        plant_kernel, rk4_kernel, spring_kernel, tau_e_kernel)
    AHEAD_OF_TIME = True
except ImportError:
    from .control_kernels import (crba_kernel, fl_torque_kernel, ldl_kernel,
                                  ldl_solve_kernel, link_acc_jerk_kernel, plant_kernel,
                                  rk4_kernel)
    from .kernels import (ejnea_kernel, ejnea_sample_kernel, motor_kernel, spring_kernel,
                          tau_e_kernel)
    AHEAD_OF_TIME = False

__all__ = ["AHEAD_OF_TIME", "BUILD", "crba_kernel", "ejnea_kernel", "ejnea_sample_kernel",
           "fl_torque_kernel", "ldl_kernel", "ldl_solve_kernel", "link_acc_jerk_kernel",
           "motor_kernel", "plant_kernel", "rk4_kernel", "spring_kernel", "tau_e_kernel"]
