"""Three-dimensional grain families as exact Gmsh OCC solids.

Each family's ``build(**params)`` adds ONE solid to the *current* Gmsh OCC model (the caller has
initialized Gmsh and added a model), synchronizes, and returns its ``[(3, tag)]``. Shapes are at
nominal size (unit outer radius for the round families), centred at the origin; ``measure``
gives the exact volume in closed form. Curved families accept (and ignore) ``resolution`` so that
:meth:`Family.make` works alike for every curved family: OCC faces are exact, only meshing
discretizes them.

Families (defaults in brackets; lengths in nominal units, angles in rad)
-----------------------------------------------------------------------
sphere_pacman(mouth [pi/3] in [0, 2*pi))
    Unit ball minus the wedge ``|azimuth| < mouth/2`` about the z axis (opening to +x).
    Volume ``(2*pi - mouth) * 2/3``; outer radius 1. Symmetry 2 (the half turn about x);
    0 (continuous) at mouth = 0 (ball) and mouth = pi (half ball).
dumbbell(neck [1.0] > 0, hand [1.2] > 0, width [0.4] > 0, thickness [0.2] > 0)
    Neck ``[-neck/2, neck/2] x [-t/2, t/2]^2`` along x (``t = thickness``); plate A
    ``[-neck/2 - t, -neck/2] x [-hand/2, hand/2] x [-width/2, width/2]`` (long side along y);
    plate B ``[neck/2, neck/2 + t] x [-width/2, width/2] x [-hand/2, hand/2]`` (long side along z),
    so the plates are perpendicular to each other. ``thickness <= width <= hand``. The pieces only
    touch: volume ``neck*t**2 + 2*hand*width*t``; outer radius
    ``sqrt((neck/2 + t)**2 + (hand/2)**2 + (width/2)**2)`` (0.943 at the defaults). Symmetry 4
    (half turns about x and about (0, 1, +-1)); 8 for square plates (``width = hand``). The plates
    are rectangles because two square plates normal to the neck would be alike after a quarter
    turn: ``width < hand`` is what makes them perpendicular to each other.
branched_cube / branched_sphere(n_branches [6] in {2, 4, 6, 8}, length [1.0], thickness [0.2], body [0.35], cap_angle [25 deg] in (0, pi/2))
    Central cube of half-side ``body`` (axis-aligned) or ball of radius ``body``; ``n_branches``
    square prisms of side ``thickness`` or cylinders of diameter ``thickness`` from the centre
    along the directions of :func:`branch_frames`, each ending in a cap of thickness
    ``thickness`` whose outer face lies at distance ``length`` from the centre: the cap is
    ``{length - thickness <= u <= length}`` inside the cone (sphere) or square pyramid (cube) of
    half-angle ``cap_angle`` about the branch axis, ``u`` the distance from the centre (sphere)
    or the coordinate along the axis (cube). The sphere's caps are pieces of the spherical shell
    of outer radius ``length``; for the axis sets (n = 2, 6) the cube's caps are pieces of the
    cubic shell of half-side ``length`` (paper, section 4.1); a diagonal cube branch (n = 4, 8)
    ends in the same flat frustum, normal to it. With ``t = thickness``, ``r0 = length - t``,
    ``c = body`` and ``theta`` the smallest angle between branches (:data:`BRANCH_MIN_ANGLE`), the
    joint constraints, under which pieces meet only as the volume formulas assume, are:
    ``k*c < r0`` (body clear of the caps; ``k = sqrt(3)`` on the cube's diagonals, else 1);
    ``c > t/2`` (axis cube) or ``c > h/sin(theta/2)`` (``h = t/2`` cylinders, ``t/sqrt(2)``
    diagonal prisms: branches meet only inside the body);
    ``cap_angle > asin(t/(2 r0))`` (sphere) or ``atan(t/(2 r0))`` (cube: the cap covers the
    branch's end); ``cap_angle < theta/2``, or ``atan(tan(theta/2)/sqrt(2))`` on the cube's
    diagonals (caps apart). They are exact except for the diagonal cube, where they are
    sufficient. Volumes (``a = t/2``)::

        sphere: 4/3 pi c^3 + n [g(r0) - g(c) + 2/3 pi (1 - cos cap_angle)(length^3 - r0^3)],
                g(r) = 2/3 pi (r^3 - (r^2 - a^2)^(3/2))
        cube:   8 c^3 + n [t^2 (r0 - k c) + e t^3 + 4/3 tan^2(cap_angle) (length^3 - r0^3)],
                k = 1, e = 0 on the axes; k = sqrt(3), e = sqrt(6)/16 + 5 sqrt(2)/24 on diagonals

    Outer radius: ``length`` (sphere); ``max(length*sqrt(1 + 2 tan^2(cap_angle)), sqrt(3)*body)``
    (cube: the caps' corners). Symmetry: sphere 0 (axial), 12, 24, 24 for n = 2, 4, 6, 8; cube 8,
    4, 24, 8 (a square prism on a diagonal has no 3-fold axis).
extruded_pacman / extruded_cshape / extruded_cross(2D params, depth [0.5] > 0)
    The 2D family (exact OCC arcs) extruded along z over ``[-depth/2, depth/2]``: volume = exact
    area * depth, outer radius ``sqrt(R2**2 + depth**2/4)``, R2 the 2D outer radius. Symmetry: 2
    for the pacman and C-shape prisms (0 at mouth = 0), 8 for the cross (D4). :func:`extrude`
    extrudes any 2D family.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

from perifem.shapes.planar import TWO_PI, occ_surface
from perifem.shapes.registry import Family, Param, get_family, register

SQRT2, SQRT3 = math.sqrt(2.0), math.sqrt(3.0)

#: Smallest angle (rad) between two branch axes of each direction set.
BRANCH_MIN_ANGLE = {2: math.pi, 4: math.acos(-1.0 / 3.0), 6: math.pi / 2, 8: math.acos(1.0 / 3.0)}

# sqrt(3) * integral over the unit square of max_k q_k . p, the q_k the coordinate axes projected
# onto the cross-section plane of a diagonal branch (frame of branch_frames): the volume of a
# square prism along (1, 1, 1) outside the cube, beyond t**2 (length - t - sqrt(3) body), over t**3.
_CORNER_EXCESS = math.sqrt(6.0) / 16 + 5 * SQRT2 / 24


def _occ():
    import gmsh

    return gmsh.model.occ


def _one_volume(out: list[tuple[int, int]], name: str) -> list[tuple[int, int]]:
    """Synchronize and check that ``out`` is a single solid."""
    _occ().synchronize()
    vols = [e for e in out if e[0] == 3]
    if len(vols) != 1:
        raise RuntimeError(f"{name}: expected one solid, OCC produced {len(vols)}")
    return vols


def _fuse(pieces: list[tuple[int, int]], name: str) -> list[tuple[int, int]]:
    out, _ = _occ().fuse(pieces[:1], pieces[1:])
    return _one_volume(out, name)


# --- sphere pacman ------------------------------------------------------------------------------
def sphere_pacman(mouth: float = math.pi / 3, resolution: int | None = None) -> list[tuple[int, int]]:
    """Unit ball minus the wedge ``|azimuth| < mouth/2`` about the z axis (opening to +x).

    Parameters
    ----------
    mouth : float
        Dihedral angle of the removed wedge (rad), ``0 <= mouth < 2*pi``; 0 is the ball.
    resolution : int, optional
        Ignored (exact OCC geometry).
    """
    occ = _occ()
    ball = [(3, occ.addSphere(0.0, 0.0, 0.0, 1.0))]
    if mouth == 0.0:
        return _one_volume(ball, "sphere_pacman")
    # Turn the ball's seam meridian to azimuth pi, inside the solid: Gmsh 4.8's default
    # (Frontal-Delaunay) surface mesher meshes the complementary lune of a spherical face whose
    # parametric span exceeds pi (as addSphere(angle3=2*pi - mouth) gives for mouth < pi).
    occ.rotate(ball, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, math.pi)
    wedge = occ.addCylinder(0.0, 0.0, -2.0, 0.0, 0.0, 4.0, 2.0, angle=mouth)  # azimuth 0 .. mouth
    occ.rotate([(3, wedge)], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, -mouth / 2)
    out, _ = occ.cut(ball, [(3, wedge)])
    return _one_volume(out, "sphere_pacman")


def _sphere_pacman_symmetry(p: dict) -> int:
    # mouth 0: ball; mouth pi: half ball {x <= 0}; otherwise only the half turn about x.
    return 0 if p["mouth"] in (0.0, math.pi) else 2


# --- dumbbell -----------------------------------------------------------------------------------
def dumbbell(neck: float = 1.0, hand: float = 1.2, width: float = 0.4, thickness: float = 0.2) -> list[tuple[int, int]]:
    """Two rectangular plates, perpendicular to each other, joined by a square neck along x.

    Parameters
    ----------
    neck : float
        Length of the neck between the plates' inner faces (nominal units).
    hand : float
        Long side of each plate: along y for the plate at -x, along z for the plate at +x.
    width : float
        Short side of each plate (``thickness <= width <= hand``).
    thickness : float
        Plate thickness along x and side of the neck's square section.
    """
    occ = _occ()
    t = thickness
    pieces = [
        (3, occ.addBox(-neck / 2, -t / 2, -t / 2, neck, t, t)),
        (3, occ.addBox(-neck / 2 - t, -hand / 2, -width / 2, t, hand, width)),
        (3, occ.addBox(neck / 2, -width / 2, -hand / 2, t, width, hand)),
    ]
    return _fuse(pieces, "dumbbell")


def _dumbbell_volume(neck: float, hand: float, width: float, thickness: float) -> float:
    return neck * thickness**2 + 2 * hand * width * thickness


def _dumbbell_constraint(p: dict) -> str | None:
    if not p["thickness"] <= p["width"]:
        return f"thickness = {p['thickness']:g} must be <= width = {p['width']:g} (the neck ends on the plates)"
    if not p["width"] <= p["hand"]:
        return f"width = {p['width']:g} must be <= hand = {p['hand']:g} (width is the plates' short side)"
    return None


# --- branched bodies ----------------------------------------------------------------------------
def branch_frames(n_branches: int) -> list[np.ndarray]:
    """Rotation matrices placing each branch: columns ``(e1, e2, d)``, ``d`` the branch axis.

    Direction sets: 2 = +-z; 4 = tetrahedral ``(sx, sy, sz)/sqrt(3)`` with ``sx*sy*sz = 1``;
    6 = +-x, +-y, +-z; 8 = the cube diagonals ``(+-1, +-1, +-1)/sqrt(3)``. ``e1`` (the first
    side of a square prism) is the next coordinate axis for the axis sets and
    ``sx*sy*sz * (sx, -sy, 0)/sqrt(2)`` on a diagonal, so that every diagonal frame is the image of
    the one on (1, 1, 1) under a rotation of the cube; ``e2 = d x e1``.
    """
    if n_branches in (2, 6):
        axes = np.eye(3)[[2] if n_branches == 2 else [0, 1, 2]]
        pairs = [(s * a, np.roll(a, 1)) for a in axes for s in (1.0, -1.0)]
    elif n_branches in (4, 8):
        signs = [np.array(s, dtype=float) for s in itertools.product((1, -1), repeat=3)]
        if n_branches == 4:
            signs = [s for s in signs if np.prod(s) > 0]
        pairs = [(s / SQRT3, np.prod(s) * np.array([s[0], -s[1], 0.0]) / SQRT2) for s in signs]
    else:
        raise ValueError(f"n_branches = {n_branches} must be one of 2, 4, 6, 8")
    return [np.column_stack([e1, np.cross(d, e1), d]) for d, e1 in pairs]


def _branch_limits(kind: str, n: int) -> tuple[float, float, bool]:
    """``(h, reach, diagonal)``: branch half-width over thickness (circumradius of the section
    for a diagonal square prism), body extent along a branch over ``body``, and whether the
    cube's branches are diagonal (square pyramids then measured by their corner angle)."""
    diagonal = kind == "cube" and n in (4, 8)
    return (1 / SQRT2, SQRT3, True) if diagonal else (0.5, 1.0, False)


