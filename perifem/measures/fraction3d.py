"""Solid (packing) fraction of placed 3D grains in a box-shaped measurement region.

The fraction is the volume of the union of the grains' tetrahedral meshes inside the region over
the region's volume, estimated from ``samples`` seeded uniform points of the region, each located
in the grains' tetrahedra (:meth:`perifem.mesh.surface_3d.Placed.contains`). The estimate is
unbiased; its standard error is sqrt(phi (1 - phi) / samples).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from perifem.mesh.surface_3d import Placed


def solid_fraction(grains: list[Placed], region: tuple[float, ...], samples: int = 100_000,
                   seed: int = 0) -> tuple[float, float]:
    """Solid fraction of the grains in ``region`` and its standard error.

    Parameters
    ----------
    grains : list of Placed
        The placed grains (m).
    region : (xmin, ymin, zmin, xmax, ymax, zmax)
        Measurement box (m).
    samples : int
        Number of sample points, >= 1.
    seed : int
        Seed of the sample points.

    Returns
    -------
    fraction, error : float
        In [0, 1]; overlapping grains are counted once.
    """
    box = np.asarray(region, float)
    if box.shape != (6,) or np.any(box[3:] <= box[:3]):
        raise ValueError(f"region {tuple(region)} must be [xmin, ymin, zmin, xmax, ymax, zmax] with positive extent")
    if samples < 1:
        raise ValueError(f"samples = {samples} must be >= 1")
    x = box[:3] + (box[3:] - box[:3]) * np.random.default_rng(seed).random((samples, 3))
    tree = cKDTree(x)
    solid = np.zeros(samples, dtype=bool)
    for g in grains:
        idx = np.asarray(tree.query_ball_point(g.centre, g.radius), dtype=np.int64)
        idx = idx[~solid[idx]]
        if len(idx):
            solid[idx[g.contains(x[idx])]] = True
    phi = float(solid.mean())
    return phi, math.sqrt(phi * (1 - phi) / samples)
