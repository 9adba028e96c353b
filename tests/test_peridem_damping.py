"""PeriDEM's particle-level dashpots (contact.damping = "peridem"): its formulas, term by term."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from perifem.contact.peridem_damping import PeriDEMDashpots, peridem_beta, peridem_equivalent

R, RC, RHO, K, ZETA = 1.0e-3, 1.0e-4, 1200.0, 2.0e7, 0.25


def _two_grains(gap: float, speed: float, kinematic=(False, False), wall=(False, False), contact=None):
    """Two grains of 5 nodes each (a centre node, then 4 on the bounding circle) moving towards
    each other at ``speed``."""
    ring = R * np.array([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], float)
    site = np.array([[0.0, 0.0], [2 * R + gap, 0.0]])
    x = np.vstack([ring + site[0], ring + site[1]])
    v = np.vstack([np.tile([speed / 2, 0.0], (5, 1)), np.tile([-speed / 2, 0.0], (5, 1))])
    grain = np.repeat([0, 1], 5)
    volume = np.full(10, math.pi * R**2 / 5)  # the nodes carry the disc area
    d = PeriDEMDashpots(MPI.COMM_SELF, grain, volume, x, site, np.zeros(2, int), np.full(2, R), np.full(2, RHO),
                        np.array(kinematic), np.array(wall), np.arange(5, 10) if wall[1] else np.zeros(0, int),
                        np.full((1, 1), ZETA), np.full((1, 1), K), np.full((1, 1), RC), contact or SimpleNamespace())
    return d, x, v


def test_peridem_constants():
    # beta_n = B (-2 ln e) / sqrt(pi^2 + ln^2 e): e = 1 gives 0; ln e = -pi gives B * 2 pi / (pi sqrt 2)
    assert peridem_beta(1.0, 100.0) == 0.0
    assert peridem_beta(math.exp(-math.pi), 3.0) == pytest.approx(3.0 * math.sqrt(2.0), rel=1e-14)
    assert peridem_equivalent(2.0, 2.0) == 2.0 and peridem_equivalent(1.0, 3.0) == pytest.approx(1.5)


def test_approaching_particles_feel_the_peridem_dashpot_and_momentum_is_kept():
    d, x, v = _two_grains(0.5 * RC, 0.2)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    m = RHO * math.pi * R**2
    c = 2 * ZETA * math.sqrt(K * RC * m)  # beta_n = 2 zeta; M = 2 m m / (m + m) = m
    f0 = out[:5].sum(0)
    np.testing.assert_allclose(f0, [-c * 0.2, 0.0], rtol=1e-12)  # opposes the approach, along the centres
    np.testing.assert_allclose(out.sum(0), 0.0, atol=1e-12 * abs(f0[0]))  # equal and opposite
    np.testing.assert_allclose(out[:5], np.tile(f0 / 5, (5, 1)))  # spread by nodal volume: no vibration


def test_the_centre_is_one_node_not_the_centre_of_mass():
    d, x, v = _two_grains(0.5 * RC, 0.2)
    v[1:5] += [[0.3, 0.0], [0.0, 0.1], [-0.2, 0.0], [0.0, 0.4]]  # ring nodes vibrate: no effect
    out = np.zeros_like(x)
    d.forces(x, v, out)
    m = RHO * math.pi * R**2
    np.testing.assert_allclose(out[:5].sum(0), [-2 * ZETA * math.sqrt(K * RC * m) * 0.2, 0.0], rtol=1e-12)
    v[0] = [-0.1, 0.0]  # the centre node moves away: the particles no longer approach
    out[:] = 0.0
    d.forces(x, v, out)
    assert not out.any()


@pytest.mark.parametrize("gap, speed", [(0.5 * RC, -0.2), (1.2 * RC, 0.2)])
def test_no_damping_when_separating_or_out_of_reach(gap, speed):
    d, x, v = _two_grains(gap, speed)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    assert not out.any()


def test_a_fixed_particle_damps_like_a_particle_but_feels_nothing_a_wall_damps_through_its_nodes():
    d, x, v = _two_grains(0.5 * RC, 0.2, kinematic=(False, True))
    v[5:] = 0.0  # the fixed particle is at rest; grain 0 approaches at 0.1 m/s
    out = np.zeros_like(x)
    d.forces(x, v, out)
    m = RHO * math.pi * R**2
    c = 2 * ZETA * math.sqrt(K * RC * m)  # the fixed particle's mass enters M as a particle's
    np.testing.assert_allclose(out[:5].sum(0), [-c * 0.1, 0.0], rtol=1e-12)
    assert not out[5:].any()
    # as a wall (meshed body) it damps only through its nodes in contact: none reported, none felt
    d, x, v = _two_grains(0.5 * RC, 0.2, kinematic=(False, True), wall=(False, True))
    out = np.zeros_like(x)
    d.forces(x, v, out)
    assert not out.any()
    # the contact model reports node 1 of the particle touching wall node 8 (at distance RC / 2)
    v[5:] = 0.0
    touching = SimpleNamespace(last_active=(np.array([1]), np.array([8]), x, v), c_grain=np.repeat([0, 2], 5),
                               c_type=np.zeros(10, int), c_gid=np.arange(10), nb=10)
    d, _, _ = _two_grains(0.5 * RC, 0.2, kinematic=(False, True), wall=(False, True), contact=touching)
    out = np.zeros_like(x)
    d.forces(x, v, out)
    c = 2 * ZETA * math.sqrt(K * RC * m)  # M = the particle's disc mass (no factor 2) against the node
    np.testing.assert_allclose(out[:5].sum(0), [-c * 0.1, 0.0], rtol=1e-12)
    assert not out[5:].any()


@pytest.mark.mpi
@pytest.mark.slow
def test_twop_bounce_is_the_same_on_every_rank_count(tmp_path_factory):
    """PeriDEM's twop_circ through its first bounce (15,000 steps): the upper disk's momentum on
    the ranks of COMM_WORLD equals a serial run's (centre nodes found on their owning rank)."""
    import warnings

    from peer_decks import require_deck
    from perifem.peridem.convert import import_peridem
    from perifem.scene.load import load_scene
    from perifem.solver.bodies import with_mesh_bodies
    from perifem.solver.run import build_model

    comm = MPI.COMM_WORLD
    deck = require_deck("twop_circ")
    folder = comm.bcast(str(tmp_path_factory.mktemp("twop")) if comm.rank == 0 else None)
    if comm.rank == 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import_peridem(deck / "input_0.yaml", f"{folder}/twop.toml")
    comm.barrier()
    scene = with_mesh_bodies(load_scene(f"{folder}/twop.toml"))

    def momentum(c: MPI.Comm) -> float:
        st = build_model(scene, c).stepper
        for _ in range(15000):
            st.step()
        return c.allreduce(float((st.mass * st.v[:, 1])[st.cloud.grain == 1].sum()), op=MPI.SUM)

    parallel, serial = momentum(comm), momentum(MPI.COMM_SELF)
    assert serial > 0  # it has bounced: moving up
    assert parallel == pytest.approx(serial, rel=1e-9)
