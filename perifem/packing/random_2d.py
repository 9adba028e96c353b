"""Seeded random packings of identical 2D grains in a rectangle (random sequential addition), and
dilute deposition starts of one bulk packing fraction for every shape (:func:`deposition_packing`).

Grains are placed one after another at uniformly random orientations and positions in the
bottom part of the container (its full width, up to a fill height), each accepted only when its
polygon, dilated by half the requested ``gap``, overlaps none already placed and stays inside the
container. Candidates are tested in vectorised batches against a shapely STRtree. The fill height
comes from the requested packing fraction (height = N |D| / (phi W)) or is given directly; a
request that random sequential addition cannot meet (too dense, or grains wider than the box)
is refused with an error that says how far it got, before any simulation work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon


@dataclass(frozen=True)
class Packing2D:
    """A placement of identical grains.

    Attributes
    ----------
    angles : ndarray, shape (n,)
        Rotation of each grain (rad, counter-clockwise, about its reference origin).
    positions : ndarray, shape (n, 2)
        Translation of each grain (m).
    fill_height : float
        Height of the filled region above the container floor (m).
    packing_fraction : float
        Grain area over the filled region's area.
    attempts : int
        Candidates tried in all.
    """

    angles: np.ndarray
    positions: np.ndarray
    fill_height: float
    packing_fraction: float
    attempts: int

    def polygons(self, grain: Polygon) -> np.ndarray:
        """The placed grains as an array of polygons."""
        return place(grain, self.angles, self.positions)

    def write_csv(self, path, size: float) -> None:
        """A placement CSV (header x, y, theta, size; m, rad) for a scene's ``grains.placement``.

        ``size`` is the grains' size in the scene (m): the scale the packed polygon was made at.
        """
        rows = np.column_stack([self.positions, self.angles, np.full(len(self.angles), float(size))])
        np.savetxt(path, rows, delimiter=",", header="x,y,theta,size", comments="", fmt="%.17g")


def place(grain: Polygon, angles: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Rigid copies z + R(angle) D of a polygon, vectorised (array of polygons)."""
    coords = np.asarray(grain.exterior.coords)
    holes = [np.asarray(r.coords) for r in grain.interiors]
    c, s = np.cos(angles), np.sin(angles)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)

    def move(ring):
        return np.einsum("nij,mj->nmi", rot, ring) + positions[:, None, :]

    shells = move(coords)
    if not holes:
        return shapely.polygons(shells)
    moved = [move(h) for h in holes]
    return np.array([Polygon(shells[k], [m[k] for m in moved]) for k in range(len(angles))])


def checked_request(count: int, container: tuple[float, float, float, float], gap: float
                    ) -> tuple[float, float, float, float]:
    """The container as floats after checking what every packing needs (ValueError naming the field)."""
    xmin, ymin, xmax, ymax = map(float, container)
    if count < 1:
        raise ValueError(f"count = {count} must be >= 1")
    if xmax - xmin <= 0 or ymax - ymin <= 0:
        raise ValueError(f"container {container} must have positive extent")
    if not gap >= 0:
        raise ValueError(f"gap = {gap:g} must be >= 0 (m)")
    return xmin, ymin, xmax, ymax


def fill_height(solid_height: float, box_height: float, packing_fraction: float | None, height: float | None,
                count: int) -> float:
    """Height (m) of the filled part of a container: given, from the packing fraction, or the whole box.

    ``solid_height`` is the grains' measure over the container's floor measure (m): the height
    they would fill at packing fraction 1 (ValueError naming the field when it does not fit).
    """
    if packing_fraction is not None and height is not None:
        raise ValueError("give packing_fraction or height, not both")
    if packing_fraction is not None:
        if not 0 < packing_fraction < 1:
            raise ValueError(f"packing_fraction = {packing_fraction:g} is outside its valid range (0, 1)")
        height = solid_height / packing_fraction
    height = box_height if height is None else float(height)
    if not 0 < height <= box_height * (1 + 1e-12):
        raise ValueError(f"fill height {height:.4g} m does not fit the container height {box_height:.4g} m"
                         + (f" (packing_fraction = {packing_fraction:g} with {count} grains needs it;"
                            " raise packing_fraction or enlarge the container)" if packing_fraction else ""))
    return height


