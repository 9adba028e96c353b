"""Two-dimensional grain families as shapely polygons (and as exact Gmsh OCC surfaces).

Every constructor returns a valid :class:`shapely.Polygon` at nominal size (unit outer radius
for round families), centred at the origin. Circular arcs are polygonal with an explicit
``resolution``: the number of segments per full turn (2*pi); an arc of angle ``phi`` gets
``ceil(resolution * phi / (2*pi))`` equal segments with exact end points, vertices on the circle
(inscribed, so polygon areas approach the exact ones from below at O(resolution**-2)).

:func:`occ_surface` builds the same shape in the current Gmsh OCC model with true circular
arcs, so that meshes converge to the exact curved geometry rather than to its polygon.
"""
from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from perifem.shapes.registry import Family, Param, register

TWO_PI = 2.0 * math.pi
DEFAULT_RESOLUTION = 256


def arc(radius: float, start: float, stop: float, resolution: int = DEFAULT_RESOLUTION) -> np.ndarray:
    """Vertices of a circular arc about the origin, end points included.

    Parameters
    ----------
    radius : float
        Arc radius (nominal units).
    start, stop : float
        Start and end angles (rad); ``stop > start`` runs counter-clockwise.
    resolution : int
        Segments per full turn.

    Returns
    -------
    ndarray, shape (n + 1, 2)
    """
    if resolution < 3:
        raise ValueError(f"resolution = {resolution} is below its minimum 3 (segments per turn)")
    n = max(1, math.ceil(resolution * abs(stop - start) / TWO_PI - 1e-9))
    t = np.linspace(start, stop, n + 1)
    return radius * np.column_stack([np.cos(t), np.sin(t)])


def _valid(poly: Polygon, name: str) -> Polygon:
    poly = shapely.normalize(poly)
    if not poly.is_valid or poly.is_empty or poly.area <= 0:
        raise ValueError(f"{name}: constructed an invalid polygon ({shapely.is_valid_reason(poly)})")
    return poly


# --- pacman -------------------------------------------------------------------------------------
def pacman(mouth: float = math.pi / 3, resolution: int = DEFAULT_RESOLUTION) -> Polygon:
    """Unit disk minus the circular sector of angle ``mouth`` (rad) with apex at the centre, opening to +x."""
    if mouth == 0.0:
        return _valid(Polygon(arc(1.0, 0.0, TWO_PI, resolution)[:-1]), "pacman")
    pts = arc(1.0, mouth / 2, TWO_PI - mouth / 2, resolution)
    return _valid(Polygon(np.vstack([pts, [[0.0, 0.0]]])), "pacman")


def _pacman_area(mouth: float) -> float:
    return (TWO_PI - mouth) / 2.0


# --- C-shape (ring pacman) ----------------------------------------------------------------------
def cshape(mouth: float = math.pi / 6, inner: float = 0.75, resolution: int = DEFAULT_RESOLUTION) -> Polygon:
    """Annulus of radii 1 and ``inner`` minus the sector of angle ``mouth`` (rad) opening to +x.

    ``mouth = 0`` is the closed ring (a polygon with one hole).
    """
    if mouth == 0.0:
        outer = arc(1.0, 0.0, TWO_PI, resolution)[:-1]
        hole = arc(inner, 0.0, TWO_PI, resolution)[:-1]
        return _valid(Polygon(outer, [hole]), "cshape")
    outer = arc(1.0, mouth / 2, TWO_PI - mouth / 2, resolution)
    inner_pts = arc(inner, TWO_PI - mouth / 2, mouth / 2, resolution)
    return _valid(Polygon(np.vstack([outer, inner_pts])), "cshape")


def _cshape_area(mouth: float, inner: float) -> float:
    return (TWO_PI - mouth) * (1.0 - inner**2) / 2.0


# --- hooked cross -------------------------------------------------------------------------------
def cross_rectangles(hook: float = 1.0, arm: float = 1.0, width: float = 0.25) -> list[tuple[float, float, float, float]]:
    """Axis-aligned rectangles (xmin, ymin, xmax, ymax) whose union is the cross.

    Two crossing bars of half-length ``arm`` and width ``width``, and four caps occupying
    distances [arm, arm + width] along each arm axis with transverse length ``hook``.
    """
    a, w, k = arm, width, hook
    return [
        (-a, -w / 2, a, w / 2),
        (-w / 2, -a, w / 2, a),
        (a, -k / 2, a + w, k / 2),
        (-a - w, -k / 2, -a, k / 2),
        (-k / 2, a, k / 2, a + w),
        (-k / 2, -a - w, k / 2, -a),
    ]


