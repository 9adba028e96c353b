"""Certified 2D accessibility: brackets that must hold the analytic I of simple grains.

Analytic values used
- Convex grain: nothing of H ∖ D exists, I = 0.
- Closed ring (C-shape with mouth 0, radii 1 and r): no copy enters the hole, I = r^2.
- Square [-1, 1]^2 with a slot of width w and depth h (h >= w/2, w <= 2/3) cut into the middle
  of each side: only 90-degree corners of a copy enter a slot. A right angle whose sides pass
  over the two mouth corners of a slot has its apex on the Thales half-circle over the mouth
  (diameter w), so the union of the admissible corner triangles is that half-disk (every
  point of it lies on a chord from a mouth corner to the half-circle, and the outer corners of
  the copy, whose sides are 1 - w/2 >= w long and which hold the whole copy in their wedge,
  reach every such apex). Per slot the inaccessible area is w h - pi w^2 / 8, so
  I = 4 (w h - pi w^2/8) / |H| = w h - pi w^2 / 8. The copy reaches the half-circle only at
  rotations spread over 90 degrees, between any rotation samples.
- Pacman with a mouth of at least 90 degrees: a copy's 90-degree-or-wider mouth corners and its
  arc reach every point of the hull outside the grain, I = 0 (the first pocket opens below 90).
- Turned copies of mouth families: over |theta| <= a about the origin, the member with the mouth
  widened by 2a lies inside the turned grain and the one narrowed by 2a contains it.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from perifem.accessibility.certified import (CertifiedGrain, _dilated, _eroded, accessibility_certified,
                                             accessibility_certified_family, arc_bounds, auto_arc_segments,
                                             certified_json, mouth_turned_bounds, offset_convex)
from perifem.accessibility.minkowski import strictly_convex
from perifem.accessibility.exact import accessibility
from perifem.accessibility.result import JSON_KEYS
from perifem.shapes import get_family

W, H_SLOT = 0.5, 0.5
SLOTTED_I = W * H_SLOT - math.pi * W**2 / 8


def slotted_square() -> Polygon:
    """Square [-1, 1]^2 with a w x h slot in the middle of each side (4-fold symmetric)."""
    slots = [box(-W / 2, 1 - H_SLOT, W / 2, 1.0)]
    slots = [shapely.affinity.rotate(slots[0], 90 * k, origin=(0, 0)) for k in range(4)]
    return box(-1, -1, 1, 1).difference(shapely.union_all(slots))


def contains(result, value: float) -> bool:
    lo, hi = result.inaccessibility_bracket
    return lo - 1e-12 <= value <= hi + 1e-12


def test_convex_grains_give_zero():
    square = shapely.affinity.rotate(box(-1, -0.4, 1, 0.4), 17.0, origin=(0.3, 0.1))
    r = accessibility_certified(square)
    assert r.inaccessibility_bracket == (0.0, 0.0)
    disk = accessibility_certified_family("circle")  # curved: the true disk, bounded by polygons
    assert contains(disk, 0.0) and disk.extra["bracket"]["width"] <= 1e-3
    fine = accessibility_certified_family("circle", resolution=512, width=1e-6)
    assert contains(fine, 0.0) and fine.extra["bracket"]["width"] <= 1e-6


def test_closed_ring_is_r_squared():
    r_in = 0.75
    make = lambda n: get_family("cshape").make({"mouth": 0.0, "inner": r_in}, resolution=n)  # noqa: E731
    default = accessibility_certified(make, symmetry=0)  # a ring: every rotation is the same
    assert contains(default, r_in**2) and default.extra["bracket"]["width"] <= 1e-3
    refined = accessibility_certified(make, symmetry=0, arc_segments=256, width=1e-5)
    assert contains(refined, r_in**2) and refined.extra["bracket"]["width"] < 1e-4
    # with rotation intervals (8-fold symmetry declared): the supersets must keep copies out of the hole
    turning = accessibility_certified(make, symmetry=8, arc_segments=64, rotations=72)
    assert contains(turning, r_in**2) and turning.extra["work"]["intervals"] >= 9


def test_arc_bounds_enclose_the_true_arcs():
    fam = get_family("cshape")
    for n in (32, 128):
        inner, outer = arc_bounds(fam.make({"mouth": 0.5}, resolution=n), n)
        fine_in, fine_out = arc_bounds(fam.make({"mouth": 0.5}, resolution=4096), 4096)
        assert inner.difference(fine_out).area < 1e-12  # D_in ⊆ D
        assert fine_in.difference(outer).area < 1e-12   # D ⊆ D_out
        assert outer.area - inner.area > 0


def test_corner_entering_a_slot_and_nesting():
    sq = slotted_square()
    sampled = accessibility(sq, symmetry=4, coverage=False)
    assert sampled.inaccessibility > SLOTTED_I + 1e-3  # the sampled method misses the turning corner
    coarse = accessibility_certified(sq, symmetry=4, max_intervals=12)
    refined = accessibility_certified(sq, symmetry=4, max_intervals=30)
    assert contains(coarse, SLOTTED_I) and contains(refined, SLOTTED_I)
    (lo1, hi1), (lo2, hi2) = coarse.inaccessibility_bracket, refined.inaccessibility_bracket
    assert lo1 <= lo2 + 1e-12 and hi2 <= hi1 + 1e-12 and hi2 - lo2 < hi1 - lo1  # nested, narrower
    assert refined.extra["work"]["stopped"] == "intervals"
    history = np.array(refined.extra["history"])
    assert (np.diff(history[:, 2]) >= -1e-12).all() and (np.diff(history[:, 3]) <= 1e-12).all()


def test_symmetric_and_plain_descriptions_agree():
    sq = slotted_square()
    k4 = accessibility_certified(sq, symmetry=4, max_intervals=9, rotations=36)   # the first level: 9 intervals
    k1 = accessibility_certified(sq, symmetry=1, max_intervals=36, rotations=36)  # the same 9, four times over
    (a, b), (c, d) = k4.inaccessibility_bracket, k1.inaccessibility_bracket
    assert max(a, c) <= min(b, d)  # they overlap; on the same intervals they are the same bracket
    assert (a, b) == pytest.approx((c, d), abs=1e-6)
    assert contains(k4, SLOTTED_I) and contains(k1, SLOTTED_I)
    assert k4.extra["period"] == pytest.approx(math.pi / 2) and k1.extra["period"] == pytest.approx(2 * math.pi)


def test_cli_default_is_certified(capsys):
    from perifem.cli import main

    assert main(["accessibility", "pacman", "--set", "mouth=40deg", "--resolution", "32", "--max-intervals", "8",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == set(JSON_KEYS) | {"bracket", "estimate", "work"}
    lo, hi = data["inaccessibility_bracket"]
    assert data["method"] == "certified" and lo <= data["estimate"]["inaccessibility"] <= hi
    assert data["bracket"]["inaccessibility"] == [lo, hi] and data["work"]["intervals"] >= 8
    with pytest.raises(ValueError, match="width"):
        accessibility_certified(box(0, 0, 1, 1), width=0.0)


def _sweep(comm=None, costs=None):
    from perifem.accessibility.sweep import run_sweep

    return run_sweep("pacman", "mouth", [0.5, 0.8, 1.2], comm=comm, method="certified", resolution=32,
                     max_intervals=10, costs=costs)


def test_balanced_groups_put_the_heavy_value_alone(tmp_path):
    from perifem.accessibility.sweep import balanced_groups, previous_costs, write_sweep

    assert balanced_groups([5, 1, 1, 1, 1, 1], 2).tolist() == [0, 1, 1, 1, 1, 1]
    assert balanced_groups([1, 2, 3, 4], 2).tolist() == [0, 1, 1, 0]  # loads 5 and 5
    with pytest.raises(ValueError, match="costs"):
        balanced_groups([1.0, -1.0], 2)
    result = _sweep(costs=[3.0, 1.0, 1.0])
    assert result["group_of_value"] == [0, 0, 0]  # serial: one group
    write_sweep(result, tmp_path, plot=False)
    costs = previous_costs(tmp_path / "pacman_mouth.json", [0.5, 0.65, 1.2])
    seconds = result["row_seconds"]
    assert costs[0] == pytest.approx(seconds[0]) and costs[2] == pytest.approx(seconds[2])
    assert min(seconds[:2]) <= costs[1] <= max(seconds[:2])
    assert previous_costs(tmp_path / "missing.json", [0.5]) is None
    assert previous_costs(tmp_path / "pacman_mouth.json", [0.5], method="exact") is None  # another method's times


def test_sweep_rows_are_certified():
    result = _sweep()
    for row, work in zip(result["rows"], result["row_work"]):
        assert row["i_lower"] <= row["inaccessibility"] <= row["i_upper"] and work["intervals"] >= 10


@pytest.mark.slow
@pytest.mark.mpi
def test_sweep_parallel_equals_serial():
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    parallel = _sweep(comm)
    balanced = _sweep(comm, costs=[1.0, 1.0, 5.0])  # the last value alone on one rank
    if comm.Get_rank() == 0:
        serial = json.dumps(_sweep()["rows"])
        assert json.dumps(parallel["rows"]) == serial and json.dumps(balanced["rows"]) == serial
        # the heavy value alone on one rank: 2 ranks [1, 1, 0]; one rank holds every value
        assert balanced["group_of_value"] == ([1, 1, 0] if comm.size == 2 else [0] * 3)
    else:
        assert parallel is None and balanced is None


def test_certified_json_round_trips():
    r = accessibility_certified(box(0, 0, 1, 1))
    assert json.loads(json.dumps(certified_json(r)))["bracket"]["width"] == 0.0


def _turned(family: str, mouth: float, **fixed):
    fam = get_family(family)
    return mouth_turned_bounds(lambda m, n: fam.make({**fixed, "mouth": m}, resolution=n), mouth)


@pytest.mark.parametrize("family, mouth", [("pacman", math.radians(60)), ("cshape", math.radians(30)),
                                           ("cshape", 0.0)])
def test_turned_bounds_enclose_the_turning_grain(family, mouth):
    fam = get_family(family)
    fine_in, fine_out = arc_bounds(fam.make({"mouth": mouth}, resolution=4096), 4096)  # D_in ⊆ D ⊆ D_out
    for half in (0.03, 0.2):
        inner, outer = _turned(family, mouth)(half, 64)
        # a bound that widens the mouth by only one half-width must fail the same check
        too_big = mouth_turned_bounds(lambda m, n: fam.make({"mouth": m}, resolution=n),
                                      mouth - half)(half, 64)[0] if mouth >= half else None
        leak = 0.0
        for theta in np.linspace(-half, half, 9):
            turned_in = shapely.affinity.rotate(fine_in, theta, origin=(0, 0), use_radians=True)
            turned_out = shapely.affinity.rotate(fine_out, theta, origin=(0, 0), use_radians=True)
            assert inner.difference(turned_in).area < 1e-8      # E ⊆ R_theta D
            assert turned_out.difference(outer).area < 1e-8     # R_theta D ⊆ B
            if too_big is not None:
                leak = max(leak, too_big.difference(turned_in).area)
        assert leak > 1e-4 or too_big is None


def test_turned_bounds_keep_the_analytic_values():
    r_in = 0.75
    make = lambda n: get_family("cshape").make({"mouth": 0.0, "inner": r_in}, resolution=n)  # noqa: E731
    ring = accessibility_certified(make, symmetry=8, arc_segments=64, rotations=72, turned=_turned("cshape", 0.0))
    assert contains(ring, r_in**2) and ring.extra["work"]["intervals"] >= 9
    wide = accessibility_certified_family("pacman", {"mouth": math.radians(120)}, resolution=64, max_intervals=40)
    assert contains(wide, 0.0)
    with pytest.raises(ValueError, match="turned"):
        accessibility_certified(box(0, 0, 1, 1), turned=_turned("pacman", 1.0))


@pytest.mark.slow
def test_turned_bounds_agree_with_the_displacement_bound_and_are_tighter():
    kw = dict(resolution=64, max_intervals=30)
    tight = accessibility_certified_family("cshape", {"mouth": math.radians(30)}, **kw)
    loose = accessibility_certified_family("cshape", {"mouth": math.radians(30)}, turned=None, **kw)
    (a, b), (c, d) = tight.inaccessibility_bracket, loose.inaccessibility_bracket
    assert max(a, c) <= min(b, d)  # both certified: they overlap
    assert b - a < 0.5 * (d - c)


def _l_shape() -> Polygon:
    return Polygon([(-1, -1), (1, -1), (1, -0.4), (-0.3, -0.4), (-0.3, 1), (-1, 1)])


@pytest.mark.parametrize("make", [slotted_square, _l_shape,
                                  lambda: get_family("cross").make(get_family("cross").resolve({"hook": 1.5}))])
def test_swept_and_kept_pieces_enclose_the_turning_polygon(make):
    poly = make()
    shape = CertifiedGrain(poly, poly, (poly.area,) * 2 + (poly.convex_hull.area,) * 2, 2 * math.pi).inner
    grain = shape.dec.polygon  # the rotation-centre frame
    for half in (0.05, 0.3):
        kept, (swept, _) = _eroded(shape, half), _dilated(shape, half)
        rm, rp = (np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]) for t in (-half, half))
        # the hull of the two end copies without the sagitta: what the same check must catch
        chords = shapely.union_all([Polygon(strictly_convex(np.vstack([p @ rm.T, p @ rp.T])))
                                    for p in shape.dec.pieces])
        leak = 0.0
        for theta in np.linspace(-half, half, 21):
            turned = shapely.affinity.rotate(grain, theta, origin=(0, 0), use_radians=True)
            assert kept.polygon.difference(turned).area < 1e-10   # E ⊆ R_theta D
            assert turned.difference(swept.polygon).area < 1e-10  # R_theta D ⊆ B
            leak = max(leak, turned.difference(chords).area)
        assert leak > 1e-6
        # tighter than the displacement disk alone (erosion and dilation by 2 r sin(half/2))
        d = 2.0 * shape.radius * math.sin(half / 2)
        disk = shapely.union_all([Polygon(offset_convex(p, di)) for p, di in zip(shape.dec.pieces, d)])
        assert swept.polygon.area < disk.area
        assert kept.polygon.area > grain.buffer(-d.max()).area
    # beyond a half-turn the chord of an arc no longer holds it within the sagitta: disks only
    wide = _dilated(shape, 2.0)[0].polygon
    for theta in np.linspace(-2.0, 2.0, 41):
        assert shapely.affinity.rotate(grain, theta, origin=(0, 0), use_radians=True).difference(wide).area < 1e-10


def test_arc_resolution_follows_the_width():
    fam = get_family("cshape")
    c30 = fam.resolve({"mouth": math.radians(30)})
    make = lambda n: fam.make(c30, resolution=n)  # noqa: E731
    picks = [auto_arc_segments(make, w) for w in (4e-3, 1e-3, 2.5e-4)]
    assert picks == sorted(picks) and picks[0] < picks[-1]
    # the cavity wall's undecided band (10 sliver shares) fits in 1e-3 at 256 segments (not at 192)
    assert picks[1] == 256
    pacman = get_family("pacman")
    p60 = pacman.resolve({"mouth": math.radians(60)})
    assert auto_arc_segments(lambda n: pacman.make(p60, resolution=n), 1e-4) == 128  # arcs on the hull only


def test_supersets_about_several_centres_hold_every_turned_copy():
    cross = get_family("cross")
    poly = cross.make(cross.resolve({"hook": 1.5}))
    grain = CertifiedGrain(poly, poly, (poly.area,) * 2 + (poly.convex_hull.area,) * 2, math.pi / 2)
    assert len(grain.centres) == 4  # the intersection is taken over them and the main centre
    missed_by_short = 0.0
    for lo, hi in [(0.0, 0.4), (0.55, 0.75), (1.2, 1.25)]:
        sup = grain.superset(lo, hi, grain.target)
        # an interval ending short of hi: the same check must find what it misses
        short = grain.superset(lo, lo + 0.1 * (hi - lo), grain.target)
        for theta in np.linspace(lo, hi, 7):
            exact = grain.covered(theta, grain.target)
            assert exact.difference(sup).area < 1e-9
            missed_by_short = max(missed_by_short, exact.difference(short).area)
    assert missed_by_short > 1e-4


def test_cli_picks_the_arc_resolution_from_the_width(capsys):
    from perifem.cli import main

    assert main(["accessibility", "cshape", "--set", "mouth=90deg", "--max-seconds", "0.01", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["arc_segments"] == 256 and data["method"] == "certified"
    assert main(["accessibility", "cshape", "--set", "mouth=90deg", "--width", "4e-3", "--max-seconds", "0.01",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["arc_segments"] == 128


@pytest.mark.slow
def test_default_resolution_reaches_the_width_on_the_c_shape():
    r = accessibility_certified_family("cshape", {"mouth": math.radians(30)})
    assert r.arc_segments == 256 and r.extra["bracket"]["width"] <= 1e-3
    coarse = accessibility_certified_family("cshape", {"mouth": math.radians(30)}, resolution=64, max_intervals=40)
    (a, b), (c, d) = r.inaccessibility_bracket, coarse.inaccessibility_bracket
    assert max(a, c) <= min(b, d)  # both certified for the true arcs: they overlap


@pytest.mark.slow
def test_cross_at_the_exact_sliding_fit_is_certified():
    # hook = 2 (arm - width): an arm slides exactly between two caps, and the intervals around
    # that rotation are bisected to ~1e-8 rad, where the eroded copy's pieces missed an edge of
    # their union (ValueError before); the sampled I at any rotations is at least the true I
    r = accessibility_certified_family("cross", {"hook": 1.5}, max_seconds=1e4)
    lo, hi = r.inaccessibility_bracket
    sampled = accessibility(get_family("cross").make({"hook": 1.5}), rotations=72, symmetry=4, coverage=False)
    assert hi - lo <= 1e-3 and lo <= sampled.inaccessibility
