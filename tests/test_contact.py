"""Contact law, search, walls, time-step checks and physics tests on rigid grains.

Grains are coarse Gmsh disks (radius 1 mm, h = 0.2 mm, 32 boundary nodes) or structured square
blocks, stepped with the rigid-grain integrator; material of the peer codes (rho = 1200 kg/m^3,
K = 2 GPa, horizon 4h, Kn = 18 K/(pi horizon^5)).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from mpi4py import MPI

from perifem.contact import (AnalyticWall, ContactModel, ContactNodes, ContactStats, LawTable, PairLaw, WallSet,
                             brute_force_pairs, candidate_pairs, kn_from_materials, laws_from_scene, tsuji_zeta)
from perifem.contact.calibrate import calibrate_zeta, rigid_contact_nodes, two_grain_collision
from perifem.contact.timestep import (PenetrationMonitor, admissible_speed, damped_limit, max_partners,
                                      node_contact_time_step, rigid_contact_time_step)
from perifem.rigid import GrainTemplate, RigidSystem

R, H, RHO, K = 1e-3, 2e-4, 1200.0, 2e9
RC = 0.95 * H
KN = kn_from_materials(K, K, 4 * H)


@pytest.fixture(scope="module")
def disk() -> GrainTemplate:
    from perifem.mesh.grain import mesh_grain

    ref = mesh_grain("circle", size=R, h=H)
    return GrainTemplate.from_mesh(ref.points, ref.cells, RHO)


def square_mesh(side: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Structured triangle mesh of the square [-side/2, side/2]^2 with n cells per side."""
    s = np.linspace(-0.5 * side, 0.5 * side, n + 1)
    X, Y = np.meshgrid(s, s, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return pts, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def rigid_scene(templates, types, pos, angles, law, walls=(), wall_law=None, dt=5e-8, gravity=(0.0, 0.0),
                velocity=None):
    """A rigid system with grain contact and walls; returns (system, record dict)."""
    system = RigidSystem.from_templates(templates, types, np.asarray(pos, float), np.asarray(angles, float),
                                        velocity=velocity, dt=dt, gravity=gravity)
    nodes = rigid_contact_nodes(system)
    model = ContactModel(nodes, LawTable(len(templates), default=law))
    wallset = WallSet(nodes, walls, wall_law or law) if walls else None
    rec = {"stats": None, "react": None, "min_ratio": 1.0, "energy": 0.0, "walls": wallset}

    def force(x, v, t):
        f = np.zeros_like(x)
        st = model.forces(x, v, f)
        rec["stats"], rec["min_ratio"] = st, min(rec["min_ratio"], st.min_distance_ratio)
        rec["energy"] = st.energy
        if wallset is not None:
            rec["react"] = wallset.forces(x, v, t, f)
            rec["energy"] += wallset.energy
        return f

    system.set_force_fn(force)
    return system, rec


# --- law ----------------------------------------------------------------------------------------
def two_nodes(x, v, volume=(1e-8, 3e-8), mass=(1e-5, 5e-5), law=None):
    nodes = ContactNodes(MPI.COMM_SELF, np.array(volume), np.array(mass), [0, 1], [0, 0], [0, 1], [True, True])
    model = ContactModel(nodes, LawTable.uniform(law or PairLaw(KN, RC, zeta=0.3, mu=0.0)))
    f = np.zeros((2, 2))
    return model, model.forces(np.asarray(x, float), np.asarray(v, float), f), f


def test_pair_force_penalty_damping_and_newton_third_law():
    law = PairLaw(KN, RC, zeta=0.3)
    r = 0.6 * RC
    V, m = np.array([1e-8, 3e-8]), np.array([1e-5, 5e-5])
    _, st, f = two_nodes([[0, 0], [r, 0]], [[0, 0], [0, 0]], V, m, law)
    k = KN * V[0] * V[1]
    assert f[0, 0] == pytest.approx(-k * (RC - r), rel=1e-14)
    np.testing.assert_array_equal(f[0], -f[1])
    assert st.n_active == 1 and st.energy == pytest.approx(0.5 * k * (RC - r) ** 2)
    # approaching: damping adds c v_n with c = 2 zeta sqrt(k m_red)
    vn = 0.01
    _, _, g = two_nodes([[0, 0], [r, 0]], [[vn, 0], [0, 0]], V, m, law)
    c = 2 * 0.3 * math.sqrt(k * m[0] * m[1] / (m[0] + m[1]))
    assert g[0, 0] == pytest.approx(-(k * (RC - r) + c * vn), rel=1e-12)
    np.testing.assert_array_equal(g[0], -g[1])
    # separating fast: the total normal force is clipped at 0 (never attractive)
    _, _, h = two_nodes([[0, 0], [r, 0]], [[-1e5, 0], [0, 0]], V, m, law)
    assert np.all(h == 0.0)
    # beyond Rc: nothing; same grain: nothing
    _, st, h = two_nodes([[0, 0], [1.01 * RC, 0]], [[0, 0], [0, 0]], V, m, law)
    assert st.n_active == 0 and np.all(h == 0)


def test_friction_opposes_sliding_and_sticks_with_history():
    law = PairLaw(KN, RC, zeta=0.0, mu=0.1)
    nodes = ContactNodes(MPI.COMM_SELF, np.full(2, 1e-8), np.full(2, 1e-5), [0, 1], [0, 0], [0, 1], [True, True])
    model = ContactModel(nodes, LawTable.uniform(law))
    x = np.array([[0.0, 0.0], [0.0, 0.5 * RC]])  # b above a
    zero = np.zeros((2, 2))
    f = np.zeros((2, 2))
    model.forces(x, zero, f)
    k = KN * 1e-16
    fn = k * 0.5 * RC
    for shift in (1e-9, 2e-9):  # a moves +x relative to b: the spring pulls it back (-x)
        x1 = x.copy()
        x1[0, 0] += shift
        f = np.zeros((2, 2))
        model.forces(x1, zero, f)
        e = (x1[1] - x1[0]) / np.linalg.norm(x1[1] - x1[0])
        tangent = np.array([e[1], -e[0]])  # +x-ish
        assert np.dot(f[0], tangent) == pytest.approx(-law.kt_ratio * k * shift, rel=1e-6)
        np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-15 * fn)
    x2 = x.copy()
    x2[0, 0] += 5e-5  # beyond the Coulomb limit: sliding at mu Fn against the motion
    f = np.zeros((2, 2))
    st = model.forces(x2, zero, f)
    assert st.n_sliding == 1
    e = (x2[1] - x2[0]) / np.linalg.norm(x2[1] - x2[0])
    fn2 = -np.dot(f[0], e)
    assert fn2 == pytest.approx(k * (RC - np.linalg.norm(x2[1] - x2[0])), rel=1e-12)
    assert np.dot(f[0], [e[1], -e[0]]) == pytest.approx(-0.1 * fn2, rel=1e-12)


