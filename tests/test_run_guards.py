"""perifem run refuses or bounds what would waste or falsify a run, with the numbers in the message:
the time step (t_end, travel per step), a contact too soft for the weight, a run longer than
time.max_steps, a calibration that cannot reach its restitution; 3D placements and outputs."""
import dataclasses
import math
from pathlib import Path

import pytest
from mpi4py import MPI

from perifem.cli import main
from perifem.contact.calibrate import calibrate_zeta
from perifem.contact.law import PairLaw, kn_from_materials
from perifem.rigid.body import GrainTemplate
from perifem.scene.load import load_scene, validate
from perifem.solver.build import reference_mesh
from perifem.solver.run import run_scene
from perifem.solver.time_step import MAX_TRAVEL

VALIDATION = Path(__file__).parents[1] / "experiments" / "validation"


def _time(scene, **changes):
    return dataclasses.replace(scene, time=dataclasses.replace(scene.time, **changes))


def _cube_scene(tmp_path: Path, Kn: float, contact: dict | None = None, **time) -> object:
    """One rigid branched cube resting in a box, its placement CSV with spaces after the commas.

    Tsuji's damping ratio (``zeta_from = "formula"``) unless ``contact`` says otherwise: the
    calibration collision of two cubes at the expected impact speed needs a stiffer contact."""
    contact = {"zeta_from": "formula", **(contact or {})}
    (tmp_path / "cube.csv").write_text("x, y, z, qw, qx, qy, qz\n0.002, 0.002, 0.0021, 1, 0, 0, 0\n")
    return validate({
        "packing": {"dim": 3, "container": [0, 0, 0, 0.004, 0.004, 0.005]},
        "model": {"kind": "rigid"},
        "materials": {"m": {"rho": 1000.0, "K": 1e8}},
        "grains": [{"name": "cube", "family": "branched_cube", "size": 1.5e-3, "mesh_size": 7e-4,
                    "material": "m", "placement": "cube.csv"}],
        "walls": [{"kind": "box", "name": "box"}],
        "contact": {"Kn": Kn, "friction": 0.0, **contact},
        "time": {"t_end": 4e-3, **time}, "output": {"every": 5},
    }, source="cube", base_dir=tmp_path)


def test_3d_placement_with_spaces_runs_and_claims_the_pngs_it_writes(tmp_path, capsys):
    scene = _cube_scene(tmp_path, 1e18)
    s = run_scene(scene, tmp_path / "out", max_steps=3, comm=MPI.COMM_SELF)
    assert s["steps"] == 3 and sorted(Path(p).name for p in s["png"]) == ["final.png", "initial.png"]
    v = math.sqrt(2 * 9.81 * 0.005)  # free fall over the container height
    assert s["dt"] == pytest.approx(MAX_TRAVEL * 0.95 * 7e-4 / v, rel=1e-12)  # far below the contact limit
    assert s["dt_limit"] > 10 * s["dt"]
    assert all(Path(p).stat().st_size > 0 for p in s["png"])
    log = capsys.readouterr().err
    assert "wrote" in log and "initial.png, final.png" in log


