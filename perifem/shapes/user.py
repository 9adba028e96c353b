"""The user's own grain shapes: a 2D outline or a 3D closed surface read from a file, checked and normalized.

Formats (chosen by the file's extension)
----------------------------------------
2D outline
    ``.wkt``: a ``POLYGON`` (holes allowed) or a ``MULTIPOLYGON`` of one polygon.
    ``.geojson`` / ``.json``: a ``Polygon`` or one-polygon ``MultiPolygon`` geometry, a
    ``Feature`` holding one, or a ``FeatureCollection`` of exactly one such feature.
    ``.csv``: one vertex per row, columns ``x, y`` (a header row naming them is optional; other
    columns are then ignored; ``#`` starts a comment). The outline only: holes need WKT or GeoJSON.
    The ring may be closed (last vertex = first) or not; either orientation is accepted.
3D closed surface
    ``.stl``, ``.obj``, ``.msh`` (read with meshio): triangles (quadrilaterals are split in two);
    coincident vertices are merged. The surface must be closed, manifold and consistently
    oriented; a closed surface inside it bounds a cavity (allowed, like a hole in 2D). Which way
    the triangles face is free: each closed component is turned to face out of the solid.

Defects raise :class:`ShapeFileError` naming the file and the defect (and where it is): a
non-finite coordinate, too few vertices, zero area or volume, several parts, a self-intersecting
or self-touching outline (with the point), a hole outside the outline, an open surface or a
non-manifold edge or vertex (with its coordinates), inconsistent orientation. Self-intersection
of a 3D surface is not detected.

Normalization (the convention of the built-in families)
-------------------------------------------------------
A shape is translated so that its centroid (of area in 2D, of volume in 3D) is at the origin,
and scaled so that its *outer radius*, the largest distance of a vertex from the centroid, is 1.
Its orientation is kept. The file's units therefore do not matter: like a family member, the
result is a nominal shape, which a scene scales by the grain's ``size`` (m, then its outer
radius), and on which accessibility runs (voxel sizes and offsets are in units of the outer
radius). File coordinates are ``nominal * scale + centroid`` (:attr:`UserPolygon.scale`,
:attr:`UserPolygon.centroid`).
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import MultiPolygon, Polygon

POLYGON_SUFFIXES = (".wkt", ".geojson", ".json", ".csv")
SURFACE_SUFFIXES = (".stl", ".obj", ".msh")
SYMMETRY_MAX = 12
"""Largest cyclic symmetry order looked for in a 2D outline."""
SYMMETRY_TOL = 1e-9
"""A rotation is a symmetry when it moves less than this fraction of the area."""


class ShapeFileError(ValueError):
    """A shape file that cannot be a grain: the message names the file and the defect."""

    def __init__(self, path: str | Path, defect: str) -> None:
        self.path, self.defect = Path(path), defect
        super().__init__(f"{path}: {defect}")


@dataclass(frozen=True)
class UserPolygon:
    """A checked 2D grain outline at nominal size (centroid at the origin, outer radius 1).

    Attributes
    ----------
    source : Path
        The file it was read from.
    polygon : shapely.Polygon
        The nominal outline (holes allowed), counter-clockwise exterior.
    centroid : ndarray (2,)
        Centroid in file coordinates.
    scale : float
        Outer radius in file units.
    symmetry : int
        Order of the cyclic symmetry about the centroid found in the outline (1: none), at most
        :data:`SYMMETRY_MAX`.
    """

    source: Path
    polygon: Polygon
    centroid: np.ndarray
    scale: float
    symmetry: int

    dim = 2

    @property
    def measure(self) -> float:
        """Nominal area (outer radius 1)."""
        return float(self.polygon.area)


@dataclass(frozen=True)
class UserSurface:
    """A checked 3D closed surface at nominal size (volume centroid at the origin, outer radius 1).

    Attributes
    ----------
    source : Path
        The file it was read from.
    points : ndarray (m, 3)
        Nominal vertices.
    triangles : ndarray (t, 3)
        Vertex indices, counter-clockwise seen from outside the solid (into a cavity on a
        cavity's boundary).
    components : ndarray (t,)
        Closed component of each triangle: 0 is the outer boundary, 1, 2, ... cavities.
    centroid : ndarray (3,)
        Volume centroid in file coordinates.
    scale : float
        Outer radius in file units.
    """

    source: Path
    points: np.ndarray
    triangles: np.ndarray
    components: np.ndarray
    centroid: np.ndarray
    scale: float

    dim = 3

    @property
    def measure(self) -> float:
        """Nominal volume (outer radius 1), by the divergence theorem."""
        return float(_signed_volumes(self.points, self.triangles).sum())

    @property
    def cavities(self) -> int:
        """Number of cavities."""
        return int(self.components.max())


def shape_dim(path: str | Path) -> int:
    """Dimension of the shape a file holds, from its extension (2 or 3).

    Raises
    ------
    ShapeFileError
        An unknown extension (the message lists the known ones).
    """
    suffix = Path(path).suffix.lower()
    if suffix in POLYGON_SUFFIXES:
        return 2
    if suffix in SURFACE_SUFFIXES:
        return 3
    raise ShapeFileError(path, f"unknown shape-file extension {suffix!r}: use {', '.join(POLYGON_SUFFIXES)} "
                               f"(2D outline) or {', '.join(SURFACE_SUFFIXES)} (3D closed surface)")


def read_shape(path: str | Path) -> UserPolygon | UserSurface:
    """Read, check and normalize a shape file (module docstring): 2D or 3D by its extension."""
    return read_polygon(path) if shape_dim(path) == 2 else read_surface(path)


# --- 2D -----------------------------------------------------------------------------------------
def _text(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as err:
        raise ShapeFileError(path, f"cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ShapeFileError(path, "is not a text file") from None


def _csv_ring(path: Path, text: str) -> np.ndarray:
    """Vertices of a vertex CSV (module docstring)."""
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if line:
            rows.append((number, [c.strip() for c in line.split(",")]))
    if not rows:
        raise ShapeFileError(path, "no vertices")
    cols = (0, 1)
    first = [c.lower() for c in rows[0][1]]
    try:
        [float(c) for c in first[:2]]
    except ValueError:
        if "x" not in first or "y" not in first:
            raise ShapeFileError(path, f"line {rows[0][0]}: the header {rows[0][1]} must name the columns x and y")
        cols = (first.index("x"), first.index("y"))
        rows = rows[1:]
    xy = np.empty((len(rows), 2))
    for k, (number, cells) in enumerate(rows):
        if len(cells) <= max(cols):
            raise ShapeFileError(path, f"line {number}: {len(cells)} column(s), expected x and y")
        for j, c in enumerate(cols):
            try:
                xy[k, j] = float(cells[c])
            except ValueError:
                raise ShapeFileError(path, f"line {number}: {cells[c]!r} is not a number") from None
            if not math.isfinite(xy[k, j]):
                raise ShapeFileError(path, f"line {number}: {'xy'[j]} = {cells[c]} is not finite")
    return xy


def _geojson_geometry(path: Path, text: str) -> Any:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ShapeFileError(path, f"not valid JSON: {err}") from None
    if not isinstance(data, dict) or "type" not in data:
        raise ShapeFileError(path, "not a GeoJSON object (no 'type')")
    if data["type"] == "FeatureCollection":
        features = data.get("features") or []
        if len(features) != 1:
            raise ShapeFileError(path, f"several parts: a FeatureCollection of {len(features)} features "
                                       "(a grain is one feature holding one polygon)")
        data = features[0]
    if data.get("type") == "Feature":
        data = data.get("geometry") or {}
    if data.get("type") not in ("Polygon", "MultiPolygon"):
        raise ShapeFileError(path, f"expected a Polygon geometry, got {data.get('type')!r}")
    try:
        return shapely.geometry.shape(data)
    except (ValueError, TypeError, shapely.errors.ShapelyError) as err:
        raise ShapeFileError(path, f"invalid GeoJSON polygon: {err}") from None


def _clean_ring(path: Path, coords: np.ndarray, name: str) -> np.ndarray:
    """Finite vertices with consecutive repeats and the closing vertex removed; at least 3."""
    bad = np.flatnonzero(~np.isfinite(coords).all(axis=1))
    if len(bad):
        raise ShapeFileError(path, f"vertex {bad[0] + 1} of the {name} is not finite ({coords[bad[0]].tolist()})")
    keep = np.concatenate([[True], np.any(coords[1:] != coords[:-1], axis=1)])
    ring = coords[keep]
    if len(ring) > 1 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]
    if len(ring) < 3:
        raise ShapeFileError(path, f"too few vertices: the {name} has {len(ring)} distinct vertices (at least 3)")
    return ring


_REASONS = (
    ("Ring Self-intersection", "the boundary touches itself at {at} (a grain is one connected polygon)"),
    ("Self-intersection", "self-intersecting boundary at {at}"),
    ("Hole lies outside shell", "a hole lies outside the outline, at {at}"),
    ("Interior is disconnected", "several parts: the holes cut the grain apart at {at}"),
    ("Nested holes", "a hole lies inside another hole, at {at}"),
)


def _invalid(path: Path, poly: Polygon) -> ShapeFileError:
    reason = shapely.is_valid_reason(poly)
    match = re.search(r"\[([-+0-9.eE]+) ([-+0-9.eE]+)\]", reason)
    at = f"({float(match.group(1)):.6g}, {float(match.group(2)):.6g})" if match else "an unknown point"
    for key, text in _REASONS:
        if reason.startswith(key):
            return ShapeFileError(path, text.format(at=at))
    return ShapeFileError(path, f"invalid polygon: {reason}")


def check_polygon(geom: Any, path: str | Path) -> Polygon:
    """A valid polygon of positive area from ``geom`` (a polygon, a one-polygon MultiPolygon or an
    ``(n, 2)`` vertex array), or :class:`ShapeFileError` naming the defect."""
    path = Path(path)
    if isinstance(geom, MultiPolygon):
        if len(geom.geoms) != 1:
            raise ShapeFileError(path, f"several parts: a MultiPolygon of {len(geom.geoms)} polygons "
                                       "(a grain is one connected polygon)")
        geom = geom.geoms[0]
    if isinstance(geom, np.ndarray):
        rings = [geom]
    elif isinstance(geom, Polygon):
        if geom.is_empty:
            raise ShapeFileError(path, "no vertices")
        rings = [np.asarray(r.coords)[:, :2] for r in (geom.exterior, *geom.interiors)]
    else:
        raise ShapeFileError(path, f"expected a polygon, got {geom.geom_type}")
    names = ["outline"] + [f"hole {j}" for j in range(1, len(rings))]
    rings = [_clean_ring(path, r, name) for r, name in zip(rings, names)]
    for ring, name in zip(rings, names):
        spread = np.linalg.svd(ring - ring.mean(axis=0), compute_uv=False)
        if not spread[1] > 1e-12 * spread[0]:
            raise ShapeFileError(path, f"zero area: the vertices of the {name} lie on one line")
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        raise _invalid(path, poly)
    return shapely.orient_polygons(poly)


def cyclic_symmetry(poly: Polygon, max_order: int = SYMMETRY_MAX, tol: float = SYMMETRY_TOL) -> int:
    """Largest ``k <= max_order`` such that the rotation by ``2 pi / k`` about the origin maps ``poly``
    onto itself (to ``tol`` of its area); 1 when there is none."""
    for k in range(max_order, 1, -1):
        rot = shapely.affinity.rotate(poly, 2 * math.pi / k, origin=(0.0, 0.0), use_radians=True)
        if shapely.symmetric_difference(rot, poly).area <= tol * poly.area:
            return k
    return 1


def read_polygon(path: str | Path) -> UserPolygon:
    """Read a 2D outline (WKT, GeoJSON or vertex CSV), check it and normalize it (module docstring).

    Raises
    ------
    ShapeFileError
        An unreadable file or a defect, named with the file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if shape_dim(path) != 2:
        raise ShapeFileError(path, f"a {suffix} file holds a 3D surface; a 2D outline is {', '.join(POLYGON_SUFFIXES)}")
    text = _text(path)
    if suffix == ".csv":
        geom = _csv_ring(path, text)
    elif suffix == ".wkt":
        try:
            with np.errstate(invalid="ignore"):  # NaN coordinates are reported below, by vertex
                geom = shapely.from_wkt(text.strip())
        except shapely.errors.ShapelyError as err:
            raise ShapeFileError(path, f"not valid WKT: {err}") from None
    else:
        geom = _geojson_geometry(path, text)
    poly = check_polygon(geom, path)
    c = np.asarray(poly.centroid.coords[0])
    moved = shapely.affinity.translate(poly, -c[0], -c[1])
    scale = float(np.sqrt((shapely.get_coordinates(moved) ** 2).sum(axis=1)).max())
    nominal = shapely.affinity.scale(moved, 1 / scale, 1 / scale, origin=(0.0, 0.0))
    return UserPolygon(path, nominal, c, scale, cyclic_symmetry(nominal))


# --- 3D -----------------------------------------------------------------------------------------
def _signed_volumes(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    p = points[triangles]
    return np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0


def _read_triangles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points and triangles of a surface-mesh file (meshio), coincident points merged."""
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as err:  # meshio raises many kinds (ReadError, ValueError, KeyError, ...)
        raise ShapeFileError(path, f"cannot read as a surface mesh: {type(err).__name__}: {err}") from None
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ShapeFileError(path, "points are not 3D: a 2D grain outline is a .wkt, .geojson or .csv file")
    tris, volume_cells = [], []
    for block in mesh.cells:
        data = np.asarray(block.data, dtype=np.int64)
        if block.type == "triangle":
            tris.append(data)
        elif block.type == "quad":
            tris += [data[:, [0, 1, 2]], data[:, [0, 2, 3]]]
        elif block.type in ("tetra", "hexahedron", "wedge", "pyramid"):
            volume_cells.append(block.type)
        elif block.type not in ("vertex", "line"):
            raise ShapeFileError(path, f"unsupported cell type {block.type!r} (triangles or quadrilaterals)")
    if not tris:
        what = f"a volume mesh ({', '.join(volume_cells)}) without its" if volume_cells else "no"
        raise ShapeFileError(path, f"{what} surface triangles")
    tri = np.vstack(tris)
    used = np.unique(tri)
    bad = used[~np.isfinite(points[used]).all(axis=1)]
    if len(bad):
        raise ShapeFileError(path, f"vertex {bad[0]} is not finite ({points[bad[0]].tolist()})")
    unique, inverse = np.unique(points[used], axis=0, return_inverse=True)
    index = np.empty(points.shape[0], dtype=np.int64)
    index[used] = inverse.ravel()
    return unique, index[tri]


def _at(points: np.ndarray, i: int) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in points[i]) + ")"


def _check_edges(path: Path, points: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed, manifold and consistently oriented, or :class:`ShapeFileError` naming an edge.

    Returns the two triangles of every edge, ``(e, 2)``, and the edge's vertices, ``(e, 2)``.
    """
    nt = len(tri)
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    owner = np.tile(np.arange(nt), 3)
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    for wrong, text in ((counts == 1, "open surface: the edge {e} belongs to one triangle only"),
                        (counts > 2, "non-manifold edge {e}: it is shared by {m} triangles")):
        if wrong.any():
            k = int(np.flatnonzero(wrong[inverse])[0])
            a, b = key[k]
            edge = f"{_at(points, a)} - {_at(points, b)}"
            raise ShapeFileError(path, text.format(e=edge, m=counts[inverse[k]])
                                 + f" ({int(wrong.sum())} such edge(s))")
    order = np.argsort(inverse, kind="stable")
    first, second = order[0::2], order[1::2]
    same = directed[first, 0] == directed[second, 0]
    if same.any():
        k = int(np.flatnonzero(same)[0])
        a, b = directed[first[k]]
        raise ShapeFileError(path, f"inconsistent orientation: triangles {owner[first[k]]} and {owner[second[k]]} "
                                   f"both run the edge {_at(points, a)} -> {_at(points, b)} in the same direction "
                                   f"({int(same.sum())} such edge(s))")
    return np.column_stack([owner[first], owner[second]]), key[first]


def _check_vertices(path: Path, points: np.ndarray, tri: np.ndarray, pairs: np.ndarray, edges: np.ndarray) -> None:
    """Every vertex's triangles form one fan (else the surface touches itself at that vertex)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nt = len(tri)

    def corner(t: np.ndarray, v: np.ndarray) -> np.ndarray:
        return 3 * t + np.argmax(tri[t] == v[:, None], axis=1)

    rows = np.concatenate([corner(pairs[:, 0], edges[:, 0]), corner(pairs[:, 0], edges[:, 1])])
    cols = np.concatenate([corner(pairs[:, 1], edges[:, 0]), corner(pairs[:, 1], edges[:, 1])])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * nt, 3 * nt))
    _, label = connected_components(graph, directed=False)
    vertex_label = np.unique(np.column_stack([tri.ravel(), label]), axis=0)
    fans = np.bincount(vertex_label[:, 0], minlength=len(points))
    if (fans > 1).any():
        v = int(np.flatnonzero(fans > 1)[0])
        raise ShapeFileError(path, f"non-manifold vertex {_at(points, v)}: the surface touches itself there "
                                   f"({int((fans > 1).sum())} such vertex(es))")


def _inside(point: np.ndarray, triangles: np.ndarray) -> bool:
    """Whether ``point`` is enclosed by the closed triangle set (parity along a generic ray)."""
    d = np.array([0.5773, 0.5821, 0.5725])
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = point - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return bool(np.count_nonzero(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)) % 2)


def _components(path: Path, points: np.ndarray, tri: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Closed components, 0 the outer boundary and 1.. the cavities; several solids are refused."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nt = len(tri)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nt, nt))
    n, label = connected_components(graph, directed=False)
    if n == 1:
        return np.zeros(nt, dtype=np.int64)
    probes = [points[tri[np.flatnonzero(label == k)[0], 0]] for k in range(n)]
    depth = np.array([sum(_inside(probes[k], points[tri[label == j]]) for j in range(n) if j != k)
                      for k in range(n)])
    if np.count_nonzero(depth == 0) > 1:
        raise ShapeFileError(path, f"several parts: {np.count_nonzero(depth == 0)} separate closed surfaces "
                                   "(a grain is one solid; cavities inside it are allowed)")
    if (depth > 1).any():
        k = int(np.flatnonzero(depth > 1)[0])
        raise ShapeFileError(path, f"several parts: the closed surface through {_at(points, tri[label == k][0, 0])} "
                                   "lies inside a cavity")
    outer = int(np.flatnonzero(depth == 0)[0])
    relabel = np.empty(n, dtype=np.int64)
    relabel[outer] = 0
    relabel[[k for k in range(n) if k != outer]] = np.arange(1, n)
    return relabel[label]


def check_surface(points: np.ndarray, triangles: np.ndarray, path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Check a triangle surface (module docstring) and orient it outward.

    Returns
    -------
    triangles : ndarray (t, 3)
        Oriented outward (into the cavities on their boundaries).
    components : ndarray (t,)
        0 for the outer boundary, 1.. for the cavities.
    """
    path = Path(path)
    tri = np.asarray(triangles, dtype=np.int64)
    if len(tri) < 4:
        raise ShapeFileError(path, f"too few triangles: {len(tri)} (a closed surface has at least 4)")
    degenerate = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 2] == tri[:, 0])
    if degenerate.any():
        k = int(np.flatnonzero(degenerate)[0])
        raise ShapeFileError(path, f"degenerate triangle {k}: a repeated vertex {_at(points, tri[k, 0])} "
                                   f"({int(degenerate.sum())} such triangle(s))")
    pairs, edges = _check_edges(path, points, tri)
    _check_vertices(path, points, tri, pairs, edges)
    comp = _components(path, points, tri, pairs)
    vol = _signed_volumes(points, tri)
    extent = float(np.ptp(points, axis=0).max())
    for k in range(int(comp.max()) + 1):
        mine = comp == k
        v = vol[mine].sum()
        if not abs(v) > 1e-12 * extent**3:
            where = "the surface" if k == 0 else f"the cavity through {_at(points, tri[mine][0, 0])}"
            raise ShapeFileError(path, f"zero volume: {where} encloses no volume")
        if (v < 0) == (k == 0):
            tri[mine] = tri[mine][:, ::-1]
    return tri, comp


def read_surface(path: str | Path) -> UserSurface:
    """Read a closed surface (STL, OBJ or MSH), check it and normalize it (module docstring).

    Raises
    ------
    ShapeFileError
        An unreadable file or a defect, named with the file.
    """
    path = Path(path)
    if shape_dim(path) != 3:
        raise ShapeFileError(path, f"a {path.suffix} file holds a 2D outline; a 3D surface is "
                                   f"{', '.join(SURFACE_SUFFIXES)}")
    if not path.is_file():
        raise ShapeFileError(path, "no such file")
    points, tri = _read_triangles(path)
    if len(points) < 4:
        raise ShapeFileError(path, f"too few vertices: {len(points)} (a closed surface has at least 4)")
    tri, comp = check_surface(points, tri, path)
    vol = _signed_volumes(points, tri)
    p = points[tri]
    centroid = (vol[:, None] * p.sum(axis=1)).sum(axis=0) / (4.0 * vol.sum())
    used = np.unique(tri)
    moved = points - centroid
    scale = float(np.sqrt((moved[used] ** 2).sum(axis=1)).max())
    index = np.full(len(points), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return UserSurface(path, moved[used] / scale, index[tri], comp, centroid, scale)
