"""The paper's Algorithm 1 (brute-force placements), kept only as a speed and error baseline.

Copies of the grain are placed on a translation grid (step 0.2 over [-2.5, 2.5]^2, 26 x 26
points) at rotations 0, 5, ..., 355 degrees; a copy is kept when :func:`shapely.intersects`
is false (note: ``intersects`` also counts *touching* as overlap, unlike the positive-
area rule), and the accessible area is the union of the kept copies within the hull. The loops
are vectorized with shapely 2 (one ``intersects`` call per rotation on an array of copies, one
``union_all``). Copies that miss the hull are dropped before the union, which does not change
the result. A 0.2 grid cannot resolve 0.25-wide walls and mouths: it over-estimates I by
2.5-10x.
"""
from __future__ import annotations

import math
import time

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import Polygon

from perifem.accessibility.exact import validate_polygon
from perifem.accessibility.minkowski import as_areal, translated_copies
from perifem.accessibility.result import AccessibilityResult


def accessibility_baseline(polygon: Polygon, step: float = 0.2, extent: float = 2.5,
                           rotation_step: float = math.radians(5.0),
                           arc_segments: int | None = None) -> AccessibilityResult:
    """Accessibility by the paper's Algorithm 1.

    Parameters
    ----------
    polygon : shapely.Polygon
        The grain (nominal units).
    step : float
        Translation grid step (nominal units).
    extent : float
        The grid covers ``[-extent, extent]^2``.
    rotation_step : float
        Rotation step (rad); rotations ``0, step, ...`` below 2 pi.
    arc_segments : int, optional
        Reported only.

    Returns
    -------
    AccessibilityResult
        ``method = "baseline"``; no angular coverage (NaN); the bracket is ``(I, I)`` (the
        method has no error estimate).
    """
    t0 = time.perf_counter()
    poly = validate_polygon(polygon)
    hull = poly.convex_hull
    axis = np.arange(-extent, extent + 0.5 * step, step)
    xx, yy = np.meshgrid(axis, axis)
    offsets = np.column_stack([xx.ravel(), yy.ravel()])
    n_rot = int(round(2 * math.pi / rotation_step))
    shapely.prepare(poly)
    shapely.prepare(hull)
    kept = []
    for k in range(n_rot):
        rotated = shapely.affinity.rotate(poly, k * rotation_step, origin=(0.0, 0.0), use_radians=True)
        copies = translated_copies(rotated, offsets)
        free = copies[~shapely.intersects(poly, copies)]
        kept.append(free[shapely.intersects(hull, free)])
    kept = np.concatenate(kept)
    union = shapely.union_all(kept) if len(kept) else Polygon()
    accessible = as_areal(shapely.intersection(union, hull))
    inaccessible = as_areal(shapely.difference(shapely.difference(hull, poly), union))
    i = inaccessible.area / hull.area
    return AccessibilityResult(
        accessibility=accessible.area / hull.area, inaccessibility=i, angular_coverage=float("nan"),
        grain_area=poly.area, hull_area=hull.area, rotations=n_rot, arc_segments=arc_segments,
        method="baseline", inaccessibility_bracket=(i, i), seconds=time.perf_counter() - t0,
        accessible=accessible, inaccessible=inaccessible,
        extra={"placements": len(offsets) * n_rot, "kept": len(kept)},
    )