def _branched_constraint(p: dict, kind: str) -> str | None:
    """Joint constraints under which the pieces overlap only as the volume formulas assume.

    The body must stay clear of the caps; outside the body two branches must not meet (exact
    for cylinders and axis prisms, sufficient for diagonal prisms: their sections' circumradius
    is used); each cap must cover its branch's end and stay apart from its neighbours (for a
    diagonal cube branch, sufficient: the pyramid's corner angle ``atan(sqrt(2) tan(cap_angle))``
    must be below half the angle between branches).
    """
    n, length, t, c, alpha = p["n_branches"], p["length"], p["thickness"], p["body"], p["cap_angle"]
    if n not in BRANCH_MIN_ANGLE:
        return f"n_branches = {n} must be one of 2, 4, 6, 8"
    h, reach, diagonal = _branch_limits(kind, n)
    half = BRANCH_MIN_ANGLE[n] / 2
    top = length - t
    if not reach * c < top:
        bound = "(length - thickness)/sqrt(3)" if diagonal else "length - thickness"
        return f"body = {c:g} must be < {bound} = {top / reach:g} (the body must stay clear of the caps)"
    low = h * t / math.sin(half) if (kind == "sphere" or diagonal) else t / 2
    if not c > low:
        return f"body = {c:g} must be > {low:g} at thickness = {t:g} (branches may only meet inside the body)"
    cover = math.asin(t / (2 * top)) if kind == "sphere" else math.atan(t / (2 * top))
    if not alpha > cover:
        return f"cap_angle = {alpha:g} must be > {cover:g} rad (the cap must cover its branch's end)"
    widest = math.atan(math.tan(half) / SQRT2) if diagonal else half
    if not alpha < widest:
        return f"cap_angle = {alpha:g} must be < {widest:g} rad for n_branches = {n} (neighbouring caps must not touch)"
    return None


