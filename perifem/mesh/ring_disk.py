"""A disk meshed from concentric rings of nodes: a small, quasi-uniform 2D test and validation mesh."""
from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["ring_disk_mesh"]


def ring_disk_mesh(radius: float, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of the disk of ``radius`` (m) about the origin: the centre node and ``rings``
    concentric rings, ring r (1..rings) at r radius / rings with 6 r nodes (odd rings turned by half
    a node spacing), triangulated by Delaunay.

    Returns
    -------
    points : ndarray (1 + 3 rings (rings + 1), 2)
        Node positions (m).
    cells : ndarray (m, 3), int
        Triangles (node indices).
    """
    if not radius > 0:
        raise ValueError(f"ring_disk_mesh: radius = {radius} must be > 0")
    if rings < 1:
        raise ValueError(f"ring_disk_mesh: rings = {rings} must be >= 1")
    pts = [np.zeros((1, 2))]
    for r in range(1, rings + 1):
        a = 2 * np.pi * (np.arange(6 * r) + 0.5 * (r % 2)) / (6 * r)
        pts.append(radius * r / rings * np.column_stack([np.cos(a), np.sin(a)]))
    points = np.vstack(pts)
    return points, Delaunay(points).simplices
