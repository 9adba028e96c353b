"""FFT accessibility: rasters, float64 correlation, certified bracket, reachable accessibility."""
import math

import numpy as np
import pytest
import shapely
from scipy import ndimage, signal
from shapely.geometry import MultiPolygon, Polygon

from perifem.accessibility.fft import Correlator, accessibility_fft, critical_angles, prepare_slabs
from perifem.accessibility.raster import PixelGrid, area_weights, grid_for, offset_pair, rasterize, rotate
from perifem.accessibility.reachable import connected_to_boundary, reachable_accessibility
from perifem.shapes import get_family


def make(name, **params):
    return get_family(name).make(params, resolution=128)


@pytest.fixture(scope="module")
def cross_runs():
    cross = make("cross", hook=1.0)
    return {h: accessibility_fft(cross, pixel=h, symmetry=4) for h in (0.04, 0.02)}


@pytest.fixture(scope="module")
def pacman60():
    return accessibility_fft(make("pacman", mouth=math.pi / 3), pixel=0.02)


def test_rasters_are_nested_and_exact_in_area():
    poly = rotate(make("cshape", mouth=math.radians(30)), 0.37)
    grid = grid_for(poly, 0.03)
    r = rasterize(poly, grid)
    inner, centre, outer = r["inner"], r["centre"], r["outer"]
    X, Y = np.meshgrid(grid.coords, grid.coords)
    assert np.array_equal(centre, shapely.contains_xy(poly, X, Y))
    assert np.all(inner <= centre) and np.all(centre <= outer)
    a = grid.pixel_area
    assert inner.sum() * a < poly.area < outer.sum() * a
    assert area_weights(poly, grid).sum() * a == pytest.approx(poly.area, rel=1e-12)
    # the band shortcut agrees with brute-force box predicates on every pixel
    hh = 0.5 * grid.h
    boxes = shapely.box(X - hh, Y - hh, X + hh, Y + hh)
    assert np.array_equal(shapely.within(boxes, poly), inner)
    assert np.array_equal(shapely.intersects(boxes, poly), outer)


def test_grown_boxes_and_conservative_offsets():
    poly = make("pacman", mouth=math.radians(60))
    grid = grid_for(poly, 0.05, margin=0.1)
    e = 0.03
    eroded, dilated = offset_pair(poly, e)
    xy = shapely.get_coordinates(eroded)
    assert shapely.contains_xy(poly, xy[:, 0], xy[:, 1]).all()
    assert shapely.distance(shapely.points(xy), poly.boundary).min() >= e * (1 - 1e-9)
    phi = np.linspace(0, 2 * np.pi, 17)[:-1]
    ring = shapely.get_coordinates(poly)[:, None, :] + e * np.stack([np.cos(phi), np.sin(phi)], -1)
    ring = ring.reshape(-1, 2)
    assert shapely.intersects_xy(dilated, ring[:, 0], ring[:, 1]).all()
    X, Y = grid.centres()
    h = grid.h
    outer = rasterize(dilated, grid, half=h, kinds=("outer",))["outer"]
    assert np.array_equal(outer, shapely.intersects(shapely.box(X - h, Y - h, X + h, Y + h), dilated))


def test_correlation_float64_matches_direct_count():
    rng = np.random.default_rng(1)
    grid = PixelGrid(1.0, 6)
    D = rng.random((grid.n, grid.n)) < 0.3
    K = rng.random((grid.n, grid.n)) < 0.3
    corr = Correlator(grid, {"d": D}, workers=1)
    direct = signal.correlate(D.astype(int), K.astype(int), mode="full", method="direct")
    assert np.array_equal(corr.free("d", K), direct == 0)
    assert corr.dtype == np.float64
    free = direct == 0
    cover = signal.convolve(free.astype(int), K.astype(int), mode="full", method="direct")
    n = grid.n
    assert np.array_equal(corr.cover(free, K), cover[n - 1: 2 * n - 1, n - 1: 2 * n - 1] > 0)


