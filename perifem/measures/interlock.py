r"""Kinematic interlocking: can a grain escape to infinity from where it is, others held fixed?

A grain B placed among fixed obstacles O (one other grain, or the union of its neighbours and
walls) has the configuration space (x, y, theta) of rigid motions of B about its centroid; the
free set is where B meets O in zero area. B is **interlocked** when its current placement lies
outside the component of the free set that reaches infinity: no continuous free motion takes it
away, whatever the path (translations and rotations together).

Pairs: grains i, j are interlocked when j cannot escape from i with i fixed (relative motion, so
the choice of the moving grain does not matter). Pairs whose convex hulls do not overlap are never
interlocked (a line separates them; translating along its normal frees them), so only hull-overlap
pairs are tested.

Grains in a pile: a grain is **locked into the pile** when it cannot escape with every neighbour
held fixed: the obstacle is the union of the grains within ``reach`` of its outline and the walls
(half-planes) within the same neighbourhood; a grain that can only leave by pushing a neighbour
is locked. The verdicts below apply to pairs and to grains in a pile alike.

Method
------
**Free** (exact): a straight translation takes the grain away. For each of ``directions`` unit
vectors u the region swept by the grain translated along u past the obstacles' bounds is the
grain and the parallelograms swept by its edges facing u (a translated point leaves the grain
through such an edge); when no parallelogram's interior meets the obstacles' (DE-9IM; touching
and sliding allowed) the translation is an escape.

**Interlocked** (certified): the reachable-accessibility cells of
:mod:`perifem.accessibility.reachable`. Pixels of side ``h`` about the grain's centroid, rotation
slabs of width ``dt`` centred on ``j dt`` (slab 0 holds the current angle), slab slack
``e = 2 rho sin(dt / 4)`` (rho: the grain's largest distance from its centroid). A translation
cell of a slab is possibly free when no obstacle pixel centre (interior) lies under the grain
eroded by ``e`` and by the half-pixel quantization (``K_pt``): every placement of a cell failing
this overlaps O. Cells that touch (26-connectivity, theta periodic) are joined. Translations are
looked at within a window of half-side ``window`` (m) about the current placement, and the cells
outside it count as an escape; the obstacles are exact there (cut to the disk the grain can reach
from the window). The grain is interlocked when the current placement's cell (taken as free: the
grain is there) is not joined to the outside of the window through possibly-free cells: any free
path away would cross such a chain, so the grain cannot even move ``window`` away.

**Free** (exact, along a motion): when the current cell is joined to the outside, the widest
chain of possibly-free cells from it to the window's frame (:func:`.motion.widest_path`) gives
configurations (cell centres: translations and rotations together); the motion through them is
checked exactly with shapely distances and the displacement bound of each segment
(:func:`.motion.free_motion`), up to one of a few configurations along it (before the first that
overlaps the obstacles) from which a straight translation escapes. A chain of possibly-free
cells alone proves nothing; the checked motion does, and :attr:`Escape.motion` holds it.

**Undetermined**: none of these, at the finest pixel tried (:func:`escape` starts coarse and
halves the pixel up to ``refine`` times): the cells leak through passages narrower than their
slack and no chain through them is a free motion.

**Overlapping**: the grain overlaps the obstacles in positive area where it is (no verdict).

``clearance`` (m) erodes the moving grain before the test: contact penetration, or gaps narrower
than the contact radius that no simulated grain would pass, can be absorbed or kept by it.
Cost per test: the sweeps (a parallelogram per front edge and direction), then per slab one
rasterization of the grain (on its own small grid) and one FFT correlation on a grid of side
about 2 (window sqrt(2) + 2 rho) / h; per open level a widest-chain search (a breadth-first
search per halving of the clearance bracket), up to 4 straight sweeps along the chain and the
exact check of the motion (a shapely distance per configuration and split).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import signal
from shapely.geometry.base import BaseGeometry

from perifem.accessibility.fft import default_slabs
from perifem.accessibility.raster import PixelGrid, offset_pair, rasterize, rotate, rotation_radius
from perifem.accessibility.reachable import connected_to_boundary
from perifem.measures.motion import free_motion, place, widest_path
from perifem.measures.pairs import query_pairs

VERDICTS = ("free", "interlocked", "undetermined", "overlapping")


@dataclass(frozen=True)
class Escape:
    """Outcome of one escape test.

    Attributes
    ----------
    verdict : {"free", "interlocked", "undetermined", "overlapping"}
    pixel : float
        Pixel side (m) of the deciding (finest) grid.
    slabs : int
        Rotation slabs over a full turn.
    motion : ndarray, shape (k, 3), optional
        A free escape found on the cells: configurations (x, y, theta) (m, m, rad) of the grain's
        centroid relative to its current placement, joined by straight segments and checked
        exactly (:func:`perifem.measures.motion.free_motion`), after which a straight translation
        takes it away. None for the other verdicts and for straight escapes from where it is.
    """

    verdict: str
    pixel: float
    slabs: int
    motion: np.ndarray | None = None

    @property
    def interlocked(self) -> bool:
        """Certainly interlocked."""
        return self.verdict == "interlocked"


def escape(body: BaseGeometry, obstacles: BaseGeometry, *, pixel: float | None = None, refine: int = 2,
           slabs: int | None = None, clearance: float = 0.0, window: float | None = None,
           directions: int = 72) -> Escape:
    """Whether ``body`` can move away from ``obstacles`` without overlapping them (module docstring).

    Parameters
    ----------
    body : shapely Polygon
        The moving grain where it is (m); it rotates about its centroid.
    obstacles : shapely geometry
        Fixed obstacles (m), e.g. another grain or a union of neighbours; bounded.
    pixel : float, optional
        Starting pixel side (m); default the body's rotation radius / 12.
    refine : int
        Halvings of the pixel tried while the verdict is undetermined (>= 0).
    slabs : int, optional
        Rotation slabs over a full turn (default: slab slack at most one pixel).
    clearance : float
        Erosion of the moving grain (m, >= 0), e.g. to absorb contact penetration.
    window : float, optional
        Half-side (m) of the translation window of the interlocking test (default: the rotation
        radius; a cage larger than the window is not found).
    directions : int
        Straight escape directions tried (>= 1), evenly spaced over a turn.

    Returns
    -------
    Escape
    """
    if not clearance >= 0:
        raise ValueError(f"clearance = {clearance!r} must be >= 0 (m)")
    if refine < 0:
        raise ValueError(f"refine = {refine} must be >= 0")
    if directions < 1:
        raise ValueError(f"directions = {directions} must be >= 1")
    if body.is_empty or not body.area > 0:
        raise ValueError("body: the moving grain must have positive area")
    c = body.centroid
    moving = shapely.affinity.translate(body, -c.x, -c.y)
    if clearance > 0:
        moving = offset_pair(moving, clearance)[0]
        if moving.is_empty:
            raise ValueError(f"clearance = {clearance:g} m erodes the whole grain")
    fixed = shapely.affinity.translate(obstacles, -c.x, -c.y)
    rho = rotation_radius(moving)
    h = rho / 12 if pixel is None else float(pixel)
    if not h > 0:
        raise ValueError(f"pixel = {pixel!r} must be > 0 (m)")
    w = rho if window is None else float(window)
    if not w > 0:
        raise ValueError(f"window = {window!r} must be > 0 (m)")
    if fixed.is_empty:
        return Escape("free", h, 0)
    if shapely.area(shapely.intersection(moving, fixed)) > 1e-9 * moving.area:
        return Escape("overlapping", h, 0)
    if translation_escapes(moving, fixed, directions):
        return Escape("free", h, 0)
    for k in range(refine + 1):
        cells = _cells(moving, fixed, h / 2**k, slabs, w)
        if not cells.open:
            return Escape("interlocked", cells.h, cells.slabs)
        motion = _escape_motion(moving, fixed, cells, directions)
        if motion is not None:
            return Escape("free", cells.h, cells.slabs, motion)
    return Escape("undetermined", cells.h, cells.slabs)


def translation_escapes(body: BaseGeometry, obstacles: BaseGeometry, directions: int = 72) -> bool:
    """Whether one of ``directions`` straight translations takes ``body`` clear of ``obstacles``.

    The swept region of each direction (module docstring) meets the obstacles in zero area: no
    swept parallelogram's interior meets theirs (DE-9IM), so touching and sliding are allowed.
    """
    body = shapely.orient_polygons(body)  # exterior counter-clockwise, holes clockwise: solid on the left
    rings = [np.asarray(r.coords) for p in shapely.get_parts(body) for r in (p.exterior, *p.interiors)]
    start = np.concatenate([r[:-1] for r in rings])
    stop = np.concatenate([r[1:] for r in rings])
    ob = shapely.bounds(obstacles)
    span = float(np.hypot(ob[2] - ob[0], ob[3] - ob[1]) + 2 * rotation_radius(body)
                 + np.hypot(*(0.5 * (ob[:2] + ob[2:]))))
    shapely.prepare(obstacles)
    edge = stop - start
    for a in np.arange(directions) * (2 * np.pi / directions):
        u = span * np.array([np.cos(a), np.sin(a)])
        # a translated point leaves the grain through an edge facing u, so the grain and the
        # parallelograms of those edges hold the whole swept region
        front = edge[:, 0] * u[1] - edge[:, 1] * u[0] < 0
        s0, s1 = start[front], stop[front]
        quads = shapely.polygons(np.stack([s0, s1, s1 + u, s0 + u, s0], axis=1))
        near = quads[shapely.intersects(obstacles, quads)]
        if not shapely.relate_pattern(near, obstacles, "T********").any():  # interiors never meet
            return True
    return False


@dataclass(frozen=True)
class _Cells:
    """Possibly-free cells of one pixel grid about the grain's current placement."""

    free: np.ndarray  # (slabs, m, m) bool, a free frame of two cells around the window
    open: bool  # the current placement's cell joins the frame
    h: float
    slabs: int

    @property
    def here(self) -> tuple[int, int, int]:
        return 0, self.free.shape[1] // 2, self.free.shape[2] // 2

    def configurations(self, cells: np.ndarray) -> np.ndarray:
        """(x, y, theta) of the centres of a chain of cells (slab, y, x), theta unwrapped along it."""
        c = self.free.shape[1] // 2
        slab = np.cumsum(np.concatenate([[0], (np.diff(cells[:, 0]) + self.slabs // 2) % self.slabs
                                         - self.slabs // 2]))
        return np.column_stack([(cells[:, 2] - c) * self.h, (cells[:, 1] - c) * self.h,
                                slab * (2 * math.pi / self.slabs)])


def _cells(moving: BaseGeometry, fixed: BaseGeometry, h: float, slabs: int | None, window: float) -> _Cells:
    """The possibly-free cells on one pixel grid (grain about the origin; module docstring)."""
    rho = rotation_radius(moving)
    S = int(slabs) if slabs else default_slabs(rho, h)
    dt = 2 * math.pi / S
    slack = 2.0 * rho * math.sin(dt / 4.0)
    kw = int(math.ceil(window / h))
    reach = kw * h * math.sqrt(2) + rho + slack + 2 * h  # what the grain can touch from the window
    disk = shapely.Point(0, 0).buffer(reach / math.cos(math.pi / 64), quad_segs=16)  # holds the disk of `reach`
    local = shapely.intersection(fixed, disk)
    copy_grid = PixelGrid(h, int(math.ceil((rho + slack) / h)) + 2)
    grid = PixelGrid(h, max(int(math.ceil(reach / math.cos(math.pi / 64) / h)) + 2, copy_grid.M + kw))
    obstacle = rasterize(local, grid, kinds=("centre",))["centre"].astype(float)
    cut = slice(grid.M - copy_grid.M - kw, grid.M + copy_grid.M + kw + 1)
    obstacle = obstacle[cut, cut]
    eroded = offset_pair(moving, slack)[0]
    free = np.ones((S, 2 * kw + 5, 2 * kw + 5), dtype=bool)  # a free frame around the window
    for j in range(S):
        copy = rasterize(rotate(eroded, j * dt), copy_grid, kinds=("inner",))["inner"].astype(float)
        # overlap[k] = sum_a obstacle[a] copy[a - k] for the window's translations k
        free[j, 2:-2, 2:-2] = signal.fftconvolve(obstacle, copy[::-1, ::-1], mode="valid") < 0.5
    here = kw + 2
    free[0, here, here] = True
    return _Cells(free, bool(connected_to_boundary(free)[0, here, here]), h, S)


def _escape_motion(moving: BaseGeometry, fixed: BaseGeometry, cells: _Cells, directions: int) -> np.ndarray | None:
    """A certified escape: a widest chain of possibly-free cells, checked exactly
    (:func:`.motion.free_motion`) up to the farthest of up to 4 of its configurations, before the
    first one that overlaps the obstacles, from which a straight translation escapes
    (:func:`translation_escapes`); its configurations, or None."""
    rho = rotation_radius(moving)
    chain = widest_path(cells.free, cells.here, (rho * 2 * math.pi / cells.slabs, cells.h, cells.h))
    if chain is None:
        return None
    q = cells.configurations(chain)
    placed = place(moving, q)
    shapely.prepare(fixed)
    clear = np.flatnonzero(shapely.distance(placed, fixed) <= 0)
    last = (clear[0] if len(clear) else len(q)) - 1  # the chain's placements are free up to here
    if last < 1:
        return None
    for k in np.unique(np.linspace(1, last, min(last, 4)).round().astype(int))[::-1]:
        if translation_escapes(placed[k], fixed, directions):
            return q[:k + 1] if free_motion(moving, fixed, q[:k + 1], rho) else None
    return None


@dataclass(frozen=True)
class Interlocking:
    """Kinematically interlocked pairs among n grains.

    Attributes
    ----------
    pairs : ndarray of int, shape (m, 2)
        Tested pairs (i < j): those whose convex hulls overlap in positive area.
    verdict : ndarray of str, shape (m,)
        Per tested pair, one of :data:`VERDICTS`.
    n_grains : int
    """

    pairs: np.ndarray
    verdict: np.ndarray
    n_grains: int

    @property
    def interlocked(self) -> np.ndarray:
        """The interlocked pairs, shape (k, 2)."""
        return self.pairs[self.verdict == "interlocked"]

    @property
    def n_interlocked(self) -> int:
        return int(np.count_nonzero(self.verdict == "interlocked"))

    @property
    def n_undetermined(self) -> int:
        return int(np.count_nonzero(self.verdict == "undetermined"))

    @property
    def pairs_per_grain(self) -> float:
        """Interlocked pairs per grain (nan without grains)."""
        return self.n_interlocked / self.n_grains if self.n_grains else float("nan")


def interlocked_pairs(polygons: np.ndarray, *, pixel: float | None = None, refine: int = 2,
                      clearance: float = 0.0) -> Interlocking:
    """Escape test (:func:`escape`) of every pair of grains whose convex hulls overlap.

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m).
    pixel, refine, clearance
        As in :func:`escape` (the second grain of each pair moves).

    Returns
    -------
    Interlocking
    """
    polygons = np.asarray(polygons, dtype=object)
    hulls = shapely.convex_hull(polygons)
    cand = query_pairs(hulls, "intersects")
    if len(cand):
        keep = shapely.area(shapely.intersection(hulls[cand[:, 0]], hulls[cand[:, 1]])) > 0
        cand = cand[keep]
    verdict = np.array([escape(polygons[j], polygons[i], pixel=pixel, refine=refine, clearance=clearance).verdict
                        for i, j in cand], dtype="<U12")
    return Interlocking(cand, verdict.reshape(len(cand)), len(polygons))


@dataclass(frozen=True)
class PileLocking:
    """Grains locked into their pile (no escape with the neighbours held fixed).

    Attributes
    ----------
    verdict : ndarray of str, shape (n,)
        Per grain, one of :data:`VERDICTS` ("interlocked" = locked).
    neighbours : ndarray of int, shape (n,)
        Grains in each grain's obstacle set.
    """

    verdict: np.ndarray
    neighbours: np.ndarray

    @property
    def locked(self) -> np.ndarray:
        """Boolean mask of the locked grains."""
        return self.verdict == "interlocked"

    @property
    def fraction(self) -> float:
        """Fraction of the grains that are locked (nan without grains)."""
        return float(np.mean(self.locked)) if len(self.verdict) else float("nan")

    @property
    def n_undetermined(self) -> int:
        return int(np.count_nonzero(self.verdict == "undetermined"))


def half_plane(point, normal, extent: BaseGeometry) -> BaseGeometry:
    """The solid side of a wall (the side its normal points away from), clipped to ``extent``'s box.

    Parameters
    ----------
    point, normal : (2,) array-like
        A point on the wall (m) and its normal towards the grains.
    extent : shapely geometry
        Region of interest (m); the wall is cut to a square holding its bounds, grown by its size.
    """
    p, n = np.asarray(point, float), np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    x0, y0, x1, y1 = shapely.bounds(extent)
    big = 2 * max(x1 - x0, y1 - y0) + np.abs(np.array([x0, y0, x1, y1]) - np.tile(p, 2)).max()
    t = np.array([-n[1], n[0]])
    corners = [p + big * t, p + big * t - big * n, p - big * t - big * n, p - big * t]
    return shapely.clip_by_rect(shapely.Polygon(corners), x0, y0, x1, y1)


def locked_grains(polygons: np.ndarray, reach: float, *, walls=(), pixel: float | None = None,
                  refine: int = 2, clearance: float = 0.0) -> PileLocking:
    """Escape test of every grain against the union of its neighbours and the walls near it.

    Parameters
    ----------
    polygons : ndarray of shapely geometries, shape (n,)
        Placed grain outlines (m).
    reach : float
        Neighbours are the grains whose outlines come within ``reach`` of the grain's (m, >= 0;
        e.g. the contact radius: the grains touching it).
    walls : sequence of (point, normal)
        Planar walls (m), normals towards the grains; each is an obstacle where it lies within
        ``2 * reach`` plus the grain's diameter of the grain (see :func:`half_plane`).
    pixel, refine, clearance
        As in :func:`escape`. For settled piles ``clearance = 0``: the contact law keeps the
        outlines of resting neighbours 0.85-1 contact radius apart, so there is no penetration to
        absorb, and an erosion would open gaps that no simulated grain passes.

    Returns
    -------
    PileLocking
    """
    if not reach >= 0:
        raise ValueError(f"reach = {reach!r} must be >= 0 (m)")
    polygons = np.asarray(polygons, dtype=object)
    n = len(polygons)
    pairs = query_pairs(polygons, "dwithin", distance=float(reach))
    verdict = np.empty(n, dtype="<U12")
    count = np.zeros(n, dtype=np.int64)
    for k in range(n):
        mine = np.concatenate([pairs[pairs[:, 0] == k, 1], pairs[pairs[:, 1] == k, 0]])
        count[k] = len(mine)
        parts = list(polygons[mine])
        if len(walls):
            zone = polygons[k].buffer(2 * reach + 2 * rotation_radius(
                shapely.affinity.translate(polygons[k], -polygons[k].centroid.x, -polygons[k].centroid.y)))
            for point, normal in walls:
                wall = half_plane(point, normal, zone)
                if wall.area > 0:
                    parts.append(wall)
        obstacle = shapely.union_all(parts) if parts else shapely.Polygon()
        verdict[k] = escape(polygons[k], obstacle, pixel=pixel, refine=refine, clearance=clearance).verdict
    return PileLocking(verdict, count)