def test_laws_from_scene():
    from perifem.scene import load_scene

    scene = load_scene("experiments/validation/incline.toml")
    table, walls = laws_from_scene(scene)
    law = walls[(0, 0)]
    assert law.Kn == pytest.approx(18 * 2e9 / (math.pi * (4 * 2e-4) ** 5), rel=1e-12)
    assert law.Rc == pytest.approx(0.95 * 2e-4) and law.mu == 0.5
    assert law.zeta == pytest.approx(tsuji_zeta(0.3))
    assert table.max_rc == pytest.approx(law.Rc)
    from perifem.contact.law import damping_mode

    example = load_scene("experiments/scenes/example.toml")
    assert damping_mode(replace(example, contact=replace(example.contact, damping="centre", pairs=()))) == "centre"
    mixed = replace(example, contact=replace(example.contact, damping="centre"))  # its pairs say "node"
    with pytest.raises(ValueError, match="contact.damping: grain pairs mix the modes"):
        damping_mode(mixed)


def test_tsuji_values():
    assert tsuji_zeta(1.0) == 0.0
    e = 0.5
    z = tsuji_zeta(e)
    assert math.exp(-math.pi * z / math.sqrt(1 - z * z)) == pytest.approx(e, rel=1e-12)


# --- search -------------------------------------------------------------------------------------
def random_grains(n_grains: int, rng) -> tuple[np.ndarray, np.ndarray]:
    centres = rng.uniform(0, 12 * R, size=(n_grains, 2))
    phi = np.linspace(0, 2 * np.pi, 30, endpoint=False)
    ring = R * np.column_stack([np.cos(phi), np.sin(phi)])
    x = (centres[:, None, :] + ring[None]).reshape(-1, 2) + rng.normal(0, 0.05 * R, (30 * n_grains, 2))
    return x, np.repeat(np.arange(n_grains), 30)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
@pytest.mark.parametrize("dim", [2, 3])
def test_search_matches_brute_force(kernel, dim, monkeypatch):
    """The compiled cell list and the k-d tree path give the brute-force pairs, in its order."""
    from perifem.compiled import configure

    from perifem.contact.kernels import search_kernel

    monkeypatch.setenv("PERIFEM_CONTACT_KERNEL", kernel)
    configure()
    assert (search_kernel() is None) == (kernel == "numpy")
    rng = np.random.default_rng(3)
    x, grain = random_grains(40, rng)
    if dim == 3:  # the same rings, spread in z by a grain size and tilted
        x = np.column_stack([x, rng.normal(0, 0.3 * RC, len(x)) + 2 * RC * (grain % 3)])
    gid = rng.permutation(len(x))
    a = candidate_pairs(x, grain, gid, 1.5 * RC)
    b = brute_force_pairs(x, grain, gid, 1.5 * RC)
    assert len(a) > 50
    np.testing.assert_array_equal(a, b)
    assert len(b) > 64  # the first sweep's room without an expected count: too small, then ample
    for expected in (0, 10 * len(b)):
        np.testing.assert_array_equal(candidate_pairs(x, grain, gid, 1.5 * RC, expected=expected), b)
    far = x.copy()  # one grain 3000 grain sizes away: a sparse grid (occupied cells' keys sorted)
    far[grain == 0] += 3000 * 20 * RC
    np.testing.assert_array_equal(candidate_pairs(far, grain, gid, 1.5 * RC), brute_force_pairs(far, grain, gid, 1.5 * RC))
    assert np.all(gid[a[:, 0]] < gid[a[:, 1]]) and np.all(grain[a[:, 0]] != grain[a[:, 1]])
    monkeypatch.delenv("PERIFEM_CONTACT_KERNEL")
    configure()


