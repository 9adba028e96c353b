r"""Certified 3D accessibility: branch and bound over cells of SO(3).

Definitions as in :mod:`.fft3d`: ``Acc`` is the union of the free copies ``z + R D`` (meeting the
grain ``D`` in zero volume), ``H`` the convex hull, ``I = |H \ (D ∪ Acc)| / |H|``. The result is a
bracket ``I_lower <= I <= I_upper`` that holds for every rotation and every real translation (for
the meshed polyhedron, with the voxel volume fractions of :mod:`.fft3d`), not only for the
rotations sampled.

Rotation cells
--------------
Rotations are written as rotation vectors ``v`` (axis times angle) in the cube ``[-pi, pi]^3``,
which covers SO(3). A cell is a sub-cube of half-side ``sigma = pi / 2^level`` about ``v_c``.
For every ``v`` in the cell and every point ``x``, ``angle(R_v x, R_{v_c} x) <= |v - v_c|
<= sqrt(3) sigma`` (Hartley and Kahl, "Global optimization through rotation space search",
IJCV 82, 2009), so a point at radius ``r`` moves by at most
``e(r) = 2 r sin(min(sqrt(3) sigma, pi) / 2) = s r``. Cells entirely outside the ball
``|v| <= pi`` repeat rotations of other cells and are dropped, and so are cells outside the
Dirichlet domain of the grain's symmetry group (:func:`.rotations.outside_domain`): ``R g D = R D``.
Refining a cell gives its 8 half-size children.

Per cell, on a voxel grid of side ``h`` (voxel sets of :class:`.voxel.Solid`)
----------------------------------------------------------------------------
* **subset**: the exact rotation ``R_c`` at the cell centre, free test on outer sets, cover by
  inner sets (the lower cover of :mod:`.fft3d`): ``L_c ⊆ Acc``.
* **superset** (every rotation of the cell, every real translation of each lattice cell): the
  upper cover of :mod:`.fft3d` with a slack that grows with the radius. With ``|c|`` the voxel
  centre's distance from the origin and ``rho`` the grain's radius, ``K_pt`` = voxels whose box
  of half-side ``h/2`` lies in ``R_c D`` eroded by ``e``, threshold
  ``h/2 + s min(|c| + sqrt(3) h/2, rho)``; ``K_up`` = voxels whose box of half-side ``h`` meets
  ``R_c D`` dilated by ``e``, threshold ``h + s min(|c| + sqrt(3) h, rho)`` (a point of the box
  is at most ``|c| + sqrt(3) a`` from the origin, and no point of the copy beyond ``rho``). Then
  ``U_C = ∪ (z + K_up)`` over the lattice ``z`` with ``D_pt ⋆ K_pt < 1/2`` contains every copy
  ``z + R D`` free for some ``R`` in the cell. Cells whose slack ``s rho`` exceeds
  ``max_slack * rho`` skip this step (their superset is everything).

Branch and bound
----------------
``L`` = union of all subsets (it only grows; the identity, a cell corner at every level, is
sampled once more), each leaf keeps its superset restricted to the voxels of ``H \ D`` not in
``L`` (a child's is intersected with its parent's: both contain the child's copies, so the
bracket is nested under refinement). Undecided voxels = in some leaf's list, not in ``L``;
``Acc ⊆ L ∪ undecided`` and ``L ⊆ Acc``, so with the free weights ``w_H - w_D``

``I_upper = (|H| - |D|)/|H| - |L|_w / |H|``, ``I_lower = I_upper - |undecided|_w / |H|``.

``V0`` = union of the zero-slack supersets of the centre rotations evaluated (only translation
and voxel quantization left). A leaf whose list lies in ``L`` is closed (pruned). Open leaves
whose list reaches voxels outside ``L ∪ V0`` are refined first (coarsest, then heaviest), then the
others (coarsest first; their children still add samples to ``L``), ``chunk`` leaves at a time,
until the width reaches ``width`` or a cost limit (cells, wall seconds). The estimate is the
bracket's midpoint (within half the width of the true value).

Critical rotations
------------------
A uniform sample misses the poses that reach closest to a flat wall: a copy's planar face flush
against one of the grain's (a copy tilted by ``t`` against a face of radius ``r`` leaves a gap
up to ``r t``). The rotations ``R n_i = -n_j`` for every planar face ``i`` of the mesh and every planar face
``j`` off the convex hull's boundary (a face on it bounds no part of ``H \ D``;
:meth:`.voxel.SurfaceMesh.planar_faces`), spun about ``n_j`` by ``aligned_spins`` angles
(:func:`.rotations.face_to_face`), are evaluated once as exact samples: they add to ``L`` only
(any exact rotation's subset lies in ``Acc``), so the bracket stays certified.

Voxel refinement in the undecided band
--------------------------------------
With ``refine = m`` (odd), after the branch and bound the subsets of the exact samples (the
identity, the critical rotations and the cell centres whose subset reached the region) are
recomputed on the lattice of side ``h / m`` aligned with the coarse one (each coarse voxel is
exactly ``m^3`` fine voxels; the fine window only needs to hold the grain, not the superset
margin), by the same outer free test and inner cover: a subset of ``Acc`` again. Only the
undecided coarse voxels use it: with ``phi(v)`` the fraction of the fine free weight of ``v``
inside the fine subsets, ``v`` contributes ``w(v) phi(v)`` to ``|L|_w`` and ``w(v) (1 - phi(v))``
to the undecided weight, so ``I_lower`` is unchanged, ``I_upper`` can only fall (the bracket is
nested), and the fine quadrature only splits each coarse voxel's weight. The FFTs are over the
whole fine window: the free test of a copy involves the whole copy, and a sparse test of the
band points against the free copies costs more than the window's FFT wherever the band is most
of the hull (the sphere pacman's mouth at every affordable ``h``).

Exact free test near contact
----------------------------
The outer-set free test rejects every lattice translation whose copy comes within about a voxel
of the grain, so the subsets stop short of the walls they slide along. With ``pieces`` (convex
pieces whose union contains the mesh, :mod:`.pieces`; the sphere pacman's two half balls), each
translation the outer test rejects, that the interior test does not prove overlapping
(``D_pt ⋆ K_in < 1/2``) and whose inner set meets the target (``H \ D``, or the undecided band
on the fine lattice), is tested exactly: a separating plane for every pair of pieces proves the
copy free. The certified free translations join the outer test's before the inner cover, so the
subset is still a subset of ``Acc`` (of the mesh: the grown pieces contain it, checked), it only
grows (nested brackets), and the voxel loss at contact is the inner cover's alone. The supersets
and ``V0`` do not use it (``I_lower`` moves only through the order in which leaves are refined).

What is certified
-----------------
``I_lower <= I <= I_upper`` for the meshed polyhedron (whose volume is within the sagitta of the
analytic solid's), with the documented quadrature: the voxel volume fractions of the boundary
voxels of ``H`` and ``D`` inside the decided sets are midpoint sums of ``fine^3`` points (second
order, cancelling), the totals ``|H|``, ``|D|`` are exact. Every other step (subsets, supersets,
rotation slack, the exact free test) is a proof up to floating-point round-off, guarded by
margins.

Width split
-----------
The width is reported as a **voxel part**, the undecided weight in ``V0`` (voxels in the voxel
gap between the zero-slack superset and the subset of some rotation evaluated; finer voxels at
those rotations would decide them, though a finer cell may also bring a sample that covers
them), and a **rotation part**, the rest: undecided only because no cell reaching them is fine
enough. ``work["supersets"]`` counts the leaves with a superset of their own (cells of slack
``<= max_slack * rho``, or the single exact identity of an SO(3)-invariant grain); while it is 0
every leaf lists the whole region, ``I_lower`` is the quadrature offset ``max(0, (|H| - |D|)/|H|
- sum(w_H - w_D))``, and the split only says which undecided voxels lie in the voxel gap
of some sampled rotation.

Parallelism: the cells of each chunk are dealt round-robin over the ranks of ``comm``; subsets are
OR-reduced and the leaves' lists gathered, so every rank holds the same tree and any rank count
gives the same bracket (with a cell limit; a time limit stops where the clock says).
"""
from __future__ import annotations

