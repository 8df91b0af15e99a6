"""Everything about the package is in pyproject.toml; this file only adds the
ahead-of-time compiled kernels (see ejnea_cli/aot.py)."""
import os
import sys

from setuptools import setup

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ejnea_cli.aot import extension  # noqa: E402

setup(ext_modules=[extension()])
