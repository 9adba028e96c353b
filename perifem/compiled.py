"""Optional compiled (numba) loops: import a kernel module unless numba is missing or switched off.

The numpy code is the reference and the fallback everywhere; each compiled module performs its
floating-point operations in the same order (see the module's docstring for what it guarantees).

Which loops run: a run's ``[solver] kernel`` (set with :func:`configure`), else the environment
variable of the part (``PERIFEM_PD_KERNEL``, ``PERIFEM_CONTACT_KERNEL``, ``PERIFEM_STEP_KERNEL``,
``PERIFEM_RIGID_KERNEL``), else ``auto``; every one takes ``auto``, ``numba`` or ``numpy``.
The fused peridynamic pass: ``[solver] pd_fused``, else ``PERIFEM_PD_FUSED`` (``true`` or
``false``), else true.
"""
from __future__ import annotations

import functools
import importlib
import os
import warnings
from types import ModuleType
from typing import Callable

__all__ = ["KERNEL_CHOICES", "configure", "kernel_choice", "pd_fused", "optional_kernels", "kernel_loader"]

KERNEL_CHOICES = ("auto", "numba", "numpy")
_SETTINGS: dict[str, object] = {"kernel": None, "pd_fused": None}
_LOADERS: list = []


def configure(kernel: str | None = None, pd_fused: bool | None = None) -> None:
    """Set the kernel choice and the fused pass of this process (a run's ``[solver]`` table);
    None leaves the part to its environment variable."""
    if kernel is not None and kernel not in KERNEL_CHOICES:
        raise ValueError(f"solver.kernel = {kernel!r} is not one of {', '.join(KERNEL_CHOICES)}")
    _SETTINGS.update(kernel=kernel, pd_fused=pd_fused)
    for loader in _LOADERS:
        loader.cache_clear()


def kernel_choice(switch: str) -> str:
    """``auto``, ``numba`` or ``numpy`` for the part whose environment variable is ``switch``."""
    if _SETTINGS["kernel"] is not None:
        return str(_SETTINGS["kernel"])
    name = os.environ.get(switch, "auto")
    if name not in KERNEL_CHOICES:
        raise ValueError(f"{switch} = {name!r} is not one of {', '.join(KERNEL_CHOICES)}")
    return name


def pd_fused() -> bool:
    """Whether the fused peridynamic force pass is wanted (where it is possible)."""
    if _SETTINGS["pd_fused"] is not None:
        return bool(_SETTINGS["pd_fused"])
    text = os.environ.get("PERIFEM_PD_FUSED", "true")
    if text not in ("true", "false"):
        raise ValueError(f"PERIFEM_PD_FUSED = {text!r} is not 'true' or 'false'")
    return text == "true"


def optional_kernels(module: str, switch: str) -> ModuleType | None:
    """The module ``module`` of numba loops, or None when numba is not importable or the choice
    (:func:`kernel_choice`) is ``numpy``; a choice ``numba`` without numba raises ``ValueError``."""
    choice = kernel_choice(switch)
    if choice == "numpy":
        return None
    try:
        with warnings.catch_warnings():  # llvmlite's importlib.resources deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            return importlib.import_module(module)
    except ImportError:
        if choice == "numba":
            raise ValueError(f"kernel 'numba' asked for ({switch} or solver.kernel) but numba is not importable")
        return None


def kernel_loader(load: Callable[[], object]) -> Callable[[], object]:
    """``load`` cached until the next :func:`configure` (decorator of a part's kernel getter)."""
    cached = functools.lru_cache(maxsize=None)(load)
    _LOADERS.append(cached)
    return cached
