"""PeriDEM 3D decks: tetrahedral MSH 2.2 meshes read with their volume and node count, PeriDEM's
``twop_circ_3D`` and ``sphere_wall_impact`` (stored in ``experiments/scenes/peridem``, meshes made
again from their ``.geo``) import as the scenes PeriDEM builds (the beam a deformable body held in
two boxes), and 3D keys perifem cannot map are refused by their path."""
from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from mpi4py import MPI

from perifem.io.gmsh22 import read_msh22, regenerate
from perifem.mesh.grain import gmsh_session
from perifem.peridem import IgnoredKeysWarning, PeriDEMInputError, import_peridem
from perifem.scene import load_scene
from perifem.solver.bodies import with_mesh_bodies
from perifem.solver.build import build_grains
from perifem.solver.model import build_model

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "experiments" / "scenes" / "peridem" / "twop_circ_3D"
DECK_IMPACT = ROOT / "experiments" / "scenes" / "peridem" / "sphere_wall_impact"
#: sphere_wall_impact's Displacement_BC regions: the beam's nodes held in them (m).
CLAMPS = [(-2e-3, -1.2e-3, -2e-3, -1.4e-3, 0.0, 2e-3), (1.4e-3, -1.2e-3, -2e-3, 2e-3, 0.0, 2e-3)]
R = 1e-3  # sphere radius (m)


def _import(deck: Path, out: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        return import_peridem(deck / "input_0.yaml", out, regenerate_meshes=True)


@pytest.fixture(scope="module")
def twop3d(tmp_path_factory):
    return _import(DECK, tmp_path_factory.mktemp("twop3d") / "scene.toml")


@pytest.fixture(scope="module")
def impact(tmp_path_factory):
    return _import(DECK_IMPACT, tmp_path_factory.mktemp("impact") / "scene.toml")


def test_box_tetrahedra_have_the_box_volume(tmp_path):
    """A meshed box: the tetrahedra fill it exactly, every node is kept, cells are positive."""
    geo = tmp_path / "box.geo"
    geo.write_text('SetFactory("OpenCASCADE");\nBox(1) = {-1e-3, -2e-3, 0, 2e-3, 3e-3, 1e-3};\n'
                   "Mesh.CharacteristicLengthMax = 4e-4;\nPhysical Volume(1) = {1};\n")
    mesh = read_msh22(regenerate(geo, tmp_path / "box.msh", dim=3))
    assert mesh.dim == 3 and mesh.cells.shape[1] == 4
    assert np.all(mesh.measures() > 0)
    assert mesh.measure() == pytest.approx(6e-9, rel=1e-12)
    np.testing.assert_allclose(mesh.centroid(), [0.0, -0.5e-3, 0.5e-3], atol=1e-15)
    with gmsh_session() as gmsh:  # the node count of the file, read back by Gmsh itself
        gmsh.open(str(tmp_path / "box.msh"))
        n_gmsh = len(gmsh.model.mesh.getNodes()[0])
        gmsh.clear()
    assert mesh.n_nodes == n_gmsh
    np.testing.assert_array_equal(mesh.points.min(0), [-1e-3, -2e-3, 0.0])


def test_sphere_mesh_is_peridem_s(tmp_path):
    """The regenerated sphere is PeriDEM's mesh (664 nodes, 2,667 tetrahedra); its volume is the
    inscribed polyhedron's, below 4/3 pi r^3 by O(h^2) (h = 2e-4 m: 1.3 %)."""
    mesh = read_msh22(regenerate(DECK / "mesh_sphere_1_0.geo", tmp_path / "s.msh", dim=3))
    assert mesh.n_nodes == 664 and len(mesh.cells) == 2667
    exact = 4.0 / 3.0 * math.pi * R**3
    assert -0.02 < mesh.measure() / exact - 1 < 0
    assert np.linalg.norm(mesh.points, axis=1).max() == pytest.approx(R, rel=1e-12)
    assert np.linalg.norm(mesh.centroid()) < 1e-3 * R


def test_triangles_with_z_are_refused(tmp_path):
    """A triangle mesh off the plane is not a 2D mesh, and has no tetrahedra to be a 3D one."""
    path = tmp_path / "t.msh"
    path.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n3\n1 0 0 0\n2 1 0 0\n3 0 1 1\n$EndNodes\n"
                    "$Elements\n1\n1 2 2 1 1 1 2 3\n$EndElements\n")
    with pytest.raises(ValueError, match="z != 0"):
        read_msh22(path)


