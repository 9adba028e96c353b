r"""Compiled kernels of the contact law: the pair law (:func:`perifem.contact.law.evaluate_pairs`),
the per-step wall pass (:meth:`perifem.contact.walls.WallSet.forces`) and grain-pair pass
(:meth:`perifem.contact.ContactModel.forces`, node damping).

One fused loop per pair with the floating-point operations of the numpy implementation in the
same order (no fastmath; sums over pairs of one node in the order of numpy's ``bincount``), so
both give the same forces and trajectories (tested bit for bit in 2D; the diagnostic spring
energy is summed in another order); the numpy code is the reference and the fallback. They
matter on small scenes and on rigid grains, whose step is the contact evaluation alone: the
numpy path makes ~100 array calls per step, whose fixed cost dominates below a few thousand
pairs (the rigid bench step: 0.24 -> 0.12 ms). The numba functions live in
:mod:`perifem.contact._compiled` (module level, so numba's disk cache serves later processes).

Used when numba is importable (Debian ``python3-numba``); ``[solver] kernel = "numpy"``, else
``PERIFEM_CONTACT_KERNEL=numpy``, forces the numpy path (:mod:`perifem.compiled`).
"""
from __future__ import annotations

import functools
import warnings
from typing import Callable

import numpy as np

from perifem.compiled import kernel_choice, kernel_loader

__all__ = ["pair_kernel", "wall_kernel", "grain_kernel", "run_pair_kernel", "max_distance", "search_kernel",
           "within_reach"]

PairKernel = Callable[..., None]
"""``kernel(e, r, v_rel, rel, rel_prev, xi_old, k, m_red, Rc, zeta, mu, kt_ratio,
force, xi, energy, sliding, fn)``: inputs as :func:`evaluate_pairs`, the last five arrays are
filled."""


@functools.lru_cache(maxsize=None)
def _compiled() -> tuple[PairKernel, Callable, Callable, Callable, Callable, Callable, Callable] | None:
    try:
        with warnings.catch_warnings():  # llvmlite's importlib.resources deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            from perifem.contact import _compiled as jitted
    except ImportError:
        return None
    return (jitted.pairs, jitted.walls, jitted.grains, jitted.max_distance, jitted.cell_pairs, jitted.within_reach,
            jitted.dense_cells)


@kernel_loader
def _selected() -> tuple | None:
    name = kernel_choice("PERIFEM_CONTACT_KERNEL")
    kernels = None if name == "numpy" else _compiled()
    if kernels is None and name == "numba":
        raise ValueError("contact kernel 'numba' asked for (PERIFEM_CONTACT_KERNEL or solver.kernel) but numba "
                         "is not importable")
    return kernels


def pair_kernel() -> PairKernel | None:
    """The compiled pair kernel, or None (numba missing, or ``PERIFEM_CONTACT_KERNEL=numpy``)."""
    kernels = _selected()
    return None if kernels is None else kernels[0]


def wall_kernel() -> Callable | None:
    """The compiled per-step pass of :meth:`perifem.contact.walls.WallSet.forces` over its
    candidates (signed distances, history merge, the pair kernel, sums per node and per wall), or
    None as :func:`pair_kernel`."""
    kernels = _selected()
    return None if kernels is None else kernels[1]


def grain_kernel() -> Callable | None:
    """The compiled per-step pass of :meth:`perifem.contact.ContactModel.forces` over its Verlet
    pairs with node damping (distances, active pairs, history lookup, the pair kernel, nodal sums
    and statistics), or None as :func:`pair_kernel`."""
    kernels = _selected()
    return None if kernels is None else kernels[2]


def search_kernel() -> tuple[Callable, Callable] | None:
    """The compiled cell list of :func:`perifem.contact.search.candidate_pairs`: the sweep
    (``cell_pairs(xs, gs, ustart, neighbour, r2, capacity) -> (a, b)``: one sweep when the pairs fit in
    ``capacity``, two otherwise) and the counting sort into a dense grid (``dense_cells(x, grain,
    lo, side, stride, cells, offsets) -> (order, xs, gs, ustart, neighbour)``), or None as
    :func:`pair_kernel`."""
    kernels = _selected()
    return None if kernels is None else (kernels[4], kernels[6])


def within_reach(X: np.ndarray, HX: np.ndarray, pa: np.ndarray, pb: np.ndarray, Rc: np.ndarray,
                 extra: float) -> np.ndarray:
    """Indices, in order, of the pairs ``(pa, pb)`` closer than their ``Rc`` plus ``extra`` (m; a
    relative 1e-9 more, against rounding), over the owned rows ``X`` then the halo rows ``HX``
    (compiled; only called where the compiled kernels are)."""
    return _selected()[5](X, HX, pa, pb, Rc, float(extra))


def max_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest row distance |a_i - b_i| (m) of two (n, dim) arrays, 0 for no rows (compiled when
    the kernels are; the same value as numpy's)."""
    kernels = _selected()
    if kernels is not None:
        return float(kernels[3](np.ascontiguousarray(a, float), np.ascontiguousarray(b, float)))
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).max())) if len(a) else 0.0


def run_pair_kernel(kernel: PairKernel, e: np.ndarray, r: np.ndarray, v_rel: np.ndarray, rel: np.ndarray,
                    rel_prev: np.ndarray, xi_old: np.ndarray, k: np.ndarray, m_red: np.ndarray,
                    law: dict) -> tuple[np.ndarray, ...]:
    """Call ``kernel`` on contiguous float arrays; returns (force, xi, energy, sliding, fn)."""
    m, dim = e.shape
    force, xi = np.empty((m, dim)), np.empty((m, dim))
    energy, fn, sliding = np.empty(m), np.empty(m), np.empty(m, dtype=np.bool_)
    c = np.ascontiguousarray
    kernel(c(e, float), c(r, float), c(v_rel, float), c(rel, float), c(rel_prev, float), c(xi_old, float),
           c(k, float), c(m_red, float), c(law["Rc"], float), c(law["zeta"], float), c(law["mu"], float),
           c(law["kt_ratio"], float), force, xi, energy, sliding, fn)
    return force, xi, energy, sliding, fn
