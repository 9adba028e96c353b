"""Many grains in one distributed DOLFINx mesh.

Every grain is a rigid copy (rotation, translation) of the reference mesh of its type. The copies
are stacked on rank 0 into one (disconnected) simplex mesh with a per-cell grain tag and handed
to :func:`dolfinx.mesh.create_mesh` with a *grain-aware* partitioner: whole grains go to one rank,
neighbouring grains to the same rank (recursive coordinate bisection of the grain centres,
balanced by cell count). Grains share no facet, so no ghost layer is needed
(``GhostMode.none``); peridynamic horizons that cross ranks (a single grain split by the default
partitioner) are served by PETSc's scatters inside MatMult.

The DOLFINx side (P1 space, nodal volumes = lumped P1 mass, XDMF) is in :mod:`.fem`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from mpi4py import MPI

from perifem.mesh.grain import ReferenceMesh


@dataclass(frozen=True)
class RigidTransform:
    """x -> rotation @ x + translation.

    Attributes
    ----------
    rotation : ndarray, shape (dim, dim)
        Proper orthogonal matrix.
    translation : ndarray, shape (dim,)
        Translation (m).
    """

    rotation: np.ndarray
    translation: np.ndarray

    @staticmethod
    def planar(angle: float, shift: Sequence[float]) -> "RigidTransform":
        """2D rotation by ``angle`` (rad, counter-clockwise) followed by translation ``shift`` (m)."""
        c, s = np.cos(angle), np.sin(angle)
        return RigidTransform(np.array([[c, -s], [s, c]]), np.asarray(shift, dtype=float))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform an (n, dim) array of points."""
        return points @ self.rotation.T + self.translation


@dataclass
class GrainAssembly:
    """Stacked copies of reference meshes (held on the rank that built it).

    Attributes
    ----------
    points : ndarray, shape (m, dim)
    cells : ndarray, shape (c, dim + 1), int64
    cell_grain : ndarray, shape (c,), int32
        Global grain index of each cell.
    grain_type : ndarray, shape (n_grains,), int32
        Index into the list of reference meshes for each grain.
    """

    points: np.ndarray
    cells: np.ndarray
    cell_grain: np.ndarray
    grain_type: np.ndarray

    @property
    def n_grains(self) -> int:
        """Number of grains."""
        return len(self.grain_type)

    def cell_ranks(self, n_parts: int, axes: Sequence[int] | None = None) -> np.ndarray:
        """Destination rank of each cell: whole grains, split in space by :func:`grain_parts`.

        Each grain is placed at the mean of its cell centres and weighted by its cell count.
        """
        counts = np.bincount(self.cell_grain, minlength=self.n_grains)
        centre_of_cell = self.points[self.cells].mean(axis=1)
        centres = np.column_stack([np.bincount(self.cell_grain, centre_of_cell[:, k], self.n_grains)
                                   for k in range(self.points.shape[1])]) / np.maximum(counts, 1)[:, None]
        return grain_parts(centres, counts, n_parts, axes)[self.cell_grain]


def stack_grains(references: Sequence[ReferenceMesh], grain_type: Sequence[int],
                 transforms: Sequence[RigidTransform]) -> GrainAssembly:
    """Stack rigid copies of reference meshes into one disconnected mesh.

    Parameters
    ----------
    references : sequence of ReferenceMesh
        One reference mesh per grain type (all of the same dimension).
    grain_type : sequence of int
        For each grain, the index of its reference mesh.
    transforms : sequence of RigidTransform
        For each grain, its placement.
    """
    if len(grain_type) != len(transforms):
        raise ValueError("stack_grains: one transform per grain is needed")
    if not references:
        raise ValueError("stack_grains: no reference mesh")
    dims = {r.dim for r in references}
    if len(dims) != 1:
        raise ValueError("stack_grains: reference meshes of mixed dimension")
    types = np.asarray(grain_type, dtype=np.int32)
    if types.size and (types.min() < 0 or types.max() >= len(references)):
        raise ValueError("stack_grains: grain_type index out of range")
    pts, cells, tags = [], [], []
    offset = 0
    for g, (t, tr) in enumerate(zip(types, transforms)):
        ref = references[t]
        pts.append(tr.apply(ref.points))
        cells.append(ref.cells + offset)
        tags.append(np.full(len(ref.cells), g, dtype=np.int32))
        offset += len(ref.points)
    return GrainAssembly(np.vstack(pts), np.vstack(cells).astype(np.int64),
                         np.concatenate(tags), types)


