"""Sparse bond matrices (PETSc): scalar two-entry-per-row matrices and the block difference B.

The bond-difference matrix ``B = S (x) I_dim`` (S: nb x n, -1 at i, +1 at j) acts on
interlaced nodal vectors (block size dim). Two equivalent storages:

* ``"maij"`` (default): PETSc's MAIJ wrapper of the scalar MPIAIJ ``S`` (``MatCreateMAIJ``, called
  through ctypes since petsc4py 3.18 does not wrap it): S is stored once, so each bond streams
  2 values + 2 indices instead of 2 dim; about 1.4-1.9x faster MatMult / MatMultTranspose here.
* ``"aij"``: an explicit MPIAIJ of size (nb dim) x (n dim) with block size dim (2 entries per row).

Both give bit-identical products. ``PERIFEM_PD_MATRIX=aij`` forces the explicit matrix.
"""
from __future__ import annotations

import ctypes
import functools
import os

import numpy as np
from petsc4py import PETSc


def pair_matrix(comm: PETSc.Comm, i: np.ndarray, j: np.ndarray, a: np.ndarray, b: np.ndarray,
                n_cols: int) -> PETSc.Mat:
    """Scalar MPIAIJ with one row per local pair: ``a`` at global column i, ``b`` at column j
    (``i < j``); ``n_cols`` local columns (owned nodes)."""
    nb = len(i)
    cols = np.column_stack([i, j]).astype(PETSc.IntType).ravel()
    vals = np.column_stack([np.broadcast_to(a, nb), np.broadcast_to(b, nb)]).astype(float).ravel()
    indptr = np.arange(0, 2 * nb + 1, 2, dtype=PETSc.IntType)
    return PETSc.Mat().createAIJWithArrays(((nb, None), (n_cols, None)), (indptr, cols, vals), comm=comm)


@functools.lru_cache(maxsize=None)
def _maij_api():
    """(MatCreateMAIJ, PetscObjectDereference, PyPetscMat_New) as ctypes callables."""
    lib = ctypes.CDLL(PETSc.__file__)  # dlsym also searches its libpetsc dependency
    int_t = ctypes.c_int64 if np.dtype(PETSc.IntType).itemsize == 8 else ctypes.c_int32
    create = lib.MatCreateMAIJ
    create.argtypes = [ctypes.c_void_p, int_t, ctypes.POINTER(ctypes.c_void_p)]
    create.restype = ctypes.c_int
    deref = lib.PetscObjectDereference
    deref.argtypes = [ctypes.c_void_p]
    deref.restype = ctypes.c_int
    capsule = PETSc.__pyx_capi__["PyPetscMat_New"]
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    pointer = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))
    wrap = ctypes.PYFUNCTYPE(ctypes.py_object, ctypes.c_void_p)(pointer)
    return create, deref, wrap


def kron_identity(S: PETSc.Mat, dim: int) -> PETSc.Mat:
    """``S (x) I_dim`` as a PETSc MAIJ matrix sharing the storage of ``S`` (keep ``S`` alive)."""
    create, deref, wrap = _maij_api()
    out = ctypes.c_void_p()
    if create(S.handle, dim, ctypes.byref(out)) != 0:
        raise RuntimeError("MatCreateMAIJ failed")
    mat = wrap(out.value)  # takes a reference
    deref(out.value)
    return mat


def difference_matrix(comm: PETSc.Comm, i: np.ndarray, j: np.ndarray, n: int, dim: int,
                      storage: str | None = None) -> tuple[str, PETSc.Mat, PETSc.Mat | None]:
    """The block bond-difference matrix B (-1 at node i, +1 at node j, block size dim).

    Returns (storage, B, S) where S is the scalar matrix B wraps (None for ``"aij"``).
    """
    storage = storage or os.environ.get("PERIFEM_PD_MATRIX") or "maij"
    if storage not in ("maij", "aij"):
        raise ValueError(f"PD matrix storage {storage!r} is not 'maij' or 'aij'")
    if storage == "maij":
        S = pair_matrix(comm, i, j, -1.0, 1.0, n)
        try:
            return "maij", kron_identity(S, dim), S
        except (AttributeError, KeyError, OSError, RuntimeError):
            pass  # no C API access: fall back to the explicit matrix
    nb = len(i)
    cols = np.empty((nb, dim, 2), dtype=PETSc.IntType)
    cols[:, :, 0] = i[:, None] * dim + np.arange(dim)
    cols[:, :, 1] = j[:, None] * dim + np.arange(dim)
    vals = np.empty((nb, dim, 2))
    vals[..., 0], vals[..., 1] = -1.0, 1.0
    indptr = np.arange(0, 2 * nb * dim + 1, 2, dtype=PETSc.IntType)
    B = PETSc.Mat().createAIJWithArrays(((nb * dim, None), (n * dim, None)),
                                        (indptr, cols.ravel(), vals.ravel()), bsize=dim, comm=comm)
    return "aij", B, None
