"""Seeded random packings: no overlaps, reproducible, impossible requests refused."""
import numpy as np
import pytest
import shapely

from perifem.packing.random_2d import random_packing
from perifem.shapes import get_family


def _cross(size=1e-3):
    return shapely.affinity.scale(get_family("cross").make({"hook": 0.75}), size, size, origin=(0, 0))


def test_packing_has_no_overlap_keeps_gap_and_fits():
    grain, gap = _cross(), 1e-4
    p = random_packing(grain, 60, (0, 0, 0.02, 0.05), seed=3, packing_fraction=0.12, gap=gap)
    polys = p.polygons(grain)
    assert len(polys) == 60
    tree = shapely.STRtree(polys)
    i, j = tree.query(polys, predicate="dwithin", distance=gap * (1 - 1e-9))
    assert np.all(i == j)  # nothing closer than the gap but each grain to itself
    bounds = shapely.bounds(polys)
    assert bounds[:, 0].min() >= gap - 1e-15 and bounds[:, 2].max() <= 0.02 - gap + 1e-15
    assert bounds[:, 1].min() >= gap - 1e-15 and bounds[:, 3].max() <= p.fill_height - gap + 1e-15
    assert p.packing_fraction == pytest.approx(60 * grain.area / (0.02 * p.fill_height))
    assert p.packing_fraction == pytest.approx(0.12)
    # grain areas are preserved by the rigid placement
    np.testing.assert_allclose(shapely.area(polys), grain.area, rtol=1e-12)


def test_packing_is_reproducible_by_seed():
    grain = _cross()
    a = random_packing(grain, 20, (0, 0, 0.02, 0.04), seed=7)
    b = random_packing(grain, 20, (0, 0, 0.02, 0.04), seed=7)
    c = random_packing(grain, 20, (0, 0, 0.02, 0.04), seed=8)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.angles, b.angles)
    assert not np.allclose(a.positions, c.positions)


@pytest.mark.parametrize("kwargs,fragment", [
    ({"count": 400, "container": (0, 0, 0.02, 0.05), "packing_fraction": 0.5}, "does not fit the container height"),
    ({"count": 200, "container": (0, 0, 0.02, 0.2), "packing_fraction": 0.4}, "placed only"),
    ({"count": 3, "container": (0, 0, 0.002, 0.05)}, "does not fit the"),
    ({"count": 0, "container": (0, 0, 0.02, 0.05)}, "count = 0 must be >= 1"),
    ({"count": 3, "container": (0, 0, 0.02, 0.05), "packing_fraction": 1.2}, "packing_fraction = 1.2 is outside"),
    ({"count": 3, "container": (0, 0, 0.02, 0.05), "gap": -1.0}, "gap = -1 must be >= 0"),
    ({"count": 3, "container": (0, 0, -0.02, 0.05)}, "positive extent"),
])
def test_impossible_requests_are_refused(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        random_packing(_cross(), seed=1, max_attempts_per_grain=512, **kwargs)


def test_packing_avoids_obstacles():
    grain, gap = _cross(), 1e-4
    wall = shapely.box(0.0, 0.0, 0.02, 0.01)  # a block filling the bottom
    p = random_packing(grain, 10, (0, 0, 0.02, 0.04), seed=2, gap=gap, obstacles=[wall])
    polys = p.polygons(grain)
    assert shapely.distance(polys, wall).min() >= gap * (1 - 1e-9)
