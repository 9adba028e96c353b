"""The coupled step's compiled node updates (perifem.solver._compiled) against the numpy path."""
import numpy as np
import pytest
from mpi4py import MPI

import perifem.solver.stepper as stepper_mod
from perifem.scene.load import load_scene
from perifem.solver.model import build_model

SCENE = """
description = "two peridynamic disks fall on a floor, hitting each other: gravity, wall, friction"
[packing]
dim = 2
container = [-0.004, -0.003, 0.006, 0.003]
[model]
kind = "peridynamic"
[materials.stiff]
rho = 1200.0
K = 2.0e9
[[grains]]
name = "left"
family = "circle"
size = 1.0e-3
mesh_size = 2.5e-4
material = "stiff"
placement = "left.csv"
velocity = [8.0, -8.0]
[[grains]]
name = "right"
family = "cross"
size = 1.0e-3
mesh_size = 2.5e-4
material = "stiff"
placement = "right.csv"
velocity = [-8.0, 0.0]
[[walls]]
kind = "plane"
name = "floor"
point = [0.0, -1.2e-3]
normal = [0.0, 1.0]
[loads]
gravity = [0.0, -2.0e5]
[time]
steps = 10
[contact]
restitution = 0.6
friction = 0.3
damping = "centre"
zeta_from = "formula"
"""


@pytest.fixture()
def scene(tmp_path):
    (tmp_path / "left.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    (tmp_path / "right.csv").write_text("x,y,theta\n2.6e-3,0.5e-3,0.3\n")
    (tmp_path / "scene.toml").write_text(SCENE)
    return load_scene(tmp_path / "scene.toml")


def test_compiled_step_equals_numpy_bitwise(scene, monkeypatch):
    """Through a grain-grain impact and the floor contact (centre damping, friction, gravity),
    the compiled kicks, drift, accelerations, centre velocities and runaway check give the numpy
    trajectory bit for bit."""
    if stepper_mod.step_kernels() is None:
        pytest.skip("numba not importable (the numpy path is then the only one)")

    def trajectory() -> tuple[np.ndarray, int, float]:
        st = build_model(scene, MPI.COMM_SELF).stepper
        contacts, floor = 0, 0.0
        for _ in range(2400):
            st.step()
            contacts = max(contacts, st.stats.contacts)
            floor = max(floor, float(np.abs(st.stats.wall_reactions).max()))
        centre = st.centre_velocity(st.v)
        return np.concatenate([st.x.ravel(), st.v.ravel(), st.a.ravel(), centre.ravel()]), contacts, floor

    compiled, contacts, floor = trajectory()
    monkeypatch.setattr(stepper_mod, "step_kernels", lambda: None)
    reference, contacts_ref, floor_ref = trajectory()
    assert contacts_ref > 0 and floor_ref > 0  # both contacts happened
    assert (contacts, floor) == (contacts_ref, floor_ref)
    np.testing.assert_array_equal(compiled, reference)


FALL = """
description = "one peridynamic disk in free fall"
[packing]
dim = 2
container = [-0.004, -0.003, 0.004, 0.003]
[model]
kind = "peridynamic"
[materials.stiff]
rho = 1200.0
K = 2.0e9
[[grains]]
name = "disk"
family = "circle"
size = 1.0e-3
mesh_size = 2.5e-4
material = "stiff"
placement = "disk.csv"
velocity = [0.0, -0.5]
[loads]
gravity = [0.0, -10.0]
[time]
dt = 2.0e-8
steps = 40
scheme = "{scheme}"
"""


@pytest.mark.parametrize("scheme", ["verlet", "central_difference"])
def test_free_fall_follows_the_scheme(tmp_path, scheme):
    """A grain in free fall: velocity Verlet's positions are v0 t + g t^2/2; PeriDEM's central
    difference (v += dt g, then x += dt v) gives v0 t + g dt^2 n (n + 1)/2 and v = v0 + n dt g."""
    (tmp_path / "disk.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    (tmp_path / "scene.toml").write_text(FALL.format(scheme=scheme))
    st = build_model(load_scene(tmp_path / "scene.toml"), MPI.COMM_SELF).stepper
    x0, n, dt, g, v0 = st.x.copy(), 40, 2.0e-8, -10.0, -0.5
    for _ in range(n):
        st.step()
    drop = v0 * n * dt + g * dt**2 * (n * n if scheme == "verlet" else n * (n + 1)) / 2
    np.testing.assert_allclose(st.x[:, 1] - x0[:, 1], drop, rtol=1e-9, atol=0)
    np.testing.assert_allclose(st.x[:, 0], x0[:, 0], rtol=0, atol=1e-18)
    np.testing.assert_allclose(st.v[:, 1], v0 + n * dt * g, rtol=1e-9)