def test_twop3d_imports_as_peridem_builds_it(twop3d):
    """Two spheres of radius 1 mm, PeriDEM's materials and contact, the lower one fixed, the upper
    one falling with the deck's velocity and turned by pi/2 about z (PeriDEM's transform axis)."""
    scene = load_scene(twop3d.out)
    assert scene.packing.dim == 3 and twop3d.n_grains == 2 and twop3d.grain_nodes() == 2 * 664
    lower, upper = scene.grains
    assert (lower.name, upper.name) == ("zone1_sphere_fixed", "zone2_sphere_v1")
    assert lower.fixed and not upper.fixed
    assert lower.size == upper.size == R and lower.horizon == upper.horizon == 6e-4
    assert upper.velocity == pytest.approx((0.0, -8.944272e-02, 0.0))
    for g in scene.grains:
        m = scene.materials[g.material]
        assert (m.rho, m.K, m.G, m.Gc, m.model, m.convention) == (1200.0, 2.16e7, 1.296e7, 50.0, "lps", "peridem")
    assert scene.loads.gravity == pytest.approx((0.0, -10.0, 0.0))
    law = scene.contact.law(lower.name, upper.name)
    h_min = min(np.sort(np.linalg.norm(m.points[:, None] - m.points[None], axis=2), axis=1)[:, 1].min()
                for m in twop3d.meshes.values())
    assert law.contact_radius == pytest.approx(0.95 * h_min, rel=1e-12)
    assert law.Kn == 1.591549e24 and law.restitution == 1.0 and law.friction == 0.0
    np.testing.assert_allclose(twop3d.placements[upper.name][0],
                               [1e-3, 3.6e-3, 0.0, math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4), R],
                               atol=1e-6)
    # the deck's container has no depth (z from 0 to 0): its z extent becomes the spheres'
    assert scene.packing.container == pytest.approx((0.0, 0.0, -R, 2e-3, 5e-3, R))
    assert scene.time.dt == pytest.approx(3e-7) and scene.time.scheme == "central_difference"


def test_twop3d_nodes_are_the_turned_meshes(twop3d):
    """The built system: each sphere's nodes are its mesh turned about z and moved to its centre;
    nodal volumes are PeriDEM's, a quarter of each adjacent tetrahedron (sum: the mesh volume)."""
    system = build_grains(with_mesh_bodies(load_scene(twop3d.out)), MPI.COMM_SELF)
    cloud = system.cloud
    assert cloud.n_global == 1328 and system.n_grains == 2
    ref = twop3d.meshes[2]
    o = 1.570796  # the placement file's orientation (rad)
    turn = np.array([[math.cos(o), -math.sin(o), 0.0], [math.sin(o), math.cos(o), 0.0], [0.0, 0.0, 1.0]])
    upper = np.sort(cloud.x[cloud.grain == 1], axis=0)
    np.testing.assert_allclose(upper, np.sort(ref.points @ turn.T + [1e-3, 3.6e-3, 0.0], axis=0), atol=1e-12)
    quarter = np.bincount(ref.cells.ravel(), weights=np.repeat(ref.measures() / 4, 4), minlength=ref.n_nodes)
    np.testing.assert_allclose(np.sort(cloud.volume[cloud.grain == 1]), np.sort(quarter), rtol=1e-10)
    assert cloud.volume[cloud.grain == 1].sum() == pytest.approx(ref.measure(), rel=1e-12)


