r"""3D accessibility on voxel grids with FFT correlations, with a certified bracket.

The 3D counterpart of :mod:`perifem.accessibility.fft` (same definitions).
For a rotation ``R`` and a lattice translation ``z = h k`` the copy ``z + R D`` is free when it
meets the grain ``D`` in zero volume; ``Acc`` is the union of free copies, ``H`` the convex hull,
``A = |Acc ∩ H| / |H|``, ``I = |H \ (D ∪ Acc)| / |H|``.

Per rotation (streamed: only one rotation's rasters and spectra are alive at a time)
-------------------------------------------------------------------------------
The copy ``R D`` is voxelized from the exact rotated polyhedron (:meth:`.voxel.Solid.rasters`),
then, with ``ov = D ⋆ K`` the float64 FFT cross-correlation (``scipy.fft.rfftn`` zero-padded to
``N >= 2n``, so no wrap-around) and ``cov = F * K'`` the convolution of the free indicator with a
covering raster (integer-valued up to round-off, cut at 1/2):

* **centre** (``D_c``, ``K_c``, midpoint sampling): the point estimate, not conservative;
* **lower bound on A**: free iff ``D_out ⋆ K_out < 1/2`` (outer sets: voxels whose box meets
  the solid), covered by ``K_in`` (voxels whose box lies inside). A free test on
  outer sets proves the placement free, and ``K_in ⊆ R D``, so ``L = ∪ (z + K_in) ⊆ Acc``
  for any rotation sample (exactly as in 2D);
* **upper bound on A**: every admissible rotation is within the covering radius ``delta`` of a
  sample (equivalent under the symmetry; :mod:`.rotations`), so its copy differs from the
  sample's by at most ``e = 2 rho sin(delta / 2)``; a real translation is within ``h/2`` (per
  axis) of a lattice one. ``K_pt`` = voxels whose box lies in ``R D ⊖ ball(e)`` (threshold
  ``h/2 + e``), ``D_pt`` = voxel centres certainly in the interior of ``D``,
  ``K_up`` = voxels whose box grown to half-side ``h`` meets ``R D ⊕ ball(e)`` (threshold
  ``h + e``; thresholds are L-infinity distances, :mod:`.voxel`). If ``D_pt ⋆ K_pt >= 1/2``
  then every placement of the translation cell and the rotation cell overlaps ``D`` (the 2D
  argument of :mod:`.fft` with boxes and balls), so
  ``U = ∪ (z + K_up)`` over the passing ``z`` and samples contains ``Acc``.

Volumes
-------
With midpoint volume fractions ``w_H``, ``w_D`` per voxel (:meth:`.voxel.Solid.weights`) and the
exact polyhedral volumes ``|H|`` (``ConvexHull``), ``|D|`` (divergence theorem),
``I in [|H| - |D| - h^3 sum_U (w_H - w_D), |H| - |D| - h^3 sum_L (w_H - w_D)] / |H|``: the totals
are exact and only the boundary voxels inside ``L`` or ``U`` carry the (second-order,
cancelling) midpoint quadrature error. ``L`` lies outside ``D`` (``w_D = 0`` there exactly).
The point estimates use the centre sets with the voxel-sum of ``w_H``, so that
``A + I + |D_c|_w / |H|_w = 1`` holds exactly with ``I`` computed from the inaccessible voxels.

What the bracket certifies
--------------------------
``[lower, upper]`` holds for the meshed polyhedron (sagitta of the surface mesh, and the
quadrature above, aside) provided the covering radius is right: it is exact for
:func:`.rotations.identity` (SO(3)-invariant grains) and :func:`.rotations.about_axis`, and an
estimate from dense probes for Hopf and super-Fibonacci sets. When ``e`` exceeds
``max_slack * rho`` (coarse rotation sets: the Hopf level 0 has ``delta`` ~ 55 degrees) the
rotation part is not certified: the upper cover is then computed with ``e = 0`` (a bracket of
the accessibility *restricted to the sampled rotations*, reported as ``extra["sampled_bracket"]``)
and the reported lower end of I is 0. Only the upper end of I is then meaningful; it decreases
monotonically under nested refinement (:func:`.rotations.hopf_nested`).

Angular coverage ``c(p)`` is the fraction of the uniform (symmetry-reduced) samples whose
centre cover contains voxel ``p``, over ``H \ D``.

Parallelism: rotations are dealt round-robin over the ranks of ``comm`` (mpi4py); the covered
sets are OR-reduced and the coverage counts summed, so any rank count gives identical results.
"""
from __future__ import annotations

