r"""The paper's 3D method (Section 4.2), a Gmsh/OCC boolean scan: a speed and error baseline only.

Copies ``z + R D`` of the exact OCC solid are placed on a cubic translation grid of step
``step`` (``|z_i| <= extent``, shifted by a generic fraction of a step: :func:`translation_grid`)
at a few rotations ``R`` (rigid OCC moves, which keep the analytic surfaces); a copy is *free*
when its OCC intersection with ``D`` has volume ``<= overlap_tol |D|`` (touching is allowed).
The remainder ``H \ D`` of the convex hull is then cut by every free
copy that meets it (OCC boolean cuts, one copy at a time), and

    I = |H \ (D ∪ free copies)| / |H|

is the volume of the part of the hull never covered by a free copy. A coarse translation grid
misses most snug placements, so this over-estimates I (in 2D a 0.2 grid gave 2.5x to 10x the
exact value); the cost is one OCC intersection per placement, ``O(1 / step^3)`` per rotation.
The FFT method (:mod:`.fft3d`) tests all ``(2n - 1)^3`` lattice translations of a rotation with
one correlation.

The hull ``H`` must be an OCC solid as well. :func:`sphere_pacman_hull` builds it in closed
form: for ``mouth <= pi`` the slice of the pacman at height ``z`` is a 2D pacman of radius
``r = sqrt(1 - z^2)`` whose hull is the disc cut by the chord ``x = r cos(mouth/2)``, and
``{x <= cos(mouth/2) sqrt(1 - z^2)}`` is convex (``sqrt`` is concave), so
``H = ball ∩ ({x <= 0} ∪ {x^2 / c^2 + z^2 <= 1})``, ``c = cos(mouth/2)`` (an elliptic cylinder
along y); for ``mouth >= pi`` the pacman is convex. For a convex solid ``H = D`` (``hull=None``).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from perifem.accessibility.result import AccessibilityResult

GRID_SHIFT = np.array([0.0123, -0.0271, 0.0189])
"""Generic shift of the translation lattice, in steps (:func:`translation_grid`)."""

Build = Callable[[], list]
"""Adds one solid to the current Gmsh OCC model and returns its ``[(3, tag)]``."""


def sphere_pacman_hull(mouth: float) -> list[tuple[int, int]]:
    """Add the convex hull of ``sphere_pacman(mouth)`` to the current OCC model (module docstring)."""
    import gmsh

    occ = gmsh.model.occ
    ball = [(3, occ.addSphere(0.0, 0.0, 0.0, 1.0))]
    if mouth >= math.pi:  # a ball sector of angle <= pi: convex
        wedge = occ.addCylinder(0.0, 0.0, -2.0, 0.0, 0.0, 4.0, 2.0, angle=2 * math.pi - mouth)
        occ.rotate([(3, wedge)], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, mouth / 2)
        out, _ = occ.intersect(ball, [(3, wedge)])
    elif mouth == 0.0:
        out = ball
    else:
        cyl = [(3, occ.addCylinder(0.0, -2.0, 0.0, 0.0, 4.0, 0.0, 1.0))]
        occ.dilate(cyl, 0.0, 0.0, 0.0, math.cos(mouth / 2), 1.0, 1.0)
        half, _ = occ.fuse(cyl, [(3, occ.addBox(-2.0, -2.0, -2.0, 2.0, 4.0, 4.0))])
        out, _ = occ.intersect(ball, half)
    occ.synchronize()
    return [e for e in out if e[0] == 3]


HULLS: dict[str, Callable[[Mapping[str, Any]], list]] = {"sphere_pacman": lambda p: sphere_pacman_hull(p["mouth"])}
"""Closed-form OCC hull builders by family name (resolved parameters)."""


def _volume(dimtags: list) -> float:
    import gmsh

    return float(sum(gmsh.model.occ.getMass(d, t) for d, t in dimtags if d == 3))


def _bbox(dimtags: list) -> np.ndarray:
    import gmsh

    boxes = np.array([gmsh.model.occ.getBoundingBox(d, t) for d, t in dimtags])
    return np.concatenate([boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)])


def _meet(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a[:3] <= b[3:]) and np.all(b[:3] <= a[3:]))


def translation_grid(step: float, extent: float) -> np.ndarray:
    """Translations ``step * (k + s)``, ``|k_i| <= extent / step``, shape ``(m, 3)``.

    ``s`` (:data:`GRID_SHIFT`) is a generic sub-step shift: on the unshifted lattice OCC 7's
    sphere-sphere booleans fail silently (empty intersection of overlapping unit balls at
    ``z = (0, 1, 1)``, where the intersection circle passes through the base ball's pole).
    """
    if not step > 0:
        raise ValueError(f"step = {step!r} must be > 0")
    if not extent >= 0:
        raise ValueError(f"extent = {extent!r} must be >= 0")
    k = np.arange(-math.floor(extent / step + 1e-9), math.floor(extent / step + 1e-9) + 1)
    return step * (np.array(np.meshgrid(k, k, k, indexing="ij")).reshape(3, -1).T + GRID_SHIFT)


def accessibility_scan_3d(build: Build, rotations: np.ndarray, step: float = 0.5, hull: Build | None = None,
                          extent: float | None = None, overlap_tol: float = 1e-6) -> AccessibilityResult:
    """Inaccessibility by the Gmsh/OCC boolean scan (module docstring).

    Parameters
    ----------
    build : callable
        Adds the solid ``D`` to the current OCC model (e.g. ``lambda: fam.build(**params)``);
        rotations are about the origin.
    rotations : ndarray (k, 3, 3)
        Rotation matrices of the copies.
    step : float
        Translation grid step (nominal units).
    hull : callable, optional
        Adds the convex hull ``H`` (None: ``D`` is convex, ``H = D``).
    extent : float, optional
        Largest translation component (default: the width of ``D``'s bounding box; a copy
        farther away cannot meet ``D``).
    overlap_tol : float
        Intersection volumes up to ``overlap_tol * |D|`` count as touching (free).

    Returns
    -------
    AccessibilityResult
        ``method = "gmsh_scan"``; ``accessibility = 1 - I - |D|/|H|`` (the covered volume is
        not computed separately); no angular coverage (NaN); bracket ``(I, I)`` (no error
        estimate); ``extra``: placement counts, boolean failures, ``seconds_overlap`` and
        ``seconds_cut``.
    """
    import gmsh

    from perifem.mesh.grain import gmsh_session

    if not overlap_tol >= 0:
        raise ValueError(f"overlap_tol = {overlap_tol!r} must be >= 0")
    Rs = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    t0 = time.perf_counter()
    counts = {"placements": 0, "tested": 0, "free": 0, "cutters": 0, "failed": 0}
    t_ov = t_cut = 0.0
    with gmsh_session():
        gmsh.model.add("gmsh_scan")
        occ = gmsh.model.occ
        try:
            D = build()
            H = hull() if hull is not None else occ.copy(D)
            occ.synchronize()
            V_D, V_H = _volume(D), _volume(H)
            box_D = _bbox(D)
            ext = float(np.max(box_D[3:] - box_D[:3])) if extent is None else float(extent)
            zs = translation_grid(step, ext)
            rest, _ = occ.cut(H, D, removeObject=True, removeTool=False)  # H \ D
            for rv in Rotation.from_matrix(Rs).as_rotvec():
                angle = float(np.linalg.norm(rv))
                axis = rv / angle if angle > 0 else rv
                ta = time.perf_counter()
                cutters = []
                for z in zs:
                    copy = occ.copy(D)
                    if angle > 0:  # rigid moves keep OCC's analytic surfaces (affineTransform makes NURBS)
                        occ.rotate(copy, 0.0, 0.0, 0.0, *axis, angle)
                    occ.translate(copy, *z)
                    occ.synchronize()
                    box = _bbox(copy)
                    counts["placements"] += 1
                    free = not _meet(box, box_D)
                    if not free:
                        counts["tested"] += 1
                        try:
                            out, _ = occ.intersect(D, copy, removeObject=False, removeTool=False)
                            occ.synchronize()
                            free = _volume(out) <= overlap_tol * V_D
                            new = [e for e in out if e not in D and e not in copy]  # OCC may reuse tags
                            if new:
                                occ.remove(new, recursive=True)
                        except Exception:  # OCC failure: count it, keep the copy out
                            counts["failed"] += 1
                    counts["free"] += free
                    if free and rest and _meet(box, _bbox(rest)):
                        cutters.append(copy)
                    else:
                        occ.remove(copy, recursive=True)
                tb = time.perf_counter()
                for copy in cutters:  # one at a time: a cut by many overlapping tools fuses them first (slow)
                    if rest and _meet(_bbox(copy), _bbox(rest)):
                        counts["cutters"] += 1
                        try:
                            rest, _ = occ.cut(rest, copy)
                        except Exception:
                            counts["failed"] += 1
                            occ.remove(copy, recursive=True)
                    else:
                        occ.remove(copy, recursive=True)
                    occ.synchronize()
                t_ov += tb - ta
                t_cut += time.perf_counter() - tb
            V_I = _volume(rest) if rest else 0.0
        finally:
            gmsh.model.remove()
    i = V_I / V_H
    return AccessibilityResult(
        accessibility=max(0.0, 1.0 - i - V_D / V_H), inaccessibility=i, angular_coverage=float("nan"),
        grain_area=V_D, hull_area=V_H, rotations=len(Rs), arc_segments=None, method="gmsh_scan",
        inaccessibility_bracket=(i, i), seconds=time.perf_counter() - t0,
        extra=dict(counts, step=float(step), extent=ext, seconds_overlap=t_ov, seconds_cut=t_cut))


def scan_family(family: str, params: Mapping[str, Any] | None, rotations: np.ndarray, step: float = 0.5,
                **kwargs) -> AccessibilityResult:
    """:func:`accessibility_scan_3d` of a registered 3D family (hull from :data:`HULLS`; convex
    families, including a ``sphere_pacman`` of mouth 0, are their own hull)."""
    from perifem.shapes import get_family

    fam = get_family(family)
    if fam.dim != 3:
        raise ValueError(f"family {family!r} is {fam.dim}D; the Gmsh scan needs a 3D family")
    p = fam.resolve(params)
    if family in HULLS:
        hull = (lambda: HULLS[family](p))
    elif fam.convex:
        hull = None
    else:
        raise ValueError(f"no closed-form OCC hull for family {family!r} (known: {', '.join(HULLS)})")
    return accessibility_scan_3d(lambda: fam.build(**p), rotations, step, hull=hull, **kwargs)
