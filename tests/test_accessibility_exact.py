"""Exact accessibility: analytic cases, invariances, Minkowski sums, sweeps, CLI."""
from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import shapely
import shapely.affinity
from shapely.errors import GEOSException
from shapely.geometry import MultiPolygon, Polygon

import perifem.accessibility.minkowski as mk
from perifem.accessibility.baseline import accessibility_baseline
from perifem.accessibility.exact import accessibility, accessibility_family, critical_angles
from perifem.accessibility.result import JSON_KEYS
from perifem.accessibility.sweep import run_sweep, sweep_values, write_sweep
from perifem.shapes import get_family


def make(family: str, resolution: int | None = None, **params) -> Polygon:
    return get_family(family).make(params, resolution=resolution)


def brute_sum(a: mk.Decomposed, b: mk.Decomposed) -> Polygon:
    """Reference A ⊕ B: union of the convex hulls of all pairwise piece sums."""
    hulls = [shapely.convex_hull(shapely.MultiPoint((p[:, None] + q[None]).reshape(-1, 2)))
             for p in a.pieces for q in b.pieces]
    return shapely.union_all(hulls)


# --- Minkowski sums -------------------------------------------------------------------------
@pytest.mark.parametrize("family,params,res", [
    ("pacman", {"mouth": 1.0}, 64), ("cshape", {"mouth": 0.5}, 48), ("cshape", {"mouth": 0.0}, 32),
    ("cross", {"hook": 1.0}, None), ("drum", {}, None)])
def test_minkowski_sum_matches_all_pairs(family, params, res):
    dec = mk.Decomposed.build(make(family, res, **params))
    union = shapely.union_all([Polygon(p) for p in dec.pieces])
    assert shapely.symmetric_difference(union, dec.polygon).area < 1e-12  # pieces tile the grain
    for theta in (0.0, 0.7, math.pi / 2, 2.9):
        other = dec.rotated(theta + math.pi)
        got, ref = mk.minkowski_sum(dec, other), brute_sum(dec, other)
        assert shapely.symmetric_difference(got, ref).area < 1e-12 * ref.area


def test_convex_sum_is_hull_of_vertex_sums():
    rng = np.random.default_rng(3)
    for _ in range(5):
        p = np.asarray(shapely.MultiPoint(rng.normal(size=(12, 2))).convex_hull.exterior.coords)[-2::-1]
        q = np.asarray(shapely.MultiPoint(rng.normal(size=(9, 2))).convex_hull.exterior.coords)[-2::-1]
        got = Polygon(mk.convex_sum(p, q))
        ref = shapely.MultiPoint((p[:, None] + q[None]).reshape(-1, 2)).convex_hull
        assert got.is_valid and shapely.symmetric_difference(got, ref).area < 1e-12


def test_geos_failure_retries_with_grid_size(monkeypatch):
    """A TopologyException triggers the grid_size snapping path, which still gives the sum."""
    dec = mk.Decomposed.build(make("cross", hook=1.0))
    other = dec.rotated(0.3 + math.pi)
    ref = mk.minkowski_sum(dec, other)
    real = shapely.union_all
    calls = {"plain": 0, "snapped": 0}

    def flaky(geoms, grid_size=None, **kw):
        if grid_size is None:
            calls["plain"] += 1
            raise GEOSException("TopologyException: side location conflict (injected)")
        calls["snapped"] += 1
        return real(geoms, grid_size=grid_size, **kw)

    monkeypatch.setattr(mk.shapely, "union_all", flaky)
    got = mk.minkowski_sum(dec, other)
    assert calls["plain"] >= 1 and calls["snapped"] >= 1
    assert shapely.symmetric_difference(got, ref).area < 1e-9 * ref.area

    def broken(*args, **kw):
        raise GEOSException("always")

    with pytest.raises(GEOSException):
        mk.robust(broken, Polygon())


# --- analytic cases -------------------------------------------------------------------------
@pytest.mark.parametrize("family,res", [("hexagon", None), ("triangle", None), ("circle", 64)])
def test_convex_grains_have_no_inaccessible_area(family, res):
    fam = get_family(family)
    r = accessibility(make(family, res), symmetry=fam.symmetry({}), rotations=12)
    assert r.inaccessibility < 1e-9
    assert abs(r.accessibility + r.grain_area / r.hull_area - 1.0) < 1e-9


