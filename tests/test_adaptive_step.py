"""time.adaptive: the critical-step bound of rigid grains, and rigid runs with the adaptive step.

The bound (perifem.rigid.critical_step) is checked against the largest eigenvalue of the
assembled system (every body's dofs, every spring) for two bodies, a wall and random piles; the
runs (perifem.solver.adaptive_step) against the same validation scenes at the fixed step.
"""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import VALIDATION, build_scene, scene_data
from mpi4py import MPI

from perifem.rigid.critical_step import ContactEnds, critical_step, inverse_effective_mass, normal_inverse_mass
from perifem.scene.load import SceneError, load_scene
from perifem.solver.run import run_scene
from perifem.solver.time_step import choose_time_step


# --- the bound ----------------------------------------------------------------------------------
def _g(r: np.ndarray) -> np.ndarray:
    """G(r) of a 2D body: point displacement per (x, y, theta)."""
    return np.array([[1.0, 0.0, -r[1]], [0.0, 1.0, r[0]]])


def _exact_omega(mass, inertia, springs) -> float:
    """sqrt(max eig M^-1 K) of 2D bodies joined by isotropic springs (a, ra, b, rb, k); b = -1: a wall."""
    n = len(mass)
    K = np.zeros((3 * n, 3 * n))
    for a, ra, b, rb, k in springs:
        J = np.zeros((2, 3 * n))
        J[:, 3 * a:3 * a + 3] = _g(ra)
        if b >= 0:
            J[:, 3 * b:3 * b + 3] = -_g(rb)
        K += k * J.T @ J
    s = 1.0 / np.sqrt(np.column_stack([mass, mass, inertia]).ravel())
    return math.sqrt(np.linalg.eigvalsh(s[:, None] * K * s[None, :]).max())


def _ends(mass, inertia, springs) -> ContactEnds:
    parts = []
    for a, ra, b, rb, k in springs:
        wa = inverse_effective_mass(mass[[a]], inertia[[a]], ra[None])
        wb = inverse_effective_mass(mass[[b]], inertia[[b]], rb[None]) if b >= 0 else np.zeros(1)
        parts.append(ContactEnds(np.array([a]), ra[None], np.array([k]), np.zeros(1), wa, wb))
        if b >= 0:
            parts.append(ContactEnds(np.array([b]), rb[None], np.array([k]), np.zeros(1), wb, wa))
    return ContactEnds.concatenate(parts)


def test_one_contact_between_two_bodies_is_exact():
    """omega^2 = k (w_a + w_b): the spring over the effective mass of both grains at the contact
    (exact for an isotropic spring when the two levers are parallel)."""
    mass, inertia = np.array([2.0, 3.0]), np.array([0.5, 0.7])
    springs = [(0, np.array([0.3, 0.4]), 1, np.array([-0.15, -0.2]), 50.0)]
    limit, omega = critical_step(mass, inertia, _ends(mass, inertia, springs))
    w = 1 / 2.0 + 0.25 / 0.5 + 1 / 3.0 + 0.0625 / 0.7
    assert omega == pytest.approx([math.sqrt(50.0 * w)] * 2, rel=1e-12)
    assert omega[0] == pytest.approx(_exact_omega(mass, inertia, springs), rel=1e-12)
    assert limit == pytest.approx(2.0 / omega, rel=1e-12)  # undamped: the central-difference 2/omega


def test_grain_on_a_wall_at_two_points_is_exact():
    mass, inertia = np.array([2.0]), np.array([0.5])
    springs = [(0, np.array([0.4, -0.3]), -1, None, 10.0), (0, np.array([-0.4, -0.3]), -1, None, 10.0)]
    _, omega = critical_step(mass, inertia, _ends(mass, inertia, springs))
    assert omega[0] == pytest.approx(_exact_omega(mass, inertia, springs), rel=1e-12)


def test_bound_is_never_below_the_exact_frequency_of_random_piles():
    rng = np.random.default_rng(5)
    ratios = []
    for _ in range(50):
        n = int(rng.integers(2, 7))
        mass, inertia = rng.uniform(0.5, 2.0, n), rng.uniform(0.05, 0.5, n)
        springs = []
        for _ in range(int(rng.integers(1, 12))):
            a, b = rng.choice(n + 1, 2, replace=False) - 1  # -1: the wall
            if a < 0:
                a, b = b, a
            springs.append((a, rng.normal(size=2) * 0.5, b, rng.normal(size=2) * 0.5, rng.uniform(1, 100)))
        _, omega = critical_step(mass, inertia, _ends(mass, inertia, springs))
        ratios.append(omega.max() / _exact_omega(mass, inertia, springs))
    assert min(ratios) >= 1.0 - 1e-12
    assert np.median(ratios) < 2.0  # and not a loose bound