import math
import os
import time
from typing import Any, Mapping

import numpy as np
from scipy import fft as sfft

from perifem.accessibility import rotations as rot
from perifem.accessibility.result import AccessibilityResult
from perifem.accessibility.voxel import DEFAULT_MESH_SIZE, Solid, SurfaceMesh, VoxelGrid, as_surface

DEFAULT_VOXEL = 0.05


def _workers() -> int:
    return max(1, min(4, os.cpu_count() or 1))


def family_symmetry(family: str, params: Mapping[str, Any] | None) -> Any:
    """Continuous symmetry of a family instance: ``"full"``, ``("axial", axis, antipodal)`` or None.

    None means a finite group, detected with :func:`detect_group`.
    """
    from perifem.shapes import get_family

    fam = get_family(family)
    p = fam.resolve(params)
    if fam.symmetry(p) != 0:
        return None
    if family == "sphere_pacman":
        return "full" if p["mouth"] == 0.0 else ("axial", (1.0, 0.0, 0.0), False)  # half ball x <= 0
    return ("axial", (0.0, 0.0, 1.0), True)  # disk/ring prisms, two-branch sphere: axis z, half turn


def detect_group(solid: Solid, candidates: np.ndarray | None = None, points: int = 4000) -> np.ndarray:
    """The candidates (default: the 24 cube rotations) that map the solid onto itself.

    Checked at ``points`` pseudo-random points of the solid's bounding ball: ``g`` is rejected
    when the inside flags of ``x`` and ``g^T x`` differ at a point where both are certain.
    """
    cand = rot.octahedral_group() if candidates is None else np.asarray(candidates)
    rng = np.random.default_rng(12345)
    x = rng.uniform(-1, 1, size=(points, 3)) * solid.surf.rho
    keep = [g for g in cand if not solid.certain_mismatch(g, x)]
    return np.array(keep)


def grain_symmetry(surf: SurfaceMesh, mesh_or_family: Any, params: Mapping[str, Any] | None, symmetry: Any,
                   h: float) -> tuple[Any, np.ndarray | None]:
    """The grain's symmetry as ``(continuous, group)`` from a ``symmetry`` spec.

    ``symmetry``: "auto" (a family's continuous symmetry by :func:`family_symmetry`, else the
    cube rotations that map the mesh onto itself, :func:`detect_group`, probed at voxel size
    ``min(h, rho / 16)``), "full" (SO(3)-invariant), None (no reduction) or a group array
    ``(m, 3, 3)``. ``continuous`` is ``"full"``, ``("axial", axis, antipodal)`` or None.
    """
    family = mesh_or_family if isinstance(mesh_or_family, str) else None
    auto = isinstance(symmetry, str) and symmetry == "auto"
    continuous = family_symmetry(family, params) if (family and auto) else None
    if isinstance(symmetry, str) and symmetry == "full":
        continuous = "full"
    if auto and continuous is None:
        hp = min(h, surf.rho / 16)  # probe fine enough for thin walls
        return None, detect_group(Solid(surf, hp, reach=hp, fine=2))
    return continuous, (symmetry if isinstance(symmetry, np.ndarray) else None)


