r"""Exact free test of a copy of a 3D grain given as a union of convex pieces.

A grain ``D`` contained in ``P = P_1 ∪ ... ∪ P_k`` (convex pieces) and a copy ``z + R D``: if every
pair ``(P_i, z + R P_j)`` has a separating plane, the copy meets ``D`` in zero volume (it is
*free*). For any direction ``u``, with ``h`` the support functions,

``g_ij(u) = h_{P_i}(u) + h_{P_j}(-R^T u) - z·u <= 0``

says that the plane ``u·x = h_{P_i}(u)`` has ``P_i`` on one side and ``z + R P_j`` on the other, so
*any* ``u`` with ``g < 0`` is a certificate and only that final inequality is trusted (with a
round-off guard ``tol * scale``). The directions tried are the pieces' face normals and the
iterates of Gilbert's closest-point algorithm on the Minkowski difference ``P_i - (z + R P_j)``
(support points only); a copy whose pieces are disjoint is certified once an iterate comes within
the angle the gap allows of the separating direction, so the test is exact at contact up to a gap
that shrinks with the iteration count (an edge against a sphere of the sphere pacman: gap 3e-4 of
the radius in 32 iterations, 1e-4 in about 100; far below the voxel sizes that use it). A copy
that is not certified is treated as not free (conservative).

Pieces
------
Half balls ``B(c, r) ∩ {m·(x - c) <= 0}`` (``m = 0``: the whole ball) grown by a margin ``eps``
(Minkowski sum with ``ball(eps)``): ``h(u) = c·u + r |u - (m·u) m|`` if ``m·u > 0`` else
``c·u + r |u|``, plus ``eps |u|``. :meth:`ConvexPieces.check` verifies that they contain a
meshed polyhedron: every triangle has its three vertices within ``eps`` of one half ball (so the
triangle lies in that grown piece, which is convex), and all pieces contain the first piece's
centre, so their union is star-shaped about it and a point outside the union reaches infinity
along a ray without crossing the mesh: the polyhedron lies in the union. The sphere pacman (unit
ball minus a wedge of dihedral angle ``mouth <= pi`` about ``z``) is the union of the two half
balls bounded by the wedge's planes (:func:`family_pieces`); its mesh has its vertices on the
analytic surface, so ``eps`` is of the order of round-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from perifem.accessibility.voxel import SurfaceMesh

GILBERT_ITERATIONS = 48


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", a, a))


@dataclass(frozen=True)
class ConvexPieces:
    """Half balls grown by ``margin`` whose union contains a grain (module docstring).

    Attributes
    ----------
    centres : ndarray (k, 3)
    radii : ndarray (k,)
    normals : ndarray (k, 3)
        Unit outward normals of the flat faces (rows of zeros: whole balls).
    margin : float
        Growth ``eps`` of every piece (nominal units).
    """

    centres: np.ndarray
    radii: np.ndarray
    normals: np.ndarray
    margin: float = 0.0

    def __post_init__(self):
        c, r, m = (np.asarray(a, dtype=np.float64) for a in (self.centres, self.radii, self.normals))
        if c.ndim != 2 or c.shape[1] != 3 or m.shape != c.shape or r.shape != (len(c),):
            raise ValueError("pieces need centres (k, 3), radii (k,) and normals (k, 3)")
        if not (np.all(r > 0) and self.margin >= 0):
            raise ValueError(f"piece radii = {r} must be > 0 and margin = {self.margin!r} >= 0")
        nm = np.linalg.norm(m, axis=1)
        if not np.all((nm == 0) | (np.abs(nm - 1) < 1e-12)):
            raise ValueError("piece normals must be unit vectors or zero")
        for k, v in (("centres", c), ("radii", r), ("normals", m)):
            object.__setattr__(self, k, v)

    def __len__(self) -> int:
        return len(self.radii)

    @property
    def scale(self) -> float:
        """Largest distance of a piece point from the origin (round-off scale)."""
        return float((np.linalg.norm(self.centres, axis=1) + self.radii).max() + self.margin)

    def with_margin(self, margin: float) -> "ConvexPieces":
        return ConvexPieces(self.centres, self.radii, self.normals, float(margin))

    def support(self, i: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Support function ``h_i(u)`` (k,) and a support point (k, 3) of piece ``i`` at rows ``u``."""
        c, r, m = self.centres[i], self.radii[i], self.normals[i]
        nu = _norm(u)
        um = u @ m
        perp = u - um[:, None] * m
        npp = _norm(perp)
        rim = um > 0
        h = u @ c + r * np.where(rim, npp, nu) + self.margin * nu
        safe = np.where(rim, npp, nu)
        d = np.where(rim[:, None], perp, u) / np.where(safe > 0, safe, 1.0)[:, None]
        e = u / np.where(nu > 0, nu, 1.0)[:, None]
        return h, c + r * d + self.margin * e

    def distance(self, i: int, x: np.ndarray) -> np.ndarray:
        """Euclidean distance of points ``x`` (k, 3) from the (ungrown) half ball ``i``."""
        c, r, m = self.centres[i], self.radii[i], self.normals[i]
        y = x - c
        t = y @ m
        p = y - np.maximum(t, 0.0)[:, None] * m  # projection onto the closed half space
        q = _norm(p)
        ball = np.maximum(q - r, 0.0)
        out_half = np.where(q <= r, np.maximum(t, 0.0), _norm(y - p * (r / np.where(q > 0, q, 1.0))[:, None]))
        return np.where(t <= 0, ball, out_half)

    def margin_needed(self, surf: SurfaceMesh) -> float:
        """Smallest margin with every triangle of ``surf`` inside one grown piece."""
        tri = surf.points[surf.triangles]  # (t, 3, 3)
        per = np.stack([self.distance(i, tri.reshape(-1, 3)).reshape(-1, 3).max(axis=1) for i in range(len(self))])
        return float(per.min(axis=0).max())

    def check(self, surf: SurfaceMesh) -> None:
        """Raise ValueError unless the grown pieces contain the polyhedron ``surf`` (module docstring)."""
        need = self.margin_needed(surf)
        if need > self.margin:
            raise ValueError(f"piece margin = {self.margin:g} must be >= {need:g} (a mesh triangle lies outside "
                             "every grown piece)")
        c0 = self.centres[:1]
        if max(float(self.distance(i, c0)[0]) for i in range(len(self))) > 0:
            raise ValueError("pieces must share a point (the first piece's centre lies in every piece)")

    def free(self, R: np.ndarray, z: np.ndarray, iterations: int = GILBERT_ITERATIONS,
             tol: float = 1e-10) -> np.ndarray:
        """Certified free flags of the copies ``z + R P`` (rows of ``z``, (k, 3)) against ``P``.

        True only where every pair of pieces has a direction with ``g < -tol * scale``.
        """
        R = np.asarray(R, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64).reshape(-1, 3)
        ok = np.ones(len(z), dtype=bool)
        guard = tol * self.scale
        for i in range(len(self)):
            for j in range(len(self)):
                rows = np.nonzero(ok)[0]
                ok[rows] = self._separated(i, j, R, z[rows], iterations, guard)
        return ok

    def _separated(self, i: int, j: int, R: np.ndarray, z: np.ndarray, iterations: int, guard: float) -> np.ndarray:
        """Whether pieces ``i`` and ``z + R (piece j)`` are certified apart (rows of ``z``)."""

        def gap(d: np.ndarray, zz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            ha, sa = self.support(i, d)
            hb, sb = self.support(j, -d @ R)  # -R^T d as rows
            nd = np.where(_norm(d) > 0, _norm(d), np.inf)
            return (ha + hb - np.einsum("ij,ij->i", zz, d)) / nd, sa - (zz + sb @ R.T)

        k = len(z)
        done = np.zeros(k, dtype=bool)
        for d0 in (self.normals[i], -(R @ self.normals[j])):
            if np.any(d0):
                done |= gap(np.broadcast_to(d0, (k, 3)).copy(), z)[0] < -guard
        act = np.nonzero(~done)[0]
        v = self.centres[i] - (z[act] + self.centres[j] @ R.T)
        for _ in range(iterations):
            if act.size == 0:
                break
            g, w = gap(-v, z[act])
            hit = g < -guard
            done[act[hit]] = True
            keep = ~hit
            act, v, w = act[keep], v[keep], w[keep]
            vw = v - w
            den = np.einsum("ij,ij->i", vw, vw)
            lam = np.clip(np.einsum("ij,ij->i", v, vw) / np.where(den > 0, den, 1.0), 0.0, 1.0)
            v = v - lam[:, None] * vw
            moving = np.einsum("ij,ij->i", v, v) > guard**2  # v = 0: the origin is in the difference
            act, v = act[moving], v[moving]
        return done


def family_pieces(family: str, params: Mapping[str, Any] | None = None) -> ConvexPieces | None:
    """Analytic convex pieces of a registered 3D family instance, margin 0 (None if not known).

    The sphere pacman with ``mouth <= pi``: the two unit half balls about the origin bounded by
    the wedge's planes (azimuths ``±mouth/2`` about ``z``; mouth 0: the ball).
    """
    if family != "sphere_pacman":
        return None
    from perifem.shapes import get_family

    mouth = float(get_family(family).resolve(params)["mouth"])
    if mouth > math.pi:
        return None
    if mouth == 0.0:
        return ConvexPieces(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)))
    a = mouth / 2  # outward normals of the half balls: the wedge's planes, facing into the mouth
    nrm = np.array([[math.sin(a), -math.cos(a), 0.0], [math.sin(a), math.cos(a), 0.0]])
    return ConvexPieces(np.zeros((2, 3)), np.ones(2), nrm)


def pieces_for(pieces: Any, surf: SurfaceMesh, mesh_or_family: Any, params: Mapping[str, Any] | None,
               rel_margin: float = 1e-9) -> ConvexPieces | None:
    """Pieces from a spec, grown to contain ``surf`` and checked (:meth:`ConvexPieces.check`).

    ``pieces``: None (no exact test), "auto" (:func:`family_pieces` for a family name, else None)
    or a :class:`ConvexPieces` (its margin raised to what the mesh needs plus ``rel_margin * rho``).
    """
    if pieces is None:
        return None
    if isinstance(pieces, str):
        if pieces != "auto":
            raise ValueError(f"pieces = {pieces!r} must be None, 'auto' or ConvexPieces")
        pieces = family_pieces(mesh_or_family, params) if isinstance(mesh_or_family, str) else None
        if pieces is None:
            return None
    out = pieces.with_margin(max(pieces.margin, pieces.margin_needed(surf) + rel_margin * surf.rho))
    out.check(surf)
    return out
