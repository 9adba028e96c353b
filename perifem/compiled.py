"""Optional compiled (numba) loops: import a kernel module unless numba is missing or switched off.

The numpy code is the reference and the fallback everywhere; each compiled module performs its
floating-point operations in the same order (see the module's docstring for what it guarantees).
"""
from __future__ import annotations

import importlib
import os
import warnings
from types import ModuleType


def optional_kernels(module: str, switch: str) -> ModuleType | None:
    """The module ``module`` of numba loops, or None when numba is not importable or the
    environment variable ``switch`` is ``numpy``."""
    if os.environ.get(switch, "auto") == "numpy":
        return None
    try:
        with warnings.catch_warnings():  # llvmlite's importlib.resources deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            return importlib.import_module(module)
    except ImportError:
        return None
