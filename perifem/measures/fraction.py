"""Area (packing) fraction of placed 2D grains in a rectangular window."""
from __future__ import annotations

import numpy as np
import shapely


def area_fraction(polygons: np.ndarray, window: tuple[float, float, float, float]) -> float:
    """Area of the grains inside ``window`` over the window's area.

    Parameters
    ----------
    polygons : ndarray of shapely geometries
        Placed grain outlines (m).
    window : (xmin, ymin, xmax, ymax)
        Measurement window (m), e.g. the container cut below the free surface so that the loose
        top layer does not count.

    Returns
    -------
    float
        In [0, 1] for non-overlapping grains; overlaps are counted once (union).
    """
    xmin, ymin, xmax, ymax = map(float, window)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"window {window} must have positive extent")
    clipped = shapely.clip_by_rect(np.asarray(polygons, dtype=object), xmin, ymin, xmax, ymax)
    return float(shapely.area(shapely.union_all(clipped)) / ((xmax - xmin) * (ymax - ymin)))
