"""Modal grains: modes of the linearized PD operator and of P1 elasticity, and the modal body."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from mpi4py import MPI
from scipy.spatial import cKDTree

from perifem.compiled import configure
from perifem.mesh.nodes import NodeCloud
from perifem.mesh.ring_disk import ring_disk_mesh
from perifem.modal.body import MAX_PHASE, ModalSystem, contact_inverse_mass, contact_step, spring_step_map
from perifem.modal.eigen import rigid_modes
from perifem.modal.modes import ModeSet, grain_modes, solve_modes
from perifem.modal.stiffness import p1_stiffness, pd_stiffness
from perifem.pd.bonds import find_bonds
from perifem.pd.integrator import VelocityVerlet
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator
from perifem.rigid.body import lumped_volumes


def box_mesh(counts: tuple[int, ...], length: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Structured simplex mesh of the box [0, length]^dim: right triangles (2D) or Kuhn tetrahedra (3D)."""
    dim = len(counts)
    axes = [np.linspace(0.0, length, c + 1) for c in counts]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    shape = tuple(c + 1 for c in counts)
    corner = np.stack(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij"), axis=-1).reshape(-1, dim)
    cells = []
    for perm in itertools.permutations(range(dim)):
        p = corner.copy()
        chain = [np.ravel_multi_index(p.T, shape)]
        for ax in perm:
            p[:, ax] += 1
            chain.append(np.ravel_multi_index(p.T, shape))
        cells.append(np.column_stack(chain))
    return points, np.vstack(cells)


def pmb(dim: int, h: float, m: float = 3.0) -> PMB:
    return PMB(E=1e9, rho=1e3, delta=m * h, dim=dim)


# --- stiffness and modes -------------------------------------------------------------------------
def test_pd_stiffness_is_the_linearized_operator():
    points, cells = box_mesh((6, 5), length=1e-3)
    h = 1e-3 / 6
    mat = pmb(2, h)
    volume = lumped_volumes(points, cells)
    stiff = pd_stiffness(points, volume, mat)
    cloud = NodeCloud(MPI.COMM_SELF, points, volume, np.zeros(len(points), np.int64), 0, len(points))
    op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat)
    u = np.random.default_rng(1).normal(size=points.size)
    Ku = stiff.K @ u
    np.testing.assert_allclose(Ku, op.stiffness_apply(u), rtol=0, atol=1e-12 * np.abs(Ku).max())
    assert abs(stiff.K - stiff.K.T).max() <= 1e-12 * abs(stiff.K).max()


@pytest.mark.parametrize("method,dim", [("pd", 2), ("p1", 2), ("pd", 3), ("p1", 3)])
def test_rigid_modes_are_found_and_removed(method, dim):
    counts = (6, 6) if dim == 2 else (3, 3, 3)
    points, cells = box_mesh(counts, length=1e-3)
    h = 1e-3 / counts[0]
    mat = pmb(dim, h, m=3.0 if dim == 2 else 2.0)
    volume = lumped_volumes(points, cells)
    stiff = pd_stiffness(points, volume, mat) if method == "pd" else p1_stiffness(points, cells, mat.E, mat.nu)
    omega, phi, rigid = solve_modes(stiff, points, volume, mat.rho, k=8)
    n_rigid = 3 if dim == 2 else 6
    assert len(rigid) == n_rigid
    assert np.max(np.abs(rigid)) < 1e-8 * omega[0] ** 2
    m = np.repeat(mat.rho * volume, dim)
    G = rigid_modes(points, mat.rho * volume)
    assert np.abs(G.T @ (m[:, None] * phi)).max() < 1e-10
    np.testing.assert_allclose(phi.T @ (m[:, None] * phi), np.eye(8), atol=1e-10)
    np.testing.assert_allclose(phi.T @ (stiff.K @ phi), np.diag(omega**2), atol=1e-9 * omega[-1] ** 2)
    assert np.all(np.diff(omega) >= 0) and omega[0] > 0


def test_p1_modes_of_a_free_square_converge_to_the_exact_frequencies():
    # nu = 0, plane stress: u = (cos(pi x/L), 0) is an exact free mode (stress sigma_xx only, zero on
    # x = 0, L) of frequency (pi/L) sqrt(E/rho); P1 eigenvalues converge at second order.
    E, rho, L = 1e9, 1e3, 1.0
    exact = np.pi / L * np.sqrt(np.array([E]) / rho)
    errors = []
    for n in (6, 12):
        points, cells = box_mesh((n, n), L)
        volume = lumped_volumes(points, cells)
        omega, _, _ = solve_modes(p1_stiffness(points, cells, E, 0.0), points, volume, rho, k=14)
        errors.append([np.min(np.abs(omega / w - 1.0)) for w in exact])
    errors = np.array(errors)
    assert np.all(errors[1] < 0.01)
    order = np.log2(errors[0] / errors[1])
    assert np.all(order > 1.7), order


