"""perifem run: peridynamic grains with contact and walls, end to end from scene files."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.cli import main
from perifem.scene.load import load_scene
from perifem.solver.run import run_scene

VALIDATION = Path(__file__).parents[1] / "experiments" / "validation"


def _out(tmp_path_factory, comm):
    return Path(comm.bcast(str(tmp_path_factory.mktemp("run")) if comm.rank == 0 else None))


@pytest.mark.mpi
def test_elastic_collision_conserves_momentum_and_energy(tmp_path_factory):
    comm = MPI.COMM_WORLD
    out = _out(tmp_path_factory, comm)
    s = run_scene(load_scene(VALIDATION / "pd_two_disks.toml"), out, quiet=True, comm=comm)
    p0, p1 = np.array(s["momentum_initial"]), np.array(s["momentum_final"])
    grain_momentum = 2 * (s["kinetic_energy_initial"] / 2) / 0.5  # |m v| of one disk, v = 0.5 m/s
    assert np.abs(p1 - p0).max() < 1e-12 * grain_momentum
    # the disks bounced: kinetic energy came back, the rest sits in vibration (elastic + kinetic)
    e1 = s["kinetic_energy_final"] + s["elastic_energy_final"]
    assert e1 == pytest.approx(s["kinetic_energy_initial"], rel=1e-2)
    if comm.rank == 0:
        import csv

        rows = list(csv.DictReader(open(out / "energy.csv")))
        contact_seen = [float(r["elastic"]) for r in rows]
        assert max(contact_seen) > 0  # the grains deformed on impact
        assert json.loads((out / "summary.json").read_text())["steps"] == 3000
    # the same short trajectory on one rank: energies agree to a tight stated tolerance (1e-9
    # relative; summation order differs between rank counts, so not bit for bit)
    serial = run_scene(load_scene(VALIDATION / "pd_two_disks.toml"), out / f"serial{comm.rank}", quiet=True,
                       comm=MPI.COMM_SELF)
    for key in ("kinetic_energy_final", "elastic_energy_final", "deepest_penetration_ratio"):
        assert s[key] == pytest.approx(serial[key], rel=1e-9), key


def test_grains_move_apart_after_bounce(tmp_path):
    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    s = run_scene(scene, tmp_path, quiet=True, comm=MPI.COMM_SELF)
    # total momentum zero, but each grain reversed: the final KE is that of receding grains
    assert abs(s["momentum_final"][0]) < 1e-15
    assert s["kinetic_energy_final"] > 0.95 * s["kinetic_energy_initial"]
    assert s["grains"] == 2 and s["nodes"] == 246 and s["bonds"] > 0
    for key in ("grains", "nodes", "steps", "seconds", "simulated_time", "kinetic_energy_final", "height_max",
                "height_p95", "packing_fraction", "settled", "height_change"):
        assert key in s
    assert s["simulated_time"] == pytest.approx(3000 * s["dt"])
    assert s["deepest_penetration_ratio"] < 1.0 and s["penetration_ok"]  # contact, no pass-through
    assert (tmp_path / "fields.xdmf").exists() and (tmp_path / "initial.png").exists()


def test_dt_above_the_limit_is_refused_before_any_step(tmp_path, capsys):
    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    bad = dataclasses.replace(scene, time=dataclasses.replace(scene.time, dt=1e-6))
    with pytest.raises(ValueError, match=r"time.dt = 1e-06 s exceeds the stable limit .* s"):
        run_scene(bad, tmp_path, quiet=True, comm=MPI.COMM_SELF)
    assert not (tmp_path / "fields.xdmf").exists()


def test_run_command_reports_errors(tmp_path, capsys):
    import shutil

    for csv_file in VALIDATION.glob("collision_*.csv"):
        shutil.copy(csv_file, tmp_path)
    broken = tmp_path / "bad.toml"
    broken.write_text((VALIDATION / "pd_two_disks.toml").read_text().replace("steps = 3000", "stepz = 3000"))
    assert main(["run", str(broken), "--out", str(tmp_path / "o")]) == 2
    assert "unknown key 'time.stepz'" in capsys.readouterr().err


def test_settle_watch_needs_a_sustained_calm_window():
    from perifem.solver.report import SettleWatch

    watch = SettleWatch(1e-9, 0.5)
    energies = {0.0: 1.0, 0.2: 1e-10, 0.4: 1e-10, 0.6: 1e-8, 0.8: 1e-10, 1.0: 1e-10, 1.2: 1e-10, 1.4: 1e-10}
    settled_at = [t for t, e in energies.items() if watch.update(t, lambda e=e: e)]
    assert settled_at[0] == pytest.approx(1.4)  # calm from 0.8, the 0.6 spike reset the window
    assert not SettleWatch(None, 0.5).update(3.0, lambda: 0.0)


def test_overlapping_initial_grains_are_refused(tmp_path):
    import shutil

    shutil.copy(VALIDATION / "pd_two_disks.toml", tmp_path / "s.toml")
    (tmp_path / "collision_left.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    (tmp_path / "collision_right.csv").write_text("x,y,theta\n0.0015,0.0,0.0\n")  # 0.5 mm overlap
    with pytest.raises(ValueError, match=r"grains\[0\].placement row 1 and grains\[1\].placement row 1 overlap"):
        run_scene(load_scene(tmp_path / "s.toml"), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    assert not (tmp_path / "out" / "fields.xdmf").exists()


def test_state_based_grains_collide_elastically(tmp_path):
    from perifem.scene.load import FrozenMap

    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    lps = dataclasses.replace(scene.materials["stiff"], model="lps", G=1.2e9, influence="conical")
    scene = dataclasses.replace(scene, materials=FrozenMap({"stiff": lps}))
    s = run_scene(scene, tmp_path, quiet=True, comm=MPI.COMM_SELF)
    grain_momentum = s["kinetic_energy_initial"] / 0.5
    assert np.abs(np.subtract(s["momentum_final"], s["momentum_initial"])).max() < 1e-12 * grain_momentum
    assert s["kinetic_energy_final"] + s["elastic_energy_final"] == pytest.approx(s["kinetic_energy_initial"], rel=1e-2)
    assert s["deepest_penetration_ratio"] < 1.0  # they did collide


def test_forced_unstable_dt_stops_with_a_clear_error(tmp_path):
    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    bad = dataclasses.replace(scene, time=dataclasses.replace(scene.time, dt=3e-6, force_dt=True, steps=2000),
                              output=dataclasses.replace(scene.output, every=50))
    with pytest.raises(FloatingPointError, match=r"non-finite or runaway positions at step \d+ .* last good fields"):
        run_scene(bad, tmp_path, quiet=True, comm=MPI.COMM_SELF)


def test_summary_has_the_same_keys_for_every_model(tmp_path):
    """Peridynamic, rigid and mixed runs write the same summary.json keys (time-averaged wall
    reactions, grains.csv and bulk.csv for every model)."""
    runs = {"peridynamic": ["pd_two_disks.toml"], "rigid": ["two_grain_collision.toml"],
            "mixed": ["pd_two_disks.toml", "-o", "grains[0].model=rigid"]}
    keys = {}
    for model, (name, *extra) in runs.items():
        out = tmp_path / model
        assert main(["run", str(VALIDATION / name), "--out", str(out), "--quiet", "--max-steps", "20",
                     "-o", "output.xdmf=false", "-o", "output.png=false", *extra]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["model"] == model and (out / "grains.csv").exists() and (out / "bulk.csv").exists()
        keys[model] = set(s)
    assert keys["peridynamic"] == keys["rigid"] == keys["mixed"]
