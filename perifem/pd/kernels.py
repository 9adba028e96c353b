r"""Elementwise PMB bond kernels: ``eta <- t eta`` with :math:`t = k\mu/r - k\mu/r_0`, breaking.

Two interchangeable implementations with identical floating-point operations (results agree
bit for bit):

* ``"numpy"``: in-place ufuncs on cache-sized chunks of bonds (a loop over chunks, not bonds);
* ``"numba"``: one fused pass per bond (reads eta, k mu, k mu / r0, rc^2 once), used when numba
  is importable (Debian ``python3-numba``).

``PERIFEM_PD_KERNEL=numpy`` forces the numpy kernel.

When every bond of every rank joins two owned nodes (grains whole on a rank, the bulk scenes),
:func:`local_force_kernel` does the whole force evaluation in one compiled pass over the bonds:
gather both ends, the elementwise force, scatter-add to both nodes, in the order PETSc's
``B y`` / ``B^T`` products use, so that its forces equal theirs bit for bit.
"""
from __future__ import annotations

import functools
import warnings
from typing import Callable

import numpy as np

from perifem.compiled import kernel_choice

CHUNK = 8192
"""Bonds per numpy chunk (temporaries stay in cache)."""

Kernel = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray], int]
"""``n = kernel(eta, kmu, kmu_r0, rc2, breaking, flags)``: eta (nb, dim) updated in place; when
``breaking``, n bonds have r^2 > rc2: their force is zero and, if n > 0, ``flags`` (bool, nb)
marks them."""