import heapq
import math
import time
from functools import partial
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from perifem.accessibility import rotations as rot
from perifem.accessibility.fft3d import Correlator, grain_symmetry, volumes
from perifem.accessibility.flush import applies as flush_applies, flush_cover
from perifem.accessibility.pieces import ConvexPieces, pieces_for
from perifem.accessibility.result import AccessibilityResult
from perifem.accessibility.voxel import DEFAULT_MESH_SIZE, Solid, SurfaceMesh, VoxelGrid, as_surface

SQRT3 = math.sqrt(3.0)
AXIAL_ORDER = 12
"""Order of the cyclic subgroup used for grains with a continuous axial symmetry."""


def cell_slope(level: int) -> float:
    """Displacement per unit radius ``2 sin(min(sqrt(3) sigma, pi) / 2)`` of a cell of ``level``."""
    return 2.0 * math.sin(min(SQRT3 * math.pi / 2**level, math.pi) / 2.0)


def _threshold(r: np.ndarray, a: float, slope: float, rho: float) -> np.ndarray:
    """L-infinity threshold ``a + slope * min(r + sqrt(3) a, rho)`` for boxes of half-side ``a``."""
    return a + slope * np.minimum(np.asarray(r) + SQRT3 * a, rho)


def cell_centres(level: int, ijk: np.ndarray) -> np.ndarray:
    """Rotation vectors of the centres of cells ``ijk`` (``(k, 3)`` ints) of ``level``."""
    sigma = math.pi / 2**level
    return -math.pi + (2 * np.asarray(ijk, dtype=np.float64) + 1) * sigma


