"""Exact Minkowski sums of non-convex polygons (holes allowed) with shapely 2.

Method (and why)
----------------
A Minkowski sum A ⊕ B of non-convex polygons is the union of the pairwise sums of convex pieces,
but summing *all* pairs costs k_A * k_B convex sums and one huge union (a C-shape at 256
segments per turn has ~230 pieces, i.e. ~50 000 pair sums: about a second per rotation). We use
instead the **reduced convolution** (Behar & Lien 2011): every boundary point of A ⊕ B is a
contact a + b where A and the reflected copy touch, so it lies on a segment ``e_A + v_B`` (an
edge of A and a *convex* vertex of B whose normal cone contains the edge's outward normal) or
``v_A + e_B``. We cover each such segment by a convex set that is contained in the sum (the sum
of the convex pieces holding the edge and the vertex, or ``segment ⊕ piece`` when A has no
decomposition), add an interior fill K ⊆ A ⊕ B, and take one :func:`shapely.union_all`. The union
U satisfies U ⊆ A ⊕ B and ∂(A ⊕ B) ⊆ U, so every connected component of (region ∖ U) lies
entirely inside or entirely outside the sum; one point test per component (does ``p − B`` meet
A?) classifies it. Only O(n + m) convex sums are built, the result is exact up to floating
point, and no arrangement code is needed beyond GEOS.

The fill also prunes: a segment in the interior of K is not on ∂(A ⊕ B) and gets no convex
sum (U still holds the boundary; what it leaves out lies in K). Most segments are such: two
C-shapes of 235 pieces each trace 1 500-3 500 segments in the clip region of a rotation, of
which 3 to 25 are on the boundary, half of them in a dense star of thin strips around the
origin whose union was two thirds of the cost. K is the sum of the operands' *cores* when both
have many pieces (:func:`polygon_core`: eroded by 1% of the size and simplified, about 15
segments a turn for the C-shape; their own sum is computed the same way and is exact, and
K ⊆ A ⊕ B since the cores lie in A and B), else a few translates ``A + b``.

Convex pieces of a grain are computed once: :func:`shapely.constrained_delaunay_triangles`
followed by a greedy Hertel-Mehlhorn merge (remove a diagonal whenever both of its end vertices
stay convex; at most 4x the optimal number of pieces). It already finds the family-specific
counts (pacman: 2-3 pieces, cross: 7 rectangles, C-shape: one per inner arc segment), so
no per-family pieces are coded; the caller may still supply pieces (they may overlap).
Zero-area pieces are dropped.

Robustness: GEOS may raise a TopologyException on nearly coincident edges; every boolean goes
through :func:`robust`, which retries with ``grid_size`` snapping (1e-12, then 1e-9 times the
geometry scale). Regularized booleans drop zero-width parts (a free "channel" of width zero,
i.e. an exact sliding fit, disappears): touching is allowed, but lower-dimensional free sets
are not kept.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import shapely
from shapely.errors import GEOSException
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

SNAP_STEPS = (1e-12, 1e-9)
"""Relative ``grid_size`` values tried after a GEOS TopologyException (times the geometry scale)."""
FILLS_MANY = 4
"""Fill translates of :func:`minkowski_sum` when the second operand has many pieces."""
MANY_PIECES = 32
"""Piece count of the second operand above which :func:`minkowski_sum` uses :data:`FILLS_MANY` fills
(and of a polygon above which :meth:`Decomposed.build` gives it a core)."""
CORE_DEPTH = 0.01
"""Depth of a polygon's core (:func:`polygon_core`) below its boundary, relative to its size."""


def robust(op: Callable[..., BaseGeometry], *geoms, scale: float = 1.0) -> BaseGeometry:
    """Apply a shapely overlay ``op`` (``union_all``, ``difference``, ``intersection``...).

    On :class:`shapely.errors.GEOSException` (e.g. a TopologyException on near-coincident
    edges) it is retried with ``grid_size = s * scale`` for ``s`` in :data:`SNAP_STEPS`.

    Parameters
    ----------
    op : callable
        A shapely function accepting ``grid_size=``.
    *geoms
        Its geometry arguments.
    scale : float
        Length scale of the geometry (nominal units), e.g. its bounding-box diagonal.
    """
    try:
        return op(*geoms)
    except GEOSException as first:
        for s in SNAP_STEPS:
            try:
                return op(*geoms, grid_size=s * scale)
            except GEOSException:
                continue
        raise first


