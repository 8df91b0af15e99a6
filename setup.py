"""Everything about the package is in pyproject.toml; this file only adds the
ahead-of-time compiled kernels (see ejnea_cli/aot.py)."""
import os
import sys

from setuptools import setup

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
try:
    from ejnea_cli.aot import extension  # noqa: E402

    ext_modules = [extension()]          # optional: a failed compile is skipped
except ImportError:                      # a numba without pycc: the JIT serves everything
    ext_modules = []

setup(ext_modules=ext_modules)
