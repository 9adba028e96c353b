"""Free-standing-column test of ``perifem run`` ([column] duration).

A stack of three disks leaning in a narrow box falls once the side walls go (the column keeps
well under its height); a single disk resting on the floor has nothing to lose (ratio 1). The
column scene keeps the floor face of a box and the planes facing against gravity only.
"""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import build_scene, set_keys, write_placement

from perifem.solver.column import column_scene
from perifem.solver.run import run_scene

SCENE = {
    "packing": {"dim": 2, "container": [-1.3e-3, 0.0, 1.3e-3, 8.0e-3]},
    "model": {"kind": "rigid"},
    "materials": {"stiff": {"rho": 1200.0, "K": 2.0e9}},
    "grains": [{"name": "disk", "family": "circle", "size": 1.0e-3, "mesh_size": 2.5e-4, "material": "stiff",
                "placement": "disks.csv"}],
    "walls": [{"kind": "box", "name": "box"},
              {"kind": "plane", "name": "lid", "point": [0.0, 8.0e-3], "normal": [0.0, -1.0]}],
    "loads": {"gravity": [0.0, -5000.0]},
    "time": {"t_end": 2.0e-3},
    "contact": {"restitution": 0.3, "friction": 0.3},
    "column": {"duration": 6e-3},
    "output": {"every": 2000, "xdmf": False, "png": False},
}


def _scene(tmp_path: Path, rows: list, duration: float = 6e-3):
    write_placement(tmp_path / "disks.csv", rows)
    return build_scene(set_keys(SCENE, {"column.duration": duration}), base_dir=tmp_path)


STACK = [[0.0, 1.2e-3, 0.0], [0.25e-3, 3.25e-3, 0.0], [-0.25e-3, 5.3e-3, 0.0]]


def test_column_scene_keeps_only_the_floor(tmp_path):
    scene = _scene(tmp_path, STACK)
    final = tmp_path / "final_disk.csv"
    final.write_text((tmp_path / "disks.csv").read_text())
    col = column_scene(scene, [final], 1e-3, tmp_path / "column")
    assert [w.kind for w in col.walls] == ["plane"]
    assert col.walls[0].normal == (0.0, 1.0) and col.walls[0].point[1] == 0.0
    assert col.grains[0].count == 3 and col.time.t_end == 1e-3 and col.stop.settle_tolerance is None
    assert col.packing.container[0] < scene.packing.container[0] and col.column.duration is None


@pytest.mark.slow
def test_leaning_stack_collapses_without_side_walls(tmp_path):
    s = run_scene(_scene(tmp_path, STACK), tmp_path / "out", quiet=True)
    assert s["height_max"] > 5.5e-3  # the box held the stack up
    assert s["column_height_ratio"] < 0.75 and s["column_collapse"] > 1.5e-3
    assert s["column_spread"] > 1.5
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["column_height_ratio"] == s["column_height_ratio"]
    assert (tmp_path / "out" / "column" / "summary.json").exists()


@pytest.mark.slow
def test_single_resting_disk_keeps_its_height(tmp_path):
    s = run_scene(_scene(tmp_path, [[0.0, 1.19e-3, 0.0]], duration=1e-3), tmp_path / "out", quiet=True)
    assert s["column_height_ratio"] == pytest.approx(1.0, abs=1e-2)  # to the bounce left at the run's end
    # one grain has no lateral spread: the ratio is undefined, and the disk must not have moved sideways
    assert np.isnan(s["column_spread"])
    settled = np.loadtxt(tmp_path / "out" / "final_disk.csv", delimiter=",", skiprows=1, ndmin=2)
    standing = np.loadtxt(tmp_path / "out" / "column" / "final_disk.csv", delimiter=",", skiprows=1, ndmin=2)
    assert abs(standing[0, 0] - settled[0, 0]) < 1e-4  # m: a tenth of the disk, what the bounce left can move it


def test_column_refuses_a_scene_without_gravity(tmp_path):
    scene = _scene(tmp_path, STACK)
    final = tmp_path / "final_disk.csv"
    final.write_text((tmp_path / "disks.csv").read_text())
    with pytest.raises(ValueError, match="gravity"):
        column_scene(dataclasses.replace(scene, loads=dataclasses.replace(scene.loads, gravity=(0.0, 0.0))),
                     [final], 1e-3, tmp_path / "column")
