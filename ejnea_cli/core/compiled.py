"""The compiled kernels of the core, by name: this source's build for this CPU (built on
first use), or numba's just-in-time compilation of it where that cannot be (see
`ejnea_cli.build`).  Both release the GIL where a kernel's `@njit(nogil=True)` says so."""
from ..build import kernels
from ..exports import KERNELS

_BUILT, AHEAD_OF_TIME, FINGERPRINT = kernels()
_NAMES = [name for name, (module, _, _) in KERNELS.items() if module.startswith("core.")]
globals().update({name: _BUILT[name] for name in _NAMES})
__all__ = ["AHEAD_OF_TIME", "FINGERPRINT", *_NAMES]
