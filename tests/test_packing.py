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


# --- lattice packings (perifem.packing.lattice_2d) ----------------------------------------------
from perifem.packing import lattice_packing  # noqa: E402


def _no_grain_within(polys, gap):
    i, j = shapely.STRtree(polys).query(polys, predicate="dwithin", distance=gap * (1 - 1e-6))
    return np.all(i == j)


@pytest.mark.parametrize("family,params", [("cross", {"hook": 0.5}), ("cshape", {}), ("pacman", {})])
@pytest.mark.parametrize("layout,compact", [("square", False), ("hexagonal", False), ("square", True)])
def test_lattice_packing_keeps_the_gap_inside_the_box(family, params, layout, compact):
    size, gap, box = 1e-3, 1e-4, (0.0, 0.0, 0.012, 0.03)
    grain = shapely.affinity.scale(get_family(family).make(params), size, size, origin=(0, 0))
    p = lattice_packing(grain, 25, box, seed=4, gap=gap, layout=layout, compact=compact)
    polys = p.polygons(grain)
    assert len(polys) == 25 and _no_grain_within(polys, gap)
    b = shapely.bounds(polys)
    assert b[:, 0].min() >= gap * (1 - 1e-6) and b[:, 2].max() <= box[2] - gap * (1 - 1e-6)
    assert b[:, 1].min() >= gap * (1 - 1e-6) and b[:, 3].max() + gap == pytest.approx(p.fill_height)
    assert p.packing_fraction == pytest.approx(25 * grain.area / (box[2] * p.fill_height))
    if compact:  # the bottom row rests on the floor, one gap above it
        assert b[:, 1].min() == pytest.approx(gap, rel=0.05)


def test_lattice_spacing_is_the_circumscribed_diameter_plus_gap():
    size, gap = 1e-3, 1e-4
    grain = shapely.affinity.scale(get_family("cross").make({"hook": 1.0}), size, size, origin=(0, 0))
    p = lattice_packing(grain, 3, (0, 0, 0.011, 0.01), seed=1, gap=gap, jitter=0.0)  # one full row of 3
    radius = np.max(np.hypot(*np.asarray(grain.exterior.coords).T))
    step = np.diff(np.sort(p.positions[:, 0]))
    assert np.all(step >= 2 * radius + gap) and np.all(step < (2 * radius + gap) * 1.02)
    np.testing.assert_allclose(p.positions[:, 1], p.positions[0, 1])


def test_compaction_packs_denser_than_the_lattice_and_random_addition():
    size, gap, box = 1e-3, 1e-4, (0.0, 0.0, 0.016, 0.1)
    grain = shapely.affinity.scale(get_family("cross").make({"hook": 0.75}), size, size, origin=(0, 0))
    loose = lattice_packing(grain, 40, box, seed=2, gap=gap)
    dense = lattice_packing(grain, 40, box, seed=2, gap=gap, compact=True)
    assert _no_grain_within(dense.polygons(grain), gap)
    assert dense.fill_height < loose.fill_height
    assert dense.packing_fraction > 0.2  # random sequential addition stalls below this


def test_lattice_packing_is_reproducible_by_seed():
    grain = _cross()
    for compact in (False, True):
        a = lattice_packing(grain, 15, (0, 0, 0.012, 0.04), seed=7, gap=1e-4, compact=compact)
        b = lattice_packing(grain, 15, (0, 0, 0.012, 0.04), seed=7, gap=1e-4, compact=compact)
        c = lattice_packing(grain, 15, (0, 0, 0.012, 0.04), seed=8, gap=1e-4, compact=compact)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.angles, b.angles)
        assert not np.allclose(a.angles, c.angles)


@pytest.mark.parametrize("kwargs,fragment", [
    ({"count": 40}, "count = 40 exceeds the 16 grains"),
    ({"count": 200, "compact": True}, "count = 200 exceeds the"),
    ({"count": 3, "container": (0, 0, 0.002, 0.05)}, "smaller than one lattice cell"),
    ({"count": 0}, "count = 0 must be >= 1"),
    ({"count": 3, "jitter": 1.5}, "jitter = 1.5 is outside"),
    ({"count": 3, "layout": "triangular"}, "layout = 'triangular' must be one of"),
    ({"count": 3, "gap": -1.0}, "gap = -1 must be >= 0"),
])
def test_lattice_overfill_and_bad_input_are_refused(kwargs, fragment):
    kwargs = {"container": (0, 0, 0.012, 0.012), "gap": 1e-4, **kwargs}
    with pytest.raises(ValueError, match=fragment):
        lattice_packing(_cross(), seed=1, **kwargs)


def test_lattice_packing_avoids_obstacles():
    grain, gap = _cross(), 1e-4
    block = shapely.box(0.0, 0.0, 0.006, 0.008)  # fills the bottom left
    for compact in (False, True):
        p = lattice_packing(grain, 12, (0, 0, 0.012, 0.04), seed=3, gap=gap, obstacles=[block], compact=compact)
        polys = p.polygons(grain)
        assert shapely.distance(polys, block).min() >= gap * (1 - 1e-6) and _no_grain_within(polys, gap)


def test_deposition_start_has_the_requested_bulk_fraction_for_every_shape(tmp_path):
    """The bulk fraction of a dilute deposition start (measured as runs measure it: two grain
    sizes below the surface and from the walls) is the request for crosses and pacmen alike; a
    random start whose fill height follows the request overshoots by a shape-dependent amount."""
    from perifem.measures.fraction import windowed_fraction
    from perifem.packing import deposition_packing

    box, phi0, n = (0.0, 0.0, 0.02, 0.2), 0.15, 70

    def bulk(packing, grain):
        return windowed_fraction(packing.polygons(grain), box[0], box[2], box[1]).phi

    for family, params in (("cross", {"hook": 0.25}), ("cross", {"hook": 1.25}), ("pacman", {"mouth": np.pi / 2})):
        grain = shapely.affinity.scale(get_family(family).make(params), 1e-3, 1e-3, origin=(0, 0))
        phi = np.mean([bulk(deposition_packing(grain, n, box, packing_fraction=phi0, seed=s), grain) for s in (0, 1)])
        assert phi == pytest.approx(phi0, rel=0.08), (family, params)
    start = deposition_packing(grain, n, box, packing_fraction=phi0, seed=0)
    start.write_csv(tmp_path / "start.csv", 1e-3)  # a scene's placement file
    rows = np.loadtxt(tmp_path / "start.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(rows[:, :3], np.column_stack([start.positions, start.angles]))
    fill = random_packing(grain, n, box, packing_fraction=phi0, seed=0)  # the last grain: a pacman
    assert bulk(fill, grain) > 1.05 * phi0
    with pytest.raises(ValueError, match="holds no bulk"):
        deposition_packing(shapely.box(-1e-3, -1e-3, 1e-3, 1e-3), 5, (0, 0, 0.005, 0.1), packing_fraction=0.1, seed=1)