def _cross(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def test_bound_in_3d_is_never_below_the_exact_frequency():
    """Principal moments, 6 dofs a body: G(r) = [1, -[r]_x] against the assembled system."""
    rng = np.random.default_rng(7)
    for _ in range(30):
        n = int(rng.integers(1, 5))
        mass, inertia = rng.uniform(0.5, 2.0, n), rng.uniform(0.05, 0.5, (n, 3))
        K = np.zeros((6 * n, 6 * n))
        parts = []
        for _ in range(int(rng.integers(1, 8))):
            a, b = int(rng.integers(0, n)), int(rng.integers(-1, n))
            if a == b:
                b = -1
            ra, rb, k = rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.5, rng.uniform(1, 100)
            J = np.zeros((3, 6 * n))
            J[:, 6 * a:6 * a + 6] = np.hstack([np.eye(3), -_cross(ra)])
            if b >= 0:
                J[:, 6 * b:6 * b + 6] = -np.hstack([np.eye(3), -_cross(rb)])
            K += k * J.T @ J
            wa = inverse_effective_mass(mass[[a]], inertia[[a]], ra[None])
            wb = inverse_effective_mass(mass[[b]], inertia[[b]], rb[None]) if b >= 0 else np.zeros(1)
            parts.append(ContactEnds(np.array([a]), ra[None], np.array([k]), np.zeros(1), wa, wb))
            if b >= 0:
                parts.append(ContactEnds(np.array([b]), rb[None], np.array([k]), np.zeros(1), wb, wa))
        s = 1.0 / np.sqrt(np.column_stack([mass, mass, mass, inertia]).ravel())
        exact = math.sqrt(np.linalg.eigvalsh(s[:, None] * K * s[None, :]).max())
        _, omega = critical_step(mass, inertia, ContactEnds.concatenate(parts))
        assert omega.max() >= exact * (1 - 1e-12)
        if len(parts) == 1:  # one spring on a wall: exact
            assert omega.max() == pytest.approx(exact, rel=1e-12)


def _random_pile(rng, dim: int):
    """Random bodies and springs k n n^T + kappa k (1 - n n^T) (kappa 0 or 2/7) at random levers:
    the assembled exact omega, and the isotropic and per-normal ends of :class:`ContactEnds`."""
    nd = 3 * dim - 3
    n = int(rng.integers(1, 7))
    mass = rng.uniform(0.5, 2.0, n)
    inertia = rng.uniform(0.05, 0.5, n if dim == 2 else (n, 3))
    g = (lambda r: _g(r)) if dim == 2 else (lambda r: np.hstack([np.eye(3), -_cross(r)]))
    K = np.zeros((nd * n, nd * n))
    iso, per_normal = [], []
    for _ in range(int(rng.integers(1, 12))):
        a, b = int(rng.integers(0, n)), int(rng.integers(-1, n))
        b = -1 if a == b else b
        ra, rb = rng.normal(size=dim) * 0.5, rng.normal(size=dim) * 0.5
        k, kappa = rng.uniform(1, 100), (0.0 if rng.random() < 0.3 else 2.0 / 7.0)
        nrm = rng.normal(size=dim)
        nrm /= np.linalg.norm(nrm)
        J = np.zeros((dim, nd * n))
        J[:, nd * a:nd * a + nd] = g(ra)
        if b >= 0:
            J[:, nd * b:nd * b + nd] = -g(rb)
        K += J.T @ (k * np.outer(nrm, nrm) + kappa * k * (np.eye(dim) - np.outer(nrm, nrm))) @ J
        ends = [(a, ra), (b, rb)] if b >= 0 else [(a, ra)]
        w_iso = [inverse_effective_mass(mass[[i]], inertia[[i]], r[None]) for i, r in ends] + [np.zeros(1)]
        w_n = [normal_inverse_mass(mass[[i]], inertia[[i]], r[None], nrm[None]) for i, r in ends] + [np.zeros(1)]
        for e, (i, r) in enumerate(ends):
            other = 1 - e if b >= 0 else 1
            iso.append(ContactEnds(np.array([i]), r[None], np.array([k * max(1.0, kappa)]), np.zeros(1),
                                   w_iso[e], w_iso[other]))
            per_normal.append(ContactEnds(np.array([i]), r[None], np.array([k]), np.zeros(1), w_n[e], w_n[other],
                                          nrm[None], np.array([kappa]), (w_iso[e], w_iso[other])))
    s = 1.0 / np.sqrt(np.column_stack([mass] * dim + [inertia]).ravel())
    exact = math.sqrt(np.linalg.eigvalsh(s[:, None] * K * s[None, :]).max())
    return mass, inertia, exact, ContactEnds.concatenate(iso), ContactEnds.concatenate(per_normal)


@pytest.mark.parametrize("dim", [2, 3])
def test_per_normal_bound_is_never_below_the_exact_frequency_and_tighter(dim):
    """Springs along their own normals (rank-1 n n^T plus the tangential kappa part): the bound is
    never below the assembled largest frequency, on these piles never above the isotropic bound,
    and much closer to the exact frequency."""
    rng = np.random.default_rng(11 + dim)
    iso, normal = [], []
    for _ in range(100):
        mass, inertia, exact, ends_iso, ends_n = _random_pile(rng, dim)
        iso.append(critical_step(mass, inertia, ends_iso)[1].max() / exact)
        normal.append(critical_step(mass, inertia, ends_n)[1].max() / exact)
    iso, normal = np.array(iso), np.array(normal)
    assert iso.min() >= 1.0 - 1e-12 and normal.min() >= 1.0 - 1e-12
    assert np.all(normal <= iso * (1 + 1e-12))
    assert np.median(normal) < 1.1 < 1.2 < np.median(iso) and normal.max() < 1.35 < 2.0 < iso.max()


def test_one_frictionless_pair_along_its_normal_is_exact_for_any_levers():
    """A rank-1 spring k n n^T between two bodies: omega^2 = k (w_a + w_b) with the inverse
    effective masses along n, whatever the levers."""
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        mass = np.array([2.0, 3.0])
        inertia = np.array([0.5, 0.7]) if dim == 2 else rng.uniform(0.1, 0.5, (2, 3))
        ra, rb, nrm = rng.normal(size=dim), rng.normal(size=dim), rng.normal(size=dim)
        nrm /= np.linalg.norm(nrm)
        wa = normal_inverse_mass(mass[[0]], inertia[[0]], ra[None], nrm[None])
        wb = normal_inverse_mass(mass[[1]], inertia[[1]], rb[None], nrm[None])
        ends = ContactEnds.concatenate([
            ContactEnds(np.array([0]), ra[None], np.array([40.0]), np.zeros(1), wa, wb, nrm[None], np.zeros(1)),
            ContactEnds(np.array([1]), rb[None], np.array([40.0]), np.zeros(1), wb, wa, nrm[None], np.zeros(1))])
        _, omega = critical_step(mass, inertia, ends)
        assert omega == pytest.approx([math.sqrt(40.0 * (wa[0] + wb[0]))] * 2, rel=1e-12)


def test_damping_lowers_the_step_as_the_damped_oscillator():
    """One spring-dashpot on a wall: (2/omega)(sqrt(1 + zeta^2) - zeta)."""
    m, k, zeta = 2.0, 8.0, 0.3
    c = 2 * zeta * math.sqrt(k * m)
    lever = np.zeros((1, 2))
    ends = ContactEnds(np.array([0]), lever, np.array([k]), np.array([c]), np.array([1 / m]), np.zeros(1))
    limit, omega = critical_step(np.array([m]), np.array([1.0]), ends)
    assert limit[0] == pytest.approx(2 / omega[0] * (math.sqrt(1 + zeta**2) - zeta), rel=1e-12)


def test_fixed_bodies_carry_no_dof():
    ends = ContactEnds(np.array([0]), np.zeros((1, 2)), np.array([5.0]), np.zeros(1), np.zeros(1), np.ones(1))
    limit, _ = critical_step(np.array([1.0]), np.array([1.0]), ends)
    assert limit[0] == math.inf


# --- runs -----------------------------------------------------------------------------------------
def _adaptive(scene, t_end: float, on: bool = True, safety: float = 0.35):
    return dataclasses.replace(scene, time=dataclasses.replace(scene.time, adaptive=on, adaptive_safety=safety,
                                                               dt=None, steps=None, t_end=t_end))


@pytest.mark.slow
def test_collision_restitution_with_adaptive_equals_fixed(tmp_path):
    """Head-on disks: the same restitution within 4 % (the fixed-step restitution itself moves by
    3 % between dt = 3e-8 and 1e-7 s: how many steps the contact lasts), the step never above the
    static guard."""
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    fixed = run_scene(_adaptive(scene, 3e-4, on=False), tmp_path / "fixed", quiet=True, comm=MPI.COMM_SELF)
    ad = run_scene(_adaptive(scene, 3e-4), tmp_path / "adaptive", quiet=True, comm=MPI.COMM_SELF)
    e = [np.diff(np.array(s["grain_velocity_final"])[:, 0])[0] for s in (fixed, ad)]
    assert e[0] == pytest.approx(0.5, rel=0.03) and e[1] == pytest.approx(e[0], rel=0.04)
    assert ad["simulated_time"] == pytest.approx(3e-4, rel=1e-12) and ad["dt_adaptive"] and not fixed["dt_adaptive"]
    cap = choose_time_step(_adaptive(scene, 3e-4), math.inf, math.inf, 0.95 * 2e-4).dt
    assert ad["dt_static_cap"] == pytest.approx(cap, rel=1e-12)
    assert ad["dt_min"] <= ad["dt_mean"] <= ad["dt_max"] <= cap
    assert ad["dt_max"] > 5 * fixed["dt"]  # the free flight before and after contact takes longer steps
    assert ad["steps"] < fixed["steps"] and ad["penetration_ok"]


@pytest.mark.slow
def test_resting_grain_rest_height_with_adaptive_equals_fixed(tmp_path):
    """The disk on the floor: the same weight balance and rest height as at the fixed step."""
    scene = load_scene(VALIDATION / "resting_grain.toml")
    fixed = run_scene(_adaptive(scene, 4e-4, on=False), tmp_path / "fixed", quiet=True, comm=MPI.COMM_SELF)
    ad = run_scene(_adaptive(scene, 4e-4), tmp_path / "adaptive", quiet=True, comm=MPI.COMM_SELF)
    assert ad["wall_reactions"][0][1] == pytest.approx(fixed["wall_reactions"][0][1], rel=0.01)
    rc = 0.95 * 2e-4
    assert abs(ad["height_max"] - fixed["height_max"]) < 1e-3 * rc
    assert ad["dt_max"] <= ad["dt_static_cap"] and ad["steps"] < fixed["steps"]


@pytest.mark.parametrize("value", [0.0, 1.5, -0.2])
def test_bad_adaptive_safety_is_refused_naming_the_field(value):
    data = scene_data(VALIDATION / "two_grain_collision.toml", {"time.adaptive": True, "time.adaptive_safety": value})
    with pytest.raises(SceneError, match=r"time\.adaptive_safety"):
        build_scene(data)


def test_adaptive_with_a_given_dt_or_peridynamic_grains_is_refused():
    data = scene_data(VALIDATION / "resting_grain.toml", {"time.adaptive": True})
    with pytest.raises(SceneError, match=r"time\.adaptive.*remove time\.dt"):
        build_scene(data)
    data = scene_data(VALIDATION / "two_grain_collision.toml", {"time.adaptive": True, "model.kind": "peridynamic"})
    with pytest.raises(SceneError, match=r"time\.adaptive = true is for rigid runs"):
        build_scene(data)


@pytest.mark.mpi
def test_adaptive_serial_equals_two_ranks(tmp_path_factory):
    """The global minimum over ranks: the same steps and velocities on 1 and 2 ranks."""
    comm = MPI.COMM_WORLD
    out = Path(comm.bcast(str(tmp_path_factory.mktemp("adaptive_mpi")) if comm.rank == 0 else None))
    scene = _adaptive(load_scene(VALIDATION / "two_grain_collision.toml"), 3e-4)
    par = run_scene(scene, out / "par", quiet=True, comm=comm)
    ser = run_scene(scene, out / f"serial{comm.rank}", quiet=True, comm=MPI.COMM_SELF)
    assert par["steps"] == ser["steps"] and par["dt_min"] == pytest.approx(ser["dt_min"], rel=1e-12)
    np.testing.assert_allclose(par["grain_velocity_final"], ser["grain_velocity_final"], rtol=0, atol=1e-12)
