"""MPI halo of contact nodes: boundary nodes of other ranks' grains that may touch this rank's.

Grains (with all their nodes) live on one rank. At every Verlet rebuild the ranks lay one grid of
cells twice the search radius wide over all contact nodes and gather the cells each rank's
nodes occupy; each rank sends to rank *q* its contact nodes in a cell that *q* occupies or
neighbours (a node pair closer than the search radius lies in one cell or two neighbouring
ones), with their static data (global id, grain, type, volume, mass) and positions and
velocities. Box tests per grain would send every node to the rank of a wall body or container
that encloses the others; the cells follow the nodes themselves. Between rebuilds only positions
and velocities of the same nodes travel (:meth:`Halo.update`). All calls are collective.

A pair with one halo node is evaluated on both ranks with the same canonical formula (first
node = smaller global id), each rank keeping the force on its own node, so no forces travel back
and the result does not depend on the rank count (up to summation order).
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI

from perifem.contact.cells import CellGrid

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
        self._layout: dict[int, tuple] = {}  # width -> counts and displacements of an exchange

    @property
    def n_halo(self) -> int:
        """Number of halo nodes received."""
        return int(self.counts_recv.sum())

    def _exchange(self, rows: np.ndarray, width: int, dtype: np.dtype) -> np.ndarray:
        """Alltoallv of ``rows`` (already ordered by destination) with ``width`` columns."""
        send = np.ascontiguousarray(rows, dtype=dtype).reshape(-1)
        recv = np.empty(self.n_halo * width, dtype=dtype)
        mpi_type = MPI.DOUBLE if dtype == np.float64 else MPI.INT64_T
        if width not in self._layout:
            sc, rc = self.counts_send * width, self.counts_recv * width
            self._layout[width] = (sc, np.concatenate([[0], np.cumsum(sc)[:-1]]),
                                   rc, np.concatenate([[0], np.cumsum(rc)[:-1]]))
        sc, sd, rc, rd = self._layout[width]
        self.comm.Alltoallv([send, (sc, sd), mpi_type], [recv, (rc, rd), mpi_type])
        return recv.reshape(-1, width)

    def build(self, x: np.ndarray, ints: np.ndarray, floats: np.ndarray,
              radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Choose the nodes to send and exchange their data.

        Parameters
        ----------
        x : ndarray (n, dim)
            Positions of the local contact nodes (m).
        ints, floats : ndarray (n, p), (n, q)
            Per-node data sent along (int64 and float64 columns; positions and velocities go
            in ``floats`` for the first exchange).
        radius : float
            Search radius (m): a node goes to every rank with a node in its cell or a neighbouring
            one, the cells of a grid of side ``2 radius``.

        Returns
        -------
        ints, floats : ndarray
            The received rows, in rank order.
        """
        comm = self.comm
        if comm.size == 1:
            return ints[:0], floats[:0]
        grid = CellGrid.over(x, 2.0 * radius, comm, coarsen=True)
        key = grid.keys(x)
        occupied = comm.allgather(np.unique(key))
        offsets = grid.offsets()
        send, counts = [], np.zeros(comm.size, dtype=np.int64)
        for q, cells in enumerate(occupied):  # loop over ranks, not nodes
            if q == comm.rank:
                continue
            near = np.unique((cells[:, None] + offsets[None, :]).ravel())  # q's cells and their neighbours
            idx = np.flatnonzero(near[np.minimum(np.searchsorted(near, key), len(near) - 1)] == key) \
                if len(near) else np.zeros(0, dtype=np.int64)
            send.append(idx)
            counts[q] = len(idx)
        self.send_index = np.concatenate(send) if send else np.zeros(0, dtype=np.int64)
        self.counts_send = counts
        self.counts_recv = np.asarray(comm.alltoall(counts.tolist()), dtype=np.int64)
        self._layout = {}
        return (self._exchange(ints[self.send_index], ints.shape[1], np.int64),
                self._exchange(floats[self.send_index], floats.shape[1], np.float64))

    def update(self, *arrays: np.ndarray) -> list[np.ndarray]:
        """Current rows of the halo nodes for each (n, k) float array (e.g. positions, velocities)."""
        if self.comm.size == 1:
            return [a[:0] for a in arrays]
        widths = [a.shape[1] for a in arrays]
        packed = np.empty((len(self.send_index), sum(widths)))
        start = 0
        for a, w in zip(arrays, widths):  # gathered straight into the send rows
            packed[:, start:start + w] = a[self.send_index]
            start += w
        got = self._exchange(packed, start, np.float64)
        out, start = [], 0
        for w in widths:
            out.append(got[:, start:start + w])
            start += w
        return out