@pytest.mark.parametrize("inner", [0.75, 0.5])
def test_closed_ring_inaccessibility_is_r_squared(inner):
    r = accessibility(make("cshape", 48, mouth=0.0, inner=inner), rotations=8, coverage=False)
    assert r.inaccessibility == pytest.approx(inner**2, abs=1e-9)
    assert r.accessibility < 1e-9


def test_plain_plus_closed_form():
    """cross(hook = width) is a plus of half-length L = arm + width; l = L - width/2 beyond the centre square."""
    arm, width = 1.0, 0.25
    r = accessibility_family("cross", {"hook": width, "arm": arm, "width": width}, rotations=16)
    big_l = arm + width
    l = big_l - width / 2
    assert r.hull_area == pytest.approx(4 * big_l**2 - 2 * l**2, rel=1e-12)
    assert r.inaccessibility < 1e-9
    assert r.accessibility == pytest.approx(2 * l**2 / (4 * big_l**2 - 2 * l**2), abs=1e-8)


def test_pacman_inaccessible_exactly_below_right_angle_mouth():
    def inacc(deg):
        return accessibility_family("pacman", {"mouth": math.radians(deg)}, resolution=64, rotations=24,
                                    coverage=False, arc_check=False).inaccessibility

    assert inacc(80.0) > 1e-6
    assert inacc(100.0) < 1e-12


# --- invariances and consistency -----------------------------------------------------------
def test_invariant_under_scaling_rotation_and_translation():
    poly = make("pacman", 64, mouth=math.radians(50))
    ref = accessibility(poly, rotations=24, coverage=False)
    moved = shapely.affinity.translate(
        shapely.affinity.rotate(shapely.affinity.scale(poly, 3.0, 3.0, origin=(0, 0)), 0.37,
                                origin=(0, 0), use_radians=True), 5.0, -2.0)
    got = accessibility(moved, rotations=24, coverage=False)
    assert ref.inaccessibility > 1e-3
    assert got.inaccessibility == pytest.approx(ref.inaccessibility, rel=1e-7)
    assert got.accessibility == pytest.approx(ref.accessibility, rel=1e-7)


@pytest.mark.parametrize("family,params", [("cshape", {"mouth": math.radians(40)}), ("cross", {"hook": 1.0})])
def test_area_balance_from_the_inaccessible_region(family, params):
    r = accessibility_family(family, params, resolution=48, rotations=16, arc_check=False)
    grain = r.extra["polygon"]
    assert r.inaccessible.area / r.hull_area == pytest.approx(r.inaccessibility, abs=1e-15)
    assert shapely.intersection(r.accessible, grain).area < 1e-9
    assert shapely.intersection(r.inaccessible, r.accessible).area < 1e-9
    assert r.accessibility + r.inaccessibility + r.grain_area / r.hull_area == pytest.approx(1.0, abs=1e-9)
    # nested refinement never increases I, and the bracket encloses the reported value
    levels = [i for _, i in r.extra["levels"]]
    assert all(b <= a + 1e-12 for a, b in zip(levels, levels[1:]))
    lo, hi = r.inaccessibility_bracket
    assert lo <= r.inaccessibility <= hi
    # coverage: c in [0, 1], and c > 0 only at accessible points
    c, pts = r.coverage_values, r.coverage_points
    assert 0.0 <= c.min() and c.max() <= 1.0 and 0.0 <= r.angular_coverage <= 1.0
    covered = pts[c > 0]
    assert shapely.contains_xy(r.accessible.buffer(1e-9), covered[:, 0], covered[:, 1]).all()


def test_symmetry_reduction_equals_full_turn():
    poly = make("cross", hook=1.2)
    full = accessibility(poly, symmetry=1, rotations=16, coverage=False)
    reduced = accessibility(poly, symmetry=4, rotations=16, coverage=False)
    assert reduced.rotations * 4 == full.rotations
    assert reduced.inaccessibility == pytest.approx(full.inaccessibility, abs=1e-9)
    assert reduced.accessibility == pytest.approx(full.accessibility, abs=1e-9)
    with pytest.raises(ValueError, match="symmetry"):
        accessibility(make("pacman", 32, mouth=1.0), symmetry=2)


