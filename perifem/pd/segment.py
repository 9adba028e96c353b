"""Bond segment filter from the grain meshes themselves (2D and 3D).

A bond is kept when sample points along its segment all lie in the grain's simplex mesh. Each
grain is a rigid copy of a reference mesh, so points are mapped back to the reference frame
(x_ref = R^T (x - t)) and located there with DOLFINx's bounding-box tree and exact
point-in-cell tests (points on the boundary count as inside). Samples are spaced at most ``h/4`` apart, so a segment that leaves the grain through
a gap wider than h/4 (a pacman mouth, the pocket between two hooks) is always caught.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from mpi4py import MPI

from perifem.mesh.assembly import RigidTransform
from perifem.mesh.fem import reference_to_dolfinx
from perifem.mesh.grain import ReferenceMesh
from perifem.pd.bonds import SegmentFilter


class _Locator:
    """Point-in-mesh queries for one reference mesh (DOLFINx bounding-box tree on COMM_SELF)."""

    def __init__(self, ref: ReferenceMesh) -> None:
        from dolfinx import geometry

        # DOLFINx's point-in-cell test uses an absolute tolerance (squared distance 1e-20):
        # locate in nominal units (unit outer radius), not in metres
        self.scale = 1.0 / ref.size
        nominal = dataclasses.replace(ref, points=ref.points * self.scale)
        self.mesh = reference_to_dolfinx(nominal, MPI.COMM_SELF)
        self.tree = geometry.BoundingBoxTree(self.mesh, self.mesh.topology.dim)
        self.dim = ref.dim

    def inside(self, x: np.ndarray) -> np.ndarray:
        from dolfinx import geometry

        pts = np.zeros((len(x), 3))
        pts[:, : self.dim] = x * self.scale
        candidates = geometry.compute_collisions(self.tree, pts)
        cells = geometry.compute_colliding_cells(self.mesh, candidates, pts)
        return np.diff(cells.offsets) > 0


def mesh_segment_filter(references: Sequence[ReferenceMesh], grain_type: Sequence[int],
                        transforms: Sequence[RigidTransform], chunk: int = 16384) -> SegmentFilter:
    """A segment filter for grains that are rigid copies of reference meshes.

    Parameters
    ----------
    references : sequence of ReferenceMesh
        One mesh per grain type.
    grain_type : sequence of int
        Reference-mesh index of each grain (indexed by global grain id).
    transforms : sequence of RigidTransform
        Placement of each grain.
    chunk : int
        Bonds processed at once (bounded memory).

    Returns
    -------
    callable
        ``keep = f(xi, xj, grain)`` as expected by :func:`perifem.pd.bonds.find_bonds`.
    """
    locators = [_Locator(r) for r in references]
    types = np.asarray(grain_type, dtype=np.int64)
    rot = np.stack([t.rotation for t in transforms])
    shift = np.stack([t.translation for t in transforms])
    spacing = np.array([r.h / 4 for r in references])

    def keep_chunk(xi: np.ndarray, xj: np.ndarray, grain: np.ndarray) -> np.ndarray:
        out = np.ones(len(xi), dtype=bool)
        length = np.linalg.norm(xj - xi, axis=1)
        # each bond's own samples k / n (k = 1..n-1, n = ceil(length / spacing)), padded with its
        # last one: the verdict on a bond never depends on the other bonds of its chunk (rank)
        n = np.maximum(np.ceil(length / spacing[types[grain]]), 1.0)
        k = np.arange(1, max(int(n.max()), 2))[None, :]
        s = (np.minimum(k, n[:, None] - 1.0) / n[:, None])[:, :, None]
        points = xi[:, None, :] + s * (xj - xi)[:, None, :]          # interior samples (s = 0: n = 1)
        local = np.einsum("nji,nsj->nsi", rot[grain], points - shift[grain][:, None, :])
        for t, loc in enumerate(locators):
            sel = np.flatnonzero(types[grain] == t)
            if sel.size:
                flat = local[sel].reshape(-1, local.shape[2])
                out[sel] = loc.inside(flat).reshape(len(sel), -1).all(axis=1)
        return out

    def keep(xi: np.ndarray, xj: np.ndarray, grain: np.ndarray) -> np.ndarray:
        out = np.ones(len(xi), dtype=bool)
        for a in range(0, len(xi), chunk):  # bounded memory: chunks of bonds, not a loop over bonds
            out[a:a + chunk] = keep_chunk(xi[a:a + chunk], xj[a:a + chunk], grain[a:a + chunk])
        return out

    return keep
