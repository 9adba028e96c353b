"""A grid of cubic cells over a set of points, with one int64 key per cell.

Used by the contact search (:mod:`perifem.contact.search`: cells of side the search radius, a node
against its own and half of the neighbouring cells) and by the MPI halo
(:mod:`perifem.contact.halo`: cells twice the search radius, the cells each rank occupies). Cell
coordinates are shifted by one, so that the neighbours of a cell never wrap across the grid's
edge, and flattened in C order.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

__all__ = ["CellGrid"]

#: Most cells a grid may have (its keys stay below 2^62).
MAX_CELLS = 2.0**62


class CellGrid:
    """Cells of side ``side`` (m) over the box ``[lo, lo + extent]`` (m).

    Attributes
    ----------
    lo : ndarray (dim,)
    side : float
    shape : ndarray (dim,), int64
        Cells per axis, one spare layer on each side.
    stride : ndarray (dim,), int64
        Key step of one cell along each axis.
    """

    def __init__(self, lo: np.ndarray, extent: np.ndarray, side: float) -> None:
        self.lo, self.side = np.asarray(lo, float), float(side)
        cells = np.floor(np.asarray(extent, float) / self.side) + 3
        self.fits = bool(np.all(np.isfinite(cells)) and float(np.prod(cells)) <= MAX_CELLS)
        self.shape = cells.astype(np.int64) if self.fits else np.ones(len(self.lo), np.int64)
        self.stride = np.concatenate([np.cumprod(self.shape[::-1])[::-1][1:], [1]]).astype(np.int64)

    @classmethod
    def over(cls, x: np.ndarray, side: float, comm: MPI.Comm | None = None, coarsen: bool = False) -> "CellGrid":
        """The grid over the points ``x`` (n, dim) of this rank, or of every rank of ``comm``
        (collective). ``coarsen``: widen the cells until the grid fits (else :attr:`fits` says
        whether it does)."""
        dim = x.shape[1]
        # per column: numpy's axis-0 reduce of an (n, 2) array is ~20x slower
        lo = np.array([x[:, d].min() if len(x) else np.inf for d in range(dim)])
        hi = np.array([x[:, d].max() if len(x) else -np.inf for d in range(dim)])
        if comm is not None and comm.size > 1:
            comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
            comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        if not np.all(np.isfinite(lo)):  # no points anywhere
            lo, hi = np.zeros(dim), np.zeros(dim)
        extent = hi - lo
        if coarsen:
            side = max(side, float(extent.max()) / 2.0 ** (60 // dim - 2), np.finfo(float).tiny)
        return cls(lo, extent, side)

    def keys(self, x: np.ndarray) -> np.ndarray:
        """The key of the cell of each point (int64)."""
        return (np.floor((x - self.lo) / self.side).astype(np.int64) + 1) @ self.stride

    def offsets(self, half: bool = False) -> np.ndarray:
        """Key offsets of the 3^dim block around a cell (``half``: only those >= 0, so that each pair
        of neighbouring cells is seen once and a cell meets itself through offset 0)."""
        dim = len(self.lo)
        steps = np.stack(np.meshgrid(*[[-1, 0, 1]] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
        off = steps @ self.stride
        return off[off >= 0] if half else off
