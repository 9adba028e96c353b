"""The contact halo sends exactly the nodes near another rank's nodes (2 ranks)."""
import numpy as np
import pytest
from mpi4py import MPI
from scipy.spatial import cKDTree

from perifem.contact.halo import Halo


def ring_and_cluster(rank: int) -> np.ndarray:
    """Rank 0: a ring of radius 10 mm enclosing everything (a container's wall body);
    rank 1: a disk of nodes of radius 3 mm at its centre and one node 0.2 mm inside the ring."""
    if rank == 0:
        t = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
        return 1e-2 * np.column_stack([np.cos(t), np.sin(t)])
    g = np.mgrid[-3e-3:3e-3:31j, -3e-3:3e-3:31j].reshape(2, -1).T
    return np.vstack([g[np.linalg.norm(g, axis=1) <= 3e-3], [[9.8e-3, 0.0]]])


@pytest.mark.mpi(min_size=2)
def test_halo_sends_the_nodes_near_the_other_rank_and_not_an_enclosed_cluster():
    comm = MPI.COMM_WORLD
    if comm.size != 2:
        pytest.skip("two ranks")
    radius = 5e-4
    x = ring_and_cluster(comm.rank)
    ids = np.column_stack([np.arange(len(x)) + 10_000 * comm.rank, np.full(len(x), comm.rank)]).astype(np.int64)
    halo = Halo(comm)
    ints, floats = halo.build(x, ids, x.copy(), radius)
    other = ring_and_cluster(1 - comm.rank)
    sent = x[halo.send_index]
    # complete: every node within the search radius of a node of the other rank is sent ...
    near = cKDTree(other).query(x, distance_upper_bound=radius)[0] < radius
    assert np.all(np.isin(np.flatnonzero(near), halo.send_index))
    # ... and only nodes within two cells (side 2 radius) of one
    assert np.all(cKDTree(other).query(sent)[0] <= 2 * 2 * radius * np.sqrt(2))
    # the enclosed cluster stays home: rank 1 sends its one node by the ring
    if comm.rank == 1:
        np.testing.assert_array_equal(sent, [[9.8e-3, 0.0]])
    # the received rows are the other rank's sent nodes, and update() moves them
    assert len(floats) == comm.sendrecv(len(sent), dest=1 - comm.rank, source=1 - comm.rank)
    assert np.all(np.isin(ints[:, 0] // 10_000, [1 - comm.rank]))
    (moved,) = halo.update(x + 1.0)
    np.testing.assert_array_equal(moved, floats + 1.0)