def _place(dimtags: list[tuple[int, int]], frame: np.ndarray) -> None:
    """Rotate pieces built along +z onto a branch frame.

    An exact rotation: ``occ.affineTransform`` would convert the faces to approximate B-splines.
    """
    from scipy.spatial.transform import Rotation

    vec = Rotation.from_matrix(frame).as_rotvec()
    angle = float(np.linalg.norm(vec))
    if angle > 0.0:
        _occ().rotate(dimtags, 0.0, 0.0, 0.0, *(vec / angle), angle)


def _square_frustum(z0: float, z1: float, r0: float, r1: float) -> list[tuple[int, int]]:
    """Solid between the squares of half-sides ``r0`` at ``z = z0`` and ``r1`` at ``z = z1``."""
    occ = _occ()

    def square(z: float, r: float) -> int:
        pts = [occ.addPoint(x, y, z) for x, y in ((r, r), (-r, r), (-r, -r), (r, -r))]
        return occ.addWire([occ.addLine(pts[i], pts[(i + 1) % 4]) for i in range(4)])

    return [e for e in occ.addThruSections([square(z0, r0), square(z1, r1)], makeSolid=True, makeRuled=True)
            if e[0] == 3]


def _spherical_cap(r0: float, r1: float, alpha: float) -> list[tuple[int, int]]:
    """Piece of the shell ``r0 <= r <= r1`` within polar angle ``alpha`` of +z (a revolved section)."""
    occ = _occ()
    s, c = math.sin(alpha), math.cos(alpha)
    o = occ.addPoint(0, 0, 0)
    a, b = occ.addPoint(0, 0, r0), occ.addPoint(0, 0, r1)
    p1, p0 = occ.addPoint(r1 * s, 0, r1 * c), occ.addPoint(r0 * s, 0, r0 * c)
    loop = occ.addCurveLoop([occ.addLine(a, b), occ.addCircleArc(b, o, p1), occ.addLine(p1, p0),
                             occ.addCircleArc(p0, o, a)])
    section = occ.addPlaneSurface([loop])
    out = occ.revolve([(2, section)], 0, 0, 0, 0, 0, 1, TWO_PI)
    occ.remove([(2, section), (0, o)], recursive=True)  # construction entities, not part of the solid
    return [e for e in out if e[0] == 3]


