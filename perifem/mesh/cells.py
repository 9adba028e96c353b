"""Per-node quantities of a simplex mesh (points, cells): lumped P1 volumes and the surface nodes."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["lumped_volumes", "boundary_mask"]


def lumped_volumes(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Lumped P1 mass of each node, V_i = |T|/(dim+1) summed over the cells at i (m^dim)."""
    dim = points.shape[1]
    p = points[cells]
    meas = np.abs(np.linalg.det(p[:, 1:, :] - p[:, :1, :])) / math.factorial(dim)
    return np.bincount(cells.ravel(), weights=np.repeat(meas / (dim + 1), dim + 1), minlength=len(points))


def boundary_mask(cells: np.ndarray, n_points: int) -> np.ndarray:
    """Nodes on a facet that belongs to one cell only (the surface)."""
    dim = cells.shape[1] - 1
    facets = np.vstack([np.delete(cells, k, axis=1) for k in range(dim + 1)])
    facets = np.sort(facets, axis=1)
    uniq, counts = np.unique(facets, axis=0, return_counts=True)
    mask = np.zeros(n_points, dtype=bool)
    mask[uniq[counts == 1].ravel()] = True
    return mask
