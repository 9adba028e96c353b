"""Exact geometry of placed tetrahedral grain meshes: clearance between two grains, point location.

A grain is a rigid copy of its reference tetrahedral mesh (:class:`Solid`); its solid is the
union of the tetrahedra and its boundary the triangles that belong to one tetrahedron only.
:func:`clearance` gives the distance between two placed grains, 0 when they intersect:

* two closed triangulated surfaces that do not cross are at the distance of the closest
  (vertex, triangle) or (edge, edge) pair, both ways, computed in closed form (vectorised);
* they cross when an edge of one passes through a triangle of the other (segment-triangle
  intersection, both ways);
* surfaces that neither cross nor touch still intersect as solids when one grain lies inside the
  other: one boundary vertex of each is located in the other's tetrahedra.

Candidate element pairs come from k-d trees of triangle centroids and edge midpoints, pruned with
each mesh's largest centroid-to-vertex reach, so the result is exact (to rounding) up to the
``cutoff`` the caller asks for (distances above it are returned as ``cutoff``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from perifem.mesh.rotations import quaternion_to_matrix


@dataclass(frozen=True)
class Solid:
    """A tetrahedral grain mesh in its reference frame, with its boundary surface.

    Attributes
    ----------
    points : ndarray, shape (m, 3)
        Mesh nodes (m), reference origin at the grain's centre.
    tets : ndarray of int, shape (c, 4)
        Tetrahedra.
    surface : ndarray, shape (v, 3)
        Boundary nodes (m).
    faces : ndarray of int, shape (f, 3)
        Boundary triangles, indices into ``surface``.
    edges : ndarray of int, shape (e, 2)
        Boundary edges, indices into ``surface``.
    """

    points: np.ndarray
    tets: np.ndarray
    surface: np.ndarray
    faces: np.ndarray
    edges: np.ndarray

    @classmethod
    def from_mesh(cls, points: np.ndarray, tets: np.ndarray) -> "Solid":
        """The solid of a tetrahedral mesh (points (m, 3) in m, tets (c, 4))."""
        points, tets = np.asarray(points, float), np.asarray(tets, np.int64)
        if points.ndim != 2 or points.shape[1] != 3 or tets.ndim != 2 or tets.shape[1] != 4:
            raise ValueError(f"a 3D solid needs points (m, 3) and tetrahedra (c, 4), got {points.shape}, {tets.shape}")
        all_faces = np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), axis=1)
        uniq, count = np.unique(all_faces, axis=0, return_counts=True)
        boundary = uniq[count == 1]
        nodes, local = np.unique(boundary, return_inverse=True)
        faces = local.reshape(-1, 3)
        edges = np.unique(np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1), axis=0)
        return cls(points, tets, points[nodes], faces, edges)

    @cached_property
    def radius(self) -> float:
        """Circumscribed radius about the reference origin (m)."""
        return float(np.sqrt((self.surface**2).sum(1).max()))

    @cached_property
    def volume(self) -> float:
        """Mesh volume (m^3)."""
        p = self.points[self.tets]
        return float(np.abs(np.linalg.det(p[:, 1:] - p[:, :1])).sum() / 6)

    @cached_property
    def face_reach(self) -> float:
        """Largest distance from a boundary triangle's centroid to its vertices (m)."""
        return _reach(self.surface[self.faces])

    @cached_property
    def edge_reach(self) -> float:
        """Largest half-length of a boundary edge (m)."""
        return _reach(self.surface[self.edges])

    @cached_property
    def _buckets(self) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
        """Uniform grid over the mesh: origin, cell size, cells per axis, CSR start and tetrahedra
        whose bounding boxes meet each cell."""
        p = self.points[self.tets]
        lo, hi = p.min(1), p.max(1)
        origin = self.points.min(0)
        cell = float(np.median((hi - lo).max(1)))
        n = np.maximum(np.ceil((self.points.max(0) - origin) / cell).astype(np.int64), 1)
        i0 = np.clip(np.floor((lo - origin) / cell).astype(np.int64), 0, n - 1)
        span = np.clip(np.floor((hi - origin) / cell).astype(np.int64), 0, n - 1) - i0 + 1
        counts = span.prod(1)
        tet = np.repeat(np.arange(len(p)), counts)
        k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        sx, sy = span[tet, 0], span[tet, 1]
        ijk = i0[tet] + np.stack([k % sx, (k // sx) % sy, k // (sx * sy)], -1)
        key = (ijk[:, 0] * n[1] + ijk[:, 1]) * n[2] + ijk[:, 2]
        order = np.argsort(key, kind="stable")
        start = np.searchsorted(key[order], np.arange(int(n.prod()) + 1))
        return origin, cell, n, start, tet[order]

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Which points (n, 3), in the reference frame (m), lie in the solid (closed tetrahedra)."""
        x = np.asarray(x, float).reshape(-1, 3)
        origin, cell, n, start, tets = self._buckets
        ijk = np.floor((x - origin) / cell).astype(np.int64)
        # points on the grid's upper faces belong to its last cells
        ijk = np.where((x - origin <= n * cell * (1 + 1e-12)) & (ijk == n), n - 1, ijk)
        idx = np.flatnonzero(((ijk >= 0) & (ijk < n)).all(1))
        inside = np.zeros(len(x), dtype=bool)
        key = (ijk[idx, 0] * n[1] + ijk[idx, 1]) * n[2] + ijk[idx, 2]
        counts = start[key + 1] - start[key]
        point = np.repeat(idx, counts)
        pos = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + np.repeat(start[key], counts)
        tet = tets[pos]
        lam = np.einsum("nij,nj->ni", self._inverse[tet], x[point] - self.points[self.tets[tet, 0]])
        hit = (lam >= -1e-12).all(1) & (lam.sum(1) <= 1 + 1e-12)
        inside[point[hit]] = True
        return inside

    @cached_property
    def _inverse(self) -> np.ndarray:
        """Inverses of the tetrahedra's edge matrices (c, 3, 3): barycentric coordinates."""
        p = self.points[self.tets]
        return np.linalg.inv(np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1)))


def _reach(simplices: np.ndarray) -> float:
    centre = simplices.mean(1, keepdims=True)
    return float(np.sqrt(((simplices - centre) ** 2).sum(-1).max()))


class Placed:
    """A :class:`Solid` at a rigid pose x -> R x + t, with its boundary in world coordinates."""

    def __init__(self, solid: Solid, rotation: np.ndarray, translation: np.ndarray) -> None:
        self.solid = solid
        self.rotation = np.asarray(rotation, float)
        self.translation = np.asarray(translation, float)
        self.surface = solid.surface @ self.rotation.T + self.translation

    @property
    def centre(self) -> np.ndarray:
        """Position of the reference origin (m)."""
        return self.translation

    @property
    def radius(self) -> float:
        """Circumscribed radius about :attr:`centre` (m)."""
        return self.solid.radius

    @cached_property
    def face_tree(self) -> cKDTree:
        """k-d tree of the boundary triangles' centroids."""
        return cKDTree(self.surface[self.solid.faces].mean(1))

    @cached_property
    def edge_tree(self) -> cKDTree:
        """k-d tree of the boundary edges' midpoints."""
        return cKDTree(self.surface[self.solid.edges].mean(1))

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Which world points (n, 3) lie in the placed solid."""
        return self.solid.contains((np.asarray(x, float) - self.translation) @ self.rotation)

    def surface_distance(self, x: np.ndarray, cutoff: float) -> np.ndarray:
        """Distance (m) of world points (n, 3) to the placed boundary, capped at ``cutoff``."""
        x = np.asarray(x, float).reshape(-1, 3)
        d = np.full(len(x), float(cutoff))
        i, j = _pairs(self.face_tree, x, cutoff + self.solid.face_reach)
        if len(i):
            np.minimum.at(d, i, point_triangle_distance(x[i], self.surface[self.solid.faces[j]]))
        return d

    def lowest(self, axis: int) -> float:
        """Smallest world coordinate along ``axis`` of the solid (m)."""
        return float(self.surface[:, axis].min())

    def highest(self, axis: int) -> float:
        """Largest world coordinate along ``axis`` of the solid (m)."""
        return float(self.surface[:, axis].max())


def _pairs(tree: cKDTree, x: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with |x_i - tree_j| <= r, as two index arrays."""
    found = cKDTree(x).sparse_distance_matrix(tree, r, output_type="ndarray")
    return found["i"].astype(np.int64), found["j"].astype(np.int64)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (n,) from points p to segments [a, b], all (n, 3)."""
    d = b - a
    s = np.clip(np.einsum("ni,ni->n", p - a, d) / np.maximum(np.einsum("ni,ni->n", d, d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(a + s[:, None] * d - p, axis=1)


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance (n,) from points p (n, 3) to triangles tri (n, 3, 3).

    Inside the triangle's prism the distance is that to its plane; outside, the closest point is
    on the triangle's boundary.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ni,ni->n", n, n)
    w = p - a
    height = np.einsum("ni,ni->n", w, n) / np.sqrt(nn)
    # barycentric coordinates of the projection (signed sub-areas)
    u = np.einsum("ni,ni->n", np.cross(c - b, p - b), n) / nn
    v = np.einsum("ni,ni->n", np.cross(a - c, p - c), n) / nn
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)
    edge = np.minimum(np.minimum(point_segment_distance(p, a, b), point_segment_distance(p, b, c)),
                      point_segment_distance(p, c, a))
    return np.where(inside, np.abs(height), edge)


def segment_segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance (n,) between segments [p1, q1] and [p2, q2], all (n, 3) (non-degenerate)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.einsum("ni,ni->n", d1, d1), np.einsum("ni,ni->n", d2, d2)
    b, c, f = np.einsum("ni,ni->n", d1, d2), np.einsum("ni,ni->n", d1, r), np.einsum("ni,ni->n", d2, r)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-14 * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        low, high = t < 0, t > 1
        s = np.where(low, np.clip(-c / a, 0.0, 1.0), np.where(high, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p1 + s[:, None] * d1 - p2 - t[:, None] * d2, axis=1)


def segments_cross_triangles(p: np.ndarray, q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Whether segments [p, q] (n, 3) meet triangles tri (n, 3, 3) (Moller-Trumbore, closed)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d, e1, e2 = q - p, b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ni,ni->n", e1, h)
    ok = np.abs(det) > 1e-14 * np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = inv * np.einsum("ni,ni->n", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("ni,ni->n", d, qv)
    t = inv * np.einsum("ni,ni->n", e2, qv)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _one_way(a: Placed, b: Placed, cutoff: float) -> tuple[float, bool]:
    """Closest (vertex of a, triangle of b) distance (capped at cutoff), and whether an edge of a
    crosses a triangle of b."""
    sa, sb = a.solid, b.solid
    near = np.linalg.norm(a.surface - b.centre, axis=1) <= b.radius + cutoff
    best = cutoff
    if near.any():
        idx = np.flatnonzero(near)
        i, j = _pairs(b.face_tree, a.surface[idx], cutoff + sb.face_reach)
        if len(i):
            best = min(best, float(point_triangle_distance(a.surface[idx[i]], b.surface[sb.faces[j]]).min()))
    mid = a.surface[sa.edges].mean(1)
    near = np.linalg.norm(mid - b.centre, axis=1) <= b.radius + sa.edge_reach
    crossed = False
    if near.any():
        idx = np.flatnonzero(near)
        i, j = _pairs(b.face_tree, mid[idx], sa.edge_reach + sb.face_reach)
        if len(i):
            e = sa.edges[idx[i]]
            crossed = bool(segments_cross_triangles(a.surface[e[:, 0]], a.surface[e[:, 1]],
                                                    b.surface[sb.faces[j]]).any())
    return best, crossed


def clearance(a: Placed, b: Placed, cutoff: float) -> float:
    """Distance between two placed solids (m), capped at ``cutoff``; 0 when they intersect.

    Parameters
    ----------
    a, b : Placed
        The two grains.
    cutoff : float
        Distances above it are not resolved (``cutoff`` is returned), > 0 (m).
    """
    if not cutoff > 0:
        raise ValueError(f"cutoff = {cutoff!r} must be > 0 (m)")
    centres = float(np.linalg.norm(a.centre - b.centre))
    if centres >= a.radius + b.radius + cutoff:
        return cutoff
    d_ab, cross_ab = _one_way(a, b, cutoff)
    d_ba, cross_ba = _one_way(b, a, cutoff)
    if cross_ab or cross_ba:
        return 0.0
    best = min(d_ab, d_ba)
    ea, eb = a.solid.edges, b.solid.edges
    mid_a = a.surface[ea].mean(1)
    near = np.linalg.norm(mid_a - b.centre, axis=1) <= b.radius + a.solid.edge_reach + cutoff
    if near.any():
        idx = np.flatnonzero(near)
        i, j = _pairs(b.edge_tree, mid_a[idx], cutoff + a.solid.edge_reach + b.solid.edge_reach)
        if len(i):
            ia, ib = ea[idx[i]], eb[j]
            best = min(best, float(segment_segment_distance(a.surface[ia[:, 0]], a.surface[ia[:, 1]],
                                                            b.surface[ib[:, 0]], b.surface[ib[:, 1]]).min()))
    if best <= 0.0 or b.contains(a.surface[:1])[0] or a.contains(b.surface[:1])[0]:
        return 0.0
    return best


def uniform_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` rotation matrices (n, 3, 3) uniformly distributed on SO(3) (Shoemake's quaternions)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    q = np.stack([b * np.cos(2 * math.pi * u3), a * np.sin(2 * math.pi * u2), a * np.cos(2 * math.pi * u2),
                  b * np.sin(2 * math.pi * u3)], -1)  # (w, x, y, z), unit
    return quaternion_to_matrix(q)

