"""Measures: rigid pose fit, contact graph and coordination, entangled pairs (Definition 3)."""
from types import SimpleNamespace

import numpy as np
import pytest
import shapely
import shapely.affinity
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from perifem.measures import area_fraction, coordination, entangled_pairs, grain_polygons, rigid_fit, rotation_angle
from perifem.measures.contacts import force_pairs, scene_planes
from perifem.measures.fraction import windowed_fraction
from perifem.shapes import get_family


def _random_rotations(rng, n, dim):
    if dim == 2:
        a = rng.uniform(-np.pi, np.pi, n)
        return np.stack([np.stack([np.cos(a), -np.sin(a)], -1), np.stack([np.sin(a), np.cos(a)], -1)], -2)
    return Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_fit_recovers_an_exact_rigid_motion(dim):
    rng = np.random.default_rng(dim)
    sizes = np.array([3, 17, 40, 5, 9])  # different node counts per grain
    grain = rng.permutation(np.repeat(np.arange(len(sizes)), sizes))  # nodes in any order
    ref = rng.normal(size=(len(grain), dim)) * 1e-3
    R, t = _random_rotations(rng, len(sizes), dim), rng.normal(size=(len(sizes), dim)) * 1e-2
    cur = np.einsum("nij,nj->ni", R[grain], ref) + t[grain]
    Rf, tf, rms = rigid_fit(ref, cur, grain)
    np.testing.assert_allclose(Rf, R, atol=1e-12)
    np.testing.assert_allclose(tf, t, atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rf), 1.0, atol=1e-12)
    assert np.all(rms < 1e-15)
    # a single grain without an index array: unbatched results
    R1, t1, r1 = rigid_fit(ref[grain == 2], cur[grain == 2])
    np.testing.assert_allclose(R1, R[2], atol=1e-12)
    np.testing.assert_allclose(t1, t[2], atol=1e-14)
    assert r1 < 1e-15


def test_rigid_fit_is_the_weighted_least_squares_pose_under_noise():
    rng = np.random.default_rng(5)
    # 2D: the fitted angle minimises the weighted residual (brute-force 1D minimisation)
    ref = rng.normal(size=(30, 2))
    w = rng.uniform(0.2, 2.0, 30)
    cur = ref @ np.array([[0.6, -0.8], [0.8, 0.6]]).T + [1.0, -2.0] + 0.05 * rng.normal(size=(30, 2))
    R, t, rms = rigid_fit(ref, cur, weights=w)

    def cost(a):
        c, s = np.cos(a), np.sin(a)
        Q = np.array([[c, -s], [s, c]])
        pc, qc = np.average(ref, 0, w), np.average(cur, 0, w)
        r = (ref - pc) @ Q.T + qc - cur
        return np.sum(w * np.sum(r * r, 1)) / w.sum()

    best = minimize_scalar(cost, bounds=(0.5, 1.4), method="bounded", options={"xatol": 1e-12})
    assert rotation_angle(R) == pytest.approx(best.x, abs=1e-7)
    assert rms == pytest.approx(np.sqrt(best.fun), rel=1e-9)
    assert 0.02 < rms < 0.1  # the noise level, not zero
    # 3D, several grains: scipy's align_vectors on the centred points gives the same rotations
    grain = np.repeat([0, 1], [25, 12])
    ref3 = rng.normal(size=(37, 3))
    Rt = _random_rotations(rng, 2, 3)
    cur3 = np.einsum("nij,nj->ni", Rt[grain], ref3) + 0.05 * rng.normal(size=(37, 3))
    R3, t3, _ = rigid_fit(ref3, cur3, grain)
    for g in (0, 1):
        p, q = ref3[grain == g], cur3[grain == g]
        rot, _ = Rotation.align_vectors(q - q.mean(0), p - p.mean(0))
        np.testing.assert_allclose(R3[g], rot.as_matrix(), atol=1e-10)
        np.testing.assert_allclose(t3[g], q.mean(0) - R3[g] @ p.mean(0), atol=1e-12)


