r"""Contact surface of a rigid grain sampled at a spacing set by the contact radius, not the mesh.

The boundary of a simplex mesh (edges in 2D, triangles in 3D, facets of one cell) is resampled at
a spacing *s* chosen from the contact radius :math:`R_c` and the accuracy wanted on the force of a
flat contact (:func:`spacing_for_accuracy`); each sample carries its share *a* of the boundary
length (2D, m) or area (3D, m^2), the weights summing to the mesh's perimeter or surface area,
and a contact volume :math:`V = t\,a` (m^dim).

Force of a flat contact. Node pairs closer than :math:`R_c` push with :math:`K_n V_i V_j (R_c - r)`;
two flat surfaces sampled at spacings :math:`s_a, s_b` at gap *g* push, per unit length (2D) or
area (3D), with :math:`K_n t_a t_b\,I(g)` in the continuum limit, :math:`t = V/a` the contact
volume per unit boundary measure, :math:`I(g) = \int (R_c - \sqrt{g^2 + |x|^2})_+\,dx` over the
line (2D: :math:`R_c^2 (\alpha - \gamma^2 \ln\frac{1+\alpha}{\gamma})`) or the plane
(3D: :math:`\pi R_c^3 (\alpha^2 - \tfrac23 (1 - \gamma^3))`), :math:`\gamma = g/R_c`,
:math:`\alpha = \sqrt{1-\gamma^2}`. The sampled sum departs from it by a ripple that depends on
how the samples of the two surfaces line up; :func:`flat_contact_error` is its largest relative
value over the offsets, at :math:`g = R_c/2` by default. With :math:`t` taken from the mesh's own
boundary nodes (:func:`contact_thickness`: their lumped volume per unit boundary measure) the
continuum law is the one of the mesh boundary nodes: only the sampling changes.

2D loops are cut at corners (turns above ``CORNER_DEGREES``), each side resampled uniformly, so a
corner is always a sample; 3D triangles are split into :math:`m^2` similar triangles,
:math:`m = \lceil \ell_{max}/s \rceil`, sampled at their centroids.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perifem.mesh.cells import boundary_mask, lumped_volumes

__all__ = ["CORNER_DEGREES", "ContactSurface", "boundary_facets", "contact_surface", "contact_thickness",
           "flat_contact_error", "sample_boundary", "spacing_for_accuracy"]

#: A boundary vertex where the 2D outline turns by more than this is a corner (always sampled).
CORNER_DEGREES = 20.0


@dataclass(frozen=True)
class ContactSurface:
    """Samples of a grain's boundary in its reference frame.

    Attributes
    ----------
    points : ndarray (n, dim)
        Sample positions (m).
    measure : ndarray (n,)
        Boundary length (2D, m) or area (3D, m^2) each sample stands for.
    volume : ndarray (n,)
        Contact volume ``thickness * measure`` (m^dim).
    spacing : float
        Largest sample spacing asked for (m).
    """

    points: np.ndarray
    measure: np.ndarray
    volume: np.ndarray
    spacing: float


def boundary_facets(cells: np.ndarray) -> np.ndarray:
    """Facets (edges in 2D, triangles in 3D) of one cell only: the boundary, (m, dim) vertex ids."""
    dim = cells.shape[1] - 1
    facets = np.sort(np.vstack([np.delete(cells, k, axis=1) for k in range(dim + 1)]), axis=1)
    uniq, counts = np.unique(facets, axis=0, return_counts=True)
    return uniq[counts == 1]


def _loops(edges: np.ndarray) -> list[np.ndarray]:
    """Closed vertex loops of a 2D boundary (each vertex on two boundary edges); once per mesh."""
    nbr: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    seen: set[int] = set()
    loops = []
    for start in nbr:
        if start in seen:
            continue
        loop, prev, cur = [start], -1, start
        seen.add(start)
        while True:
            nxt = nbr[cur][0] if nbr[cur][0] != prev else nbr[cur][1]
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, cur = cur, nxt
        loops.append(np.array(loop))
    return loops


def _sample_loop(p: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples (k, 2) of a closed polygon ``p`` cut at its corners, and their arc-length weights (m)."""
    seg = np.roll(p, -1, axis=0) - p
    length = np.linalg.norm(seg, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(length)])
    perimeter = arc[-1]
    turn = np.degrees(np.abs(np.arctan2(np.cross(np.roll(seg, 1, axis=0), seg),
                                        np.einsum("ij,ij->i", np.roll(seg, 1, axis=0), seg))))
    corners = arc[np.flatnonzero(turn > CORNER_DEGREES)]
    if len(corners) == 0:
        corners = np.array([0.0])
    ends = np.append(corners, corners[0] + perimeter)
    runs = np.diff(ends)
    counts = np.maximum(1, np.ceil(runs / spacing - 1e-9)).astype(int)
    s = np.concatenate([e + np.arange(n) * r / n for e, r, n in zip(ends[:-1], runs, counts)])  # per side
    gaps = np.diff(np.append(s, s[0] + perimeter))
    weight = 0.5 * (gaps + np.roll(gaps, 1))
    s = np.mod(s, perimeter)
    k = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(p) - 1)
    frac = (s - arc[k]) / np.where(length[k] > 0, length[k], 1.0)
    return p[k] + frac[:, None] * seg[k], weight


