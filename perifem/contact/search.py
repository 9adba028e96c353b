"""Contact search: grain bounding-box broad phase, k-d tree narrow phase, Verlet skin.

Only boundary nodes take part (interior nodes never touch). A candidate list holds every pair of
nodes of different grains closer than ``cutoff + skin``; it stays valid while no node has moved
more than ``skin / 2`` since it was built (two nodes then approach by at most ``skin``), so the
rebuild is triggered by the largest displacement, never by a fixed interval.

With the compiled kernels (numba), one cell list does it: the nodes sorted into cells of side
the search radius, each node tested against its own cell and half of the neighbouring ones,
pairs of one grain skipped inside the loop. Without them (or ``PERIFEM_CONTACT_KERNEL=numpy``) a
broad phase keeps only nodes of grains whose boxes, enlarged by half the search radius on each
side, overlap another grain's, and :meth:`scipy.spatial.cKDTree.query_pairs` on those nodes is the
narrow phase. Both give the same pairs, in the same canonical order. :func:`brute_force_pairs`
(all pairs, chunked) is the reference and the benchmark baseline.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from perifem.contact.cells import CellGrid
from perifem.contact.kernels import max_distance, search_kernel

__all__ = ["grain_boxes", "overlapping_grains", "candidate_pairs", "brute_force_pairs", "VerletList"]


def grain_boxes(x: np.ndarray, grain: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axis-aligned bounding boxes of the nodes of each grain.

    Returns
    -------
    ids : ndarray (G,)
        Grain ids present, sorted.
    lower, upper : ndarray (G, dim)
        Box corners (m).
    """
    order = np.argsort(grain, kind="stable")
    g = grain[order]
    ids, start = np.unique(g, return_index=True)
    xs = x[order]
    if len(ids) == 0:
        return ids, np.zeros((0, x.shape[1])), np.zeros((0, x.shape[1]))
    return ids, np.minimum.reduceat(xs, start, axis=0), np.maximum.reduceat(xs, start, axis=0)


def overlapping_grains(lower: np.ndarray, upper: np.ndarray, pad: float) -> np.ndarray:
    """Pairs (p, q), p < q, of boxes that overlap after padding each side by ``pad``.

    A k-d tree over box centres with the largest half-diagonal finds candidates; the exact
    axis-aligned test filters them.
    """
    if len(lower) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    lo, hi = lower - pad, upper + pad
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    reach = 2.0 * float(np.linalg.norm(half, axis=1).max())
    pairs = cKDTree(centre).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return pairs.astype(np.int64)
    p, q = pairs[:, 0], pairs[:, 1]
    ok = np.all((lo[p] <= hi[q]) & (lo[q] <= hi[p]), axis=1)
    return pairs[ok].astype(np.int64)


def _canonical(pairs: np.ndarray, gid: np.ndarray) -> np.ndarray:
    """Orient pairs so that the first node has the smaller global id; sort by (gid_a, gid_b)."""
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    ga, gb = gid[pairs[:, 0]], gid[pairs[:, 1]]
    swap = ga > gb
    pairs = np.where(swap[:, None], pairs[:, ::-1], pairs)
    first, second = np.minimum(ga, gb).astype(np.int64), np.maximum(ga, gb).astype(np.int64)
    span = int(second.max()) + 1
    if span < 2**31:  # one int64 key sorts as (first, second)
        order = np.argsort(first * span + second, kind="stable")
    else:
        order = np.lexsort((second, first))
    return np.ascontiguousarray(pairs[order], dtype=np.int64)


def candidate_pairs(x: np.ndarray, grain: np.ndarray, gid: np.ndarray, radius: float,
                    need: np.ndarray | None = None, expected: int = 0) -> np.ndarray:
    """Node pairs of different grains closer than ``radius`` (broad + narrow phase).

    Parameters
    ----------
    x : ndarray (n, dim)
        Node positions (m).
    grain : ndarray (n,)
        Grain id of each node.
    gid : ndarray (n,)
        Global node ids (for the canonical orientation and order).
    radius : float
        Search radius (m).
    need : ndarray (n,), bool, optional
        Keep only pairs with at least one such node (the owned nodes of a rank).
    expected : int
        About how many pairs there are (the last search's count): the compiled cell list then
        sweeps once when they fit, twice otherwise. Only the cost depends on it.

    Returns
    -------
    ndarray (m, 2), int64
        Indices into ``x``, first node of smaller global id, sorted by (gid_a, gid_b).
    """
    pairs = _cell_list_pairs(x, grain, radius, expected)
    if pairs is None:
        ids, lower, upper = grain_boxes(x, grain)
        gpairs = overlapping_grains(lower, upper, 0.5 * radius)
        if len(gpairs) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        active_grain = np.zeros(len(ids), dtype=bool)
        active_grain[gpairs.ravel()] = True
        slot = np.searchsorted(ids, grain)
        sel = np.flatnonzero(active_grain[slot])
        pairs = cKDTree(x[sel]).query_pairs(radius, output_type="ndarray")
        pairs = sel[pairs] if len(pairs) else np.zeros((0, 2), dtype=np.int64)
    keep = grain[pairs[:, 0]] != grain[pairs[:, 1]]
    if need is not None:
        keep &= need[pairs[:, 0]] | need[pairs[:, 1]]
    return _canonical(pairs[keep], gid)


