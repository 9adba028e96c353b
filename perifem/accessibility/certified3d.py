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
bracket's midpoint (within half the width of the true value). The width is reported as a
**voxel part**, the undecided weight in ``V0`` (finer cells alone cannot remove it: finer voxels
can), and a **rotation part**, the rest (finer cells remove it).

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
from perifem.accessibility.result import AccessibilityResult
from perifem.accessibility.voxel import DEFAULT_MESH_SIZE, Solid, VoxelGrid, as_surface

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


def certified_3d(mesh_or_family: Any, voxel_size: float = 0.1, width: float = 1e-2, *,
                 max_cells: int | None = None, max_seconds: float | None = None, comm=None,
                 params: Mapping[str, Any] | None = None, symmetry: Any = "auto",
                 mesh_size: float = DEFAULT_MESH_SIZE, fine: int = 2, surface_tol: float = 0.25,
                 max_slack: float = 0.2, start_level: int = 2, chunk: int = 8,
                 workers: int | None = None) -> AccessibilityResult:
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
        Cost limits: cells evaluated (deterministic) and wall seconds, checked after each chunk.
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
    workers : int, optional
        ``scipy.fft`` threads.

    Returns
    -------
    AccessibilityResult
        ``method = "certified3d"``, ``inaccessibility`` = bracket midpoint, the bracket, and in
        ``extra``: ``width``, ``width_voxel``, ``width_rotation``, ``work`` (cells evaluated per
        level, dropped by the ball and by the symmetry, closed and open leaves, chunks, CPU
        seconds over all ranks, and ``trace``: ``[wall s, CPU s of this rank, cells, I_lower,
        I_upper]`` after each chunk) and the masks ``accessible_lower`` and ``undecided``.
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
    surf = as_surface(mesh_or_family, params, mesh_size)
    rho = surf.rho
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
    tree = _Tree(free_w, free_w > 0)
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    work = {"cells_evaluated": 0, "supersets": 0, "by_level": {}, "dropped_ball": 0, "dropped_symmetry": 0,
            "chunks": 0, "trace": []}

    def evaluate(level: int | None, ijk: tuple[int, int, int] | None, parent: np.ndarray):
        """Subset, zero-slack superset (flat masks) and superset list of one cell (``level`` None:
        the identity, exact)."""
        slope = 0.0 if level is None else cell_slope(level)
        R = np.eye(3) if level is None else Rotation.from_rotvec(cell_centres(level, np.array([ijk]))[0]).as_matrix()
        sup = slope <= max_slack
        specs = {"out": ("outer", h / 2), "in": ("inner", h / 2), "up0": ("outer", h)}
        if sup and slope > 0:
            specs.update(pt=("inner", partial(_threshold, a=h / 2, slope=slope, rho=rho)),
                         up=("outer", partial(_threshold, a=h, slope=slope, rho=rho)))
        k = solid.rasters(grid, R, specs)
        K_in = corr.spectrum(k["in"])
        lo = corr.cover(corr.free(D_hat["out"], corr.spectrum(k["out"])), K_in).ravel()
        up0 = corr.cover(corr.free(D_hat["pt"], K_in), corr.spectrum(k["up0"])).ravel()
        if not sup:
            return lo, up0, parent
        up = up0 if slope == 0 else corr.cover(corr.free(D_hat["pt"], corr.spectrum(k["pt"])),
                                               corr.spectrum(k["up"])).ravel()
        return lo, up0, parent[up[parent]]

    def run(cells: list[tuple[int | None, tuple[int, int, int] | None, np.ndarray]], leaves: bool = True) -> None:
        """Evaluate ``cells`` (split over the ranks), then add their subsets and (if ``leaves``)
        leaves everywhere."""
        mine = [evaluate(*c) for c in cells[rank::size]]
        masks = np.zeros((2, tree.L.size), dtype=bool)
        for lo, up0, _ in mine:
            masks[0] |= lo
            masks[1] |= up0
        lists = [lst for _, _, lst in mine]
        if size > 1:
            from mpi4py import MPI

            comm.Allreduce(MPI.IN_PLACE, masks.view(np.uint8), op=MPI.MAX)
            gathered = comm.allgather(lists)
            lists = [gathered[i % size][i // size] for i in range(len(cells))]
        region = tree.free_w > 0
        tree.L |= masks[0] & region
        tree.V0 |= masks[1] & region
        for (level, ijk, _), lst in zip(cells, lists):
            if leaves:
                tree.add(-1 if level is None else level, ijk, lst)  # -1: the exact identity, never refined
            key = "identity" if level is None else str(level)
            work["by_level"][key] = work["by_level"].get(key, 0) + 1
        work["cells_evaluated"] += len(cells)
        work["supersets"] += sum(1 for c in cells if c[0] is None or cell_slope(c[0]) <= max_slack)
        work["chunks"] += 1

    def bracket() -> tuple[float, float]:
        hi = (V_H - V_D) / V_H - float(tree.free_w[tree.L].sum())
        lo = hi - float(tree.free_w[tree.undecided()].sum())
        return min(1.0, max(0.0, lo)), min(1.0, max(0.0, hi))

    def stop() -> bool:
        lo, hi = bracket()
        work["trace"].append([time.perf_counter() - t0, time.process_time() - c0, work["cells_evaluated"], lo, hi])
        done = (hi - lo <= width or not tree.heap
                or (max_cells is not None and work["cells_evaluated"] >= max_cells)
                or (max_seconds is not None and time.perf_counter() - t0 >= max_seconds))
        return bool(comm.bcast(done, root=0)) if size > 1 else done

    if full:
        run([(None, None, tree.root)])
    else:
        run([(None, None, tree.root)], leaves=False)  # the identity (a cell corner) as one more sample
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
    I_lo, I_hi = bracket()
    und = tree.undecided()
    w_total = I_hi - I_lo
    w_vox = min(w_total, float(tree.free_w[und & tree.V0].sum()))
    cpu = time.process_time() - c0
    if size > 1:
        from mpi4py import MPI

        cpu = comm.allreduce(cpu, op=MPI.SUM)
    work.update(open_leaves=len(tree.heap), closed_leaves=tree.closed,
                cpu_seconds_all_ranks=cpu, ranks=size,
                grid_size=n, fft_size=corr.N, finest_level=max((int(k) for k in work["by_level"] if k != "identity"),
                                                               default=None))
    I_mid = 0.5 * (I_lo + I_hi)
    shape = (n,) * 3
    extra = dict(grid=grid, width=w_total, width_voxel=w_vox, width_rotation=max(0.0, w_total - w_vox),
                 work=work, target_width=width, symmetry_order=1 if group is None else len(group),
                 continuous_symmetry=continuous, hull_weight=w_H, grain_weight=w_D,
                 accessible_lower=tree.L.reshape(shape), undecided=und.reshape(shape),
                 accessibility_bracket=(float(tree.free_w[tree.L].sum()), float(tree.free_w[tree.L | und].sum())),
                 correlation_roundoff=corr.max_roundoff, surface_triangles=len(surf.triangles), mesh_size=mesh_size)
    return AccessibilityResult(
        accessibility=(V_H - V_D) / V_H - I_mid, inaccessibility=I_mid, angular_coverage=math.nan,
        grain_area=V_D, hull_area=V_H, rotations=work["cells_evaluated"], arc_segments=None,
        method="certified3d", inaccessibility_bracket=(I_lo, I_hi), seconds=time.perf_counter() - t0,
        voxel_size=h, accessible=tree.L.reshape(shape), inaccessible=((free_w > 0).ravel() & ~tree.L & ~und).reshape(shape),
        extra=extra)
