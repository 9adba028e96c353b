"""Hull-overlap pairs of placed 2D grains (the paper's Definition 3 of "entangled").

Two grains D1, D2 form a hull-overlap pair when their convex hulls overlap while the grains do
not: conv(D1) ∩ conv(D2) has positive area and D1 ∩ D2 has none (the default, exact reading:
both tolerances 0). A hull-overlap pair is not an interlock: most such pairs can slide apart
(:mod:`perifem.measures.interlock` tests that). Under penalty contact simulated grains may
interpenetrate slightly; both conditions can then be read with an area tolerance relative to the
smaller grain area A = min(|D1|, |D2|):

- hulls overlap: |conv(D1) ∩ conv(D2)| > hull_tolerance * A;
- grains do not overlap: |D1 ∩ D2| <= tolerance * A.

Pairs whose grains overlap by more than ``tolerance * A`` are reported apart (``overlapping``):
they are interpenetrating, not entangled. Convex grains are never entangled (their hulls are the
grains) as long as hull_tolerance >= tolerance. Candidate pairs come from an STRtree query of
intersecting hulls; the areas are vectorised shapely intersections.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from perifem.measures.pairs import query_pairs


@dataclass(frozen=True)
class Entanglement:
    """Entangled pairs among n grains.

    Attributes
    ----------
    pairs : ndarray of int, shape (m, 2)
        Entangled pairs (i < j).
    hull_overlap : ndarray, shape (m,)
        Their hull-intersection areas over the smaller grain area.
    overlapping : ndarray of int, shape (k, 2)
        Pairs whose grains themselves overlap by more than the tolerance (not entangled).
    degree : ndarray of int, shape (n,)
        Number of grains each grain is entangled with.
    """

    pairs: np.ndarray
    hull_overlap: np.ndarray
    overlapping: np.ndarray
    degree: np.ndarray

    @property
    def n_pairs(self) -> int:
        """Number of entangled pairs."""
        return len(self.pairs)

    @property
    def fraction(self) -> float:
        """Fraction of grains entangled with at least one other grain."""
        return float(np.mean(self.degree > 0)) if len(self.degree) else float("nan")

    @property
    def pairs_per_grain(self) -> float:
        """Entangled pairs per grain, m / n."""
        return self.n_pairs / len(self.degree) if len(self.degree) else float("nan")


def entangled_pairs(polygons: np.ndarray, tolerance: float = 0.0,
                    hull_tolerance: float | None = None) -> Entanglement:
    """Pairs of grains whose convex hulls overlap while the grains do not (Definition 3).

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m).
    tolerance : float
        Largest grain-grain intersection area, over the smaller grain area, still read as "no
        overlap" (contact penetration), in [0, 1); default 0 (Definition 3 exactly).
    hull_tolerance : float, optional
        Smallest hull-intersection area, over the smaller grain area, read as "hulls overlap",
        in [0, 1) (default: ``tolerance``).

    Returns
    -------
    Entanglement
    """
    hull_tolerance = tolerance if hull_tolerance is None else hull_tolerance
    for name, value in (("tolerance", tolerance), ("hull_tolerance", hull_tolerance)):
        if not 0 <= value < 1:
            raise ValueError(f"{name} = {value!r} is outside its valid range [0, 1)")
    polygons = np.asarray(polygons, dtype=object)
    n = len(polygons)
    hulls = shapely.convex_hull(polygons)
    cand = query_pairs(hulls, "intersects")
    i, j = cand.T
    ref = np.minimum(shapely.area(polygons[i]), shapely.area(polygons[j]))
    hull_area = shapely.area(shapely.intersection(hulls[i], hulls[j])) / ref
    hull_hit = hull_area > hull_tolerance
    grain_area = np.zeros(len(cand))
    grain_area[hull_hit] = shapely.area(shapely.intersection(polygons[i[hull_hit]], polygons[j[hull_hit]])) / ref[hull_hit]
    overlap = grain_area > tolerance
    ent = hull_hit & ~overlap
    pairs = cand[ent]
    return Entanglement(pairs, hull_area[ent], cand[overlap], np.bincount(pairs.ravel(), minlength=n))
