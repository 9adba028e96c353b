"""The built-in demo: its certified accessibility bracket is consistent with the sampled value, its
grains start in free fall (analytic momentum), and its pile settles."""
import pytest
from mpi4py import MPI

from perifem.demo import DEMO_SCENE, demo_accessibility, run_demo

GRAIN = DEMO_SCENE["grains"][0]
RHO = DEMO_SCENE["materials"][GRAIN["material"]]["rho"]
G = -DEMO_SCENE["loads"]["gravity"][1]
SIZE, WIDTH = GRAIN["size"], 0.25 * GRAIN["size"]  # cross hook 1, arm 1, width 0.25 (nominal), scaled
# two bars of 2 arm x width with the centre counted once, and four hooks of hook x width
CROSS_AREA = 4 * SIZE * WIDTH - WIDTH ** 2 + 4 * SIZE * WIDTH


def test_demo_certified_bracket_holds_the_sampled_upper_estimate():
    acc = demo_accessibility(width=1e-2)
    sampled, certified = acc["sampled"], acc["certified"]
    lo, hi = certified["inaccessibility_bracket"]
    # the sampled value is an upper estimate of I (missed rotations only lose covered area), so it
    # cannot fall below a certified lower bound; the bracket meets the requested width
    assert lo <= sampled["inaccessibility"] + 1e-12
    assert 0 < hi - lo <= 1e-2 or hi == lo
    assert lo > 0  # hook 1: the caps' pockets are inaccessible
    assert sampled["grain_area"] == pytest.approx(CROSS_AREA / SIZE ** 2, rel=1e-12)
    assert sampled["accessibility"] + sampled["inaccessibility"] + sampled["grain_area"] / sampled["hull_area"] == \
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