def squared_lengths(e: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """``out <- |e|^2`` row-wise for a chunk of bond vectors (``tmp``: scratch of the same length)."""
    np.multiply(e[:, 0], e[:, 0], out=out)
    for d in range(1, e.shape[1]):  # strided components: twice as fast as einsum
        np.multiply(e[:, d], e[:, d], out=tmp)
        np.add(out, tmp, out=out)
    return out


def numpy_kernel(eta: np.ndarray, kmu: np.ndarray, kmu_r0: np.ndarray, rc2: np.ndarray,
                 breaking: bool, flags: np.ndarray) -> int:
    """Chunked in-place numpy implementation of :data:`Kernel`."""
    nb = len(eta)
    m = min(CHUNK, max(nb, 1))
    r2_buf, t_buf = np.empty(m), np.empty(m)
    count = 0
    for a in range(0, nb, CHUNK):
        b = min(a + CHUNK, nb)
        e, r2, t = eta[a:b], r2_buf[: b - a], t_buf[: b - a]
        squared_lengths(e, r2, t)
        np.sqrt(r2, out=t)
        np.divide(kmu[a:b], t, out=t)
        np.subtract(t, kmu_r0[a:b], out=t)
        if breaking:
            brk = flags[a:b]
            np.greater(r2, rc2[a:b], out=brk)
            if brk.any():
                idx = np.flatnonzero(brk)
                t[idx] = 0.0
                count += len(idx)
        np.multiply(e, t[:, None], out=e)
    return count


@functools.lru_cache(maxsize=None)
def numba_jit():
    """numba's ``njit`` with these kernels' options, or None when numba is not importable."""
    try:
        with warnings.catch_warnings():  # llvmlite's importlib.resources deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")


@functools.lru_cache(maxsize=None)
def _numba_kernel() -> Kernel | None:
    """The fused kernel: one branch-free (vectorizable) pass, specialised for dim 2 and 3."""
    jit = numba_jit()
    if jit is None:
        return None

    @jit
    def pass2(e, kmu, kmu_r0, rc2, breaking, flags):  # pragma: no cover - compiled
        count = 0
        for b in range(kmu.shape[0]):
            x, y = e[2 * b], e[2 * b + 1]
            r2 = x * x + y * y
            t = kmu[b] / np.sqrt(r2) - kmu_r0[b]
            over = breaking and r2 > rc2[b]
            flags[b] = over
            count += over
            t = 0.0 if over else t
            e[2 * b], e[2 * b + 1] = x * t, y * t
        return count

    @jit
    def pass3(e, kmu, kmu_r0, rc2, breaking, flags):  # pragma: no cover - compiled
        count = 0
        for b in range(kmu.shape[0]):
            x, y, z = e[3 * b], e[3 * b + 1], e[3 * b + 2]
            r2 = x * x + y * y + z * z
            t = kmu[b] / np.sqrt(r2) - kmu_r0[b]
            over = breaking and r2 > rc2[b]
            flags[b] = over
            count += over
            t = 0.0 if over else t
            e[3 * b], e[3 * b + 1], e[3 * b + 2] = x * t, y * t, z * t
        return count

    def fused(eta: np.ndarray, kmu: np.ndarray, kmu_r0: np.ndarray, rc2: np.ndarray,
              breaking: bool, flags: np.ndarray) -> int:
        return (pass2 if eta.shape[1] == 2 else pass3)(eta.reshape(-1), kmu, kmu_r0, rc2, breaking, flags)

    return fused


LocalForceKernel = Callable[[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             np.ndarray, bool, np.ndarray, np.ndarray], int]
"""``n = kernel(dim, y, i, j, kmu, kmu_r0, rc2, breaking, flags, f)``: y, f flat (n dim,) nodal
positions (m) and forces (N, overwritten); i, j local node indices (nb,); when ``breaking``, n
bonds have r^2 > rc2: their force is zero and ``flags`` (bool, nb) is set True for them (and
left alone elsewhere: the caller clears it)."""


@functools.lru_cache(maxsize=None)
def local_force_kernel() -> LocalForceKernel | None:
    """The fused gather-force-scatter pass over local bonds (None without numba)."""
    jit = numba_jit()
    if jit is None:
        return None

    # Bonds come sorted by i: the forces on node i stay in registers over its run of bonds
    # (loaded when the run starts, stored when it ends; no other bond touches them meanwhile, as
    # j > i), the same additions in the same order as B^T's scatter.
    @jit
    def pass2(y, i, j, kmu, kmu_r0, rc2, breaking, flags, f):  # pragma: no cover - compiled
        f[:] = 0.0
        count = 0
        p = -1
        ax = az = yx = yz = 0.0
        for b in range(kmu.shape[0]):
            if 2 * i[b] != p:
                if p >= 0:
                    f[p], f[p + 1] = ax, az
                p = 2 * i[b]
                ax, az, yx, yz = f[p], f[p + 1], y[p], y[p + 1]
            q = 2 * j[b]
            x, z = -yx + y[q], -yz + y[q + 1]
            r2 = x * x + z * z
            t = kmu[b] / np.sqrt(r2) - kmu_r0[b]
            if breaking and r2 > rc2[b]:
                flags[b] = True
                count += 1
                t = 0.0
            x, z = x * t, z * t
            ax += -x
            az += -z
            f[q] += x
            f[q + 1] += z
        if p >= 0:
            f[p], f[p + 1] = ax, az
        return count

    @jit
    def pass3(y, i, j, kmu, kmu_r0, rc2, breaking, flags, f):  # pragma: no cover - compiled
        f[:] = 0.0
        count = 0
        p = -1
        ax = az = aw = yx = yz = yw = 0.0
        for b in range(kmu.shape[0]):
            if 3 * i[b] != p:
                if p >= 0:
                    f[p], f[p + 1], f[p + 2] = ax, az, aw
                p = 3 * i[b]
                ax, az, aw, yx, yz, yw = f[p], f[p + 1], f[p + 2], y[p], y[p + 1], y[p + 2]
            q = 3 * j[b]
            x, z, w = -yx + y[q], -yz + y[q + 1], -yw + y[q + 2]
            r2 = x * x + z * z + w * w
            t = kmu[b] / np.sqrt(r2) - kmu_r0[b]
            if breaking and r2 > rc2[b]:
                flags[b] = True
                count += 1
                t = 0.0
            x, z, w = x * t, z * t, w * t
            ax += -x
            az += -z
            aw += -w
            f[q] += x
            f[q + 1] += z
            f[q + 2] += w
        if p >= 0:
            f[p], f[p + 1], f[p + 2] = ax, az, aw
        return count

    def fused(dim: int, y: np.ndarray, i: np.ndarray, j: np.ndarray, kmu: np.ndarray,
              kmu_r0: np.ndarray, rc2: np.ndarray, breaking: bool, flags: np.ndarray,
              f: np.ndarray) -> int:
        return (pass2 if dim == 2 else pass3)(y, i, j, kmu, kmu_r0, rc2, breaking, flags, f)

    return fused


def get_kernel(name: str | None = None) -> tuple[str, Kernel]:
    """The kernel ``name`` ("numpy" or "numba"); default: ``[solver] kernel``, else
    $PERIFEM_PD_KERNEL (:mod:`perifem.compiled`), else numba if importable, else numpy."""
    name = name or kernel_choice("PERIFEM_PD_KERNEL")
    if name not in ("auto", "numpy", "numba"):
        raise ValueError(f"PD kernel {name!r} is not 'numpy' or 'numba'")
    fused = _numba_kernel() if name != "numpy" else None
    if fused is None:
        if name == "numba":
            raise ValueError("PD kernel 'numba' requested but numba is not importable")
        return "numpy", numpy_kernel
    return "numba", fused