def test_verlet_skin_rebuilds_on_displacement_and_stays_exact():
    rng = np.random.default_rng(5)
    x, grain = random_grains(30, rng)
    n = len(x)
    law = PairLaw(KN, 3 * RC, zeta=0.2, mu=0.4)
    nodes = ContactNodes(MPI.COMM_SELF, np.full(n, 1e-8), np.full(n, 1e-5), grain, np.zeros(n, int),
                         np.arange(n), np.ones(n, bool))
    model = ContactModel(nodes, LawTable.uniform(law), skin=RC)
    v = rng.normal(0, 0.1, (n, 2))
    f = np.zeros((n, 2))
    model.forces(x, v, f)
    assert model.builds == 1
    y = x + 0.2 * RC * rng.uniform(-1, 1, (n, 2)) / math.sqrt(2)  # below skin/2
    f = np.zeros((n, 2))
    model.forces(y, v, f)
    assert model.builds == 1
    fresh = ContactModel(nodes, LawTable.uniform(replace(law, mu=0.0)))
    g = np.zeros((n, 2))
    fresh.forces(y, v, g)
    g2 = np.zeros((n, 2))
    ContactModel(nodes, LawTable.uniform(replace(law, mu=0.0)), skin=RC).forces(y, v, g2)
    np.testing.assert_allclose(g, g2, rtol=0, atol=1e-12 * np.abs(g).max())
    y2 = x.copy()
    y2[7] += [0.6 * RC, 0.0]  # one node beyond skin/2
    model.forces(y2, v, np.zeros((n, 2)))
    assert model.builds == 2


# --- two-grain collision and calibration ---------------------------------------------------------
def test_head_on_collision_conserves_momentum_and_energy(disk):
    col = two_grain_collision(disk, PairLaw(KN, RC, zeta=0.0, mu=0.5), speed=1.0)
    assert col.contact_steps > 20
    assert col.momentum_error < 1e-13
    assert col.energy_ratio == pytest.approx(1.0, abs=0.01)
    assert col.restitution == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("target", [0.3, 0.5, 0.7, 0.9])
def test_restitution_after_calibration(disk, target):
    law = PairLaw(KN, RC, zeta=0.0, mu=0.0)
    zeta, e_cal = calibrate_zeta(target, disk, law, speed=1.0)
    assert zeta > tsuji_zeta(target)  # node damping on rigid grains is weaker than Tsuji's oscillator
    assert e_cal == pytest.approx(target, rel=0.01)
    col = two_grain_collision(disk, replace(law, zeta=zeta), speed=2.0)  # another impact speed
    assert col.restitution == pytest.approx(target, rel=0.05)
    assert col.momentum_error < 1e-12


# --- walls, resting grain, incline ----------------------------------------------------------------
@pytest.mark.slow
def test_resting_grain_carries_its_weight(disk):
    """Drop at 0.05 m/s under g = 5000 m/s^2 (perigrain's value, to shorten the run); 30000 steps
    (10^5 in experiments: same result)."""
    g = 5e3
    law = PairLaw(KN, RC, zeta=7.0, mu=0.5)
    low = float((disk.points[:, 1] - disk.body.centroid[1]).min())
    floor = AnalyticWall("floor", "plane", (0.0, 0.0), (0.0, 1.0))
    turn = math.pi / len(disk.points)  # rest on an edge (two nodes), not on one vertex (it would roll over)
    c, s = math.cos(turn), math.sin(turn)
    low = float(((disk.points - disk.body.centroid) @ np.array([[c, -s], [s, c]]).T)[:, 1].min())
    system, rec = rigid_scene([disk], [0], [[0.0, -low + RC]], [turn], law, walls=[floor], gravity=(0, -g),
                              velocity=[[0.0, -0.05]])
    weight = disk.body.mass * g
    system.step(15000)
    y_mid, x_mid = system.x[0, 1], system.x[0, 0]
    system.step(15000)
    assert -rec["react"][0, 1] == pytest.approx(weight, rel=0.01)
    assert abs(rec["react"][0, 0]) < 1e-3 * weight
    assert abs(system.x[0, 1] - y_mid) < 1e-6 * RC and abs(system.x[0, 0] - x_mid) < 1e-6 * RC
    assert np.abs(system.v).max() < 1e-8