def branched_cube(n_branches: int = 6, length: float = 1.0, thickness: float = 0.2, body: float = 0.35,
                  cap_angle: float = math.radians(25)) -> list[tuple[int, int]]:
    """Cube of half-side ``body`` with ``n_branches`` square prisms ending in flat frustum caps.

    Parameters
    ----------
    n_branches : int
        2, 4, 6 or 8 (direction sets of :func:`branch_frames`).
    length : float
        Distance from the centre to each cap's outer face (nominal units).
    thickness : float
        Side of the prisms' square section and axial thickness of the caps.
    body : float
        Half-side of the central cube.
    cap_angle : float
        Half-angle (rad) of the square pyramid about the branch axis that cuts the cap.
    """
    occ = _occ()
    t, top, tan = thickness, length - thickness, math.tan(cap_angle)
    pieces = [(3, occ.addBox(-body, -body, -body, 2 * body, 2 * body, 2 * body))]
    for frame in branch_frames(n_branches):
        branch = [(3, occ.addBox(-t / 2, -t / 2, 0.0, t, t, top))] + _square_frustum(top, length, top * tan,
                                                                                      length * tan)
        _place(branch, frame)
        pieces += branch
    return _fuse(pieces, "branched_cube")


def _branched_cube_volume(n_branches: int, length: float, thickness: float, body: float, cap_angle: float) -> float:
    t, top = thickness, length - thickness
    _, reach, diagonal = _branch_limits("cube", n_branches)
    # part of a prism outside the cube: through a face, or through a corner (see _CORNER_EXCESS)
    prism = t * t * (top - reach * body) + (_CORNER_EXCESS * t**3 if diagonal else 0.0)
    cap = 4.0 / 3.0 * math.tan(cap_angle) ** 2 * (length**3 - top**3)
    return 8 * body**3 + n_branches * (prism + cap)