def test_contact_too_soft_for_the_weight_is_refused_or_warned(tmp_path, capsys):
    scene = _cube_scene(tmp_path, 1e12)
    with pytest.raises(ValueError, match=r"contact cube-box: Kn = 1e\+12 cannot hold the weight of one grain "
                                         r"'cube' \(\d\.\d+e-05 N\): even all its \d+ boundary nodes pressed "
                                         r"Rc = 0.000665 m in give \d\.\d+e-10 N; raise contact.Kn \(to at least 1e\+17\)"):
        run_scene(scene, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    assert not (tmp_path / "out").exists()
    forced = _cube_scene(tmp_path, 1e12, dt=1e-4, force_dt=True)
    run_scene(forced, tmp_path / "forced", max_steps=1, comm=MPI.COMM_SELF)
    assert "warning: contact cube-box: Kn = 1e+12 cannot hold the weight" in capsys.readouterr().err


def test_dt_is_capped_by_t_end_and_by_the_travel_bound(tmp_path):
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    short = run_scene(_time(scene, steps=None, t_end=1e-9), tmp_path / "short", quiet=True, comm=MPI.COMM_SELF)
    assert short["steps"] == 1 and short["dt"] == 1e-9
    fast = dataclasses.replace(scene, grains=tuple(dataclasses.replace(g, velocity=(1000.0 * g.velocity[0], 0.0))
                                                   for g in scene.grains),
                               contact=dataclasses.replace(scene.contact, restitution=1.0))
    s = run_scene(fast, tmp_path / "fast", quiet=True, max_steps=2, comm=MPI.COMM_SELF)
    rc = 0.95 * scene.grains[0].mesh_size
    assert s["dt"] == pytest.approx(MAX_TRAVEL * rc / 1000.0, rel=1e-12)  # relative speed 1 km/s
    assert s["dt"] < 0.2 * s["dt_limit"]
    with pytest.raises(ValueError, match=r"time.dt = 1e-07 s exceeds the travel bound 1\.9e-08 s \(a grain at "
                                         r"the expected impact speed 1000 m/s moves 0.1 Rc = 1\.9e-05 m per step\)"):
        run_scene(_time(fast, dt=1e-7), tmp_path / "given", quiet=True, comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match=r"time.dt = 1e-06 s exceeds time.t_end = 5e-07 s"):
        run_scene(_time(scene, steps=None, t_end=5e-7, dt=1e-6), tmp_path / "long", quiet=True, comm=MPI.COMM_SELF)


def test_run_above_max_steps_is_refused_before_any_work(tmp_path, capsys):
    """Kn = 1e40 (2D, rigid): 3.75e11 steps; refused before the calibration and before any output."""
    assert main(["run", str(VALIDATION / "two_grain_collision.toml"), "--out", str(tmp_path / "o"), "--quiet",
                 "-o", "contact.kn_from=", "-o", "contact.Kn=1e40", "-o", "time.steps=", "-o", "time.t_end=0.004"]) == 2
    err = capsys.readouterr().err
    assert "the run needs 3.751e+11 steps of dt = 1.066e-14 s (the undamped bound) to reach time.t_end = 0.004 s, " \
           "above time.max_steps = 10000000" in err
    assert "calibrat" not in err and not (tmp_path / "o").exists()
    pd = _time(load_scene(VALIDATION / "pd_two_disks.toml"), max_steps=100)
    with pytest.raises(ValueError, match=r"the run needs 3000 steps .* to reach time.steps = 3000, above "
                                         r"time.max_steps = 100"):
        run_scene(pd, tmp_path / "pd", quiet=True, comm=MPI.COMM_SELF)


def test_calibration_that_cannot_reach_its_restitution_raises():
    """At Kn = 1e40 the collision step is so small that the grains never meet in the allowed steps:
    formerly zeta = 0 came back without a word."""
    g = load_scene(VALIDATION / "two_grain_collision.toml").grains[0]
    ref = reference_mesh(g)
    disk = GrainTemplate.from_mesh(ref.points, ref.cells, 1200.0)
    law = PairLaw(1e40, 0.95 * g.mesh_size, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"two-grain collision at 1 m/s did not end in 2000 steps of \d\.\d+e-\d+ s "
                                         r"\(no contact yet; Kn = 1e\+40"):
        calibrate_zeta(0.5, disk, law, 1.0, max_steps=2000)
    sound = PairLaw(kn_from_materials(2e9, 2e9, g.horizon), 0.95 * g.mesh_size, 0.0, 0.0)  # still calibrates
    assert calibrate_zeta(0.5, disk, sound, 1.0)[1] == pytest.approx(0.5, rel=0.01)


def test_a_calibration_collision_passing_through_is_refused_or_warned(tmp_path, capsys):
    """Kn = 1e18 holds the resting cube's weight but not two cubes meeting at the expected impact
    speed (free fall over the box, 0.31 m/s): in the calibration collision the cubes pass through
    each other, which stops it at once with the numbers (``time.force_dt``: warned, Tsuji's ratio
    kept)."""
    calibrated = {"zeta_from": "calibrated"}
    with pytest.raises(ValueError, match=r"two-grain collision at 0.3132 m/s: the grains passed through each "
                                         r"other \(contact too soft, Kn = 1e\+18, Rc = 0.000665 m\): raise contact.Kn"):
        run_scene(_cube_scene(tmp_path, 1e18, calibrated), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    forced = run_scene(_cube_scene(tmp_path, 1e18, calibrated, dt=1e-5, force_dt=True), tmp_path / "forced",
                       max_steps=1, comm=MPI.COMM_SELF)
    assert "the damping calibration failed" in capsys.readouterr().err
    zeta = forced["contact_zeta"]["cube-box"]
    assert zeta == pytest.approx(-math.log(0.9) / math.sqrt(math.pi**2 + math.log(0.9) ** 2), rel=1e-12)  # e = 0.9


def test_progress_eta_counts_this_leg_and_the_end_time():
    from perifem.solver.report import progress

    # 100 steps of this leg (from step 900, a resume) in 10 s: 0.1 s a step, 1000 steps left
    assert progress(1000, 2000, 1.0, 0.0, 0, 10.0, leg=(900, 0.9)).endswith("ETA 100 s")
    # an adaptive run with a large step budget: 0.1 s simulated in 10 s, 0.5 s to t_end
    assert progress(1000, 10**9, 1.0, 0.0, 0, 10.0, leg=(900, 0.9), t_end=1.5).endswith("ETA 50 s")
