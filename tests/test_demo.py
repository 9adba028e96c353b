"""The built-in demo scene: valid, and its grains start in free fall (analytic momentum)."""
import pytest
from mpi4py import MPI

from perifem.demo import DEMO_SCENE, run_demo
from perifem.scene.load import validate


def test_demo_scene_is_valid():
    scene = validate(DEMO_SCENE, source="demo")
    assert scene.grains[0].count == 50 and scene.time.steps == 50000


def test_demo_starts_in_free_fall(tmp_path):
    s = run_demo(tmp_path, steps=300, quiet=True, comm=MPI.COMM_SELF)
    # no grain touches anything yet: total momentum is -M g t exactly (M = 50 rho |D|)
    mass = 50 * 1200.0 * (4 * 1e-3 * 0.25e-3 - 0.25e-3 ** 2 + 4 * 1e-3 * 0.25e-3)
    assert s["momentum_final"][1] == pytest.approx(-mass * 2000.0 * s["simulated_time"], rel=1e-9)
    assert abs(s["momentum_final"][0]) < 1e-12 * mass
    assert s["height_change"] == pytest.approx(0.5 * 2000.0 * s["simulated_time"] ** 2, rel=1e-3)
    assert (tmp_path / "summary.json").exists() and (tmp_path / "walls.csv").exists()
