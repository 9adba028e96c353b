r"""Uniform rotation samples on SO(3), symmetry reduction and covering radii.

Samplers
--------
* :func:`hopf_grid` — the Hopf-fibration grid of Yershova, Jain, LaValle and Mitchell,
  "Generating uniform incremental grids on SO(3) using the Hopf fibration", Int. J. Robotics
  Research 29(7), 2010. Level ``r`` is the product of the HEALPix sphere grid (Gorski et al. 2005;
  ``12 * 4^r`` equal-area pixel centres) and the circle grid of ``6 * 2^r`` cell centres, mapped
  to unit quaternions by Hopf coordinates ``(theta, phi, psi)``::

      q = (cos(theta/2) cos(psi/2), cos(theta/2) sin(psi/2),
           sin(theta/2) cos(phi + psi/2), sin(theta/2) sin(phi + psi/2)),

  ``72 * 8^r`` rotations at a spacing of about ``60 / 2^r`` degrees. Haar measure is the product of
  area on S^2 and length on S^1 in these coordinates, so equal-measure cells give a uniform grid.
  Yershova's *cells* nest (each splits into 8), but their centres do not: the level-``r`` points
  are not a subset of the level-``r+1`` points.
* :func:`hopf_nested` — the union of Hopf levels ``0..r`` (``72 (8^(r+1) - 1) / 7`` rotations,
  14% more than level ``r``): nested by construction, so I computed with it decreases
  monotonically as ``r`` grows (fewer rotations can only miss covered points).
* :func:`super_fibonacci` — Alexa, "Super-Fibonacci spirals: fast, low-discrepancy sampling of
  SO(3)", CVPR 2022 (Algorithm 1, constants ``sqrt(2)`` and the root ``1.5337...`` of
  ``psi^4 = psi + 4``): any count ``n``, uniform and low-discrepancy, not nested.

Symmetry
--------
A grain with rotation group ``G`` (``g D = D`` for ``g`` in ``G``) has ``R g D = R D``, so only
``SO(3) / G`` matters. :func:`reduce_by_symmetry` keeps the samples in the Dirichlet domain of
a generic rotation ``C`` near the identity, ``trace(C^T R) >= trace(C^T R g)`` for all ``g`` (the
orbit member closest to ``C``; a generic centre keeps structured grids off the domain's
boundary, so no copy is counted twice): a uniform set restricted to a fundamental domain is
uniform on the quotient, with ``|G|`` times fewer samples, and nesting is preserved.
Axially symmetric grains use
:func:`axial` (one rotation per direction of the axis, HEALPix directions); fully symmetric
ones (a ball, a concentric shell) :func:`identity`.

Covering radius
---------------
``delta = max_R min_{i,g} angle(R, R_i g)`` bounds how far an arbitrary rotation is from the
samples; a point at distance ``<= rho`` from the rotation centre then moves by at most
``2 rho sin(delta / 2)``. :func:`estimate_covering_radius` evaluates the max over a dense probe
set (super-Fibonacci); it is an estimate (it may miss the worst rotation by up to the probes'
own spacing, reported beside it), not a proof.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

# HEALPix base-face layout (ring number and phi offset of each of the 12 faces).
_JRLL = np.array([2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4], dtype=np.float64)
_JPLL = np.array([1, 3, 5, 7, 0, 2, 4, 6, 1, 3, 5, 7], dtype=np.float64)
_SF_PSI = 1.533751168755204288118041  # root of psi^4 = psi + 4 (Alexa 2022)


@dataclass(frozen=True)
class RotationSet:
    """A finite set of rotations standing for all admissible ones.

    Attributes
    ----------
    matrices : ndarray, shape (k, 3, 3)
        Rotation matrices (float64), applied as ``x -> R x``.
    covering_radius : float or None
        Angle (rad) within which every admissible rotation has an equivalent sample (after the
        symmetry); None when unknown (then no rotation error is certified).
    name : str
        Description (sampler, level, symmetry order).
    """

    matrices: np.ndarray
    covering_radius: float | None
    name: str

    def __len__(self) -> int:
        return int(self.matrices.shape[0])


def quaternions_to_matrices(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` (shape ``(k, 4)``) to rotation matrices ``(k, 3, 3)``."""
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


