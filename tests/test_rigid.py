"""Rigid-grain model: exact mass properties, symplectic free flight in 2D and 3D."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perifem.mesh.cells import boundary_mask, lumped_volumes
from perifem.rigid import (GrainTemplate, RigidBody, RigidSystem, body_from_mesh, body_from_nodes, matrix_to_quaternion,
                           quaternion_to_matrix)


def unit_cube_tets() -> tuple[np.ndarray, np.ndarray]:
    """The cube [0, 2] x [0, 1] x [0, 3] split into 6 tetrahedra (Kuhn)."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    pts = corners * [2.0, 1.0, 3.0]
    idx = {tuple(c.astype(int)): n for n, c in enumerate(corners)}
    tets = []
    import itertools
    for perm in itertools.permutations(range(3)):
        p = np.zeros(3, int)
        chain = [idx[tuple(p)]]
        for ax in perm:
            p[ax] = 1
            chain.append(idx[tuple(p)])
        tets.append(chain)
    return pts, np.array(tets)


def test_box_mass_properties_are_exact():
    pts, tets = unit_cube_tets()
    b = body_from_mesh(pts, tets, rho=2.0)
    a, c, d = 2.0, 1.0, 3.0
    m = 2.0 * a * c * d
    assert b.mass == pytest.approx(m, rel=1e-14)
    np.testing.assert_allclose(b.centroid, [1.0, 0.5, 1.5], rtol=1e-14)
    expected = m / 12 * np.diag([c * c + d * d, a * a + d * d, a * a + c * c])
    np.testing.assert_allclose(b.inertia, expected, rtol=1e-12, atol=1e-12 * m)
    assert lumped_volumes(pts, tets).sum() == pytest.approx(a * c * d, rel=1e-14)
    assert boundary_mask(tets, len(pts)).all()


def test_disk_mass_properties_converge():
    from perifem.mesh.grain import mesh_grain

    errs = []
    for h in (0.2, 0.1):
        ref = mesh_grain("circle", size=1.0, h=h)
        b = body_from_mesh(ref.points, ref.cells, rho=1.0)
        np.testing.assert_allclose(b.centroid, 0.0, atol=1e-9)
        errs.append(abs(b.inertia - math.pi / 2) / (math.pi / 2))
        lumped = body_from_nodes(ref.points, lumped_volumes(ref.points, ref.cells), 1.0)
        assert lumped.mass == pytest.approx(b.mass, rel=1e-13)
        assert lumped.inertia == pytest.approx(b.inertia, rel=3 * h * h)
        t = GrainTemplate.from_mesh(ref.points, ref.cells, 1.0)
        np.testing.assert_allclose(np.linalg.norm(t.points, axis=1), 1.0, rtol=1e-9)  # boundary on the circle
    assert errs[1] < errs[0] / 3  # O(h^2) polygon error


def test_quaternion_round_trip():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    Rm = quaternion_to_matrix(q)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", Rm, Rm), np.broadcast_to(np.eye(3), (20, 3, 3)), atol=1e-14)
    back = np.array([matrix_to_quaternion(r) for r in Rm])
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", back, q)), 1.0, atol=1e-12)


def test_free_flight_2d_conserves_energy_and_angular_momentum():
    """A square spinning and flying under gravity: exact parabola, spin and energy."""
    s = np.linspace(-0.5, 0.5, 4)
    X, Y = np.meshgrid(s, s, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel()]) + [0.3, -0.2]
    idx = np.arange(16).reshape(4, 4)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    cells = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    t = GrainTemplate.from_mesh(pts, cells, 3.0)
    g = np.array([0.0, -9.81])
    sys_ = RigidSystem.from_templates([t], [0], [[0.0, 0.0]], [0.4], velocity=[[1.0, 2.0]], omega=[5.0],
                                      gravity=g, dt=1e-3)
    x_nodes0, v_nodes0 = sys_.node_state()
    L0 = sys_.angular_momentum() + 0.0
    E0 = sys_.kinetic_energy() - sys_.mass[0] * (g @ sys_.x[0])
    sys_.step(2000)
    T = sys_.t
    np.testing.assert_allclose(sys_.x[0], [T, 2 * T - 0.5 * 9.81 * T * T], rtol=1e-12, atol=1e-12)
    assert sys_.theta[0] == pytest.approx(0.4 + 5.0 * T, rel=1e-13)
    E = sys_.kinetic_energy() - sys_.mass[0] * (g @ sys_.x[0])
    assert E == pytest.approx(E0, rel=1e-10)  # Verlet is exact for a constant force
    spin = sys_.inertia[0] * sys_.omega[0]
    assert spin == pytest.approx(t.body.inertia * 5.0, rel=1e-14)
    # node kinematics: velocity = time derivative of the node positions
    x1, v1 = sys_.node_state()
    sys_.omega[:] = 5.0
    h = 1e-7
    sys_.theta += 5.0 * h
    sys_.x += h * sys_.v
    x2, _ = sys_.node_state()
    np.testing.assert_allclose((x2 - x1) / h, v1, rtol=1e-5, atol=1e-6)
    assert np.isfinite(L0)


