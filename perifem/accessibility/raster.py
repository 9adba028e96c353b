"""Rasterize shapely polygons on a square pixel lattice, with conservative inner and outer sets.

The lattice has spacing ``h`` and pixel centres at ``h * (i, j)`` for integers ``i, j`` in
``[-M, M]`` (the origin is a pixel centre), so a translation by a lattice vector maps pixels onto
pixels. Pixel ``(i, j)`` is the closed box of half-side ``h/2`` about its centre. Arrays are
indexed ``[row, col] = [j + M, i + M]`` (row = y, column = x).

Three rasterizations of a polygon ``P`` are computed from its exact geometry (never by
resampling another raster):

* **centre**: pixels whose centre lies in the interior of ``P`` (not conservative);
* **inner**: pixels whose box lies inside ``P`` (their union is a subset of ``P``);
* **outer**: pixels whose box meets ``P`` (their union contains ``P``).

:func:`rasterize` takes a box of any half-side ``a`` about each pixel centre (``a = h`` gives a
pixel grown by the half-pixel translation quantization, used by the FFT bracket), and
:func:`offset_pair` gives conservative erosions/dilations by a disk (the displacement bound of a
rotation slab), so "box within ``P ⊖ disk(e)``" and "box meets ``P ⊕ disk(e)``" are also exact
predicates up to a certified direction.

Only pixels near the boundary need exact box predicates: the boundary is sampled at spacing
``h/2``, the sampled pixels are dilated by enough pixels to contain every pixel whose centre lies
within ``a*sqrt(2)`` of the boundary, and only those candidates get shapely 2 vectorized
``contains`` / ``intersects`` tests on box arrays against the prepared polygon. The other pixels
are classified by their centre, with one ``shapely.contains_xy`` test per connected component
of them. Cost: O(n^2) array work plus O(perimeter / h) point and box tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from shapely.geometry import Polygon


@dataclass(frozen=True)
class CentredLattice:
    """Lattice of ``2M+1`` cells of side ``h`` per axis, centred at the origin (2D pixels, 3D voxels).

    Attributes
    ----------
    h : float
        Cell side (same length unit as the geometry).
    M : int
        Half-width in cells; centres at ``h * k`` for ``k = -M..M``.
    """

    h: float
    M: int

    @property
    def n(self) -> int:
        """Cells per side."""
        return 2 * self.M + 1

    @property
    def coords(self) -> np.ndarray:
        """Cell-centre coordinates along one axis, shape ``(n,)``."""
        return self.h * np.arange(-self.M, self.M + 1, dtype=np.float64)


@dataclass(frozen=True)
class PixelGrid(CentredLattice):
    """Square lattice of ``(2M+1)^2`` pixels of side ``h`` centred at the origin."""

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre coordinates ``(X, Y)``, each shape ``(n, n)``."""
        return np.meshgrid(self.coords, self.coords, indexing="xy")

    @property
    def pixel_area(self) -> float:
        """Area of one pixel."""
        return self.h * self.h


def grid_for(polygon: Polygon, h: float, margin: float = 0.0) -> PixelGrid:
    """Grid holding every rotation of ``polygon`` about the origin, grown by ``margin``.

    Parameters
    ----------
    polygon : shapely.Polygon
        The grain (rotations are taken about the origin).
    h : float
        Pixel side.
    margin : float
        Extra reach (same unit) beyond the rotation radius ``rho``; two more empty pixels are
        added so that a box of half-side ``h`` about a boundary pixel never meets the shape.
    """
    if not h > 0:
        raise ValueError(f"pixel = {h!r} must be > 0")
    rho = rotation_radius(polygon)
    return PixelGrid(float(h), int(math.ceil((rho + margin) / h)) + 2)


def rotation_radius(polygon: Polygon) -> float:
    """Largest distance of a vertex of ``polygon`` from the origin (the rotation centre)."""
    xy = shapely.get_coordinates(polygon)
    return float(np.sqrt((xy**2).sum(axis=1)).max())


def rotate(polygon: Polygon, theta: float) -> Polygon:
    """``polygon`` rotated by ``theta`` (rad, counter-clockwise) about the origin."""
    c, s = math.cos(theta), math.sin(theta)
    return shapely.transform(polygon, lambda xy: xy @ np.array([[c, s], [-s, c]]))


def _boundary_band(polygon, grid: PixelGrid, reach: float) -> np.ndarray:
    """Superset of the pixels whose centre lies within ``reach`` of the boundary of ``polygon``.

    Boundary samples at spacing <= h/2 lie within h/4 of every boundary point, and a sample is
    within h/2 (per axis) of its pixel centre, so dilating the sampled pixels by
    ``ceil(reach/h + 3/4)`` pixels (Chebyshev) contains every pixel centre within ``reach``.
    """
    h, M = grid.h, grid.M
    pts = []
    for line in shapely.get_parts(polygon.boundary):
        for ring in shapely.get_parts(line):
            xy = shapely.get_coordinates(ring)
            seg = np.diff(xy, axis=0)
            nsub = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / (0.5 * h)).astype(np.int64))
            start = np.repeat(xy[:-1], nsub, axis=0)
            step = np.repeat(seg / nsub[:, None], nsub, axis=0)
            local = np.arange(nsub.sum()) - np.repeat(np.cumsum(nsub) - nsub, nsub)
            pts.append(start + step * local[:, None])
    p = np.concatenate(pts)
    idx = np.rint(p / h).astype(np.int64) + M
    if idx.min() < 0 or idx.max() >= grid.n:
        raise ValueError("polygon does not fit its pixel grid (grid_for margin too small)")
    band = np.zeros((grid.n, grid.n), dtype=bool)
    band[idx[:, 1], idx[:, 0]] = True
    r = int(math.ceil(reach / h + 0.75))
    return ndimage.maximum_filter(band, size=2 * r + 1, mode="constant", cval=False)