def _edited(tmp_path: Path, edit) -> Path:
    deck = tmp_path / "deck"
    shutil.copytree(DECK, deck)
    data = yaml.safe_load((deck / "input_0.yaml").read_text())
    edit(data)
    (deck / "input_0.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return deck


def _region(d: dict) -> None:
    d["Displacement_BC"]["Set_1"]["Region"] = {"Geometry": {"Type": "cuboid", "Parameters": [0, 0, 0, 1, 1, 1]}}


def _cuboid(d: dict) -> None:  # the falling particle made a deformable body: no initial velocity for those
    d["Particle"]["Zone_2"] = {"Type": "cuboid", "Parameters": [-3e-3, -6e-4, -2e-3, 3e-3, 6e-4, 2e-3]}


def _wall(d: dict) -> None:
    d["Zone"]["Zone_1"]["Is_Wall"] = True
    d["Particle"]["Zone_1"]["Is_Wall"] = True


@pytest.mark.parametrize("edit,key", [
    (_region, "Displacement_BC.Set_1.Region"),
    (_cuboid, "IC.Constant_Velocity.Particle_List"),
    (lambda d: d["Particle"]["Zone_2"].update(Type="ellipsoid"), "Particle.Zone_2.Type"),
    (lambda d: d["Particle"]["Zone_1"].update(Type="circle"), "Particle.Zone_1.Type"),
    (lambda d: d["Force_BC"].update(Gravity=[0.0, -10.0]), "Force_BC.Gravity"),
    (lambda d: d["Displacement_BC"]["Set_1"].update(Direction=[1, 4]), "Displacement_BC.Set_1.Direction"),
    (lambda d: d["Container"]["Geometry"].update(Type="rectangle"), "Container.Geometry"),
    (lambda d: d["Model"].update(Dimension=4), "Model.Dimension"),
    (_wall, "Zone.Zone_1.Is_Wall"),
])
def test_unsupported_3d_keys_are_refused_by_path(tmp_path, edit, key):
    """Held regions of a grain, initial velocities of deformable bodies, 3D particle types other than
    sphere and cuboid, 2D shapes or vectors in a 3D deck and 3D meshed walls stop the import with
    the key's path."""
    with pytest.raises(PeriDEMInputError) as err:
        _import(_edited(tmp_path, edit), tmp_path / "scene.toml")
    assert err.value.key == key and key in str(err.value)


def test_beam_mesh_has_the_box_volume(tmp_path):
    """sphere_wall_impact's beam: PeriDEM's 3,906 nodes and 17,259 tetrahedra (the file's boundary
    triangles and lines skipped), the 6 x 1.2 x 4 mm box exactly."""
    mesh = read_msh22(regenerate(DECK_IMPACT / "mesh_cuboid_0.geo", tmp_path / "c.msh", dim=3))
    assert mesh.n_nodes == 3906 and len(mesh.cells) == 17259
    assert mesh.measure() == pytest.approx(6e-3 * 1.2e-3 * 4e-3, rel=1e-12)


def test_impact_imports_as_peridem_builds_it(impact):
    """A falling stiff sphere and a soft beam: the beam (a cuboid particle) is a free meshed body at
    PeriDEM's place (site (0, -0.6, 0) mm, scale 1), with its zone's material and horizon and the
    deck's two regions as held boxes; the sphere-beam contact is Contact.Zone_12."""
    scene = load_scene(impact.out)
    (sphere,), (beam,) = scene.grains, scene.walls
    assert (sphere.name, beam.name) == ("zone1_sphere_v1", "zone2_cuboid")
    assert sphere.velocity == pytest.approx((0.0, -2.0, 0.0)) and not sphere.fixed and sphere.size == R
    assert beam.kind == "mesh" and not beam.fixed and beam.horizon == 6e-4
    assert beam.held == pytest.approx(CLAMPS)
    assert scene.materials[sphere.material].K == 2.16e9 and scene.materials[beam.material].K == 2.16e7
    ref = impact.meshes[2]
    np.testing.assert_array_equal(impact.bodies[beam.name].points, ref.points + [0.0, -6e-4, 0.0])
    assert read_msh22(beam.mesh_file).n_nodes == 3906
    law = scene.contact.law(sphere.name, beam.name)
    assert law.Kn == 3.151583e24 and law.restitution == 1.0
    assert law.contact_radius == pytest.approx(0.95 * min(_spacing(m.points) for m in impact.meshes.values()),
                                               rel=1e-12)
    assert scene.packing.container == pytest.approx((-2e-3, -1.2e-3, -2e-3, 2e-3, 3e-3, 2e-3))


def _spacing(points: np.ndarray) -> float:
    """Smallest distance between two points (m), by brute force."""
    from scipy.spatial.distance import pdist

    return float(pdist(points).min())


@pytest.mark.slow
def test_held_beam_nodes_stay_while_the_rest_falls(impact):
    """Built and stepped 200 steps (1.6 us): the beam's nodes in the clamps (counted here from the
    placed mesh) have not moved; nodes farther from the clamps than an elastic wave runs in that
    time (sqrt((K + 4G/3)/rho) t = 0.29 mm) fall freely, v = g t, to 0.1 % (the explicit scheme
    carries a weak forerunner of the clamps' pull a horizon per step: 2.5e-4 of g t here); the
    sphere falls freely to rounding."""
    scene = with_mesh_bodies(load_scene(impact.out))
    model = build_model(scene, MPI.COMM_SELF)
    st, cloud = model.stepper, model.system.cloud
    beam = cloud.grain == 1
    x0 = st.x.copy()
    pts = impact.bodies["zone2_cuboid"].points
    inside = np.zeros(len(pts), bool)
    for box in CLAMPS:
        inside |= np.all((pts >= np.array(box[:3]) - 1e-12) & (pts <= np.array(box[3:]) + 1e-12), axis=1)
    assert st.fixed[beam].sum() == inside.sum() > 0
    assert not st.fixed[~beam].any()
    steps = 200
    for _ in range(steps):
        st.step()
    t = steps * st.dt
    np.testing.assert_array_equal(st.x[st.fixed], x0[st.fixed])
    far = beam & (np.abs(x0[:, 0]) < 0.8e-3) & (x0[:, 1] < -0.3e-3)  # 0.6 mm from the clamps, below the sphere's reach
    assert far.sum() > 100
    np.testing.assert_allclose(st.v[far, 1], -10.0 * t, rtol=1e-3)
    np.testing.assert_allclose(st.v[~beam, 1], -2.0 - 10.0 * t, rtol=1e-10)  # 200 kicks of rounding


@pytest.mark.parametrize("held,message", [([[0.0, 0.0, 0.0, 1.0, 1.0]], "6 finite numbers"),
                                          ([[0.0, 0.0, 0.0, 1.0, -1.0, 1.0]], "positive extent"),
                                          ([1.0, 2.0], "list of boxes")])
def test_bad_held_box_names_its_key(impact, tmp_path, held, message):
    """A held box of the wrong length, of no extent, or not a list of boxes fails validation by key."""
    import tomllib

    from perifem.peridem.convert import to_toml
    from perifem.scene.load import SceneError

    data = tomllib.loads(impact.out.read_text())
    data["walls"][0]["held"] = held
    path = impact.out.parent / "bad_held.toml"
    path.write_text(to_toml(data))
    with pytest.raises(SceneError, match=message) as err:
        load_scene(path)
    assert err.value.key.startswith("walls[0].held")


def test_missing_mesh_asks_for_regeneration(tmp_path):
    """A stored deck has only the .geo files: importing it without regenerating names the key."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        with pytest.raises(PeriDEMInputError, match="--regenerate-meshes") as err:
            import_peridem(DECK / "input_0.yaml", tmp_path / "scene.toml")
    assert err.value.key == "Mesh.Zone_1.File"


@pytest.mark.mpi
def test_held_beam_runs_alike_on_every_rank_count(tmp_path_factory):
    """sphere_wall_impact on COMM_WORLD (``mpirun -n 2``) against a serial run in the same test:
    the same held nodes, and the same kinetic energy after 300 steps (gravity and the sphere's
    fall; to rounding)."""
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("impact_mpi")) if comm.rank == 0 else None))
    if comm.rank == 0:
        _import(DECK_IMPACT, base / "scene.toml")
    comm.barrier()
    scene = with_mesh_bodies(load_scene(base / "scene.toml"))

    def run(c: MPI.Comm) -> tuple[int, float]:
        st = build_model(scene, c).stepper
        held = c.allreduce(int(st.fixed.sum()))
        for _ in range(300):
            st.step()
        return held, st.kinetic_energy()

    held, energy = run(comm)
    if comm.rank == 0:
        held_serial, energy_serial = run(MPI.COMM_SELF)
        assert held == held_serial > 0
        assert energy == pytest.approx(energy_serial, rel=1e-12)