def _cell_list_pairs(x: np.ndarray, grain: np.ndarray, radius: float, expected: int = 0) -> np.ndarray | None:
    """Node pairs of different grains at most ``radius`` apart by the compiled cell list (cells of
    side ``radius``: a pair lies in one cell or two neighbouring ones; room for ``expected`` pairs
    and a quarter more in the first sweep), or None where the compiled kernels are off or the grid
    would overflow its int64 keys (then the k-d tree path runs)."""
    kernels = search_kernel()
    if kernels is None or len(x) == 0 or not radius > 0:
        return None
    sweep, dense_cells = kernels
    grid = CellGrid.over(x, radius)
    if not grid.fits:
        return None
    offsets = grid.offsets(half=True)  # each neighbouring cell pair once (0: the cell itself)
    cells = int(np.prod(grid.shape))
    if cells <= 8 * len(x) + 100_000:  # a dense grid: a counting sort into its cells
        order, xs, gs, ustart, neighbour = dense_cells(np.ascontiguousarray(x, dtype=np.float64),
                                                       np.ascontiguousarray(grain, dtype=np.int64), grid.lo,
                                                       grid.side, grid.stride, cells, offsets)
    else:  # the occupied cells' keys, sorted
        key = grid.keys(x)
        order = np.argsort(key, kind="stable")
        ukeys, ustart = np.unique(key[order], return_index=True)
        want = ukeys[:, None] + offsets[None, :]
        found = np.minimum(np.searchsorted(ukeys, want), len(ukeys) - 1)
        neighbour = np.where(ukeys[found] == want, found, -1).astype(np.int64)
        xs, gs = np.ascontiguousarray(x[order], dtype=np.float64), np.ascontiguousarray(grain[order], dtype=np.int64)
        ustart = np.append(ustart, len(x)).astype(np.int64)
    a, b = sweep(xs, gs, ustart, neighbour, float(radius) ** 2, max(int(1.25 * expected), 0) + 64)
    return np.column_stack([order[a], order[b]])


def brute_force_pairs(x: np.ndarray, grain: np.ndarray, gid: np.ndarray, radius: float,
                      chunk: int = 2048) -> np.ndarray:
    """Same result as :func:`candidate_pairs` by testing all node pairs (chunked; the baseline)."""
    out = []
    r2 = radius * radius
    for s in range(0, len(x), chunk):
        xa = x[s:s + chunk]
        d2 = ((xa[:, None, :] - x[None, :, :]) ** 2).sum(axis=2)
        ia, ib = np.nonzero(d2 < r2)
        ia += s
        keep = (ia < ib) & (grain[ia] != grain[ib])
        out.append(np.column_stack([ia[keep], ib[keep]]))
    pairs = np.vstack(out) if out else np.zeros((0, 2), dtype=np.int64)
    return _canonical(pairs, gid)


class VerletList:
    """Candidate pairs within ``cutoff + skin``, rebuilt when a node has moved more than ``skin/2``.

    Parameters
    ----------
    cutoff : float
        Largest contact radius (m).
    skin : float
        Verlet skin (m), > 0.
    """

    def __init__(self, cutoff: float, skin: float) -> None:
        if not (cutoff > 0 and skin > 0):
            raise ValueError("VerletList: cutoff and skin must be > 0")
        self.cutoff, self.skin = float(cutoff), float(skin)
        self.pairs = np.zeros((0, 2), dtype=np.int64)
        self.x_built: np.ndarray | None = None
        self.builds, self.stale = 0, False

    @property
    def radius(self) -> float:
        """Search radius cutoff + skin (m)."""
        return self.cutoff + self.skin

    def max_displacement(self, x: np.ndarray) -> float:
        """Largest displacement of a node since the last build (inf before the first)."""
        if self.x_built is None or self.x_built.shape != x.shape:
            return np.inf
        return max_distance(x, self.x_built)

    def restore(self, x_built: np.ndarray, builds: int) -> None:
        """Take the build positions (m) of the watched nodes and the build count of a saved list
        (a checkpoint): :attr:`stale` until the owner rebuilds the pairs from ``x_built``
        (:meth:`build` with ``replay=True``), which gives the saved list itself, so that the later
        rebuilds happen at the same steps as in the run that saved it."""
        self.x_built, self.builds, self.stale = np.array(x_built, float), int(builds), True

    def build(self, x: np.ndarray, grain: np.ndarray, gid: np.ndarray, need: np.ndarray | None = None,
              x_ref: np.ndarray | None = None, replay: bool = False) -> np.ndarray:
        """Rebuild from positions ``x``; ``x_ref`` (default ``x``) are the positions whose
        displacement is watched later (the owned nodes). ``replay``: rebuild a restored list
        from its build positions, without counting a build."""
        self.pairs = candidate_pairs(x, grain, gid, self.radius, need, expected=len(self.pairs))
        self.stale = False
        if not replay:
            self.x_built = (x if x_ref is None else x_ref).copy()
            self.builds += 1
        return self.pairs
