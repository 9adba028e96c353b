"""Distributed node clouds: what the particle models (peridynamics, contact) see of a mesh.

A :class:`NodeCloud` holds the *owned* nodes of this rank in the global numbering of the P1
degrees of freedom: rank r owns the contiguous global indices ``[offset, offset + n)``, the layout
of a PETSc vector (and of a DOLFINx P1 index map), so that model vectors and DOLFINx Functions
share one ordering.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI


@dataclass
class NodeCloud:
    """The owned nodes of one rank.

    Attributes
    ----------
    comm : MPI.Comm
        Communicator over which the cloud is distributed.
    x : ndarray, shape (n, dim)
        Reference positions (m).
    volume : ndarray, shape (n,)
        Nodal volumes (m^dim; area in 2D, unit thickness): the lumped P1 mass.
    grain : ndarray, shape (n,), int
        Global grain index of each node.
    offset : int
        Global index of the first owned node.
    n_global : int
        Total number of nodes over all ranks.
    boundary : ndarray, shape (n,), bool
        Whether a node lies on its grain's boundary (contact candidates).
    owner : object, optional
        What owns ``comm`` (a DOLFINx mesh frees its communicator with itself): kept alive as
        long as the cloud, so that PETSc objects built on ``comm`` stay valid.
    """

    comm: MPI.Comm
    x: np.ndarray
    volume: np.ndarray
    grain: np.ndarray
    offset: int
    n_global: int
    boundary: np.ndarray = field(default=None)  # type: ignore[assignment]
    owner: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        self.volume = np.ascontiguousarray(self.volume, dtype=np.float64)
        self.grain = np.ascontiguousarray(self.grain, dtype=np.int64)
        if self.boundary is None:
            self.boundary = np.zeros(len(self.x), dtype=bool)
        n = len(self.x)
        if self.volume.shape != (n,) or self.grain.shape != (n,) or self.boundary.shape != (n,):
            raise ValueError("NodeCloud: x, volume, grain and boundary must have the same length")
        if np.any(self.volume <= 0):
            raise ValueError("NodeCloud: every nodal volume must be > 0")

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.x.shape[1]

    @property
    def n(self) -> int:
        """Number of owned nodes."""
        return len(self.x)

    @property
    def global_index(self) -> np.ndarray:
        """Global indices of the owned nodes."""
        return np.arange(self.offset, self.offset + self.n, dtype=np.int64)


def distribute_rows(comm: MPI.Comm, n_global: int) -> tuple[int, int]:
    """Contiguous block ``[start, stop)`` of ``n_global`` rows owned by this rank (PETSc's default split)."""
    size, rank = comm.size, comm.rank
    base, extra = divmod(n_global, size)
    start = rank * base + min(rank, extra)
    return start, start + base + (1 if rank < extra else 0)


def lattice(comm: MPI.Comm, lower: tuple[float, ...], upper: tuple[float, ...], h: float,
            grain: int = 0) -> NodeCloud:
    """A regular lattice of spacing ``h`` filling the box [lower, upper] (cell-centred nodes).

    Each node stands for the cell of volume ``h**dim`` around it, so the volumes sum to the box
    measure exactly. Nodes are split over ranks in contiguous blocks of the global (C-order)
    numbering, which is independent of the rank count.

    Parameters
    ----------
    comm : MPI.Comm
    lower, upper : tuple of float
        Box corners (m); the extents must be multiples of ``h`` (within 1e-9 relative).
    h : float
        Lattice spacing (m), > 0.
    grain : int
        Grain index given to every node.
    """
    lower_a, upper_a = np.asarray(lower, float), np.asarray(upper, float)
    if h <= 0:
        raise ValueError(f"lattice: h = {h} must be > 0")
    counts = np.rint((upper_a - lower_a) / h).astype(int)
    if np.any(counts < 1) or not np.allclose(counts * h, upper_a - lower_a, rtol=1e-9, atol=0):
        raise ValueError("lattice: box extents must be positive multiples of h")
    n_global = int(np.prod(counts))
    start, stop = distribute_rows(comm, n_global)
    idx = np.unravel_index(np.arange(start, stop), counts)
    x = lower_a + (np.column_stack(idx) + 0.5) * h
    dim = len(counts)
    on_edge = np.zeros(stop - start, dtype=bool)
    for d in range(dim):
        on_edge |= (idx[d] == 0) | (idx[d] == counts[d] - 1)
    return NodeCloud(comm, x, np.full(stop - start, h**dim), np.full(stop - start, grain),
                     start, n_global, on_edge)
