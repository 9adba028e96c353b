"""The study's pull-out measure of a finished pile (perifem.studies.pile_pullout): grains picked at one
depth, the peak over the grain's weight against the Coulomb force of a squeezed disk, and its cache."""
import json
import math

import numpy as np
import pytest

from perifem.studies.pile_pullout import PULLOUT_KEYS, depth_grains, pile_pullout, pullout_table, with_pullout
from tests.test_pullout import MU, RC, R, SCENE

RHO, G = 1200.0, 9.81


def _squeezed_disk(folder):
    """A finished 'pile' of one disk squeezed between two walls, under gravity."""
    folder.mkdir()
    (folder / "final_disk.csv").write_text(f"x,y,theta,size\n0,0,0,{R}\n")
    (folder / "settled.csv").write_text((folder / "final_disk.csv").read_text())
    (folder / "scene.toml").write_text(SCENE.replace("gravity = [0.0, 0.0]", f"gravity = [0.0, {-G}]"))
    return folder


def test_grains_are_picked_at_one_depth_below_the_top_of_the_middle_third(tmp_path):
    x, y = np.meshgrid(np.arange(6.0), np.arange(5.0))  # 6 columns, 5 rows
    y = y + 0.1 * x  # the middle columns 2 and 3: tops at 4.2 and 4.3
    path = tmp_path / "final_g.csv"
    np.savetxt(path, np.column_stack([x.ravel(), y.ravel(), np.zeros(30)]), delimiter=",", header="x,y,theta",
               comments="")
    xy = np.column_stack([x.ravel(), y.ravel()])
    rows = depth_grains(path, 2, 1.0)  # 1 below the highest middle centre (4.3): y = 3.3 and 3.2
    np.testing.assert_allclose(xy[rows], [[3, 3.3], [2, 3.2]])
    assert xy[depth_grains(path, 1, 0.0)].tolist() == [[3.0, 4.3]]
    with pytest.raises(ValueError, match="depth"):
        depth_grains(path, 1, -1.0)


def test_the_peak_of_a_disk_held_by_friction_is_the_coulomb_force_in_grain_weights(tmp_path):
    folder = _squeezed_disk(tmp_path / "pile")
    entry = pile_pullout(folder, grains=1, depth=0.0, speed=0.05, distance=0.2)
    weight = RHO * math.pi * R**2 * G
    assert entry["grain_weight"] == pytest.approx(weight)
    [peak] = entry["pullout_peaks"]
    assert entry["rows"] == [0] and entry["pulled_grains"] == 1
    assert entry["pullout_peak_weight"] == pytest.approx(peak / weight)
    assert entry["pullout_work_weight"] == pytest.approx(entry["pullout_works"][0] / (weight * R))
    # held by friction only: the peak is MU times the walls' normal force on the disk
    assert peak == pytest.approx(MU * _squeeze(folder), rel=1e-3)
    with pytest.raises(ValueError, match="statistic"):
        pile_pullout(folder, grains=1, statistic="max")


def _squeeze(folder):
    """The walls' normal force on the squeezed disk (N/m), from a pull run of the disk itself."""
    from mpi4py import MPI

    from perifem.scene.load import load_scene
    from perifem.studies.pullout import pull_out

    scene = load_scene(folder / "scene.toml")
    pull_out(scene, [folder / "final_disk.csv"], [("disk", 0)], folder / "check", speed=0.05, distance=2e-5,
             comm=MPI.COMM_SELF)
    walls = np.genfromtxt(folder / "check" / "disk_0" / "walls.csv", delimiter=",", names=True)
    return float(np.abs(walls["left_fx"][-1]) + np.abs(walls["right_fx"][-1]))


def test_the_pullout_cache_measures_once_per_placement_and_setting(tmp_path):
    folder = _squeezed_disk(tmp_path / "pile")
    cache, seen = tmp_path / "pullout.json", []
    settings = {"grains": 1, "depth": 0.0, "speed": 0.05, "distance": 0.1, "statistic": "mean"}
    first = pullout_table([folder], cache, done=lambda f, e: seen.append(f), **settings)[folder]
    assert seen == [folder] and first["pulled_grains"] == 1 and first["code"]
    again = pullout_table([folder], cache, **settings)[folder]  # from the cache
    assert again == first and seen == [folder]
    assert pullout_table([folder], cache, measure=(), **(settings | {"speed": 0.04})) == {}  # other settings: none
    (folder / "final_disk.csv").write_text(f"x,y,theta,size\n0,1e-5,0,{R}\n")  # other placements: none valid
    assert pullout_table([folder], cache, measure=(), **settings) == {}
    assert json.loads(cache.read_text())[str(folder)]["speed"] == 0.05  # kept with the settings it was made at
    with pytest.raises(ValueError, match="unknown settings"):
        pullout_table([folder], cache, pull=1)
    summary = with_pullout({"settled": True}, first)
    assert {k: summary[k] for k in PULLOUT_KEYS} == {k: first[k] for k in PULLOUT_KEYS}
    assert all(with_pullout({}, None)[k] is None for k in PULLOUT_KEYS)
