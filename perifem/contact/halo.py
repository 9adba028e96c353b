"""MPI halo of contact nodes: boundary nodes of other ranks' grains that may touch this rank's.

Grains (with all their nodes) live on one rank. At every Verlet rebuild each rank gathers the
bounding boxes of every rank's grains, enlarged by half the search radius on each side, and sends
the boundary nodes of each of its grains whose box overlaps a box of rank *q* to *q* (static data:
global id, grain, type, volume, mass; and positions, velocities). Between rebuilds only positions
and velocities of the same nodes travel (:meth:`Halo.update`). All calls are collective.

A pair with one halo node is evaluated on both ranks with the same canonical formula (first
node = smaller global id), each rank keeping the force on its own node, so no forces travel back
and the result does not depend on the rank count (up to summation order).
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from perifem.contact.search import grain_boxes

__all__ = ["Halo"]


class Halo:
    """Halo exchange of contact nodes over ``comm``.

    After :meth:`build`, ``send_index`` holds the local node indices sent (grouped by destination
    rank), ``counts_send``/``counts_recv`` the node counts per rank.
    """

    def __init__(self, comm: MPI.Comm) -> None:
        self.comm = comm
        self.send_index = np.zeros(0, dtype=np.int64)
        self.counts_send = np.zeros(comm.size, dtype=np.int64)
        self.counts_recv = np.zeros(comm.size, dtype=np.int64)

    @property
    def n_halo(self) -> int:
        """Number of halo nodes received."""
        return int(self.counts_recv.sum())

    def _exchange(self, rows: np.ndarray, width: int, dtype: np.dtype) -> np.ndarray:
        """Alltoallv of ``rows`` (already ordered by destination) with ``width`` columns."""
        send = np.ascontiguousarray(rows, dtype=dtype).reshape(-1)
        recv = np.empty(self.n_halo * width, dtype=dtype)
        mpi_type = MPI.DOUBLE if dtype == np.float64 else MPI.INT64_T
        sc, rc = self.counts_send * width, self.counts_recv * width
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        self.comm.Alltoallv([send, (sc, sd), mpi_type], [recv, (rc, rd), mpi_type])
        return recv.reshape(-1, width)

    def build(self, x: np.ndarray, grain: np.ndarray, ints: np.ndarray, floats: np.ndarray,
              radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Choose the nodes to send and exchange their data.

        Parameters
        ----------
        x : ndarray (n, dim)
            Positions of the local contact nodes (m).
        grain : ndarray (n,)
            Their grain ids.
        ints, floats : ndarray (n, p), (n, q)
            Per-node data sent along (int64 and float64 columns; positions and velocities go
            in ``floats`` for the first exchange).
        radius : float
            Search radius (m): boxes are padded by ``radius / 2`` on each side.

        Returns
        -------
        ints, floats : ndarray
            The received rows, in rank order.
        """
        comm = self.comm
        if comm.size == 1:
            return ints[:0], floats[:0]
        ids, lower, upper = grain_boxes(x, grain)
        pad = 0.5 * radius
        boxes = comm.allgather(np.hstack([lower - pad, upper + pad]))
        dim = x.shape[1]
        slot = np.searchsorted(ids, grain) if len(ids) else np.zeros(len(grain), dtype=np.int64)
        send, counts = [], np.zeros(comm.size, dtype=np.int64)
        mine = np.hstack([lower - pad, upper + pad])
        for q, other in enumerate(boxes):  # loop over ranks, not nodes
            if q == comm.rank or len(other) == 0 or len(mine) == 0:
                continue
            hit = np.all((mine[:, None, :dim] <= other[None, :, dim:]) &
                         (other[None, :, :dim] <= mine[:, None, dim:]), axis=2).any(axis=1)
            idx = np.flatnonzero(hit[slot])
            send.append(idx)
            counts[q] = len(idx)
        self.send_index = np.concatenate(send) if send else np.zeros(0, dtype=np.int64)
        self.counts_send = counts
        self.counts_recv = np.asarray(comm.alltoall(counts.tolist()), dtype=np.int64)
        return (self._exchange(ints[self.send_index], ints.shape[1], np.int64),
                self._exchange(floats[self.send_index], floats.shape[1], np.float64))

    def update(self, *arrays: np.ndarray) -> list[np.ndarray]:
        """Current rows of the halo nodes for each (n, k) float array (e.g. positions, velocities)."""
        if self.comm.size == 1:
            return [a[:0] for a in arrays]
        widths = [a.shape[1] for a in arrays]
        packed = np.hstack([a[self.send_index] for a in arrays])
        got = self._exchange(packed, sum(widths), np.float64)
        return np.split(got, np.cumsum(widths)[:-1], axis=1)
