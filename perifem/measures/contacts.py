"""Contact graph and coordination number of placed 2D grains.

Two grains are in contact when their outlines are within ``gap`` of each other (the contact
radius: peridynamic contact acts between nodes closer than it; overlapping grains, as penalty
contact allows, are in contact too). Pairs come from a shapely STRtree ``dwithin`` query.

Definitions (n grains, m grain-grain contacts):

- contacts of a grain: its number of contacting grains; Z = 2 m / n (mean coordination).
- rattlers: grains with fewer than ``min_contacts`` contacts (default 2), counting grain and
  wall contacts, removed recursively (removing a rattler lowers its neighbours' counts, which can
  make them rattlers); Z_nr = 2 m' / n' over the n' remaining grains and their m' mutual
  contacts (wall contacts are never in Z or Z_nr).
- wall contacts: sides of the container box within ``gap`` of a grain, counted separately.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from perifem.measures.pairs import query_pairs

SIDES = ("left", "bottom", "right", "top")


@dataclass(frozen=True)
class Coordination:
    """Contact graph of n grains.

    Attributes
    ----------
    pairs : ndarray of int, shape (m, 2)
        Contacting grain pairs (i < j).
    contacts : ndarray of int, shape (n,)
        Grain-grain contacts of each grain.
    wall_contacts : ndarray of int, shape (n,)
        Container sides within the gap of each grain (0 without a container).
    rattler : ndarray of bool, shape (n,)
        Rattlers, removed recursively (see the module docstring).
    """

    pairs: np.ndarray
    contacts: np.ndarray
    wall_contacts: np.ndarray
    rattler: np.ndarray

    @property
    def n_contacts(self) -> int:
        """Number of grain-grain contacts m."""
        return len(self.pairs)

    @property
    def z(self) -> float:
        """Mean coordination number Z = 2 m / n."""
        return 2 * self.n_contacts / len(self.contacts) if len(self.contacts) else float("nan")

    @property
    def z_no_rattlers(self) -> float:
        """Mean coordination 2 m' / n' of the non-rattlers (nan if all are rattlers)."""
        keep = ~self.rattler
        if not keep.any():
            return float("nan")
        m = np.count_nonzero(keep[self.pairs[:, 0]] & keep[self.pairs[:, 1]])
        return 2 * m / np.count_nonzero(keep)

    @property
    def rattler_fraction(self) -> float:
        """Fraction of grains that are rattlers."""
        return float(np.mean(self.rattler)) if len(self.rattler) else float("nan")


def coordination(polygons: np.ndarray, gap: float, *, container: tuple[float, float, float, float] | None = None,
                 walls: tuple[str, ...] = ("left", "bottom", "right"), min_contacts: int = 2) -> Coordination:
    """Contact graph: grains whose outlines are within ``gap`` of each other.

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m), e.g. from :func:`perifem.measures.grain_polygons`.
    gap : float
        Contact distance (m), >= 0: outlines at distance <= gap are in contact.
    container : (xmin, ymin, xmax, ymax), optional
        Container box (m) for wall contacts: a side counts when the grain's outline comes within
        ``gap`` of it (or crosses it).
    walls : tuple of {"left", "bottom", "right", "top"}
        The box sides that are walls (default: an open-topped box).
    min_contacts : int
        Grains with fewer grain + wall contacts are rattlers (>= 0; default 2).

    Returns
    -------
    Coordination
    """
    if not gap >= 0:
        raise ValueError(f"gap = {gap!r} must be >= 0 (m)")
    if min_contacts < 0:
        raise ValueError(f"min_contacts = {min_contacts} must be >= 0")
    bad = [w for w in walls if w not in SIDES]
    if bad:
        raise ValueError(f"walls: unknown side {bad[0]!r}; expected some of {SIDES}")
    polygons = np.asarray(polygons, dtype=object)
    n = len(polygons)
    pairs = query_pairs(polygons, "dwithin", distance=float(gap))
    contacts = np.bincount(pairs.ravel(), minlength=n)
    wall = np.zeros(n, dtype=np.int64)
    if container is not None and n:
        xmin, ymin, xmax, ymax = map(float, container)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"container {container} must have positive extent")
        b = shapely.bounds(polygons)
        clearance = {"left": b[:, 0] - xmin, "bottom": b[:, 1] - ymin,
                     "right": xmax - b[:, 2], "top": ymax - b[:, 3]}
        wall = sum(((clearance[w] <= gap).astype(np.int64) for w in walls), wall)
    return Coordination(pairs, contacts, wall, _rattlers(pairs, contacts + wall, min_contacts))


def _rattlers(pairs: np.ndarray, count: np.ndarray, min_contacts: int) -> np.ndarray:
    """Recursive rattler removal: drop grains under ``min_contacts`` until none is left to drop."""
    n = len(count)
    rattler = np.zeros(n, dtype=bool)
    count = count.copy()
    while True:
        new = (count < min_contacts) & ~rattler
        if not new.any():
            return rattler
        rattler |= new
        # each contact with a newly removed grain no longer counts for the other grain
        hit = new[pairs[:, 0]] | new[pairs[:, 1]]
        count -= np.bincount(pairs[hit].ravel(), minlength=n)
