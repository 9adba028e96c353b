"""PeriDEM's bond family (``find_bonds(peridem_h=...)``, used for ``convention = "peridem"``)."""
import numpy as np
from mpi4py import MPI

from perifem.mesh.nodes import NodeCloud
from perifem.pd import find_bonds


def test_peridem_bonds_stop_at_the_horizon_with_its_volume_correction():
    h, delta = 1.0e-4, 3.3e-4  # square lattice; delta - h/2 < r < delta gets (delta + h/2 - r)/h
    g = np.arange(-5, 6) * h
    x = np.array([[a, b] for a in g for b in g])
    cloud = NodeCloud(MPI.COMM_SELF, x, np.full(len(x), h * h), np.zeros(len(x), int), 0, len(x))
    bonds = find_bonds(cloud, delta, peridem_h=np.full(len(x), h))
    r = np.linalg.norm(bonds.xi, axis=1)
    assert r.max() < delta  # PeriDEM: r < delta only (perifem's own family reaches delta + h/2)
    expect = np.minimum(1.0, (delta + 0.5 * h - r) / h)
    np.testing.assert_allclose(bonds.beta, expect, rtol=1e-12)
    assert np.any(bonds.beta < 1.0) and np.all(bonds.beta > 0.5)
    # every pair of lattice nodes closer than delta is a bond (stored once per pair)
    centre = np.flatnonzero(np.all(x == 0.0, axis=1))[0]
    mine = (bonds.i == centre) | (bonds.j == centre)
    n_expected = int((np.linalg.norm(x - x[centre], axis=1) < delta).sum()) - 1
    assert mine.sum() == n_expected
    assert len(find_bonds(cloud, delta).i) > len(bonds.i)
