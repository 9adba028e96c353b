"""Seeded lattice packings of identical 2D grains in a rectangle, optionally compacted.

Grains sit at the nodes of a jittered lattice (square, or hexagonal: rows offset by half a cell
and sqrt(3)/2 apart) at uniformly random orientations, filled row by row from the floor up; the
top row takes a random subset of its cells. The lattice spacing is

    a = 2 R' + 2 sqrt(2) j,   R' ~ R + gap / 2,

with R the grain's circumscribed radius (about its reference origin), R' that of the grain
dilated by gap / 2 (:func:`offset_polygon`) and j the jitter amplitude (each grain moves by a
uniform offset in [-j, j]^2 from its node). Grains whose centres are at least 2 R + gap apart
never come within ``gap`` of each other, whatever their orientations, and no smaller spacing is
safe for arbitrary orientations: turn both grains so that their farthest points face each other
on the line of centres and the gap between them is d - 2 R. Rotations
alone cannot beat the circumscribed diameter; ``compact=True`` uses the drawn orientations.

Compaction places the grains one at a time in rows from the floor up, each row starting just
above the grains placed so far, from the left wall on even rows and the right wall on odd ones,
each grain one cell beyond the previous one: the grain is dropped straight down, pushed sideways
towards the row's starting wall, and dropped again, each move until it comes within ``gap`` of a
grain, an obstacle, the wall or the floor. The top row fills from its starting wall. The first contact of a translated polygon
is a vertex of one polygon meeting an edge of the other, so each move is the shortest ray along
the motion from the moving grain's vertices to the others' edges, or from the others' vertices
back to its edges (exact, vectorised with numpy), on the polygons dilated by gap / 2 (see
:func:`offset_polygon`). Grains only move forward along one axis at a time from a configuration
without overlap, so none passes through another and every gap stays >= ``gap``.

Returns the same :class:`~perifem.packing.random_2d.Packing2D` as random sequential addition, so
that a caller can switch between the two.
"""
from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from perifem.packing.random_2d import Packing2D, checked_request, place

LAYOUTS = ("square", "hexagonal")
QUAD_SEGS = 4


def offset_polygon(grain: Polygon, distance: float) -> Polygon:
    """A polygon containing the ``distance``-neighbourhood of ``grain`` (m).

    Shapely's buffer is inscribed in the exact offset (its arc vertices lie at ``distance``, its
    chords inside); buffering by distance / cos(pi / (4 QUAD_SEGS)) puts the chords outside, so
    polygons dilated by gap / 2 that do not overlap are at least ``gap`` apart.
    """
    if distance == 0:
        return grain
    return grain.buffer(distance / math.cos(math.pi / (4 * QUAD_SEGS)), quad_segs=QUAD_SEGS)


def lattice_packing(grain: Polygon, count: int, container: tuple[float, float, float, float], *,
                    seed: int, gap: float = 0.0, jitter: float = 0.05, layout: str = "square",
                    compact: bool = False, obstacles: list[Polygon] | None = None) -> Packing2D:
    """Place ``count`` copies of ``grain`` on a jittered lattice at random orientations.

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
    gap : float
        Minimum distance between grains, and to the walls and floor (m), >= 0.
    jitter : float
        Amplitude of each grain's random offset from its lattice node, in units of the
        circumscribed radius R, in [0, 1]; it widens the cells by 2 sqrt(2) jitter R.
    layout : {"square", "hexagonal"}
        Lattice without compaction: square cells, or rows offset by half a cell at sqrt(3)/2
        cell apart (15 % denser). Compaction always starts from square rows.
    compact : bool
        Push the grains sideways within rows, then drop them (see the module docstring).
    obstacles : list of Polygon, optional
        Grains already in the container (m): lattice nodes whose grain would come within
        ``gap`` of them stay empty, and compaction stops on them.

    Returns
    -------
    Packing2D
        ``fill_height`` is the top of the highest grain plus ``gap`` above the floor;
        ``packing_fraction`` = count |D| / (width * fill_height); ``attempts`` is the number of
        lattice nodes (with compaction: candidate grains) examined.

    Raises
    ------
    ValueError
        Invalid argument, or ``count`` above the number of grains the container holds.
    """
    xmin, ymin, xmax, ymax = checked_request(count, container, gap)
    width, height = xmax - xmin, ymax - ymin
    if not 0 <= jitter <= 1:
        raise ValueError(f"jitter = {jitter:g} is outside its valid range [0, 1] (units of the circumscribed radius)")
    if layout not in LAYOUTS:
        raise ValueError(f"layout = {layout!r} must be one of {LAYOUTS}")
    shape = _Shape(offset_polygon(grain, gap / 2), [offset_polygon(o, gap / 2) for o in obstacles or []])
    j = jitter * float(np.max(np.hypot(*np.asarray(grain.exterior.coords).T)))
    cell = 2 * shape.radius + 2 * math.sqrt(2) * j
    margin = shape.radius + gap / 2 + j  # node to wall
    inner = (xmin + margin, ymin + margin, xmax - margin, ymax - margin)
    if inner[2] < inner[0] or inner[3] < inner[1]:
        raise ValueError(f"container {width:.4g} m x {height:.4g} m is smaller than one lattice cell: "
                         f"a grain of circumscribed radius {shape.radius - gap / 2:.4g} m needs "
                         f"{2 * margin:.4g} m x {2 * margin:.4g} m")
    rng = np.random.default_rng(seed)
    if compact:
        walls = (xmin + gap / 2, ymin + gap / 2, xmax - gap / 2)
        angles, positions, examined = _compact(shape, count, inner, cell, j, walls, rng)
    else:
        nodes, row = _lattice_nodes(inner, cell, layout)
        angles = rng.uniform(0.0, 2 * np.pi, len(nodes))
        positions = nodes + rng.uniform(-j, j, nodes.shape)
        free = shape.free(angles, positions)
        _check_capacity(count, int(np.count_nonzero(free)), f"{int(row.max()) + 1} rows of {layout} cells of side {cell:.4g} m")
        order = np.lexsort((rng.random(len(nodes)), row))  # rows from the floor up, a random subset of the last
        chosen = order[free[order]][:count]
        chosen = chosen[np.lexsort((positions[chosen, 0], row[chosen]))]
        angles, positions, examined = angles[chosen], positions[chosen], len(nodes)
    top = float(shapely.bounds(place(grain, angles, positions))[:, 3].max()) + gap - ymin
    return Packing2D(angles, positions, top, count * grain.area / (width * top), examined)