def test_pd_mode_frequencies_match_a_full_pd_simulation():
    # each linearized mode, set as a small displacement of the full (nonlinear) PD grain, oscillates
    # at its frequency (that of the Verlet map, (2/dt) asin(w dt/2)): the period is measured from
    # the zero crossings of the modal coordinate phi^T M (y - X)
    points, cells = ring_disk_mesh(1e-3, 5)
    h = 1e-3 / 5
    mat = pmb(2, h)
    volume = lumped_volumes(points, cells)
    modes = grain_modes(points, cells, mat, "pd", k=5, use_cache=False)
    cloud = NodeCloud(MPI.COMM_SELF, points, volume, np.zeros(len(points), np.int64), 0, len(points))
    op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat)
    m = np.repeat(mat.rho * volume, 2)
    for mode in (0, 2, 4):
        integ = VelocityVerlet(op, quiet=True)
        phi = modes.phi[:, mode]
        integ.set_positions(points.ravel() + 1e-6 * h * phi / np.abs(phi).max())
        w = modes.omega[mode]
        period = 2 * np.pi / ((2 / integ.dt) * math.asin(w * integ.dt / 2))
        n_steps = int(3.3 * period / integ.dt)
        coord = np.empty(n_steps)
        for s in range(n_steps):
            integ.step()
            coord[s] = phi @ (m * (integ.y - points.ravel()))
        t = integ.dt * (1 + np.arange(n_steps))
        up = np.flatnonzero((coord[:-1] < 0) & (coord[1:] >= 0))
        crossings = t[up] - coord[up] * integ.dt / (coord[up + 1] - coord[up])
        measured = np.mean(np.diff(crossings))
        assert len(crossings) >= 3
        assert measured == pytest.approx(period, rel=3e-4), (mode, measured, period)


def test_pd_and_p1_modes_agree_on_a_disk():
    points, cells = ring_disk_mesh(1e-3, 6)
    mat = pmb(2, 1e-3 / 6)
    pd = grain_modes(points, cells, mat, "pd", k=6, use_cache=False)
    p1 = grain_modes(points, cells, mat, "p1", k=6, use_cache=False)
    # the same material (nu = 1/3); both discretizations are within a few percent of each other
    np.testing.assert_allclose(pd.omega, p1.omega, rtol=0.08)
    # lowest in-plane mode of a free disk: omega R / c_bar ~ 1.4-1.5 for nu = 1/3
    assert 1.2 < pd.omega[0] * 1e-3 / mat.wave_speed < 1.7


def test_cutoff_cache_and_errors(tmp_path):
    points, cells = box_mesh((6, 6), length=1e-3)
    mat = pmb(2, 1e-3 / 6)
    ref = grain_modes(points, cells, mat, "pd", k=10, cache_dir=tmp_path)
    files = list(tmp_path.glob("pd-*.npz"))
    assert len(files) == 1
    again = grain_modes(points, cells, mat, "pd", k=10, cache_dir=tmp_path)
    np.testing.assert_array_equal(again.phi, ref.phi)
    assert again.key == ref.key
    cut = 0.5 * (ref.omega[5] + ref.omega[6])
    by_cutoff = grain_modes(points, cells, mat, "pd", cutoff=cut, cache_dir=tmp_path)
    assert by_cutoff.k == 6
    np.testing.assert_allclose(by_cutoff.omega, ref.omega[:6], rtol=1e-8)
    assert len(list(tmp_path.glob("pd-*.npz"))) == 2
    loaded = ModeSet.load(files[0])
    np.testing.assert_array_equal(loaded.boundary, ref.boundary)
    with pytest.raises(ValueError, match="exactly one of k"):
        grain_modes(points, cells, mat, "pd", k=3, cutoff=1e6, use_cache=False)
    with pytest.raises(ValueError, match="below the lowest elastic frequency"):
        grain_modes(points, cells, mat, "pd", cutoff=1.0, use_cache=False)
    with pytest.raises(ValueError, match="exceeds the"):
        grain_modes(points, cells, mat, "pd", k=10_000, use_cache=False)
    with pytest.raises(ValueError, match="method"):
        grain_modes(points, cells, mat, "fem", k=3, use_cache=False)
    tiny = PMB(E=1e9, rho=1e3, delta=0.5e-3 / 6, dim=2)  # horizon below the spacing: no bonds
    with pytest.raises(ValueError, match="zero-energy modes"):
        grain_modes(points, cells, tiny, "pd", k=3, use_cache=False)


