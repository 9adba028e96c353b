"""Kinematic interlocking (escape to infinity in (x, y, theta)) on constructed configurations."""
import math

import numpy as np
import pytest
import shapely
import shapely.affinity as af

from perifem.measures import entangled_pairs
from perifem.measures.interlock import escape, interlocked_pairs, locked_grains, translation_escapes
from perifem.shapes import get_family

WIDTH = 0.4
POCKET = get_family("cross").make({"hook": 1.76, "arm": 1.2, "width": WIDTH})  # deep pockets, narrow mouths
KEY = get_family("cross").make({"hook": 1.0, "arm": 1.0, "width": WIDTH})


def _cap_in_pocket() -> shapely.Polygon:
    """KEY turned 45 deg with its -x cap inside POCKET's (+x, +y) pocket, its arm through the mouth.

    The pocket is the square [w/2, 1.2]^2 between two arms; the cap (1.0 long) lies across the
    diagonal at its middle; the mouth between the two caps of POCKET is (1.2 - 0.88) sqrt 2 = 0.45
    wide: the arm (0.4) passes, the cap does not.
    """
    t = (WIDTH / 2 + 1.2) / 2  # cap centre on the diagonal (x = y = t)
    d = t * math.sqrt(2) + 1.0 + WIDTH / 2
    return af.translate(af.rotate(KEY, 45, origin=(0, 0)), d / math.sqrt(2), d / math.sqrt(2))


def _touching_from_the_right(fixed, moving, y):
    """``moving`` at height ``y``, slid in from the right until it touches ``fixed`` (bisection)."""
    lo, hi = 0.0, 5.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fixed.intersection(af.translate(moving, mid, y)).area > 0 else (lo, mid)
    return af.translate(moving, hi, y)


def test_hooked_crosses_locked_cap_in_pocket_are_interlocked():
    key = _cap_in_pocket()
    assert POCKET.intersection(key).area == 0 and POCKET.distance(key) < 0.01  # placed free, nearly touching
    assert not translation_escapes(key, POCKET)
    assert escape(key, POCKET).interlocked
    # Definition 3 counts the pair too: there the two measures agree
    assert entangled_pairs(np.array([POCKET, key]), tolerance=0.0).n_pairs == 1


def test_the_same_crosses_side_by_side_touching_are_not_interlocked():
    key = _touching_from_the_right(POCKET, KEY, 1.45)  # KEY's cap in POCKET's mouth, against its +y cap
    assert POCKET.distance(key) < 1e-12
    tangle = entangled_pairs(np.array([POCKET, key]), tolerance=0.0)
    assert tangle.n_pairs == 1  # a hull-overlap pair ...
    assert escape(key, POCKET).verdict == "free"  # ... that slides apart
    result = interlocked_pairs(np.array([POCKET, key]))
    assert result.pairs.tolist() == [[0, 1]] and result.n_interlocked == 0


def test_disk_inside_a_closed_ring_is_interlocked_but_escapes_a_wide_c_shape():
    disk = shapely.Point(0.1, -0.05).buffer(0.5, quad_segs=32)
    ring = get_family("cshape").make({"mouth": 0.0, "inner": 0.75})
    assert escape(disk, ring).interlocked
    c_wide = get_family("cshape").make({"mouth": math.radians(120), "inner": 0.75})
    assert escape(disk, c_wide).verdict == "free"  # mouth chord 1.3 > disk diameter 1.0


def test_overlapping_grains_get_no_verdict_and_bad_input_is_refused():
    a = shapely.box(0, 0, 1, 1)
    assert escape(shapely.box(0.5, 0.5, 1.5, 1.5), a).verdict == "overlapping"
    with pytest.raises(ValueError, match="clearance"):
        escape(a, shapely.box(2, 0, 3, 1), clearance=-1.0)
    with pytest.raises(ValueError, match="erodes the whole grain"):
        escape(a, shapely.box(2, 0, 3, 1), clearance=0.6)