def test_rigid_fit_refuses_bad_input():
    with pytest.raises(ValueError, match="current_points has shape"):
        rigid_fit(np.zeros((4, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="grain 1 has no nodes"):
        rigid_fit(np.zeros((4, 2)), np.zeros((4, 2)), np.array([0, 0, 2, 2]))


def test_grain_polygons_place_the_outline_at_fitted_poses():
    cross = get_family("cross").make({"hook": 0.5})
    ref = np.asarray(cross.exterior.coords)
    a, z = np.array([0.3, -2.0]), np.array([[1.0, 2.0], [-3.0, 0.5]])
    cur = np.concatenate([ref @ np.array([[np.cos(x), -np.sin(x)], [np.sin(x), np.cos(x)]]).T + s
                          for x, s in zip(a, z)])
    R, t, _ = rigid_fit(np.tile(ref, (2, 1)), cur, np.repeat([0, 1], len(ref)))
    from_matrices, from_angles = grain_polygons(cross, R, t), grain_polygons([cross], a, z, kind=[0, 0])
    assert shapely.equals_exact(from_matrices, from_angles, tolerance=1e-12).all()
    np.testing.assert_allclose(shapely.area(from_angles), cross.area, rtol=1e-12)
    np.testing.assert_allclose(shapely.get_coordinates(from_angles[1]), cur[len(ref):], atol=1e-12)


def _crosses(angle, shift, hook=0.5):
    cross = get_family("cross").make({"hook": hook})
    return grain_polygons(cross, np.array([0.0, angle]), np.array([[0.0, 0.0], shift]))


def test_interlocked_crosses_are_entangled_apart_or_overlapping_ones_are_not():
    d = 1.8 / np.sqrt(2)  # second cross turned 45 deg, its arm in the first's notch
    interlocked = _crosses(np.pi / 4, [d, d])
    assert not shapely.intersects(*interlocked)
    e = entangled_pairs(interlocked)
    np.testing.assert_array_equal(e.pairs, [[0, 1]])
    assert e.fraction == 1.0 and e.hull_overlap[0] > 0.3
    far = entangled_pairs(_crosses(np.pi / 4, [4.0, 4.0]))
    assert far.n_pairs == 0 and far.fraction == 0.0
    overlapping = entangled_pairs(_crosses(np.pi / 4, [0.5, 0.5]))
    assert overlapping.n_pairs == 0
    np.testing.assert_array_equal(overlapping.overlapping, [[0, 1]])


def test_entanglement_tolerates_slight_interpenetration_but_convex_grains_never_entangle():
    d = 1.8 / np.sqrt(2)
    # push the interlocked cross into the other until the grains overlap by ~0.5% of their area
    pushed = _crosses(np.pi / 4, [d - 0.15, d - 0.15])
    rel = shapely.area(shapely.intersection(*pushed)) / pushed[0].area
    assert 1e-3 < rel < 1e-2
    assert entangled_pairs(pushed, tolerance=1e-2).n_pairs == 1
    assert entangled_pairs(pushed, tolerance=1e-3).n_pairs == 0
    exact = entangled_pairs(pushed)  # Definition 3 as written: any overlap of the grains excludes the pair
    assert exact.n_pairs == 0 and exact.overlapping.tolist() == [[0, 1]]
    # ... and any positive hull overlap counts: two squares side by side under a hooked neighbour
    grazing = np.array([shapely.box(0, 0, 1, 1), shapely.Polygon([(1.2, 0), (2, 0), (2, 2), (0.99, 2), (0.99, 1.001),
                                                                   (1.2, 1.001)])])
    hull = shapely.area(shapely.intersection(*shapely.convex_hull(grazing))) / grazing[0].area
    assert 0 < hull < 1e-2 and not shapely.intersects(*grazing)
    assert entangled_pairs(grazing).n_pairs == 1 and entangled_pairs(grazing, tolerance=1e-2).n_pairs == 0
    squares = np.array([shapely.box(0, 0, 1, 1), shapely.box(0.99, 0.2, 1.99, 1.2)])  # 1% overlap
    assert entangled_pairs(squares, tolerance=2e-2).n_pairs == 0


def test_two_squares_within_the_gap_touch_once_each():
    gap = 1e-4
    sq = np.array([shapely.box(0, 0, 1e-3, 1e-3), shapely.box(1e-3 + 0.5 * gap, 2e-4, 2e-3 + 0.5 * gap, 1.2e-3)])
    c = coordination(sq, gap)
    np.testing.assert_array_equal(c.pairs, [[0, 1]])
    np.testing.assert_array_equal(c.contacts, [1, 1])
    assert c.z == 1.0
    apart = coordination(sq, 0.4 * gap)
    assert apart.n_contacts == 0 and apart.z == 0.0


def test_hexagonal_lattice_of_disks_has_six_contacts_inside():
    rows, cols, r, spacing = 8, 9, 1.0, 2.05
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    centres = np.stack([spacing * (j + 0.5 * (i % 2)), spacing * np.sqrt(3) / 2 * i], -1).reshape(-1, 2)
    disks = shapely.buffer(shapely.points(centres), r, quad_segs=16)
    c = coordination(disks, gap=0.1)
    interior = ((i > 0) & (i < rows - 1) & (j > 0) & (j < cols - 1)).ravel()
    assert np.all(c.contacts[interior] == 6)
    assert np.all(c.contacts[~interior] < 6)
    n_edges = rows * (cols - 1) + (rows - 1) * (2 * cols - 1)  # triangular-lattice patch
    assert c.n_contacts == n_edges and c.z == pytest.approx(2 * n_edges / (rows * cols))
    assert c.z_no_rattlers == pytest.approx(c.z) and not c.rattler.any()


def test_rattlers_are_removed_recursively_and_walls_count_apart():
    row = np.array([shapely.box(k, 0.0, k + 1.0, 1.0) for k in range(3)])  # a row of touching squares
    free = coordination(row, 1e-9)
    np.testing.assert_array_equal(free.contacts, [1, 2, 1])
    assert free.rattler.all() and np.isnan(free.z_no_rattlers)  # the ends go, then the middle
    box = SimpleNamespace(kind="box", bounds=None)
    boxed = coordination(row, 1e-9, walls=scene_planes([box], (0.0, 0.0, 3.0, 5.0)))
    np.testing.assert_array_equal(boxed.wall_contacts, [2, 1, 2])  # floor, plus a side at the ends
    assert not boxed.rattler.any() and boxed.z_no_rattlers == pytest.approx(4 / 3)
    lid = coordination(row, 1e-9, walls=[((0.0, 1.0), (0.0, -2.0))])
    np.testing.assert_array_equal(lid.wall_contacts, [1, 1, 1])


def test_a_floor_only_scene_has_no_side_wall_contacts():
    row = np.array([shapely.box(k, 0.0, k + 1.0, 1.0) for k in range(3)])  # ends at the container's sides
    floor = SimpleNamespace(kind="plane", point=(0.0, 0.0), normal=(0.0, 1.0))
    mesh = SimpleNamespace(kind="mesh")  # not a plane: left out
    planes = scene_planes([floor, mesh], (0.0, 0.0, 3.0, 5.0))
    assert planes == [((0.0, 0.0), (0.0, 1.0))]
    np.testing.assert_array_equal(coordination(row, 1e-9, walls=planes).wall_contacts, [1, 1, 1])
    lifted = np.array([shapely.affinity.translate(p, 0.0, 2e-9) for p in row])  # beyond the gap
    np.testing.assert_array_equal(coordination(lifted, 1e-9, walls=planes).wall_contacts, [0, 0, 0])


def test_force_pairs_are_the_grains_with_node_pairs_inside_the_contact_radius():
    # two grains of two nodes each: one node pair at 0.6 Rc, the other pair beyond Rc
    rc, kn = 1e-4, 2e21
    pts = np.array([[0.0, 0.0], [0.0, 1e-3], [0.6 * rc, 0.0], [1.5 * rc, 1e-3], [5e-3, 0.0]])
    vol = np.array([1e-8, 2e-8, 3e-8, 1e-8, 1e-8])
    fp = force_pairs(pts, np.array([0, 0, 1, 1, 2]), vol, rc, kn)
    assert fp.pairs.tolist() == [[0, 1]]
    assert fp.force[0] == pytest.approx(kn * 0.4 * rc * 1e-8 * 3e-8)
    assert force_pairs(pts, np.array([0, 0, 0, 0, 2]), vol, rc).n_pairs == 0  # one grain: no contact


def test_area_fraction_counts_the_grains_inside_the_window():
    sq = np.array([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)])
    assert area_fraction(sq, (0, 0, 4, 2)) == pytest.approx(2 / 8)
    assert area_fraction(sq, (0.5, 0, 2.5, 0.5)) == pytest.approx(0.5)


def _covered(lo, hi, a, s):
    """Length of [lo, hi] covered by the intervals [k a, k a + s], k = 0, 1, ... (analytic)."""
    k = np.arange(int(hi // a) + 2)
    return float(np.clip(np.minimum(hi, k * a + s) - np.maximum(lo, k * a), 0, None).sum())


def test_windowed_fraction_of_a_lattice_is_exact_and_ignores_a_grain_on_top():
    a, s, cols, rows = 1.25, 1.0, 12, 10
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    squares = shapely.box(a * j.ravel(), a * i.ravel(), a * j.ravel() + s, a * i.ravel() + s)
    width = cols * a
    w = windowed_fraction(squares, 0.0, width, 0.0)
    assert w.grain_size == pytest.approx(np.sqrt(2))  # the square's diagonal
    assert w.surface == pytest.approx((rows - 1) * a + s)
    d = 2 * np.sqrt(2)
    assert w.window == pytest.approx((d, d, width - d, w.surface - d))
    x0, y0, x1, y1 = w.window
    exact = _covered(x0, x1, a, s) / (x1 - x0) * _covered(y0, y1, a, s) / (y1 - y0)
    assert w.phi == pytest.approx(exact, rel=1e-12)
    assert abs(w.phi - s**2 / a**2) < 0.03 and 0 < w.error < 0.02  # near the lattice's 0.64
    assert w.height == pytest.approx(rows * cols * s**2 / (width * w.phi))
    # a stray grain on top moves the maximum height, not the bulk window
    on_top = np.append(squares, shapely.box(3.0, w.surface + 0.5, 4.0, w.surface + 1.5))
    top = windowed_fraction(on_top, 0.0, width, 0.0)
    assert top.window == w.window and top.phi == w.phi
    # a pile too shallow for a bulk window says so
    shallow = windowed_fraction(squares[:2 * cols], 0.0, width, 0.0)
    assert np.isnan(shallow.phi) and shallow.window == ()