@pytest.mark.parametrize("angle_deg", [15.0, 40.0])
def test_block_on_incline_sticks_or_slides(angle_deg):
    """Square block (1 mm, h = 0.2 mm) on a floor, gravity tilted by the angle; mu = 0.5."""
    g, mu = 5e3, 0.5
    pts, cells = square_mesh(1e-3, 5)
    block = GrainTemplate.from_mesh(pts, cells, RHO)
    law = PairLaw(KN, RC, zeta=7.0, mu=mu)
    a = math.radians(angle_deg)
    floor = AnalyticWall("floor", "plane", (0.0, 0.0), (0.0, 1.0))
    system, rec = rigid_scene([block], [0], [[0.0, 0.5e-3 + RC]], [0.0], law, walls=[floor],
                              gravity=(g * math.sin(a), -g * math.cos(a)))
    system.step(2000)  # settle the normal contact
    t, v = [], []
    for _ in range(40):
        system.step(100)
        t.append(system.t)
        v.append(system.v[0, 0])
    accel = np.polyfit(t, v, 1)[0]
    if math.tan(a) < mu:
        assert abs(accel) < 1e-3 * g and abs(v[-1]) < 1e-3
        assert abs(system.theta[0]) < 1e-4
    else:
        assert accel == pytest.approx(g * (math.sin(a) - mu * math.cos(a)), rel=0.05)


def test_force_controlled_lid_and_moving_wall(disk):
    """A lid pressing with 0.5 N on a disk resting on the floor (no gravity): both walls carry
    the push at equilibrium; a wall moving at prescribed speed follows p0 + u t."""
    low = float((disk.points[:, 1] - disk.body.centroid[1]).min())
    push = 0.5
    floor = AnalyticWall("floor", "plane", (0.0, 0.0), (0.0, 1.0))
    lid = AnalyticWall("lid", "plane", (0.0, -2 * low + 2 * RC), (0.0, -1.0), force=(0.0, -push), mass=1e-2)
    side = AnalyticWall("side", "plane", (-5 * R, 0.0), (1.0, 0.0), velocity=(1.0, 0.0))
    law = PairLaw(KN, RC, zeta=7.0, mu=0.3)
    system, rec = rigid_scene([disk], [0], [[0.0, -low + RC]], [0.0], law, walls=[floor, lid, side])
    for _ in range(8000):  # one step at a time: the lid moves after each force evaluation
        system.step()
        rec["walls"].advance(system.dt)
    react = rec["react"]
    assert react[1, 1] == pytest.approx(push, rel=0.01)  # the grain pushes the lid up
    assert react[0, 1] == pytest.approx(-push, rel=0.01)  # and the floor down
    assert np.all(react[2] == 0.0)
    assert rec["walls"].plane_points(2.0)[2, 0] == pytest.approx(-5 * R + 2.0)


# --- hard cases -----------------------------------------------------------------------------------
def test_fast_impact_neither_tunnels_nor_explodes(disk):
    law = PairLaw(KN, RC, zeta=0.0, mu=0.5)
    col = two_grain_collision(disk, law, speed=20.0)
    assert col.restitution == pytest.approx(1.0, abs=0.02)  # they bounced back: no tunnelling
    assert col.energy_ratio < 1.02 and col.min_distance_ratio > 0.5
    k = KN * float(disk.volume.max()) ** 2
    assert admissible_speed(max_partners(disk.points, RC) * k, 0.5 * disk.body.mass, RC) > 20.0


def test_grain_wedged_between_two_walls(disk):
    """A disk squeezed 0.3 Rc into two vertical walls holds against gravity by friction."""
    reach = float((disk.points[:, 0] - disk.body.centroid[0]).max())
    gap = reach + 0.7 * RC
    walls = [AnalyticWall("left", "plane", (-gap, 0.0), (1.0, 0.0)),
             AnalyticWall("right", "plane", (gap, 0.0), (-1.0, 0.0))]
    law = PairLaw(KN, RC, zeta=7.0, mu=0.5)
    system, rec = rigid_scene([disk], [0], [[0.0, 0.0]], [0.0], law, walls=walls, gravity=(0.0, -9.81))
    system.step(4000)
    assert np.all(np.isfinite(system.x)) and np.all(np.isfinite(system.v))
    assert abs(system.x[0, 0]) < gap and abs(system.x[0, 1]) < 1e-3 * RC
    assert rec["react"][0, 0] == pytest.approx(-rec["react"][1, 0], rel=1e-3)


def test_many_grains_in_one_cell_stay_finite(disk):
    """Nine disks overlapping by 0.5 Rc on a 3x3 grid inside a tight box, under gravity."""
    reach = float((disk.points[:, 0] - disk.body.centroid[0]).max())
    step = 2 * reach + 0.5 * RC
    pos = np.array([[i * step, j * step] for i in range(3) for j in range(3)])
    lo, hi = pos.min(axis=0) - reach - 0.8 * RC, pos.max(axis=0) + reach + 0.8 * RC
    box = AnalyticWall("box", "box", bounds=tuple(lo) + tuple(hi))
    law = PairLaw(KN, RC, zeta=7.0, mu=0.5)
    rng = np.random.default_rng(0)
    system, rec = rigid_scene([disk], [0] * 9, pos, rng.uniform(0, 2 * np.pi, 9), law, walls=[box],
                              gravity=(0.0, -5e3))
    e0 = system.kinetic_energy() + rec["energy"]
    for _ in range(10):
        system.step(300)
        assert np.all(np.isfinite(system.x)) and np.all(np.isfinite(system.v))
        assert system.kinetic_energy() <= e0 + system.mass.sum() * 5e3 * 3 * RC
    assert np.all((system.x > lo) & (system.x < hi))
    assert rec["min_ratio"] > 0.3


