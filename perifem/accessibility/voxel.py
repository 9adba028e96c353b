r"""Voxelization of a closed triangulated solid, with conservative inner and outer voxel sets.

Geometry
--------
The solid is the polyhedron bounded by a closed, consistently oriented triangle mesh
(:class:`SurfaceMesh`: from a Gmsh surface mesh of an OCC solid, :func:`mesh_solid`, or from the
boundary faces of a tetrahedral :class:`perifem.mesh.grain.ReferenceMesh`). A curved OCC face is
replaced by its chords: the sagitta ``~ L^2 kappa / 8`` (``L`` the mesh size) is the only
geometric error, ``< 1e-3`` of the unit grain at the default mesh size; everything below is
exact or certified for the polyhedron.

Lattice
-------
:class:`VoxelGrid`: voxels of side ``h`` with centres ``h k``, ``k`` in ``[-M, M]^3`` (the origin
is a voxel centre), arrays indexed ``[i, j, l]`` = ``(x, y, z)``. A rotated copy ``R D`` is
voxelized by evaluating the predicates of ``D`` at ``R^T c`` for every centre ``c`` (exactly the
rotated geometry, never a resampled raster).

Boundary rule (per voxel centre ``c``, box ``B(c, a)`` of half-side ``a``)
-------------------------------------------------------------------------
With ``d(c)`` the Chebyshev (L-infinity) distance from ``c`` to the surface ``dD``:

* ``centre``: ``c`` inside ``D`` (midpoint sampling; not conservative);
* ``inner(t)``: ``c`` inside and ``d(c) >= t``; with ``t = a`` the box lies inside ``D``, and
  with ``t = a + e`` the box lies inside the erosion ``D ⊖ ball(e)`` (a Euclidean ball of
  radius ``e`` about a point of the box lies in ``B(c, a + e)``);
* ``outer(t)``: ``c`` inside or ``d(c) <= t``: with ``t = a`` a superset of "the box meets
  ``D``", with ``t = a + e`` of "the box meets ``D ⊕ ball(e)``".

Both are the exact box predicates (the box about an outside centre meets ``D`` iff it meets
``dD``) up to the distance bound: ``d`` is bounded below by sampling the surface with points
(every surface point within ``s`` of a sample, ``s = surface_tol * h`` Euclidean, hence also in
L-infinity): ``d(c) >= d_inf(c, samples) - s`` (scipy ``cKDTree``, ``p = inf``). So ``inner``
is a subset and ``outer`` a superset of the exact sets, with a slack of at most ``s``.

Inside tests use a *fine grid* of spacing ``h_f = h / fine`` aligned with the voxels (``fine^3``
points per voxel, shifted by a generic sub-cell offset so that no column meets a mesh edge):
parity of z-ray crossings per fine column, vectorized over (triangle, column) pairs. A query
point takes the value of its nearest fine point, exact whenever ``dist > h_f sqrt(3)/2``, which
holds wherever the predicates above depend on it. A Euclidean distance transform of the fine
points nearest to the surface samples gives a cheap lower bound on the distance (Euclidean,
hence ``>=`` the L-infinity one) that limits the KD-tree queries to a band. Bounds of the
sampled distance at the fine points, computed once, settle a query point from its nearest fine
point (the L-infinity distance is 1-Lipschitz, the point is within ``h_f / 2`` per axis); the
KD-tree is asked only where they leave a threshold comparison open, so the voxel sets are those
of a direct query.

Volumes (documented boundary rule)
----------------------------------
:meth:`Solid.weights` gives each voxel's volume fraction by the midpoint rule on its ``fine^3``
fine points. The error per voxel is bounded by the fraction of fine cells the surface crosses;
summed over a smooth surface the errors cancel and the voxel volume converges at second order
in ``h_f`` (lattice-point counting; measured in ``tests/test_accessibility_3d.py``). Exact
polyhedral volumes (divergence theorem) are given by :attr:`SurfaceMesh.volume`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree

from perifem.accessibility.raster import CentredLattice

SQRT3 = math.sqrt(3.0)
_SHIFT = np.array([0.0113, -0.0237, 0.0171])  # generic fine-grid offset (fraction of h_f)
_CHUNK = 1 << 21


@dataclass
class SurfaceMesh:
    """Closed triangle mesh bounding a solid (outward orientation).

    Attributes
    ----------
    points : ndarray (m, 3)
        Vertices (float64, nominal units).
    triangles : ndarray (t, 3)
        Vertex indices, counter-clockwise seen from outside.
    """

    points: np.ndarray
    triangles: np.ndarray

    @property
    def volume(self) -> float:
        """Exact volume of the polyhedron (divergence theorem)."""
        p = self.points[self.triangles]
        return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)

    @property
    def area(self) -> float:
        """Surface area."""
        p = self.points[self.triangles]
        return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())

    @property
    def rho(self) -> float:
        """Largest distance of a vertex from the origin (the rotation centre)."""
        return float(np.sqrt((self.points**2).sum(axis=1)).max())

    def rotated(self, R: np.ndarray) -> "SurfaceMesh":
        """This mesh rotated by ``R`` about the origin."""
        return SurfaceMesh(self.points @ np.asarray(R).T, self.triangles)

    def planar_faces(self, min_fraction: float = 0.02, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Planar faces: triangles grouped by outward normal and plane offset (rounded to ``tol``),
        kept when their area is at least ``min_fraction`` of the surface area.

        Returns
        -------
        normals : ndarray (k, 3)
            Unit outward normals, largest face first.
        areas : ndarray (k,)
        on_hull : bool ndarray (k,)
            Whether the face's plane supports the solid (every vertex on its inner side, within
            ``tol * rho``): such a face lies on the convex hull's boundary.
        """
        p = self.points[self.triangles]
        cr = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        a2 = np.linalg.norm(cr, axis=1)
        ok = a2 > 0
        nrm = cr[ok] / a2[ok, None]
        off = np.einsum("ij,ij->i", nrm, p[ok, 0]) / max(1.0, self.rho)
        key = np.rint(np.column_stack([nrm, off]) / tol).astype(np.int64)
        _, inv, _ = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inv = inv.ravel()
        area = np.bincount(inv, weights=0.5 * a2[ok])
        normal = np.stack([np.bincount(inv, weights=0.5 * a2[ok] * nrm[:, d]) for d in range(3)], axis=1)
        keep = np.nonzero(area >= min_fraction * area.sum())[0]
        keep = keep[np.argsort(-area[keep], kind="stable")]
        normal = normal[keep] / np.linalg.norm(normal[keep], axis=1, keepdims=True)
        offset = np.bincount(inv, weights=0.5 * a2[ok] * off)[keep] / area[keep] * max(1.0, self.rho)
        on_hull = (self.points @ normal.T).max(axis=0) <= offset + tol * max(1.0, self.rho)
        return normal, area[keep], on_hull

    def check_closed(self) -> None:
        """Raise ValueError unless every directed edge has exactly one reversed partner."""
        t = self.triangles
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        fwd = np.unique(e[:, 0] * len(self.points) + e[:, 1], return_counts=True)
        if fwd[1].max() > 1 or fwd[0].size != e.shape[0]:
            raise ValueError("surface mesh is not consistently oriented (a directed edge repeats)")
        rev = np.sort(e[:, 1] * len(self.points) + e[:, 0])
        if not np.array_equal(np.sort(fwd[0]), rev):
            raise ValueError("surface mesh is not closed (an edge has no reversed partner)")


