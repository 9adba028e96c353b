"""All bulk measures of a placed 2D pile in one flat dict (the keys of a run's summary.json).

Keys (counts are of grain pairs; n = grains; Rc = the contact radius ``gap``):

* ``contacts``, ``coordination_number`` (Z = 2 contacts / n), ``coordination_number_no_rattlers``,
  ``rattler_fraction``: outlines within Rc; ``wall_contacts``: grain-wall contacts, only with the
  walls given (:func:`perifem.measures.contacts.coordination`);
* sensitivity: ``contacts_rc110``, ``contacts_rc125``, ``coordination_number_rc110``,
  ``coordination_number_rc125``: the same at 1.1 and 1.25 Rc;
* ``contacts_carrying_force``, ``coordination_number_force``: grain pairs with a node pair closer
  than Rc (the penalty law's spring force is positive), when the contact nodes are given;
* ``hull_overlap_pairs``, ``hull_overlap_pairs_per_grain``, ``hull_overlap_fraction``,
  ``overlapping_pairs``: the paper's Definition 3, exact (hulls overlap in positive area, grains
  in none; :mod:`perifem.measures.entanglement`);
* ``interlocked_pairs``, ``interlocked_pairs_per_grain``, ``interlock_undetermined_pairs``: the
  hull-overlap candidates that cannot escape each other (:func:`.interlock.interlocked_pairs`);
  ``locked_grains``, ``locked_fraction``, ``locked_undetermined``: grains that cannot escape with
  the grains within Rc and the walls held fixed (:func:`.interlock.locked_grains`); both only for
  piles of at most ``interlock_limit`` grains (None above: the test costs seconds per grain);
* ``packing_fraction_window``, ``packing_fraction_window_error``, ``height_window``,
  ``height_window_error``, ``grain_size``: the bulk fraction two grain sizes below the surface and
  from the walls and the height it gives (:func:`perifem.measures.fraction.windowed_fraction`).

NaN values are returned as None (JSON null).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import shapely

from perifem.measures.contacts import coordination, force_pairs
from perifem.measures.entanglement import entangled_pairs
from perifem.measures.fraction import windowed_fraction
from perifem.measures.interlock import interlocked_pairs, locked_grains

#: Contact radii, as multiples of Rc, at which the coordination is also counted.
SENSITIVITY = (1.1, 1.25)


def pile_measures(polygons: np.ndarray, gap: float, walls: Sequence = (), *,
                  lateral: tuple[float, float] | None = None, floor: float | None = None,
                  nodes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                  interlock_limit: int = 100, pixel: float | None = None, refine: int = 0) -> dict:
    """The measures of the module docstring.

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m).
    gap : float
        Contact radius Rc (m).
    walls : sequence of (point, normal)
        Planar walls (m), normals towards the grains.
    lateral : (left, right), optional
        Lateral limits of the bulk window (m); default: the vertical walls (normals along x) when
        both sides have one, else the grains' extent.
    floor : float, optional
        Floor height (m); default: the highest wall whose normal points up, else the lowest grain.
    nodes : (points, grain, volume), optional
        Contact nodes for ``contacts_carrying_force`` (grain ids as the polygons' indices).
    interlock_limit : int
        Largest pile for which the interlocking measures are computed.
    pixel, refine
        Pixel side (m) and refinements of the escape tests (:func:`.interlock.escape`).
    """
    polygons = np.asarray(polygons, dtype=object)
    n = len(polygons)
    out: dict = {}
    graph = coordination(polygons, gap, walls=walls)
    out.update(contacts=graph.n_contacts, coordination_number=graph.z,
               coordination_number_no_rattlers=graph.z_no_rattlers, rattler_fraction=graph.rattler_fraction,
               wall_contacts=int(graph.wall_contacts.sum()))
    for factor in SENSITIVITY:
        g = coordination(polygons, factor * gap)
        tag = f"rc{round(100 * factor)}"
        out[f"contacts_{tag}"], out[f"coordination_number_{tag}"] = g.n_contacts, g.z
    if nodes is not None:
        fp = force_pairs(*nodes, contact_radius=gap)
        out["contacts_carrying_force"] = fp.n_pairs
        out["coordination_number_force"] = 2 * fp.n_pairs / n if n else float("nan")
    tangle = entangled_pairs(polygons)
    out.update(hull_overlap_pairs=tangle.n_pairs, hull_overlap_pairs_per_grain=tangle.pairs_per_grain,
               hull_overlap_fraction=tangle.fraction, overlapping_pairs=int(len(tangle.overlapping)))
    if n <= interlock_limit:
        lock = interlocked_pairs(polygons, pixel=pixel, refine=refine)
        pile = locked_grains(polygons, gap, walls=walls, pixel=pixel, refine=refine)
        out.update(interlocked_pairs=lock.n_interlocked, interlocked_pairs_per_grain=lock.pairs_per_grain,
                   interlock_undetermined_pairs=lock.n_undetermined, locked_grains=int(pile.locked.sum()),
                   locked_fraction=pile.fraction, locked_undetermined=pile.n_undetermined)
    else:
        out.update(dict.fromkeys(("interlocked_pairs", "interlocked_pairs_per_grain", "interlock_undetermined_pairs",
                                  "locked_grains", "locked_fraction", "locked_undetermined")))
    if n:
        left, right = lateral if lateral is not None else _lateral(polygons, walls)
        base = floor if floor is not None else _floor(polygons, walls)
        w = windowed_fraction(polygons, left, right, base)
        out.update(packing_fraction_window=w.phi, packing_fraction_window_error=w.error, height_window=w.height,
                   height_window_error=w.height_error, grain_size=w.grain_size)
    return {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in out.items()}


def _unit(normal) -> np.ndarray:
    v = np.asarray(normal, float)
    return v / np.linalg.norm(v)


def _lateral(polygons: np.ndarray, walls: Sequence) -> tuple[float, float]:
    """Side walls (normals along +-x) facing each other, else the grains' lateral extent."""
    lefts = [p[0] for p, nrm in walls if _unit(nrm)[0] > 1 - 1e-9]
    rights = [p[0] for p, nrm in walls if _unit(nrm)[0] < -1 + 1e-9]
    if lefts and rights:
        return float(max(lefts)), float(min(rights))
    b = shapely.bounds(polygons)
    return float(b[:, 0].min()), float(b[:, 2].max())


def _floor(polygons: np.ndarray, walls: Sequence) -> float:
    """The highest upward-facing wall, else the lowest point of the grains."""
    floors = [p[1] for p, nrm in walls if _unit(nrm)[1] > 1 - 1e-9]
    return float(max(floors)) if floors else float(shapely.bounds(polygons)[:, 1].min())