def test_modal_strain_is_the_linearized_bond_stretch():
    points, cells = ring_disk_mesh(1e-3, 5)
    mat = pmb(2, 1e-3 / 5)
    modes = grain_modes(points, cells, mat, "pd", k=4, use_cache=False)
    volume = lumped_volumes(points, cells)
    cloud = NodeCloud(MPI.COMM_SELF, points, volume, np.zeros(len(points), np.int64), 0, len(points))
    op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat)
    q = np.array([2e-8, -1e-8, 0.5e-8, 3e-8])
    errors = []
    for scale in (1.0, 0.5):
        exact = np.abs(op.stretch(points.ravel() + modes.phi @ (scale * q)))
        node = np.zeros(len(points))
        np.maximum.at(node, op.bonds.i, exact)
        np.maximum.at(node, op.bonds.j, exact)
        assert 1e-4 < exact.max() < 1e-2
        errors.append(np.abs(modes.nodal_strain(scale * q) - node).max() / node.max())
    # the estimate is the linearization: its error is second order in the amplitude
    assert errors[0] < 5e-3
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.1)


# --- the modal body ------------------------------------------------------------------------------
def modal_disk(dim: int, k: int = 6) -> ModeSet:
    if dim == 2:
        points, cells = ring_disk_mesh(1e-3, 4)
        mat = pmb(2, 1e-3 / 4)
    else:
        points, cells = box_mesh((3, 3, 3), length=1e-3)
        mat = pmb(3, 1e-3 / 3, m=2.0)
    return grain_modes(points, cells, mat, "pd", k=k, use_cache=False)


