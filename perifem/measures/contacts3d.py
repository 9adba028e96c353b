"""Contact graph and coordination number of placed 3D grains.

Two grains are in contact when their tetrahedral meshes are within ``gap`` of each other (exact
mesh distance, :func:`perifem.mesh.surface_3d.clearance`; intersecting grains are in contact
too). A container face is a wall contact of a grain whose extreme boundary node along the face's
normal is within ``gap`` of it (or beyond it). Z, Z without rattlers and the recursive rattler
removal are those of :mod:`.contacts` (2D), with the same :class:`~.contacts.Coordination`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from perifem.measures.contacts import Coordination, _rattlers
from perifem.mesh.surface_3d import Placed, clearance

FACES = ("xmin", "ymin", "zmin", "xmax", "ymax", "zmax")


def coordination_3d(grains: list[Placed], gap: float, *, container: tuple[float, ...] | None = None,
                    walls: tuple[str, ...] = ("xmin", "ymin", "zmin", "xmax", "ymax"),
                    min_contacts: int = 2) -> Coordination:
    """Contact graph of 3D grains: pairs within ``gap`` of each other.

    Parameters
    ----------
    grains : list of Placed
        The placed grains (m).
    gap : float
        Contact distance (m), >= 0.
    container : (xmin, ymin, zmin, xmax, ymax, zmax), optional
        Container box (m) for wall contacts.
    walls : tuple of str
        The faces of the box that are walls, among :data:`FACES` (default: an open-topped box).
    min_contacts : int
        Grains with fewer grain + wall contacts are rattlers (>= 0; default 2).
    """
    if not gap >= 0:
        raise ValueError(f"gap = {gap!r} must be >= 0 (m)")
    if min_contacts < 0:
        raise ValueError(f"min_contacts = {min_contacts} must be >= 0")
    bad = [w for w in walls if w not in FACES]
    if bad:
        raise ValueError(f"walls: unknown face {bad[0]!r}; expected some of {FACES}")
    n = len(grains)
    pairs = np.empty((0, 2), dtype=np.int64)
    if n >= 2:
        centres = np.array([g.centre for g in grains])
        radii = np.array([g.radius for g in grains])
        cand = np.array(sorted(cKDTree(centres).query_pairs(2 * radii.max() + gap)), dtype=np.int64).reshape(-1, 2)
        cutoff = 2 * gap if gap > 0 else 1e-9 * radii.max()
        d = np.array([clearance(grains[i], grains[j], cutoff) for i, j in cand])
        touching = (d <= gap) if gap > 0 else (d == 0)
        pairs = cand[touching] if len(cand) else pairs
    contacts = np.bincount(pairs.ravel(), minlength=n)
    wall = np.zeros(n, dtype=np.int64)
    if container is not None and n:
        box = np.asarray(container, float)
        if box.shape != (6,) or np.any(box[3:] <= box[:3]):
            raise ValueError(f"container {container} must be [xmin, ymin, zmin, xmax, ymax, zmax] with positive extent")
        for w in walls:
            k = FACES.index(w)
            axis = k % 3
            if k < 3:
                clear = np.array([g.lowest(axis) for g in grains]) - box[k]
            else:
                clear = box[k] - np.array([g.highest(axis) for g in grains])
            wall += (clear <= gap).astype(np.int64)
    return Coordination(pairs, contacts, wall, _rattlers(pairs, contacts + wall, min_contacts))
