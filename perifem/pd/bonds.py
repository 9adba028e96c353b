"""Peridynamic bonds: node pairs within the horizon in the reference configuration.

Bonds are unordered pairs (i, j), i < j in the global node numbering, of nodes of the *same
grain* within the horizon delta. Each rank owns the bonds whose first node ``i`` it owns; the
partners ``j`` may live on other ranks: their coordinates come from a one-off exchange of the
nodes inside each rank's bounding box enlarged by the search radius (set-up only).

An optional segment filter drops bonds whose segment leaves the grain (a bond across a pacman
mouth would glue its lips together): :func:`polygon_segment_filter` builds one from 2D shapely
polygons. An optional partial-volume correction weights bonds near the horizon edge by the
fraction of the partner's cell inside the horizon.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import shapely
from mpi4py import MPI
from scipy.spatial import cKDTree

from perifem.mesh.nodes import NodeCloud

SegmentFilter = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``keep = f(xi, xj, grain)``: reference end points (nb, dim) and grain ids (nb,) -> bool (nb,)."""


@dataclass
class Bonds:
    """The bonds owned by one rank (those whose first node it owns).

    Attributes
    ----------
    i, j : ndarray of int64, shape (nb,)
        Global node indices, ``i < j``; ``i`` is owned by this rank. Sorted by (i, j).
    xi : ndarray, shape (nb, dim)
        Reference bond vectors X_j - X_i (m).
    vol_i, vol_j : ndarray, shape (nb,)
        Nodal volumes of both ends (m^dim).
    beta : ndarray, shape (nb,)
        Partial-volume fraction in (0, 1] (all ones without the correction).
    delta : float
        Horizon (m).
    n_global : int
        Number of bonds over all ranks.
    """

    i: np.ndarray
    j: np.ndarray
    xi: np.ndarray
    vol_i: np.ndarray
    vol_j: np.ndarray
    beta: np.ndarray
    delta: float
    n_global: int

    @property
    def n(self) -> int:
        """Number of bonds owned by this rank."""
        return len(self.i)

    @property
    def length(self) -> np.ndarray:
        """Reference bond lengths |X_j - X_i| (m)."""
        return np.sqrt(np.einsum("ij,ij->i", self.xi, self.xi))


def _halo(cloud: NodeCloud, radius: float) -> tuple[np.ndarray, ...]:
    """Owned nodes plus the nodes of other ranks within this rank's bounding box + ``radius``.

    Returns positions, volumes, grains and global indices of the union (owned nodes first).
    """
    comm = cloud.comm
    dim = cloud.dim
    if cloud.n:
        box = np.concatenate([cloud.x.min(axis=0) - radius, cloud.x.max(axis=0) + radius])
    else:
        box = np.concatenate([np.full(dim, np.inf), np.full(dim, -np.inf)])
    boxes = comm.allgather(box)
    gid = cloud.global_index
    sends = []
    for q, b in enumerate(boxes):
        if q == comm.rank:
            sends.append(None)
            continue
        inside = np.all((cloud.x >= b[:dim]) & (cloud.x <= b[dim:]), axis=1)
        sends.append((cloud.x[inside], cloud.volume[inside], cloud.grain[inside], gid[inside]))
    received = [r for r in comm.alltoall(sends) if r is not None]
    parts = [(cloud.x, cloud.volume, cloud.grain, gid)] + received
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(4))


