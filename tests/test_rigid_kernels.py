"""The compiled loops of the rigid step (perifem.rigid._compiled) against the numpy path: the same
trajectory bit for bit in 2D and 3D (the same floating-point operations in the same order)."""
from __future__ import annotations

import numpy as np
import pytest

from perifem.compiled import configure
from perifem.rigid import RigidBody, RigidSystem

pytest.importorskip("numba")


def _floor_springs(x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
    """Stiff damped springs of the nodes below height 0 (N): a nonlinear force of the node state."""
    f = np.zeros_like(x)
    below = x[:, -1] < 0.0
    f[below, -1] = -4.0e3 * x[below, -1] - 2.0 * v[below, -1]
    f[below, 0] = -0.3 * f[below, -1] * np.tanh(v[below, 0])
    return f


def _system(dim: int) -> RigidSystem:
    rng = np.random.default_rng(dim)
    nb, per = 7, 11
    if dim == 2:
        bodies = [RigidBody(float(rng.uniform(1, 2)), rng.normal(size=2) * 0.01, float(rng.uniform(0.1, 0.3)))
                  for _ in range(nb)]
        orientation = rng.uniform(-3, 3, nb)
        omega = rng.normal(size=nb)
    else:
        bodies = []
        for _ in range(nb):
            a = rng.normal(size=(3, 3))
            bodies.append(RigidBody(float(rng.uniform(1, 2)), rng.normal(size=3) * 0.01,
                                    a @ a.T * 0.05 + 0.1 * np.eye(3)))
        q = rng.normal(size=(nb, 4))
        orientation = q / np.linalg.norm(q, axis=1, keepdims=True)
        omega = rng.normal(size=(nb, 3))
    node_body = np.repeat(np.arange(nb), per)
    node_ref = np.array([b.centroid for b in bodies])[node_body] + rng.normal(size=(nb * per, dim)) * 0.3
    position = rng.normal(size=(nb, dim))
    position[:, -1] = rng.uniform(0.05, 0.3, nb)
    fixed = np.zeros(nb, bool)
    fixed[0] = True
    gravity = [0.0] * (dim - 1) + [-9.81]
    return RigidSystem(bodies, node_body, node_ref, position, orientation, velocity=rng.normal(size=(nb, dim)),
                       omega=omega, force_fn=_floor_springs, gravity=gravity, dt=1e-3, fixed=fixed)


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_rigid_step_equals_numpy_bit_for_bit(dim):
    states = []
    try:
        for kernel in ("numba", "numpy"):
            configure(kernel=kernel)
            s = _system(dim)
            s.step(400)
            xn, vn = s.node_state()
            states.append((s.state(), xn, vn))
    finally:
        configure()
    for a, b in zip(*states):
        assert np.array_equal(a, b)
    assert np.abs(states[0][0][:, dim]).max() > 0  # the grains moved and touched the floor


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
@pytest.mark.parametrize("dim", [2, 3])
def test_loads_of_given_node_forces_equal_the_callback_loads_bit_for_bit(dim, kernel):
    """apply_node_forces at the nodes of node_state (as a mixed run's rigid grains are loaded, the
    nodes placed once) gives the loads update_loads gets from the force callback, to the bit."""
    try:
        configure(kernel=kernel)
        s = _system(dim)
        s.step(200)  # some nodes below the floor: forces and torques
        s.update_loads()
        expected = s.state()
        xn, vn = s.node_state()
        f = _floor_springs(xn, vn, s.t)
        s.force[:], s.torque[:] = np.nan, np.nan
        s.apply_node_forces(f, xn)
    finally:
        configure()
    assert np.array_equal(s.state(), expected)
    assert np.abs(s.torque).max() > 0
