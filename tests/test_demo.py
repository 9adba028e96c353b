"""The built-in demo: its accessibility half brackets the exact value, its grains start in free
fall (analytic momentum), and its pile settles."""
import pytest
from mpi4py import MPI

from perifem.demo import DEMO_SCENE, demo_accessibility, run_demo

GRAIN = DEMO_SCENE["grains"][0]
RHO = DEMO_SCENE["materials"][GRAIN["material"]]["rho"]
G = -DEMO_SCENE["loads"]["gravity"][1]
SIZE, WIDTH = GRAIN["size"], 0.25 * GRAIN["size"]  # cross hook 1, arm 1, width 0.25 (nominal), scaled
# two bars of 2 arm x width with the centre counted once, and four hooks of hook x width
CROSS_AREA = 4 * SIZE * WIDTH - WIDTH ** 2 + 4 * SIZE * WIDTH


def test_demo_certified_bracket_holds_the_exact_value():
    acc = demo_accessibility(pixel=0.04)
    exact, certified = acc["exact"], acc["certified"]
    lo, hi = certified["inaccessibility_bracket"]
    assert lo <= exact["inaccessibility"] <= hi
    assert hi - lo < 0.5  # a bracket, not the trivial [0, 1]
    assert exact["grain_area"] == pytest.approx(CROSS_AREA / SIZE ** 2, rel=1e-12)
    assert exact["accessibility"] + exact["inaccessibility"] + exact["grain_area"] / exact["hull_area"] == \
        pytest.approx(1.0, abs=1e-9)


def test_demo_starts_in_free_fall(tmp_path):
    s = run_demo(tmp_path, steps=30, quiet=True, accessibility=False, comm=MPI.COMM_SELF)
    # no grain touches anything yet (the lowest row reaches the floor within 60 steps): momentum is -M g t exactly (M = count rho |D|)
    mass = GRAIN["count"] * RHO * CROSS_AREA
    assert s["contacts"] == 0
    assert s["momentum_final"][1] == pytest.approx(-mass * G * s["simulated_time"], rel=1e-9)
    assert abs(s["momentum_final"][0]) < 1e-12 * mass
    assert s["height_change"] == pytest.approx(0.5 * G * s["simulated_time"] ** 2, rel=1e-3)


@pytest.mark.slow
def test_demo_pile_settles(tmp_path):
    s = run_demo(tmp_path, quiet=True, accessibility=False, comm=MPI.COMM_SELF)
    assert s["settled"] and s["simulated_time"] < DEMO_SCENE["time"]["t_end"]
    assert s["height_max"] < s["height_max_initial"] and s["packing_fraction"] > s["packing_fraction_initial"]
    for name in ("fields.xdmf", "summary.json", "final.png"):
        assert (tmp_path / name).exists()