def test_a_disk_caged_by_its_neighbours_is_locked_until_the_cage_opens():
    centres = np.array([[0.0, 0.0]] + [[math.cos(a), math.sin(a)] for a in np.arange(6) * math.pi / 3])
    disks = np.array([shapely.Point(c).buffer(0.5, quad_segs=32) for c in 1.0001 * centres])
    full = locked_grains(disks, reach=0.01)
    assert full.locked[0] and full.neighbours[0] == 6
    assert not full.locked[1:].any()  # the outer disks have open sides
    # one neighbour taken away leaves a gap of sqrt 3 - 1 = 0.73 < 1: still caged; three open it
    assert locked_grains(disks[[0, 2, 3, 4, 5, 6]], reach=0.01).locked[0]
    assert locked_grains(disks[[0, 4, 5, 6]], reach=0.01).verdict[0] == "free"


def test_walls_are_obstacles_of_the_pile_test():
    # a disk in a slot between two others on the floor: free upwards; a lid on top locks it
    disks = np.array([shapely.Point(x, 0.5).buffer(0.5, quad_segs=32) for x in (-1.0001, 0.0, 1.0001)])
    floor = ((0.0, 0.0), (0.0, 1.0))
    assert locked_grains(disks, reach=0.01, walls=[floor]).verdict[1] == "free"
    lid = ((0.0, 1.0001), (0.0, -1.0))
    assert locked_grains(disks, reach=0.01, walls=[floor, lid]).locked[1]


def _bent_corridor():
    """A disk of radius 0.5 at the origin in a corridor 1.1 high, closed on the left, that turns up
    into a shaft 1.95 wide, walled up to y = 3."""
    disk = shapely.Point(0, 0).buffer(0.5, quad_segs=32)
    walls = shapely.union_all([shapely.box(-3, -2, 2.5, -0.55),  # floor of the corridor and the shaft
                               shapely.box(-3, 0.55, 0.05, 3),  # ceiling of the corridor
                               shapely.box(-3, -2, -0.6, 3),  # its closed left end
                               shapely.box(2.0, -2, 2.5, 3)])  # the shaft's right wall
    return disk, walls


def test_a_disk_that_must_turn_a_corner_escapes_by_a_checked_motion():
    # No straight translation frees the disk (asserted), and it is not caged (right, then up the
    # shaft): the straight-sweep test cannot say free and a certified cage test cannot say
    # interlocked, so without a motion the verdict could only be undetermined.
    disk, walls = _bent_corridor()
    assert not translation_escapes(disk, walls)
    result = escape(disk, walls)
    assert result.verdict == "free" and result.motion is not None
    q = result.motion
    assert np.allclose(q[0], 0) and q[-1, 0] > 0.4  # from where it is, along the corridor
    # the motion, checked independently: fine samples of each straight segment miss the walls,
    # and a straight translation frees the disk from its end
    s = np.linspace(0, 1, 50)[:, None]
    for a, b in zip(q[:-1], q[1:]):
        for x, y, _ in a + s * (b - a):
            assert af.translate(disk, x, y).intersection(walls).area == 0
    assert translation_escapes(af.translate(disk, q[-1, 0], q[-1, 1]), walls)


def test_checked_motions_refuse_a_path_through_an_obstacle():
    from perifem.measures.motion import free_motion

    disk, walls = _bent_corridor()
    up = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # straight into the ceiling
    assert not free_motion(disk, walls, up, rho=0.5)
    along = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.7, 1.5, 0.0]])  # right, then up the shaft
    assert free_motion(disk, walls, along, rho=0.5)
    bar = shapely.box(-0.9, -0.2, 0.9, 0.2)  # a bar 1.8 long turning in the 1.1-high corridor hits it
    assert not free_motion(bar, walls, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]]), rho=math.hypot(0.9, 0.2))
