"""Area (packing) fraction of placed 2D grains in a rectangular window, and in a pile's bulk."""
from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class WindowedFraction:
    """Packing fraction in the bulk window of a pile (see :func:`windowed_fraction`).

    Attributes
    ----------
    phi : float
        Grain area over window area in the bulk window (nan when the pile has no bulk).
    error : float
        Standard error of ``phi`` from the spread of the 2 x 2 sub-windows, sqrt(var / 4)
        (nan without a bulk window).
    window : tuple of float
        (xmin, ymin, xmax, ymax) of the bulk window (m); empty when there is none.
    surface : float
        Height of the free surface used (m): the lowest top over columns one grain size wide.
    grain_size : float
        The grain size L (m): the mean outer diameter (twice the largest distance of an outline
        from its centroid).
    height : float
        Pile height from the grains' area, A / (width * phi) (m above the floor; nan without phi).
    height_error : float
        Its standard error, height * error / phi (m).
    """

    phi: float
    error: float
    window: tuple
    surface: float
    grain_size: float
    height: float
    height_error: float


def windowed_fraction(polygons: np.ndarray, left: float, right: float, floor: float,
                      depth: float = 2.0) -> WindowedFraction:
    """Packing fraction at least ``depth`` grain sizes below the surface and from the walls.

    The window spans ``[left + d, right - d] x [floor + d, surface - d]`` with d = ``depth`` L
    (L: the grain size, :class:`WindowedFraction`). The surface is the lowest of the tops of the
    columns one grain size wide across ``[left, right]`` (the top of a column: the highest point of
    the outlines that reach into it; a column no grain reaches has its top at the floor), so that
    the window lies ``d`` below the free surface everywhere and a stray grain on top changes
    nothing. The error is the standard error of the four 2 x 2 sub-window fractions; the height is
    the one the grains' area fills at the bulk fraction, A / ((right - left) phi).

    Parameters
    ----------
    polygons : ndarray of shapely geometries
        Placed grain outlines (m).
    left, right : float
        Lateral limits (m): the side walls, or the pile's extent without side walls.
    floor : float
        Height of the floor (m).
    depth : float
        Distance of the window from the surface and the walls, in grain sizes (>= 0).

    Returns
    -------
    WindowedFraction
    """
    if not right > left:
        raise ValueError(f"right = {right!r} must exceed left = {left!r} (m)")
    if not depth >= 0:
        raise ValueError(f"depth = {depth!r} must be >= 0 (grain sizes)")
    polygons = np.asarray(polygons, dtype=object)
    nan = float("nan")
    if not len(polygons):
        return WindowedFraction(nan, nan, (), nan, nan, nan, nan)
    xy, owner = shapely.get_coordinates(polygons, return_index=True)
    centre = shapely.get_coordinates(shapely.centroid(polygons))
    radius = np.zeros(len(polygons))
    np.maximum.at(radius, owner, np.hypot(*(xy - centre[owner]).T))
    size = float(2 * radius.mean())
    edges = np.linspace(left, right, max(1, int((right - left) // size)) + 1)
    b = shapely.bounds(polygons)
    tops = [max([floor, *b[(b[:, 0] < hi) & (b[:, 2] > lo), 3]]) for lo, hi in zip(edges[:-1], edges[1:])]
    surface = float(min(tops))
    d = depth * size
    window = (left + d, floor + d, right - d, surface - d)
    if not (window[2] > window[0] and window[3] > window[1]):
        return WindowedFraction(nan, nan, (), surface, size, nan, nan)
    phi = area_fraction(polygons, window)
    xm, ym = 0.5 * (window[0] + window[2]), 0.5 * (window[1] + window[3])
    subs = [area_fraction(polygons, (x0, y0, x1, y1)) for x0, x1 in ((window[0], xm), (xm, window[2]))
            for y0, y1 in ((window[1], ym), (ym, window[3]))]
    error = float(np.std(subs, ddof=1) / 2.0)
    total = float(shapely.area(shapely.union_all(polygons)))
    height = total / ((right - left) * phi) if phi > 0 else nan
    return WindowedFraction(phi, error, window, surface, size, height, height * error / phi if phi > 0 else nan)
