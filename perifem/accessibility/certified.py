"""Certified accessibility of a 2D grain: branch and bound over rotation intervals.

The sampled method (:mod:`.exact`) is exact at each sampled rotation but misses what a copy
covers between samples, so its I is only an upper estimate. Here every rotation of the copy is
accounted for, and the result is a guaranteed bracket ``I_lower <= I <= I_upper``.

Bounds per rotation interval
    For the interval ``J = [theta_c − a, theta_c + a]``, a point of the grain at distance r
    from the rotation centre moves at most ``d(r) = 2 r sin(a/2)`` away from its place in
    ``R_c D`` (``R_c``: rotation by theta_c). Hence, for every theta in J,
    ``E_J = R_c D ⊖ disk(d(r_max)) ⊆ R_theta D ⊆ ∪_P (R_c P ⊕ disk(d(r_P))) = B_J``, with
    per-piece radii r_P for the dilation (convex pieces P near the centre move less). A
    translation free for ``R_theta D`` is free for the eroded copy E_J, and the copy there
    covers at most ``B_J``, so ``Sup_J = F(E_J) ⊕ B_J`` contains ``Acc_theta`` for every
    theta in J (a *superset*); the exact covered sets at sampled rotations are *subsets*.
    The dilation of a convex piece is its mitre offset (it contains the rounded one); the
    erosion is GEOS's negative buffer with its radius enlarged so that the chords of its
    rounded corners keep the full distance. Both are tightened by the chords of the points'
    arcs: a point's arc over J lies within its sagitta ``s(r) = r (1 − cos a)`` (second order
    in a) of the chord between its end positions, so a convex piece P sweeps at most
    ``hull(R_{c−a} P ∪ R_{c+a} P) ⊕ disk(s(r_P))`` (kept where smaller than its dilation), and
    ``R_{c−a} P' ∩ R_{c+a} P'`` with ``P' = P ⊖ disk(s(r_P))`` lies in every turned copy (both
    end pre-images of such a point lie in the convex P', hence its whole arc lies in P);
    ``E_J`` is the union of these and the erosion. The rotation centre is free (a rotation about
    another point differs by a translation, which the free set absorbs): the centre of the
    grain's minimum bounding circle is used, so that r is small. Every centre gives a valid
    superset, so the superset of an interval is the intersection of those about that centre
    and about :data:`SUPERSET_CENTRES` hull vertices spread over the hull: about a centre near
    the part of the copy that reaches into a pocket, that part hardly moves (cross with hooks
    1.56: 141 intervals to width 1e-3 instead of 1121, 4.3 times less CPU time).

Turned copies of mouth families
    The displacement bound treats every point as free to move in any direction, although a
    grain made of arcs about the rotation centre and the radial edges of one mouth sector
    (pacman, C-shape) maps onto itself except at the mouth. For such grains the tight bounds
    are known members of the family: over ``|theta| <= a`` about the origin,
    ``D(mouth + 2a) ⊆ R_theta D(mouth) ⊆ D(mouth − 2a)`` (``D(0)``: the closed member; empty
    on the left once ``mouth + 2a >= 2 pi``). The superset then uses the inner polygon of
    the first as collider and the outer polygon of the second as covering copy
    (:func:`mouth_turned_bounds`), rotation centre the origin; no erosion margin is left, only
    the true widening of the mouth.

Branch and bound
    ``U = T ∖ ∪ Acc_theta`` (sampled rotations) is the upper-bound inaccessible region and
    ``L = U ∖ ∪_J Sup_J`` the lower-bound one, on the target ``T = H ∖ D``; the undecided area
    is ``U ∩ ∪_J Sup_J``. Intervals whose superset reaches no undecided area are dropped; the
    others, largest undecided area first, are split at their midpoint (one exact rotation and
    two supersets, each computed only inside its parent's undecided part, so brackets are
    nested by construction; outside that part no rotation of the interval covers anything
    new, so the exact rotation is restricted to it too). It stops when
    ``I_upper − I_lower <= width`` or a cost limit (seconds, intervals) is hit. Intervals
    start as a uniform grid over the symmetry period (cyclic symmetry of order k:
    ``[0, 2 pi/k)``) and are bisected, so all intervals
    of one level share their eroded and dilated copies (rotated per interval); the critical
    angles of :mod:`.exact` (not with turned bounds), where extreme sliding configurations sit, are sampled exactly
    from the start (they tighten the subset; the supersets need no special angles).

Curved grains
    Families with circular arcs about the origin (vertices on the circle) are bracketed by an
    inner and an outer polygon, ``D_in ⊆ D ⊆ D_out``: the vertices of the arcs that bulge
    out of the polygon (resp. into it) are pushed radially by ``1/cos(delta/2)`` (delta: the
    angle of the segment), which makes the chords tangent to the circle (:func:`arc_bounds`).
    Roles are mixed so that the bounds hold for the true grain: subsets use ``D_out`` as obstacle and collider and cover with ``D_in``; supersets use
    ``D_in`` as obstacle and collider and cover with ``D_out``; both on the target
    ``T = hull(D_in) ∖ D_out``. With ``|D|`` and ``|H|`` bounded by the same construction at
    :data:`FINE_SEGMENTS` segments per turn, ``I = 1 − (|D| + |Acc ∩ H|)/|H|`` gives
    ``I_upper = 1 − (|D|_lo + |T| − |U|)/|H|_hi`` and ``I_lower = |L| / |H|_hi``. The arcs'
    share of the width (area of ``(H ∖ D) ∖ T``) falls as the square of the arc resolution,
    and so does the undecided band the bounds leave along a cavity wall; the default resolution
    is the smallest that leaves room for the requested width (:func:`auto_arc_segments`).
    Supersets of wide intervals use the same bounds at coarser arcs (cheaper, still valid for
    the true grain) while their gap is small against the interval's displacement bound.

Convention (as the sampled method): overlap means an intersection of positive area; exact
sliding fits (free sets of zero width) count as inaccessible. Subsets drop free channels
narrower than :data:`.exact.CHANNEL` times the size; supersets keep every free placement.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from perifem.accessibility.exact import (CHANNEL, SLIVER, TWO_PI, covered_set, critical_angles, symmetry_period,
                                         validate_polygon)
from perifem.accessibility.minkowski import (Decomposed, _padded, as_areal, convex_decomposition, polygon_parts,
                                             robust, strictly_convex)
from perifem.accessibility.result import AccessibilityResult

DEFAULT_WIDTH = 1e-3
"""Default requested bracket width (absolute, in I)."""
DEFAULT_SECONDS = 120.0
"""Default wall-time limit of the refinement (s)."""
DEFAULT_INTERVALS = 100_000
"""Default limit on the number of rotation intervals evaluated."""
START_ROTATIONS = 12
"""Uniform interval ends per full turn before refinement (critical angles are added)."""
FINE_SEGMENTS = 1 << 14
"""Arc segments per turn of the polygons that bound |D| and |H| of curved grains."""
MITRE_LIMIT = 10.0
COARSE_SHARE = 0.25
"""A superset uses the coarsest bounds whose gap (Hausdorff distance of D_in', D_out') is at
most this share of the interval's largest displacement bound."""
"""Mitre limit of the piece dilations (a bevel beyond the limit still contains the disk offset)."""
COARSE_LEVELS = 3
"""Coarser arc resolutions offered to the supersets of curved grains (halving each time, >= 16)."""
AUTO_SEGMENTS = (128, 192, 256, 384, 512, 768, 1024)
"""Arc resolutions (segments per turn) the automatic choice picks from (:func:`auto_arc_segments`)."""
CAVITY_BAND = 10.0
"""The undecided band left by the arc bounds along a cavity wall, in units of the wall's sliver
share ``|(D_out ∖ D_in) ∩ hull(D_in)| / |hull(D_out)|`` (measured: C-shape of mouth 30 deg,
inner radius 0.75, stalls near 1.5e-3 at 128 segments, whose sliver share is 3.1e-4, i.e. about
5 shares; this keeps the band below half the requested width)."""
SUPERSET_CENTRES = 4
"""Further rotation centres of the supersets (hull vertices spread over the hull), without
turned bounds: the superset of an interval is the intersection of those about every centre."""
MOUTH_FAMILIES = ("pacman", "cshape")
"""Families made of arcs about the origin and the radial edges of one mouth sector (parameter
``mouth``), for which :func:`mouth_turned_bounds` holds."""