# --- time step ------------------------------------------------------------------------------------
def test_time_step_limits(disk):
    assert damped_limit(2.0, 0.95) == pytest.approx(0.43, abs=0.005)
    Vm = float(disk.volume.max())
    P = max_partners(disk.points, RC)
    assert 2 <= P <= 10
    dt_node = node_contact_time_step(KN, Vm, RHO, Vm, RHO, 0.0, P)
    assert dt_node == pytest.approx(2 / math.sqrt(P * KN * 2 * Vm / RHO))
    dt_rigid = rigid_contact_time_step(KN * Vm**2, P, [disk.body, disk.body], R, 0.0)
    assert dt_rigid > dt_node  # rigid grains are limited by contact alone, with the grain's mass
    # node dashpots damp a rigid grain less than their ratio says (zeta on node masses)
    damped = rigid_contact_time_step(KN * Vm**2, P, [disk.body, disk.body], R, 7.0, 0.5 * RHO * Vm)
    assert dt_rigid * damped_limit(2.0, 7.0) < damped < dt_rigid
    mon = PenetrationMonitor()
    col = two_grain_collision(disk, PairLaw(KN, RC), speed=1.0)
    mon.update(ContactStats(min_distance_ratio=col.min_distance_ratio), 1)
    assert mon.ok and "deepest penetration" in mon.report()


# --- parallel -------------------------------------------------------------------------------------
def pile(disk, comm):
    """Twenty disks on a 5 x 4 grid, touching within Rc, with random turns and velocities; the
    grains are split over the ranks of ``comm`` in contiguous blocks."""
    reach = float((disk.points[:, 0] - disk.body.centroid[0]).max())
    rng = np.random.default_rng(11)
    pos = np.array([[i * (2 * reach + 0.4 * RC), j * (2 * reach + 0.3 * RC)] for j in range(4) for i in range(5)])
    pos += rng.normal(0, 0.05 * RC, pos.shape)
    angles = rng.uniform(0, 2 * np.pi, 20)
    vel = rng.normal(0, 0.1, (20, 2))
    omega = rng.normal(0, 100.0, 20)
    lo, hi = comm.rank * 20 // comm.size, (comm.rank + 1) * 20 // comm.size
    system = RigidSystem.from_templates([disk], [0] * (hi - lo), pos[lo:hi], angles[lo:hi], velocity=vel[lo:hi],
                                        omega=omega[lo:hi])
    nodes = rigid_contact_nodes(system, comm, grain_offset=lo, gid_offset=lo * len(disk.points))
    model = ContactModel(nodes, LawTable.uniform(PairLaw(KN, RC, zeta=0.5, mu=0.5)))
    x, v = system.node_state()
    f = np.zeros_like(x)
    model.forces(x, v, f)
    f = np.zeros_like(x)
    wiggle = 1e-3 * RC * np.sin(nodes.gid.astype(float))[:, None] * [1.0, -1.0]  # same on any rank count
    st = model.forces(x + wiggle, v, f)  # exercises the friction history
    return f, st, lo


@pytest.mark.mpi
def test_pile_forces_agree_between_serial_and_parallel(disk):
    comm = MPI.COMM_WORLD
    f_par, st_par, lo = pile(disk, comm)
    f_ser, st_ser, _ = pile(disk, MPI.COMM_SELF)
    n = len(disk.points)
    mine = f_ser[lo * n: lo * n + len(f_par)]
    scale = np.abs(f_ser).max()
    assert st_ser.n_active > 100 and st_ser.n_sliding < st_ser.n_active
    np.testing.assert_allclose(f_par, mine, rtol=0, atol=1e-12 * scale)
    assert st_par.n_active == st_ser.n_active
    assert st_par.energy == pytest.approx(st_ser.energy, rel=1e-12)


