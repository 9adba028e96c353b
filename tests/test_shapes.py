"""2D shape families: exact areas, polygon convergence, parameter checks."""
import math

import numpy as np
import pytest
import shapely

from perifem.shapes import families, get_family, parse_assignments, parse_value
from perifem.shapes.planar import cross, cshape, pacman

POLYGONAL = ["cross", "triangle", "hexagon", "drum"]
CURVED = ["pacman", "cshape", "circle"]


def test_registry_lists_all_families():
    names = {f.name for f in families()}
    assert {"pacman", "cshape", "cross", "circle", "triangle", "hexagon", "drum"} <= names
    assert {"sphere_pacman", "dumbbell", "branched_cube", "branched_sphere"} <= names


@pytest.mark.parametrize("name", POLYGONAL)
@pytest.mark.parametrize("variant", [0, 1])
def test_polygonal_area_exact(name, variant):
    fam = get_family(name)
    params = {}
    if variant and name == "cross":
        params = {"hook": 0.5, "arm": 0.8, "width": 0.2}
    if variant and name == "drum":
        params = {"neck": 0.35}
    assert fam.make(params).area == pytest.approx(fam.exact_measure(params), rel=1e-14)


def test_cross_area_formula_by_hand():
    # union of 2 bars (2*(2*arm*w) - w^2) plus 4 caps (hook*w each)
    a, w, k = 1.0, 0.25, 0.75
    assert cross(k, a, w).area == pytest.approx(2 * (2 * a * w) - w * w + 4 * k * w, rel=1e-14)
    assert cross(k, a, w).bounds == pytest.approx((-a - w, -a - w, a + w, a + w))


@pytest.mark.parametrize("name,params", [("pacman", {"mouth": 1.0}), ("cshape", {"mouth": 0.5}),
                                         ("cshape", {"mouth": 0.0}), ("circle", {})])
def test_curved_area_converges_second_order(name, params):
    fam = get_family(name)
    exact = fam.exact_measure(params)
    errs = [abs(fam.make(params, resolution=n).area - exact) for n in (64, 128, 256, 512)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.9), orders
    assert all(fam.make(params, resolution=n).area < exact for n in (64, 512))  # inscribed


def test_pacman_area_formula():
    for mouth in (0.0, 0.3, math.pi / 2, math.pi, 5.0):
        assert get_family("pacman").exact_measure({"mouth": mouth}) == pytest.approx((2 * math.pi - mouth) / 2)
        assert pacman(mouth, 4096).area == pytest.approx((2 * math.pi - mouth) / 2, rel=2e-6)


def test_closed_ring_has_one_hole():
    ring = cshape(0.0, 0.75, 128)
    assert len(ring.interiors) == 1 and ring.is_valid
    assert ring.convex_hull.area == pytest.approx(shapely.Polygon(ring.exterior).area)


def test_pacman_opens_to_plus_x():
    p = pacman(math.pi / 2, 256)
    assert not p.contains(shapely.Point(0.5, 0.0))
    assert p.contains(shapely.Point(-0.5, 0.0))


@pytest.mark.parametrize("family,params,fragment", [
    ("pacman", {"mouth": -0.1}, "mouth = -0.1 is outside its valid range [0, 6.28319) rad"),
    ("pacman", {"mouth": "360deg"}, "mouth"),
    ("pacman", {"mouth": float("nan")}, "finite"),
    ("pacman", {"mouh": 1.0}, "no parameter 'mouh'; valid: mouth"),
    ("cshape", {"inner": 1.0}, "inner = 1 is outside its valid range (0, 1)"),
    ("cshape", {"inner": 0.0}, "inner"),
    ("cross", {"hook": 2.0}, "hook = 2 must be < 2*arm = 2"),
    ("cross", {"hook": 0.1}, "hook = 0.1 must be >= width = 0.25"),
    ("cross", {"width": -1.0}, "width = -1 is outside its valid range (0, inf)"),
    ("cross", {"width": 1.2, "hook": 1.5}, "width = 1.2 must be < arm = 1"),
    ("drum", {"neck": 0.6}, "neck = 0.6 is outside its valid range (0, 0.5)"),
    ("pacman", {"mouth": "abc"}, "cannot read 'abc' as a number"),
])
def test_invalid_parameters_name_the_bound(family, params, fragment):
    with pytest.raises(ValueError) as err:
        get_family(family).resolve(params)
    assert fragment in str(err.value)


def test_unknown_family_lists_known():
    with pytest.raises(ValueError, match="unknown shape family 'pacmen'; known: .*pacman"):
        get_family("pacmen")


def test_parse_value_and_assignments():
    assert parse_value("60deg") == pytest.approx(math.pi / 3)
    assert parse_value("1e-3") == 1e-3
    assert parse_assignments(["hook=1.0", "arm = 0.8"]) == {"hook": "1.0", "arm": "0.8"}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_assignments(["hook"])
    with pytest.raises(ValueError, match="twice"):
        parse_assignments(["hook=1", "hook=2"])


def test_resolution_below_minimum():
    with pytest.raises(ValueError, match="resolution = 2 is below its minimum 3"):
        get_family("pacman").make({}, resolution=2)


def test_symmetry_orders():
    assert get_family("cross").symmetry({}) == 4
    assert get_family("hexagon").symmetry({}) == 6
    assert get_family("pacman").symmetry({}) == 1
    # the stated symmetry really maps the polygon onto itself
    for name in ("cross", "hexagon", "triangle", "drum"):
        fam = get_family(name)
        k = fam.symmetry(fam.defaults())
        poly = fam.make()
        turned = shapely.affinity.rotate(poly, 2 * math.pi / k, origin=(0, 0), use_radians=True)
        assert poly.symmetric_difference(turned).area < 1e-12