def matrices_to_quaternions(R: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(k, 3, 3)`` to unit quaternions ``(w, x, y, z)`` with ``w >= 0``."""
    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()[:, [3, 0, 1, 2]]
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def healpix_centres(level: int) -> np.ndarray:
    """HEALPix pixel centres at ``nside = 2^level`` as ``(z, phi)``, shape ``(12 * 4^level, 2)``.

    Continuous face coordinates ``(x, y)`` in ``[0, 1]^2`` are mapped as in HEALPix's ``xyf2loc``.
    """
    ns = 2**int(level)
    t = (np.arange(ns) + 0.5) / ns
    f, x, y = (a.ravel() for a in np.meshgrid(np.arange(12), t, t, indexing="ij"))
    jr = _JRLL[f] - x - y
    nr = np.where(jr < 1, jr, np.where(jr > 3, 4 - jr, 1.0))
    z = np.where(jr < 1, 1 - nr**2 / 3, np.where(jr > 3, nr**2 / 3 - 1, (2 - jr) * 2 / 3))
    tmp = np.mod(_JPLL[f] * nr + x - y, 8.0)
    phi = np.where(nr > 1e-15, 0.25 * math.pi * tmp / np.maximum(nr, 1e-300), 0.0)
    return np.column_stack([z, phi])


def hopf_grid(level: int = 0) -> np.ndarray:
    """Yershova et al. (2010) Hopf grid of level ``level``: ``72 * 8^level`` rotation matrices."""
    if int(level) < 0:
        raise ValueError(f"level = {level!r} must be >= 0")
    s2 = healpix_centres(level)
    m1 = 6 * 2**int(level)
    psi = (np.arange(m1) + 0.5) * (2 * math.pi / m1)
    z, phi = np.repeat(s2[:, 0], m1), np.repeat(s2[:, 1], m1)
    psi = np.tile(psi, s2.shape[0])
    theta = np.arccos(np.clip(z, -1.0, 1.0))
    c, s = np.cos(theta / 2), np.sin(theta / 2)
    q = np.column_stack([c * np.cos(psi / 2), c * np.sin(psi / 2),
                         s * np.cos(phi + psi / 2), s * np.sin(phi + psi / 2)])
    return quaternions_to_matrices(q)


def hopf_nested(level: int = 0) -> np.ndarray:
    """Union of Hopf levels ``0..level`` (nested in ``level``): ``72 (8^(level+1) - 1) / 7`` matrices."""
    return np.concatenate([hopf_grid(r) for r in range(int(level) + 1)])


def super_fibonacci(n: int) -> np.ndarray:
    """Alexa (2022) super-Fibonacci spiral: ``n`` rotation matrices, uniform on SO(3)."""
    if int(n) < 1:
        raise ValueError(f"n = {n!r} must be >= 1")
    s = np.arange(int(n)) + 0.5
    r, R = np.sqrt(s / n), np.sqrt(1 - s / n)
    a, b = 2 * math.pi * s / math.sqrt(2.0), 2 * math.pi * s / _SF_PSI
    q = np.column_stack([r * np.sin(a), r * np.cos(a), R * np.sin(b), R * np.cos(b)])
    return quaternions_to_matrices(q)


def octahedral_group() -> np.ndarray:
    """The 24 rotations of the cube (signed permutation matrices of determinant +1)."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[range(3), perm] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return np.array(out)


def axis_rotation(axis, angle) -> np.ndarray:
    """Rotation matrices about ``axis`` by ``angle`` (rad; scalar or array)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    ang = np.atleast_1d(np.asarray(angle, dtype=np.float64))
    return Rotation.from_rotvec(ang[:, None] * a[None, :]).as_matrix()


_CENTRE = Rotation.from_rotvec([0.0123, 0.0345, 0.0567]).as_matrix()


def reduce_by_symmetry(R: np.ndarray, group: np.ndarray | None, tol: float = 1e-12) -> np.ndarray:
    """Keep the rotations closest to the generic centre ``C`` within their orbit ``{R g}``.

    Parameters
    ----------
    R : ndarray (k, 3, 3)
        Uniform samples on SO(3).
    group : ndarray (m, 3, 3) or None
        The grain's rotation group (must contain the identity); None or one element: no reduction.
    tol : float
        Trace tolerance: samples on the domain boundary (ties) are kept.
    """
    if group is None or len(group) <= 1:
        return R
    CR = np.einsum("ji,kjl->kil", _CENTRE, R)  # C^T R
    tr = np.einsum("kij,gji->kg", CR, np.asarray(group))  # trace(C^T R g)
    return R[np.trace(CR, axis1=1, axis2=2) >= tr.max(axis=1) - tol]


def identity() -> RotationSet:
    """The single identity rotation, exact (covering radius 0) for an SO(3)-invariant grain."""
    return RotationSet(np.eye(3)[None], 0.0, "identity (full symmetry)")


def _min_rotation(a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Rotations taking the unit vector ``a`` to each unit vector ``u`` (rows) by the shortest arc."""
    axis = np.cross(a[None, :], u)
    sn = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(sn, u @ a)
    perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    axis = np.where(sn[:, None] > 1e-12, axis / np.maximum(sn, 1e-300)[:, None], perp / np.linalg.norm(perp))
    return Rotation.from_rotvec(axis * ang[:, None]).as_matrix()


def axial(level: int, axis=(0.0, 0.0, 1.0), antipodal: bool = False, probes: int = 20000) -> RotationSet:
    """Rotations for a grain symmetric under every rotation about ``axis``.

    Copies then depend only on the image ``u = R axis``; ``u`` runs over the HEALPix centres of
    ``level`` (the upper hemisphere only when ``antipodal``: a half turn maps the axis to its
    opposite). The covering radius is the (estimated) covering radius of those directions.
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    zphi = healpix_centres(level)
    st = np.sqrt(1 - zphi[:, 0] ** 2)
    u = np.column_stack([st * np.cos(zphi[:, 1]), st * np.sin(zphi[:, 1]), zphi[:, 0]])
    # frame with e3 = axis so that the HEALPix poles sit on the axis
    e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    F = np.column_stack([e1, np.cross(a, e1), a])
    u = u @ F.T
    if antipodal:
        u = u[u @ a > 1e-12]
    s = np.arange(probes) + 0.5  # Fibonacci sphere probes
    zp = 1 - 2 * s / probes
    ph = math.pi * (1 + math.sqrt(5.0)) * s
    p = np.column_stack([np.sqrt(1 - zp**2) * np.cos(ph), np.sqrt(1 - zp**2) * np.sin(ph), zp])
    pts = np.vstack([u, -u]) if antipodal else u
    d, _ = cKDTree(pts).query(p)
    delta = float(2 * np.arcsin(np.clip(d.max() / 2, 0, 1)))
    return RotationSet(_min_rotation(a, u), delta, f"axial level {level} ({len(u)} directions)")


def estimate_covering_radius(R: np.ndarray, group: np.ndarray | None = None,
                             probes: int = 50000) -> tuple[float, float]:
    """Estimated covering radius (rad) of ``{R_i g}`` on SO(3), and the probes' own spacing.

    Returns
    -------
    delta, probe_delta : float
        Max over super-Fibonacci probes of the angle to the nearest ``R_i g``; and the same for
        the probes against a 4x denser probe set, the scale by which ``delta`` may fall short.
    """
    def qset(M):
        q = matrices_to_quaternions(M)
        return np.vstack([q, -q])

    G = np.eye(3)[None] if group is None else np.asarray(group)
    full = np.einsum("kij,gjl->kgil", R, G).reshape(-1, 3, 3)

    def cover(samples, probe):
        d, _ = cKDTree(qset(samples)).query(matrices_to_quaternions(probe))
        return float(2 * np.arccos(np.clip(1 - d.max() ** 2 / 2, -1, 1)))  # chord -> angle

    P = super_fibonacci(probes)
    return cover(full, P), cover(P, super_fibonacci(4 * probes))


def sampled(R: np.ndarray, group: np.ndarray | None, name: str, covering: bool = True) -> RotationSet:
    """Reduce ``R`` by ``group`` and attach the estimated covering radius (None if not ``covering``)."""
    Rr = reduce_by_symmetry(R, group)
    delta = estimate_covering_radius(Rr, group)[0] if covering else None
    order = 1 if group is None else len(group)
    return RotationSet(Rr, delta, f"{name}, symmetry {order}, {len(Rr)} rotations")


def about_axis(n: int, axis=(0.0, 0.0, 1.0), period: float = 2 * math.pi) -> RotationSet:
    """``n`` rotations ``period * k / n`` about ``axis``, for motions restricted to that
    one-parameter group (covering radius ``period / (2 n)`` within it)."""
    if int(n) < 1:
        raise ValueError(f"n = {n!r} must be >= 1")
    ang = np.arange(int(n)) * (period / int(n))
    return RotationSet(axis_rotation(axis, ang), period / (2 * int(n)), f"{n} rotations about {tuple(axis)}")


def rotation_angle(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Angles (rad) of ``A^T B`` for stacks of rotation matrices (broadcast over leading axes)."""
    tr = np.einsum("...ji,...ji->...", A, B)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def outside_domain(R: np.ndarray, radius: float, group: np.ndarray | None) -> np.ndarray:
    """Which balls of angular radius ``radius`` about the rotations ``R`` (``(k, 3, 3)``) miss the
    Dirichlet domain of :func:`reduce_by_symmetry` (the orbit members closest to its centre ``C``).

    For ``S`` within ``radius`` of ``R_i``: ``angle(C, S g) <= angle(C, R_i g) + radius`` (the
    angle is invariant under right multiplication) and ``angle(C, S) >= angle(C, R_i) - radius``;
    so when ``angle(C, R_i g) + radius < angle(C, R_i) - radius`` for some ``g`` of ``group``,
    every ``S`` of the ball has an orbit member strictly closer to ``C`` and lies outside.
    """
    R = np.asarray(R, dtype=np.float64)
    if group is None or len(group) <= 1:
        return np.zeros(len(R), dtype=bool)
    own = rotation_angle(_CENTRE, R)
    orbit = rotation_angle(_CENTRE, np.einsum("kij,gjl->kgil", R, np.asarray(group)))
    return orbit.min(axis=1) + radius < own - radius


def face_to_face(copy_normals: np.ndarray, grain_normals: np.ndarray, spins: int) -> np.ndarray:
    """Rotations that put each planar face of a copy against each planar face of the grain.

    For outward unit normals ``n_i`` of the copy's faces and ``n_j`` of the grain's,
    ``R = Rz_j(2 pi k / spins) A_ij`` with ``A_ij`` the shortest rotation taking ``n_i``
    to ``-n_j`` and ``Rz_j`` the rotation about ``n_j``: then ``R n_i = -n_j``, the two faces are
    parallel and face each other, so the copy can slide flush along the grain's face. Such
    critical rotations are what a uniform sample misses (a copy tilted by ``t`` against a face
    of radius ``r`` leaves a gap up to ``r t``).

    Parameters
    ----------
    copy_normals, grain_normals : ndarray (k, 3), (l, 3)
        Unit outward normals of the planar faces.
    spins : int
        Rotations about each target normal (``>= 1``).

    Returns
    -------
    ndarray (k l spins, 3, 3)
    """
    ci = np.asarray(copy_normals, dtype=np.float64).reshape(-1, 3)
    gj = np.asarray(grain_normals, dtype=np.float64).reshape(-1, 3)
    out = [axis_rotation(nj, 2 * math.pi * np.arange(int(spins)) / int(spins)) @ _min_rotation(ni, -nj[None])[0]
           for ni in ci for nj in gj]
    return np.concatenate(out) if out else np.zeros((0, 3, 3))


def cyclic_group(order: int, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The ``order`` rotations by ``2 pi k / order`` about ``axis`` (a subgroup of axial symmetry)."""
    return axis_rotation(axis, 2 * math.pi * np.arange(int(order)) / int(order))