def find_bonds(cloud: NodeCloud, delta: float, segment_filter: SegmentFilter | None = None,
               partial_volume: bool = True, peridem_h: np.ndarray | None = None) -> Bonds:
    """Bonds of the owned nodes of ``cloud`` (collective).

    Parameters
    ----------
    cloud : NodeCloud
        Owned nodes of this rank.
    delta : float
        Horizon (m), > 0.
    segment_filter : callable, optional
        ``keep = segment_filter(xi, xj, grain)`` (vectorized; reference positions of both ends and
        the grain id), True where the bond segment stays inside its grain.
    partial_volume : bool
        Weight each bond by the fraction of the partner cell (side ``h = (V_i^(1/dim) +
        V_j^(1/dim))/2``) inside the horizon, ``clip((delta + h/2 - r)/h, 0, 1)``; bonds up to
        ``delta + h/2`` are then kept. Without it, bonds with ``r <= delta`` have weight 1.
    peridem_h : ndarray (n,), optional
        PeriDEM's bond family instead (``DEMModel::computePeridynamicForces``): bonds with
        ``r < delta`` only, weighted ``min(1, (delta + h/2 - r)/h)`` with ``h`` the mesh size of
        the bond's particle (per owned node, m); ``partial_volume`` is then not used.

    Returns
    -------
    Bonds
    """
    if not delta > 0:
        raise ValueError(f"find_bonds: delta = {delta} must be > 0")
    comm, dim = cloud.comm, cloud.dim
    cell = cloud.volume ** (1.0 / dim)
    h_max = comm.allreduce(float(cell.max()) if cloud.n else 0.0, op=MPI.MAX)
    radius = delta + 0.5 * h_max if partial_volume and peridem_h is None else delta
    x_all, vol_all, grain_all, gid_all = _halo(cloud, radius)

    pairs = cKDTree(cloud.x).sparse_distance_matrix(cKDTree(x_all), radius, output_type="ndarray")
    a, b = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    keep = (cloud.global_index[a] < gid_all[b]) & (cloud.grain[a] == grain_all[b])
    a, b = a[keep], b[keep]
    xi = x_all[b] - cloud.x[a]
    r = np.sqrt(np.einsum("ij,ij->i", xi, xi))
    if peridem_h is not None:
        h = np.asarray(peridem_h, float)[a]
        beta = np.where(r < delta, np.minimum(1.0, (delta + 0.5 * h - r) / h), 0.0)
    elif partial_volume:
        h = 0.5 * (cell[a] + vol_all[b] ** (1.0 / dim))
        beta = np.clip((delta + 0.5 * h - r) / h, 0.0, 1.0)
    else:
        beta = (r <= delta).astype(float)
    keep = beta > 0
    if segment_filter is not None:
        keep[keep] = np.asarray(segment_filter(cloud.x[a[keep]], x_all[b[keep]], cloud.grain[a[keep]]),
                                dtype=bool)
    a, b, xi, beta = a[keep], b[keep], xi[keep], beta[keep]
    gi, gj = cloud.global_index[a], gid_all[b]
    order = np.lexsort((gj, gi))
    return Bonds(i=gi[order], j=gj[order], xi=np.ascontiguousarray(xi[order]),
                 vol_i=cloud.volume[a][order], vol_j=vol_all[b][order], beta=beta[order],
                 delta=float(delta), n_global=comm.allreduce(len(gi), op=MPI.SUM))


def polygon_segment_filter(polygons: Mapping[int, shapely.Geometry] | Sequence[shapely.Geometry],
                           tolerance: float = 0.0) -> SegmentFilter:
    """A 2D segment filter: keep a bond when its grain's polygon covers the bond segment.

    Parameters
    ----------
    polygons : mapping grain id -> Polygon, or sequence indexed by grain id
        Grain outlines in world (reference) coordinates (m).
    tolerance : float
        Each polygon is grown by this distance (m) before the test, so that nodes lying on a
        curved boundary slightly outside its polygonal approximation keep their bonds; use
        about the chordal error of the outline (e.g. ``h / 10``).

    Returns
    -------
    callable
        ``keep = f(xi, xj, grain)``, vectorized over bonds (``shapely.covers`` on prepared
        polygons); raises ``ValueError`` for a grain without a polygon.
    """
    items = polygons.items() if isinstance(polygons, Mapping) else enumerate(polygons)
    pairs = sorted((int(k), p) for k, p in items)
    keys = np.array([k for k, _ in pairs], dtype=np.int64)
    polys = np.empty(len(pairs), dtype=object)
    polys[:] = [p.buffer(tolerance) if tolerance > 0 else p for _, p in pairs]
    shapely.prepare(polys)

    def keep(xi: np.ndarray, xj: np.ndarray, grain: np.ndarray) -> np.ndarray:
        if xi.shape[1] != 2:
            raise ValueError("polygon_segment_filter: only 2D bonds")
        idx = np.clip(np.searchsorted(keys, grain), 0, max(len(keys) - 1, 0))
        if len(grain) and (len(keys) == 0 or np.any(keys[idx] != grain)):
            missing = sorted(set(np.asarray(grain).tolist()) - set(keys.tolist()))
            raise ValueError(f"polygon_segment_filter: no polygon for grain(s) {missing[:5]}")
        lines = shapely.linestrings(np.stack([xi, xj], axis=1))
        return shapely.covers(polys[idx], lines)

    return keep
