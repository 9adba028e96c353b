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
- wall contacts: the walls (planes given as a point and a normal towards the grains, e.g. from
  :func:`scene_planes`) within ``gap`` of a grain, counted separately. Only the walls given count:
  a scene with a floor alone has no side-wall contacts.
- carrying force (:func:`force_pairs`): grain pairs with at least one node pair closer than the
  contact radius, where the penalty law's spring force Kn (Rc - r) V_i V_j is positive.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import shapely
from scipy.spatial import cKDTree

from perifem.measures.pairs import query_pairs


Plane = tuple  # (point, normal): a point on the wall (m) and its normal towards the grains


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
        Walls within the gap of each grain (0 without walls).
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


def coordination(polygons: np.ndarray, gap: float, *, walls: Sequence[Plane] = (),
                 min_contacts: int = 2) -> Coordination:
    """Contact graph: grains whose outlines are within ``gap`` of each other.

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m), e.g. from :func:`perifem.measures.grain_polygons`.
    gap : float
        Contact distance (m), >= 0: outlines at distance <= gap are in contact.
    walls : sequence of (point, normal)
        Planar walls (m; normals towards the grains, any length > 0): a wall counts for a grain
        whose outline comes within ``gap`` of it (or crosses it). Default: none.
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
    polygons = np.asarray(polygons, dtype=object)
    n = len(polygons)
    pairs = query_pairs(polygons, "dwithin", distance=float(gap))
    contacts = np.bincount(pairs.ravel(), minlength=n)
    wall = np.zeros(n, dtype=np.int64)
    if n:
        for point, normal in walls:
            wall += (wall_distance(polygons, point, normal) <= gap).astype(np.int64)
    return Coordination(pairs, contacts, wall, _rattlers(pairs, contacts + wall, min_contacts))


def wall_distance(polygons: np.ndarray, point, normal) -> np.ndarray:
    """Signed distance (m) of each outline's nearest vertex from a plane (negative: it crosses it).

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
    point, normal : (2,) array-like
        A point on the plane (m) and its normal towards the grains (non-zero).
    """
    n_vec = np.asarray(normal, float)
    norm = float(np.linalg.norm(n_vec))
    if n_vec.shape != (2,) or not norm > 0:
        raise ValueError(f"wall normal {normal!r} must be a non-zero 2-vector")
    xy, owner = shapely.get_coordinates(np.asarray(polygons, dtype=object), return_index=True)
    s = (xy - np.asarray(point, float)) @ (n_vec / norm)
    out = np.full(len(polygons), np.inf)
    np.minimum.at(out, owner, s)
    return out


def scene_planes(walls: Sequence, container: Sequence[float]) -> list[Plane]:
    """The planar walls of a 2D scene as (point, normal): planes as given, a box as its 4 faces.

    Parameters
    ----------
    walls : sequence of wall records
        Each with ``kind`` ("plane": ``point``, ``normal``; "box": ``bounds`` or, when None, the
        container). Meshed walls ("mesh") are not planes and are left out.
    container : (xmin, ymin, xmax, ymax)
        The scene's container (m), the default box bounds.
    """
    planes: list[Plane] = []
    for w in walls:
        if w.kind == "plane":
            planes.append((tuple(w.point), tuple(w.normal)))
        elif w.kind == "box":
            x0, y0, x1, y1 = map(float, w.bounds if w.bounds is not None else container)
            planes += [((x0, y0), (1.0, 0.0)), ((x0, y0), (0.0, 1.0)), ((x1, y1), (-1.0, 0.0)), ((x1, y1), (0.0, -1.0))]
    return planes


@dataclass(frozen=True)
class ForcePairs:
    """Grain pairs carrying contact force.

    Attributes
    ----------
    pairs : ndarray of int, shape (m, 2)
        Grain pairs (i < j, grain ids as given) with a node pair inside the contact radius.
    force : ndarray, shape (m,)
        Sum over their node pairs of Kn (Rc - r) V_i V_j: the penalty spring force (N; per unit
        thickness in 2D) between the two grains, along the node-pair directions (magnitudes added).
    """

    pairs: np.ndarray
    force: np.ndarray

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)


def force_pairs(points: np.ndarray, grain: np.ndarray, volume: np.ndarray, contact_radius: float,
                kn: float = 1.0) -> ForcePairs:
    """Grain pairs with at least one node pair closer than the contact radius (penalty law forces).

    Parameters
    ----------
    points : ndarray, shape (n, dim)
        Contact node positions (m), e.g. the grains' boundary nodes.
    grain : ndarray of int, shape (n,)
        Grain id of each node.
    volume : ndarray, shape (n,)
        Nodal volumes (m^dim).
    contact_radius : float
        Rc (m, > 0).
    kn : float
        Normal penalty stiffness Kn (N/m^7), scales :attr:`ForcePairs.force` only.

    Returns
    -------
    ForcePairs
    """
    if not contact_radius > 0:
        raise ValueError(f"contact_radius = {contact_radius!r} must be > 0 (m)")
    points = np.asarray(points, float)
    grain = np.asarray(grain, np.int64)
    volume = np.asarray(volume, float)
    if grain.shape != (len(points),) or volume.shape != (len(points),):
        raise ValueError(f"grain and volume need one entry per point ({len(points)})")
    ij = cKDTree(points).query_pairs(contact_radius, output_type="ndarray") if len(points) > 1 \
        else np.empty((0, 2), np.int64)
    ij = ij[grain[ij[:, 0]] != grain[ij[:, 1]]]
    r = np.linalg.norm(points[ij[:, 0]] - points[ij[:, 1]], axis=1)
    f = kn * (contact_radius - r) * volume[ij[:, 0]] * volume[ij[:, 1]]
    ga, gb = grain[ij[:, 0]], grain[ij[:, 1]]
    key = np.stack([np.minimum(ga, gb), np.maximum(ga, gb)], axis=1)
    pairs, inverse = np.unique(key, axis=0, return_inverse=True)
    return ForcePairs(pairs.reshape(-1, 2), np.bincount(inverse.ravel(), weights=f, minlength=len(pairs)))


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
