"""The study modules behind the experiment scripts: the settling study's scene and its column test,
its per-shape statistics and trends, and the stiff-crosses scene of the rigid-against-PD comparison."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from conftest import build_scene

from perifem.shapes import get_family
from perifem.solver.column import column_scene
from perifem.studies.settling import (GRAIN, Settings, container_height, grain_area, outside_fraction, scene_toml,
                                      study_shapes)
from perifem.studies.settling_report import aggregate, significant
from perifem.studies.statistics import trend
from perifem.studies.stiff_crosses import scene_text


def _one_per_family():
    shapes = study_shapes(quick=False)
    return [next(s for s in shapes if s.family == f) for f in ("cross", "cshape", "pacman")]


@pytest.mark.parametrize("shape", _one_per_family(), ids=lambda s: s.slug)
def test_settling_run_stands_on_its_floor_alone_in_a_box_three_times_as_wide(shape, tmp_path):
    s = Settings()
    scene = build_scene(tomllib.loads(scene_toml(shape, s, seed=1)), base_dir=tmp_path)
    assert [w.name for w in scene.walls] == ["floor", "left", "right"]
    assert scene.column.duration == s.column_time
    placement = tmp_path / f"final_{GRAIN}.csv"
    placement.write_text("x,y,theta,size\n0.004,0.001,0.3,0.001\n0.008,0.001,1.2,0.001\n")
    column = column_scene(scene, [placement], s.column_time, tmp_path / "column")
    assert [w.name for w in column.walls] == ["floor"]  # the side walls go: the pile stands alone
    assert column.packing.container[0] == pytest.approx(-s.width)
    assert column.packing.container[2] == pytest.approx(2 * s.width)
    assert column.time.t_end == s.column_time and column.stop.settle_tolerance is None
    # the settle tolerance is the kinetic energy (J/m) of one grain moving at the settle speed
    area = get_family(shape.family).make(get_family(shape.family).resolve(shape.params), resolution=256).area
    assert scene.stop.settle_tolerance == pytest.approx(0.5 * s.rho * area * s.size**2 * s.settle_speed**2, rel=1e-3)
    assert grain_area(shape) == pytest.approx(area, rel=1e-3)
    assert container_height(shape, s) > s.grains * math.pi * s.size**2 / s.width  # taller than the grains' area


def test_outside_fraction_counts_grains_off_the_footprint(tmp_path):
    path = tmp_path / "final_g.csv"
    path.write_text("x,y,theta,size\n-0.001,0,0,1\n0.005,0,0,1\n0.011,0,0,1\n0.009,0,0,1\n")
    assert outside_fraction(path, 0.01) == 0.5


def test_trend_is_rank_correlation_and_least_squares_slope():
    x = np.arange(6.0)
    lin = trend(x, 2.0 * x + 1.0)
    assert lin["spearman"] == pytest.approx(1.0) and lin["slope"] == pytest.approx(2.0)
    assert lin["slope_se"] == pytest.approx(0.0, abs=1e-12) and lin["n"] == 6
    cubic = trend(x, -(x**3))  # monotone, not linear: rho is exactly -1, the slope is not a fit error
    assert cubic["spearman"] == pytest.approx(-1.0) and cubic["slope_se"] > 0
    with_nan = trend([0, 1, 2, np.nan], [0, 1, 2, 5])
    assert with_nan["n"] == 3 and with_nan["spearman"] == pytest.approx(1.0)
    assert math.isnan(trend([1, 1, 1], [0, 1, 2])["spearman"])  # constant x: no trend to speak of
    assert significant(lin, +1) and not significant(lin, -1) and not significant(trend([1, 1, 1], [0, 1, 2]), +1)


def test_aggregate_is_mean_and_sample_deviation_over_seeds():
    shape = _one_per_family()[0]
    runs = [{"shape": shape.label, "settled": k < 2, "height_change": h} for k, h in enumerate((1.0, 2.0, 4.0))]
    acc = {shape.label: {"nominal": {"I": 0.1, "I_bracket": [0.09, 0.11], "A": 0.9}, "effective": {"I": 0.2}}}
    (row,) = aggregate(runs, [shape], acc)
    assert row["height_change"] == pytest.approx(7 / 3)
    assert row["height_change_std"] == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert (row["runs"], row["settled_runs"], row["I_eff"]) == (3, 2, 0.2)
    assert math.isnan(row["packing_fraction"])  # no run recorded it


@pytest.mark.parametrize("kind, damping, zeta_from", [("rigid", "node", "calibrated"),
                                                      ("peridynamic", "centre", "formula"),
                                                      ("modal", "node", "calibrated")])
def test_stiff_crosses_scene_per_model(kind, damping, zeta_from, tmp_path):
    text = scene_text(kind, 2e-4, 6, 3, 8e-3, 12e-3, 0.02, 1e-7, 200, modes=5, modal_damping=0.1,
                      mode_mass_scale=30.0)
    scene = build_scene(tomllib.loads(text), base_dir=tmp_path)
    assert scene.model.kind == kind
    assert (scene.contact.damping, scene.contact.zeta_from) == (damping, zeta_from)
    assert scene.grains[0].count == 6 and scene.loads.gravity[1] == -5000.0
    assert (scene.model.modes, scene.model.modal_damping, scene.model.mode_mass_scale) == (
        (5, 0.1, 30.0) if kind == "modal" else (None, 0.0, 1.0))
    assert scene.materials["stiff"].internal_damping == 0.0 and "internal_damping" not in text  # the old scenes' text
    damped = scene_text(kind, 2e-4, 6, 3, 8e-3, 12e-3, 0.02, 1e-7, 200, internal_damping=1e4)
    assert build_scene(tomllib.loads(damped), base_dir=tmp_path).materials["stiff"].internal_damping == 1e4


def test_stiff_crosses_scene_refuses_an_unknown_model():
    with pytest.raises(ValueError, match=r"\[model\] kind = 'auto'"):
        scene_text("auto", 2e-4, 6, 3, 8e-3, 12e-3, 0.02, 1e-7, 200)


def test_run_is_reused_only_when_its_scene_and_the_required_entries_are_there(tmp_path, monkeypatch):
    import perifem.studies.settling as settling

    calls = []
    monkeypatch.setattr(settling, "run_scene", lambda scene, folder, quiet: calls.append(folder) or {"ran": 1})
    monkeypatch.setattr(settling, "load_scene", lambda path: path)
    (tmp_path / "scene.toml").write_text("same")
    (tmp_path / "summary.json").write_text('{"height_max": 1.0}')  # interrupted before its column test
    assert settling.run_cached("same", tmp_path) == {"height_max": 1.0}
    assert settling.run_cached("same", tmp_path, require=("column_height_ratio",)) == {"ran": 1}
    assert not (tmp_path / "summary.json").exists()  # the stale summary went before the run
    (tmp_path / "summary.json").write_text('{"height_max": 1.0}')
    assert settling.run_cached("other", tmp_path) == {"ran": 1} and (tmp_path / "scene.toml").read_text() == "other"
    assert len(calls) == 2