def cross(hook: float = 1.0, arm: float = 1.0, width: float = 0.25) -> Polygon:
    """Hooked cross: a plus of four arms, each capped by a transverse bar of length ``hook``.

    The polygon is exact (no arcs). ``hook = width`` is the plain plus with arm length
    ``arm + width``.
    """
    boxes = [shapely.box(*r) for r in cross_rectangles(hook, arm, width)]
    return _valid(shapely.union_all(boxes), "cross")


def _cross_area(hook: float, arm: float, width: float) -> float:
    return 4 * arm * width - width**2 + 4 * hook * width


def _cross_constraint(p: dict) -> str | None:
    if not p["width"] <= p["hook"]:
        return f"hook = {p['hook']:g} must be >= width = {p['width']:g} (hook = width is the plain plus)"
    if not p["hook"] < 2 * p["arm"]:
        return (f"hook = {p['hook']:g} must be < 2*arm = {2 * p['arm']:g} "
                "(at hook = 2*arm neighbouring caps touch at a point)")
    if not p["width"] < p["arm"]:
        return f"width = {p['width']:g} must be < arm = {p['arm']:g}"
    return None


# --- PeriDEM families ---------------------------------------------------------------------------
def circle(resolution: int = DEFAULT_RESOLUTION) -> Polygon:
    """Unit disk."""
    return _valid(Polygon(arc(1.0, 0.0, TWO_PI, resolution)[:-1]), "circle")


def regular_polygon(n: int, phase: float) -> Polygon:
    """Regular ``n``-gon of circumradius 1 with a vertex at angle ``phase`` (rad)."""
    t = phase + TWO_PI * np.arange(n) / n
    return Polygon(np.column_stack([np.cos(t), np.sin(t)]))


def triangle() -> Polygon:
    """Equilateral triangle, circumradius 1, a vertex on +y (PeriDEM's convention)."""
    return _valid(regular_polygon(3, math.pi / 2), "triangle")


def hexagon() -> Polygon:
    """Regular hexagon, circumradius 1, a vertex on +x (PeriDEM's convention)."""
    return _valid(regular_polygon(6, 0.0), "hexagon")


def drum_vertices(neck: float) -> np.ndarray:
    """Vertices of PeriDEM's drum2d: a hexagon (radius 1) whose +-x vertices are pulled in to ``neck``."""
    c, s = 0.5, math.sqrt(3.0) / 2
    return np.array([[neck, 0.0], [c, s], [-c, s], [-neck, 0.0], [-c, -s], [c, -s]])


def drum(neck: float = 0.2) -> Polygon:
    """PeriDEM's drum2d grain (waist half-width ``neck``, nominal radius 1)."""
    return _valid(Polygon(drum_vertices(neck)), "drum")


def _drum_area(neck: float) -> float:
    x, y = drum_vertices(neck).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


# --- exact Gmsh OCC surfaces --------------------------------------------------------------------
def occ_polygon(poly: Polygon) -> list[tuple[int, int]]:
    """Add a shapely polygon (holes allowed) to the current Gmsh OCC model as a plane surface."""
    import gmsh

    def loop(coords) -> int:
        pts = np.asarray(coords)[:-1]
        tags = [gmsh.model.occ.addPoint(x, y, 0.0) for x, y in pts]
        lines = [gmsh.model.occ.addLine(tags[i], tags[(i + 1) % len(tags)]) for i in range(len(tags))]
        return gmsh.model.occ.addCurveLoop(lines)

    loops = [loop(poly.exterior.coords)] + [loop(r.coords) for r in poly.interiors]
    return [(2, gmsh.model.occ.addPlaneSurface(loops))]


