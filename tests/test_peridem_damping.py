"""PeriDEM's particle-level dashpots (contact.damping = "peridem")."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from perifem.contact.peridem_damping import PeriDEMDashpots

R, RC, RHO, K, BETA = 1.0e-3, 1.0e-4, 1200.0, 2.0e7, 0.5


def _two_grains(gap: float, speed: float, kinematic=(False, False), wall=(False, False), contact=None):
    """Two grains of 4 nodes each on their bounding circles, moving towards each other at ``speed``."""
    ring = R * np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
    x = np.vstack([ring, ring + [2 * R + gap, 0.0]])
    v = np.vstack([np.tile([speed / 2, 0.0], (4, 1)), np.tile([-speed / 2, 0.0], (4, 1))])
    grain = np.repeat([0, 1], 4)
    volume = np.full(8, math.pi * R**2 / 4)  # the nodes carry the disc area
    d = PeriDEMDashpots(MPI.COMM_SELF, grain, volume, RHO * volume, np.zeros(2, int), np.full(2, R),
                        np.full(2, RHO), np.array(kinematic), np.array(wall), np.arange(4, 8) if wall[1] else np.zeros(0, int),
                        np.full((1, 1), BETA), np.full((1, 1), K),
                        np.full((1, 1), RC), contact or SimpleNamespace())
    return d, x, v


def test_approaching_particles_feel_the_peridem_dashpot_and_momentum_is_kept():
    d, x, v = _two_grains(0.5 * RC, 0.2)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    m = RHO * math.pi * R**2
    c = BETA * math.sqrt(K * RC * m * m / (2 * m))
    f0 = out[:4].sum(0)
    np.testing.assert_allclose(f0, [-c * 0.2, 0.0], rtol=1e-12)  # opposes the approach, along the centres
    np.testing.assert_allclose(out.sum(0), 0.0, atol=1e-12 * abs(f0[0]))  # equal and opposite
    np.testing.assert_allclose(out[:4], np.tile(f0 / 4, (4, 1)))  # spread by nodal volume: no vibration


@pytest.mark.parametrize("gap, speed", [(0.5 * RC, -0.2), (1.2 * RC, 0.2)])
def test_no_damping_when_separating_or_out_of_reach(gap, speed):
    d, x, v = _two_grains(gap, speed)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    assert not out.any()


def test_a_fixed_particle_damps_like_a_particle_but_feels_nothing_a_wall_damps_through_its_nodes():
    d, x, v = _two_grains(0.5 * RC, 0.2, kinematic=(False, True))
    v[4:] = 0.0  # the fixed particle is at rest; grain 0 approaches at 0.1 m/s
    out = np.zeros_like(x)
    d.forces(x, v, out)
    m = RHO * math.pi * R**2
    c = BETA * math.sqrt(K * RC * m / 2)
    np.testing.assert_allclose(out[:4].sum(0), [-c * 0.1, 0.0], rtol=1e-12)
    assert not out[4:].any()
    # as a wall (meshed body) it damps only through its nodes in contact: none reported, none felt
    d, x, v = _two_grains(0.5 * RC, 0.2, kinematic=(False, True), wall=(False, True))
    out = np.zeros_like(x)
    d.forces(x, v, out)
    assert not out.any()
    # the contact model reports node 0 of the particle touching wall node 6 (at distance RC / 2)
    v[4:] = 0.0
    touching = SimpleNamespace(last_active=(np.array([0]), np.array([6]), x, v), c_grain=np.repeat([0, 2], 4),
                               c_type=np.zeros(8, int), c_gid=np.arange(8), nb=8)
    d, _, _ = _two_grains(0.5 * RC, 0.2, kinematic=(False, True), wall=(False, True), contact=touching)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    c = BETA * math.sqrt(K * RC * m)  # the particle's disc mass against an immovable node
    np.testing.assert_allclose(out[:4].sum(0), [-c * 0.1, 0.0], rtol=1e-12)
    assert not out[4:].any()