def volumes(solid: Solid, grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Midpoint volume fractions of the grain and its convex hull per voxel, and the exact
    polyhedral volumes: ``(w_D, w_H, |D|, |H|)``."""
    w_D = solid.weights(grid)
    hull_f, V_H = solid.hull_fine()
    w_H = solid.weights(grid, hull_f)
    return w_D, w_H, solid.surf.volume, V_H


def resolve_rotations(rotations: Any, group: np.ndarray | None, continuous: Any = None) -> rot.RotationSet:
    """A :class:`.rotations.RotationSet` from a spec.

    ``rotations``: a RotationSet (used as is); an int ``r`` (nested Hopf levels 0..r); a string
    ``"hopf:r"`` (Yershova level r), ``"nested:r"``, ``"fibonacci:n"``, ``"z:n"`` (n rotations
    about z only); an array ``(k, 3, 3)`` (covering radius unknown); None = ``"nested:0"``.
    ``continuous`` (:func:`family_symmetry`) overrides the SO(3) samplers: ``"full"`` gives the
    identity, ``("axial", axis, antipodal)`` the HEALPix directions of level ``r``.
    """
    if isinstance(rotations, rot.RotationSet):
        return rotations
    if isinstance(rotations, np.ndarray):
        R = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        return rot.RotationSet(R, None, f"{len(R)} given rotations")
    kind, arg = "nested", 0
    if isinstance(rotations, (int, np.integer)):
        arg = int(rotations)
    elif isinstance(rotations, str):
        kind, _, a = rotations.partition(":")
        arg = int(a) if a else 0
    elif rotations is not None:
        raise ValueError(f"cannot interpret rotations = {rotations!r}")
    if kind == "z":
        return rot.about_axis(arg)
    if continuous == "full":
        return rot.identity()
    if isinstance(continuous, tuple):
        return rot.axial(arg + 1, continuous[1], continuous[2])
    if kind == "hopf":
        return rot.sampled(rot.hopf_grid(arg), group, f"Hopf level {arg}")
    if kind == "nested":
        return rot.sampled(rot.hopf_nested(arg), group, f"nested Hopf levels 0..{arg}")
    if kind == "fibonacci":
        return rot.sampled(rot.super_fibonacci(arg), group, f"super-Fibonacci {arg}")
    raise ValueError(f"unknown rotation sampler {kind!r} (hopf, nested, fibonacci, z)")


class Correlator:
    """Zero-padded float64 FFT correlation / convolution on a fixed ``N^3`` size."""

    def __init__(self, n: int, workers: int | None):
        self.n = n
        self.N = sfft.next_fast_len(2 * n, real=True)
        self.workers = workers or _workers()
        self.dtype = np.dtype(np.float64)
        self.max_roundoff = 0.0

    def spectrum(self, a: np.ndarray) -> np.ndarray:
        return sfft.rfftn(a.astype(np.float64), s=(self.N,) * 3, workers=self.workers)

    def _inv(self, spec: np.ndarray) -> np.ndarray:
        out = sfft.irfftn(spec, s=(self.N,) * 3, workers=self.workers)
        self.dtype = out.dtype
        return out

    def free(self, obstacle_spec: np.ndarray, copy_spec: np.ndarray) -> np.ndarray:
        """Free indicator on the padded ``N^3`` translation array (index ``k mod N``).

        Translations with ``|k| >= n`` in some axis cannot overlap and are marked free; they
        contribute nothing to the covered window ``[0, n)^3``.
        """
        ov = self._inv(obstacle_spec * np.conj(copy_spec))
        self.max_roundoff = max(self.max_roundoff, float(np.abs(ov - np.rint(ov)).max()))
        return (ov < 0.5).astype(np.float64)

    def cover(self, free: np.ndarray, copy_spec: np.ndarray) -> np.ndarray:
        """Voxels ``(n, n, n)`` covered by the copy at every free translation."""
        n = self.n
        c = self._inv(sfft.rfftn(free, workers=self.workers) * copy_spec)
        return c[:n, :n, :n] > 0.5


def _reduce(comm, arrays: dict[str, np.ndarray]) -> None:
    """In-place OR (bool) / SUM (int) reductions over ``comm``."""
    if comm is None or comm.Get_size() == 1:
        return
    from mpi4py import MPI

    for k, a in arrays.items():
        if a.dtype == bool:
            buf = a.view(np.uint8)
            comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.MAX)
        else:
            comm.Allreduce(MPI.IN_PLACE, a, op=MPI.SUM)


def accessibility_3d(mesh_or_family: Any, voxel_size: float = DEFAULT_VOXEL, rotations: Any = None,
                     bracket: bool = True, comm=None, *, params: Mapping[str, Any] | None = None,
                     symmetry: Any = "auto", extra_rotations: np.ndarray | None = None,
                     mesh_size: float = DEFAULT_MESH_SIZE, fine: int = 2, surface_tol: float = 0.25,
                     max_slack: float = 0.5, workers: int | None = None) -> AccessibilityResult:
    """Accessibility of a 3D grain by voxel FFT correlations, point estimate plus bracket.

    Parameters
    ----------
    mesh_or_family : str, SurfaceMesh, ReferenceMesh or (points, cells)
        A 3D family name (meshed with Gmsh at ``mesh_size``, parameters ``params``) or a mesh.
        Rotations are about the origin.
    voxel_size : float
        Voxel side ``h`` (nominal units).
    rotations : spec, optional
        See :func:`resolve_rotations` (default: Hopf level 0, symmetry-reduced).
    bracket : bool
        Compute the lower and upper covers (otherwise only the centre estimate; the bracket is
        then (nan, nan)).
    comm : mpi4py communicator, optional
        Rotations are split over its ranks (None: serial).
    symmetry : "auto", None, "full" or ndarray (m, 3, 3)
        Rotation group used to reduce the samples: "auto" = the family's (continuous symmetries
        by :func:`family_symmetry`, finite groups detected among the cube rotations and checked
        on the mesh) or, for a mesh, detected; None = no reduction.
    extra_rotations : ndarray (k, 3, 3), optional
        Critical rotations (e.g. face-to-face alignments) added to the centre estimate and the
        lower bound, not to the coverage field.
    mesh_size, fine, surface_tol : float, int, float
        Gmsh surface mesh size; fine points per voxel axis; surface sampling bound over ``h``
        (:class:`.voxel.Solid`).
    max_slack : float
        Largest rotation slack ``e``, over ``rho``, for which the upper cover certifies the
        rotation error (see the module docstring).
    workers : int, optional
        ``scipy.fft`` threads.

    Returns
    -------
    AccessibilityResult
        ``method = "fft3d"``, ``voxel_size = h``, volumes as ``grain_area`` / ``hull_area``;
        masks and diagnostics in ``extra``.
    """
    t0 = time.perf_counter()
    h = float(voxel_size)
    if not h > 0:
        raise ValueError(f"voxel size = {voxel_size!r} must be > 0")
    if int(fine) < 2:
        raise ValueError(f"fine = {fine!r} must be >= 2 (inside lookups at h/2 need h/fine * sqrt(3)/2 <= h/2)")
    surf = as_surface(mesh_or_family, params, mesh_size)
    rho = surf.rho
    continuous, group = grain_symmetry(surf, mesh_or_family, params, symmetry, h)
    rs = resolve_rotations(rotations, group, continuous)
    delta = rs.covering_radius
    e = None if delta is None else 2 * rho * math.sin(delta / 2)
    certified = bool(bracket and e is not None and e <= max_slack * rho)
    slack = e if certified else 0.0
    r_half, r_full = h / 2, h  # box half-sides (L-infinity thresholds)
    reach = (r_full + slack if bracket else r_half) * (1 + 1e-9)
    solid = Solid(surf, h, reach=reach, fine=fine, surface_tol=surface_tol)
    grid = VoxelGrid(h, int(math.ceil((rho + reach + h) / h)) + 1)
    n = grid.n
    t0p = solid.lookup_radius
    obst = solid.rasters(grid, None, {"c": ("centre", 0.0), "out": ("outer", r_half), "pt": ("inner", t0p)})
    specs = {"c": ("centre", 0.0)}
    if bracket:
        specs.update({"in": ("inner", r_half), "out": ("outer", r_half),
                      "pt": ("inner", r_half + slack), "up": ("outer", r_full + slack)})
    corr = Correlator(n, workers)
    D_hat = {k: corr.spectrum(v) for k, v in obst.items() if bracket or k == "c"}
    acc = {"c": np.zeros((n,) * 3, dtype=bool), "count_c": np.zeros((n,) * 3, dtype=np.int32)}
    if bracket:
        acc.update(lo=np.zeros((n,) * 3, dtype=bool), up=np.zeros((n,) * 3, dtype=bool),
                   count_up=np.zeros((n,) * 3, dtype=np.int32))
    extras = np.zeros((0, 3, 3)) if extra_rotations is None else np.asarray(extra_rotations).reshape(-1, 3, 3)
    todo = [(R, True) for R in rs.matrices] + [(R, False) for R in extras]
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    t_rast = t_fft = 0.0
    for R, uniform in todo[rank::size]:
        ta = time.perf_counter()
        k = solid.rasters(grid, R, specs if uniform else {s: specs[s] for s in specs if s in ("c", "in", "out")})
        tb = time.perf_counter()
        Kc = corr.spectrum(k.pop("c"))
        cc = corr.cover(corr.free(D_hat["c"], Kc), Kc)
        acc["c"] |= cc
        if uniform:
            acc["count_c"] += cc
        if bracket:
            lo = corr.cover(corr.free(D_hat["out"], corr.spectrum(k.pop("out"))), corr.spectrum(k.pop("in")))
            acc["lo"] |= lo
            if uniform:
                up = corr.cover(corr.free(D_hat["pt"], corr.spectrum(k.pop("pt"))), corr.spectrum(k.pop("up")))
                acc["up"] |= up
                acc["count_up"] += up
        t_rast += tb - ta
        t_fft += time.perf_counter() - tb
    _reduce(comm, acc)
    roundoff = corr.max_roundoff
    if comm is not None and size > 1:
        from mpi4py import MPI

        roundoff = comm.allreduce(roundoff, op=MPI.MAX)
    w_D, w_H, V_D, V_H = volumes(solid, grid)
    v = grid.voxel_volume
    WH = float(w_H.sum()) * v
    D_c = obst["c"]
    A_c = float(w_H[acc["c"]].sum()) * v / WH
    inacc = ~(acc["c"] | D_c) & (w_H > 0)
    I_c = float(w_H[inacc].sum()) * v / WH
    free_w = w_H - w_D
    nu = len(rs)
    outside = ~D_c & (w_H > 0)
    wo = w_H * outside
    c_mean = float((wo * acc["count_c"]).sum() / (nu * wo.sum())) if wo.sum() > 0 else 0.0
    cfield = np.where(outside, acc["count_c"] / nu, np.nan)
    extra: dict[str, Any] = dict(
        grid=grid, accessible=acc["c"], inaccessible=inacc, coverage=cfield, hull_weight=w_H,
        grain_weight=w_D, covering_radius=delta, rotation_slack=slack, rotation_slack_needed=e,
        rotations_certified=certified, rotation_set=rs.name, symmetry_order=1 if group is None else len(group),
        continuous_symmetry=continuous, correlation_dtype=str(corr.dtype), correlation_roundoff=roundoff,
        fft_size=corr.N, grid_size=n, seconds_rasterize=t_rast, seconds_fft=t_fft,
        extra_rotations=len(extras), surface_triangles=len(surf.triangles), mesh_size=mesh_size,
    )
    I_br = (math.nan, math.nan)
    if bracket:
        A_lo = float(free_w[acc["lo"]].sum()) * v / V_H
        A_up = float(free_w[acc["up"]].sum()) * v / V_H
        I_hi = min(1.0, max(0.0, (V_H - V_D) / V_H - A_lo))
        I_lo_s = min(1.0, max(0.0, (V_H - V_D) / V_H - A_up))
        I_br = (I_lo_s if certified else 0.0, I_hi)
        extra.update(
            accessibility_bracket=(A_lo, A_up if certified else 1.0 - V_D / V_H), sampled_bracket=(I_lo_s, I_hi),
            accessible_lower=acc["lo"], accessible_upper=acc["up"],
            certainly_inaccessible=~acc["up"] & (free_w > 0) if certified else np.zeros_like(acc["up"]),
            possibly_inaccessible=~acc["lo"] & (free_w > 0),
            angular_coverage_upper=float((wo * acc["count_up"]).sum() / (nu * wo.sum())) if wo.sum() > 0 else 0.0)
    rows = np.nonzero(np.isfinite(cfield))
    pts = np.column_stack([grid.coords[i] for i in rows])
    return AccessibilityResult(
        accessibility=A_c, inaccessibility=I_c, angular_coverage=c_mean, grain_area=V_D, hull_area=V_H,
        rotations=int(nu + len(extras)), arc_segments=None, method="fft3d", inaccessibility_bracket=I_br,
        seconds=time.perf_counter() - t0, voxel_size=h, accessible=acc["c"], inaccessible=inacc,
        coverage_points=pts, coverage_values=cfield[rows], extra=extra)