def polygon_parts(geom: BaseGeometry | None) -> list[Polygon]:
    """The positive-area polygons of ``geom`` (lines and points from overlays are dropped)."""
    if geom is None or geom.is_empty:
        return []
    parts = shapely.get_parts(geom)
    out = []
    for p in parts:
        if isinstance(p, Polygon):
            if p.area > 0:
                out.append(p)
        elif hasattr(p, "geoms"):
            out.extend(polygon_parts(p))
    return out


def as_areal(geom: BaseGeometry | list | None) -> BaseGeometry:
    """``geom`` (or a list of polygons) reduced to its positive-area polygons (Polygon, MultiPolygon or empty)."""
    parts = geom if isinstance(geom, list) else polygon_parts(geom)
    if not parts:
        return Polygon()
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


# --- boundary data --------------------------------------------------------------------------
@dataclass(frozen=True)
class Boundary:
    """Oriented boundary of a polygonal region: material on the left of every edge.

    Attributes
    ----------
    start, end : ndarray (n, 2)
        Edge end points.
    normal : ndarray (n, 2)
        Unit outward normals of the edges.
    prev : ndarray (n,) of int
        Index of the edge that ends at vertex ``i`` (vertex ``i`` is ``start[i]``).
    convex : ndarray (n,) of bool
        Whether vertex ``i`` is convex (interior angle < pi).
    """

    start: np.ndarray
    end: np.ndarray
    normal: np.ndarray
    prev: np.ndarray
    convex: np.ndarray

    def rotated(self, rot: np.ndarray) -> "Boundary":
        """The boundary rotated by the 2x2 matrix ``rot`` (about the origin)."""
        return Boundary(self.start @ rot.T, self.end @ rot.T, self.normal @ rot.T, self.prev, self.convex)


def _ring_arrays(geom: BaseGeometry, merge: float) -> list[np.ndarray]:
    """Rings with material on the left (exteriors CCW, holes CW), closing point removed.

    Consecutive vertices closer than ``merge`` are merged: overlay results carry tiny edges
    whose normals are meaningless and would hide the convexity of the corner they sit in.
    """
    rings = []
    for poly in polygon_parts(geom):
        poly = shapely.orient_polygons(poly)
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:-1]
            while len(xy) >= 3:
                step = np.hypot(*(xy - np.roll(xy, 1, axis=0)).T)
                short = step <= merge
                if not short.any():
                    break
                short[np.flatnonzero(short)[1::2]] = False  # never drop two neighbours at once
                xy = xy[~short]
            if len(xy) >= 3:
                rings.append(xy)
    return rings


def boundary(geom: BaseGeometry, rel_merge: float = 1e-9) -> Boundary:
    """Oriented edges, outward normals and vertex convexity of a (multi)polygon.

    Vertices closer than ``rel_merge`` times the geometry size are merged. Vertices whose turn
    is convex *or straight* (|sin| < 1e-9) count as convex: over-including a vertex only adds
    a convex set ``v + piece`` that lies inside the sum, while missing one loses boundary.
    """
    x0, y0, x1, y1 = geom.bounds
    size = max(x1 - x0, y1 - y0)
    starts, ends, prevs, offset = [], [], [], 0
    for xy in _ring_arrays(geom, rel_merge * size):
        n = len(xy)
        starts.append(xy)
        ends.append(np.roll(xy, -1, axis=0))
        prevs.append(offset + (np.arange(n) - 1) % n)
        offset += n
    if not starts:
        z = np.zeros((0, 2))
        return Boundary(z, z, z, np.zeros(0, int), np.zeros(0, bool))
    start, end, prev = np.vstack(starts), np.vstack(ends), np.concatenate(prevs)
    d = end - start
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.column_stack([d[:, 1], -d[:, 0]]) / np.where(length > 0, length, 1.0)[:, None]
    d_in = d[prev]
    turn = d_in[:, 0] * d[:, 1] - d_in[:, 1] * d[:, 0]
    convex = turn > -1e-9 * length[prev] * length
    return Boundary(start, end, normal, prev, convex)