def _ray_crossings(origin: np.ndarray, tri_xyz: np.ndarray) -> int:
    """Number of triangles crossed by the ray ``origin + t (0, 0, 1)``, ``t > 0``."""
    a, b, c = tri_xyz[:, 0], tri_xyz[:, 1], tri_xyz[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = det != 0
    det = np.where(ok, det, 1.0)
    u = ((origin[0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (origin[1] - a[:, 1])) / det
    v = ((b[:, 0] - a[:, 0]) * (origin[1] - a[:, 1]) - (origin[0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
    return int(np.count_nonzero(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (z > origin[2])))


def orient_components(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Orient a closed triangle mesh outward (from the solid): triangles, some flipped.

    Within each connected component the orientation is propagated across edges (breadth-first;
    neighbours must traverse their shared edge in opposite directions). A component enclosed by
    an odd number of the others bounds a cavity and gets negative signed volume, the others
    positive; enclosure is the parity of crossings of a z-ray from a point of the component.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    t = np.asarray(triangles, dtype=np.int64).copy()
    nt = len(t)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    owner = np.tile(np.arange(nt), 3)
    key = np.sort(e, axis=1)
    key = key[:, 0] * len(points) + key[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    if ks.size % 2 or np.any(ks[0::2] != ks[1::2]) or np.any(ks[2::2] == ks[1:-1:2]):
        raise ValueError("surface mesh is not closed and manifold (an edge is not shared by exactly two triangles)")
    i1, i2 = order[0::2], order[1::2]
    same = (e[i1, 0] == e[i2, 0])  # same direction: inconsistent neighbours
    t1, t2 = owner[i1], owner[i2]
    graph = coo_matrix((np.ones(t1.size), (t1, t2)), shape=(nt, nt)).tocsr()
    flipgraph = coo_matrix((1.0 + same, (t1, t2)), shape=(nt, nt)).tocsr()
    flipgraph = flipgraph.maximum(flipgraph.T)
    ncomp, lab = connected_components(graph, directed=False)
    flip = np.zeros(nt, dtype=bool)
    for k in range(ncomp):
        root = int(np.nonzero(lab == k)[0][0])
        seq, pred = breadth_first_order(graph, root, directed=False)
        for node in seq[1:]:
            flip[node] = flip[pred[node]] ^ (flipgraph[node, pred[node]] == 2.0)
    t[flip] = t[flip][:, ::-1]
    p = points[t]
    vol = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0
    for k in range(ncomp):
        mine = lab == k
        i0 = np.nonzero(mine)[0][0]
        probe = p[i0].mean(axis=0) + np.array([1.23e-7, 2.71e-7, 0.0])
        depth = _ray_crossings(probe, p[~mine]) if ncomp > 1 else 0
        if np.sign(vol[mine].sum()) != (-1.0 if depth % 2 else 1.0):
            t[mine] = t[mine][:, ::-1]
    return t


def surface_from_tets(points: np.ndarray, cells: np.ndarray) -> SurfaceMesh:
    """Outward boundary triangles of a tetrahedral mesh (faces used by exactly one tetrahedron)."""
    points = np.asarray(points, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    faces = np.concatenate([cells[:, [1, 2, 3]], cells[:, [0, 3, 2]], cells[:, [0, 1, 3]], cells[:, [0, 2, 1]]])
    opposite = np.concatenate([cells[:, 0], cells[:, 1], cells[:, 2], cells[:, 3]])
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    b = cnt[inv.ravel()] == 1
    f, o = faces[b], opposite[b]
    p = points[f]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", n, points[o] - p[:, 0]) > 0
    f[flip] = f[flip][:, [0, 2, 1]]
    used, tri = np.unique(f, return_inverse=True)
    return SurfaceMesh(points[used], tri.reshape(-1, 3))


def mesh_solid(build: Callable[[], Any], mesh_size: float) -> SurfaceMesh:
    """Surface-mesh the one solid that ``build()`` adds to a fresh Gmsh OCC model.

    Triangles of faces that Gmsh reports with negative orientation on the volume's boundary are
    flipped, then every closed component is oriented outward (:func:`orient_components`; a
    cavity's boundary faces into the cavity); the result is checked to be closed.
    """
    import gmsh

    from perifem.mesh.grain import gmsh_session

    with gmsh_session():
        gmsh.model.add("voxel_solid")
        try:
            vols = build()
            gmsh.model.occ.synchronize()
            gmsh.option.setNumber("Mesh.MeshSizeMin", mesh_size)
            gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
            gmsh.model.mesh.generate(2)
            tags, coords, _ = gmsh.model.mesh.getNodes()
            index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
            index[tags] = np.arange(len(tags))
            tris = []
            for dim, tag in gmsh.model.getBoundary(vols, oriented=True):
                etypes, _, enodes = gmsh.model.mesh.getElements(2, abs(tag))
                for et, en in zip(etypes, enodes):
                    if et == 2:
                        t = index[np.asarray(en, dtype=np.int64).reshape(-1, 3)]
                        tris.append(t[:, ::-1] if tag < 0 else t)
        finally:
            gmsh.model.remove()
    tri = np.vstack(tris)
    used, tri = np.unique(tri, return_inverse=True)
    pts = coords.reshape(-1, 3)[used].astype(np.float64)
    surf = SurfaceMesh(pts, orient_components(pts, tri.reshape(-1, 3)))
    surf.check_closed()
    return surf


DEFAULT_MESH_SIZE = 0.04
"""Default Gmsh surface mesh size for unit-size grains (sagitta ``<= 2e-4`` on the unit sphere)."""


def family_surface(family: str, params: Mapping[str, Any] | None = None,
                   mesh_size: float = DEFAULT_MESH_SIZE) -> SurfaceMesh:
    """Surface mesh of a registered 3D family (nominal size) at Gmsh mesh size ``mesh_size``."""
    from perifem.shapes import get_family

    fam = get_family(family)
    if fam.dim != 3:
        raise ValueError(f"{family!r} is a {fam.dim}D family; 3D accessibility needs a 3D family")
    checked = fam.resolve(params)
    return mesh_solid(lambda: fam.build(**checked), mesh_size)


def as_surface(obj: Any, params: Mapping[str, Any] | None = None,
               mesh_size: float = DEFAULT_MESH_SIZE) -> SurfaceMesh:
    """A :class:`SurfaceMesh` from a SurfaceMesh, a 3D ReferenceMesh, a ``(points, cells)`` pair
    (tetrahedra or triangles) or a family name."""
    if isinstance(obj, SurfaceMesh):
        return obj
    if isinstance(obj, str):
        return family_surface(obj, params, mesh_size)
    if hasattr(obj, "points") and hasattr(obj, "cells"):
        points, cells = obj.points, obj.cells
    else:
        points, cells = obj
    cells = np.asarray(cells)
    if np.asarray(points).shape[1] != 3:
        raise ValueError("3D accessibility needs 3D points")
    if cells.shape[1] == 4:
        return surface_from_tets(points, cells)
    pts = np.asarray(points, dtype=np.float64)
    surf = SurfaceMesh(pts, orient_components(pts, cells))
    surf.check_closed()
    return surf


@dataclass(frozen=True)
class VoxelGrid(CentredLattice):
    """Cubic lattice of ``(2M+1)^3`` voxels of side ``h`` centred at the origin."""

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel."""
        return self.h**3


def _column_parity(tri_xyz: np.ndarray, origin: np.ndarray, hf: float, shape: tuple[int, int, int]) -> np.ndarray:
    """Inside indicator of fine points ``origin + hf * (I, J, K)`` by parity of z-ray crossings.

    Each triangle is paired with the columns inside its xy bounding box (vectorized), the
    closed 2D barycentric test keeps the columns it covers, and the crossing height toggles the
    parity of every fine point above it (a cumulative sum along z).
    """
    nx, ny, nz = shape
    lo = np.ceil((tri_xyz[:, :, :2].min(axis=1) - origin[:2]) / hf).astype(np.int64)
    hi = np.floor((tri_xyz[:, :, :2].max(axis=1) - origin[:2]) / hf).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [nx - 1, ny - 1])
    cx, cy = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0), np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    cnt = cx * cy
    toggles = np.zeros(nx * ny * (nz + 1), dtype=np.int64)
    sel = np.nonzero(cnt)[0]
    start = 0
    while start < sel.size:  # chunks of pairs bound the memory
        csum = np.cumsum(cnt[sel[start:]])
        stop = start + max(1, int(np.searchsorted(csum, _CHUNK)))
        ts = sel[start:stop]
        c = cnt[ts]
        t = np.repeat(ts, c)
        local = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        i = lo[t, 0] + local % cx[t]
        j = lo[t, 1] + local // cx[t]
        px, py = origin[0] + hf * i, origin[1] + hf * j
        a, b, d = tri_xyz[t, 0], tri_xyz[t, 1], tri_xyz[t, 2]
        det = (b[:, 0] - a[:, 0]) * (d[:, 1] - a[:, 1]) - (d[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        ok = det != 0
        det = np.where(ok, det, 1.0)
        u = ((px - a[:, 0]) * (d[:, 1] - a[:, 1]) - (d[:, 0] - a[:, 0]) * (py - a[:, 1])) / det
        v = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
        ok &= (u >= 0) & (v >= 0) & (u + v <= 1)
        z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (d[:, 2] - a[:, 2])
        k = np.clip(np.ceil((z - origin[2]) / hf), 0, nz).astype(np.int64)
        np.add.at(toggles, ((i * ny + j) * (nz + 1) + k)[ok], 1)
        start = stop
    par = toggles.reshape(nx, ny, nz + 1)[:, :, :nz] & 1
    return (np.cumsum(par, axis=2, dtype=np.int64) & 1).astype(bool)


def surface_samples(surf: SurfaceMesh, spacing: float) -> tuple[np.ndarray, float]:
    """Points on the surface with every surface point within ``s <= spacing`` of one.

    Each triangle gets the barycentric lattice of ``m`` subdivisions; the sub-triangles are
    similar to it, and every point of a triangle lies within its covering radius (circumradius
    if acute, half the longest edge otherwise) of a vertex, so ``m = ceil(radius / spacing)``.
    Shared edge points are merged.

    Returns
    -------
    points : ndarray (k, 3)
    s : float
        The achieved bound.
    """
    p = surf.points[surf.triangles]
    E = np.sort(np.linalg.norm(p - p[:, [1, 2, 0]], axis=2), axis=1)
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    acute = E[:, 2] ** 2 < E[:, 0] ** 2 + E[:, 1] ** 2
    circ = E[:, 0] * E[:, 1] * E[:, 2] / np.maximum(2 * area2, 1e-300)
    cover = np.where(acute, circ, E[:, 2] / 2)
    m = np.maximum(1, np.ceil(cover / spacing)).astype(np.int64)
    out, s = [], 0.0
    for mm in np.unique(m):
        ii, jj = np.meshgrid(np.arange(mm + 1), np.arange(mm + 1), indexing="ij")
        keep = ii + jj <= mm
        u, v = ii[keep] / mm, jj[keep] / mm
        T = p[m == mm]
        out.append((T[:, None, 0] + u[None, :, None] * (T[:, None, 1] - T[:, None, 0])
                    + v[None, :, None] * (T[:, None, 2] - T[:, None, 0])).reshape(-1, 3))
        s = max(s, float(cover[m == mm].max() / mm))
    pts = np.concatenate(out)
    key = np.rint(pts / (1e-9 * max(1.0, surf.rho))).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return pts[np.sort(first)], s


class Solid:
    """Predicates of a polyhedral solid on a voxel lattice (module docstring).

    Parameters
    ----------
    surf : SurfaceMesh
        The solid's closed outward surface.
    h : float
        Voxel side.
    reach : float
        Largest distance threshold that will be asked for (the fine grid extends this far).
    fine : int
        Fine points per voxel and axis (inside tests, volume fractions).
    surface_tol : float
        Surface sampling bound over ``h``.
    """

    def __init__(self, surf: SurfaceMesh, h: float, reach: float, fine: int = 2, surface_tol: float = 0.25):
        if not h > 0:
            raise ValueError(f"voxel size = {h!r} must be > 0")
        self.surf, self.h, self.fine, self.reach = surf, float(h), int(fine), float(reach)
        self.hf = self.h / self.fine
        pad = self.reach + 2 * self.h
        k0 = np.floor((surf.points.min(axis=0) - pad) / self.h).astype(np.int64)
        k1 = np.ceil((surf.points.max(axis=0) + pad) / self.h).astype(np.int64)
        self.k0 = k0
        self.shape = tuple(int(v) for v in (k1 - k0 + 1) * self.fine)
        self.origin = self.h * (k0 - 0.5) + self.hf * (0.5 + _SHIFT)
        self.inside_f = _column_parity(surf.points[surf.triangles], self.origin, self.hf, self.shape)
        samples, self.s = surface_samples(surf, surface_tol * self.h)
        self.tree = cKDTree(samples, balanced_tree=False, compact_nodes=False, leafsize=4)
        idx = np.rint((samples - self.origin) / self.hf).astype(np.int64)
        marked = np.ones(self.shape, dtype=bool)
        marked[idx[:, 0], idx[:, 1], idx[:, 2]] = False
        self.edt = ndimage.distance_transform_edt(marked, sampling=self.hf).astype(np.float32)
        self.lookup_radius = self.hf * SQRT3 / 2
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        del marked

    def _field(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``[lo, up]`` of the L-infinity distance to the surface at the fine points (once).

        ``lo`` from the distance transform (``(edt - h_f sqrt(3)/2) / sqrt(3) - s``), replaced in the
        band ``lo <= reach + h_f`` by the sampled distance ``d_s - s`` (KD-tree); ``up = d_s``
        there (the samples lie on the surface), infinite elsewhere.
        """
        if self._bounds is None:
            lo = ((self.edt.astype(np.float64) - self.lookup_radius) / SQRT3 - self.s).ravel()
            up = np.full(lo.size, np.inf)
            band = np.nonzero(lo <= self.reach + self.hf)[0]
            bound = self.reach + self.s + 3 * self.hf
            for b0 in range(0, band.size, _CHUNK):
                b = band[b0:b0 + _CHUNK]
                ijk = np.column_stack(np.unravel_index(b, self.shape))
                d, _ = self.tree.query(self.origin + self.hf * ijk, p=np.inf, distance_upper_bound=bound)
                lo[b] = np.maximum(lo[b], np.minimum(d, bound) - self.s)
                up[b] = d
            self._bounds = (lo.reshape(self.shape), up.reshape(self.shape))
        return self._bounds

    def classify(self, q: np.ndarray, thresholds: list | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Inside flag and L-infinity distance lower bound (``> reach``: farther) at points ``q``.

        The bounds at the nearest fine point, widened by ``h_f / 2`` (the L-infinity distance is
        1-Lipschitz), settle most points; the KD-tree refines the rest: with ``thresholds`` (numbers
        or per-point arrays) the points whose comparison with some threshold the bounds leave open,
        otherwise every point with a lower bound ``<= reach``. The inside flag is exact wherever
        the returned bound exceeds :attr:`lookup_radius`.
        """
        lo_f, up_f = self._field()
        idx = np.rint((q - self.origin) / self.hf).astype(np.int64)
        valid = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)
        inside = np.zeros(len(q), dtype=bool)
        dlb, dub = np.full(len(q), np.inf), np.full(len(q), np.inf)
        iv = idx[valid]
        inside[valid] = self.inside_f[iv[:, 0], iv[:, 1], iv[:, 2]]
        dlb[valid] = lo_f[iv[:, 0], iv[:, 1], iv[:, 2]] - self.hf / 2
        dub[valid] = up_f[iv[:, 0], iv[:, 1], iv[:, 2]] + self.hf / 2 - self.s
        if thresholds is None:
            open_ = dlb <= self.reach
        else:
            open_ = np.zeros(len(q), dtype=bool)
            for t in thresholds:
                open_ |= (dlb <= t) & (t <= dub)
        band = np.nonzero(open_)[0]
        if band.size:
            d, _ = self.tree.query(q[band], p=np.inf, distance_upper_bound=self.reach + self.s + 3 * self.hf)
            dlb[band] = np.maximum(dlb[band], d - self.s)
        return inside, dlb

    def rasters(self, grid: VoxelGrid, R: np.ndarray | None, specs: Mapping[str, tuple[str, float]]
                ) -> dict[str, np.ndarray]:
        """Voxel sets of ``R D`` on ``grid``.

        Parameters
        ----------
        grid : VoxelGrid
        R : ndarray (3, 3) or None
            Rotation (None: identity).
        specs : mapping name -> (kind, t)
            ``kind`` in {"centre", "inner", "outer"}; ``t`` the distance threshold (module
            docstring; ignored for "centre"), a number or a nondecreasing function of the voxel
            centre's distance from the origin (vectorized), for slacks that grow with the radius
            (rotation cells). Thresholds must be in ``[h_f sqrt(3)/2, reach]``.

        Returns
        -------
        dict name -> bool ndarray (n, n, n)
        """
        n, c = grid.n, grid.coords
        lim = self.surf.rho + self.reach + grid.h
        for kind, t in specs.values():
            t0, t1 = (float(t(0.0)), float(t(lim))) if callable(t) else (t, t)
            if kind != "centre" and not (self.lookup_radius <= t0 and t1 <= self.reach + 1e-12):
                raise ValueError(f"threshold [{t0:g}, {t1:g}] outside [{self.lookup_radius:g}, {self.reach:g}]")
        out = {name: np.zeros(n**3, dtype=bool) for name in specs}
        Rt = np.eye(3) if R is None else np.asarray(R, dtype=np.float64).T  # q = R^T c
        sq = c**2
        for l0 in range(0, n, max(1, _CHUNK // (n * n))):  # slabs of z layers bound the memory
            l1 = min(n, l0 + max(1, _CHUNK // (n * n)))
            r2 = sq[:, None, None] + sq[None, :, None] + sq[None, None, l0:l1]
            flat = np.nonzero((r2 <= lim**2).ravel())[0]
            i, rest = np.divmod(flat, n * (l1 - l0))
            j, l = np.divmod(rest, l1 - l0)
            pts = np.column_stack([c[i], c[j], c[l0 + l]])
            ts = {name: t(np.sqrt(r2.ravel()[flat])) if callable(t) else t for name, (_, t) in specs.items()}
            inside, dlb = self.classify(pts @ Rt.T, [ts[k] for k, (kind, _) in specs.items() if kind != "centre"])
            lin = (i * n + j) * n + l0 + l
            for name, (kind, _) in specs.items():
                t = ts[name]
                if kind == "centre":
                    m = inside
                elif kind == "inner":
                    m = inside & (dlb >= t)
                elif kind == "outer":
                    m = inside | (dlb <= t)
                else:
                    raise ValueError(f"unknown raster kind {kind!r}")
                out[name][lin] = m
        return {name: v.reshape(n, n, n) for name, v in out.items()}

    def weights(self, grid: VoxelGrid, inside_f: np.ndarray | None = None) -> np.ndarray:
        """Midpoint volume fraction of each voxel of ``grid`` (float64 ``(n, n, n)``).

        ``inside_f`` replaces the solid's own fine inside grid (same fine lattice), e.g. for the
        convex hull (:meth:`hull_fine`).
        """
        f = self.fine
        a = self.inside_f if inside_f is None else inside_f
        nk = np.array(self.shape) // f
        w = a.reshape(nk[0], f, nk[1], f, nk[2], f).mean(axis=(1, 3, 5))
        out = np.zeros((grid.n,) * 3)
        lo = self.k0 + grid.M
        src = [slice(max(0, -lo[d]), min(nk[d], grid.n - lo[d])) for d in range(3)]
        dst = [slice(lo[d] + s.start, lo[d] + s.stop) for d, s in enumerate(src)]
        out[tuple(dst)] = w[tuple(src)]
        return out

    def hull_fine(self) -> tuple[np.ndarray, float]:
        """Inside grid of the convex hull on the fine lattice, and the hull's exact volume."""
        hull = ConvexHull(self.surf.points)
        return _column_parity(hull.points[hull.simplices], self.origin, self.hf, self.shape), float(hull.volume)

    def certain_mismatch(self, g: np.ndarray, points: np.ndarray) -> bool:
        """Whether ``g D != D`` is certain at some of ``points`` (both far enough from the surface)."""
        a, da = self.classify(points)
        b, db = self.classify(points @ np.asarray(g))  # g^T applied to rows
        sure = (da > self.lookup_radius) & (db > self.lookup_radius)
        return bool(np.any(sure & (a != b)))