@pytest.mark.slow
def test_3d_spheres_collide_and_rest_in_a_box():
    """Two rigid spheres (Fibonacci surface nodes) in 3D: head-on collision conserves momentum and,
    undamped, energy; with the box walls and gravity everything stays inside and finite."""
    from perifem.rigid import RigidBody

    n, rad, rho = 200, 1e-3, RHO
    k = np.arange(n) + 0.5
    phi, z = np.pi * (1 + 5**0.5) * k, 1 - 2 * k / n
    pts = rad * np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    h = rad * math.sqrt(4 * math.pi / n)
    mass = rho * 4 / 3 * math.pi * rad**3
    body = RigidBody(mass, np.zeros(3), 0.4 * mass * rad**2 * np.eye(3))
    template = GrainTemplate(body, pts, np.full(n, h**2 * h / 3), rho)
    rc = 0.95 * h
    law = PairLaw(kn_from_materials(K, K, 4 * h), rc, zeta=0.0, mu=0.0)
    ids = np.eye(4)[[0, 0]]
    gap = 2 * float(pts[:, 0].max()) + 1.02 * rc
    k_pair = law.Kn * float(template.volume.max()) ** 2
    duration = math.pi * math.sqrt(0.5 * mass / (max_partners(pts, rc, surfaces=1) * k_pair))
    system = RigidSystem.from_templates([template], [0, 0], [[0, 0, 0], [gap, 0, 0]], ids,
                                        velocity=[[0.5, 0, 0], [-0.5, 0, 0]], dt=duration / 100)
    model = ContactModel(rigid_contact_nodes(system), LawTable.uniform(law))
    seen = []

    def force(x, v, t):
        f = np.zeros_like(x)
        seen.append(model.forces(x, v, f).n_active)
        return f

    system.set_force_fn(force)
    p0, e0 = system.momentum(), system.kinetic_energy()
    system.step(3000)
    assert max(seen) > 0 and seen[-1] == 0
    np.testing.assert_allclose(system.momentum(), p0, atol=1e-13 * mass)
    assert system.kinetic_energy() == pytest.approx(e0, rel=0.01)
    assert system.v[0, 0] < 0 < system.v[1, 0]
    box = AnalyticWall("box", "box", bounds=(-2 * rad, -2 * rad, -2 * rad, gap + 2 * rad, 2 * rad, 2 * rad))
    walls = WallSet(rigid_contact_nodes(system), [box], replace(law, zeta=2.0, mu=0.3))

    def force_walls(x, v, t):
        f = force(x, v, t)
        walls.forces(x, v, t, f)
        return f

    system.gravity = np.array([0.0, 0.0, -5e3])
    system.set_force_fn(force_walls)
    system.step(3000)
    assert np.all(np.isfinite(system.x)) and np.all(np.abs(system.x[:, 1:]) < 2 * rad)
    assert np.all((system.x[:, 0] > -2 * rad) & (system.x[:, 0] < gap + 2 * rad))


def two_blocks(comm):
    """Two lattice blocks (grains 0 and 1, h = 0.1 mm), the upper one turned by 0.05 rad, as one NodeCloud split over the
    ranks of ``comm`` in contiguous rows (the peridynamic layout; a grain may span ranks)."""
    from perifem.mesh.nodes import NodeCloud, distribute_rows, lattice

    h = 1e-4
    a = lattice(MPI.COMM_SELF, (0.0, 0.0), (1e-3, 1e-3), h, grain=0)
    b = lattice(MPI.COMM_SELF, (0.0, 0.0), (1e-3, 1e-3), h, grain=1)
    turn = 0.05
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    xb = (b.x - 5e-4) @ rot.T + [5e-4, 5e-4 + 1e-3 - 0.4 * h]  # node rows 0.6 h apart at the centre
    x = np.vstack([a.x, xb])
    n = len(x)
    start, stop = distribute_rows(comm, n)
    sl = slice(start, stop)
    cloud = NodeCloud(comm, x[sl], np.full(n, h * h)[sl], np.repeat([0, 1], len(a.x))[sl], start, n,
                      np.concatenate([a.boundary, b.boundary])[sl])
    nodes = ContactNodes.from_cloud(cloud, np.array([RHO, 2 * RHO]), grain_type=np.array([0, 1]))
    laws = LawTable(2, {(0, 0): PairLaw(KN, 0.95 * h), (1, 1): PairLaw(KN, 0.95 * h),
                        (0, 1): PairLaw(2 * KN, 0.95 * h, zeta=0.4, mu=0.6)})
    model = ContactModel(nodes, laws)
    rng = np.random.default_rng(4)
    v = rng.normal(0, 0.2, (n, 2))[sl]
    f = np.zeros_like(cloud.x)
    model.forces(cloud.x, v, f)
    f[:] = 0.0
    st = model.forces(cloud.x + 1e-7 * np.cos(cloud.global_index)[:, None], v, f)
    return f, st, start


@pytest.mark.mpi
def test_node_cloud_contact_is_rank_count_independent():
    comm = MPI.COMM_WORLD
    f_par, st_par, start = two_blocks(comm)
    f_ser, st_ser, _ = two_blocks(MPI.COMM_SELF)
    assert st_ser.n_active > 5
    scale = np.abs(f_ser).max()
    np.testing.assert_allclose(f_par, f_ser[start:start + len(f_par)], rtol=0, atol=1e-12 * scale)
    assert st_par.n_active == st_ser.n_active and st_par.n_sliding == st_ser.n_sliding
    total = comm.allreduce(f_par.sum(axis=0))
    assert np.abs(total).max() < 1e-12 * scale  # Newton's third law over the ranks