@pytest.mark.parametrize("dim", [2, 3])
def test_free_flight_conserves_energy_and_momentum(dim):
    modes = modal_disk(dim)
    ori = np.array([0.3]) if dim == 2 else np.array([[0.9, 0.1, 0.3, 0.2]])
    spin = np.array([2e3]) if dim == 2 else np.array([[1e3, 2e3, -5e2]])
    # a step of 3 rad of the highest mode: free modes are exact at any step
    s = ModalSystem([modes], [0], np.zeros((1, dim)), ori, velocity=np.full((1, dim), 0.1), omega=spin,
                    nodes="all", dt=3.0 / modes.omega.max())
    s.set_amplitudes(q=np.full((1, modes.k), 1e-9), qdot=np.full((1, modes.k), 1e-4))
    m = s.node_mass
    kin, ela = s.modal_energy()
    assert kin > 0 and ela > 0
    e0, p0, l0 = s.energy(), s.momentum().copy(), np.copy(s.angular_momentum())
    for _ in range(40):
        s.step(10)
        x, v = s.node_state()
        # the elastic motion moves neither the nodes' centre of mass nor their momentum
        np.testing.assert_allclose((m[:, None] * x).sum(axis=0) / m.sum(), s.rigid.x[0], rtol=0, atol=1e-15)
        np.testing.assert_allclose((m[:, None] * v).sum(axis=0), p0, rtol=1e-12, atol=1e-18)
    tol = 1e-12 if dim == 2 else 1e-8  # 3D: the rotor splitting keeps the energy to O(dt^2)
    assert s.energy() == pytest.approx(e0, rel=tol)
    np.testing.assert_allclose(s.angular_momentum(), l0, rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("zeta", [0.05, 1.0, 3.0])
def test_free_damped_modes_follow_the_exact_solution(zeta):
    """Under-, critically and over-damped: each mode is its exact damped oscillation, at a step of
    0.5 to 2.2 rad (central differences: unstable beyond 2 rad, damped or not)."""
    modes = modal_disk(2, k=3)
    w = modes.omega
    dt = 2.2 / w[-1]
    s = ModalSystem([modes], [0], np.zeros((1, 2)), np.zeros(1), zeta=zeta, dt=dt)
    q0 = np.array([1e-9, -2e-9, 3e-9])
    s.set_amplitudes(q=q0[None, :])
    s.step(37)
    t = 37 * dt
    if zeta == 1.0:  # repeated root: q = (q0 + q0 w t) e^{-w t}
        exact = (q0 + q0 * w * t) * np.exp(-w * t)
    else:  # q = (l2 e^{l1 t} - l1 e^{l2 t}) / (l2 - l1) q0, l1,2 the roots of l^2 + 2 zeta w l + w^2
        lam = np.array([np.roots([1.0, 2 * zeta * x, x * x]) for x in w])
        l1, l2 = lam[:, 0], lam[:, 1]
        exact = ((l2 * np.exp(l1 * t) - l1 * np.exp(l2 * t)) / (l2 - l1) * q0).real
    np.testing.assert_allclose(s.q[0], exact, rtol=1e-9, atol=1e-12 * np.abs(q0).max())
    assert s.rigid.kinetic_energy() == 0.0  # the modes carry no momentum


def pair_spring(k: float, rc: float, store: dict):
    """Conservative contact between the nodes of different grains: k (rc - r) along the pair."""

    def force(x, v, t):
        tree = cKDTree(x)
        pairs = tree.query_pairs(rc, output_type="ndarray")
        pairs = pairs[store["body"][pairs[:, 0]] != store["body"][pairs[:, 1]]]
        f = np.zeros_like(x)
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        r = np.linalg.norm(d, axis=1)
        fp = (k * (rc - r) / r)[:, None] * d
        np.add.at(f, pairs[:, 1], fp)
        np.add.at(f, pairs[:, 0], -fp)
        store["energy"] = 0.5 * k * float(((rc - r) ** 2).sum())
        return f

    return force


@pytest.mark.parametrize("mixed", [False, True])
def test_impact_of_two_modal_grains_conserves_energy_and_momentum(mixed):
    # mixed: the second grain is of another type (another mesh, 3 modes instead of 6)
    modes = [modal_disk(2, k=6)]
    if mixed:
        points, cells = ring_disk_mesh(1e-3, 3)
        modes.append(grain_modes(points, cells, pmb(2, 1e-3 / 3), "pd", k=3, use_cache=False))
    store = {"energy": 0.0}
    rc = 0.6e-3 / 4
    position = np.array([[0.0, 0.0], [2e-3 + 1.5 * rc, 0.2e-3]])
    s = ModalSystem(modes, [0, len(modes) - 1], position, np.array([0.0, 0.4]),
                    velocity=np.array([[0.2, 0.0], [-0.2, 0.0]]), dt=1e-9)
    store["body"] = s.node_body
    kp = 5e6
    s.set_force_fn(pair_spring(kp, rc, store))
    s.dt = 0.5 * s.contact_time_step(kp, 4)
    p0, l0 = s.momentum().copy(), s.angular_momentum()
    e0 = s.energy() + store["energy"]
    peak = 0.0
    for _ in range(300):
        s.step(5)
        peak = max(peak, store["energy"])
        np.testing.assert_allclose(s.momentum(), p0, rtol=0, atol=1e-14 * np.abs(p0).max() + 1e-18)
        assert s.angular_momentum() == pytest.approx(l0, rel=1e-10, abs=1e-20)
    assert peak > 0.05 * e0  # they did collide
    assert store["energy"] == 0.0  # and separated
    assert s.energy() == pytest.approx(e0, rel=2e-3)
    kin, ela = s.modal_energy()
    assert kin + ela > 1e-7 * e0  # the impact excited the modes (a soft, slow contact: a little)
    assert np.all(s.max_strain() > 0)


def test_a_mode_set_without_grains_is_left_out():
    """A rank may hold no grain of a type: the system steps the grains of the other type alone."""
    modes = modal_disk(2, k=4)
    for kernel in ("numpy", "numba"):
        configure(kernel)
        s = ModalSystem([modal_disk(2, k=3), modes], [1], np.zeros((1, 2)), np.zeros(1), dt=1e-8,
                        force_fn=lambda x, v, t: np.full_like(x, 1e-3))
        s.step(5)
        assert s.n == int(modes.boundary.sum()) and np.abs(s.q[0, :4]).max() > 0
    configure(None)


def test_compiled_and_numpy_steps_agree():
    """The 2D numba loops (node states, loads, modal forces) against the numpy path: a collision of
    two grains of two types (k = 6 and 3, zero-padded) with rotation, to rounding."""
    points, cells = ring_disk_mesh(1e-3, 3)
    modes = [modal_disk(2, k=6), grain_modes(points, cells, pmb(2, 1e-3 / 3), "pd", k=3, use_cache=False)]
    rc = 0.6e-3 / 4
    states = []
    for kernel in ("numpy", "numba"):
        configure(kernel)
        store = {"energy": 0.0}
        s = ModalSystem(modes, [0, 1], np.array([[0.0, 0.0], [2e-3 + 0.5 * rc, 0.2e-3]]), np.array([0.0, 0.4]),
                        velocity=np.array([[0.2, 0.0], [-0.2, 0.0]]), omega=np.array([300.0, -200.0]), dt=1e-9,
                        gravity=[0.0, -9.81])
        store["body"] = s.node_body
        s.set_force_fn(pair_spring(5e6, rc, store))
        s.dt = 0.5 * s.contact_time_step(5e6, 4)
        peak = 0.0
        for _ in range(30):
            s.step(10)
            peak = max(peak, store["energy"])
        assert np.abs(s.q).max() > 0 and peak > 0  # they touched: deformed
        states.append((s.state(), *s.node_state()))
    configure(None)
    for a, b in zip(*states):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(a).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_checkpoint_restore_continues_bit_for_bit(dim):
    modes = modal_disk(dim, k=4)
    rc = 0.3e-3
    store = {"energy": 0.0}
    reach = 2e-3 if dim == 2 else 1e-3  # disk radius 1 mm / cube side 1 mm
    position = np.array([[0.0] * dim, [reach + 0.8 * rc] + [0.3e-3] * (dim - 1)])
    ori = np.array([0.0, 0.5]) if dim == 2 else np.array([[1.0, 0, 0, 0], [0.9, 0.1, 0.3, 0.2]])
    velocity = np.zeros((2, dim))
    velocity[:, 0] = [0.2, -0.2]

    def make() -> ModalSystem:
        s = ModalSystem([modes], [0, 0], position, ori, velocity=velocity, zeta=0.02, gravity=[0.0, -9.81, 0.0][:dim],
                        dt=1e-9)
        store["body"] = s.node_body
        s.set_force_fn(pair_spring(5e6, rc, store))
        s.dt = 0.5 * s.contact_time_step(5e6, 4)
        return s

    a = make()
    a.step(200)
    saved, t, steps = a.state(), a.t, a.steps
    a.step(200)
    b = make()
    b.restore(saved, t, steps)
    b.step(200)
    assert a.grain_energy()[1].min() > 0  # the contact made both grains ring
    np.testing.assert_array_equal(a.state(), b.state())
    assert (a.t, a.steps) == (b.t, b.steps)
    rigid, modal = a.grain_energy()
    assert rigid.sum() + modal.sum() == pytest.approx(a.energy(), rel=1e-14)
    with pytest.raises(ValueError, match="state rows of shape"):
        b.restore(saved[:, :-1], t, steps)


@pytest.mark.parametrize("k_pair", [1e8, 1e9, 1e10])
def test_contact_step_is_the_stability_limit_of_the_grain_on_contact_springs(k_pair):
    """The spectral radius of the step map is 1 (bounded) at every step up to the contact bound
    and above 1 (growth) just beyond: springs whose bound turns the highest mode by 3 rad (near
    the impulse method's resonance at pi), 1.9 rad and 0.7 rad (the full modal compliance)."""
    modes = modal_disk(2, k=8)
    s = ModalSystem([modes], [0], np.zeros((1, 2)), np.zeros(1), dt=1e-9)
    bound = contact_step(k_pair, lambda h: contact_inverse_mass(modes, s._bodies[0], h))
    rigid = 2.0 / np.sqrt(k_pair * (1 / s.rigid.mass[0] + (s._X**2).sum(axis=1).max() / s.rigid.inertia[0]))
    full = 2.0 / np.sqrt(k_pair * contact_inverse_mass(modes, s._bodies[0]))
    assert bound <= min(rigid, full) * (1 + 1e-12) and bound * modes.omega.max() < np.pi

    def radius(h):
        return max(np.abs(np.linalg.eigvals(spring_step_map(s, i, k_pair, h))).max() for i in range(s.n))

    for f in np.linspace(0.05, 1.0, 12):
        assert radius(f * bound) < 1 + 1e-6, f  # 1 up to the rounding of the free rotation's Jordan block
    assert radius(1.05 * bound) > 1.05
    # the system's step: that bound, or the step that turns the highest mode by MAX_PHASE
    assert s.contact_time_step(k_pair, 1) == pytest.approx(min(bound, MAX_PHASE / modes.omega.max()), rel=1e-12)


def test_a_step_turning_a_mode_by_pi_has_no_inverse_mass_bound():
    """At h omega >= pi a mode's compliance weight is infinite: the contact node's inverse mass is
    inf (the step search then shortens h), never a failed eigenvalue problem."""
    modes = modal_disk(2, k=8)
    s = ModalSystem([modes], [0], np.zeros((1, 2)), np.zeros(1), dt=1e-9)
    finite = contact_inverse_mass(modes, s._bodies[0], 0.5 * np.pi / modes.omega.max())
    assert np.isfinite(finite) and finite > contact_inverse_mass(modes, s._bodies[0], 0.0)
    assert contact_inverse_mass(modes, s._bodies[0], 1.01 * np.pi / modes.omega.max()) == np.inf