def branched_sphere(n_branches: int = 6, length: float = 1.0, thickness: float = 0.2, body: float = 0.35,
                    cap_angle: float = math.radians(25), resolution: int | None = None) -> list[tuple[int, int]]:
    """Ball of radius ``body`` with ``n_branches`` cylinders ending in spherical-shell caps.

    Parameters
    ----------
    n_branches : int
        2, 4, 6 or 8 (direction sets of :func:`branch_frames`).
    length : float
        Outer radius of the caps (nominal units): the shape's outer radius.
    thickness : float
        Diameter of the cylinders and radial thickness of the caps.
    body : float
        Radius of the central ball.
    cap_angle : float
        Half-angle (rad) of the cone about the branch axis that cuts the cap from the shell.
    resolution : int, optional
        Ignored (exact OCC geometry).
    """
    occ = _occ()
    a, top = thickness / 2, length - thickness
    pieces = [(3, occ.addSphere(0.0, 0.0, 0.0, body))]
    for frame in branch_frames(n_branches):
        # the cylinder ends inside the cap (at top + t/2), so the union is cylinder ∩ ball(top) ∪ cap
        branch = [(3, occ.addCylinder(0, 0, 0, 0, 0, top + thickness / 2, a))] + _spherical_cap(top, length,
                                                                                                 cap_angle)
        _place(branch, frame)
        pieces += branch
    return _fuse(pieces, "branched_sphere")


def _branched_sphere_volume(n_branches: int, length: float, thickness: float, body: float, cap_angle: float) -> float:
    a, top = thickness / 2, length - thickness

    def core(r: float) -> float:  # volume of {rho < a, |x| < r, along +d}
        return 2 * math.pi / 3 * (r**3 - (r * r - a * a) ** 1.5)

    cap = 2 * math.pi / 3 * (1 - math.cos(cap_angle)) * (length**3 - top**3)
    return 4 * math.pi / 3 * body**3 + n_branches * (core(top) - core(body) + cap)


_CUBE_SYMMETRY = {2: 8, 4: 4, 6: 24, 8: 8}  # square prisms on diagonals break the 3-fold axes
_SPHERE_SYMMETRY = {2: 0, 4: 12, 6: 24, 8: 24}  # 0: axially symmetric


def _branched_params() -> tuple[Param, ...]:
    return (
        Param("n_branches", 6, 2, 8, "int",
              doc="number of branches: 2 (+-z), 4 (tetrahedral), 6 (+-x, +-y, +-z), 8 (cube diagonals)"),
        Param("length", 1.0, 0.0, math.inf, lower_open=True,
              doc="distance from the centre to the outer face of each cap (nominal units)"),
        Param("thickness", 0.2, 0.0, math.inf, lower_open=True,
              doc="branch section (square side or cylinder diameter) and cap thickness"),
        Param("body", 0.35, 0.0, math.inf, lower_open=True, doc="half-side (cube) or radius (ball) of the body"),
        Param("cap_angle", math.radians(25), 0.0, math.pi / 2, "angle", lower_open=True, upper_open=True,
              doc="half-angle of the pyramid/cone about the branch axis that cuts each cap (rad)"),
    )


# --- extruded 2D families -----------------------------------------------------------------------
DEPTH = Param("depth", 0.5, 0.0, math.inf, lower_open=True, doc="extrusion depth along z (nominal units)")


