"""The compiled kernels of the io layer, by name (see `ejnea_cli.core.compiled`)."""
from ..build import kernels
from ..exports import KERNELS

__all__ = [name for name, (module, _, _) in KERNELS.items() if module.startswith("io.")]
globals().update({name: kernels()[0][name] for name in __all__})
