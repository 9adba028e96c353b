r"""Accessibility on a pixel grid with FFT correlations, with a certified bracket.

Independent of the exact polygon method (:mod:`perifem.accessibility.exact`); used to cross-check
it and as the template for 3D voxels. For rotation
``R`` and translation ``z`` the copy ``z + R D`` is free when it meets the grain ``D`` in zero
area; ``Acc`` is the union of free copies; with ``H`` the convex hull,
``A = |Acc ∩ H| / |H|`` and ``I = |H \ (D ∪ Acc)| / |H|``.

Lattice and FFTs
----------------
Pixels of side ``h`` with centres at ``h Z^2`` (:mod:`.raster`); the grain and every rotated copy
(rotated exactly, then rasterized from its own geometry) live on one ``n x n`` grid centred at
the origin. Translations are lattice vectors ``z = h k``. For indicator arrays ``D`` (obstacle)
and ``K`` (copy) the overlap is the cross-correlation ``ov[k] = sum_a D[a] K[a - k]``, computed
in float64 with ``scipy.fft.rfft2`` zero-padded to ``N >= 2n`` (no wrap-around for
``|k| <= n - 1``; other ``k`` cannot reach the grid). ``ov`` is integer-valued up to round-off,
so "no common pixel" is ``ov < 0.5`` (float32 is not enough in 3D). The covered
set is the convolution ``cov[a] = sum_k F[k] K'[a - k] > 0.5`` of the free indicator ``F`` with
a covering copy raster ``K'``, on the same padded size.

Three variants per rotation
---------------------------
* **centre** (``D_c``, ``K_c``: pixel-centre sampling, the usual FFT docking estimate). Fast but
  not conservative: two centre rasters with no common pixel can overlap by up to about a pixel
  width along their boundaries, so too many placements are admitted and A is biased high, I low,
  by O(h), strongly amplified in tapered mouths (C-shape mouth 30 deg, h = 0.01,
  I 9% low). Reported as the point estimate, never as the error bar.
* **lower bound** (certified for the true A, any rotation sample). For a lattice ``z`` and a
  sampled ``R``: let ``K_out`` = pixels meeting ``R D``, ``K_in`` = pixels inside ``R D``,
  ``D_out`` = pixels meeting ``D``. If ``z + K_out`` and ``D_out`` share no pixel, then
  ``z + R D ⊆ z + K_out`` and ``D ⊆ D_out`` have disjoint interiors, so the placement is free and
  ``z + K_in ⊆ z + R D ⊆ Acc``. Hence ``L = ∪ (z + K_in)`` over such ``z`` and sampled ``R`` is a
  subset of ``Acc``. No translation offset is needed: only lattice translations are claimed.
* **upper bound** (certified for the true A: every real translation and every rotation). The
  rotations ``[0, 2 pi / s)`` (``s`` = cyclic symmetry order) are cut into ``S`` slabs of width
  ``dt`` with midpoints ``m``; every point of ``D`` is within ``rho`` of the origin, so for
  ``theta`` in the slab ``R_theta D ⊆ R_m D ⊕ disk(e)`` and ``R_m D ⊖ disk(e) ⊆ R_theta D`` with
  ``e = 2 rho sin(dt / 4)``. Any real ``z`` is ``z0 + d`` with ``z0`` the nearest lattice point and
  ``|d|_inf <= h/2``. Let ``B(p, a)`` be the closed box of half-side ``a`` about pixel centre
  ``p`` and define ``K_pt = {p : B(p, h/2) ⊆ R_m D ⊖ disk(e)}`` (a pixel inside the eroded
  copy) and ``K_out^+ = {p : B(p, h) ∩ (R_m D ⊕ disk(e)) ≠ ∅}`` (a pixel grown by the
  translation quantization, meeting the dilated copy). Suppose ``z0`` fails the test: some
  pixel ``a`` has its centre ``x_a`` in the interior of ``D`` (``D_c``, centre sampling) and
  ``a - k`` in ``K_pt``. Then for every ``theta`` in the slab and every ``|d|_inf <= h/2`` the
  point ``x_a`` lies in ``z0 + d + R_theta D`` (``x_a - z0 - d`` is in ``B(x_{a-k}, h/2)``),
  so a neighbourhood of ``x_a`` inside ``D`` meets the copy's interior: every placement of the
  cell x slab overlaps ``D``. Contrapositive: a free ``(z, R_theta)`` has its ``z0`` passing the
  test ``D_c ⋆ K_pt < 0.5``. And ``z + R_theta D ⊆ z0 + K_out^+`` (the pixel holding
  ``d + q`` has ``q`` in its ``B(., h)``). So ``U = ∪ (z0 + K_out^+)`` over passing ``z0`` and
  all slabs contains ``Acc``. The penetration this test tolerates is only the quantization
  ``h/2`` plus ``e`` (the obstacle side is centre-sampled, which is exact for a point test); the
  cover adds about ``h + e`` more. Erosion and dilation by ``e`` are conservative
  (:func:`.raster.offset_pair`).

Areas are exact given the pixel sets: with ``w_H(p)``, ``w_D(p)`` the exact fractions of pixel
``p`` inside ``H`` and ``D`` (:func:`.raster.area_weights`), ``|S ∩ (H minus D)| =
h^2 sum_{p in S} (w_H - w_D)``. Since ``Acc ∩ D`` has no area,
``A in [|L ∩ H \ D|, |U ∩ H \ D|] / |H|`` and, from the inaccessible region itself,
``I in [|H \ (D ∪ U)|, |H \ (D ∪ L)|] / |H|``; both pairs satisfy ``A + I + |D|/|H| = 1``. The
bracket covers translation quantization and rotation sampling at once; it is exact for the
given polygon (arc resolution is the caller's). Its width is O(h + rho dt) (the default slab
count makes ``e <= h``); a free set that exists only at an exact fit (zero-width channel, a single
admissible angle) shows up in ``U`` but not in ``L``. Touching is allowed throughout.

Rotation samples
----------------
Centre and lower bound use the slab midpoints plus the critical angles (an edge of the copy
anti-parallel to an edge of the grain, ``theta = phi_i - phi_j + pi``) of edges at least
``critical_edge * rho`` long (short arc chords cannot be resolved by pixels and would add
thousands of angles). The angular coverage ``c(p)`` uses the slab midpoints only (uniform
weights); the slab version of ``U`` gives a certified upper bound of ``c``.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy import fft as sfft
from shapely.geometry import Polygon

from perifem.accessibility.raster import (
    PixelGrid,
    area_weights,
    grid_for,
    offset_pair,
    rasterize,
    rotate,
    rotation_radius,
)


@dataclass
class FFTResult:
    """Result of :func:`accessibility_fft` (areas in polygon units squared, angles in rad).

    ``accessibility``, ``inaccessibility`` and ``angular_coverage`` are the pixel-centre
    estimates (they sum with the centre-sampled grain area to 1); ``accessibility_bracket`` and
    ``inaccessibility_bracket`` are certified and ``angular_coverage_upper`` bounds the mean of
    c(p) from above. ``grain_area`` and ``hull_area`` are exact (polygon areas).
    Masks are ``(n, n)`` boolean arrays on :attr:`grid` (rows = y).
    """

    accessibility: float
    inaccessibility: float
    angular_coverage: float
    grain_area: float
    hull_area: float
    rotations: int
    arc_segments: int | None
    method: str
    inaccessibility_bracket: tuple[float, float]
    seconds: float
    pixel: float
    accessibility_bracket: tuple[float, float]
    angular_coverage_upper: float
    slabs: int
    slab_slack: float
    symmetry: int
    correlation_dtype: str
    grid: PixelGrid = field(repr=False)
    accessible: np.ndarray = field(repr=False)
    accessible_lower: np.ndarray = field(repr=False)
    accessible_upper: np.ndarray = field(repr=False)
    inaccessible: np.ndarray = field(repr=False)
    coverage: np.ndarray = field(repr=False)
    hull_weight: np.ndarray = field(repr=False)

    def to_result(self):
        """This result as the shared :class:`perifem.accessibility.result.AccessibilityResult`.

        Pixel-centre values become the point estimates, the certified brackets and masks go to
        ``extra``; the coverage field is given at the pixel centres of H minus D.
        """
        from perifem.accessibility.result import AccessibilityResult

        rows, cols = np.nonzero(np.isfinite(self.coverage))
        xy = np.column_stack([self.grid.coords[cols], self.grid.coords[rows]])
        extra = {k: getattr(self, k) for k in (
            "accessibility_bracket", "angular_coverage_upper", "slabs", "slab_slack", "symmetry",
            "correlation_dtype", "grid", "accessible", "accessible_lower", "accessible_upper",
            "inaccessible", "hull_weight")}
        return AccessibilityResult(
            accessibility=self.accessibility, inaccessibility=self.inaccessibility,
            angular_coverage=self.angular_coverage, grain_area=self.grain_area, hull_area=self.hull_area,
            rotations=self.rotations, arc_segments=self.arc_segments, method=self.method,
            inaccessibility_bracket=self.inaccessibility_bracket, seconds=self.seconds,
            voxel_size=self.pixel, coverage_points=xy, coverage_values=self.coverage[rows, cols], extra=extra)


def _workers() -> int:
    return max(1, min(4, os.cpu_count() or 1))


class Correlator:
    """FFT cross-correlation against fixed obstacle rasters, and convolution for covers.

    Parameters
    ----------
    grid : PixelGrid
        Common grid of obstacle and copies.
    obstacles : dict of str -> ndarray of bool
        Obstacle rasters ``(n, n)`` by name; their spectra are computed once.
    workers : int, optional
        ``scipy.fft`` worker threads.
    """

    def __init__(self, grid: PixelGrid, obstacles: dict[str, np.ndarray], workers: int | None = None):
        n = grid.n
        self.n = n
        self.N = sfft.next_fast_len(2 * n, real=True)
        self.workers = workers or _workers()
        self._k = np.arange(-(n - 1), n) % self.N
        self.spectra = {key: self._rfft(v) for key, v in obstacles.items()}
        self.dtype = np.dtype(np.float64)

    def _rfft(self, a: np.ndarray) -> np.ndarray:
        return sfft.rfft2(a.astype(np.float64), s=(self.N, self.N), workers=self.workers)

    def _irfft(self, spec: np.ndarray) -> np.ndarray:
        out = sfft.irfft2(spec, s=(self.N, self.N), workers=self.workers)
        self.dtype = out.dtype
        return out

    def free(self, key: str, copy: np.ndarray) -> np.ndarray:
        """Translations ``k`` (shape ``(2n-1, 2n-1)``, index ``k + n - 1``) with no common pixel."""
        ov = self._irfft(self.spectra[key] * np.conj(self._rfft(copy)))
        return ov[np.ix_(self._k, self._k)] < 0.5

    def cover(self, free: np.ndarray, copy: np.ndarray) -> np.ndarray:
        """Pixels ``(n, n)`` covered by ``copy`` placed at every ``free`` translation."""
        F = np.zeros((self.N, self.N))
        F[np.ix_(self._k, self._k)] = free
        c = self._irfft(sfft.rfft2(F, workers=self.workers) * self._rfft(copy))
        return c[: self.n, : self.n] > 0.5


def validate(polygon) -> Polygon:
    """Return ``polygon`` if it is a valid, non-empty shapely Polygon of positive area."""
    if not isinstance(polygon, Polygon):
        raise ValueError(f"expected a shapely Polygon, got {type(polygon).__name__}")
    if polygon.is_empty or not polygon.is_valid or not polygon.area > 0:
        reason = "empty" if polygon.is_empty else shapely.is_valid_reason(polygon)
        raise ValueError(f"invalid grain polygon ({reason}, area {polygon.area:g})")
    return polygon


def critical_angles(polygon: Polygon, period: float = 2 * math.pi, min_edge: float = 0.0) -> np.ndarray:
    """Rotations where an edge of the copy is anti-parallel to an edge of the grain.

    Parameters
    ----------
    polygon : shapely.Polygon
        Grain.
    period : float
        Rotation period (``2 pi / symmetry``); angles are reduced to ``[0, period)``.
    min_edge : float
        Only edges at least this long are used.

    Returns
    -------
    ndarray
        Sorted unique angles (rad), duplicates within 1e-9 merged.
    """
    phis = []
    for ring in [polygon.exterior, *polygon.interiors]:
        seg = np.diff(np.asarray(ring.coords), axis=0)
        keep = np.hypot(seg[:, 0], seg[:, 1]) >= min_edge
        phis.append(np.arctan2(seg[keep, 1], seg[keep, 0]))
    phi = np.concatenate(phis)
    th = np.mod((phi[:, None] - phi[None, :] + math.pi).ravel(), period)
    th = np.sort(np.where(period - th < 1e-9, 0.0, th))
    return th[np.concatenate([[True], np.diff(th) > 1e-9])] if th.size else th


def default_slabs(rho: float, pixel: float, symmetry: int = 1) -> int:
    """Slab count making the slab displacement bound ``e = 2 rho sin(dt/4)`` at most ``pixel``."""
    dt = 4.0 * math.asin(min(1.0, pixel / (2.0 * rho)))
    return max(1, math.ceil(2 * math.pi / symmetry / dt - 1e-9))


@dataclass
class SlabSetup:
    """Shared setup of the FFT methods (grid, obstacle rasters, offset copies, hull weights)."""

    polygon: Polygon
    grid: PixelGrid
    slabs: int
    period: float
    slack: float
    mids: np.ndarray
    D_c: np.ndarray
    D_in: np.ndarray
    D_out: np.ndarray
    eroded: object
    dilated: object
    hull: Polygon
    w_hull: np.ndarray
    w_grain: np.ndarray
    corr: Correlator

    def copies(self, theta: float) -> dict[str, np.ndarray]:
        """Rasters of the copy rotated by ``theta``: ``c``, ``in``, ``out`` (pixel boxes)."""
        r = rasterize(rotate(self.polygon, theta), self.grid)
        return {"c": r["centre"], "in": r["inner"], "out": r["outer"]}

    def slab_copies(self, theta_mid: float) -> tuple[np.ndarray, np.ndarray]:
        """``K_pt`` and ``K_out^+`` of the slab centred at ``theta_mid`` (module docstring)."""
        k_pt = rasterize(rotate(self.eroded, theta_mid), self.grid, kinds=("inner",))["inner"]
        k_out_plus = rasterize(rotate(self.dilated, theta_mid), self.grid, half=self.grid.h,
                               kinds=("outer",))["outer"]
        return k_pt, k_out_plus

    def area(self, mask: np.ndarray) -> float:
        """Exact area of (pixel set ``mask``) ∩ H."""
        return float(self.w_hull[mask].sum()) * self.grid.pixel_area

    def free_area(self, mask: np.ndarray) -> float:
        """Exact area of (pixel set ``mask``) ∩ (H minus D)."""
        return float((self.w_hull - self.w_grain)[mask].sum()) * self.grid.pixel_area


def prepare_slabs(polygon: Polygon, pixel: float, slabs: int | None, symmetry: int,
          workers: int | None = None) -> SlabSetup:
    """Build the grid, obstacle rasters and spectra shared by the FFT and reachable methods."""
    polygon = validate(polygon)
    if int(symmetry) < 1:
        raise ValueError(f"symmetry = {symmetry!r} must be an integer >= 1")
    rho = rotation_radius(polygon)
    period = 2 * math.pi / int(symmetry)
    mismatch = shapely.symmetric_difference(rotate(polygon, period), polygon).area
    if symmetry > 1 and mismatch > 1e-9 * polygon.area:
        raise ValueError(f"symmetry = {symmetry}: the grain is not invariant under a rotation "
                         f"by 2 pi / {symmetry} about the origin")
    S = int(slabs) if slabs else default_slabs(rho, pixel, symmetry)
    if S < 1:
        raise ValueError(f"rotations = {slabs!r} must be >= 1")
    dt = period / S
    slack = 2.0 * rho * math.sin(dt / 4.0)
    grid = grid_for(polygon, pixel, margin=slack + pixel)
    r = rasterize(polygon, grid)
    D_c, D_in, D_out = r["centre"], r["inner"], r["outer"]
    eroded, dilated = offset_pair(polygon, slack)
    hull = polygon.convex_hull
    corr = Correlator(grid, {"c": D_c, "in": D_in, "out": D_out}, workers)
    return SlabSetup(polygon, grid, S, period, slack, (np.arange(S) + 0.5) * dt, D_c, D_in, D_out,
                     eroded, dilated, hull, area_weights(hull, grid), area_weights(polygon, grid), corr)


def accessibility_fft(polygon: Polygon, pixel: float = 0.01, rotations: int | None = None,
                      include_critical: bool = True, symmetry: int = 1,
                      critical_edge: float = 0.1, arc_segments: int | None = None,
                      workers: int | None = None) -> FFTResult:
    """Accessibility by FFT correlation, pixel-centre estimate plus certified bracket.

    Parameters
    ----------
    polygon : shapely.Polygon
        The grain (holes allowed); rotations are about the origin.
    pixel : float
        Pixel side ``h`` (polygon units).
    rotations : int, optional
        Number of rotation slabs over ``[0, 2 pi / symmetry)`` (their midpoints are the uniform
        samples). Default: :func:`default_slabs`, so that the slab slack is at most one pixel.
    include_critical : bool
        Add the critical angles to the samples of the centre estimate and the lower bound.
    symmetry : int
        Cyclic symmetry order of the grain (e.g. ``Family.symmetry(params)``).
    critical_edge : float
        Minimum edge length for critical angles, as a fraction of the rotation radius.
    arc_segments : int, optional
        Arc resolution the polygon was built with (reported only).
    workers : int, optional
        ``scipy.fft`` threads.

    Returns
    -------
    FFTResult
    """
    t0 = time.perf_counter()
    st = prepare_slabs(polygon, pixel, rotations, symmetry, workers)
    rho = rotation_radius(polygon)
    extra = critical_angles(polygon, st.period, critical_edge * rho) if include_critical else np.empty(0)
    n, corr = st.grid.n, st.corr
    cov_c, cov_lo, cov_up = (np.zeros((n, n), dtype=bool) for _ in range(3))
    count_c = np.zeros((n, n), dtype=np.int32)
    count_up = np.zeros((n, n), dtype=np.int32)

    def sampled(theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Centre-sampled cover and certified lower cover at one rotation."""
        k = st.copies(theta)
        return (corr.cover(corr.free("c", k["c"]), k["c"]),
                corr.cover(corr.free("out", k["out"]), k["in"]))

    for theta in st.mids:
        cc, cl = sampled(theta)
        cov_c |= cc
        count_c += cc
        cov_lo |= cl
        k_pt, k_out_plus = st.slab_copies(theta)
        cu = corr.cover(corr.free("c", k_pt), k_out_plus)
        cov_up |= cu
        count_up += cu
    for theta in extra:
        cc, cl = sampled(theta)
        cov_c |= cc
        cov_lo |= cl
    H, Dg = st.hull.area, polygon.area
    A_c = st.area(cov_c) / H
    inacc = ~(cov_c | st.D_c)
    I_c = st.area(inacc) / H
    A_br = (st.free_area(cov_lo) / H, st.free_area(cov_up) / H)
    I_br = (st.free_area(~cov_up) / H, st.free_area(~cov_lo) / H)
    outside = ~st.D_c & (st.w_hull > 0)
    cfield = np.where(outside, count_c / st.slabs, np.nan)
    wo = st.w_hull * outside
    c_mean = float((wo * count_c).sum() / (st.slabs * wo.sum())) if wo.sum() > 0 else 0.0
    c_up = float((wo * count_up).sum() / (st.slabs * wo.sum())) if wo.sum() > 0 else 0.0
    return FFTResult(
        accessibility=A_c, inaccessibility=I_c, angular_coverage=c_mean, grain_area=Dg, hull_area=H,
        rotations=int(st.slabs + extra.size), arc_segments=arc_segments,
        method="fft", inaccessibility_bracket=I_br, seconds=time.perf_counter() - t0, pixel=float(pixel),
        accessibility_bracket=A_br,
        angular_coverage_upper=c_up, slabs=st.slabs, slab_slack=st.slack, symmetry=int(symmetry),
        correlation_dtype=str(corr.dtype), grid=st.grid, accessible=cov_c, accessible_lower=cov_lo,
        accessible_upper=cov_up, inaccessible=inacc & (st.w_hull > 0), coverage=cfield, hull_weight=st.w_hull,
    )


def fft_convergence(polygon: Polygon, pixels=(0.04, 0.02, 0.01),
                    **kwargs) -> list[tuple[float, float, float, float, float]]:
    """Run :func:`accessibility_fft` at several pixel sizes.

    Returns
    -------
    list of (pixel, I_centre, I_lower, I_upper, seconds)
        One row per pixel size, in the given order; ``kwargs`` go to :func:`accessibility_fft`
        (the slab count defaults to one matched to each pixel).
    """
    rows = []
    for h in pixels:
        r = accessibility_fft(polygon, pixel=h, **kwargs)
        rows.append((float(h), r.inaccessibility, *r.inaccessibility_bracket, r.seconds))
    return rows
