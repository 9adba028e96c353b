r"""Certified cover of the layer along a grain's flat faces by copies resting face to face on them.

The voxel subsets of :mod:`.certified3d` stop short of every wall the copies slide along: a free
copy sits at a lattice translation, up to a fine voxel from the wall, and only the voxels wholly
inside it count. Along the flat faces that bound the free part of the hull (the sphere pacman's
mouth planes) this layer is most of the bracket's width. Here the copies are placed against those
faces exactly, and the fine voxels of the layer are decided by geometry instead of rasters.

Pieces and faces
----------------
The grain lies in the union of convex pieces (:mod:`.pieces`); a half ball ``i`` has a flat face on
the plane through its centre ``c_i`` with outward normal ``m_i``. For a copy's piece ``i`` and the
grain's piece ``j``, the rotations with ``R m_i = -m_j`` (spun about ``m_j`` by ``spins`` angles)
turn the copy's face against the grain's; the copy is translated so that its piece's centre
``C = z + R c_i`` lies on the plane of face ``j`` lifted by ``gap`` (``(C - c_j)·m_j = gap``), on
a square lattice of side ``spacing`` in that plane, and kept where :meth:`.pieces.ConvexPieces.free`
certifies it free (every pair of grown pieces separated; the lifted faces by the face normal).

Which fine voxels it covers
---------------------------
The mesh copy contains the half ball ``B(C, r_in) ∩ {(x - C)·m_j >= 0}``, where ``r_in`` is the
smallest distance from the piece's centre to the plane of a curved (non-flat) mesh triangle: the
mesh's curved triangles have their vertices on the piece's sphere, so every point of them is at
``r_in`` or beyond, and a segment from a point of the shrunk half ball to a point inside both half
balls stays in the shrunk half ball, which no flat face but its own crosses. That needs half
balls about one centre whose flat faces pass through it (:func:`applies`: the sphere pacman's);
other pieces get no flush cover. A fine voxel (a box of side ``h``) whose corners all lie in
``B(C, r_in)`` for a free ``C`` is covered on the free side of the lifted plane. Its part on the
grain's side of face ``j`` must lie in the grain: so the box lies either wholly on the free side
(beyond ``gap``), or wholly in ``B(c_j, r_in)``, where the grain's side of the plane is the
grain's piece ``j`` itself. The covered weight of a box is its free weight (the hull's and grain's
fine volume fractions, as everywhere in :mod:`.certified3d`) less the slice of height ``gap``
between the plane and the lifted copy (at most ``sqrt(2) h^2 gap``, the largest plane section of
a cube), so the cover is a subset of the accessible set of the meshed polyhedron.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from perifem.accessibility.pieces import ConvexPieces
from perifem.accessibility.rotations import face_to_face
from perifem.accessibility.voxel import SurfaceMesh, VoxelGrid

SQRT2, SQRT3 = math.sqrt(2.0), math.sqrt(3.0)


def applies(pieces: ConvexPieces | None) -> bool:
    """Whether the flush cover's argument holds for ``pieces``: two or more half balls about one
    centre (their flat faces through it)."""
    if pieces is None or len(pieces) < 2 or not np.all(np.any(pieces.normals, axis=1)):
        return False
    return bool(np.all(pieces.centres == pieces.centres[0]))


def inner_radii(pieces: ConvexPieces, surf: SurfaceMesh, tol: float = 1e-9) -> np.ndarray:
    """Per piece, the smallest distance (nominal units) from its centre to the plane of a curved
    mesh triangle (one off every piece's flat-face plane); ``(k,)``.

    Raises ValueError when a curved triangle has a vertex off the piece's sphere by more than
    ``tol * rho`` (the inner ball would not be certain).
    """
    tri = surf.points[surf.triangles]
    scale = tol * max(surf.rho, 1.0)
    flat = np.zeros(len(tri), dtype=bool)
    for c, m in zip(pieces.centres, pieces.normals):
        if np.any(m):
            flat |= np.all(np.abs((tri - c) @ m) <= scale, axis=1)
    curved = tri[~flat]
    nrm = np.cross(curved[:, 1] - curved[:, 0], curved[:, 2] - curved[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    out = np.empty(len(pieces))
    for i, (c, r) in enumerate(zip(pieces.centres, pieces.radii)):
        on = np.all(np.abs(np.linalg.norm(curved - c, axis=2) - r) <= scale, axis=1)
        if not on.all():
            raise ValueError(f"flush cover: {int((~on).sum())} curved mesh triangles have vertices off the sphere "
                             f"of piece {i} (radius {r:g}); the inner ball is not certain")
        out[i] = float(np.abs(np.einsum("ij,ij->i", curved[:, 0] - c, nrm)).min())
    return out


def _plane_basis(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.eye(3)[int(np.argmin(np.abs(m)))]
    e1 = np.cross(m, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(m, e1)


def flush_cover(pieces: ConvexPieces, surf: SurfaceMesh, grid: VoxelGrid, target: np.ndarray,
                free_w: np.ndarray, spins: int = 24, spacing: float | None = None, gap: float | None = None,
                comm=None, stats: dict | None = None, witnesses: dict | None = None) -> np.ndarray:
    """Covered free weight of the ``target`` voxels of ``grid`` by copies resting face to face on the
    grain's flat faces (module docstring).

    Parameters
    ----------
    pieces : ConvexPieces
        Grown pieces containing the grain (the free test) with their analytic centres and radii.
    surf : SurfaceMesh
        The grain's mesh (inner radii, :func:`inner_radii`).
    grid : VoxelGrid
        The (fine) voxel grid.
    target : bool ndarray (n, n, n)
        Voxels to decide.
    free_w : ndarray (n, n, n)
        Free volume fraction of each voxel (hull minus grain, in voxel volumes).
    spins : int
        Spins per pair of faces.
    spacing : float, optional
        Lattice side of the copy positions in the face plane (default: the voxel side).
    gap : float, optional
        Lift of the copies off the face (default ``1e-6 rho``; above the pieces' margin and the
        free test's round-off guard).
    comm : mpi4py communicator, optional
        The (face pair, spin) rotations are split over its ranks; the covers are OR-reduced.
    stats : dict, optional
        Accumulates ``flush_tested`` and ``flush_free`` (copies tested and certified free on this rank).
    witnesses : dict, optional
        Filled with ``flat voxel index -> (R, z)``: a free copy ``z + R D`` that covers the voxel
        (the first found on this rank).

    Returns
    -------
    ndarray (n, n, n)
        Covered free weight per voxel (0 outside the cover), in voxel volumes.
    """
    if not applies(pieces):
        raise ValueError("flush cover: the pieces must be half balls about one centre (flush.applies)")
    h = grid.h
    spacing = h if spacing is None else float(spacing)
    gap = 1e-6 * surf.rho if gap is None else float(gap)
    if not (spacing > 0 and gap > pieces.margin and spins >= 1):
        raise ValueError(f"flush cover: spacing = {spacing!r} must be > 0, gap = {gap!r} above the piece margin "
                         f"{pieces.margin:g} and spins = {spins!r} >= 1")
    r_in = inner_radii(pieces, surf)
    idx = np.flatnonzero(target.ravel() & (free_w.ravel() > 0))
    centres = grid.coords[np.column_stack(np.unravel_index(idx, target.shape))]
    half_diag = SQRT3 * h / 2
    flat = [i for i in range(len(pieces)) if np.any(pieces.normals[i])]
    pairs = [(i, j, R) for i in flat for j in flat for R in face_to_face(pieces.normals[i], pieces.normals[j], spins)]
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    covered = np.zeros(len(idx), dtype=bool)
    straddle = np.zeros(len(idx), dtype=bool)
    tested = free_count = 0
    boxes = cKDTree(centres) if len(idx) else None
    for i, j, R in pairs[rank::size]:
        m, cj = pieces.normals[j], pieces.centres[j]
        reach = r_in[i] - half_diag
        s = (centres - cj) @ m  # height of the box centres over face j
        beyond = s - (h / 2) * np.abs(m).sum() >= gap  # the whole box on the free side of the lifted face
        inside_j = np.linalg.norm(centres - cj, axis=1) + half_diag <= r_in[j]  # its grain side lies in piece j
        ok = (beyond | inside_j) & (s < reach)
        if not ok.any() or reach <= 0:
            continue
        e1, e2 = _plane_basis(m)
        uv = np.column_stack([(centres[ok] - cj) @ e1, (centres[ok] - cj) @ e2])
        lo, hi = np.floor((uv.min(axis=0) - reach) / spacing), np.ceil((uv.max(axis=0) + reach) / spacing)
        a, b = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
        C = cj + gap * m + spacing * (a.ravel()[:, None] * e1 + b.ravel()[:, None] * e2)
        near = boxes.query(C, distance_upper_bound=reach)[0] <= reach  # positions that can hold a target box
        C = C[near]
        if not len(C):
            continue
        free = pieces.free(R, C - R @ pieces.centres[i])
        tested += len(C)
        free_count += int(free.sum())
        if not free.any():
            continue
        dist, which = cKDTree(C[free]).query(centres[ok], distance_upper_bound=reach)
        hit = dist <= reach
        rows = np.flatnonzero(ok)[hit]
        if witnesses is not None:
            z = C[free][which[hit]] - R @ pieces.centres[i]
            for row, zz in zip(rows[~covered[rows]], z[~covered[rows]]):
                witnesses[int(idx[row])] = (R, zz)
        covered[rows] = True
        straddle[rows] |= ~beyond[rows]
    if size > 1:
        from mpi4py import MPI

        both = np.stack([covered, straddle]).view(np.uint8)
        comm.Allreduce(MPI.IN_PLACE, both, op=MPI.MAX)
        covered, straddle = both.view(bool)
    if stats is not None:
        stats["flush_tested"] = stats.get("flush_tested", 0) + tested
        stats["flush_free"] = stats.get("flush_free", 0) + free_count
    w = free_w.ravel()[idx]
    weight = np.where(covered, np.maximum(w - np.where(straddle, SQRT2 * gap / h, 0.0), 0.0), 0.0)
    out = np.zeros(target.size)
    out[idx] = weight
    return out.reshape(target.shape)