TurnedBounds = Callable[[float, int], tuple]
"""``turned(half, segments) -> (E, B)``: polygons (E may be None: empty) with
``E ⊆ R_theta D ⊆ B`` for the true grain D and every ``|theta| <= half`` about the origin,
arcs at ``segments`` per turn."""


def _rings(poly: Polygon) -> list[np.ndarray]:
    poly = shapely.orient_polygons(poly)
    return [np.asarray(r.coords)[:-1] for r in [poly.exterior, *poly.interiors]]


def _push_arcs(xy: np.ndarray, segments: int, bulge: int) -> np.ndarray:
    """``xy`` (ring, material on the left) with the vertices of its arc chords that bulge to
    side ``bulge`` (+1: out of the material, −1: into it) pushed radially onto tangent chords."""
    p, q = xy, np.roll(xy, -1, axis=0)
    rp, rq = np.hypot(*p.T), np.hypot(*q.T)
    cross = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    span = np.arctan2(np.abs(cross), np.einsum("ij,ij->i", p, q))
    size = max(1.0, float(rp.max()))
    arc = (np.abs(rp - rq) <= 1e-9 * size) & (rp > 1e-9 * size) & (span > 0) \
        & (span <= TWO_PI / segments * (1 + 1e-6))
    # origin on the left of the edge (with the material): the arc bulges out of the polygon
    side = np.where(cross > 0, 1, -1)
    mine = arc & (side == bulge)
    radial = np.abs(cross) <= 1e-9 * np.maximum(rp * rq, 1e-300)
    factor = np.where(mine, 1.0 / np.cos(span / 2), 1.0)
    prev = np.roll(np.arange(len(xy)), 1)
    f = np.maximum(factor, factor[prev])
    moved = mine | mine[prev]
    ok = ~moved | ((mine | radial) & (mine[prev] | radial[prev]))
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise ValueError(f"curved grain: the arc ending at vertex {xy[i].tolist()} meets an edge that is "
                         "neither an arc about the origin nor radial; its bounds are not supported")
    return xy * f[:, None]


