"""3D runs end to end: a resting sphere carries its weight, a pile packed from `count` gets its
measures, pictures and column test, and 2 ranks agree with serial within the seed-to-seed spread."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.column import run_with_column
from perifem.solver.run import run_scene

MATERIAL = """
[model]
kind = "rigid"
[materials.m]
rho = 1000.0
E = 1.0e7
nu = 0.25
"""

RESTING = """
[packing]
dim = 3
container = [-0.002, -0.002, 0.0, 0.002, 0.002, 0.004]
""" + MATERIAL + """
[[grains]]
name = "ball"
family = "sphere_pacman"
params = { mouth = 0 }
size = 1.0e-3
mesh_size = 4.0e-4
material = "m"
placement = "ball.csv"
[[walls]]
kind = "plane"
name = "floor"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[contact]
restitution = 0.1
damping_factor = 10.0
[time]
t_end = 0.02
[output]
every = 2
xdmf = false
png = false
"""

PILE = """
[packing]
dim = 3
container = [0.0, 0.0, 0.0, 5.0e-3, 5.0e-3, 10.0e-3]
method = "{method}"
seed = {seed}
{fill}""" + MATERIAL + """
[[grains]]
name = "pac"
family = "sphere_pacman"
params = {{ mouth = "120deg" }}
size = 1.0e-3
mesh_size = 4.0e-4
material = "m"
count = {count}
[[walls]]
kind = "box"
[loads]
gravity = [0.0, 0.0, -300.0]
[contact]
restitution = 0.3
damping_factor = 5.0
[time]
t_end = {t_end}
[output]
every = 100
xdmf = {xdmf}
png = {png}
"""


def _scene(folder: Path, text: str, comm: MPI.Comm = MPI.COMM_SELF):
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "scene.toml").write_text(text)
    comm.Barrier()
    return load_scene(folder / "scene.toml")


def _ball_mass(scene) -> float:
    from perifem.rigid.body import body_from_mesh
    from perifem.solver.build import reference_mesh

    ref = reference_mesh(scene.grains[0])
    return body_from_mesh(ref.points, ref.cells, scene.materials["m"].rho).mass


@pytest.mark.slow
def test_a_resting_sphere_carries_its_weight(tmp_path):
    """A meshed ball released just above the contact band of an analytic floor: the floor's
    reaction, averaged over the second half of the run, is its weight within 2%."""
    (tmp_path / "ball.csv").write_text("x,y,z,qw,qx,qy,qz\n0,0,0.0014,1,0,0,0\n")  # lowest node 0.4 mm up > Rc
    scene = _scene(tmp_path, RESTING)
    summary = run_scene(scene, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    walls = np.genfromtxt(tmp_path / "out" / "walls.csv", delimiter=",", names=True)
    late = walls["time"] >= 0.5 * summary["simulated_time"]
    weight = _ball_mass(scene) * 9.81
    assert -walls["floor_fz"][late].mean() == pytest.approx(weight, rel=0.02)
    assert np.abs(walls["floor_fx"][late].mean()) < 0.02 * weight


def test_3d_summaries_have_the_keys_of_2d_ones(tmp_path):
    """Rigid and peridynamic 3D runs write the same summary.json keys, and those of a 2D rigid run
    (the 2D models agree with each other: tests/test_run.py) but for the packing measures of each
    dimension (2D: interlocking and the windowed packing fraction; 3D: the solid fraction), each
    reported for the initial and the final packing."""
    (tmp_path / "ball.csv").write_text("x,y,z,qw,qx,qy,qz\n0,0,0.0014,1,0,0,0\n")
    rigid = _scene(tmp_path, RESTING)
    pd = dataclasses.replace(rigid, model=dataclasses.replace(rigid.model, kind="peridynamic"),
                             grains=tuple(dataclasses.replace(g, model="peridynamic") for g in rigid.grains))
    flat = load_scene(Path(__file__).resolve().parents[1] / "experiments" / "validation" / "two_grain_collision.toml")
    keys = {}
    for name, scene in (("rigid3d", rigid), ("pd3d", pd), ("rigid2d", flat)):
        s = run_scene(scene, tmp_path / name, quiet=True, max_steps=20, comm=MPI.COMM_SELF)
        keys[name] = set(s)
        assert s["model"] == name[:-2].replace("pd", "peridynamic")
        assert s["steps"] == 20 and (tmp_path / name / "walls.csv").exists() == (name != "rigid2d")
    assert keys["rigid3d"] == keys["pd3d"]
    measures = keys["rigid3d"] ^ keys["rigid2d"]
    finals = {k for k in measures if not k.endswith("_initial")}
    assert {"solid_fraction", "locked_fraction"} <= finals and measures == finals | {f"{k}_initial" for k in finals}


@pytest.mark.slow
def test_a_3d_pile_from_count_runs_with_measures_pictures_and_column(tmp_path):
    scene = _scene(tmp_path, PILE.format(method="lattice", fill="", seed=1, count=6, t_end=0.006, xdmf="true", png="true")
                   + "[column]\nduration = 0.0005\n")
    summary = run_with_column(run_scene, scene, tmp_path / "out", MPI.COMM_SELF, quiet=True)
    stored = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert stored["grains"] == 6 and stored["coordination_number"] is not None
    assert stored["coordination_number"] == pytest.approx(2 * stored["contacts"] / 6)
    assert stored["contacts"] > 0  # the grains have landed on each other
    assert stored["coordination_number_initial"] == 0.0  # packed with the contact radius as gap
    assert (stored["hull_overlap_pairs"] == 0) == (stored["hull_overlap_fraction"] == 0) and stored["hull_overlap_fraction"] <= 1
    lo, hi = stored["solid_fraction_region"][2], stored["solid_fraction_region"][5]
    assert lo == 0.0 and 0 < hi <= 10e-3 and 0 < stored["solid_fraction"] < 0.74
    assert stored["solid_fraction_error"] < 0.01
    for png in stored["png"]:
        assert Path(png).stat().st_size > 10_000 and Path(png).read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "out" / "fields.xdmf").exists()
    final = tmp_path / "out" / "final_pac.csv"
    assert final.read_text().splitlines()[0] == "x,y,z,qw,qx,qy,qz,size"
    rows = np.loadtxt(final, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 3:7], axis=1), 1.0, atol=1e-12)
    assert 0.5 < summary["column_height_ratio"] <= 1.05 and summary["column_steps"] > 0


def test_a_3d_packing_that_cannot_be_met_is_refused(tmp_path):
    scene = _scene(tmp_path, PILE.format(method="lattice", fill="", seed=1, count=80, t_end=0.004, xdmf="false", png="false"))
    with pytest.raises(ValueError, match="count = 80 exceeds the"):
        run_scene(scene, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    assert not (tmp_path / "out" / "energy.csv").exists()


def test_intersecting_3d_placements_are_refused_naming_the_rows(tmp_path):
    from perifem.solver.build import place_grains, reference_mesh

    rows = "x,y,z,qw,qx,qy,qz\n0,0,0.0014,1,0,0,0\n0.0,0.0,0.0036,1,0,0,0\n0.0,0.0,0.0044,0,1,0,0\n"
    (tmp_path / "ball.csv").write_text(rows)
    scene = _scene(tmp_path, RESTING)
    refs = [reference_mesh(g) for g in scene.grains]
    with pytest.raises(ValueError, match=r"grains\[0\]\.placement row 2 and grains\[0\]\.placement row 3 overlap "
                                         r"\(a boundary node of one lies more than 0.00038 m inside the other; 1 such pair\(s\) in all\)"):
        place_grains(scene, refs)
    (tmp_path / "ball.csv").write_text(rows.replace("0.0044", "0.0058"))  # 0.2 mm apart: accepted
    assert len(place_grains(scene, refs)[0]) == 3


MEASURES = ("height_max", "height_p95", "coordination_number", "solid_fraction")


@pytest.mark.mpi
@pytest.mark.slow
def test_3d_pile_on_two_ranks_agrees_with_serial_within_the_seed_spread(tmp_path_factory):
    """Seed 1 on every rank together; seeds 1, 2, 3 serially, shared out over the ranks. Rounding
    differs between rank counts (forces summed in another order), so the parallel run is compared
    with the spread of the seeds; on one rank it must repeat seed 1 exactly."""
    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("pile3d")) if comm.rank == 0 else None))

    def run(folder: Path, seed: int, c: MPI.Comm) -> dict:
        text = PILE.format(method="random", fill="height = 8.0e-3\n", seed=seed, count=5, t_end=0.003,
                           xdmf="false", png="false")
        summary = run_scene(_scene(folder, text, c), folder / "out", quiet=True, comm=c)
        return {key: summary[key] for key in MEASURES}

    par = run(base / "parallel", 1, comm)
    mine = {seed: run(base / f"serial_{seed}", seed, MPI.COMM_SELF) for seed in (1, 2, 3)
            if seed % comm.size == comm.rank % comm.size}
    serial = {k: v for part in comm.allgather(mine) for k, v in part.items()}
    for key in MEASURES:
        values = np.array([serial[seed][key] for seed in (1, 2, 3)])
        spread = values.max() - values.min()
        assert spread > 0, key  # the seeds do differ
        if comm.size == 1:
            assert par[key] == serial[1][key], key
        else:
            assert abs(par[key] - serial[1][key]) <= spread, (key, par[key], values)


@pytest.mark.slow
def test_heights_and_solid_fraction_are_measured_against_gravity(tmp_path):
    """The resting-ball scene turned by -90 deg about x (gravity along -y, floor normal +y, as in
    PeriDEM's 3D decks) reports the heights and packing fraction of the upright scene: heights are
    taken along gravity, not along the last axis (which would give the ball's z extent, 1 mm)."""
    (tmp_path / "ball.csv").write_text("x,y,z,qw,qx,qy,qz\n0,0,0.0014,1,0,0,0\n")
    upright = run_scene(_scene(tmp_path, RESTING), tmp_path / "z", quiet=True, max_steps=100, comm=MPI.COMM_SELF)
    turned_dir = tmp_path / "turned"
    turned_dir.mkdir()
    s = np.sqrt(0.5)
    (turned_dir / "ball.csv").write_text(f"x,y,z,qw,qx,qy,qz\n0,0.0014,0,{s!r},{-s!r},0,0\n")
    text = (RESTING.replace("container = [-0.002, -0.002, 0.0, 0.002, 0.002, 0.004]",
                            "container = [-0.002, 0.0, -0.002, 0.002, 0.004, 0.002]")
            .replace("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 1.0, 0.0]")
            .replace("[[walls]]", "[loads]\ngravity = [0.0, -9.81, 0.0]\n[[walls]]"))
    turned = run_scene(_scene(turned_dir, text), turned_dir / "y", quiet=True, max_steps=100, comm=MPI.COMM_SELF)
    assert upright["height_max_initial"] == pytest.approx(2.4e-3, rel=1e-3)  # centre 1.4 mm, radius 1 mm
    for key in ("height_max", "height_p95", "height_max_initial", "packing_fraction"):
        assert turned[key] == pytest.approx(upright[key], rel=1e-9), key
    spread = 3 * (upright["solid_fraction_error"] + turned["solid_fraction_error"])
    assert abs(turned["solid_fraction"] - upright["solid_fraction"]) <= spread
