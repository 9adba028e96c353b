"""Meshed wall bodies in perifem run (kinematic: fixed or moving as prescribed), and their reactions."""
import csv
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.io.gmsh22 import read_msh22, regenerate
from perifem.scene.load import load_scene
from perifem.solver.bodies import MESH_BODY, with_mesh_bodies
from perifem.solver.build import reference_mesh
from perifem.solver.run import run_scene

R, RHO, G = 1.0e-3, 1200.0, 100.0

SCENE = """
[packing]
dim = 2
container = [-0.003, -0.0005, 0.003, 0.004]

[materials.stiff]
rho = {rho}
K = 2.0e9

[[grains]]
name = "disk"
family = "circle"
size = {R}
mesh_size = 2.5e-4
material = "stiff"
placement = "disk.csv"

[[walls]]
kind = "mesh"
name = "floor"
mesh_file = "floor.msh"

[[walls]]
kind = "mesh"
name = "lid"
mesh_file = "lid.msh"
velocity = [0.0, {lid_speed}]

[loads]
gravity = [0.0, -{G}]

[time]
steps = {steps}

[contact]
Kn = 1.0e22
restitution = 0.3
friction = 0.0
damping = "centre"

[stop]
settle_tolerance = 1e-10
settle_window = 5e-4

[output]
every = 250
xdmf = false
png = false
"""


def _rectangle(path: Path, x0: float, y0: float, x1: float, y1: float, h: float) -> None:
    geo = path.with_suffix(".geo")
    geo.write_text(f"h = {h};\nPoint(1) = {{{x0}, {y0}, 0, h}};\nPoint(2) = {{{x1}, {y0}, 0, h}};\n"
                   f"Point(3) = {{{x1}, {y1}, 0, h}};\nPoint(4) = {{{x0}, {y1}, 0, h}};\n"
                   "Line(1) = {1, 2};\nLine(2) = {2, 3};\nLine(3) = {3, 4};\nLine(4) = {4, 1};\n"
                   "Curve Loop(1) = {1, 2, 3, 4};\nPlane Surface(1) = {1};\n")
    regenerate(geo, path)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    comm = MPI.COMM_WORLD
    d = Path(comm.bcast(str(tmp_path_factory.mktemp("bodies")) if comm.rank == 0 else None))
    if comm.rank == 0:
        _rectangle(d / "floor.msh", -0.003, -0.0005, 0.003, 0.0, 2.5e-4)
        _rectangle(d / "lid.msh", -0.003, 0.0032, 0.003, 0.0036, 2.5e-4)
        (d / "disk.csv").write_text(f"x,y,theta\n0.0,{R + 3e-4},0.0\n")  # 0.3 mm > Rc above
    comm.barrier()
    return d


def _scene(folder: Path, name: str, steps: int, lid_speed: float):
    path = folder / name
    if MPI.COMM_WORLD.rank == 0:
        path.write_text(SCENE.format(rho=RHO, R=R, G=G, steps=steps, lid_speed=lid_speed))
    MPI.COMM_WORLD.barrier()
    return load_scene(path)


def test_meshed_walls_become_kinematic_types(folder):
    scene = with_mesh_bodies(_scene(folder, "types.toml", 10, -0.05))
    assert [g.name for g in scene.grains] == ["disk", "floor", "lid"] and scene.walls == ()
    floor, lid = scene.grains[1:]
    assert floor.family == lid.family == MESH_BODY and floor.fixed and lid.fixed
    assert tuple(lid.velocity) == (0.0, -0.05) and tuple(floor.velocity) == (0.0, 0.0)
    assert floor.mesh_size == pytest.approx(2.5e-4, rel=0.3)  # mean edge of the Gmsh mesh
    ref = reference_mesh(lid)
    assert ref.measure() == pytest.approx(0.006 * 0.0004, rel=1e-12)


@pytest.mark.slow
@pytest.mark.mpi
def test_grain_settles_on_a_meshed_floor_and_its_weight_is_the_reaction(folder):
    """A disk dropped on a fixed meshed floor comes to rest on it; the floor carries its weight
    (reaction averaged over the settle window within 2%); the lid moves exactly as prescribed and feels nothing."""
    comm = MPI.COMM_WORLD
    speed = -0.05
    s = run_scene(_scene(folder, "settle.toml", 60000, speed), folder / "settle", quiet=True, comm=comm)
    assert s["settled"] and s["grains"] == 1 and s["fixed_bodies"] == 2
    assert s["wall_names"] == ["floor", "lid"]
    mass = RHO * reference_mesh(load_scene(folder / "settle.toml").grains[0]).measure()
    if comm.rank == 0:
        rows = list(csv.DictReader(open(folder / "settle" / "walls.csv")))
        t = np.array([float(r["time"]) for r in rows])
        fy = np.array([float(r["floor_fy"]) for r in rows])  # each the mean over its output interval
        rest = fy[t > t[-1] - 5e-4]  # the settle window
        assert rest.mean() == pytest.approx(-mass * G, rel=0.02)  # grains push the floor down
        assert all(float(r["lid_fx"]) == float(r["lid_fy"]) == 0.0 for r in rows)
    # the disk rests on the floor (y = 0): its lowest point within the contact radius above it
    lowest = s["height_max"] - 2 * R  # heights are measured from the container floor at y = -0.0005
    assert 0.0005 < lowest + 1e-6 and lowest < 0.0005 + 2.5e-4


def test_moving_body_follows_its_velocity_exactly(folder, tmp_path):
    from perifem.solver.model import build_model

    scene = with_mesh_bodies(_scene(folder, "move.toml", 40, -0.05))
    model = build_model(scene, MPI.COMM_SELF)
    st = model.stepper
    lid = model.system.node_type == 2
    x0 = st.x[lid].copy()
    for _ in range(40):
        st.step()
    np.testing.assert_allclose(st.x[lid] - x0, np.tile([0.0, -0.05 * st.time], (lid.sum(), 1)), atol=1e-15)
    assert np.all(st.x[model.system.node_type == 1] == model.system.cloud.x[model.system.node_type == 1])
    assert st.body_reactions().shape == (2, 2)
    assert read_msh22(folder / "lid.msh").n_nodes == lid.sum()