def arc_bounds(poly: Polygon, segments: int) -> tuple[Polygon, Polygon]:
    """Inner and outer polygons ``D_in ⊆ D ⊆ D_out`` of a grain with circular arcs about the origin.

    Parameters
    ----------
    poly : Polygon
        The grain's polygon: arcs of ``segments`` segments per turn about the origin with their
        vertices on the circle (:func:`perifem.shapes.planar.arc`), other edges straight.
    segments : int
        Arc segments per full turn. An edge is an arc chord when its end points have equal
        radius and it spans at most ``2 pi / segments``.

    Returns
    -------
    (Polygon, Polygon)
        ``D_in`` (chords of the arcs bulging into the polygon made tangent to them) and
        ``D_out`` (likewise for the arcs bulging out of it).
    """
    out = []
    for bulge in (-1, 1):
        rings = [_push_arcs(xy, segments, bulge) for xy in _rings(poly)]
        out.append(validate_polygon(Polygon(rings[0], rings[1:])))
    return out[0], out[1]


def auto_arc_segments(make: Callable[[int], Polygon], width: float) -> int:
    """Arc resolution of a curved grain at which its arc bounds leave room for ``width``.

    The arcs on the hull boundary cost nothing (their slivers are outside the target and |D|,
    |H| are bounded at :data:`FINE_SEGMENTS`), but along a cavity wall the inner and outer
    polygons leave an undecided band of about :data:`CAVITY_BAND` times the wall's sliver share
    ``|(D_out ∖ D_in) ∩ hull(D_in)| / |hull(D_out)|`` (which falls as the square of the arc
    resolution). The smallest resolution of :data:`AUTO_SEGMENTS` whose band is at most
    ``width`` is returned (the largest one if none is). The bracket is certified at any
    resolution; this only sets how narrow it can get.

    Parameters
    ----------
    make : callable
        ``make(segments) -> Polygon``, the curved grain (arcs about the origin).
    width : float
        Requested bracket width on I (absolute).
    """
    for n in AUTO_SEGMENTS:
        inner, outer = arc_bounds(validate_polygon(make(n)), n)
        share = robust(shapely.intersection, robust(shapely.difference, outer, inner),
                       inner.convex_hull).area / outer.convex_hull.area
        if CAVITY_BAND * share <= width:
            return n
    return AUTO_SEGMENTS[-1]


def mouth_turned_bounds(make: Callable[[float, int], Polygon], mouth: float) -> TurnedBounds:
    """Bounds on a turning mouth-family grain (module doc, *Turned copies*).

    Parameters
    ----------
    make : callable
        ``make(mouth, segments) -> Polygon``: the family member with that mouth (rad), arcs
        about the origin at ``segments`` per turn, mouth sector centred on +x.
    mouth : float
        The grain's mouth (rad).

    Returns
    -------
    TurnedBounds
        ``turned(half, segments)``: the inner polygon of ``D(mouth + 2 half)`` (None once that
        mouth reaches 2 pi) and the outer polygon of ``D(max(mouth − 2 half, 0))``.
    """
    def turned(half: float, segments: int) -> tuple[Polygon | None, Polygon]:
        wide, narrow = mouth + 2.0 * half, max(mouth - 2.0 * half, 0.0)
        inner = None if wide >= TWO_PI else arc_bounds(validate_polygon(make(wide, segments)), segments)[0]
        return inner, arc_bounds(validate_polygon(make(narrow, segments)), segments)[1]

    return turned


@dataclass
class _Shape:
    """One polygonal grain bound (inner or outer) with its pieces and their radii."""

    dec: Decomposed
    hull_xy: np.ndarray
    radius: np.ndarray  # (k,) distance of each piece's farthest vertex from the rotation centre

    @classmethod
    def build(cls, poly: Polygon, pieces: Sequence[np.ndarray] | None) -> "_Shape":
        dec = Decomposed.build(shapely.orient_polygons(shapely.simplify(poly, 0.0)), pieces)
        hull = shapely.orient_polygons(dec.polygon.convex_hull)
        radius = np.array([np.hypot(*p.T).max() for p in dec.pieces])
        return cls(dec, np.asarray(hull.exterior.coords)[:-1], radius)

    def shifted(self, point: np.ndarray) -> "_Shape":
        """The same shape with ``point`` as the rotation centre (moved to the origin)."""
        pieces = [p - point for p in self.dec.pieces]
        dec = Decomposed.build(shapely.transform(self.dec.polygon, lambda xy: xy - point), pieces, clean=False)
        return _Shape(dec, self.hull_xy - point, np.array([np.hypot(*p.T).max() for p in pieces]))