@pytest.mark.parametrize("mode", ["node", "centre"])
def test_damping_modes_sum_to_their_dashpots(mode):
    """Two grains facing each other with 5 node pairs along x: with the same relative velocity
    the damping force on a grain is 5 x 2 zeta sqrt(k m_node) v ("node") or
    2 zeta sqrt(5 k M_red) v ("centre": zeta is the ratio of the grain-to-grain spring)."""
    Rc, s, zeta, Kn = 1e-4, 2e-4, 0.4, 1e20
    y = s * np.arange(5)
    x = np.vstack([np.column_stack([np.zeros(5), y]), np.column_stack([np.full(5, 0.9 * Rc), y])])
    vol = np.full(10, 1e-8)
    node_mass = np.full(10, 1e-5)
    grain_mass = np.array([7e-4] * 5 + [3e-4] * 5)  # grains of unequal mass
    nodes = ContactNodes(MPI.COMM_SELF, vol, grain_mass if mode == "centre" else node_mass,
                         np.repeat([0, 1], 5), np.zeros(10, int), np.arange(10), np.ones(10, bool))
    law = PairLaw(Kn, Rc, zeta)
    v = np.zeros((10, 2))
    v[:5, 0] = 0.3  # grain 0 approaches grain 1 at 0.3 m/s
    f_rest, f_move = np.zeros((10, 2)), np.zeros((10, 2))
    ContactModel(nodes, LawTable.uniform(law), damping=mode).forces(x, np.zeros((10, 2)), f_rest)
    ContactModel(nodes, LawTable.uniform(law), damping=mode).forces(x, v, f_move)
    damping = (f_move - f_rest)[:5].sum(axis=0)
    k = Kn * 1e-8 * 1e-8
    if mode == "node":
        expected = 5 * 2 * zeta * math.sqrt(k * 0.5e-5) * 0.3
    else:
        expected = 2 * zeta * math.sqrt(5 * k * 7e-4 * 3e-4 / 1e-3) * 0.3
    assert damping[0] == pytest.approx(-expected, rel=1e-12)
    assert damping[1] == pytest.approx(0.0, abs=1e-12 * expected)
    np.testing.assert_allclose((f_move - f_rest).sum(axis=0), 0.0, atol=1e-12 * expected)  # Newton III


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_pair_kernel_equals_numpy(dim, monkeypatch):
    """The numba pass gives the numpy law's forces, springs, energies and sliding flags on a mix
    of frictionless, sticking, sliding, separating (clipped) and new (xi = 0) pairs: bit for bit
    in 2D, to rounding in 3D (numpy's three-term row dots sum in another order)."""
    import perifem.contact.law as law_mod
    from perifem.contact.kernels import pair_kernel
    from perifem.contact.law import evaluate_pairs

    if pair_kernel() is None:
        pytest.skip("numba not importable (the numpy law is then the only one)")
    rng = np.random.default_rng(7)
    m = 400
    e = rng.normal(size=(m, dim))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    Rc = np.full(m, 1e-4)
    r = Rc * rng.uniform(0.5, 1.0, m)
    v_rel = rng.normal(scale=0.5, size=(m, dim))
    rel = -r[:, None] * e
    rel_prev = rel + rng.normal(scale=1e-6, size=(m, dim))
    xi_old = rng.normal(scale=1e-6, size=(m, dim)) * (rng.uniform(size=m) > 0.2)[:, None]
    k = rng.uniform(1e3, 1e5, m)
    m_red = rng.uniform(1e-9, 1e-7, m)
    law = {"Rc": Rc, "zeta": rng.uniform(0.0, 2.0, m), "mu": np.where(rng.uniform(size=m) > 0.3, 0.5, 0.0),
           "kt_ratio": np.full(m, 0.8)}
    compiled = evaluate_pairs(e, r, v_rel, rel, rel_prev, xi_old, k, m_red, law)
    monkeypatch.setattr(law_mod, "pair_kernel", lambda: None)
    reference = evaluate_pairs(e, r, v_rel, rel, rel_prev, xi_old, k, m_red, law)
    assert reference.sliding.any() and (~reference.sliding & (law["mu"] > 0)).any()
    assert (reference.normal == 0).any() and (reference.normal > 0).any()
    np.testing.assert_array_equal(compiled.sliding, reference.sliding)
    for field in ("force", "xi", "energy", "normal"):
        got, want = getattr(compiled, field), getattr(reference, field)
        if dim == 2:
            np.testing.assert_array_equal(got, want, err_msg=field)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max(), err_msg=field)


@pytest.mark.slow
def test_compiled_wall_pass_equals_numpy(disk, monkeypatch):
    """A spinning disk thrown into a box corner with friction (several planes, sticking and sliding
    node pairs, history carried over steps): the compiled wall pass gives the numpy path's
    trajectory and reactions bit for bit."""
    import perifem.contact.walls as walls_mod
    from perifem.contact.kernels import wall_kernel

    if wall_kernel() is None:
        pytest.skip("numba not importable (the numpy path is then the only one)")
    law = PairLaw(KN, RC, zeta=0.4, mu=0.5)
    box = AnalyticWall("box", "box", bounds=(0.0, 0.0, 4e-3, 4e-3))

    def run() -> tuple[np.ndarray, np.ndarray]:
        system, rec = rigid_scene([disk], [0], [[1.03e-3, 1.03e-3]], [0.0], law, walls=[box], gravity=(0.0, -2000.0),
                                  velocity=[[-0.4, -0.3]])
        system.omega[:] = 400.0
        reactions = []
        for _ in range(6000):
            system.step()
            reactions.append(rec["react"].copy())
        return np.concatenate([system.x.ravel(), system.v.ravel(), system.omega]), np.array(reactions)

    state, react = run()
    monkeypatch.setattr(walls_mod, "wall_kernel", lambda: None)
    state_ref, react_ref = run()
    assert np.abs(react_ref).max() > 0 and (np.abs(react_ref[:, :, 0]) > 0).any()  # both faces were hit
    np.testing.assert_array_equal(state, state_ref)
    np.testing.assert_array_equal(react, react_ref)


