"""Entangled pairs of placed 3D grains (the paper's Definition 3) with 3D convex hulls.

Two grains D1, D2 are entangled when their convex hulls overlap with positive volume while the
grains do not. As in 2D (:mod:`.entanglement`) both conditions are read with a tolerance relative
to the smaller grain volume V = min(|D1|, |D2|), since penalty contact lets grains interpenetrate
slightly:

- hulls overlap: |conv(D1) ∩ conv(D2)| > hull_tolerance * V, the intersection polytope from
  scipy's ``HalfspaceIntersection`` of the two hulls' facets (its interior point is the centre of
  the largest ball inside both, a linear programme; no such ball: no overlap), its volume from
  ``ConvexHull``;
- grains do not overlap: |D1 ∩ D2| <= tolerance * V, estimated by ``samples`` seeded uniform
  points in the hull intersection, located in both tetrahedral meshes
  (:meth:`perifem.mesh.surface_3d.Placed.contains`). Grains that do not intersect give exactly 0.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, cKDTree

from perifem.measures.entanglement import Entanglement
from perifem.mesh.surface_3d import Placed


def hull_intersection(eq_a: np.ndarray, eq_b: np.ndarray) -> tuple[float, np.ndarray | None]:
    """Volume (m^3) and vertices of the intersection of two convex polytopes.

    Parameters
    ----------
    eq_a, eq_b : ndarray, shape (k, 4)
        Facet equations n . x + c <= 0 inside, as in ``ConvexHull.equations`` (unit normals).

    Returns
    -------
    volume, vertices
        0 and None when the interiors do not meet.
    """
    eq = np.vstack([eq_a, eq_b])
    norm = np.linalg.norm(eq[:, :3], axis=1)
    # largest ball inside both: maximise r subject to n . x + r |n| <= -c
    res = linprog(np.array([0.0, 0.0, 0.0, -1.0]), A_ub=np.column_stack([eq[:, :3], norm]), b_ub=-eq[:, 3],
                  bounds=[(None, None)] * 3 + [(0.0, None)], method="highs")
    scale = float(np.abs(eq[:, 3]).max()) or 1.0
    if res.status != 0 or res.x[3] <= 1e-9 * scale:
        return 0.0, None
    vertices = HalfspaceIntersection(eq, res.x[:3]).intersections
    return float(ConvexHull(vertices).volume), vertices


def entangled_pairs_3d(grains: list[Placed], tolerance: float = 1e-2, hull_tolerance: float | None = None,
                       samples: int = 4000, seed: int = 0) -> Entanglement:
    """Pairs of 3D grains whose convex hulls overlap while the grains do not (Definition 3).

    Parameters
    ----------
    grains : list of Placed
        The placed grains (tetrahedral meshes at their poses, m).
    tolerance : float
        Largest grain-grain intersection volume, over the smaller grain volume, still read as "no
        overlap" (contact penetration), in [0, 1); default 0.01.
    hull_tolerance : float, optional
        Smallest hull-intersection volume, over the smaller grain volume, read as "hulls overlap",
        in [0, 1) (default: ``tolerance``).
    samples : int
        Points sampled in each hull intersection to estimate the grains' intersection volume.
    seed : int
        Seed of the sampling (the same configuration gives the same answer).

    Returns
    -------
    Entanglement
        ``hull_overlap`` holds hull-intersection volumes over the smaller grain volume.
    """
    hull_tolerance = tolerance if hull_tolerance is None else hull_tolerance
    for name, value in (("tolerance", tolerance), ("hull_tolerance", hull_tolerance)):
        if not 0 <= value < 1:
            raise ValueError(f"{name} = {value!r} is outside its valid range [0, 1)")
    if samples < 1:
        raise ValueError(f"samples = {samples} must be >= 1")
    n = len(grains)
    if n < 2:
        return Entanglement(np.empty((0, 2), np.int64), np.empty(0), np.empty((0, 2), np.int64),
                            np.zeros(n, np.int64))
    centres = np.array([g.centre for g in grains])
    radii = np.array([g.radius for g in grains])
    cand = np.array(sorted(cKDTree(centres).query_pairs(2 * radii.max())), dtype=np.int64).reshape(-1, 2)
    cand = cand[np.linalg.norm(centres[cand[:, 0]] - centres[cand[:, 1]], axis=1) < radii[cand].sum(1)]
    hulls = [ConvexHull(g.surface).equations for g in grains]
    rng = np.random.default_rng(seed)
    ent, overlap, ratio = [], [], []
    for i, j in cand:
        ref = min(grains[i].solid.volume, grains[j].solid.volume)
        volume, vertices = hull_intersection(hulls[i], hulls[j])
        if volume <= hull_tolerance * ref:
            continue
        lo, hi = vertices.min(0), vertices.max(0)
        x = lo + (hi - lo) * rng.random((samples, 3))
        both = grains[i].contains(x) & grains[j].contains(x)
        shared = np.prod(hi - lo) * np.count_nonzero(both) / samples
        if shared > tolerance * ref:
            overlap.append((i, j))
        else:
            ent.append((i, j))
            ratio.append(volume / ref)
    pairs = np.array(ent, dtype=np.int64).reshape(-1, 2)
    return Entanglement(pairs, np.array(ratio), np.array(overlap, dtype=np.int64).reshape(-1, 2),
                        np.bincount(pairs.ravel(), minlength=n))
