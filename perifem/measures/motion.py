r"""Explicit rigid motions of a grain among fixed obstacles: found on cells, checked exactly.

A motion is a sequence of configurations ``q_k = (x_k, y_k, theta_k)`` of a grain about its
centroid (the grain at the origin is ``q = 0``), joined by straight segments in ``(x, y, theta)``
(translation and rotation at once, both linear in the segment's parameter ``s``).

Exact check (:func:`free_motion`)
---------------------------------
On a segment from ``q_a`` to ``q_b`` a point of the grain at distance ``r <= rho`` from its
centroid moves, from its place at ``q_a``, by at most
``s |dc| + 2 r sin(s |dtheta| / 2) <= s L`` with ``L = |dc| + rho |dtheta|`` (``dc`` the
centroid's translation). Its distance to the obstacles therefore stays above
``max(d_a - s L, d_b - (1 - s) L)``, with ``d_a``, ``d_b`` the exact distances (shapely) of the
grain placed at the two ends. The segment is free when ``d_a + d_b > L``; otherwise it is split at
its middle and both halves are checked, down to a finest split. The motion is free when every
segment is: no point of the grain comes closer than a positive distance to the obstacles.

Path search (:func:`widest_path`)
---------------------------------
On a stack of possibly-free cells ``(slab, y, x)`` (26-connected, theta periodic) the path from the
start to the outer faces whose narrowest cell is widest: the largest clearance ``t`` (distance to
the nearest blocked cell) for which the cells of clearance ``>= t`` join the start to the faces,
then the shortest chain of such cells (breadth-first). A path of possibly-free cells proves
nothing; only :func:`free_motion` on its configurations does.
"""
from __future__ import annotations

import numpy as np
import shapely
from scipy import ndimage
from shapely.geometry.base import BaseGeometry

from perifem.measures.pose import grain_polygons

#: The 26 neighbour offsets (slab, y, x) of a cell.
_OFFSETS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)])


def place(body: BaseGeometry, q: np.ndarray) -> np.ndarray:
    """``body`` (about its centroid at the origin) at configurations ``q`` ((n, 3): x, y, theta)."""
    q = np.atleast_2d(np.asarray(q, float))
    return grain_polygons(body, q[:, 2], q[:, :2])


def free_motion(body: BaseGeometry, obstacles: BaseGeometry, q: np.ndarray, rho: float, *,
                splits: int = 8) -> bool:
    """Whether the piecewise-linear motion through configurations ``q`` stays clear of ``obstacles``.

    Parameters
    ----------
    body : shapely geometry
        The moving grain with its centroid at the origin (m).
    obstacles : shapely geometry
        Fixed obstacles (m).
    q : ndarray, shape (n, 3)
        Configurations (m, m, rad), in the order travelled.
    rho : float
        Bound on the distance of the grain's points from its centroid (m).
    splits : int
        Halvings of a segment tried before the motion is refused (module docstring).

    Returns
    -------
    bool
        True only when every point of every segment is at positive distance from the obstacles.
    """
    q = np.asarray(q, float)
    shapely.prepare(obstacles)
    d = shapely.distance(place(body, q), obstacles)
    for _ in range(splits + 1):
        if not np.all(d > 0):
            return False
        step = np.diff(q, axis=0)
        length = np.hypot(step[:, 0], step[:, 1]) + rho * np.abs(step[:, 2])
        short = d[:-1] + d[1:] <= length * (1 + 1e-9)
        if not short.any():
            return True
        mid = 0.5 * (q[:-1][short] + q[1:][short])
        at = np.flatnonzero(short) + 1
        q = np.insert(q, at, mid, axis=0)
        d = np.insert(d, at, shapely.distance(place(body, mid), obstacles))
    return False


def widest_path(free: np.ndarray, start: tuple[int, int, int], spacing: tuple[float, float, float]
                ) -> np.ndarray | None:
    """Cells (slab, y, x) of a widest path from ``start`` to the outer y/x faces (module docstring).

    Parameters
    ----------
    free : ndarray of bool, shape (S, m, m)
        Possibly-free cells; slabs are periodic.
    start : (slab, y, x)
        The start cell (taken as free).
    spacing : (slab, y, x) lengths (m)
        Cell sizes for the clearance (a slab counts as ``rho * dtheta``).

    Returns
    -------
    ndarray of int, shape (k, 3), or None when no chain of free cells joins the start to the faces.
    """
    S, m, _ = free.shape
    pad = min(S, 8)
    wrapped = np.pad(free, ((pad, pad), (0, 0), (0, 0)), mode="wrap")
    depth = ndimage.distance_transform_edt(wrapped, sampling=spacing)[pad:pad + S]
    levels = np.unique(np.round(depth[free] / min(spacing[1:]) * 2) / 2)  # clearance in half cells
    lo, hi, best = 0, len(levels) - 1, None
    while lo <= hi:  # largest level whose cells still join the start to the faces
        mid = (lo + hi) // 2
        path = _shortest(free & (depth >= levels[mid] * min(spacing[1:])), start)
        if path is None:
            hi = mid - 1
        else:
            best, lo = path, mid + 1
    return best


def _shortest(cells: np.ndarray, start: tuple[int, int, int]) -> np.ndarray | None:
    """Breadth-first shortest chain of 26-neighbours in ``cells`` from ``start`` to the y/x faces."""
    S, m, _ = cells.shape
    seen = cells.copy()
    seen[start] = False
    parent = np.full(cells.shape, -1, dtype=np.int64)
    front = np.array([start])
    while len(front):
        if np.any((front[:, 1:] == 0) | (front[:, 1:] == m - 1)):
            end = front[np.flatnonzero(np.any((front[:, 1:] == 0) | (front[:, 1:] == m - 1), axis=1))[0]]
            chain = [tuple(end)]
            while chain[-1] != tuple(start):
                chain.append(np.unravel_index(parent[chain[-1]], cells.shape))
            return np.array(chain[::-1], dtype=np.int64)
        nb = front[:, None, :] + _OFFSETS[None]
        src = np.repeat(np.ravel_multi_index(front.T, cells.shape), len(_OFFSETS))
        nb = nb.reshape(-1, 3)
        nb[:, 0] %= S
        ok = np.all((nb[:, 1:] >= 0) & (nb[:, 1:] < m), axis=1)
        nb, src = nb[ok], src[ok]
        ok = seen[nb[:, 0], nb[:, 1], nb[:, 2]]
        nb, src = nb[ok], src[ok]
        flat, first = np.unique(np.ravel_multi_index(nb.T, cells.shape), return_index=True)
        front = np.column_stack(np.unravel_index(flat, cells.shape))
        seen.flat[flat] = False
        parent.flat[flat] = src[first]
    return None
