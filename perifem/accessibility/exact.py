"""Exact per-rotation accessibility of a polygonal grain.

For a rotation R (angle theta) and the grain D with convex hull H:

1. colliding translations ``C_R = D ⊕ (−R D)`` (exact, :func:`.minkowski.minkowski_sum`),
   clipped to ``G = hull(T) ⊕ (−R H)``, where T is the target region (see below): only
   translations z with ``z + R D`` meeting T can cover a point of T;
2. free translations ``F_R = G ∖ C_R`` (regularized: touching placements on ∂C_R are kept,
   zero-width free channels and isolated exact fits are dropped, see below);
3. covered set ``Acc_R ∩ T = (F_R ⊕ R D) ∩ T`` (:func:`.minkowski.minkowski_sum_free`; edges of
   F_R on ∂G are skipped: a placement there touches hull(T) from outside, so it covers no point
   of the interior of T).

``Acc = ∪_R Acc_R``; ``A = |Acc ∩ H| / |H|`` (from the union), and ``I = |Ι| / |H|`` from the
inaccessible region Ι itself, maintained as ``Ι ← Ι ∖ Acc_R`` starting from ``H ∖ D``. Since
everything outside the current Ι is already accessible, later rotations use ``T = Ι`` (the
union stays exact and the clip regions shrink as Ι does); rotations whose coverage field is
wanted use ``T = H ∖ D``.

Touching
    Overlap means an intersection of positive area: placements touching D (z on ∂C_R) are free.
    A free set of zero width (a copy that fits only along a line or at a single translation, an
    exact sliding fit) is dropped: its covered area counts as inaccessible. Such fits have zero
    measure in configuration space (c(p) = 0 for them too), and floating point cannot decide
    them (rounding opens or closes them depending on the angle), so the free set is opened by a
    disk of radius ``CHANNEL * size`` (1e-9): channels narrower than that are removed
    deterministically (:func:`open_free_set`). Exact fits are parameter thresholds (e.g. the
    cross at hook = 2 (arm − width), where an arm slides exactly between two caps).

Rotation sampling, symmetry and critical angles
    A grain with cyclic symmetry of order k (``R_{2pi/k} D = D``, checked) has
    ``Acc_R(theta + 2pi/k) = Acc_R(theta)``, so rotations in ``[0, 2pi/k)`` suffice; k = 0
    (continuous symmetry, a disk) needs only theta = 0. The uniform grid is always supplemented by
    the *critical angles* ``theta = angle(e_i) − angle(e_j) + pi (mod 2pi/k)`` where a straight edge
    of the copy is anti-parallel to a straight edge of D (exact sliding contacts, which a uniform
    grid misses and which move A more than the step does). Arc-rich polygons would give one
    critical angle per pair of arc segments (artefacts of the polygonal arcs): an edge counts as
    *straight* unless the turning angles at both of its ends are in (0, ``arc_turn``) (default 20
    degrees, i.e. an arc of >= 18 segments per turn); the angles are clustered within 1e-9 rad.

Error bracket
    A finite set of rotations can only miss covered points, so I decreases monotonically under
    nested refinement and the computed I (at step h) is an upper bound of the polygon's true I
    (up to floating point). The grid at step 2h (every other uniform rotation, plus the critical
    angles) is evaluated first at no extra cost; assuming first-order convergence in the step
    (corner-shaped covers leave O(h)-deep notches), the lower end is the Richardson
    extrapolation ``max(0, 2 I_h − I_2h)``. So ``inaccessibility_bracket = (2 I_h − I_2h, I_h)``
    brackets the polygon's I for the rotation error only; :func:`accessibility_family` widens it
    by the arc-resolution effect. With ``tol`` the step is halved until ``I_2h − I_h <= tol``.
    The upper end is a bound (for the polygon); the lower end is an estimate resting on the
    first-order assumption, not a certificate (the FFT method's bracket is the certified one).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from perifem.accessibility.minkowski import (Decomposed, as_areal, convex_sum, minkowski_free,
                                             minkowski_sum_free, polygon_parts, robust)
from perifem.accessibility.result import AccessibilityResult

TWO_PI = 2.0 * math.pi
DEFAULT_ROTATIONS = 72
"""Uniform rotation samples per full turn (5 degrees), before symmetry reduction."""
ARC_TURN = math.radians(20.0)
CHANNEL = 1e-9
"""Free channels narrower than this (relative to the grain size) are dropped (module doc)."""
SLIVER = 1e-14
"""Inaccessible parts of area below this (relative to size^2) are round-off and dropped."""


def open_free_set(free: BaseGeometry, eps: float) -> BaseGeometry:
    """Morphological opening of the free set by a disk of radius ``eps`` (chamfered joins;
    GEOS mitre-joined negative buffers were seen to drop whole components).

    Exact sliding fits give free channels of zero width, which rounding turns into channels
    of width ~1e-16 or removes, depending on the angle (e.g. theta = pi/2 is not exact in
    floating point). Dropping every channel narrower than ``eps`` makes the result
    independent of that noise; corners move by O(eps), areas by O(eps * perimeter).
    """
    free = as_areal(free)
    if free.is_empty:
        return free
    return as_areal(free.buffer(-eps, quad_segs=1).buffer(eps, quad_segs=1))


def validate_polygon(geom: Any) -> Polygon:
    """Return ``geom`` as a valid polygon of positive area or raise a clear ``ValueError``.

    Empty, invalid (e.g. self-intersecting), multi-part and zero-area inputs are rejected.
    """
    if not isinstance(geom, BaseGeometry):
        raise ValueError(f"grain must be a shapely Polygon, got {type(geom).__name__}")
    if geom.is_empty:
        raise ValueError("grain polygon is empty")
    if isinstance(geom, MultiPolygon):
        if len(geom.geoms) != 1:
            raise ValueError(f"grain is a MultiPolygon of {len(geom.geoms)} parts; "
                             "a grain must be one connected Polygon")
        geom = geom.geoms[0]
    if not isinstance(geom, Polygon):
        raise ValueError(f"grain must be a Polygon, got {geom.geom_type}")
    if not geom.is_valid:
        raise ValueError(f"grain polygon is invalid: {shapely.is_valid_reason(geom)}")
    if not geom.area > 1e-14 * max(1.0, geom.length) ** 2:
        raise ValueError("grain polygon has zero area")
    return geom


def straight_edge_angles(poly: Polygon, arc_turn: float = ARC_TURN) -> np.ndarray:
    """Directions (rad) of the straight edges of ``poly`` (see the module doc for the rule)."""
    angles = []
    for ring in [poly.exterior, *poly.interiors]:
        xy = np.asarray(ring.coords)[:-1]
        d = np.roll(xy, -1, axis=0) - xy
        ang = np.arctan2(d[:, 1], d[:, 0])
        turn = np.abs(np.angle(np.exp(1j * (ang - np.roll(ang, 1)))))  # at the start vertex
        arc_start = (turn > 1e-9) & (turn < arc_turn)
        arc_end = np.roll(arc_start, -1)
        angles.append(ang[~(arc_start & arc_end)])
    return np.concatenate(angles) if angles else np.zeros(0)


def _cluster(angles: np.ndarray, period: float, tol: float = 1e-9) -> np.ndarray:
    a = np.sort(np.mod(angles, period))
    a[period - a < tol] = 0.0
    a = np.sort(a)
    if len(a) == 0:
        return a
    keep = np.concatenate([[True], np.diff(a) > tol])
    return a[keep]


def critical_angles(poly: Polygon, period: float = TWO_PI, arc_turn: float = ARC_TURN) -> np.ndarray:
    """Rotation angles in ``[0, period)`` at which a straight edge of the copy is anti-parallel to one of D."""
    a = straight_edge_angles(poly, arc_turn)
    return _cluster((a[:, None] - a[None, :]).ravel() + math.pi, period)


def symmetry_period(poly: Polygon, symmetry: int) -> float:
    """Rotation period ``2pi/k`` (``0`` for continuous symmetry), after checking that it holds."""
    if symmetry < 0 or int(symmetry) != symmetry:
        raise ValueError(f"symmetry = {symmetry!r} must be a non-negative integer (0 = continuous)")
    k = int(symmetry)
    # a polygonal disk is only approximately round: continuous symmetry is accepted to 2% in area
    test = [(1.0, 2e-2)] if k == 0 else [(TWO_PI / k, 1e-6)] if k > 1 else []
    for ang, tol in test:
        rot = shapely.affinity.rotate(poly, ang, origin=(0.0, 0.0), use_radians=True)
        if shapely.symmetric_difference(rot, poly).area > tol * poly.area:
            raise ValueError(f"grain does not have the declared rotational symmetry {k} about the origin")
    return 0.0 if k == 0 else TWO_PI / k


@dataclass
class Grain:
    """A validated grain with everything that does not depend on the rotation."""

    polygon: Polygon
    dec: Decomposed
    hull: Polygon
    hull_xy: np.ndarray
    free0: BaseGeometry
    scale: float

    @classmethod
    def build(cls, polygon: Polygon, pieces: Sequence[np.ndarray] | None = None) -> "Grain":
        poly = shapely.orient_polygons(shapely.simplify(polygon, 0.0))
        dec = Decomposed.build(poly, pieces)
        hull = shapely.orient_polygons(poly.convex_hull)
        scale = float(np.ptp(np.asarray(hull.exterior.coords), axis=0).max())
        free0 = as_areal(robust(shapely.difference, hull, poly, scale=scale))
        return cls(poly, dec, hull, np.asarray(hull.exterior.coords)[:-1], free0, scale)

    def covered(self, theta: float, target: BaseGeometry) -> BaseGeometry:
        """``Acc_R ∩ target`` for the rotation ``theta`` (rad), exact (module doc, steps 1-3)."""
        c, s = math.cos(theta), math.sin(theta)
        hull = self.hull_xy @ np.array([[c, -s], [s, c]]).T
        return covered_set(self.dec, self.dec.rotated(theta + math.pi), self.dec.rotated(theta), hull,
                           target, self.scale, CHANNEL * self.scale)


def covered_set(obstacle: Decomposed, reflected: Decomposed, mover: Decomposed, mover_hull: np.ndarray,
                target: BaseGeometry, scale: float, channel: float) -> BaseGeometry:
    """``(F ⊕ mover) ∩ target``: the part of ``target`` covered by free copies (module doc, steps 1-3).

    ``F`` holds the translations z with ``z + collider`` not overlapping ``obstacle``, where
    ``reflected = −collider`` (usually collider = mover = the rotated grain; certified bounds
    use different ones). ``mover_hull``: CCW vertices of hull(mover) (nominal units). ``channel``:
    radius of the opening of F (:func:`open_free_set`); 0 keeps every free placement.
    """
    if target.is_empty:
        return Polygon()
    t_hull = shapely.orient_polygons(target.convex_hull)
    t_xy = np.asarray(t_hull.exterior.coords)[:-1]
    g_xy = convex_sum(t_xy, -mover_hull)
    g_xy = g_xy[np.any(np.abs(g_xy - np.roll(g_xy, 1, axis=0)) > 1e-12 * scale, axis=1)]
    clip = Polygon(g_xy)
    free = minkowski_free(obstacle, reflected, clip)
    if channel > 0:
        free = open_free_set(free, channel)
    if free.is_empty:
        return Polygon()
    d = np.roll(g_xy, -1, axis=0) - g_xy
    nrm = np.column_stack([d[:, 1], -d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
    off = np.einsum("ij,ij->i", nrm, g_xy)
    eps = 1e-9 * scale

    def on_clip_boundary(p: np.ndarray) -> np.ndarray:
        return (p @ nrm.T - off).max(axis=1) > -eps

    return minkowski_sum_free(free, mover, region=target, skip_edge=on_clip_boundary)


def uniform_levels(period: float, per_period: int, levels: int) -> list[np.ndarray]:
    """Nested uniform grids: level 0 has ``per_period`` angles in ``[0, period)``, each next level adds the midpoints."""
    out = [period * np.arange(per_period) / per_period]
    n = per_period
    for _ in range(levels):
        out.append(period * (np.arange(n) + 0.5) / n)
        n *= 2
    return out


def _coverage_points(free0: BaseGeometry, n: int) -> np.ndarray:
    if free0.is_empty:
        return np.zeros((0, 2))
    x0, y0, x1, y1 = free0.bounds
    h = math.sqrt(max(free0.area, 1e-300) / max(n, 1))
    xs = np.arange(x0 + h / 2, x1, h)
    ys = np.arange(y0 + h / 2, y1, h)
    xx, yy = np.meshgrid(xs, ys)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    return pts[shapely.contains_xy(free0, pts[:, 0], pts[:, 1])]


def accessibility(polygon: Polygon, rotations: int = DEFAULT_ROTATIONS, symmetry: int = 1,
                  include_critical: bool = True, offset: float = 0.0, tol: float | None = None,
                  max_levels: int = 5, coverage: bool = True, coverage_points: int = 2000,
                  pieces: Sequence[np.ndarray] | None = None, arc_segments: int | None = None,
                  arc_turn: float = ARC_TURN) -> AccessibilityResult:
    """Exact accessibility A, inaccessibility I and angular coverage of a polygonal grain.

    Parameters
    ----------
    polygon : shapely.Polygon
        The grain D (holes allowed; nominal units, any position).
    rotations : int
        Uniform rotation samples per full turn (before symmetry reduction); rounded so that the
        reduced period holds an even number (the grid at twice the step gives the bracket).
    symmetry : int
        Cyclic symmetry order k of D about the origin (checked); 0 = continuous, 1 = none.
    include_critical : bool
        Add the critical angles (module doc). Turning this off is for studies of their effect.
    offset : float
        Contact-effective shape: compute for ``D ⊕ disk(offset)`` (nominal units) instead of D,
        normalized by its own hull (node-to-node contact of radius Rc keeps surfaces
        about Rc apart; use ``offset = Rc/2``).
    tol : float, optional
        Refine the rotation step (halving, nested) until ``I_2h − I_h <= tol``, at most
        ``max_levels`` times. Without it, one grid at step ``2pi/rotations``.
    coverage : bool
        Compute the angular-coverage field on the uniform rotations (each then covers all of
        H ∖ D instead of only the still-inaccessible region, which costs more).
    coverage_points : int
        Approximate number of sample points of the coverage field in H ∖ D.
    pieces : sequence of (k, 2) arrays, optional
        Convex pieces of D (may overlap) replacing the automatic decomposition.
    arc_segments : int, optional
        Arc resolution the polygon was built with (reported only).
    arc_turn : float
        Threshold (rad) separating arc segments from straight edges for the critical angles.

    Returns
    -------
    AccessibilityResult
        ``method = "exact"``; geometry: ``accessible`` (Acc ∩ H), ``inaccessible`` (Ι); the
        bracket is the rotation bracket of the module doc; ``extra`` holds the angles used and
        the I of every refinement level.
    """
    t0 = time.perf_counter()
    poly = validate_polygon(polygon)
    if offset < 0 or not math.isfinite(offset):
        raise ValueError(f"offset = {offset!r} must be finite and >= 0")
    period = symmetry_period(poly, symmetry)
    if offset > 0:
        quad = max(4, (arc_segments or 64) // 4)
        poly = validate_polygon(poly.buffer(offset, quad_segs=quad))
        pieces = None
    if rotations < 1:
        raise ValueError(f"rotations = {rotations!r} must be >= 1")
    grain = Grain.build(poly, pieces)
    hull_area = grain.hull.area
    if period == 0.0:
        levels = [np.zeros(1)]
        crit = np.zeros(0)
    else:
        per = max(2, 2 * math.ceil(rotations * period / TWO_PI / 2))
        levels = uniform_levels(period, per // 2, max(1, max_levels))
        crit = critical_angles(poly, period, arc_turn) if include_critical else np.zeros(0)
        if len(crit):
            grid = np.concatenate(levels)
            gap = np.mod(crit[:, None] - grid[None] + period / 2, period) - period / 2
            crit = crit[np.abs(gap).min(axis=1) > 1e-9]
    pts = _coverage_points(grain.free0, coverage_points) if coverage else np.zeros((0, 2))
    hits = np.zeros(len(pts))
    cover_frac: list[float] = []
    inacc = grain.free0
    acc_parts: list[BaseGeometry] = []
    history: list[tuple[int, float]] = []
    used: list[float] = []

    def run(theta: float, full: bool) -> None:
        nonlocal inacc
        target = grain.free0 if full else inacc
        if target.is_empty:
            if full and not grain.free0.is_empty:
                cover_frac.append(1.0)
                hits[:] += 1
            used.append(theta)
            return
        acc = grain.covered(theta, target)
        used.append(theta)
        if full:
            cover_frac.append(acc.area / grain.free0.area)
            if len(pts):
                hits[:] += shapely.contains_xy(acc, pts[:, 0], pts[:, 1])
        if not acc.is_empty:
            acc_parts.append(acc)
            rest = polygon_parts(robust(shapely.difference, inacc, acc, scale=grain.scale))
            # round-off slivers (area < 1e-14 size^2) would keep every later rotation busy
            inacc = as_areal([p for p in rest if p.area > SLIVER * grain.scale**2])

    n_levels_used = 0
    if period == 0.0:
        run(0.0, coverage)
        history.append((1, inacc.area / hull_area))
        n_levels_used = 1
    else:
        for theta in levels[0]:
            run(float(theta), coverage)
        for theta in crit:
            run(float(theta), False)
        history.append((len(used), inacc.area / hull_area))
        for lev in range(1, len(levels)):
            for theta in levels[lev]:
                run(float(theta), coverage)
            history.append((len(used), inacc.area / hull_area))
            n_levels_used = lev
            if tol is None or history[-2][1] - history[-1][1] <= tol:
                break
    i_h = history[-1][1]
    i_2h = history[-2][1] if len(history) > 1 else i_h
    bracket = (min(i_h, max(0.0, 2.0 * i_h - i_2h)), i_h)
    accessible = as_areal(robust(shapely.intersection,
                                 robust(shapely.union_all, np.array(acc_parts, dtype=object), scale=grain.scale)
                                 if acc_parts else Polygon(), grain.hull, scale=grain.scale))
    n_uniform = len(cover_frac)
    return AccessibilityResult(
        accessibility=accessible.area / hull_area,
        inaccessibility=i_h,
        angular_coverage=float(np.mean(cover_frac)) if cover_frac else float("nan"),
        grain_area=grain.polygon.area,
        hull_area=hull_area,
        rotations=len(used),
        arc_segments=arc_segments,
        method="exact",
        inaccessibility_bracket=bracket,
        seconds=time.perf_counter() - t0,
        accessible=accessible,
        inaccessible=inacc,
        coverage_points=pts if coverage else None,
        coverage_values=hits / n_uniform if (coverage and n_uniform) else None,
        extra={"angles": np.array(used), "critical_angles": crit, "levels": history,
               "period": period, "refinements": n_levels_used, "polygon": grain.polygon},
    )


def accessibility_family(family: str, params: Mapping[str, Any] | None = None, resolution: int = 128,
                         arc_check: bool = True, **kwargs) -> AccessibilityResult:
    """:func:`accessibility` of a registered 2D family member, with the arc-resolution error.

    The symmetry comes from the family. For curved families with ``arc_check``, I is also
    computed at ``resolution // 2`` and the error of I at ``resolution`` is estimated as
    ``e_arc = |I(res) − I(res/2)|``; the rotation bracket is widened to
    ``(lower − e_arc, upper + e_arc)`` (clipped at 0). This is an estimate, not a bound: I is
    not monotone in the arc resolution (the segment count of an arc, hence the polygon's corner
    angles, changes in steps; pacman at 60 degrees: I = 0.004703, 0.004613, 0.004617, 0.004610
    at 32, 64, 128, 256 segments per turn), so no Richardson factor is applied.

    Parameters
    ----------
    family : str
        Family name (:func:`perifem.shapes.get_family`).
    params : mapping, optional
        Parameters (numbers or strings such as ``"60deg"``).
    resolution : int
        Arc segments per full turn.
    **kwargs
        Passed to :func:`accessibility`.
    """
    from perifem.shapes import get_family

    fam = get_family(family)
    if fam.dim != 2:
        raise ValueError(f"family {family!r} is {fam.dim}D; exact accessibility is 2D")
    values = fam.resolve(params)
    symmetry = fam.symmetry(values)
    res = resolution if fam.curved else None
    t0 = time.perf_counter()
    result = accessibility(fam.make(values, resolution=res), symmetry=symmetry, arc_segments=res, **kwargs)
    if fam.curved and arc_check:
        coarse_kwargs = dict(kwargs, coverage=False)
        coarse = accessibility(fam.make(values, resolution=max(8, resolution // 2)), symmetry=symmetry,
                               arc_segments=resolution // 2, **coarse_kwargs)
        e_arc = abs(result.inaccessibility - coarse.inaccessibility)
        lo, hi = result.inaccessibility_bracket
        result.inaccessibility_bracket = (max(0.0, lo - e_arc), hi + e_arc)
        result.extra["arc_error"] = e_arc
        result.extra["inaccessibility_coarse_arcs"] = coarse.inaccessibility
    result.seconds = time.perf_counter() - t0
    result.extra["params"] = values
    result.extra["family"] = family
    return result