@pytest.mark.slow
def test_symmetric_top_free_flight_3d():
    """A symmetric top (I1 = I2 != I3, tensor given in a turned frame): the space angular momentum
    is conserved to round-off, the energy without drift, the spin about the axis to O(dt^2)."""
    rng = np.random.default_rng(2)
    q_frame = rng.normal(size=4)
    q_frame /= np.linalg.norm(q_frame)
    Q = quaternion_to_matrix(q_frame[None])[0]
    I_body = np.diag([1.0, 1.0, 2.5])
    body = RigidBody(2.0, np.zeros(3), Q @ I_body @ Q.T)
    nodes = Q @ np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]]).T
    w0 = np.array([0.7, -0.4, 3.0])
    sys_ = RigidSystem([body], np.zeros(3, int), nodes.T, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]),
                       velocity=[[0.1, 0.2, 0.3]], omega=[w0], dt=2e-3)
    L0 = sys_.angular_momentum().copy()
    E0 = sys_.kinetic_energy()
    axis = sys_.rotation()[0] @ np.eye(3)[np.argmax(sys_.inertia[0])]
    w_axis0 = float(w0 @ axis)
    errs = []
    for _ in range(20):
        sys_.step(250)
        errs.append(abs(sys_.kinetic_energy() - E0) / E0)
    np.testing.assert_allclose(sys_.angular_momentum(), L0, rtol=1e-12, atol=1e-12 * np.linalg.norm(L0))
    assert max(errs) < 1e-4 and errs[-1] < 2 * max(errs[:10]) + 1e-14  # bounded, no drift
    axis = sys_.rotation()[0] @ np.eye(3)[np.argmax(sys_.inertia[0])]
    assert float(sys_.angular_velocity()[0] @ axis) == pytest.approx(w_axis0, rel=1e-6)
    # precession: the symmetry axis keeps its angle with L
    L = sys_.angular_momentum()
    axis0 = Q @ [0, 0, 1.0]
    assert abs(axis @ L) == pytest.approx(abs(axis0 @ L0), rel=1e-6)
    # node positions follow the body: distances to the centroid are kept
    x, _ = sys_.node_state()
    np.testing.assert_allclose(np.linalg.norm(x - sys_.x[0], axis=1), 1.0, rtol=1e-12)


def test_2d_node_state_and_loads_match_the_matrix_form():
    """The packed complex-arithmetic 2D path: node kinematics x = c + R r, v = v_c + omega x (R r),
    body force sum f + m g and torque sum (x - c) x f, against the matrix formulas."""
    rng = np.random.default_rng(4)
    bodies = [RigidBody(1.0 + k, rng.normal(size=2), 0.5 + k) for k in range(3)]
    node_body = rng.integers(0, 3, 40)
    node_ref = rng.normal(size=(40, 2))
    forces = rng.normal(size=(40, 2))
    g = np.array([0.3, -9.81])
    sys_ = RigidSystem(bodies, node_body, node_ref, rng.normal(size=(3, 2)), rng.normal(size=3),
                       velocity=rng.normal(size=(3, 2)), omega=rng.normal(size=3), gravity=g,
                       force_fn=lambda x, v, t: forces, fixed=np.array([False, False, True]))
    x, v = sys_.node_state()
    R = sys_.rotation()
    arm = np.einsum("nij,nj->ni", R[node_body], node_ref - np.array([b.centroid for b in bodies])[node_body])
    np.testing.assert_allclose(x, sys_.x[node_body] + arm, rtol=1e-14, atol=1e-14)
    w = sys_.omega[node_body]
    np.testing.assert_allclose(v, sys_.v[node_body] + w[:, None] * np.column_stack([-arm[:, 1], arm[:, 0]]),
                               rtol=1e-14, atol=1e-14)
    assert np.all(sys_.v[2] == 0.0) and sys_.omega[2] == 0.0  # the fixed body
    for k in range(3):
        mine = node_body == k
        np.testing.assert_allclose(sys_.force[k], forces[mine].sum(axis=0) + bodies[k].mass * g, rtol=1e-12)
        torque = (arm[mine, 0] * forces[mine, 1] - arm[mine, 1] * forces[mine, 0]).sum()
        assert sys_.torque[k] == pytest.approx(torque, rel=1e-12, abs=1e-12)
    x_before = sys_.x.copy()
    sys_.step(3)
    assert np.all(sys_.x[2] == x_before[2])  # held at rest under the loads


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
@pytest.mark.parametrize("dim", [2, 3])
def test_a_system_without_bodies_steps_as_nothing(dim, kernel):
    """A rank that owns no grain: the dimension from the (0, dim) positions, steps, node states,
    loads, state rows and invariants all empty or zero; positions of another shape are refused."""
    if kernel == "numba":
        pytest.importorskip("numba")
    from perifem.compiled import configure

    configure(kernel)
    try:
        s = RigidSystem([], np.zeros(0, np.int64), np.zeros((0, dim)), np.zeros((0, dim)),
                        np.zeros((0,) if dim == 2 else (0, 4)), gravity=np.ones(dim), dt=1e-3,
                        force_fn=lambda x, v, t: np.zeros_like(x))
        s.step(3)
        x, v = s.node_state()
        assert s.dim == dim and x.shape == v.shape == (0, dim)
        assert s.state().shape == (0, 9 if dim == 2 else 19) and s.t == pytest.approx(3e-3) and s.steps == 3
        assert s.kinetic_energy() == 0.0 and not np.any(s.momentum()) and not np.any(s.angular_momentum())
    finally:
        configure(None)
    with pytest.raises(ValueError, match="position"):
        RigidSystem([], np.zeros(0, np.int64), np.zeros((0, dim)), np.zeros(0), np.zeros(0))