def _spread(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` of ``points`` spread over them (farthest-point order from the first)."""
    chosen = [0]
    dist = np.hypot(*(points - points[0]).T)
    while len(chosen) < min(n, len(points)):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.hypot(*(points - points[chosen[-1]]).T))
    return points[chosen[:n]]


def _rotation(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def offset_convex(xy: np.ndarray, dist: float) -> np.ndarray:
    """Mitre offset of a strictly convex CCW polygon by ``dist`` (> 0 outward, < 0 inward).

    Outward, the result contains ``P ⊕ disk(dist)``; inward it is exactly ``P ⊖ disk(−dist)``
    (an empty (0, 2) array when that is empty or degenerate).
    """
    e = np.roll(xy, -1, axis=0) - xy
    n = np.column_stack([e[:, 1], -e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
    n_prev = np.roll(n, 1, axis=0)
    mitre = (n_prev + n) / np.maximum(1.0 + np.einsum("ij,ij->i", n_prev, n), 1e-12)[:, None]
    out = xy + dist * mitre
    if dist >= 0:
        return out
    e_new = np.roll(out, -1, axis=0) - out
    if (np.einsum("ij,ij->i", e_new, e) > 0).all():
        return out
    # an edge vanished: the inner parallel body of a convex polygon, from GEOS
    g = shapely.buffer(Polygon(xy), dist, join_style="mitre", mitre_limit=MITRE_LIMIT)
    if not isinstance(g, Polygon) or g.is_empty or g.area <= 0:
        return np.zeros((0, 2))
    return strictly_convex(np.asarray(g.exterior.coords)[:-1])


def _rotations_pm(half: float) -> tuple[np.ndarray, np.ndarray]:
    return _rotation(-half), _rotation(half)


def _dilated(shape: _Shape, half: float) -> tuple[Decomposed, np.ndarray]:
    """A polygon containing ``R_theta D`` for every ``|theta| <= half`` (decomposed), and its CCW hull.

    Each convex piece P sweeps the hull of its two end copies ``R_{±half} P`` widened by the
    sagitta ``r_P (1 − cos half)`` (a point's arc lies within its sagitta of its chord); the
    swept piece is also bounded by the displacement disk ``P ⊕ disk(2 r_P sin(half/2))``, and
    the smaller of the two (by area) is kept per piece."""
    rm, rp = _rotations_pm(half)
    sag = shape.radius * (1.0 - math.cos(half))
    disk = 2.0 * shape.radius * math.sin(half / 2.0)
    parts = []
    for p, s, d in zip(shape.dec.pieces, sag, disk):
        grown = offset_convex(p, d)
        if half > math.pi / 2:  # the sagitta bound holds for arcs up to a half-turn
            parts.append(grown)
            continue
        swept = offset_convex(strictly_convex(np.vstack([p @ rm.T, p @ rp.T])), s)
        parts.append(swept if Polygon(swept).area <= Polygon(grown).area else grown)
    union = as_areal(robust(shapely.union_all, shapely.polygons(_padded(parts))))
    hull = shapely.orient_polygons(union.convex_hull)
    return Decomposed.build(union, parts, clean=False), np.asarray(hull.exterior.coords)[:-1]


def _eroded(shape: _Shape, half: float, quad: int = 4) -> Decomposed | None:
    """A polygon inside ``R_theta D`` for every ``|theta| <= half`` (None when empty), decomposed.

    The union of two such sets: ``D ⊖ disk(2 r_max sin(half/2))`` (each point moves at most
    that far), and per convex piece P the intersection of its end copies ``R_{±half}`` of
    ``P ⊖ disk(r_P (1 − cos half))`` (a point whose two end pre-images lie in that convex set
    has its whole arc of pre-images within the sagitta of their chord, hence in P). GEOS rounds
    the erosion's arcs around reflex corners by chords with vertices on the circle; the radius
    is enlarged by ``1/cos(pi/(4 quad))`` so that the chords keep the full distance."""
    size = float(shape.radius.max())
    d = 2.0 * size * math.sin(half / 2.0)
    e = shape.dec.polygon.buffer(-d / math.cos(math.pi / (4 * quad)), quad_segs=quad)
    parts = [shapely.orient_polygons(p) for p in polygon_parts(e) if p.area > SLIVER * size ** 2]
    rm, rp = _rotations_pm(half)
    kept = []
    for p, r in zip(shape.dec.pieces if half <= math.pi / 2 else [], shape.radius):  # sagitta: up to a half-turn
        core = offset_convex(p, -r * (1.0 - math.cos(half)))
        if len(core) >= 3:
            both = shapely.intersection(Polygon(core @ rm.T), Polygon(core @ rp.T))
            if isinstance(both, Polygon) and both.area > SLIVER * size ** 2:
                kept.append(strictly_convex(np.asarray(shapely.orient_polygons(both).exterior.coords)[:-1]))
    kept = [k for k in kept if len(k) >= 3]
    if not parts and not kept:
        return None
    pieces = [piece for q in parts for piece in convex_decomposition(q)] + kept
    union = as_areal(robust(shapely.union_all, np.array([*parts, *shapely.polygons(_padded(kept))] if kept
                                                         else parts, dtype=object), scale=size))
    try:
        return Decomposed.build(union, pieces)
    except ValueError:
        # intervals of ~1e-8 rad (bisected around an exact sliding fit, e.g. the cross at hook
        # 2 (arm - width)) leave slivers of that width along the union's edges whose nearly
        # collinear vertices the pieces drop: the erosion alone (a subset, still valid) is used
        if not parts:
            return None
        return Decomposed.build(as_areal(robust(shapely.union_all, np.array(parts, dtype=object), scale=size)))


@dataclass
class CertifiedState:
    """Branch-and-bound bookkeeping (geometry in the rotation-centre frame)."""

    upper: BaseGeometry                    # U: not covered at any sampled rotation
    intervals: list = field(default_factory=list)   # [lo, hi, superset ∩ U at evaluation]
    exact_rotations: int = 0
    supersets: int = 0


class CertifiedGrain:
    """Everything the bounds need that does not depend on the rotation.

    Parameters
    ----------
    inner, outer : Polygon
        ``D_in ⊆ D ⊆ D_out`` (the same polygon for polygonal grains).
    areas : (d_lo, d_hi, h_lo, h_hi)
        Bounds on |D| and |H| (nominal units squared).
    period : float
        Symmetry period of the rotations (rad).
    pieces : sequence of arrays, optional
        Convex pieces of a polygonal grain (replacing the automatic decomposition).
    coarse : sequence of (Polygon, Polygon), optional
        Coarser bounds ``D_in' ⊆ D ⊆ D_out'`` (curved grains at fewer arc segments), coarsest
        first; a superset may use them where their gap is small against the interval's
        displacement bound (:data:`COARSE_SHARE`), which is cheaper and still certified.
    turned : TurnedBounds, optional
        Tight bounds on the turning grain about the origin (mouth families); the supersets then
        use them instead of the eroded and dilated copies, and the rotation centre is the origin.
    segments : sequence of int, optional
        Arc segments per turn of each superset level (coarse ones first, then the computing
        polygons), passed to ``turned``.
    offset : float
        Offset of the grain (nominal units), applied to the turned bounds.
    """

    def __init__(self, inner: Polygon, outer: Polygon, areas: tuple[float, float, float, float],
                 period: float, pieces: Sequence[np.ndarray] | None = None,
                 coarse: Sequence[tuple[Polygon, Polygon]] = (), turned: TurnedBounds | None = None,
                 segments: Sequence[int] = (), offset: float = 0.0) -> None:
        if turned is not None and len(segments) != len(coarse) + 1:
            raise ValueError(f"segments: {len(segments)} arc resolutions given for {len(coarse) + 1} superset levels")
        centre = np.zeros(2) if turned is not None else \
            shapely.get_coordinates(shapely.minimum_bounding_circle(outer).centroid)[0]
        self.centre = centre
        self.turned, self.segments, self.offset = turned, list(segments), offset
        shift = lambda g: shapely.transform(g, lambda xy: xy - centre)  # noqa: E731
        pieces_c = None if pieces is None else [np.asarray(p, float) - centre for p in pieces]
        self.inner = _Shape.build(shift(inner), pieces_c)
        self.outer = self.inner if outer is inner else _Shape.build(shift(outer), pieces_c)
        self.scale = float(np.ptp(self.outer.hull_xy, axis=0).max())
        hull_in = Polygon(self.inner.hull_xy)
        self.target = as_areal(robust(shapely.difference, hull_in, self.outer.dec.polygon, scale=self.scale))
        self.d_lo, self.d_hi, self.h_lo, self.h_hi = areas
        self.period = period
        # with turned bounds (arcs about the centre) the critical angles of the arc chords changed
        # no bracket of the mouth families and cost 7-30% of the exact rotations: left out
        self.critical = critical_angles(shift(inner), period) if period > 0 and turned is None else np.zeros(0)
        self._offsets: dict[tuple[int, float, int], tuple] = {}
        self.centres = _spread(self.inner.hull_xy, SUPERSET_CENTRES)
        # superset levels: (inner, outer, gap) coarsest first, then the computing polygons
        self.levels = [(_Shape.build(shift(a), None), _Shape.build(shift(b), None),
                        shapely.hausdorff_distance(a, b)) for a, b in coarse]
        self.levels.append((self.inner, self.outer, 0.0))

    def covered(self, theta: float, target: BaseGeometry) -> BaseGeometry:
        """Exact subset of Acc ∩ target at the rotation ``theta``: obstacle and collider
        ``D_out``, covering copy ``D_in``."""
        rot = _rotation(theta)
        return covered_set(self.outer.dec, self.outer.dec.rotated(theta + math.pi), self.inner.dec.rotated(theta),
                           self.inner.hull_xy @ rot.T, target, self.scale, CHANNEL * self.scale)

    def superset(self, lo: float, hi: float, target: BaseGeometry) -> BaseGeometry:
        """Superset of ``Acc_theta ∩ target`` valid for every theta in ``[lo, hi]``: obstacle
        ``D_in``, collider the eroded ``D_in``, covering copy the dilated ``D_out``."""
        if target.is_empty:
            return Polygon()
        # rounded up, so that intervals of one level share their offsets (and bounds stay valid)
        mid, half = 0.5 * (lo + hi), math.ceil(0.5 * (hi - lo) * 1e12) / 1e12
        d_max = 2.0 * float(self.outer.radius.max()) * math.sin(half / 2.0)
        level = next(i for i, (_, _, gap) in enumerate(self.levels) if gap <= COARSE_SHARE * d_max or gap == 0.0)
        inner, outer, _ = self.levels[level]
        rot, out = _rotation(mid), target
        for j in range(1 if self.turned is not None else 1 + len(self.centres)):
            if (level, half, j) not in self._offsets:
                self._offsets[level, half, j] = self._turned_copies(level, half) if self.turned is not None else \
                    (_eroded(inner.shifted(self.centres[j - 1]) if j else inner, half),
                     _dilated(outer.shifted(self.centres[j - 1]) if j else outer, half))
            eroded, (dilated, dil_hull) = self._offsets[level, half, j]
            if eroded is not None:
                sup = covered_set(inner.dec, eroded.rotated(mid + math.pi), dilated.rotated(mid), dil_hull @ rot.T,
                                  out, self.scale, 0.0)
                out = sup if out is target else as_areal(robust(shapely.intersection, out, sup, scale=self.scale))
            if out.is_empty:
                break
        return out

    def _turned_copies(self, level: int, half: float) -> tuple[Decomposed | None, tuple[Decomposed, np.ndarray]]:
        """Collider and covering copy of a superset from :attr:`turned` (centre frame)."""
        n = self.segments[level]
        e, b = _grown(*self.turned(half, n), self.offset, n)
        shift = lambda g: shapely.orient_polygons(shapely.transform(g, lambda xy: xy - self.centre))  # noqa: E731
        cover = Decomposed.build(shift(b))
        hull = shapely.orient_polygons(cover.polygon.convex_hull)
        return (None if e is None else Decomposed.build(shift(e))), (cover, np.asarray(hull.exterior.coords)[:-1])

    def drop_slivers(self, geom: BaseGeometry) -> BaseGeometry:
        return as_areal([p for p in polygon_parts(geom) if p.area > SLIVER * self.scale**2])

    def bracket(self, upper_area: float, lower_area: float) -> tuple[float, float]:
        """(I_lower, I_upper) from |L| and |U| (module doc)."""
        lower_area = max(lower_area, 0.0)  # |U| − |undecided| of equal sets can round below 0
        i_up = 1.0 - (self.d_lo + self.target.area - upper_area) / self.h_hi
        return lower_area / self.h_hi, max(i_up, lower_area / self.h_hi)


def _initial_angles(grain: CertifiedGrain, rotations: int) -> tuple[np.ndarray, np.ndarray]:
    """Interval ends (uniform, so that every refinement level shares one eroded and one dilated
    copy) and the extra exact rotations (the critical angles)."""
    if grain.period == 0.0:
        return np.zeros(1), np.zeros(0)
    n = max(2, math.ceil(rotations * grain.period / TWO_PI))
    ends = grain.period * np.arange(n) / n
    gap = np.abs(np.mod(grain.critical[:, None] - ends[None] + grain.period / 2, grain.period) - grain.period / 2)
    return ends, grain.critical[gap.min(axis=1) > 1e-9] if len(grain.critical) else grain.critical


def refine(grain: CertifiedGrain, width: float = DEFAULT_WIDTH, max_seconds: float = DEFAULT_SECONDS,
           max_intervals: int = DEFAULT_INTERVALS, rotations: int = START_ROTATIONS,
           split_share: float = 0.75) -> dict:
    """Branch and bound over rotation intervals (module doc).

    Parameters
    ----------
    grain : CertifiedGrain
    width : float
        Requested bracket width, absolute in I.
    max_seconds, max_intervals : float, int
        Cost limits: wall time (s) and intervals evaluated.
    rotations : int
        Uniform interval ends per full turn to start from.
    split_share : float
        Each round splits the intervals with the largest undecided areas until they hold this
        share of the sum of undecided areas.

    Returns
    -------
    dict
        ``bracket``, ``upper`` (U), ``lower`` (L), ``history`` ([seconds, intervals, lower,
        upper] after each round), ``work``.
    """
    t0 = time.perf_counter()
    state = CertifiedState(upper=grain.target)

    def sample(theta: float, region: BaseGeometry | None = None) -> None:
        """Exact rotation; only ``region`` (the superset of an interval holding theta) can gain."""
        state.exact_rotations += 1
        target = state.upper if region is None else robust(shapely.intersection, region, state.upper,
                                                           scale=grain.scale)
        if grain.drop_slivers(target).is_empty:
            return
        acc = grain.covered(theta, target)
        if not acc.is_empty:
            state.upper = grain.drop_slivers(robust(shapely.difference, state.upper, acc, scale=grain.scale))

    def superset(lo: float, hi: float, target: BaseGeometry) -> list:
        state.supersets += 1
        return [lo, hi, grain.superset(lo, hi, target)]

    def in_time() -> bool:
        return time.perf_counter() - t0 <= max_seconds

    ends, critical = _initial_angles(grain, rotations)
    for theta in np.concatenate([ends, critical]):
        if in_time() or theta == ends[0]:  # past the time limit, U keeps what is sampled so far
            sample(float(theta))
    lo0, hi0 = grain.bracket(state.upper.area, 0.0)
    if grain.period == 0.0:  # continuous symmetry: one rotation is all of them
        state.intervals = []
    elif hi0 - lo0 <= width:  # [0, I_upper] is narrow enough: U itself bounds what turning adds
        state.intervals = [[0.0, grain.period, state.upper]]
    else:
        # an interval not evaluated in time keeps U itself as its (valid) superset
        loop = np.append(ends, ends[0] + grain.period)
        state.intervals = [superset(float(a), float(b), state.upper) if in_time() else
                           [float(a), float(b), state.upper] for a, b in zip(loop[:-1], loop[1:])]
    history, stopped = [], "width"
    while True:
        und = shapely.intersection(np.array([iv[2] for iv in state.intervals] or [Polygon()], dtype=object),
                                   state.upper) if not state.upper.is_empty else np.array([Polygon()], dtype=object)
        areas = shapely.area(und)
        live = areas > SLIVER * grain.scale**2
        state.intervals = [[iv[0], iv[1], u] for iv, u, keep in zip(state.intervals, und, live) if keep]
        areas = areas[live]
        undecided = robust(shapely.union_all, np.array([iv[2] for iv in state.intervals], dtype=object),
                           scale=grain.scale) if state.intervals else Polygon()
        lower_area = state.upper.area - undecided.area
        lo, hi = grain.bracket(state.upper.area, lower_area)
        elapsed = time.perf_counter() - t0
        history.append([elapsed, state.supersets, lo, hi])
        if hi - lo <= width or not state.intervals:
            break
        if elapsed > max_seconds:
            stopped = "seconds"
            break
        if state.supersets >= max_intervals:
            stopped = "intervals"
            break
        order = np.argsort(-areas)
        share = np.cumsum(areas[order]) / areas.sum()
        chosen = set(order[:int(np.searchsorted(share, split_share)) + 1].tolist())
        parents = [iv for i, iv in enumerate(state.intervals) if i in chosen]
        kept = [iv for i, iv in enumerate(state.intervals) if i not in chosen]
        sampled = 0
        while sampled < len(parents) and in_time():
            a, b, region = parents[sampled]
            sample(0.5 * (a + b), region)
            sampled += 1
        children, split = [], 0
        while split < sampled and in_time():  # parents left unsplit keep their (valid) superset
            a, b, region = parents[split]
            m = 0.5 * (a + b)
            target = robust(shapely.intersection, region, state.upper, scale=grain.scale)
            children += [superset(a, m, target), superset(m, b, target)]
            split += 1
        state.intervals = kept + parents[split:] + children
    lo, hi = history[-1][2], history[-1][3]
    lower = as_areal(robust(shapely.difference, state.upper, undecided, scale=grain.scale))
    return {"bracket": (lo, hi), "upper": state.upper, "lower": lower, "history": history,
            "work": {"intervals": state.supersets, "exact_rotations": state.exact_rotations,
                     "live_intervals": len(state.intervals), "seconds": time.perf_counter() - t0,
                     "stopped": stopped, "rounds": len(history)}}


def _grown(inner: Polygon | None, outer: Polygon, offset: float,
           segments: int | None) -> tuple[Polygon | None, Polygon]:
    """``inner ⊕ disk(offset)`` and a polygon containing ``outer ⊕ disk(offset)`` (the chords
    of its rounded joins stay outside the disk offset); unchanged when ``offset == 0``."""
    if offset <= 0:
        return inner, outer
    quad = max(4, (segments or 64) // 4)
    grow = offset / math.cos(math.pi / (4 * quad))
    grown = None if inner is None else validate_polygon(inner.buffer(offset, quad_segs=quad))
    return grown, validate_polygon(outer.buffer(grow, quad_segs=quad))


def _bounds(make: Callable[[int], Polygon] | None, poly: Polygon, segments: int | None,
            offset: float) -> tuple[Polygon, Polygon, tuple[float, float, float, float]]:
    """Inner/outer polygons at ``segments`` and the |D|, |H| bounds (finer arcs when curved)."""
    def pair(p: Polygon, n: int | None) -> tuple[Polygon, Polygon]:
        return _grown(*(arc_bounds(p, n) if n else (p, p)), offset, n)

    inner, outer = pair(poly, segments)
    if make is not None and segments:
        f_in, f_out = pair(validate_polygon(make(FINE_SEGMENTS)), FINE_SEGMENTS)
    else:
        f_in, f_out = inner, outer
    areas = (f_in.area, f_out.area, f_in.convex_hull.area, f_out.convex_hull.area)
    return inner, outer, areas


def accessibility_certified(grain: Polygon | Callable[[int], Polygon], symmetry: int = 1, *,
                            arc_segments: int | None = None, width: float = DEFAULT_WIDTH,
                            max_seconds: float = DEFAULT_SECONDS, max_intervals: int = DEFAULT_INTERVALS,
                            rotations: int = START_ROTATIONS, offset: float = 0.0,
                            pieces: Sequence[np.ndarray] | None = None,
                            turned: TurnedBounds | None = None) -> AccessibilityResult:
    """Certified bracket of the inaccessibility I (and accessibility A) of a 2D grain.

    Parameters
    ----------
    grain : Polygon or callable
        A polygonal grain (exact), or ``make(segments) -> Polygon`` building a curved grain
        whose arcs are circles about the origin with vertices on them (the bracket then holds
        for the true curved grain).
    symmetry : int
        Cyclic symmetry order about the origin (checked); 0 = continuous, 1 = none.
    arc_segments : int, optional
        Arc segments per full turn of the polygons the geometry is computed on (curved grains);
        default: :func:`auto_arc_segments` for the requested ``width``.
    width : float
        Requested width ``I_upper − I_lower`` (absolute).
    max_seconds, max_intervals : float, int
        Cost limits of the refinement (wall time in s, rotation intervals evaluated).
    rotations : int
        Uniform interval ends per full turn to start from.
    offset : float
        Compute for ``D ⊕ disk(offset)`` (nominal units).
    pieces : sequence of (k, 2) arrays, optional
        Convex pieces of a polygonal grain.
    turned : TurnedBounds, optional
        Tight bounds on the turning curved grain about the origin (mouth families:
        :func:`mouth_turned_bounds`), used by the supersets instead of eroded and dilated copies.

    Returns
    -------
    AccessibilityResult
        ``method = "certified"``; ``inaccessibility_bracket`` = (I_lower, I_upper), certified;
        ``inaccessibility`` = its midpoint (the estimate, within width/2 of I); ``accessibility``
        likewise; ``extra``: ``bracket``, ``estimate``, ``work``, ``history``, geometry.
    """
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    if not (width > 0 and math.isfinite(width)):
        raise ValueError(f"width = {width!r} must be finite and > 0")
    if not max_seconds > 0:
        raise ValueError(f"max_seconds = {max_seconds!r} must be > 0")
    if int(max_intervals) < 1 or int(rotations) < 1:
        raise ValueError(f"max_intervals = {max_intervals!r} and rotations = {rotations!r} must be >= 1")
    if offset < 0 or not math.isfinite(offset):
        raise ValueError(f"offset = {offset!r} must be finite and >= 0")
    make = grain if callable(grain) else None
    if turned is not None and make is None:
        raise ValueError("turned: bounds on the turning grain need a curved grain given as make(segments)")
    if make is not None and arc_segments is None:
        arc_segments = auto_arc_segments(make, width)
    if make is not None and arc_segments < 3:
        raise ValueError(f"arc_segments = {arc_segments!r} must be >= 3")
    poly = validate_polygon(make(arc_segments) if make is not None else grain)
    period = symmetry_period(poly, symmetry)
    inner, outer, areas = _bounds(make, poly, arc_segments if make is not None else None, offset)
    same = inner is outer
    coarse, ladder = [], []
    if make is not None:
        ladder = [arc_segments >> j for j in range(COARSE_LEVELS, 0, -1) if arc_segments >> j >= 16]
        coarse = [_bounds(None, validate_polygon(make(n)), n, offset)[:2] for n in ladder]
    cg = CertifiedGrain(inner, inner if same else outer, areas, period, pieces if offset == 0 else None, coarse,
                        turned, [*ladder, arc_segments] if turned is not None else (), offset)
    out = refine(cg, width, max_seconds, int(max_intervals), int(rotations))
    lo, hi = out["bracket"]
    est = 0.5 * (lo + hi)
    d_lo, d_hi, h_lo, h_hi = areas
    a_lo, a_hi = max(0.0, 1.0 - d_hi / h_lo - hi), 1.0 - d_lo / h_hi - lo
    work = dict(out["work"], seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - cpu0)
    shift = lambda g: shapely.transform(g, lambda xy: xy + cg.centre)  # noqa: E731
    return AccessibilityResult(
        accessibility=0.5 * (a_lo + a_hi), inaccessibility=est, angular_coverage=float("nan"),
        grain_area=0.5 * (d_lo + d_hi), hull_area=0.5 * (h_lo + h_hi), rotations=work["exact_rotations"],
        arc_segments=arc_segments if make is not None else None, method="certified",
        inaccessibility_bracket=(lo, hi), seconds=work["seconds"],
        inaccessible=shift(out["upper"]),
        extra={"bracket": {"inaccessibility": [lo, hi], "accessibility": [a_lo, a_hi], "width": hi - lo},
               "estimate": {"inaccessibility": est, "accessibility": 0.5 * (a_lo + a_hi)},
               "work": work, "history": out["history"], "period": period, "areas": areas,
               "inaccessible_lower": shift(out["lower"]), "polygon": poly, "inner": inner, "outer": outer},
    )


def accessibility_certified_family(family: str, params: dict | None = None, resolution: int | None = None,
                                   **kwargs) -> AccessibilityResult:
    """:func:`accessibility_certified` of a registered 2D family member (its symmetry, and its
    true arcs for curved families; ``resolution``: arc segments per turn of the computation,
    default :func:`auto_arc_segments` for the requested width)."""
    from perifem.shapes import get_family

    fam = get_family(family)
    if fam.dim != 2:
        raise ValueError(f"family {family!r} is {fam.dim}D; certified accessibility here is 2D")
    values = fam.resolve(params)
    grain = (lambda n: fam.make(values, resolution=n)) if fam.curved else fam.make(values)
    if family in MOUTH_FAMILIES and "turned" not in kwargs:
        kwargs["turned"] = mouth_turned_bounds(lambda m, n: fam.make({**values, "mouth": m}, resolution=n),
                                               values["mouth"])
    result = accessibility_certified(grain, symmetry=fam.symmetry(values), arc_segments=resolution, **kwargs)
    result.extra["params"] = values
    result.extra["family"] = family
    return result


def certified_json(result: AccessibilityResult) -> dict:
    """The JSON fields of a certified result: those of every method plus ``bracket``
    (certified ranges of I and A, and the width), ``estimate`` and ``work``."""
    out = result.to_dict()
    out.update({k: result.extra[k] for k in ("bracket", "estimate", "work")})
    return out