def admissible(level: int, ijk: np.ndarray, group: np.ndarray | None) -> tuple[np.ndarray, int, int]:
    """Cells that meet the ball ``|v| <= pi`` and the symmetry domain: ``(kept ijk, dropped by the
    ball, dropped by the symmetry)``."""
    sigma = math.pi / 2**level
    v = cell_centres(level, ijk)
    near = np.linalg.norm(np.maximum(np.abs(v) - sigma, 0.0), axis=1) <= math.pi
    out = rot.outside_domain(Rotation.from_rotvec(v[near]).as_matrix(), min(SQRT3 * sigma, math.pi), group)
    kept = ijk[near][~out]
    return kept, int((~near).sum()), int(out.sum())


class _Tree:
    """Leaves of the branch and bound and the undecided-voxel bookkeeping (identical on every rank).

    ``L``: voxels in some subset; ``V0``: voxels in the zero-slack superset of some evaluated
    centre rotation (finer cells alone cannot exclude them); ``count``: leaves listing each voxel.
    A leaf whose list lies in ``L`` is closed (dropped). Open leaves are refined first when their
    list reaches voxels outside ``L ∪ V0`` (coarsest, then heaviest first), then the others,
    coarsest first, whose children still add rotation samples to ``L``.
    """

    def __init__(self, free_w: np.ndarray, region: np.ndarray):
        self.free_w = free_w.ravel()
        self.L = np.zeros(free_w.size, dtype=bool)
        self.V0 = np.zeros(free_w.size, dtype=bool)
        self.count = np.zeros(free_w.size, dtype=np.int32)
        self.heap: list[tuple[bool, int, float, int, tuple[int, int, int], np.ndarray]] = []
        self.root = np.nonzero(region.ravel())[0]
        self.seq = 0
        self.closed = 0

    def add(self, level: int, ijk: tuple[int, int, int], lst: np.ndarray) -> None:
        lst = lst[~self.L[lst]]
        if lst.size == 0:
            self.closed += 1
            return
        self.count[lst] += 1
        gain = float(self.free_w[lst[~self.V0[lst]]].sum())
        heapq.heappush(self.heap, (gain == 0, level, -gain, self.seq, ijk, lst))
        self.seq += 1

    def pop_open(self, k: int) -> list[tuple[int, tuple[int, int, int], np.ndarray]]:
        """Up to ``k`` open leaves in priority order (closed ones are dropped on the way)."""
        out = []
        while self.heap and len(out) < k:
            _, level, _, _, ijk, lst = heapq.heappop(self.heap)
            self.count[lst] -= 1
            lst = lst[~self.L[lst]]
            if lst.size:
                out.append((level, ijk, lst))
            else:
                self.closed += 1
        return out

    def undecided(self) -> np.ndarray:
        return (self.count > 0) & ~self.L