def _placements(poly, theta, z):
    base = rotate(poly, theta)
    return np.array([shapely.transform(base, lambda xy, t=t: xy + t) for t in z])


def test_certified_tests_agree_with_exact_geometry():
    """Lattice placements passing the lower test are free; cells failing the upper test collide."""
    poly = make("cshape", mouth=math.radians(30))
    st = prepare_slabs(poly, 0.04, 36, 1)
    h, n, j = st.grid.h, st.grid.n, 5
    theta, dt = st.mids[j], st.period / st.slabs
    ks = h * np.arange(-(n - 1), n)
    rng = np.random.default_rng(0)
    k = st.copies(theta)
    free = st.corr.free("out", k["out"])
    iy, ix = np.nonzero(free & ~ndimage.binary_erosion(free, border_value=1))  # rim of the free set
    pick = rng.choice(iy.size, 40, replace=False)
    z = np.column_stack([ks[ix[pick]], ks[iy[pick]]])
    assert shapely.area(shapely.intersection(poly, _placements(poly, theta, z))).max() < 1e-12
    possible = st.corr.free("c", st.slab_copies(theta)[0])
    iy, ix = np.nonzero(~possible & ndimage.binary_dilation(possible))  # rim of the colliding cells
    pick = rng.choice(iy.size, 20, replace=False)
    z0 = np.column_stack([ks[ix[pick]], ks[iy[pick]]])
    for d in ([-h / 2, -h / 2], [h / 2, -h / 2], [-h / 2, h / 2], [h / 2, h / 2], [0.0, 0.0]):
        for t in (theta - dt / 2, theta, theta + dt / 2):
            assert shapely.area(shapely.intersection(poly, _placements(poly, t, z0 + d))).min() > 0


def test_convex_hexagon_has_zero_inaccessibility():
    r = accessibility_fft(make("hexagon"), pixel=0.04, symmetry=6)
    lo, hi = r.inaccessibility_bracket
    assert lo == 0.0 <= hi and r.inaccessibility < 0.01
    assert r.accessibility_bracket == pytest.approx((0.0, 0.0), abs=1e-12)  # H = D: no room outside
    assert r.correlation_dtype == "float64"


def test_closed_ring_bracket_contains_r_squared():
    r = accessibility_fft(make("cshape", mouth=0.0, inner=0.75), pixel=0.04, symmetry=64)
    lo, hi = r.inaccessibility_bracket
    assert lo - 1e-12 <= 0.75**2 <= hi + 1e-12
    assert r.inaccessibility == pytest.approx(0.5625, abs=0.01)


@pytest.mark.slow
def test_bracket_identities_and_nesting(cross_runs):
    r = cross_runs[0.02]
    (a_lo, a_hi), (i_lo, i_hi) = r.accessibility_bracket, r.inaccessibility_bracket
    d = r.grain_area / r.hull_area
    # A and I are summed from disjoint pixel sets independently: the identity is a real check
    assert a_lo + i_hi + d == pytest.approx(1.0, abs=1e-12)
    assert a_hi + i_lo + d == pytest.approx(1.0, abs=1e-12)
    assert not np.any(r.accessible_lower & ~r.accessible_upper)
    assert a_lo <= r.accessibility and i_lo <= i_hi
    wD = area_weights(make("cross", hook=1.0), r.grid)
    assert wD[r.accessible_lower].max() == 0.0  # certified-free copies never enter D


@pytest.mark.slow
def test_bracket_narrows_linearly_with_pixel(cross_runs):
    w = {h: np.subtract(*r.inaccessibility_bracket[::-1]) for h, r in cross_runs.items()}
    assert all(r.inaccessibility_bracket[0] <= r.inaccessibility_bracket[1] for r in cross_runs.values())
    assert 1.5 < w[0.04] / w[0.02] < 3.0