def grain_parts(centres: np.ndarray, weights: np.ndarray, n_parts: int,
                axes: Sequence[int] | None = None) -> np.ndarray:
    """Rank of each grain by recursive coordinate bisection of the grain centres.

    The grains are split in two along the axis (among ``axes``) of their largest centre extent,
    at the weighted position that gives each half its share of the parts; each half is split
    again until every part has one rank. Neighbouring grains thus share a rank, so the contact
    halo between ranks is the band of grains along the cuts rather than the whole box.

    Parameters
    ----------
    centres : ndarray, shape (n_grains, dim)
        A point of each grain (m), e.g. its node mean.
    weights : ndarray, shape (n_grains,)
        Work of each grain (e.g. its cell count); parts get nearly equal sums.
    n_parts : int
        Number of ranks.
    axes : sequence of int, optional
        Axes a cut may be normal to (default all). Scenes under gravity cut only across it,
        so that grains falling or settling stay on their rank.

    Returns
    -------
    ndarray, shape (n_grains,), int32
        Rank of each grain, in ``0 .. n_parts - 1``.
    """
    centres = np.asarray(centres, dtype=float)
    weights = np.asarray(weights, dtype=float)
    axes = list(range(centres.shape[1])) if axes is None else list(axes)
    part = np.zeros(len(centres), dtype=np.int32)

    def split(idx: np.ndarray, first: int, count: int) -> None:
        if count == 1 or len(idx) == 0:
            part[idx] = first
            return
        span = np.ptp(centres[np.ix_(idx, axes)], axis=0)
        axis = axes[int(np.argmax(span))]
        order = idx[np.argsort(centres[idx, axis], kind="stable")]
        left = count // 2
        w = np.cumsum(weights[order])
        # grains whose weight midpoint falls in the first share go left
        cut = int(np.searchsorted(w - 0.5 * weights[order], w[-1] * left / count))
        split(order[:cut], first, left)
        split(order[cut:], first + left, count - left)

    split(np.arange(len(centres)), 0, int(n_parts))
    return part


def grain_partitioner(cell_part: np.ndarray):
    """A DOLFINx cell partitioner sending each cell to the given rank (whole grains per rank).

    ``cell_part`` holds the destination of the cells *this* rank passes to ``create_mesh``
    (all of them on the building rank, none elsewhere); see :func:`grain_parts`.
    """
    from dolfinx import cpp, graph

    def partition(comm, n_parts, local_graph, ghosting):  # signature fixed by DOLFINx 0.5
        return graph.create_adjacencylist(np.asarray(cell_part, dtype=np.int32).reshape(-1, 1))

    return cpp.mesh.create_cell_partitioner(partition)


def distribute(assembly: GrainAssembly | None, comm: MPI.Comm, root: int = 0,
               cut_axes: Sequence[int] | None = None):
    """Create the distributed DOLFINx mesh of an assembly built on ``root``.

    Whole grains go to one rank, neighbouring grains to the same rank
    (:meth:`GrainAssembly.cell_ranks`); ``cut_axes`` are the axes the cuts between ranks may be
    normal to (default all).

    Returns
    -------
    mesh : dolfinx.mesh.Mesh
    cell_grain : dolfinx.mesh.MeshTags
        Grain index of each local cell (tag ``grain``).
    """
    import ufl
    from dolfinx import cpp, mesh as dmesh

    dim = comm.bcast(assembly.points.shape[1] if comm.rank == root else None, root=root)
    if comm.rank == root:
        cells, x, tags = assembly.cells, assembly.points, assembly.cell_grain
        dest = assembly.cell_ranks(comm.size, cut_axes)
    else:
        cells = np.empty((0, dim + 1), dtype=np.int64)
        x = np.empty((0, dim))
        tags = dest = np.empty(0, dtype=np.int32)
    cell = "triangle" if dim == 2 else "tetrahedron"
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", cell, 1))
    msh = dmesh.create_mesh(comm, cells, x, domain, ghost_mode=dmesh.GhostMode.none,
                            partitioner=grain_partitioner(dest))
    # original cell index -> grain, carried through the redistribution
    local, values = cpp.io.distribute_entity_data(msh._mesh, dim, cells, tags)
    msh.topology.create_connectivity(dim, 0)
    adj = cpp.graph.AdjacencyList_int32(local)
    grain_tags = dmesh.meshtags_from_entities(msh, dim, adj, values.astype(np.int32))
    grain_tags.name = "grain"
    return msh, grain_tags
