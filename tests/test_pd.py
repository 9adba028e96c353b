"""Physics tests of the bond-based PMB model: constants, invariance, elasticity, waves, energy,
stability limits, fracture, bond filtering (serial; the rank-count test is in test_pd_mpi.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from mpi4py import MPI

from perifem.mesh.nodes import NodeCloud, lattice
from perifem.pd import (BlowUpError, BondOperator, EnergyHistory, PMB, VelocityVerlet, find_bonds,
                        polygon_segment_filter, sharp_time_step)
from perifem.pd.verification import (box_body, interior_modulus, plate_modulus, rotation_matrix, strip_wave_speed,
                                     uniaxial)
from perifem.shapes import get_family

SELF = MPI.COMM_SELF
E, RHO = 1e9, 1e3


def body(dim: int, n: int, m: float, h: float = 1e-3, Gc: float | None = None,
         influence: str = "constant", correction: bool = True, segment_filter=None):
    """Box lattice of n^dim nodes, horizon m h, with its operator (E, RHO of this module)."""
    return box_body(dim, n, m, E, RHO, h, Gc, influence, correction, segment_filter)




# --- material constants ------------------------------------------------------------------------
def test_constants_match_design_formulas():
    for dim, nu in ((2, 1 / 3), (3, 0.25)):
        mat = PMB(E=E, rho=RHO, delta=3e-3, dim=dim, Gc=10.0)
        assert mat.nu == pytest.approx(nu)
        d = mat.delta
        if dim == 3:
            assert mat.c == pytest.approx(18 * mat.K / (math.pi * d**4), rel=1e-14)
            assert mat.s0 == pytest.approx(math.sqrt(5 * 10.0 / (9 * mat.K * d)), rel=1e-14)
        else:
            assert mat.c == pytest.approx(9 * E / (math.pi * d**3), rel=1e-14)
            assert mat.s0 == pytest.approx(math.sqrt(4 * math.pi * 10.0 / (9 * E * d)), rel=1e-14)
        conical = PMB(E=E, rho=RHO, delta=d, dim=dim, influence="conical")
        assert conical.c == pytest.approx((4 if dim == 2 else 5) * mat.c, rel=1e-14)


@pytest.mark.parametrize("influence", ["constant", "conical"])
def test_micromodulus_and_critical_stretch_numerically(influence):
    """Lattice sums at a large horizon ratio (no correction) reproduce W = 3E s^2/2 for an
    isotropic stretch (2D plane stress, nu = 1/3) and the energy Gc of breaking a plane."""
    h, m = 1e-3, 12.0
    mat = PMB(E=E, rho=RHO, delta=m * h, dim=2, Gc=5.0, influence=influence)
    ring = np.arange(-m - 1, m + 2) * h
    xi = np.stack(np.meshgrid(ring, ring), -1).reshape(-1, 2)
    r = np.linalg.norm(xi, axis=1)
    beta = np.clip((mat.delta + h / 2 - r) / h, 0, 1) * (r > 0)
    s = 1e-4
    w = 0.5 * mat.c * mat.J(r) * s**2 * r  # pair energy per volume^2
    W = 0.5 * np.sum(w * beta * h**2)
    assert W == pytest.approx(2 * mat.K * s**2, rel=0.01)
    assert 2 * mat.K == pytest.approx(1.5 * E)
    # fracture: bonds from nodes at heights z = (k + 1/2) h below a plane to any partner above
    z = (np.arange(int(m) + 1) + 0.5) * h
    g = 0.0
    for zk in z:  # a few rows of sources, each a vectorized sum over partners
        cross = (xi[:, 1] > zk) & (beta > 0)
        g += h * np.sum(0.5 * mat.c * mat.J(r[cross]) * mat.s0**2 * r[cross] * beta[cross] * h**2)
    assert g == pytest.approx(mat.Gc, rel=0.02)


# --- invariance and conservation ---------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_objectivity_and_momentum(dim):
    """A large rigid rotation plus translation gives zero bond force (round-off) and breaks no
    bond; a general deformation gives forces that sum to zero (momentum) and no net torque."""
    cloud, op = body(dim, 9 if dim == 2 else 6, 3.0, Gc=1e-3)
    Q = rotation_matrix(dim, 2.1)
    t = np.full(dim, 0.7)  # 700 h
    f = op.forces(cloud.x @ Q.T + t).reshape(-1, dim).copy()
    assert op.n_broken == 0
    scale = np.abs(op.forces(uniaxial(cloud.x, 1e-4, 0.0), break_bonds=False)).max()
    assert np.abs(f).max() < 1e-6 * scale  # vs a 1e-4 strain; round-off ~ 1e-16 |t| / h = 1e-13
    rng = np.random.default_rng(1)
    y = cloud.x @ Q.T + 1e-5 * rng.standard_normal(cloud.x.shape)
    f = op.forces(y).reshape(-1, dim)
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max() * len(f)
    if dim == 2:
        torque = np.sum(y[:, 0] * f[:, 1] - y[:, 1] * f[:, 0])
        assert abs(torque) < 1e-12 * np.abs(f).max() * len(f) * np.abs(y).max()


def test_rigid_motion_breaks_no_bond():
    """A brittle grain flying and spinning by 90 degrees keeps every bond: the centripetal strain
    rho omega^2 R^2 / E ~ 2.5e-5 (doubled by the sudden start) stays below s0 ~ 1.5e-4."""
    cloud, op = body(2, 10, 3.0, Gc=0.05)
    assert 1e-4 < op.material.s0 < 2e-4
    integ = VelocityVerlet(op, quiet=True)
    xc = cloud.x - cloud.x.mean(axis=0)
    omega = 1000.0
    integ.set_velocity(np.array([30.0, -12.0]) + omega * np.column_stack([-xc[:, 1], xc[:, 0]]))
    integ.run(int(math.pi / 2 / omega / integ.dt) + 1)
    assert op.n_broken == 0
    y = integ.y.reshape(-1, 2)
    d = y - y.mean(axis=0)
    angle = np.arctan2(np.cross(xc, d).sum(), np.einsum("ij,ij->", xc, d))
    assert angle == pytest.approx(math.pi / 2, rel=0.02)


# --- elasticity --------------------------------------------------------------------------------
@pytest.mark.parametrize("dim,m,influence", [(2, 4.0, "constant"), (2, 4.0, "conical"),
                                             (3, 3.0, "constant")])
def test_uniaxial_stress_recovers_E_and_nu(dim, m, influence):
    """The bulk recovers the model's own E within 3% and its fixed nu (1/3 in 2D plane stress,
    1/4 in 3D) within 3%."""
    modulus, nu = interior_modulus(dim, m, E, RHO, influence)
    assert modulus == pytest.approx(E, rel=0.03)
    assert nu == pytest.approx(1 / 3 if dim == 2 else 0.25, rel=0.03)


@pytest.mark.parametrize("dim,m,sizes", [(2, 4.0, (12, 24, 48)), (3, 3.0, (6, 9, 12))])
def test_uniaxial_plate_converges_at_fixed_ratio(dim, m, sizes):
    """At fixed delta/h the free-surface layer shrinks with h: the plate's E error decreases
    towards the bulk value, and the finest plate is within 3% (2D) / 6% (3D, coarse) of E."""
    errors = [abs(plate_modulus(dim, n, m, E, RHO) / E - 1) for n in sizes]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < (0.03 if dim == 2 else 0.06)


# --- waves and energy --------------------------------------------------------------------------
def test_wave_speed_in_strip():
    """A right-going smooth pulse (length 40 delta) in a free strip 8 delta wide travels at the
    bar speed sqrt(E/rho) within 5%: peak-centroid positions fitted over time."""
    speed, c = strip_wave_speed(E, RHO)
    assert speed == pytest.approx(c, rel=0.05)


def smooth_velocity(x: np.ndarray, size: float, amplitude: float) -> np.ndarray:
    X = x / size
    v = np.column_stack([np.sin(np.pi * X[:, 0]) * np.cos(np.pi * X[:, 1]),
                         np.cos(2 * np.pi * X[:, 0]) * np.sin(np.pi * X[:, 1])])
    return amplitude * (v - v.mean(axis=0))


def test_energy_trend_without_damping(tmp_path):
    """10^4 undamped steps from smooth data: the fitted trend of total energy drifts < 1e-4
    relative; the CSV history has the columns and the recorded rows."""
    cloud, op = body(2, 12, 3.0)
    hist = EnergyHistory()
    integ = VelocityVerlet(op, quiet=True, history=hist, history_every=10)
    integ.set_velocity(smooth_velocity(cloud.x, 12e-3, 0.01))
    integ.run(10_000)
    assert hist.relative_drift() < 1e-4
    kinetic, elastic = hist.column("kinetic"), hist.column("elastic")
    assert elastic.max() > 0.2 * kinetic.max()  # energy really is exchanged
    path = tmp_path / "energy.csv"
    hist.write_csv(path, SELF)
    lines = path.read_text().splitlines()
    assert lines[0] == "step,time,kinetic,elastic,total,broken_bonds"
    assert len(lines) == len(hist.rows) + 1 == 1002


def test_damping_removes_energy():
    cloud, op = body(2, 8, 3.0)
    integ = VelocityVerlet(op, quiet=True, damping=2e4)
    integ.set_velocity(smooth_velocity(cloud.x, 8e-3, 0.01))
    e0 = integ.kinetic_energy()
    integ.run(2000)  # 2000 dt * 2e4 / s ~ 30 e-folds of the velocity
    assert integ.kinetic_energy() + integ.elastic_energy() < 1e-12 * e0


def test_time_step_limits_refusal_and_blow_up():
    """The sharp limit is sharp (stable at 0.95x, unstable at 1.1x); 2.5x is refused with the
    limit in the message, and when forced the blow-up is caught with the last good state."""
    cloud, op = body(2, 10, 3.0)
    dt_sharp, lam = sharp_time_step(op)
    integ = VelocityVerlet(op, quiet=True)
    assert integ.dt < integ.dt_silling_askari <= dt_sharp  # Silling-Askari is sufficient
    v = smooth_velocity(cloud.x, 10e-3, 0.01)
    stable = VelocityVerlet(op, dt=0.95 * dt_sharp, quiet=True)
    stable.set_velocity(v)
    stable.run(3000)
    unstable = VelocityVerlet(op, dt=1.1 * dt_sharp, force=True, quiet=True)
    unstable.set_velocity(v)
    with pytest.raises(BlowUpError):
        unstable.run(3000)
    with pytest.raises(ValueError, match=f"sharp stability limit {dt_sharp:.6g} s"):
        VelocityVerlet(op, dt=2.5 * dt_sharp)
    forced = VelocityVerlet(op, dt=2.5 * dt_sharp, force=True, quiet=True, check_every=5)
    forced.set_velocity(v)
    with pytest.raises(BlowUpError, match="blow-up at step") as info:
        forced.run(1000)
    good = info.value.state
    assert good is forced.last_good and good.step < forced.step_count <= 100
    assert np.all(np.isfinite(good.y)) and np.all(np.isfinite(good.v))


def test_non_finite_state_is_reported():
    cloud, op = body(2, 6, 2.0)
    integ = VelocityVerlet(op, quiet=True)
    integ.run(5)
    v = np.zeros(cloud.n * 2)
    v[7] = np.nan
    integ.v[:] = v
    with pytest.raises(BlowUpError, match="non-finite energy") as info:
        integ.run(20)
    assert info.value.state.step == 5 and np.all(np.isfinite(info.value.state.v))


# --- fracture and bond filter ------------------------------------------------------------------
def test_notched_plate_breaks_from_notch_tip():
    """Mode-I tension of a plate with a slit from the left edge to its centre: the first broken
    bonds are at the notch tip, and the crack then runs straight to the far edge."""
    h, n, m = 1e-3, 40, 3.0
    L, delta = n * h, m * h
    tip = np.array([L / 2, L / 2])
    slit = shapely.box(-1.0, L / 2 - 1e-3 * h, L / 2, L / 2 + 1e-3 * h)
    plate = shapely.box(0, 0, L, L).difference(slit)
    cloud, op = body(2, n, m, h=h, Gc=2.0, segment_filter=polygon_segment_filter([plate]))
    integ = VelocityVerlet(op, quiet=True)
    y0 = cloud.x[:, 1]
    v0, ramp = 0.05, 100e-6
    integ.prescribe(2 * np.flatnonzero(y0 > L - delta) + 1, lambda t: v0 * min(t / ramp, 1.0))
    integ.prescribe(2 * np.flatnonzero(y0 < delta) + 1, lambda t: -v0 * min(t / ramp, 1.0))
    first = None
    for _ in range(40):
        integ.run(25)
        damage = op.damage()
        if first is None and op.n_broken:
            first = damage.copy()
        if first is not None and cloud.x[damage > 0.3, 0].max(initial=0) > 0.9 * L:
            break
    assert first is not None
    hit = cloud.x[first > 0]
    assert np.linalg.norm(hit - tip, axis=1).max() < 2.1 * delta
    cracked = cloud.x[damage > 0.3]
    assert cracked[:, 0].max() > 0.9 * L  # ran through
    assert np.abs(cracked[:, 1] - L / 2).max() < delta  # straight, from the tip's line
    assert cracked[:, 0].min() >= L / 2 - delta  # nothing broke behind the tip


def test_pacman_has_no_bond_across_its_mouth():
    """Lattice on a 60-degree pacman: without the filter some bonds cross the mouth; with it
    none does, and bonds in the body are kept (the filter only drops leaving segments)."""
    poly = get_family("pacman").make({"mouth": "60deg"})
    h = 0.05
    cloud = lattice(SELF, (-1.0, -1.0), (1.0, 1.0), h)
    inside = shapely.contains_xy(poly, cloud.x[:, 0], cloud.x[:, 1])
    x = cloud.x[inside]
    grain = NodeCloud(SELF, x, np.full(len(x), h * h), np.zeros(len(x), int), 0, len(x))
    delta = 3 * h
    lines = lambda b: shapely.linestrings(np.stack([x[b.i], x[b.j]], axis=1))  # noqa: E731
    mouth = shapely.Polygon([(0, 0), (2, 2 * math.tan(math.pi / 6)), (2, -2 * math.tan(math.pi / 6))])
    plain = find_bonds(grain, delta)
    filtered = find_bonds(grain, delta, segment_filter=polygon_segment_filter({0: poly}))
    assert np.count_nonzero(shapely.intersects(mouth, lines(plain))) > 10
    crossing = shapely.intersects(mouth.buffer(-1e-9), lines(filtered))
    assert not crossing.any()
    far = np.linalg.norm(x, axis=1) < 0.5  # deep in the body, away from the mouth apex region
    far_pairs = lambda b: np.count_nonzero(far[b.i] & far[b.j] & (x[b.i, 0] < -0.2))  # noqa: E731
    assert far_pairs(filtered) == far_pairs(plain) > 0
    op = BondOperator(grain, filtered, PMB(E=E, rho=RHO, delta=delta, dim=2))
    assert np.all(op.damage() == 0)


def test_damage_counts_broken_volume():
    """Breaking every bond of one node gives it damage 1; its partners lose V_i of their sum."""
    cloud, op = body(2, 7, 2.0)
    centre = 24
    mu = ~((op.bonds.i == centre) | (op.bonds.j == centre))
    op.set_mask(mu)
    d = op.damage()
    assert d[centre] == pytest.approx(1.0)
    partner = op.bonds.j[op.bonds.i == centre][0]
    incident = (op.bonds.i == partner) | (op.bonds.j == partner)
    other = np.where(op.bonds.i[incident] == partner, op.bonds.vol_j[incident], op.bonds.vol_i[incident])
    assert d[partner] == pytest.approx(op.cloud.volume[centre] / other.sum())
    assert op.n_broken == np.count_nonzero(~mu)


def test_kernels_agree_bitwise():
    """The fused (numba) and chunked numpy kernels perform the same floating-point operations."""
    from perifem.pd.kernels import _numba_kernel, numpy_kernel
    fused = _numba_kernel()
    if fused is None:
        pytest.skip("numba not importable")
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        nb = 20_000  # > one numpy chunk
        eta = rng.standard_normal((nb, dim))
        kmu, kmu_r0 = rng.random(nb), rng.random(nb)
        rc2 = np.where(rng.random(nb) < 0.01, 0.0, np.inf)
        out = [eta.copy(), eta.copy()]
        flags = [np.zeros(nb, bool), np.zeros(nb, bool)]
        counts = [k(o, kmu, kmu_r0, rc2, True, f) for k, o, f in zip((numpy_kernel, fused), out, flags)]
        assert counts[0] == counts[1] == np.count_nonzero(rc2 == 0) > 0
        assert np.array_equal(flags[0], rc2 == 0) and np.array_equal(flags[1], rc2 == 0)
        assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize("dim", [2, 3])
def test_fused_pass_equals_matrix_products_bitwise(dim):
    """The one-pass force evaluation over local bonds performs the products' operations: the same
    forces, broken bonds and damage, bit for bit, over two calls (no bond counted twice)."""
    from perifem.pd.kernels import local_force_kernel
    if local_force_kernel() is None:
        pytest.skip("numba not importable")
    upper = (9e-3, 7e-3) if dim == 2 else (6e-3, 5e-3, 4e-3)
    results = []
    for fused in (True, False):
        cloud = lattice(SELF, (0.0,) * dim, upper, 1e-3)
        mat = PMB(E=E, rho=RHO, delta=3e-3, dim=dim, Gc=0.5)
        op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat, fused=fused)
        assert op.fused is fused
        X = cloud.x / 1e-3
        calls = []
        for amplitude in (3e-5, 6e-5):  # each breaks more bonds
            y = cloud.x + amplitude * np.sin(1.3 * X + X[:, ::-1])
            calls.append((op.forces(y).copy(), op.mu.copy(), op.n_broken, op.damage()))
        results.append(calls)
    for (f1, mu1, n1, d1), (f0, mu0, n0, d0) in zip(*results):
        assert np.abs(f0).max() > 0
        assert np.array_equal(f1, f0) and np.array_equal(mu1, mu0) and np.array_equal(d1, d0)
        assert n1 == n0 == np.count_nonzero(~mu0)
    assert 0 < results[0][0][2] < results[0][1][2]


def test_matrix_storages_agree_bitwise():
    """B stored as MAIJ over the scalar pair matrix or as explicit block AIJ: same forces."""
    forces = []
    for storage in ("maij", "aij"):
        cloud = lattice(SELF, (0.0, 0.0, 0.0), (5e-3, 4e-3, 4e-3), 1e-3)
        mat = PMB(E=E, rho=RHO, delta=2e-3, dim=3)
        op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat, matrix=storage)
        y = cloud.x + 1e-6 * np.sin(cloud.x / 1e-3)
        forces.append(op.forces(y).copy())
    assert np.abs(forces[0]).max() > 0
    assert np.array_equal(forces[0], forces[1])