def test_critical_angles():
    cross = critical_angles(make("cross", hook=1.0), period=math.pi / 2)
    assert np.allclose(cross, [0.0])
    mouth = math.radians(30)
    pac = critical_angles(make("pacman", 256, mouth=mouth))
    for expect in (math.pi, mouth, 2 * math.pi - mouth):  # the mouth edges against each other
        assert np.min(np.abs(np.angle(np.exp(1j * (pac - expect))))) < 1e-9


def test_offset_shape_and_baseline_over_estimates():
    hexagon = make("hexagon")
    r = accessibility(hexagon, symmetry=6, rotations=12, offset=0.05, coverage=False)
    assert r.grain_area == pytest.approx(hexagon.buffer(0.05, quad_segs=16).area, rel=1e-12)
    assert r.inaccessibility < 1e-9
    exact = accessibility_family("cross", {"hook": 1.0}, rotations=16, coverage=False)
    base = accessibility_baseline(make("cross", hook=1.0))
    assert base.inaccessibility > 1.5 * exact.inaccessibility  # the 0.2 grid misses placements


def test_result_json_keys():
    r = accessibility(make("triangle"), symmetry=3, rotations=6)
    data = json.loads(r.to_json())
    assert set(data) == set(JSON_KEYS)
    assert data["method"] == "exact" and len(data["inaccessibility_bracket"]) == 2


@pytest.mark.parametrize("geom,match", [
    (Polygon(), "empty"),
    (Polygon([(0, 0), (1, 1), (1, 0), (0, 1)]), "invalid|Self-intersection"),
    (MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)]), "MultiPolygon"),
    (Polygon([(0, 0), (1, 0), (2, 0)]), "invalid|zero area"),
    ("not a polygon", "shapely Polygon"),
])
def test_degenerate_input_is_rejected(geom, match):
    with pytest.raises(ValueError, match=match):
        accessibility(geom)


# --- sweeps and CLI -------------------------------------------------------------------------
SWEEP = dict(family="cross", param="hook", values=[0.5, 0.9, 1.3], rotations=8, coverage=False)


def _sweep(comm=None):
    s = dict(SWEEP)
    return run_sweep(s.pop("family"), s.pop("param"), s.pop("values"), comm=comm, **s)


def test_sweep_serial_table(tmp_path):
    result = _sweep()
    rows = result["rows"]
    assert [r["value"] for r in rows] == SWEEP["values"]
    assert rows[0]["inaccessibility"] < 1e-9 < rows[1]["inaccessibility"] < rows[2]["inaccessibility"]
    paths = write_sweep(result, tmp_path, plot=False)
    lines = paths["csv"].read_text().splitlines()
    assert len(lines) == 1 + len(rows)
    assert float(lines[2].split(",")[2]) == rows[1]["inaccessibility"]
    assert np.allclose(sweep_values(0.0, math.radians(95), math.radians(2))[[0, -1]], [0.0, math.radians(94)])


@pytest.mark.mpi
def test_sweep_parallel_equals_serial():
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    parallel = _sweep(comm)
    if comm.Get_rank() == 0:
        assert parallel["ranks"] == comm.Get_size()
        # identical tables, bit for bit (json: NaN coverage compares equal to NaN)
        assert json.dumps(parallel["rows"]) == json.dumps(_sweep()["rows"])
    else:
        assert parallel is None


def test_cli_json(capsys):
    from perifem.accessibility.cli import add_commands

    parser = argparse.ArgumentParser(prog="perifem")
    parser.add_argument("--quiet", action="store_true")
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["accessibility", "cross", "--set", "hook=0.75", "--method", "sampled", "--step", "45deg",
                              "--json"])
    assert args.func(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == set(JSON_KEYS) and data["inaccessibility"] < 1e-9
    args = parser.parse_args(["accessibility", "cross", "--set", "hook=3"])
    with pytest.raises(ValueError, match="hook"):
        args.func(args)
    args = parser.parse_args(["accessibility", "cross", "--rotations", "8", "--step", "5deg"])
    with pytest.raises(ValueError, match="not both"):
        args.func(args)