def random_packing(grain: Polygon, count: int, container: tuple[float, float, float, float], *,
                   seed: int, packing_fraction: float | None = None, height: float | None = None,
                   gap: float = 0.0, obstacles: list[Polygon] | None = None, batch: int = 64,
                   max_attempts_per_grain: int = 4000) -> Packing2D:
    """Place ``count`` non-overlapping copies of ``grain`` at random in a rectangle.

    Parameters
    ----------
    grain : Polygon
        The grain at its physical size (m), reference origin at its centre.
    count : int
        Number of grains, >= 1.
    container : (xmin, ymin, xmax, ymax)
        Container rectangle (m).
    seed : int
        Seed of numpy's default generator: the same seed gives the same packing.
    packing_fraction : float, optional
        Requested grain area over the filled area, in (0, 1); sets the fill height.
    height : float, optional
        Fill height (m) instead of ``packing_fraction`` (default: the whole container).
    gap : float
        Minimum distance between grains and to the walls (m), e.g. the contact radius, so that
        no contact is active at t = 0.
    obstacles : list of Polygon, optional
        Grains already in the container (m): new grains keep the gap to them too.
    batch : int
        Candidates tested per vectorised batch.
    max_attempts_per_grain : int
        Give up (``ValueError``) after this many rejected candidates for one grain.

    Raises
    ------
    ValueError
        Invalid request, or a packing that random sequential addition cannot reach.
    """
    xmin, ymin, xmax, ymax = checked_request(count, container, gap)
    width, box_height = xmax - xmin, ymax - ymin
    height = fill_height(count * grain.area / width, box_height, packing_fraction, height, count)
    radius = float(np.max(np.hypot(*np.asarray(grain.exterior.coords).T))) + gap
    lo = np.array([xmin + radius, ymin + radius])
    hi = np.array([xmax - radius, ymin + height - radius])
    if np.any(hi < lo):
        raise ValueError(f"a grain of outer radius {radius:.4g} m (with gap) does not fit the "
                         f"{width:.4g} m x {height:.4g} m fill region")
    rng = np.random.default_rng(seed)
    body = grain.buffer(gap / 2, quad_segs=4) if gap > 0 else grain
    placed: list[Polygon] = [o.buffer(gap / 2, quad_segs=4) if gap > 0 else o for o in obstacles or []]
    angles, positions = np.empty(count), np.empty((count, 2))
    attempts = 0
    for k in range(count):
        tree = shapely.STRtree(placed) if placed else None
        for _ in range(0, max_attempts_per_grain, batch):
            a = rng.uniform(0.0, 2 * np.pi, batch)
            z = lo + (hi - lo) * rng.random((batch, 2))
            cand = place(body, a, z)
            attempts += batch
            ok = np.ones(batch, dtype=bool)
            if tree is not None:
                hits = tree.query(cand, predicate="intersects")
                ok[hits[0]] = False
            if ok.any():
                j = int(np.argmax(ok))
                angles[k], positions[k] = a[j], z[j]
                placed.append(cand[j])
                break
        else:
            reached = k * grain.area / (width * height)
            raise ValueError(
                f"random packing: placed only {k} of {count} grains (packing fraction {reached:.3f} of the "
                f"requested {count * grain.area / (width * height):.3f}) after {max_attempts_per_grain} "
                "attempts for the next one; lower packing_fraction, raise height or enlarge the container")
    return Packing2D(angles, positions, height, count * grain.area / (width * height), attempts)


def bulk_fraction(polygons: np.ndarray, window: tuple[float, float, float, float]) -> float:
    """Area fraction of the (non-overlapping) polygons inside a rectangular window."""
    x0, y0, x1, y1 = window
    return float(shapely.area(shapely.clip_by_rect(polygons, x0, y0, x1, y1)).sum() / ((x1 - x0) * (y1 - y0)))


def deposition_packing(grain: Polygon, count: int, container: tuple[float, float, float, float], *,
                       packing_fraction: float, seed: int, gap: float = 0.0,
                       obstacles: list[Polygon] | None = None, batch: int = 64,
                       max_attempts_per_grain: int = 4000) -> Packing2D:
    """A dilute random start whose bulk packing fraction is ``packing_fraction`` for any shape.

    Random sequential addition (:func:`random_packing`) with the grain centres drawn uniformly in
    the box ``[xmin + r, xmax - r] x [ymin + r, ymin + r + H]`` (r: the grain's outer radius plus
    the gap). With H = N |D| / (phi (W - 2 r)) the grains' area per unit area of the region their
    centres fill is phi, so a window inside it (at least r from its edges: the bulk window
    ``[xmin + 2 r, xmax - 2 r] x [ymin + 2 r, ymin + H]``) would hold the fraction phi, whatever
    the ratio of the grain's area to its outer radius. Rejecting overlapping candidates raises
    the density near the region's edges, where a candidate has fewer neighbours, and lowers it in
    the bulk, by more for grains of larger excluded area (crosses at phi = 0.15: 8 %); so a first
    draw measures the bulk fraction phi_1 and the start is drawn again with H phi_1 / phi (where
    that height cannot hold the grains, as in a narrow box of few grains, it is raised by 5 % at a
    time, and the first draw is kept once it reaches H). (The
    fraction over the whole fill height, :attr:`Packing2D.packing_fraction`, counts the empty rims
    near the walls and is lower by a shape-dependent amount; a lattice start's spacing follows the
    outer radius, so its fraction does too.)

    Parameters
    ----------
    grain, count, container, seed, gap, obstacles, batch, max_attempts_per_grain
        As in :func:`random_packing`.
    packing_fraction : float
        Bulk area fraction phi0, in (0, 1); dilute (~0.1-0.3) for a deposition start.

    Raises
    ------
    ValueError
        As :func:`random_packing`, and when the fill region does not fit the container.
    """
    xmin, ymin, xmax, ymax = checked_request(count, container, gap)
    if not 0 < packing_fraction < 1:
        raise ValueError(f"packing_fraction = {packing_fraction:g} is outside its valid range (0, 1)")
    radius = float(np.max(np.hypot(*np.asarray(grain.exterior.coords).T))) + gap
    inner = xmax - xmin - 2 * radius
    if inner <= 4 * radius:
        raise ValueError(f"the container width {xmax - xmin:.4g} m holds no bulk for grains of outer radius "
                         f"{radius:.4g} m (with gap): it needs more than {6 * radius:.4g} m")
    centres = count * grain.area / (packing_fraction * inner)

    def draw(h: float) -> Packing2D:
        return random_packing(grain, count, container, seed=seed, height=h + 2 * radius, gap=gap,
                              obstacles=obstacles, batch=batch, max_attempts_per_grain=max_attempts_per_grain)

    first = draw(centres)
    if centres <= 2 * radius:  # too few grains for a bulk window: no correction
        return first
    phi = bulk_fraction(first.polygons(grain), (xmin + 2 * radius, ymin + 2 * radius, xmax - 2 * radius,
                                                ymin + centres))
    if not phi > 0:
        return first
    h = centres * phi / packing_fraction
    while True:  # a narrow box may not hold the grains in the corrected height: raise it 5% at a time
        try:
            return draw(h)
        except ValueError:
            if h >= centres:
                return first
            h = min(1.05 * h, centres)