def _sample_triangles(p: np.ndarray, tri: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids of the m^2 similar sub-triangles of each triangle (m = ceil(longest edge / spacing))
    and their areas (m^2)."""
    v = p[tri]
    edge = np.max(np.linalg.norm(v - np.roll(v, 1, axis=1), axis=2), axis=1)
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    m_of = np.maximum(1, np.ceil(edge / spacing - 1e-9)).astype(int)
    pts, weights = [], []
    for m in np.unique(m_of):  # one pattern per subdivision level
        sel = np.flatnonzero(m_of == m)
        i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        up = (i + j) < m
        bary = [np.column_stack([i[up] + 1 / 3, j[up] + 1 / 3]) / m]  # upward sub-triangles
        down = (i + j) < m - 1
        bary.append(np.column_stack([i[down] + 2 / 3, j[down] + 2 / 3]) / m)  # downward ones
        uv = np.vstack(bary)
        corner = v[sel, 0][:, None, :]
        pts.append((corner + uv[None, :, :1] * (v[sel, 1] - v[sel, 0])[:, None, :]
                    + uv[None, :, 1:] * (v[sel, 2] - v[sel, 0])[:, None, :]).reshape(-1, 3))
        weights.append(np.repeat(area[sel] / m**2, len(uv)))
    return np.vstack(pts), np.concatenate(weights)


def sample_boundary(points: np.ndarray, cells: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the mesh boundary at most ``spacing`` (m) apart along it, and the boundary length
    (2D, m) or area (3D, m^2) of each; the weights sum to the mesh's perimeter or surface area."""
    if not spacing > 0:
        raise ValueError(f"sample_boundary: spacing = {spacing} must be > 0")
    points = np.asarray(points, float)
    facets = boundary_facets(np.asarray(cells))
    if points.shape[1] == 2:
        parts = [_sample_loop(points[loop], spacing) for loop in _loops(facets)]
        return np.vstack([q for q, _ in parts]), np.concatenate([w for _, w in parts])
    return _sample_triangles(points, facets, spacing)


def _boundary_measure(points: np.ndarray, facets: np.ndarray) -> float:
    v = points[facets]
    if points.shape[1] == 2:
        return float(np.linalg.norm(v[:, 1] - v[:, 0], axis=1).sum())
    return float(0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum())


def contact_thickness(points: np.ndarray, cells: np.ndarray) -> float:
    """Lumped volume of the mesh's boundary nodes per unit boundary measure (m): the t of V = t a
    that keeps the continuum contact law of the mesh boundary nodes (module docstring)."""
    points, cells = np.asarray(points, float), np.asarray(cells)
    mask = boundary_mask(cells, len(points))
    return float(lumped_volumes(points, cells)[mask].sum()) / _boundary_measure(points, boundary_facets(cells))


def _continuum(gap: float, dim: int) -> float:
    """I(g) / Rc^dim of the module docstring."""
    a = math.sqrt(1.0 - gap * gap)
    if dim == 2:
        return a - gap * gap * math.log((1.0 + a) / gap)
    return math.pi * (a * a - 2.0 / 3.0 * (1.0 - gap**3))


def flat_contact_error(ratio: float, gap: float = 0.5, dim: int = 2, offsets: int = 32) -> float:
    """Largest relative error of the force on one sample of a flat surface from a flat surface
    sampled on a line (2D) or square lattice (3D) of spacing ``ratio`` Rc, at gap ``gap`` Rc, over
    ``offsets`` (per axis) relative positions of the two samplings, against the continuum."""
    if not (ratio > 0 and 0 < gap < 1):
        raise ValueError(f"flat_contact_error: ratio = {ratio} must be > 0 and gap = {gap} in (0, 1)")
    reach = int(math.ceil(1.0 / ratio)) + 1
    j = np.arange(-reach, reach + 1)
    phi = np.arange(offsets) / offsets
    if dim == 2:
        x = (phi[:, None] + j[None, :]) * ratio
        f = np.maximum(1.0 - np.sqrt(gap * gap + x * x), 0.0).sum(axis=1) * ratio
    else:
        x = (phi[:, None] + j[None, :]) * ratio  # (offset, j) along each axis
        r2 = x[:, None, :, None] ** 2 + x[None, :, None, :] ** 2
        f = np.maximum(1.0 - np.sqrt(gap * gap + r2), 0.0).sum(axis=(2, 3)) * ratio**2
    return float(np.abs(f / _continuum(gap, dim) - 1.0).max())


def spacing_for_accuracy(rc: float, tolerance: float, gap: float = 0.5, dim: int = 2) -> float:
    """Largest sample spacing (m) whose flat-contact force error (:func:`flat_contact_error`) stays
    within ``tolerance`` at that spacing and every finer one of a geometric scan (ratio 0.97)."""
    if not (rc > 0 and 0 < tolerance < 1):
        raise ValueError(f"spacing_for_accuracy: rc = {rc} must be > 0 and tolerance = {tolerance} in (0, 1)")
    ratios = 2.0 * 0.97 ** np.arange(160)  # 2 Rc down to 0.015 Rc
    bad = np.flatnonzero([flat_contact_error(c, gap, dim) > tolerance for c in ratios])
    if len(bad) == len(ratios) or (len(bad) and bad[-1] == len(ratios) - 1):
        raise ValueError(f"spacing_for_accuracy: no spacing down to {ratios[-1]:.3g} Rc meets tolerance {tolerance}")
    return float(rc * ratios[bad[-1] + 1 if len(bad) else 0])


def contact_surface(points: np.ndarray, cells: np.ndarray, rc: float, tolerance: float,
                    gap: float = 0.5) -> ContactSurface:
    """The contact surface of a grain mesh for contact radius ``rc`` (m) and a flat-contact force
    error ``tolerance`` (module docstring)."""
    dim = np.asarray(points).shape[1]
    spacing = spacing_for_accuracy(rc, tolerance, gap, dim)
    pts, measure = sample_boundary(points, cells, spacing)
    return ContactSurface(pts, measure, contact_thickness(points, cells) * measure, spacing)
