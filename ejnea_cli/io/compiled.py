"""The compiled kernels of the io layer, by name: from the ahead-of-time build when the
package was installed with it, else numba's just-in-time build of `kernels` (see
`ejnea_cli.core.compiled`).  Both release the GIL."""
from ..core.compiled import AHEAD_OF_TIME

if AHEAD_OF_TIME:
    from .._aot import format_kernel, scatter_records
else:
    from .kernels import format_kernel, scatter_records

__all__ = ["format_kernel", "scatter_records"]
