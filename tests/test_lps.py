"""Physics tests of the state-based linear peridynamic solid (LPS, PeriDEM's PDState): constants,
objectivity, momentum, energy-force consistency, elasticity (E, nu, K), explicit stepping and
rank-count independence (the last under ``mpirun -n 2 ... -m mpi``)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perifem.mesh.nodes import NodeCloud
from perifem.pd import EnergyHistory, LPS, StateOperator, VelocityVerlet, sharp_time_step
from perifem.pd.verification import box_body, interior_modulus, plate_modulus, rotation_matrix, uniaxial

K, G, RHO = 1e9, 0.5e9, 1e3  # nu = 2/7 (not the bond-based 1/4 or 1/3)
H = 1e-3


def factory(influence: str = "linear", plane: str = "stress", Gc: float | None = None,
            convention: str = "continuum"):
    def make(cloud: NodeCloud, bonds) -> StateOperator:
        return StateOperator(cloud, bonds, LPS(K, G, RHO, bonds.delta, cloud.dim, Gc=Gc,
                                               influence=influence, plane=plane,
                                               convention=convention))
    return make


def body(dim: int, n: int, m: float, **kw) -> tuple[NodeCloud, StateOperator]:
    return box_body(dim, n, m, 0.0, RHO, H, factory=factory(**kw))




def test_constants():
    """3D E, nu; 2D plane stress keeps the 3D E, nu; plane strain gives E/(1-nu^2), nu/(1-nu);
    force-state coefficients 3K/15G (3D), 2K_2/8G (2D); critical stretch of the equal-K PMB."""
    m3 = LPS(K, G, RHO, 3e-3, 3, Gc=10.0)
    E3, nu3 = 9 * K * G / (3 * K + G), (3 * K - 2 * G) / (2 * (3 * K + G))
    assert (m3.E, m3.nu) == pytest.approx((E3, nu3), rel=1e-14)
    assert m3.dilatation_coefficient == pytest.approx(3 * K - 5 * G, rel=1e-14)
    stress = LPS(K, G, RHO, 3e-3, 2)
    assert (stress.E, stress.nu) == pytest.approx((E3, nu3), rel=1e-14)
    assert stress.shear_coefficient == 8 * G
    strain = LPS(K, G, RHO, 3e-3, 2, plane="strain")
    assert strain.bulk == pytest.approx(K + G / 3, rel=1e-14)
    assert (strain.E, strain.nu) == pytest.approx((E3 / (1 - nu3**2), nu3 / (1 - nu3)), rel=1e-14)
    assert m3.equivalent_pmb.K == pytest.approx(K, rel=1e-14)
    assert stress.equivalent_pmb.K == pytest.approx(stress.bulk, rel=1e-14)
    assert m3.s0 == m3.equivalent_pmb.s0 and m3.equivalent_pmb.influence == "conical"
    peridem = LPS(K, G, RHO, 3e-3, 2, Gc=10.0, convention="peridem")
    assert (peridem.bulk, peridem.shear_coefficient) == (2.25 * K, 15 * G)
    assert peridem.dilatation_coefficient == pytest.approx(1.5 * (3 * K - 5 * G), rel=1e-14)
    d = (3 * G + 0.75**4 * (K - 5 * G / 3)) * 3e-3
    assert peridem.s0 == pytest.approx(math.sqrt(10.0 / d), rel=1e-14)
    quarter = LPS(2.16e7, 1.296e7, RHO, 6e-4, 2, convention="peridem")  # twop_circ: nu = 1/4
    assert quarter.E == pytest.approx(2 * LPS(2.16e7, 1.296e7, RHO, 6e-4, 3).E, rel=1e-14)
    with pytest.raises(ValueError, match="influence"):
        LPS(K, G, RHO, 3e-3, 2, influence="gaussian")


@pytest.mark.parametrize("dim", [2, 3])
def test_objectivity_and_momentum(dim):
    """A large rigid rotation plus translation gives zero force (round-off) and breaks no bond;
    a general deformation gives forces that sum to zero and (2D) no net torque."""
    cloud, op = body(dim, 9 if dim == 2 else 6, 3.0, Gc=1e-3)
    Q = rotation_matrix(dim, 2.1)
    f = op.forces(cloud.x @ Q.T + 0.7).reshape(-1, dim).copy()
    assert op.n_broken == 0
    scale = np.abs(op.forces(uniaxial(cloud.x, 1e-4, 0.0), break_bonds=False)).max()
    assert np.abs(f).max() < 1e-6 * scale
    rng = np.random.default_rng(1)
    y = cloud.x @ Q.T + 1e-5 * rng.standard_normal(cloud.x.shape)
    f = op.forces(y, break_bonds=False).reshape(-1, dim)
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max() * len(f)
    if dim == 2:
        torque = np.sum(y[:, 0] * f[:, 1] - y[:, 1] * f[:, 0])
        assert abs(torque) < 1e-12 * np.abs(f).max() * len(f) * np.abs(y).max()


@pytest.mark.parametrize("dim,convention", [(2, "continuum"), (2, "peridem"), (3, "continuum")])
def test_forces_are_minus_energy_gradient(dim, convention):
    """F = -dE/dy: a central difference of the total energy along a random direction, about a
    random deformed state, matches F . v (free surfaces included)."""
    cloud, op = body(dim, 8 if dim == 2 else 5, 3.0, convention=convention)
    rng = np.random.default_rng(2)
    y = (cloud.x @ rotation_matrix(dim, 0.3).T + 1e-5 * rng.standard_normal(cloud.x.shape)).ravel()
    v = rng.standard_normal(y.shape)
    step = 1e-8
    slope = (op.elastic_energy(y + step * v) - op.elastic_energy(y - step * v)) / (2 * step)
    assert -op.forces(y) @ v == pytest.approx(slope, rel=1e-5)


def test_isotropic_expansion_gives_bulk_modulus():
    """Isotropic strain eps: W = k' (d eps)^2 / 2 at every node (the discrete weighted volume
    makes the dilatation exact, free surfaces included): 3D K, 2D the in-plane K_2."""
    eps = 1e-6
    for dim, plane in ((2, "stress"), (2, "strain"), (3, "stress")):
        cloud, op = body(dim, 8 if dim == 2 else 5, 3.0, plane=plane)
        W = op.energy_density(cloud.x * (1 + eps))
        bulk = K if dim == 3 else op.material.bulk
        assert W == pytest.approx(np.full(len(W), 0.5 * bulk * (dim * eps) ** 2), rel=1e-8)


@pytest.mark.parametrize("dim,m,influence,plane,convention", [
    (2, 4.0, "linear", "stress", "continuum"), (2, 4.0, "linear", "strain", "continuum"),
    (2, 4.0, "constant", "stress", "continuum"), (2, 4.0, "linear", "stress", "peridem"),
    pytest.param(3, 4.0, "linear", "stress", "continuum", marks=pytest.mark.slow)])
def test_uniaxial_stress_recovers_E_and_nu(dim, m, influence, plane, convention):
    """Uniaxial stress in the bulk recovers the model's E and nu (nu = 2/7 here; 2/5 in plane
    strain; PeriDEM's 2D: E_2 = 4 k' G_2/(k' + G_2) with k' = 9K/4, G_2 = 15G/8) within 3%:
    unlike PMB, LPS honours both moduli."""
    fac = factory(influence, plane, convention=convention)
    modulus, nu = interior_modulus(dim, m, 0.0, RHO, factory=fac)
    mat = LPS(K, G, RHO, m * H, dim, influence=influence, plane=plane, convention=convention)
    assert modulus == pytest.approx(mat.E, rel=0.03)
    assert nu == pytest.approx(mat.nu, rel=0.03)


def test_uniaxial_plate_converges_at_fixed_ratio():
    """Whole free plates (2D, delta = 4h): the surface error of E shrinks with h (measured
    1.9%, 0.64%, 0.04%) and the finest is within 1% (no surface correction is applied)."""
    mat_E = LPS(K, G, RHO, 1.0, 2).E
    errors = [abs(plate_modulus(2, n, 4.0, 0.0, RHO, factory=factory()) / mat_E - 1) for n in (12, 24, 48)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.01


def test_velocity_verlet_is_stable_at_default_dt():
    """The default dt (0.8 of the Silling-Askari analogue) is below the sharp limit; 2000
    undamped steps from smooth data keep the total energy within Verlet's O(dt^2) band (2%,
    measured 1.5%, 0.4% at half the step) with a fitted trend < 1e-3, exchanging energy."""
    cloud, op = body(2, 10, 3.0)
    hist = EnergyHistory()
    integ = VelocityVerlet(op, quiet=True, history=hist, history_every=10)
    assert integ.dt < sharp_time_step(op)[0]
    X = cloud.x / 10e-3
    v = 0.01 * np.column_stack([np.sin(np.pi * X[:, 0]) * np.cos(np.pi * X[:, 1]),
                                np.cos(2 * np.pi * X[:, 0]) * np.sin(np.pi * X[:, 1])])
    integ.set_velocity(v - v.mean(axis=0))
    integ.run(2000)
    total = hist.column("total")
    assert np.abs(total / total[0] - 1).max() < 0.02
    assert hist.relative_drift() < 1e-3
    assert hist.column("elastic").max() > 0.2 * total[0]  # energy really is exchanged