@pytest.mark.slow
def test_compiled_grain_pass_equals_numpy(disk, monkeypatch):
    """Three spinning disks thrown together with friction (contacts made, sliding, sticking and
    broken; the Verlet list rebuilt on the way): the compiled grain-pair pass gives the numpy
    path's trajectory, contact counts and deepest penetration bit for bit, the spring energy to
    rounding (summed in another order)."""
    import perifem.contact as contact_mod
    from perifem.contact.kernels import grain_kernel

    if grain_kernel() is None:
        pytest.skip("numba not importable (the numpy path is then the only one)")
    law = PairLaw(KN, RC, zeta=0.4, mu=0.5)

    def run() -> tuple[np.ndarray, list]:
        system, rec = rigid_scene([disk] * 3, [0, 0, 0], [[0.0, 0.0], [2.05e-3, 0.3e-3], [0.9e-3, 2.0e-3]],
                                  [0.0, 0.5, 1.0], law, velocity=[[0.3, 0.0], [-0.3, 0.0], [0.0, -0.4]])
        system.omega[:] = [500.0, -300.0, 200.0]
        stats = []
        for _ in range(5000):
            system.step()
            st = rec["stats"]
            stats.append((st.n_active, st.n_sliding, st.max_partners, st.min_distance_ratio, st.energy))
        return np.concatenate([system.x.ravel(), system.v.ravel(), system.omega]), stats

    state, stats = run()
    monkeypatch.setattr(contact_mod, "grain_kernel", lambda: None)
    state_ref, stats_ref = run()
    counts, counts_ref = np.array(stats)[:, :4], np.array(stats_ref)[:, :4]
    assert counts_ref[:, 0].max() > 0 and counts_ref[:, 1].max() > 0 and counts_ref[-1, 0] < counts_ref[:, 0].max()
    np.testing.assert_array_equal(state, state_ref)
    np.testing.assert_array_equal(counts, counts_ref)
    np.testing.assert_allclose(np.array(stats)[:, 4], np.array(stats_ref)[:, 4], rtol=1e-12, atol=0)


def test_compiled_rigid_moves_and_loads_equal_numpy(disk, monkeypatch):
    """The compiled 2D rigid node moves and load sums equal the complex-number numpy path to
    rounding (numpy's complex product may fuse multiply-adds), on a random state with contact and
    wall forces; the compiled displacement check equals numpy's exactly."""
    import perifem.contact.kernels as kernels_mod
    import perifem.rigid.integrator as integrator_mod

    if integrator_mod._kernels() is None or kernels_mod._selected() is None:
        pytest.skip("numba not importable (the numpy path is then the only one)")
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(500, 2)), rng.normal(size=(500, 2))
    assert kernels_mod.max_distance(a, b) == float(np.sqrt(((a - b) ** 2).sum(axis=1).max()))
    law = PairLaw(KN, RC, zeta=0.4, mu=0.5)
    box = AnalyticWall("box", "box", bounds=(-1.05e-3, -1.05e-3, 4.2e-3, 4.0e-3))

    def evaluate() -> np.ndarray:
        system, rec = rigid_scene([disk] * 3, [0, 0, 0], [[0.0, 0.0], [1.95e-3, 0.3e-3], [0.9e-3, 1.9e-3]],
                                  [0.0, 0.5, 1.0], law, walls=[box], gravity=(0.0, -3000.0),
                                  velocity=[[0.3, 0.0], [-0.3, 0.0], [0.0, -0.4]])
        system.omega[:] = [500.0, -300.0, 200.0]
        system.set_force_fn(system.force_fn)  # loads of this state
        assert rec["stats"].n_active > 0 and np.abs(rec["react"]).max() > 0
        xn, vn = system.node_state()
        return np.concatenate([xn.ravel(), vn.ravel(), system.force.ravel(), system.torque])

    compiled = evaluate()
    monkeypatch.setattr(integrator_mod, "_kernels", lambda: None)
    reference = evaluate()
    scale = np.abs(reference).max()
    np.testing.assert_allclose(compiled, reference, rtol=1e-14, atol=1e-15 * scale)


@pytest.mark.parametrize("dim", [2, 3])
def test_cell_grid_keys_neighbours_by_its_offsets(dim):
    """Points closer than the cell side lie in one cell or two whose keys differ by a stencil offset;
    the half stencil holds offset 0 and one of each opposite pair."""
    from perifem.contact.cells import CellGrid

    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 1e-3, (400, dim))
    grid = CellGrid.over(x, 1e-4)
    full, half = grid.offsets(), grid.offsets(half=True)
    assert len(full) == 3**dim and len(half) == (3**dim + 1) // 2 and 0 in half
    assert set(np.abs(full)) == set(half)
    key = grid.keys(x)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    i, j = np.nonzero(d < 1e-4)
    assert np.all(np.isin(key[j] - key[i], full))
    assert not CellGrid.over(np.array([[0.0] * dim, [1.0] * dim]), 1e-30).fits
    assert CellGrid.over(np.array([[0.0] * dim, [1.0] * dim]), 1e-30, coarsen=True).fits