def _occ_sector_cut(base: list[tuple[int, int]], mouth: float) -> list[tuple[int, int]]:
    """Cut a wedge of angle ``mouth`` opening to +x (apex at the origin) out of ``base``."""
    import gmsh

    if mouth == 0.0:
        return base
    r = 4.0
    pts = np.vstack([[0.0, 0.0], arc(r, -mouth / 2, mouth / 2, 64)])
    wedge = occ_polygon(Polygon(pts))
    out, _ = gmsh.model.occ.cut(base, wedge)
    return out


def occ_surface(family: str, params: dict) -> list[tuple[int, int]]:
    """Build a 2D family in the current Gmsh OCC model with exact circular arcs.

    Parameters
    ----------
    family : str
        A 2D family name.
    params : dict
        Checked parameters (see :meth:`Family.resolve`).

    Returns
    -------
    list of (dim, tag)
    """
    import gmsh

    occ = gmsh.model.occ
    if family == "pacman":
        out = _occ_sector_cut([(2, occ.addDisk(0, 0, 0, 1, 1))], params["mouth"])
    elif family == "cshape":
        ring, _ = occ.cut([(2, occ.addDisk(0, 0, 0, 1, 1))],
                          [(2, occ.addDisk(0, 0, 0, params["inner"], params["inner"]))])
        out = _occ_sector_cut(ring, params["mouth"])
    elif family == "circle":
        out = [(2, occ.addDisk(0, 0, 0, 1, 1))]
    else:
        from perifem.shapes.registry import get_family

        out = occ_polygon(get_family(family).make(params))
    occ.synchronize()
    return out


register(Family(
    name="pacman", dim=2, build=pacman, measure=_pacman_area, curved=True,
    params=(Param("mouth", math.pi / 3, 0.0, TWO_PI, "angle", upper_open=True,
                  doc="opening angle of the removed sector (rad); 0 = disk"),),
    doc="unit disk minus a sector of angle `mouth` with apex at the centre, opening to +x",
))
register(Family(
    name="cshape", dim=2, build=cshape, measure=_cshape_area, curved=True,
    params=(Param("mouth", math.pi / 6, 0.0, TWO_PI, "angle", upper_open=True,
                  doc="opening angle of the removed sector (rad); 0 = closed ring"),
            Param("inner", 0.75, 0.0, 1.0, "ratio", lower_open=True, upper_open=True,
                  doc="inner radius over outer radius")),
    doc="ring pacman: annulus R = 1, r = `inner`, minus a sector of angle `mouth` opening to +x",
))
register(Family(
    name="cross", dim=2, build=cross, measure=_cross_area, constraint=_cross_constraint,
    symmetry=lambda p: 4,
    params=(Param("hook", 1.0, 0.0, math.inf, lower_open=True,
                  doc="transverse length of each cap (nominal units); width <= hook < 2*arm"),
            Param("arm", 1.0, 0.0, math.inf, lower_open=True,
                  doc="distance from the centre to the inner edge of a cap"),
            Param("width", 0.25, 0.0, math.inf, lower_open=True, doc="width of the arms and caps")),
    doc="hooked cross: a plus of four arms of width `width`, each capped by a transverse bar of length `hook`",
))
register(Family(
    name="circle", dim=2, build=circle, measure=lambda: math.pi, params=(), convex=True, curved=True,
    symmetry=lambda p: 0, doc="unit disk (PeriDEM `circle`); symmetry 0 = continuous",
))
register(Family(
    name="triangle", dim=2, build=triangle, measure=lambda: 3 * math.sqrt(3) / 4, params=(), convex=True,
    symmetry=lambda p: 3, doc="equilateral triangle of circumradius 1, vertex on +y (PeriDEM `triangle`)",
))
register(Family(
    name="hexagon", dim=2, build=hexagon, measure=lambda: 3 * math.sqrt(3) / 2, params=(), convex=True,
    symmetry=lambda p: 6, doc="regular hexagon of circumradius 1, vertex on +x (PeriDEM `hexagon`)",
))
register(Family(
    name="drum", dim=2, build=drum, measure=_drum_area, symmetry=lambda p: 2,
    params=(Param("neck", 0.2, 0.0, 0.5, lower_open=True, upper_open=True,
                  doc="half-width of the waist (nominal units); 0.5 = hexagon"),),
    doc="PeriDEM `drum2d`: a hexagon whose two +-x vertices are pulled in to `neck`",
))