def extrude(family: str, params2d: dict | None, depth: float) -> list[tuple[int, int]]:
    """Extrude a 2D family (exact OCC arcs) along z over ``[-depth/2, depth/2]``.

    Parameters
    ----------
    family : str
        A 2D family name (``"pacman"``, ``"cross"``, ...).
    params2d : dict, optional
        Its parameters (checked with :meth:`Family.resolve`).
    depth : float
        Extrusion depth (nominal units), > 0.

    Returns
    -------
    list of (dim, tag)
        The one solid, after synchronization.
    """
    fam = get_family(family)
    if fam.dim != 2:
        raise ValueError(f"extrude: {family!r} is not a 2D family")
    depth = DEPTH.check(depth)
    surfaces = occ_surface(family, fam.resolve(params2d))
    occ = _occ()
    occ.translate(surfaces, 0.0, 0.0, -depth / 2)
    return _one_volume(occ.extrude(surfaces, 0.0, 0.0, depth), f"extruded {family}")


def _extruded_family(name2d: str, symmetry) -> Family:
    fam = get_family(name2d)
    names = [p.name for p in fam.params]

    def build(resolution: int | None = None, **p: float) -> list[tuple[int, int]]:
        return extrude(name2d, {k: p[k] for k in names}, p["depth"])

    def measure(**p: float) -> float:
        return fam.measure(**{k: p[k] for k in names}) * p["depth"]

    return Family(
        name=f"extruded_{name2d}", dim=3, params=fam.params + (DEPTH,), build=build, measure=measure,
        constraint=fam.constraint, symmetry=symmetry, curved=fam.curved,
        doc=f"{name2d} ({fam.doc}) extruded along z over [-depth/2, depth/2]",
    )


def _mouth_prism_symmetry(p: dict) -> int:
    # a disk or ring prism is axially symmetric; otherwise the half turn about x only
    return 0 if p["mouth"] == 0.0 else 2


# --- registration -------------------------------------------------------------------------------
register(Family(
    name="sphere_pacman", dim=3, build=sphere_pacman, measure=lambda mouth: (TWO_PI - mouth) * 2.0 / 3.0,
    symmetry=_sphere_pacman_symmetry, curved=True,
    params=(Param("mouth", math.pi / 3, 0.0, TWO_PI, "angle", upper_open=True,
                  doc="dihedral angle of the removed wedge about z (rad); 0 = ball"),),
    doc="unit ball minus a wedge of dihedral angle `mouth` about the z axis, opening to +x",
))
register(Family(
    name="dumbbell", dim=3, build=dumbbell, measure=_dumbbell_volume, constraint=_dumbbell_constraint,
    symmetry=lambda p: 8 if p["width"] == p["hand"] else 4,
    params=(Param("neck", 1.0, 0.0, math.inf, lower_open=True, doc="neck length between the plates (nominal units)"),
            Param("hand", 1.2, 0.0, math.inf, lower_open=True, doc="long side of each plate"),
            Param("width", 0.4, 0.0, math.inf, lower_open=True, doc="short side of each plate; width <= hand"),
            Param("thickness", 0.2, 0.0, math.inf, lower_open=True,
                  doc="plate thickness and neck section side; thickness <= width")),
    doc="two perpendicular rectangular plates (long sides along y and z) joined by a square neck along x",
))
register(Family(
    name="branched_cube", dim=3, build=branched_cube, measure=_branched_cube_volume,
    constraint=lambda p: _branched_constraint(p, "cube"), symmetry=lambda p: _CUBE_SYMMETRY[p["n_branches"]],
    params=_branched_params(),
    doc="cube with square-prism branches ending in flat caps cut from the cube of half-side `length`",
))
register(Family(
    name="branched_sphere", dim=3, build=branched_sphere, measure=_branched_sphere_volume,
    constraint=lambda p: _branched_constraint(p, "sphere"), symmetry=lambda p: _SPHERE_SYMMETRY[p["n_branches"]],
    params=_branched_params(), curved=True,
    doc="ball with cylindrical branches ending in caps cut from the spherical shell of radius `length`",
))
register(_extruded_family("pacman", _mouth_prism_symmetry))
register(_extruded_family("cshape", _mouth_prism_symmetry))
register(_extruded_family("cross", lambda p: 8))
