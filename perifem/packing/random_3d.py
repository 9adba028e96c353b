"""Seeded random packings of identical 3D grains in a box (random sequential addition).

Grains are placed one after another at orientations drawn uniformly on SO(3) (Shoemake's
quaternions) and centres drawn uniformly in the bottom part of the container (its full width and
depth, up to a fill height), each accepted only when the exact distance between its tetrahedral
mesh and every grain already placed (:func:`perifem.mesh.surface_3d.clearance`) is at least
``gap`` and its circumscribed sphere, widened by ``gap``, stays inside the box. The fill height
comes from the requested packing fraction (height = N |D| / (phi W L)) or is given directly; a
request that random sequential addition cannot meet is refused with an error that says how far
it got, before any simulation work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perifem.mesh.surface_3d import Placed, Solid, clearance, uniform_rotations
from perifem.packing.random_2d import fill_height

Box = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class Packing3D:
    """A placement of identical 3D grains.

    Attributes
    ----------
    rotations : ndarray, shape (n, 3, 3)
        Rotation of each grain about its reference origin.
    positions : ndarray, shape (n, 3)
        Translation of each grain (m).
    fill_height : float
        Height of the filled region above the container floor (m).
    packing_fraction : float
        Grain volume over the filled region's volume.
    attempts : int
        Candidates (or lattice nodes) examined in all.
    """

    rotations: np.ndarray
    positions: np.ndarray
    fill_height: float
    packing_fraction: float
    attempts: int

    def placed(self, grain: Solid) -> list[Placed]:
        """The placed grains."""
        return [Placed(grain, r, t) for r, t in zip(self.rotations, self.positions)]


def checked_box(count: int, container: Box, gap: float) -> Box:
    """The container as floats after checking what every 3D packing needs (ValueError naming the field)."""
    box = tuple(map(float, container))
    if len(box) != 6:
        raise ValueError(f"container {container} must be [xmin, ymin, zmin, xmax, ymax, zmax]")
    if count < 1:
        raise ValueError(f"count = {count} must be >= 1")
    if any(box[d + 3] - box[d] <= 0 for d in range(3)):
        raise ValueError(f"container {container} must have positive extent")
    if not gap >= 0:
        raise ValueError(f"gap = {gap:g} must be >= 0 (m)")
    return box  # type: ignore[return-value]


class Neighbours:
    """Grains already in the container, and the exact gap test of a new one against them."""

    def __init__(self, grains: list[Placed], gap: float) -> None:
        self.grains = list(grains)
        self.gap = gap
        self.cutoff = gap if gap > 0 else 1e-9 * max([g.radius for g in grains] + [1.0])

    def add(self, grain: Placed) -> None:
        """Put ``grain`` in the container."""
        self.grains.append(grain)

    def near(self, grain: Placed, reach: float) -> list[Placed]:
        """Grains whose circumscribed spheres come within ``reach`` of ``grain``'s."""
        if not self.grains:
            return []
        centres = np.array([g.centre for g in self.grains])
        radii = np.array([g.radius for g in self.grains])
        close = np.linalg.norm(centres - grain.centre, axis=1) < radii + grain.radius + reach
        return [self.grains[k] for k in np.flatnonzero(close)]

    def margin(self, grain: Placed, reach: float) -> float:
        """Distance of ``grain`` to the nearest grain minus the gap (m), capped at ``reach``; < 0: too close."""
        cutoff = self.gap + reach
        d = min((clearance(grain, g, cutoff) for g in self.near(grain, cutoff)), default=cutoff)
        return d - self.gap if d > 0 else -np.inf

    def free(self, grain: Placed) -> bool:
        """Whether ``grain`` keeps the gap to every grain (and, with no gap, does not touch one)."""
        cutoff = self.cutoff
        return all(clearance(grain, g, cutoff) >= cutoff for g in self.near(grain, cutoff))


def random_packing_3d(grain: Solid, count: int, container: Box, *, seed: int,
                      packing_fraction: float | None = None, height: float | None = None, gap: float = 0.0,
                      obstacles: list[Placed] | None = None, batch: int = 16,
                      max_attempts_per_grain: int = 2000) -> Packing3D:
    """Place ``count`` non-overlapping copies of ``grain`` at random in a box.

    Parameters
    ----------
    grain : Solid
        The grain's tetrahedral mesh at its physical size (m), reference origin at its centre.
    count : int
        Number of grains, >= 1.
    container : (xmin, ymin, zmin, xmax, ymax, zmax)
        Container box (m); gravity along -z.
    seed : int
        Seed of numpy's default generator: the same seed gives the same packing.
    packing_fraction : float, optional
        Requested grain volume over the filled volume, in (0, 1); sets the fill height.
    height : float, optional
        Fill height (m) instead of ``packing_fraction`` (default: the whole container).
    gap : float
        Minimum distance between grains and to the walls (m), e.g. the contact radius.
    obstacles : list of Placed, optional
        Grains already in the container: new grains keep the gap to them too.
    batch : int
        Candidates drawn at a time.
    max_attempts_per_grain : int
        Give up (``ValueError``) after this many rejected candidates for one grain.

    Raises
    ------
    ValueError
        Invalid request, or a packing that random sequential addition cannot reach.
    """
    x0, y0, z0, x1, y1, z1 = checked_box(count, container, gap)
    area = (x1 - x0) * (y1 - y0)
    height = fill_height(count * grain.volume / area, z1 - z0, packing_fraction, height, count)
    radius = grain.radius + gap
    lo = np.array([x0, y0, z0]) + radius
    hi = np.array([x1 - radius, y1 - radius, z0 + height - radius])
    if np.any(hi < lo):
        raise ValueError(f"a grain of outer radius {radius:.4g} m (with gap) does not fit the "
                         f"{x1 - x0:.4g} m x {y1 - y0:.4g} m x {height:.4g} m fill region")
    rng = np.random.default_rng(seed)
    others = Neighbours(obstacles or [], gap)
    rotations, positions = np.empty((count, 3, 3)), np.empty((count, 3))
    attempts = 0
    for k in range(count):
        for _ in range(0, max_attempts_per_grain, batch):
            rot = uniform_rotations(rng, batch)
            pos = lo + (hi - lo) * rng.random((batch, 3))
            found = None
            for r, t in zip(rot, pos):
                attempts += 1
                cand = Placed(grain, r, t)
                if others.free(cand):
                    found = cand
                    break
            if found is not None:
                rotations[k], positions[k] = found.rotation, found.translation
                others.add(found)
                break
        else:
            volume = area * height
            raise ValueError(
                f"random packing: placed only {k} of {count} grains (packing fraction {k * grain.volume / volume:.3f} "
                f"of the requested {count * grain.volume / volume:.3f}) after {max_attempts_per_grain} attempts for "
                "the next one; lower packing_fraction, raise height or enlarge the container")
    return Packing3D(rotations, positions, height, count * grain.volume / (area * height), attempts)