def cone_contains(n_in: np.ndarray, n_out: np.ndarray, nu: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Whether directions ``nu`` (m, 2) lie in the closed normal cones [n_in, n_out] (k, 2) of convex vertices.

    Returns a boolean (k, m) matrix. Cones are narrower than pi (convex vertices); ``tol``
    widens them slightly so that anti-parallel edges (exact contacts) are always included.
    """
    c1 = n_in[:, None, 0] * nu[None, :, 1] - n_in[:, None, 1] * nu[None, :, 0]
    c2 = nu[None, :, 0] * n_out[:, None, 1] - nu[None, :, 1] * n_out[:, None, 0]
    dot = (n_in + n_out) @ nu.T
    return (c1 >= -tol) & (c2 >= -tol) & (dot > -tol)


# --- convex decomposition -------------------------------------------------------------------
def _is_convex_turn(a: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float) -> bool:
    return (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) >= -tol


def convex_decomposition(poly: Polygon) -> list[np.ndarray]:
    """Convex pieces (CCW vertex arrays) whose union is ``poly``.

    Constrained Delaunay triangulation, then a greedy Hertel-Mehlhorn merge: a diagonal is
    removed when the merged polygon stays convex at both of its end points. Runs once per grain.
    """
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    tris = [shapely.orient_polygons(t) for t in tris if t.area > 0]
    coords = np.vstack([np.asarray(t.exterior.coords)[:-1] for t in tris])
    uniq, inverse = np.unique(coords, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    pieces: dict[int, list[int]] = {i: list(inverse[3 * i:3 * i + 3]) for i in range(len(tris))}
    owner = {}  # directed edge (u, v) -> piece id
    for pid, cyc in pieces.items():
        for k in range(3):
            owner[(cyc[k], cyc[(k + 1) % 3])] = pid
    tol = 1e-12 * float(np.ptp(uniq, axis=0).max()) ** 2
    diagonals = [(u, v) for (u, v) in owner if (v, u) in owner and u < v]
    # long diagonals first: merging across them removes the most area-splitting cuts
    diagonals.sort(key=lambda e: -float(np.hypot(*(uniq[e[0]] - uniq[e[1]]))))
    for u, v in diagonals:
        p, q = owner.get((u, v)), owner.get((v, u))
        if p is None or q is None or p == q:
            continue
        cp, cq = pieces[p], pieces[q]
        ip, iq = cp.index(u), cq.index(v)
        # cp: ... u, v ... ; cq: ... v, u ... ; merged = cp from v round to u, then cq after u up to before v
        a = cp[ip + 1:] + cp[:ip + 1]          # starts at v, ends at u
        b = cq[iq + 1:] + cq[:iq + 1]          # starts at u, ends at v
        merged = a + b[1:-1]
        n = len(merged)
        iu, iv = len(a) - 1, 0
        ok = True
        for i in (iu, iv):
            if not _is_convex_turn(uniq[merged[i - 1]], uniq[merged[i]], uniq[merged[(i + 1) % n]], tol):
                ok = False
                break
        if not ok:
            continue
        del pieces[q]
        pieces[p] = merged
        for k in range(n):
            owner[(merged[k], merged[(k + 1) % n])] = p
        owner.pop((u, v), None)
        owner.pop((v, u), None)
    out = []
    for cyc in pieces.values():
        xy = uniq[cyc]
        if shapely.Polygon(xy).area > 0:
            out.append(xy)
    return out


def strictly_convex(xy: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """A convex polygon as CCW vertices with no (nearly) collinear vertex.

    The edge merge of :func:`convex_sums` needs edge angles that increase strictly around the
    polygon: a collinear vertex turned slightly reflex by rounding (after a rotation) would
    shift the whole sum by an edge vector. Vertices turning by less than ``rel_tol`` (relative
    to the squared size) are removed.
    """
    hull = shapely.MultiPoint(xy).convex_hull
    if not isinstance(hull, Polygon):
        return np.zeros((0, 2))  # a degenerate piece
    xy = shapely.get_coordinates(shapely.orient_polygons(hull).exterior)[:-1]
    scale = float(np.ptp(xy, axis=0).max())
    while len(xy) > 3:
        a, c = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
        turn = (xy[:, 0] - a[:, 0]) * (c[:, 1] - xy[:, 1]) - (xy[:, 1] - a[:, 1]) * (c[:, 0] - xy[:, 0])
        flat = turn <= rel_tol * scale**2
        if not flat.any() or (~flat).sum() < 3:
            break
        xy = xy[~flat]
    return xy


def pieces_containing(pieces: Sequence[np.ndarray], points: np.ndarray, tol: float) -> np.ndarray:
    """For each point set row, the index of a convex piece containing all of its points.

    Parameters
    ----------
    pieces : sequence of (k_i, 2) CCW arrays
        Convex pieces.
    points : ndarray (m, p, 2)
        ``p`` points per query (an edge: its two end points; a vertex: one point).
    tol : float
        Absolute tolerance (nominal units).

    Returns
    -------
    ndarray (m,) of int, the lowest such index, ``-1`` where no piece contains the query.
    """
    best = np.full(len(points), -1)
    if len(points) == 0 or len(pieces) == 0:
        return best
    pad = _padded(pieces)
    d = np.roll(pad, -1, axis=1) - pad
    length = np.hypot(d[..., 0], d[..., 1])
    nrm = np.stack([d[..., 1], -d[..., 0]], axis=-1) / np.where(length > 0, length, 1.0)[..., None]
    off = np.einsum("kij,kij->ki", nrm, pad)
    # candidates: pieces whose bounding box (widened by tol) holds the query's bounding box
    tree = shapely.STRtree(shapely.polygons(pad))
    lo, hi = points.min(axis=1) - tol, points.max(axis=1) + tol
    q, k = tree.query(shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))
    inside = (np.einsum("cpj,cij->cpi", points[q], nrm[k]) - off[k][:, None] <= tol).all(axis=(1, 2))
    q, k = q[inside], k[inside]
    order = np.lexsort((k, q))
    first = order[np.concatenate([[True], np.diff(q[order]) > 0])] if len(order) else order
    best[q[first]] = k[first]
    return best


# --- convex building blocks -----------------------------------------------------------------
def convex_sums(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Minkowski sums of convex CCW polygons, row by row, by merging edges by angle: O(n + m).

    Parameters
    ----------
    p, q : ndarray (N, n, 2) and (N, m, 2)
        Vertices; rows may be padded by repeating their last vertex (zero-length edges), and a
        row of two points is a segment.

    Returns
    -------
    ndarray (N, n + m, 2)
        Vertices of the sums (CCW; repeated points where the inputs were padded).
    """
    def edges(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = np.roll(xy, -1, axis=1) - xy
        ang = np.mod(np.arctan2(e[..., 1], e[..., 0]), 2 * math.pi)
        ang[np.all(e == 0, axis=-1)] = np.inf
        # start at the bottom-most (then left-most) vertex: its outgoing edge has the smallest angle
        y = xy[..., 1]
        lowest = y == y.min(axis=1, keepdims=True)
        first = np.argmin(np.where(lowest, xy[..., 0], np.inf), axis=1)
        return e, ang, xy[np.arange(len(xy)), first]

    ep, ap, p0 = edges(p)
    eq, aq, q0 = edges(q)
    e = np.concatenate([ep, eq], axis=1)
    order = np.argsort(np.concatenate([ap, aq], axis=1), axis=1, kind="stable")
    e = np.take_along_axis(e, order[..., None], axis=1)
    walk = np.cumsum(e, axis=1)
    return (p0 + q0)[:, None] + np.concatenate([np.zeros((len(p), 1, 2)), walk[:, :-1]], axis=1)


def convex_sum(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Minkowski sum of two convex CCW polygons (k, 2) and (l, 2), duplicate vertices removed."""
    xy = convex_sums(p[None], q[None])[0]
    keep = np.any(np.abs(xy - np.roll(xy, 1, axis=0)) > 1e-14 * np.abs(xy).max(), axis=1)
    return xy[keep]


def sum_polygons(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """:func:`convex_sums` as shapely polygons, zero-area ones dropped."""
    if len(p) == 0:
        return np.empty(0, dtype=object)
    polys = shapely.polygons(convex_sums(p, q))
    return polys[shapely.area(polys) > 0]


def _padded(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Stack (k_i, 2) arrays into (N, k_max, 2) by repeating each array's last point."""
    kmax = max(len(a) for a in arrays)
    out = np.empty((len(arrays), kmax, 2))
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
        out[i, len(a):] = a[-1]
    return out


def shifted_parts(geom: BaseGeometry, shift: np.ndarray) -> np.ndarray:
    """The polygon parts of ``geom + shift`` (translated one by one: a valid MultiPolygon whose
    parts touch at a point can become self-intersecting when translated as a whole)."""
    parts = shapely.transform(np.array(polygon_parts(geom), dtype=object), lambda xy: xy + shift)
    bad = ~shapely.is_valid(parts)
    if bad.any():
        parts[bad] = shapely.make_valid(parts[bad])
    return parts


def translated_copies(geom: BaseGeometry, offsets: np.ndarray) -> np.ndarray:
    """``geom + offset`` for each row of ``offsets`` (polygon with holes, or multipolygon), vectorized."""
    if isinstance(geom, MultiPolygon):
        return shapely.multipolygons(np.stack([translated_copies(p, offsets) for p in geom.geoms], axis=1))
    poly = shapely.orient_polygons(geom)
    ext = np.asarray(poly.exterior.coords)
    shells = shapely.linearrings(ext[None] + offsets[:, None])
    if not poly.interiors:
        return shapely.polygons(shells)
    holes = np.stack([shapely.linearrings(np.asarray(r.coords)[None] + offsets[:, None])
                      for r in poly.interiors], axis=1)
    return shapely.polygons(shells, holes=holes)


# --- the sum --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Decomposed:
    """A polygon with its convex pieces and boundary, and which piece holds each edge/vertex.

    Attributes
    ----------
    polygon : Polygon
        The polygon.
    pieces : list of ndarray
        Convex pieces (CCW), possibly overlapping.
    boundary : Boundary
        Oriented boundary.
    edge_piece, vertex_piece : ndarray of int
        Piece containing each boundary edge / vertex.
    padded : ndarray (k, n_max, 2)
        The pieces stacked, padded by repeating each piece's last vertex.
    piece_area : ndarray (k,)
        Piece areas.
    core : Decomposed or None
        A polygon of far fewer pieces inside this one (:func:`polygon_core`), decomposed; its
        sums with other cores fill :func:`minkowski_sum`.
    """

    polygon: Polygon
    pieces: list
    boundary: Boundary
    edge_piece: np.ndarray
    vertex_piece: np.ndarray

    padded: np.ndarray
    piece_area: np.ndarray
    core: "Decomposed | None" = None

    @classmethod
    def build(cls, polygon: Polygon, pieces: Sequence[np.ndarray] | None = None,
              clean: bool = True) -> "Decomposed":
        """Decompose ``polygon`` (or use the given convex ``pieces``) and map edges to pieces.

        ``clean = False``: the given pieces are already strictly convex, CCW and of positive
        area (:func:`strictly_convex` is skipped). A polygon of more than :data:`MANY_PIECES`
        pieces also gets its :attr:`core` (:func:`polygon_core`) when that has at most half as
        many pieces.
        """
        raw = pieces if pieces is not None else convex_decomposition(polygon)
        if clean or pieces is None:
            pieces = [strictly_convex(np.asarray(p, float)) for p in raw]
            pieces = [p for p in pieces if len(p) >= 3 and shapely.Polygon(p).area > 0]
        bd = boundary(polygon)
        tol = 1e-9 * max(1.0, float(np.ptp(bd.start, axis=0).max()))
        ep = pieces_containing(pieces, np.stack([bd.start, bd.end], axis=1), tol)
        vp = pieces_containing(pieces, bd.start[:, None, :], tol)
        if (ep < 0).any() or (vp < 0).any():
            raise ValueError("convex pieces do not cover the polygon boundary")
        area = shapely.area(shapely.polygons(_padded(pieces)))
        core = None
        if len(pieces) > MANY_PIECES:
            inner = polygon_core(polygon, CORE_DEPTH * float(np.ptp(bd.start, axis=0).max()))
            if not inner.is_empty:
                core = cls.build(inner)
                core = core if 2 * len(core.pieces) <= len(pieces) else None
        return cls(polygon, pieces, bd, ep, vp, _padded(pieces), area, core)

    def rotated(self, angle: float) -> "Decomposed":
        """The same decomposition rotated by ``angle`` (rad) about the origin."""
        c, s = math.cos(angle), math.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        return Decomposed(_rotate_geom(self.polygon, rot), [p @ rot.T for p in self.pieces],
                          self.boundary.rotated(rot), self.edge_piece, self.vertex_piece,
                          self.padded @ rot.T, self.piece_area, None if self.core is None else self.core.rotated(angle))


def polygon_core(polygon: BaseGeometry, depth: float) -> BaseGeometry:
    """A polygon of few vertices inside ``polygon``: its erosion by ``depth`` simplified within
    ``0.9 depth`` (topology kept). Every point of the result is within 0.9 depth of the erosion,
    hence inside the polygon; empty when the erosion is."""
    eroded = polygon.buffer(-depth, quad_segs=2)
    if eroded.is_empty:
        return Polygon()
    return as_areal(shapely.simplify(eroded, 0.9 * depth, preserve_topology=True))


def _rotate_geom(geom: BaseGeometry, rot: np.ndarray) -> BaseGeometry:
    return shapely.transform(geom, lambda xy: xy @ rot.T)


def _probe_points(parts: np.ndarray, scale: float) -> np.ndarray:
    """One interior point per polygon of ``parts``, far from its boundary where it is not a sliver.

    ``point_on_surface`` first; where GEOS returns a boundary point (thin components), the
    incentre of the triangle of largest inradius of a constrained Delaunay triangulation (a
    disk of that radius lies in the polygon). Slivers below 1e-9 scale^2 (the size of the
    dropped channels) keep the first probe.
    """
    area = shapely.area(parts)
    pos = shapely.point_on_surface(parts)
    pts = shapely.get_coordinates(pos)
    big = np.flatnonzero((area > 1e-9 * scale**2) & (shapely.distance(pos, shapely.boundary(parts)) < 1e-9 * scale))
    if len(big):
        tris, owner = shapely.get_parts(shapely.constrained_delaunay_triangles(parts[big]), return_index=True)
        xy = shapely.get_coordinates(shapely.get_exterior_ring(tris)).reshape(-1, 4, 2)[:, :3]
        side = np.hypot(*(np.roll(xy, -1, axis=1) - xy).transpose(2, 0, 1))  # side k: vertex k to k+1
        opposite = np.roll(side, -1, axis=1)                                  # side opposite vertex k
        perimeter = side.sum(axis=1)
        inradius = 2.0 * shapely.area(tris) / np.where(perimeter > 0, perimeter, 1.0)
        centre = np.einsum("tk,tkj->tj", opposite, xy) / np.where(perimeter > 0, perimeter, 1.0)[:, None]
        order = np.lexsort((-inradius, owner))
        first = order[np.concatenate([[True], np.diff(owner[order]) > 0])]
        pts[big[owner[first]]] = centre[first]
    return pts


def _components(region: BaseGeometry, shell: BaseGeometry, obstacle: BaseGeometry, mover: BaseGeometry,
                scale: float) -> tuple[list[Polygon], np.ndarray]:
    """Components of ``region ∖ shell`` and whether each lies in ``obstacle ⊕ mover``
    (:func:`classify_components`)."""
    rest = polygon_parts(robust(shapely.difference, region, shell, scale=scale))
    if not rest:
        return rest, np.zeros(0, bool)
    pts = _probe_points(np.array(rest, dtype=object), scale)
    reflected = _rotate_geom(mover, -np.eye(2))
    probes = translated_copies(reflected, pts)
    shapely.prepare(obstacle)
    return rest, shapely.intersects(obstacle, probes)


def classify_components(region: BaseGeometry, shell: BaseGeometry, obstacle: BaseGeometry,
                        mover: BaseGeometry, scale: float) -> BaseGeometry:
    """Part of ``region`` in ``obstacle ⊕ mover``, given a shell ``U`` ⊆ sum with ∂(sum) ∩ region ⊆ U.

    Each component K of ``region ∖ U`` is inside the sum iff ``p − mover`` meets ``obstacle``
    for one interior point p of K (:func:`_probe_points`). Returns ``(U ∩ region) ∪ (inside
    components)``.
    """
    rest, hit = _components(region, shell, obstacle, mover, scale)
    inside_u = robust(shapely.intersection, region, shell, scale=scale)
    if not rest:
        return as_areal(inside_u)
    keep = [inside_u] + [r for r, h in zip(rest, hit) if h]
    return as_areal(robust(shapely.union_all, np.array(keep, dtype=object), scale=scale))


def convolution(ba: Boundary, bb: Boundary, region: BaseGeometry | None,
                a_edges: np.ndarray | None = None, a_vertices: np.ndarray | None = None,
                interior: BaseGeometry | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reduced-convolution segments of A and B that meet ``region``.

    Returns index arrays ``(edge_a, vertex_b, vertex_a, edge_b)``: segments ``e_A + v_B`` for
    convex vertices v_B whose normal cone holds the outward normal of e_A, and ``v_A + e_B``
    likewise. ``a_edges`` / ``a_vertices`` restrict the edges and convex vertices of A used.
    Segments in the interior of ``interior`` (a set known to lie inside A ⊕ B) are left out:
    they are not on the boundary of the sum.
    """
    ea_all = np.arange(len(ba.start)) if a_edges is None else a_edges
    va_all = np.flatnonzero(ba.convex) if a_vertices is None else a_vertices
    vb_all = np.flatnonzero(bb.convex)
    m = cone_contains(bb.normal[bb.prev][vb_all], bb.normal[vb_all], ba.normal[ea_all])
    i, j = np.nonzero(m)
    edge_a, vertex_b = ea_all[j], vb_all[i]
    m = cone_contains(ba.normal[ba.prev][va_all], ba.normal[va_all], bb.normal)
    i, j = np.nonzero(m)
    vertex_a, edge_b = va_all[i], j
    if region is not None or interior is not None:
        seg1 = np.stack([ba.start[edge_a], ba.end[edge_a]], axis=1) + bb.start[vertex_b][:, None]
        seg2 = np.stack([bb.start[edge_b], bb.end[edge_b]], axis=1) + ba.start[vertex_a][:, None]
        segs = shapely.linestrings(np.concatenate([seg1, seg2]))
        hit = np.ones(len(segs), bool)
        if region is not None:
            shapely.prepare(region)
            hit &= shapely.intersects(region, segs)
        if interior is not None and not interior.is_empty:
            shapely.prepare(interior)
            hit[hit] &= ~shapely.contains_properly(interior, segs[hit])
        k = len(seg1)
        edge_a, vertex_b = edge_a[hit[:k]], vertex_b[hit[:k]]
        vertex_a, edge_b = vertex_a[hit[k:]], edge_b[hit[k:]]
    return edge_a, vertex_b, vertex_a, edge_b


def minkowski_sum(a: Decomposed, b: Decomposed, region: BaseGeometry | None = None,
                  n_fill: int | None = None) -> BaseGeometry:
    """Exact ``(A ⊕ B) ∩ region`` for two decomposed polygons (reduced convolution, see module doc).

    Only convolution segments that meet ``region`` are covered (∂(A ⊕ B) ∩ region lies on
    them), by the sums of the convex pieces that hold their edge and vertex. The fill
    translates ``A + c`` are unioned first; segments in their interior are not on ∂(A ⊕ B) and
    get no piece sum (two C-shapes of 235 pieces each: 1468 pair sums, half of them a dense
    star of thin strips around the origin of the sum, which the fills cover).

    Parameters
    ----------
    a, b : Decomposed
        The operands (holes allowed).
    region : geometry, optional
        Clip region; default: the bounding box of the sum.
    n_fill : int, optional
        Number of translates ``A + c`` (c = centroids of B's largest pieces) used as fill;
        default :data:`FILLS_MANY` when B has more than :data:`MANY_PIECES` pieces, else 2.
    """
    region, shell, scale = _sum_shell(a, b, region, n_fill)
    return classify_components(region, shell, a.polygon, b.polygon, scale)


def minkowski_free(a: Decomposed, b: Decomposed, region: BaseGeometry, n_fill: int | None = None) -> BaseGeometry:
    """``region ∖ (A ⊕ B)``, exact: the components of ``region ∖ U`` outside the sum
    (:func:`minkowski_sum`, without forming the sum itself)."""
    region, shell, scale = _sum_shell(a, b, region, n_fill)
    rest, hit = _components(region, shell, a.polygon, b.polygon, scale)
    return as_areal([r for r, h in zip(rest, hit) if not h])


def _sum_shell(a: Decomposed, b: Decomposed, region: BaseGeometry | None,
               n_fill: int | None) -> tuple[BaseGeometry, BaseGeometry, float]:
    """``(region, U, scale)`` of :func:`minkowski_sum`: ``U ⊆ A ⊕ B`` holds ∂(A ⊕ B) ∩ region."""
    ba, bb = a.boundary, b.boundary
    scale = float(max(np.ptp(ba.start, axis=0).max(), np.ptp(bb.start, axis=0).max()))
    if region is None:
        lo = ba.start.min(0) + bb.start.min(0)
        hi = ba.start.max(0) + bb.start.max(0)
        region = shapely.box(*lo, *hi)
    if n_fill is None:
        n_fill = FILLS_MANY if len(b.pieces) > MANY_PIECES else 2
    if a.core is not None and b.core is not None:
        fill = minkowski_sum(a.core, b.core, region)  # inside A ⊕ B: the cores lie in A and B
    else:
        big = np.argsort(-b.piece_area)[:n_fill]
        fill = robust(shapely.union_all, np.concatenate([shifted_parts(a.polygon, b.pieces[i].mean(0))
                                                         for i in big]), scale=scale)
    edge_a, vertex_b, vertex_a, edge_b = convolution(ba, bb, region, interior=fill)
    pairs = np.unique(np.vstack([np.column_stack([a.edge_piece[edge_a], b.vertex_piece[vertex_b]]),
                                 np.column_stack([a.vertex_piece[vertex_a], b.edge_piece[edge_b]])]), axis=0)
    sums = sum_polygons(a.padded[pairs[:, 0]], b.padded[pairs[:, 1]])
    return region, robust(shapely.union_all, np.concatenate([sums, [fill]]), scale=scale), scale


def minkowski_sum_free(free: BaseGeometry, b: Decomposed, region: BaseGeometry,
                       skip_edge: Callable[[np.ndarray], np.ndarray] | None = None) -> BaseGeometry:
    """Exact ``(F ⊕ B) ∩ region`` for an arbitrary (multi)polygon F with no decomposition.

    Convolution segments ``e_F + v_B`` (meeting ``region``) are covered by
    ``e_F ⊕ piece(v_B)`` (a segment-polygon sum) and ``v_F + e_B`` by ``v_F + piece(e_B)``.
    ``skip_edge(points)`` marks edges (by midpoint) and vertices of F whose placements cannot
    reach ``region`` (e.g. on the clip boundary of F); they are left out, which is exact inside
    ``region`` (see :mod:`.exact`).
    """
    bf, bb = boundary(free), b.boundary
    if len(bf.start) == 0:
        return Polygon()
    scale = float(np.ptp(bb.start, axis=0).max())
    e_keep = np.ones(len(bf.start), bool) if skip_edge is None else ~skip_edge(0.5 * (bf.start + bf.end))
    v_keep = bf.convex & (np.ones(len(bf.start), bool) if skip_edge is None else ~skip_edge(bf.start))
    edge_f, vertex_b, vertex_f, edge_b = convolution(bf, bb, region, np.flatnonzero(e_keep), np.flatnonzero(v_keep))
    pe = np.unique(np.column_stack([edge_f, b.vertex_piece[vertex_b]]), axis=0)
    seg = np.stack([bf.start[pe[:, 0]], bf.end[pe[:, 0]]], axis=1)
    pv = np.unique(np.column_stack([vertex_f, b.edge_piece[edge_b]]), axis=0)
    moved = shapely.polygons(bf.start[pv[:, 0]][:, None] + b.padded[pv[:, 1]])  # padding: repeated points
    big = int(np.argmax(b.piece_area))
    geoms = [sum_polygons(seg, b.padded[pe[:, 1]]), moved, shifted_parts(free, b.pieces[big].mean(0))]
    shell = robust(shapely.union_all, np.concatenate(geoms), scale=scale)
    return classify_components(region, shell, free, b.polygon, scale)
