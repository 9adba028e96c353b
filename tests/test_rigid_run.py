"""perifem run with rigid grains: validation scenes, model choice, time step, MPI.

The three rigid validation scenes run through the CLI and are checked against their analytic
answers; a peridynamic and a rigid run of the same two-disk collision are compared.
"""
import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import VALIDATION, build_scene, scene_data, write_placement
from mpi4py import MPI

from perifem.cli import main
from perifem.scene.load import load_scene
from perifem.solver.model_choice import LINEAR_STRAIN, SMALL_STRAIN, choose_models
from perifem.solver.rigid_run import build_rigid
from perifem.solver.run import run_scene



def _run_cli(name: str, out: Path, *extra: str) -> dict:
    assert main(["run", str(VALIDATION / f"{name}.toml"), "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "summary.json").read_text())


def _grain_mass(scene) -> float:
    from perifem.rigid.body import body_from_mesh
    from perifem.solver.build import reference_mesh

    g = scene.grains[0]
    ref = reference_mesh(g)
    return body_from_mesh(ref.points, ref.cells, scene.materials[g.material].rho).mass


def _with(scene, **grain_changes):
    return dataclasses.replace(scene, grains=tuple(dataclasses.replace(g, **grain_changes) for g in scene.grains))


def _restitution(summary: dict) -> float:
    """Of a symmetric head-on collision of two identical grains: from their final rigid-body KE."""
    return math.sqrt(2.0 * summary["max_grain_rigid_energy_final"] / summary["kinetic_energy_initial"])


# --- validation scenes --------------------------------------------------------------------------
def test_two_grain_collision_has_the_calibrated_restitution(tmp_path):
    s = _run_cli("two_grain_collision", tmp_path)
    assert s["model"] == "rigid" and "model rigid (given)" in s["model_reason"]
    v = np.array(s["grain_velocity_final"])
    e = (v[1, 0] - v[0, 0]) / 1.0  # relative speed 1 m/s before
    assert e == pytest.approx(0.5, rel=0.05)
    assert np.abs(np.array(s["momentum_final"])).max() < 1e-12 * s["kinetic_energy_initial"] / 0.5
    assert s["contact_zeta"]["left-right"] > 1.0  # rigid grains need far more node damping than Tsuji's 0.22
    assert s["penetration_ok"] and s["steps"] == 2000 and s["bonds"] == 0
    for key in ("grains", "nodes", "steps", "seconds", "simulated_time", "kinetic_energy_final", "height_max",
                "height_p95", "packing_fraction", "settled", "height_change"):
        assert key in s
    rows = list(csv.DictReader(open(tmp_path / "energy.csv")))
    assert len(rows) == 21 and float(rows[-1]["time"]) == pytest.approx(s["simulated_time"])
    assert (tmp_path / "fields.xdmf").exists() and (tmp_path / "final.png").stat().st_size > 0


def test_resting_grain_wall_reaction_equals_weight(tmp_path):
    s = _run_cli("resting_grain", tmp_path, "--max-steps", "8000")
    scene = load_scene(VALIDATION / "resting_grain.toml")
    weight = _grain_mass(scene) * 5000.0
    fx, fy = s["wall_reactions"][0]
    assert -fy == pytest.approx(weight, rel=0.01)
    assert abs(fx) < 1e-3 * weight
    assert s["kinetic_energy_final"] < 1e-12 * weight * 1e-3  # at rest (KE << weight x 1 mm)
    rows = list(csv.DictReader(open(tmp_path / "walls.csv")))  # the reaction at every output step
    assert float(rows[-1]["floor_fy"]) == pytest.approx(fy, rel=1e-9)  # written with 10 digits
    late = [-float(r["floor_fy"]) for r in rows[len(rows) // 2:]]
    assert np.allclose(late, weight, rtol=0.01)  # no drift once at rest


def _pile(tmp_path):
    """Three disks of the resting-grain scene, two on the floor and one dropped on top."""
    top = 0.00119 + math.sqrt(2.2**2 - 1.1**2) * 1e-3
    write_placement(tmp_path / "pile.csv", [[-1.1e-3, 0.00119, 0.0], [1.1e-3, 0.00119, 0.0], [0.0, top, 0.0]])
    changes = {"grains.0.placement": str(tmp_path / "pile.csv"), "packing.container": [-0.004, 0.0, 0.004, 0.006],
               "time.steps": 4400, "output.every": 200, "output.xdmf": False, "output.png": False}
    return build_scene(scene_data(VALIDATION / "resting_grain.toml", changes), base_dir=VALIDATION)


def test_a_rigid_pile_floor_reaction_is_time_averaged(tmp_path):
    """The top disk lands on the two others near step 3000. Over each output interval of
    T = 200 steps the floor's reaction in walls.csv is the mean that momentum balance asks for,
    M g - dP/T (P: the pile's momentum), to 0.5% of the weight (Verlet's end-point terms, at
    most the force swing over 400); the reaction of the output step itself misses the landing's
    impulse by more than the weight. At rest it is the weight to 1e-4 (the bottom disks alone
    before the landing: 2/3 of it)."""
    scene = _pile(tmp_path)
    s = run_scene(scene, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    walls = np.loadtxt(tmp_path / "out" / "walls.csv", delimiter=",", skiprows=1)
    engine = build_rigid(scene, MPI.COMM_SELF).engine  # the same steps, read at every output step
    rows = [(engine.momentum(), engine.mean_reactions()[0], engine.forces.reactions[0].copy())]
    while engine.step_count < 4400:
        engine.step()
        if engine.step_count % 200 == 0:
            rows.append((engine.momentum(), engine.mean_reactions()[0], engine.forces.reactions[0].copy()))
    momentum, mean, instant = (np.array(r) for r in zip(*rows))
    np.testing.assert_allclose(walls[:, 2:4], mean, rtol=1e-9, atol=1e-12)  # walls.csv holds the means
    weight = 3 * _grain_mass(scene) * 5000.0
    expected = np.array([0.0, -weight]) - np.diff(momentum, axis=0) / (200 * s["dt"])
    np.testing.assert_allclose(mean[1:], expected, rtol=0, atol=5e-3 * weight)
    assert np.abs(instant[1:] - expected).max() > weight
    assert -mean[-1, 1] == pytest.approx(weight, rel=1e-4) and abs(mean[-1, 0]) < 1e-4 * weight
    assert -mean[5, 1] == pytest.approx(2 * weight / 3, rel=1e-4)  # step 1000: the top disk still falls
    assert s["wall_reactions"][0] == mean[-1].tolist()  # the same steps, bit for bit


def test_incline_slides_with_coulomb_acceleration(tmp_path):
    s = _run_cli("incline", tmp_path)
    v = np.array(s["grain_velocity_final"][0])
    mass = np.linalg.norm(s["momentum_final"]) / np.linalg.norm(v)
    rows = list(csv.DictReader(open(tmp_path / "energy.csv")))
    t = np.array([float(r["time"]) for r in rows])
    speed = np.sqrt(2.0 * np.array([float(r["kinetic"]) for r in rows]) / mass)
    late = t >= 1e-4  # after the normal contact has settled
    accel = np.polyfit(t[late], speed[late], 1)[0]
    a = math.radians(40.0)
    assert accel == pytest.approx(5000.0 * (math.sin(a) - 0.5 * math.cos(a)), rel=0.05)
    assert v[1] / v[0] == pytest.approx(math.tan(a), rel=1e-3)  # along the slope


def test_fixed_grain_stays_put_and_reflects_the_other(tmp_path):
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    right = dataclasses.replace(scene.grains[1], fixed=True)
    s = run_scene(dataclasses.replace(scene, grains=(scene.grains[0], right)), tmp_path, quiet=True,
                  comm=MPI.COMM_SELF)
    v = np.array(s["grain_velocity_final"])
    assert np.all(v[1] == 0.0)
    assert -1.0 < v[0, 0] / 0.5 < -0.5  # bounced back, less damped than against a free grain
    # the fixed grain's time-averaged reaction (walls.csv) carries the impulse that turned the other
    assert s["wall_names"] == ["right"]
    rows = np.loadtxt(tmp_path / "walls.csv", delimiter=",", skiprows=1)
    impulse = (rows[1:, 2] * np.diff(rows[:, 1])).sum()
    assert impulse == pytest.approx(_grain_mass(scene) * (0.5 - v[0, 0]), rel=1e-6)


# --- rigid vs peridynamic -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def pd_two_disks():
    return load_scene(VALIDATION / "pd_two_disks.toml")


def test_rigid_and_pd_collisions_agree_without_damping(tmp_path, pd_two_disks):
    pd = run_scene(pd_two_disks, tmp_path / "pd", quiet=True, comm=MPI.COMM_SELF)
    rigid = run_scene(_with(pd_two_disks, model="rigid"), tmp_path / "rigid", quiet=True, comm=MPI.COMM_SELF)
    assert pd["model"] == "peridynamic" and rigid["model"] == "rigid"
    assert rigid["nodes"] == pd["nodes"] and rigid["grains"] == pd["grains"]
    e_pd, e_rigid = _restitution(pd), _restitution(rigid)
    assert e_rigid == pytest.approx(1.0, abs=5e-3)  # Verlet at omega dt ~ 1: 0.2% energy error
    assert e_pd == pytest.approx(e_rigid, rel=0.01)  # stiff PD grains keep ~0.5% in vibration
    assert rigid["dt"] > 5 * pd["dt"]  # the rigid step is limited by contact on the grain mass alone


@pytest.mark.slow
def test_rigid_and_pd_collisions_agree_with_damping(tmp_path):
    """Stiff grains: the damped collision gives the same restitution in both models, each with its
    own calibration (rigid: node dashpots; peridynamic: grain-centre dashpots)."""
    scene = load_scene(VALIDATION / "pd_two_disks_damped.toml")  # restitution 0.5, damping "centre"
    pd = run_scene(scene, tmp_path / "pd", quiet=True, comm=MPI.COMM_SELF)
    node = dataclasses.replace(scene.contact, damping="node")
    rigid = run_scene(dataclasses.replace(_with(scene, model="rigid"), contact=node), tmp_path / "rigid",
                      quiet=True, comm=MPI.COMM_SELF)
    assert _restitution(rigid) == pytest.approx(0.5, rel=0.05)
    assert _restitution(pd) == pytest.approx(_restitution(rigid), rel=0.05)


# --- model choice -------------------------------------------------------------------------------
def _settling(gravity=-9.81, K=2.0e9, Gc=None):
    """The resting-grain scene as an ``auto`` settling case (gravity, stiffness and Gc varied)."""
    changes = {"model.kind": "auto", "loads.gravity": [0.0, gravity], "materials.stiff.K": K}
    if Gc is not None:
        changes["materials.stiff.Gc"] = Gc
    return build_scene(scene_data(VALIDATION / "resting_grain.toml", changes), base_dir=VALIDATION)


def test_auto_chooses_from_the_expected_strain(tmp_path):
    stiff = choose_models(_settling())
    assert stiff.kinds == ("rigid",) and stiff.all_rigid
    assert "no Gc" in stiff.reasons[0] and f"{SMALL_STRAIN:g}" in stiff.reasons[0]
    # impact strain: free fall over H = 4 mm at g = 9.81: v = 0.28 m/s over c = sqrt(E/rho) = 1491 m/s
    assert "0.28 m/s / 1491 m/s" in stiff.reasons[0]
    assert choose_models(_settling(Gc=135.0)).kinds == ("rigid",)  # 1.9e-4 < 0.1 s0 = 9.4e-4
    # s0 = 9.4e-3: 2.8 m/s (g = 1000) and 6.3 m/s (5000): 1.9e-3 and 4.2e-3 below 0.5 s0; 12.6 m/s: 8.5e-3
    assert choose_models(_settling(gravity=-1000.0, Gc=135.0)).kinds == ("modal",)
    assert choose_models(_settling(gravity=-5000.0, Gc=135.0)).kinds == ("modal",)
    assert choose_models(_settling(gravity=-20000.0, Gc=135.0)).kinds == ("peridynamic",)
    elastic = choose_models(_settling(K=2.0e6))  # c = 47 m/s: strain 6e-3, below the linear bound
    assert elastic.kinds == ("modal",) and elastic.all_modal and f"{LINEAR_STRAIN:g}" in elastic.reasons[0]
    soft = choose_models(_settling(K=2.0e5))  # c = 15 m/s: strain 1.9e-2
    assert soft.kinds == ("peridynamic",) and "not below" in soft.reasons[0]


def test_auto_reason_lands_in_the_summary(tmp_path):
    scene = _settling()
    s = run_scene(scene, tmp_path / "rigid", quiet=True, max_steps=20, comm=MPI.COMM_SELF)
    assert s["model"] == "rigid" and "auto -> rigid" in s["model_reason"]
    soft = _settling(K=2.0e5)
    s = run_scene(soft, tmp_path / "pd", quiet=True, max_steps=20, comm=MPI.COMM_SELF)
    assert s["model"] == "peridynamic" and "auto -> peridynamic" in s["model_reason"]


# --- time step ----------------------------------------------------------------------------------
def test_dt_above_the_rigid_limit_is_refused_before_any_step(tmp_path):
    scene = load_scene(VALIDATION / "resting_grain.toml")
    bad = dataclasses.replace(scene, time=dataclasses.replace(scene.time, dt=1e-6))
    with pytest.raises(ValueError, match=r"time.dt = 1e-06 s exceeds the stable limit 1\.\d+e-07 s"):
        run_scene(bad, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    assert not (tmp_path / "out").exists()


# --- shared contact code on the rigid runner's hot path -------------------------------------------
def test_wall_candidates_miss_no_contact():
    """WallSet keeps (node, plane) candidates within Rc + skin between rebuilds: over a random walk
    with a moving tilted plane and a force-driven lid its forces, reactions and energy equal, bit
    for bit, those of a WallSet rebuilding at every evaluation (a skin far below any motion)."""
    from perifem.contact import AnalyticWall, ContactNodes, PairLaw, WallSet

    rng = np.random.default_rng(1)
    n = 300
    nodes = ContactNodes(MPI.COMM_SELF, rng.uniform(1, 2, n) * 1e-2, rng.uniform(1, 2, n), rng.integers(0, 5, n),
                         rng.integers(0, 2, n), np.arange(n) * 3 + 7, rng.random(n) < 0.8)
    walls = [AnalyticWall("box", "box", bounds=(0.0, 0.0, 1.0, 1.0)),
             AnalyticWall("tilt", "plane", point=(0.5, 0.1), normal=(0.3, 1.0), velocity=(0.0, 0.05)),
             AnalyticWall("lid", "plane", point=(0.0, 0.95), normal=(0.1, -1.0), force=(0.0, -3.0), mass=2.0)]
    laws = {(w, t): PairLaw(1e3 * (1 + w + t), 0.03 + 0.01 * t, 0.3, 0.4 * t) for w in range(3) for t in range(2)}
    listed, every = WallSet(nodes, walls, laws, 2), WallSet(nodes, walls, laws, 2, skin=1e-300)
    x, v = rng.uniform(0, 1, (n, 2)), 0.1 * rng.normal(size=(n, 2))
    dt, touched = 2e-3, 0
    for k in range(600):
        f1, f2 = np.zeros((n, 2)), np.zeros((n, 2))
        r1, r2 = listed.forces(x, v, k * dt, f1), every.forces(x, v, k * dt, f2)
        assert np.array_equal(f1, f2) and np.array_equal(r1, r2) and listed.energy == every.energy
        touched += int(np.any(f1 != 0))
        listed.advance(dt), every.advance(dt)
        v += 3.0 * dt * rng.normal(size=(n, 2)) + dt * f1
        x += dt * v
    assert touched > 500 and every.builds == 600 and listed.builds < 200  # contacts, and fewer searches


# --- MPI ----------------------------------------------------------------------------------------
@pytest.mark.mpi
def test_rigid_run_serial_equals_two_ranks(tmp_path_factory, monkeypatch):
    """Velocities after a 300-step collision agree to 1e-12 m/s (relative speed 1 m/s); the code
    version is read on rank 0 only and recorded by every rank."""
    import perifem.io.provenance as prov
    import perifem.solver.run as run_module

    comm = MPI.COMM_WORLD
    out = Path(comm.bcast(str(tmp_path_factory.mktemp("rigid_mpi")) if comm.rank == 0 else None))
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    if comm.rank > 0:
        def no_git():
            raise AssertionError("code_version called on a rank other than 0")

        monkeypatch.setattr(prov, "code_version", no_git)
        monkeypatch.setattr(run_module, "code_version", no_git)
    par = run_scene(scene, out / "par", quiet=True, max_steps=300, comm=comm)
    monkeypatch.undo()
    ser = run_scene(scene, out / f"serial{comm.rank}", quiet=True, max_steps=300, comm=MPI.COMM_SELF)
    assert par["provenance"]["ranks"] == comm.size
    assert par["provenance"]["code"] == comm.bcast(par["provenance"]["code"], root=0) == ser["provenance"]["code"]
    assert ser["grain_velocity_final"][0][0] < 0  # the collision (across ranks: one grain each) is over
    np.testing.assert_allclose(par["grain_velocity_final"], ser["grain_velocity_final"], rtol=0, atol=1e-12)
    assert par["kinetic_energy_final"] == pytest.approx(ser["kinetic_energy_final"], rel=1e-12)
    assert par["height_max"] == pytest.approx(ser["height_max"], rel=1e-12)
    if comm.rank == 0:  # contact spring energy during the collision (step 100), counted once over ranks
        e_par, e_ser = ([float(r["elastic"]) for r in csv.DictReader(open(Path(d["energy_history"])))]
                        for d in (par, ser))
        assert e_ser[1] > 0
        np.testing.assert_allclose(e_par, e_ser, rtol=1e-10, atol=0)


@pytest.mark.mpi
def test_pile_wall_reactions_reduced_at_outputs_on_two_ranks(tmp_path_factory):
    """With no force-driven wall the walls keep their reactions on each rank (no collective a
    step) and the reaction sums are reduced at outputs: on 2 ranks the pile's walls.csv is the
    serial one (to the summation order), and the global reactions are the sum of the ranks' parts."""
    comm = MPI.COMM_WORLD
    tmp = Path(comm.bcast(str(tmp_path_factory.mktemp("pile_mpi")) if comm.rank == 0 else None))
    (tmp / f"r{comm.rank}").mkdir()
    scene = _pile(tmp / f"r{comm.rank}")  # each rank its own placement file
    run_scene(scene, tmp / "par", quiet=True, comm=comm)
    run_scene(scene, tmp / f"ser{comm.rank}", quiet=True, comm=MPI.COMM_SELF)
    comm.barrier()
    par = np.loadtxt(tmp / "par" / "walls.csv", delimiter=",", skiprows=1)
    ser = np.loadtxt(tmp / f"ser{comm.rank}" / "walls.csv", delimiter=",", skiprows=1)
    weight = 3 * _grain_mass(scene) * 5000.0
    assert np.abs(ser[-1, 3]) == pytest.approx(weight, rel=1e-4)
    np.testing.assert_allclose(par[:, 2:], ser[:, 2:], rtol=0, atol=1e-6 * weight)
    engine = build_rigid(scene, comm).engine
    assert engine.walls.defer and comm.allreduce(len(engine.grain)) == 3
    for _ in range(3200):
        engine.step()
    total = comm.allreduce(engine.walls.reactions)
    np.testing.assert_allclose(engine.walls.global_values()[0], total, rtol=1e-12, atol=1e-12 * weight)
    assert np.abs(total).max() > 0.1 * weight