def _check_capacity(count: int, capacity: int, what: str) -> None:
    if count > capacity:
        raise ValueError(f"count = {count} exceeds the {capacity} grains that fit the container ({what}); "
                         "lower count or enlarge the container")


def _lattice_nodes(box: tuple[float, float, float, float], cell: float, layout: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Lattice nodes inside ``box`` (centred horizontally, from its bottom up) and their row index."""
    x0, y0, x1, y1 = box
    pitch = cell * (math.sqrt(3) / 2 if layout == "hexagonal" else 1.0)
    eps = 1e-9 * cell  # rounding slack
    n_rows = int(math.floor((y1 - y0 + eps) / pitch)) + 1
    n_cols = int(math.floor((x1 - x0 + eps) / cell)) + 1
    r, c = np.meshgrid(np.arange(n_rows), np.arange(n_cols), indexing="ij")
    shift = 0.5 * (r % 2) if layout == "hexagonal" else np.zeros(r.shape)
    x = x0 + 0.5 * (x1 - x0 - (n_cols - 1) * cell) + cell * (c + shift)
    keep = x <= x1 + eps
    return np.stack([x, y0 + pitch * r], -1)[keep], r[keep]


def _compact(shape: "_Shape", count: int, inner: tuple[float, float, float, float], cell: float, j: float,
             walls: tuple[float, float, float], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
    """Grains dropped, pushed sideways and dropped again, one at a time, in rows from the floor up.

    ``walls`` = (left, floor, right): the lines that the dilated grains may touch (see the module
    docstring for the order of moves).
    """
    x0, y0, x1, y1 = inner
    left, floor, right = walls
    fixed_v, fixed_e = shape.ov, shape.oe
    angles, positions, examined, y, r = [], [], 0, y0, 0
    while len(angles) < count:
        if y > y1:
            _check_capacity(count, len(angles), f"{r} compacted rows")
        sign = 1.0 if r % 2 == 0 else -1.0  # push along -x (even rows) or +x (odd rows)
        frame = np.array([[0.0, sign], [1.0, 0.0]])  # (x, y) -> (y, sign x): the push is along -y
        top, x = -np.inf, x0 if sign > 0 else x1
        while (x <= x1 if sign > 0 else x >= x0) and len(angles) < count:
            a, z = rng.uniform(0.0, 2 * np.pi, 1), np.array([[x, y]]) + rng.uniform(-j, j, (1, 2))
            examined += 1
            x += sign * cell
            if not shape.free(a, z)[0]:
                continue
            for step in ("drop", "push", "drop"):
                V, E = shape.pose(a, z)
                if step == "drop":
                    z[0, 1] -= _slide(V, E, floor, fixed_v, fixed_e, cell)[0]
                else:
                    z[0, 0] -= sign * _slide(V @ frame, E @ frame, sign * (left if sign > 0 else right),
                                             fixed_v @ frame, fixed_e @ frame, cell)[0]
            V, E = shape.pose(a, z)
            fixed_v, fixed_e = np.concatenate([fixed_v, V[0]]), np.concatenate([fixed_e, E[0]])
            angles.append(a[0])
            positions.append(z[0])
            top = max(top, float(V[..., 1].max()))
            x = z[0, 0] + sign * cell
        # next row just above this one's grains (a row left empty by obstacles: one cell up)
        y = y + cell if top == -np.inf else max(y, top + shape.radius + j + 1e-9 * cell)
        r += 1
    return np.array(angles), np.array(positions), examined


class _Shape:
    """Vertices and edges of the dilated grain and obstacles, for the exact sliding contacts."""

    def __init__(self, body: Polygon, obstacles: list[Polygon]):
        self.body, self.obstacles = body, obstacles
        self.verts, self.edges = _rings(body)
        self.radius = float(np.max(np.hypot(*self.verts.T)))
        rings = [_rings(o) for o in obstacles]
        self.ov = np.concatenate([v for v, _ in rings]) if rings else np.empty((0, 2))
        self.oe = np.concatenate([e for _, e in rings]) if rings else np.empty((0, 2, 2))
        self.tree = shapely.STRtree(obstacles) if obstacles else None

    def pose(self, angles: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Placed vertices (n, nv, 2) and edges (n, ne, 2, 2)."""
        c, s = np.cos(angles), np.sin(angles)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        V = np.einsum("nij,vj->nvi", rot, self.verts) + positions[:, None, :]
        E = np.einsum("nij,ekj->neki", rot, self.edges) + positions[:, None, None, :]
        return V, E

    def free(self, angles: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Which placed grains keep the gap to every obstacle."""
        ok = np.ones(len(angles), dtype=bool)
        if self.tree is not None:
            ok[self.tree.query(place(self.body, angles, positions), predicate="intersects")[0]] = False
        return ok


def _rings(poly: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (nv, 2) and edges (ne, 2, 2) of a polygon's boundary, holes included."""
    coords = [np.asarray(r.coords) for r in shapely.get_rings(poly)]
    verts = np.concatenate([c[:-1] for c in coords])
    edges = np.concatenate([np.stack([c[:-1], c[1:]], axis=1) for c in coords])
    return verts, edges


def _rise(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """For each point (p, 2) and edge (e, 2, 2): height of the edge above the point on the point's
    vertical line, shape (p, e); inf where the line misses the edge (vertical edges never hit)."""
    ax, ay, bx, by = edges[:, 0, 0], edges[:, 0, 1], edges[:, 1, 0], edges[:, 1, 1]
    lo, hi = np.minimum(ax, bx), np.maximum(ax, bx)
    px = points[:, :1]
    hit = (px >= lo) & (px <= hi) & (hi > lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = ay + (px - ax) * (by - ay) / (bx - ax)
    return np.where(hit, y - points[:, 1:], np.inf)


def _slide(V: np.ndarray, E: np.ndarray, floor: float, OV: np.ndarray, OE: np.ndarray, window: float) -> np.ndarray:
    """Move grains down (-y) one after the other, in index order, until first contact.

    Parameters
    ----------
    V, E : ndarray, shapes (n, nv, 2) and (n, ne, 2, 2)
        Vertices and edges of the (dilated) grains, modified in place.
    floor : float
        Height of the floor line.
    OV, OE : ndarray, shapes (m, 2) and (k, 2, 2)
        Vertices and edges of fixed obstacles.
    window : float
        Search distance (m): others farther below are only looked at when nothing nearer stops
        the grain (an optimisation; the result is exact either way).

    Returns
    -------
    ndarray, shape (n,)
        Distance each grain moved (>= 0).
    """
    n = len(V)
    xlo, xhi = V[..., 0].min(1), V[..., 0].max(1)  # constant under vertical moves
    near = (xlo[:, None] <= xhi[None, :]) & (xhi[:, None] >= xlo[None, :])
    np.fill_diagonal(near, False)
    near_oe = (OE[:, :, 0].min(1) <= xhi[:, None]) & (OE[:, :, 0].max(1) >= xlo[:, None])
    near_ov = (OV[:, 0] <= xhi[:, None]) & (OV[:, 0] >= xlo[:, None])
    oe_lo, oe_hi, ov_y = OE[:, :, 1].min(1), OE[:, :, 1].max(1), OV[:, 1]
    lo, hi = V[..., 1].min(1), V[..., 1].max(1)
    tol = 1e-12 * (np.ptp(V[..., 1]) + np.ptp(V[..., 0]) + abs(floor))
    moved = np.zeros(n)
    for k in range(n):
        s = np.inf
        for reach in (window, np.inf):
            others = near[k] & (lo < hi[k]) & (hi >= lo[k] - reach)  # not behind, within reach
            oe = near_oe[k] & (oe_lo < hi[k]) & (oe_hi >= lo[k] - reach)
            ov = near_ov[k] & (ov_y < hi[k]) & (ov_y >= lo[k] - reach)
            down = -_rise(V[k], np.concatenate([E[others].reshape(-1, 2, 2), OE[oe]]))
            up = _rise(np.concatenate([V[others].reshape(-1, 2), OV[ov]]), E[k])
            s = min(lo[k] - floor, down[down >= -tol].min(initial=np.inf), up[up >= -tol].min(initial=np.inf))
            if s <= reach:
                break
        moved[k] = max(s, 0.0)
        V[k, :, 1] -= moved[k]
        E[k, :, :, 1] -= moved[k]
        lo[k] -= moved[k]
        hi[k] -= moved[k]
    return moved
