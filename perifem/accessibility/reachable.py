r"""Reachable accessibility: free placements connected to infinity in configuration space.

The paper's Definition 5 counts every non-overlapping placement of the
copy, including pockets of free configuration space that no continuous motion from far away can
enter. Here the configuration space is ``(theta, z)`` with ``theta`` periodic over
``2 pi / s`` (``s`` = cyclic symmetry order) and only the component(s) of the free set connected
to infinity count: ``A_reach = |Acc_reach ∩ H| / |H| <= A``.

Cells and certified bounds
--------------------------
A cell is ``C(z0, j) = B(z0, h/2) x [t_j, t_{j+1}]``: the closed translation box about a lattice
point times a closed rotation slab, with the slab rasters of :mod:`.fft` (displacement bound
``e = 2 rho sin(dt/4)``):

* **certainly free**: ``(z0 + K_out^+) ∩ D_out = ∅`` with ``K_out^+`` the pixels whose box of
  half-side ``h`` meets ``R_m D ⊕ disk(e)``. Every placement of the closed cell lies inside
  ``z0 + K_out^+`` and so misses ``D``: the whole cell is free.
* **possibly free**: the upper-bound test of :mod:`.fft` (``D_c ⋆ K_pt < 0.5``); a cell failing
  it has no free placement at all.

Two cells that touch (share a face, an edge or a corner, also across the periodic seam in
``theta``) are neighbours: 26-connectivity on the ``(slab, y, x)`` stack, labelled with
``scipy.ndimage.label``; the seam is closed by a union-find over the label pairs that touch
across it. The outer layer of the translation array lies beyond the reach of the copy, so it
is free in every slab and stands for infinity.

* Lower bound: the certainly-free cells connected to the outer layer are reachable (the union of
  touching closed free cells is path-connected and free), and each covers at least
  ``z0 + K_in`` at its slab midpoint: ``L_reach ⊆ Acc_reach``.
* Upper bound: any free path from infinity is a connected set covered by finitely many closed
  possibly-free cells, so its cells form a connected chain of 26-neighbours reaching the outer
  layer; the reachable possibly-free cells, each covering ``z0 + K_out^+``, give
  ``Acc_reach ⊆ U_reach``.

The paper's A is bracketed from the same slabs (lower: lattice placements at the slab midpoints,
outer/outer test; upper: every possibly-free cell). Pixels in ``L`` (certainly accessible) but
not in ``U_reach`` (certainly not reachable-accessible) certify ``A_reach < A``; they are returned
as :attr:`ReachableResult.unreachable`.

Memory: two boolean stacks and one int32 label stack of ``S x (2n - 1)^2`` cells, about
``7 S (2n)^2`` bytes (``S`` slabs, ``n = 2 rho / h + 5``): 0.4 GB at ``h = 0.01``, S = 315.
``max_cells`` refuses larger runs (a streaming slab-by-slab union-find would remove the stack).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry import Polygon

from perifem.accessibility.fft import prepare_slabs
from perifem.accessibility.raster import PixelGrid


@dataclass
class ReachableResult:
    """Reachable accessibility beside the paper's A, both as certified brackets (fractions of |H|).

    Attributes
    ----------
    reachable_bracket, accessibility_bracket : tuple of float
        ``[lower, upper]`` of ``A_reach`` and of the paper's ``A`` (here without critical angles,
        so its lower end can sit below :func:`.fft.accessibility_fft`'s).
    reachable_inaccessibility_bracket : tuple of float
        ``|H \\ (D ∪ Acc_reach)| / |H|``, from the regions.
    certified_difference : float
        ``|L \\ U_reach| / |H|``: area certainly accessible yet certainly unreachable (> 0 proves
        ``A_reach < A``).
    reachable_lower, reachable_upper, accessible_lower, accessible_upper, unreachable : ndarray
        Pixel masks ``(n, n)`` on :attr:`grid` (rows = y).
    """

    reachable_bracket: tuple[float, float]
    accessibility_bracket: tuple[float, float]
    reachable_inaccessibility_bracket: tuple[float, float]
    certified_difference: float
    pixel: float
    slabs: int
    slab_slack: float
    seconds: float
    grid: PixelGrid = field(repr=False)
    reachable_lower: np.ndarray = field(repr=False)
    reachable_upper: np.ndarray = field(repr=False)
    accessible_lower: np.ndarray = field(repr=False)
    accessible_upper: np.ndarray = field(repr=False)
    unreachable: np.ndarray = field(repr=False)


def connected_to_boundary(free: np.ndarray) -> np.ndarray:
    """Cells of a ``(slab, y, x)`` stack 26-connected to the outer ``y``/``x`` faces, ``theta`` periodic.

    Parameters
    ----------
    free : ndarray of bool, shape (S, m, m)

    Returns
    -------
    ndarray of bool, same shape

    Notes
    -----
    One ``ndimage.label`` pass (int32 labels, the only large temporary); the seam between the
    last and the first slab adds the label pairs of its 9 neighbour offsets to a union-find
    (``connected_components`` on the label graph).
    """
    S, m, _ = free.shape
    lab, nlab = ndimage.label(free, structure=np.ones((3, 3, 3), dtype=bool))
    a_parts, b_parts = [np.zeros(0, dtype=lab.dtype)], [np.zeros(0, dtype=lab.dtype)]
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            a = lab[-1, max(0, -dy): m - max(0, dy), max(0, -dx): m - max(0, dx)]
            b = lab[0, max(0, dy): m - max(0, -dy), max(0, dx): m - max(0, -dx)]
            both = (a > 0) & (b > 0)
            a_parts.append(a[both])
            b_parts.append(b[both])
    a, b = np.concatenate(a_parts), np.concatenate(b_parts)
    graph = coo_matrix((np.ones(a.size), (a, b)), shape=(nlab + 1, nlab + 1))
    _, root = connected_components(graph, directed=False)
    faces = np.concatenate([lab[:, 0, :].ravel(), lab[:, -1, :].ravel(),
                            lab[:, :, 0].ravel(), lab[:, :, -1].ravel()])
    outside = np.zeros(root.max() + 1, dtype=bool)
    outside[root[faces[faces > 0]]] = True
    reach_label = outside[root]
    reach_label[0] = False
    out = np.empty_like(free)
    for j in range(S):
        out[j] = reach_label[lab[j]]
    return out


def reachable_accessibility(polygon: Polygon, pixel: float = 0.02, slabs: int | None = None,
                            symmetry: int = 1, max_cells: int = 60_000_000,
                            workers: int | None = None) -> ReachableResult:
    """Certified brackets of the reachable accessibility and of the paper's A on one slab grid.

    Parameters
    ----------
    polygon : shapely.Polygon
        Grain (rotations about the origin).
    pixel : float
        Pixel side ``h``.
    slabs : int, optional
        Rotation slabs over ``[0, 2 pi / symmetry)``; default as in :func:`.fft.default_slabs`.
    symmetry : int
        Cyclic symmetry order of the grain.
    max_cells : int
        Largest configuration stack (slabs x translations) accepted.
    workers : int, optional
        ``scipy.fft`` threads.

    Returns
    -------
    ReachableResult
    """
    t0 = time.perf_counter()
    st = prepare_slabs(polygon, pixel, slabs, symmetry, workers)
    n, S, corr = st.grid.n, st.slabs, st.corr
    m = 2 * n - 1
    if S * m * m > max_cells:
        raise ValueError(f"configuration stack of {S} x {m}^2 cells exceeds max_cells = {max_cells:g}; "
                         "use a coarser pixel or fewer slabs")
    certain = np.zeros((S, m, m), dtype=bool)
    possible = np.zeros((S, m, m), dtype=bool)
    k_in = np.zeros((S, n, n), dtype=bool)
    k_out_plus = np.zeros((S, n, n), dtype=bool)
    acc_lo = np.zeros((n, n), dtype=bool)
    acc_up = np.zeros((n, n), dtype=bool)
    for j, theta in enumerate(st.mids):
        k = st.copies(theta)
        k_pt, k_out_plus[j] = st.slab_copies(theta)
        k_in[j] = k["in"]
        acc_lo |= corr.cover(corr.free("out", k["out"]), k["in"])
        certain[j] = corr.free("out", k_out_plus[j])
        possible[j] = corr.free("c", k_pt)
        acc_up |= corr.cover(possible[j], k_out_plus[j])
    reach_lo_cells = connected_to_boundary(certain)
    del certain
    reach_up_cells = connected_to_boundary(possible)
    del possible
    reach_lo = np.zeros((n, n), dtype=bool)
    reach_up = np.zeros((n, n), dtype=bool)
    for j in range(S):
        if reach_lo_cells[j].any():
            reach_lo |= corr.cover(reach_lo_cells[j], k_in[j])
        if reach_up_cells[j].any():
            reach_up |= corr.cover(reach_up_cells[j], k_out_plus[j])
    H = st.hull.area
    unreachable = acc_lo & ~reach_up
    return ReachableResult(
        reachable_bracket=(st.free_area(reach_lo) / H, st.free_area(reach_up) / H),
        accessibility_bracket=(st.free_area(acc_lo) / H, st.free_area(acc_up) / H),
        reachable_inaccessibility_bracket=(st.free_area(~reach_up) / H, st.free_area(~reach_lo) / H),
        certified_difference=st.free_area(unreachable) / H,
        pixel=float(pixel), slabs=S, slab_slack=st.slack, seconds=time.perf_counter() - t0, grid=st.grid,
        reachable_lower=reach_lo, reachable_upper=reach_up, accessible_lower=acc_lo, accessible_upper=acc_up,
        unreachable=unreachable,
    )