def exact_free(free: np.ndarray, free_pt: np.ndarray, misses: np.ndarray, pieces: ConvexPieces | None,
               R: np.ndarray, h: float, stats: dict | None = None) -> np.ndarray:
    """The voxel free indicator ``free`` (padded ``N^3``, lattice side ``h``) with the translations
    it rejects, but that are not certainly overlapping (``free_pt``: ``D_pt ⋆ K_in < 1/2``) and
    whose inner set meets the target voxels (``misses``: ``T ⋆ K_in < 1/2``, where they do not),
    set free where :meth:`.pieces.ConvexPieces.free` certifies the copy ``h k + R D`` free.

    ``stats`` (optional) accumulates ``exact_candidates`` and ``exact_free``.
    """
    if pieces is None:
        return free
    cand = np.nonzero(((free < 0.5) & (free_pt > 0.5) & (misses < 0.5)).ravel())[0]
    N = free.shape[0]
    k = np.column_stack(np.unravel_index(cand, free.shape))
    ok = pieces.free(R, h * np.where(k < N // 2, k, k - N))
    out = free.copy()
    out.ravel()[cand[ok]] = 1.0
    if stats is not None:
        stats["exact_candidates"] = stats.get("exact_candidates", 0) + int(cand.size)
        stats["exact_free"] = stats.get("exact_free", 0) + int(ok.sum())
    return out


def band_fraction(surf: SurfaceMesh, grid: VoxelGrid, m: int, rotations: list[np.ndarray], band: np.ndarray,
                  comm=None, *, fine: int = 2, surface_tol: float = 0.25, workers: int | None = None,
                  pieces: ConvexPieces | None = None, flush_spins: int = 0, stats: dict | None = None) -> np.ndarray:
    """Fraction of each band voxel's free weight covered by certified subsets on a grid ``m`` times finer.

    The fine lattice (side ``h / m``, ``m`` odd, centred at the origin) splits each coarse voxel
    of ``grid`` into exactly ``m^3`` fine ones; its window holds the grain plus one coarse voxel
    (the copies' extent), not the coarse superset margin. Per rotation ``R`` (exact; dealt over the
    ranks of ``comm``, OR-reduced): free translations by the outer test (and, with ``pieces``, the
    exact test of :func:`exact_free`), covered by the inner set (:mod:`.fft3d`'s lower cover), a
    subset of the accessible set.

    Parameters
    ----------
    surf : SurfaceMesh
    grid : VoxelGrid
        The coarse grid.
    m : int
        Odd refinement factor.
    rotations : list of ndarray (3, 3)
    band : bool ndarray (n, n, n)
        Coarse voxels to refine (the undecided ones).
    pieces : ConvexPieces, optional
        Convex pieces containing the grain (exact free test near contact).
    flush_spins : int
        With ``pieces``: spins of the copies resting face to face on the grain's flat faces
        (:func:`.flush.flush_cover`, on the fine lattice; 0: none).
    stats : dict, optional
        Accumulates the exact test's and the flush cover's counts on this rank.

    Returns
    -------
    ndarray (n, n, n)
        ``phi``: fine free weight inside the subsets over the fine free weight, in the band (0 where
        the fine free weight is 0 and outside the band).
    """
    h, n, M = grid.h, grid.n, grid.M
    hf = h / m
    K = min(M, int(math.ceil((surf.rho + h) / h)) + 1)  # coarse half-width of the fine window
    fgrid = VoxelGrid(hf, m * K + (m - 1) // 2)
    solid = Solid(surf, hf, reach=hf / 2 * (1 + 1e-9), fine=fine, surface_tol=surface_tol)
    corr = Correlator(fgrid.n, workers)
    obst = solid.rasters(fgrid, None, {"out": ("outer", hf / 2), "pt": ("inner", solid.lookup_radius)})
    D_hat = {k: corr.spectrum(v) for k, v in obst.items() if pieces is not None or k == "out"}
    sl = (slice(M - K, M + K + 1),) * 3  # the coarse voxels of the fine window
    band_f = np.repeat(np.repeat(np.repeat(band[sl], m, 0), m, 1), m, 2)  # the fine voxels of the band
    if pieces is not None:  # target of the exact test
        D_hat["band"] = corr.spectrum(band_f)
    w_D, w_H, _, _ = volumes(solid, fgrid)
    cover = np.zeros((fgrid.n,) * 3, dtype=bool)
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    for R in rotations[rank::size]:
        k = solid.rasters(fgrid, R, {"out": ("outer", hf / 2), "in": ("inner", hf / 2)})
        K_in = corr.spectrum(k["in"])
        free = corr.free(D_hat["out"], corr.spectrum(k["out"]))
        if pieces is not None:
            free = exact_free(free, corr.free(D_hat["pt"], K_in), corr.free(D_hat["band"], K_in), pieces, R, hf,
                              stats)
        cover |= corr.cover(free, K_in)
    if size > 1:
        from mpi4py import MPI

        comm.Allreduce(MPI.IN_PLACE, cover.view(np.uint8), op=MPI.MAX)
    blocks = (2 * K + 1, m) * 3
    free_f = np.clip(w_H - w_D, 0.0, None)
    covered = free_f * cover
    if flush_applies(pieces) and flush_spins:
        covered = np.maximum(covered, flush_cover(pieces, surf, fgrid, band_f & ~cover, free_f, int(flush_spins),
                                                  comm=comm, stats=stats))
    total = free_f.reshape(blocks).sum(axis=(1, 3, 5))
    inside = covered.reshape(blocks).sum(axis=(1, 3, 5))
    phi = np.zeros((n,) * 3)
    phi[sl] = np.divide(inside, total, out=np.zeros_like(total), where=total > 0)
    return np.where(band, phi, 0.0)


def certified_3d(mesh_or_family: Any, voxel_size: float = 0.1, width: float = 1e-2, *,
                 max_cells: int | None = None, max_seconds: float | None = None, comm=None,
                 params: Mapping[str, Any] | None = None, symmetry: Any = "auto",
                 mesh_size: float = DEFAULT_MESH_SIZE, fine: int = 2, surface_tol: float = 0.25,
                 max_slack: float = 0.2, start_level: int = 2, chunk: int = 8,
                 aligned_spins: int = 8, refine: int = 1, refine_rotations: int | None = None,
                 pieces: Any = "auto", flush_spins: int = 24, workers: int | None = None) -> AccessibilityResult:
    """Certified bracket of the inaccessibility of a 3D grain by branch and bound over SO(3) cells.

    Parameters
    ----------
    mesh_or_family : str, SurfaceMesh, ReferenceMesh or (points, cells)
        A 3D family name (meshed with Gmsh at ``mesh_size``, parameters ``params``) or a mesh;
        rotations are about the origin.
    voxel_size : float
        Voxel side ``h`` (nominal units).
    width : float
        Stop when ``I_upper - I_lower <= width`` (absolute, in I).
    max_cells, max_seconds : int, float, optional
        Cost limits of the branch and bound: cells evaluated (deterministic; the exact samples
        count) and wall seconds, checked after each chunk. The voxel refinement runs after it,
        bounded by ``refine_rotations``.
    comm : mpi4py communicator, optional
        Cells are split over its ranks (None: serial).
    symmetry : "auto", None, "full" or ndarray (m, 3, 3)
        As in :func:`.fft3d.accessibility_3d`; an axial symmetry uses its cyclic subgroup of
        order :data:`AXIAL_ORDER`, a full one the single exact identity rotation.
    mesh_size, fine, surface_tol : float, int, float
        Gmsh surface mesh size; fine points per voxel axis; surface sampling bound over ``h``.
    max_slack : float
        Largest cell displacement ``e(rho)``, over ``rho``, for which the superset is computed
        (it sets the grid margin).
    start_level : int
        Level of the first cells evaluated (half-side ``pi / 2^start_level``); coarser ones are
        only split.
    chunk : int
        Leaves refined between two bracket updates (the result depends on it, not on the ranks).
    aligned_spins : int
        Spins per pair of planar faces of the critical face-to-face rotations (0: none; see the
        module docstring). A grain without planar faces has none.
    refine : int
        Odd voxel refinement factor of the undecided band (1: none).
    refine_rotations : int, optional
        Most exact samples recomputed on the fine lattice (critical rotations first, then the
        identity, then productive cell centres in evaluation order; None: all).
    pieces : "auto", None or ConvexPieces
        Convex pieces containing the grain for the exact free test of the subsets (module
        docstring; :func:`.pieces.pieces_for`): "auto" uses a family's analytic pieces
        (:func:`.pieces.family_pieces`) when ``mesh_or_family`` is a family name, None the voxel
        test alone. Pieces are grown to contain the mesh and checked (ValueError otherwise).
    flush_spins : int
        With pieces about one centre (:func:`.flush.applies`): spins of the copies resting face to
        face on the grain's flat faces, which decide the fine voxels along them (:mod:`.flush`;
        0: none). The band is then refined
        (and decided this way) at ``refine`` 1 too.
    workers : int, optional
        ``scipy.fft`` threads.

    Returns
    -------
    AccessibilityResult
        ``method = "certified3d"``, ``inaccessibility`` = bracket midpoint, the bracket, and in
        ``extra``: ``width``, ``width_voxel``, ``width_rotation``, ``work`` (cells evaluated per
        level, cells with a superset, dropped by the ball and by the symmetry, closed and open
        leaves, chunks, critical rotations, refined rotations and the fine voxel size, CPU
        seconds over all ranks, and ``trace``: ``[wall s, CPU s of this rank, cells, I_lower,
        I_upper]`` after each chunk and after the refinement), the masks ``accessible_lower`` and
        ``undecided`` (coarse) and ``refined_fraction`` (``phi``, 0 outside the refined band).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    h = float(voxel_size)
    if not h > 0:
        raise ValueError(f"voxel size = {voxel_size!r} must be > 0")
    if not width >= 0:
        raise ValueError(f"width = {width!r} must be >= 0")
    if int(fine) < 2:
        raise ValueError(f"fine = {fine!r} must be >= 2")
    if not 0 < max_slack <= 2:
        raise ValueError(f"max_slack = {max_slack!r} must be in (0, 2]")
    if int(start_level) < 0 or int(chunk) < 1:
        raise ValueError(f"start_level = {start_level!r} must be >= 0 and chunk = {chunk!r} >= 1")
    if int(refine) < 1 or int(refine) % 2 == 0:
        raise ValueError(f"refine = {refine!r} must be an odd integer >= 1")
    if int(aligned_spins) < 0 or int(flush_spins) < 0 or (refine_rotations is not None and int(refine_rotations) < 0):
        raise ValueError(f"aligned_spins = {aligned_spins!r}, flush_spins = {flush_spins!r} and refine_rotations = "
                         f"{refine_rotations!r} must be >= 0")
    surf = as_surface(mesh_or_family, params, mesh_size)
    rho = surf.rho
    pieces = pieces_for(pieces, surf, mesh_or_family, params)
    continuous, group = grain_symmetry(surf, mesh_or_family, params, symmetry, h)
    if isinstance(continuous, tuple):
        group = rot.cyclic_group(AXIAL_ORDER, continuous[1])
    full = continuous == "full"
    reach = (h + (0.0 if full else max_slack * rho)) * (1 + 1e-9)
    solid = Solid(surf, h, reach=reach, fine=fine, surface_tol=surface_tol)
    grid = VoxelGrid(h, int(math.ceil((rho + reach + h) / h)) + 1)
    n = grid.n
    corr = Correlator(n, workers)
    obst = solid.rasters(grid, None, {"out": ("outer", h / 2), "pt": ("inner", solid.lookup_radius)})
    D_hat = {k: corr.spectrum(v) for k, v in obst.items()}
    w_D, w_H, V_D, V_H = volumes(solid, grid)
    free_w = (w_H - w_D) * grid.voxel_volume / V_H
    if pieces is not None:  # target of the exact test: the voxels of H \ D
        D_hat["region"] = corr.spectrum(free_w > 0)
    tree = _Tree(free_w, free_w > 0)
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    exact = [np.eye(3)]  # exact samples: the identity, then the critical rotations
    if not full and aligned_spins:
        normals, _, on_hull = surf.planar_faces()  # faces on the hull bound no free region of H
        exact += list(rot.reduce_by_symmetry(rot.face_to_face(normals, normals[~on_hull], int(aligned_spins)), group))
    work = {"cells_evaluated": 0, "supersets": 0, "by_level": {}, "dropped_ball": 0, "dropped_symmetry": 0,
            "chunks": 0, "critical_rotations": len(exact) - 1, "trace": []}
    productive: list[np.ndarray] = []  # centre rotations whose subset reached the region
    exact_stats: dict[str, int] = {}  # exact free test counts on this rank

    def matrix(level: int | None, ijk) -> np.ndarray:
        """Rotation of a cell centre, or exact sample ``ijk`` (``level`` None)."""
        if level is None:
            return exact[ijk]
        return Rotation.from_rotvec(cell_centres(level, np.array([ijk]))[0]).as_matrix()

    def evaluate(level: int | None, ijk, parent: np.ndarray):
        """Subset, zero-slack superset (flat masks) and superset list of one cell (``level`` None:
        exact sample ``ijk``, no rotation slack)."""
        slope = 0.0 if level is None else cell_slope(level)
        R = matrix(level, ijk)
        sup = slope <= max_slack
        specs = {"out": ("outer", h / 2), "in": ("inner", h / 2), "up0": ("outer", h)}
        if sup and slope > 0:
            specs.update(pt=("inner", partial(_threshold, a=h / 2, slope=slope, rho=rho)),
                         up=("outer", partial(_threshold, a=h, slope=slope, rho=rho)))
        k = solid.rasters(grid, R, specs)
        K_in = corr.spectrum(k["in"])
        free_pt = corr.free(D_hat["pt"], K_in)
        free = corr.free(D_hat["out"], corr.spectrum(k["out"]))
        if pieces is not None:
            free = exact_free(free, free_pt, corr.free(D_hat["region"], K_in), pieces, R, h, exact_stats)
        lo = corr.cover(free, K_in).ravel()
        up0 = corr.cover(free_pt, corr.spectrum(k["up0"])).ravel()
        if not sup:
            return lo, up0, parent
        up = up0 if slope == 0 else corr.cover(corr.free(D_hat["pt"], corr.spectrum(k["pt"])),
                                               corr.spectrum(k["up"])).ravel()
        return lo, up0, parent[up[parent]]

    region = tree.free_w > 0

    def run(cells: list[tuple[int | None, Any, np.ndarray]], leaves: bool = True) -> None:
        """Evaluate ``cells`` (split over the ranks), then add their subsets and (if ``leaves``)
        leaves everywhere."""
        mine = [evaluate(*c) for c in cells[rank::size]]
        masks = np.zeros((2, tree.L.size), dtype=bool)
        for lo, up0, _ in mine:
            masks[0] |= lo
            masks[1] |= up0
        lists = [(lst, bool((lo & region).any())) for lo, _, lst in mine]
        if size > 1:
            from mpi4py import MPI

            comm.Allreduce(MPI.IN_PLACE, masks.view(np.uint8), op=MPI.MAX)
            gathered = comm.allgather(lists)
            lists = [gathered[i % size][i // size] for i in range(len(cells))]
        tree.L |= masks[0] & region
        tree.V0 |= masks[1] & region
        for (level, ijk, _), (lst, reached) in zip(cells, lists):
            if leaves:
                tree.add(-1 if level is None else level, ijk, lst)  # -1: an exact sample, never refined
            if level is not None and reached:
                productive.append(matrix(level, ijk))
            key = "identity" if level is None and ijk == 0 else ("critical" if level is None else str(level))
            work["by_level"][key] = work["by_level"].get(key, 0) + 1
        work["cells_evaluated"] += len(cells)
        work["supersets"] += sum(1 for c in cells if (leaves if c[0] is None else cell_slope(c[0]) <= max_slack))
        work["chunks"] += 1

    phi = np.zeros(tree.L.size)  # fine-subset fraction of the undecided voxels (refinement)

    def bracket() -> tuple[float, float]:
        und = tree.undecided()
        hi = (V_H - V_D) / V_H - float(tree.free_w[tree.L].sum()) - float((tree.free_w * phi)[und].sum())
        lo = (V_H - V_D) / V_H - float(tree.free_w[tree.L].sum()) - float(tree.free_w[und].sum())
        return min(1.0, max(0.0, lo)), min(1.0, max(0.0, hi))

    def stop() -> bool:
        lo, hi = bracket()
        work["trace"].append([time.perf_counter() - t0, time.process_time() - c0, work["cells_evaluated"], lo, hi])
        done = (hi - lo <= width or not tree.heap
                or (max_cells is not None and work["cells_evaluated"] >= max_cells)
                or (max_seconds is not None and time.perf_counter() - t0 >= max_seconds))
        return bool(comm.bcast(done, root=0)) if size > 1 else done

    if full:
        run([(None, 0, tree.root)])
    else:
        # the identity (a cell corner) and the critical rotations as exact samples, subsets only
        run([(None, i, tree.root) for i in range(len(exact))], leaves=False)
        tree.add(0, (0, 0, 0), tree.root)  # the whole cube, superset everything
        offsets = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), axis=-1).reshape(8, 3)
        while not stop():
            cells = []
            for level, ijk0, lst in tree.pop_open(int(chunk)):
                kept, db, ds = admissible(level + 1, 2 * np.array(ijk0) + offsets, group)
                work["dropped_ball"] += db
                work["dropped_symmetry"] += ds
                for c in kept:
                    if level + 1 < start_level:  # refined without evaluation (superset: the parent's)
                        tree.add(level + 1, tuple(int(x) for x in c), lst)
                    else:
                        cells.append((level + 1, tuple(int(x) for x in c), lst))
            if cells:
                run(cells)
    fine_h = None
    flush = flush_applies(pieces) and int(flush_spins) > 0
    if int(refine) > 1 or flush:
        todo = (exact[1:] + exact[:1] + productive)[:refine_rotations]
        band = tree.undecided()
        if (todo or flush) and band.any():
            phi = band_fraction(surf, grid, int(refine), todo, band.reshape((n,) * 3), comm, fine=fine,
                                surface_tol=surface_tol, workers=workers, pieces=pieces,
                                flush_spins=int(flush_spins), stats=exact_stats).ravel()
        fine_h = h / int(refine)
        work["refined_rotations"] = len(todo)
        lo_, hi_ = bracket()
        work["trace"].append([time.perf_counter() - t0, time.process_time() - c0, work["cells_evaluated"], lo_, hi_])
    I_lo, I_hi = bracket()
    und = tree.undecided()
    w_total = I_hi - I_lo
    w_vox = min(w_total, float((tree.free_w * (1.0 - phi))[und & tree.V0].sum()))
    cpu = time.process_time() - c0
    counts = [exact_stats.get(k, 0) for k in ("exact_candidates", "exact_free", "flush_tested", "flush_free")]
    if size > 1:
        from mpi4py import MPI

        cpu = comm.allreduce(cpu, op=MPI.SUM)
        counts = [comm.allreduce(c, op=MPI.SUM) for c in counts]
    work.update(exact_pieces=0 if pieces is None else len(pieces),
                exact_margin=None if pieces is None else pieces.margin, exact_candidates=counts[0], exact_free=counts[1],
                flush_spins=int(flush_spins) if flush else 0, flush_tested=counts[2], flush_free=counts[3],
                open_leaves=len(tree.heap), closed_leaves=tree.closed,
                cpu_seconds_all_ranks=cpu, ranks=size,
                grid_size=n, fft_size=corr.N, fine_voxel_size=fine_h, finest_level=max((int(k) for k in work["by_level"] if k.isdigit()),
                                                               default=None))
    I_mid = 0.5 * (I_lo + I_hi)
    shape = (n,) * 3
    extra = dict(grid=grid, width=w_total, width_voxel=w_vox, width_rotation=max(0.0, w_total - w_vox),
                 work=work, target_width=width, symmetry_order=1 if group is None else len(group),
                 continuous_symmetry=continuous, hull_weight=w_H, grain_weight=w_D,
                 accessible_lower=tree.L.reshape(shape), undecided=und.reshape(shape),
                 refined_fraction=np.where(und, phi, 0.0).reshape(shape),
                 accessibility_bracket=(float(tree.free_w[tree.L].sum() + (tree.free_w * phi)[und].sum()),
                                        float(tree.free_w[tree.L | und].sum())),
                 correlation_roundoff=corr.max_roundoff, surface_triangles=len(surf.triangles), mesh_size=mesh_size)
    return AccessibilityResult(
        accessibility=(V_H - V_D) / V_H - I_mid, inaccessibility=I_mid, angular_coverage=math.nan,
        grain_area=V_D, hull_area=V_H, rotations=work["cells_evaluated"], arc_segments=None,
        method="certified3d", inaccessibility_bracket=(I_lo, I_hi), seconds=time.perf_counter() - t0,
        voxel_size=h, accessible=tree.L.reshape(shape), inaccessible=((free_w > 0).ravel() & ~tree.L & ~und).reshape(shape),
        extra=extra)