def rasterize(polygon, grid: PixelGrid, half: float | None = None,
              kinds: tuple[str, ...] = ("inner", "centre", "outer")) -> dict[str, np.ndarray]:
    """Centre-sampled and conservative box rasterizations from the exact geometry.

    Parameters
    ----------
    polygon : shapely.Polygon or MultiPolygon
        Shape to rasterize (holes allowed; may be empty).
    grid : PixelGrid
        Lattice.
    half : float, optional
        Half-side of the closed box tested about each pixel centre (default ``h/2``: the pixel).
    kinds : tuple of {"inner", "centre", "outer"}
        Which masks to return.

    Returns
    -------
    dict of str -> ndarray of bool, shape (n, n)
        ``centre``: pixel centre in the interior; ``inner``: box within ``polygon``;
        ``outer``: box meets ``polygon`` (touching counts). ``inner ⊆ centre ⊆ outer``.

    Notes
    -----
    Pixels outside the boundary band (centres farther than ``max(half, h/2) * sqrt(2)`` from the
    boundary) are classified per 4-connected component of the complement of the band: the
    segment joining two neighbouring centres stays within ``h/2`` of one of them, so it cannot
    cross the boundary, and one ``contains_xy`` test per component suffices.
    """
    n = grid.n
    half = 0.5 * grid.h if half is None else float(half)
    if polygon.is_empty:
        return {k: np.zeros((n, n), dtype=bool) for k in kinds}
    band = _boundary_band(polygon, grid, max(half, 0.5 * grid.h) * math.sqrt(2.0))
    shapely.prepare(polygon)
    coords = grid.coords
    lab, nlab = ndimage.label(~band)
    ids, first = np.unique(lab.ravel(), return_index=True)
    first = first[ids > 0]
    inside = np.zeros(nlab + 1, dtype=bool)
    inside[1:] = shapely.contains_xy(polygon, coords[first % n], coords[first // n])
    centre = inside[lab]
    rows, cols = np.nonzero(band)
    cx, cy = coords[cols], coords[rows]
    centre[rows, cols] = shapely.contains_xy(polygon, cx, cy)
    out = {}
    if "centre" in kinds:
        out["centre"] = centre
    if "inner" in kinds or "outer" in kinds:
        boxes = shapely.box(cx - half, cy - half, cx + half, cy + half)
        for kind, predicate in (("inner", shapely.contains), ("outer", shapely.intersects)):
            if kind in kinds:
                mask = centre.copy()
                mask[rows, cols] = predicate(polygon, boxes)
                out[kind] = mask
    return out


QUAD_SEGS = 8


def offset_pair(polygon: Polygon, e: float):
    """Conservative erosion and dilation of ``polygon`` by a disk of radius ``e``.

    GEOS buffers put their arc vertices on the circle of the buffer distance (``QUAD_SEGS``
    chords per quarter turn), so buffering by ``e / cos(pi / (4 QUAD_SEGS))`` circumscribes the
    disk: the returned dilation contains ``P ⊕ disk(e)`` and the erosion lies inside
    ``P ⊖ disk(e)`` (a relative guard of 1e-9 covers round-off).

    Returns
    -------
    eroded, dilated : shapely geometry (the erosion may be a MultiPolygon or empty)
    """
    if e <= 0:
        return polygon, polygon
    d = e / math.cos(math.pi / (4 * QUAD_SEGS)) * (1 + 1e-9)
    return polygon.buffer(-d, quad_segs=QUAD_SEGS), polygon.buffer(d, quad_segs=QUAD_SEGS)


def area_weights(polygon: Polygon, grid: PixelGrid) -> np.ndarray:
    """Exact fraction of each pixel covered by ``polygon`` (float64 ``(n, n)`` in [0, 1]).

    ``h^2 * sum(w[S])`` is then the exact area of ``S ∩ polygon`` for any pixel set ``S``.
    """
    r = rasterize(polygon, grid, kinds=("inner", "outer"))
    inner, outer = r["inner"], r["outer"]
    w = inner.astype(np.float64)
    rows, cols = np.nonzero(outer & ~inner)
    cx, cy = grid.coords[cols], grid.coords[rows]
    half = 0.5 * grid.h
    boxes = shapely.box(cx - half, cy - half, cx + half, cy + half)
    w[rows, cols] = shapely.area(shapely.intersection(boxes, polygon)) / grid.pixel_area
    return w