@pytest.mark.slow
def test_pacman_certified_positive_below_90_degrees(pacman60):
    assert pacman60.inaccessibility_bracket[0] > 0.0
    wide = accessibility_fft(make("pacman", mouth=math.radians(100)), pixel=0.04)
    assert wide.inaccessibility_bracket[0] == 0.0


@pytest.mark.slow
def test_exact_and_fft_agree_within_fft_error(pacman60):
    exact = pytest.importorskip("perifem.accessibility.exact")
    ref = exact.accessibility(make("pacman", mouth=math.pi / 3), rotations=72, coverage=False)
    lo, hi = pacman60.inaccessibility_bracket
    assert lo <= ref.inaccessibility <= hi
    a_lo, a_hi = pacman60.accessibility_bracket
    assert a_lo <= ref.accessibility <= a_hi


@pytest.mark.slow
def test_symmetry_reduction_is_checked_and_consistent():
    cross = make("cross", hook=1.0)
    full = accessibility_fft(cross, pixel=0.04, rotations=4 * 12, symmetry=1, include_critical=False)
    reduced = accessibility_fft(cross, pixel=0.04, rotations=12, symmetry=4, include_critical=False)
    assert reduced.slab_slack == pytest.approx(full.slab_slack)
    assert np.allclose(reduced.inaccessibility_bracket, full.inaccessibility_bracket, atol=2e-3)
    with pytest.raises(ValueError, match="symmetry"):
        accessibility_fft(make("pacman", mouth=1.0), pixel=0.1, symmetry=2)


def test_critical_angles_of_the_cross_are_right_angles():
    th = critical_angles(make("cross", hook=1.0), period=math.pi / 2)
    assert np.allclose(th, [0.0])
    # the two radial edges: self pairs give pi, the pair gives +-mouth
    th = critical_angles(make("pacman", mouth=math.pi / 3), min_edge=0.1)
    assert np.allclose(np.sort(th), [math.pi / 3, math.pi, 5 * math.pi / 3])


def test_connected_to_boundary_periodic_and_pockets():
    free = np.ones((4, 9, 9), dtype=bool)
    free[:, 2:7, 2:7] = False
    free[:, 5, 5] = True  # a pocket closed in every slab: unreachable
    free[1:3, 3, 3] = True  # a pocket open only through corner-touching cells of slab 0 ...
    free[0, 2, 2] = True  # ... whose neighbour (2, 2) of slab 0 opens to the outside
    reach = connected_to_boundary(free)
    assert not reach[:, 5, 5].any()
    assert reach[1:3, 3, 3].all()
    seam = np.ones((4, 9, 9), dtype=bool)
    seam[:, 2:7, 2:7] = False
    seam[3, 3, 3] = seam[0, 3, 3] = True
    seam[3, 2, 2] = True  # opens slab 3 to the outside; slab 0 is reached across the seam
    reach = connected_to_boundary(seam)
    assert reach[0, 3, 3] and reach[3, 3, 3]


@pytest.mark.slow
def test_reachable_is_below_paper_accessibility_and_differs_for_cshape():
    r = reachable_accessibility(make("cshape", mouth=math.radians(30)), pixel=0.02)
    (rl, ru), (al, au) = r.reachable_bracket, r.accessibility_bracket
    assert rl <= ru <= au and rl <= al <= au
    assert not np.any(r.reachable_lower & ~r.accessible_lower)
    # interlocked placements (each lip in the other's cavity) are free but cannot be reached
    assert r.certified_difference > 0.2 and ru < al


def test_reachable_equals_accessibility_for_pacman():
    r = reachable_accessibility(make("pacman", mouth=math.pi / 3), pixel=0.04)
    assert r.reachable_bracket[1] == pytest.approx(r.accessibility_bracket[1], abs=1e-12)
    assert r.certified_difference == 0.0


@pytest.mark.parametrize("bad", [Polygon(), Polygon([(0, 0), (1, 1), (1, 0), (0, 1)]),
                                 MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)])])
def test_degenerate_input_raises(bad):
    with pytest.raises(ValueError):
        accessibility_fft(bad, pixel=0.1)
