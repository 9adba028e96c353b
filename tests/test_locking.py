"""Locking measured again from a finished run's final placements (perifem.studies.locking): the run's
own verdicts at the run's resolution, more decided ones with refinement, and the study's rows."""
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.measures.interlock import locked_grains
from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from perifem.studies.bulk import BulkSettings, row_of, settle_scene, study_shapes
from perifem.studies.locking import LOCKING_KEYS, locking_table, pile_locking, pile_polygons, with_locking

DATA = Path(__file__).parent / "data" / "locking_pile"  # scene.toml and final_g.csv of the pile's four grains

DISKS = """
[packing]
dim = 2
container = [-0.01, -0.01, 0.01, 0.01]
[[grains]]
name = "disk"
family = "circle"
size = 1.0e-3
mesh_size = 2.5e-4
material = "m"
placement = "start.csv"
[materials.m]
rho = 1000.0
K = 1.0e7
[model]
kind = "rigid"
[contact]
contact_radius = 1.0e-4
[[walls]]
kind = "plane"
point = [0.0, -0.004]
normal = [0.0, 1.0]
[time]
steps = 1
"""


def _caged_disks(folder: Path) -> np.ndarray:
    """A disk ringed by six touching ones (outlines 3-5e-5 m apart, within the contact radius; the
    meshed outlines lie up to 8e-6 m inside the circles), as a finished run's folder: its scene and
    final placements."""
    folder.mkdir()
    centres = np.array([[0.0, 0.0]] + [[math.cos(a), math.sin(a)] for a in np.arange(6) * math.pi / 3])
    centres *= 2.0e-3 + 3.0e-5
    rows = "x,y,theta\n" + "".join(f"{x!r},{y!r},0.0\n" for x, y in centres)
    (folder / "start.csv").write_text(rows)
    (folder / "scene.toml").write_text(DISKS)
    (folder / "final_disk.csv").write_text(rows.replace("theta", "theta,size").replace(",0.0\n", ",0.0,0.001\n"))
    return centres


def test_a_caged_disk_is_locked_from_its_final_placements(tmp_path):
    centres = _caged_disks(tmp_path / "run")
    polygons, gap, walls = pile_polygons(tmp_path / "run")
    assert gap == 1.0e-4 and len(walls) == 1
    np.testing.assert_allclose([[p.centroid.x, p.centroid.y] for p in polygons], centres, atol=1e-9)
    r = pile_locking(tmp_path / "run", refine=0)
    assert r["grains"] == 7 and r["locked_grains"] == 1 and r["locked_undetermined"] == 0
    assert r["locked_fraction"] == pytest.approx(1 / 7) and r["locked_fraction_upper"] == pytest.approx(1 / 7)
    assert locked_grains(polygons, gap, walls=walls).locked[0]
    with pytest.raises(ValueError, match="refine"):
        pile_locking(tmp_path / "run", refine=-1)


def test_locking_of_a_finished_run_at_its_resolution_is_the_runs_own(tmp_path):
    """A short run of 12 crosses: at refine 0 the locking measures are its summary's, to the count."""
    folder = tmp_path / "pile"
    folder.mkdir()
    (folder / "scene.toml").write_text(settle_scene(study_shapes(3)[1], replace(BulkSettings(), grains=12,
                                                                                width_grains=4.0), 0))
    run_scene(load_scene(folder / "scene.toml"), folder, quiet=True, max_steps=3000, comm=MPI.COMM_SELF)
    summary = json.loads((folder / "summary.json").read_text())
    coarse = pile_locking(folder, refine=0)
    assert {k: coarse[k] for k in LOCKING_KEYS} == {k: summary[k] for k in LOCKING_KEYS}


def test_refinement_decides_a_grain_the_runs_resolution_leaves_open(tmp_path):
    """A grain of a settled column pile (the study's hook-0.25 crosses, replicate 0, in its walled
    box) with the three neighbours within the contact radius: undetermined at the run's
    resolution, locked with one refinement; the cache measures a folder once and again when its
    refinement changes; the study's row takes the refined values."""
    folder = tmp_path / "pile"
    shutil.copytree(DATA, folder)
    coarse, fine = pile_locking(folder, refine=0), pile_locking(folder, refine=1)
    assert coarse["locked_grains"] == 0 and coarse["locked_undetermined"] >= 1
    assert fine["locked_grains"] == 1 and fine["locked_undetermined"] == coarse["locked_undetermined"] - 1
    assert fine["locked_fraction"] == 0.25 and fine["locked_fraction_upper"] == coarse["locked_fraction_upper"]
    cache = tmp_path / "locking.json"
    seen = []
    table = locking_table([folder, tmp_path / "unfinished"], cache, refine=1, root=tmp_path,
                          done=lambda f, e: seen.append(f))
    assert seen == [folder] and table[folder]["locked_grains"] == 1
    assert locking_table([folder], cache, refine=1, root=tmp_path, done=lambda f, e: seen.append(f)) == table
    assert seen == [folder] and "pile" in json.loads(cache.read_text())
    assert locking_table([folder], cache, refine=0, root=tmp_path, measure=()) == {}  # another refine: not valid
    summary = {"grains": 4, "locked_undetermined": 9, "settled": True}
    row = row_of(study_shapes(3)[0], 0, with_locking(summary, table[folder]), "column")
    assert row["lock_refine"] == 1 and row["locked_fraction"] == 0.25
    assert row["locked_undetermined_fraction"] == fine["locked_undetermined"] / 4
    assert with_locking(summary, None)["locked_fraction"] is None and with_locking(summary, None)["settled"]


def test_the_command_line_prints_one_record_per_run(capsys):
    from perifem.studies.locking import main

    assert main([str(DATA), "--refine", "1"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["run"] == str(DATA) and record["locked_grains"] == 1 and record["refine"] == 1
