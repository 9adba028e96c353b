"""The 400-grain study's design pieces: scenes, replicate seeds, column sizing, run reuse, statistics."""
from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from perifem.scene import validate
from perifem.studies.bulk import (BulkSettings, Job, column_grains, column_scene_text, phi_of, row_of, run_folder,
                                  settle_scene, study_shapes)
from perifem.studies.bulk_report import shape_rows, table_md, trend_tests
from perifem.studies.settling import grain_area


def test_shapes_span_the_issue_ranges():
    shapes = study_shapes(5)
    by = {f: [s.value for s in shapes if s.family == f] for f in ("cross", "cshape", "pacman")}
    assert by["cross"] == [0.25, 0.5, 0.75, 1.0, 1.25]
    np.testing.assert_allclose(np.degrees(by["cshape"]), [20, 30, 40, 50, 60])
    np.testing.assert_allclose(np.degrees(by["pacman"]), [20, 37.5, 55, 72.5, 90])


def test_settle_scenes_validate_and_draw_their_own_seeds():
    s = BulkSettings()
    shapes = study_shapes(3)
    seeds = set()
    for sh in shapes:
        for k in range(3):
            data = tomllib.loads(settle_scene(sh, s, k))
            scene = validate(data, source="study")
            assert scene.packing.method == "deposition" and scene.packing.packing_fraction == s.phi0
            assert scene.grains[0].count == 400 and scene.contact.skin == s.skin
            seeds.add(scene.packing.seed)
    assert len(seeds) == 3 * len(shapes)  # no two shapes or replicates share draws


def test_column_piles_have_the_asked_aspect_ratio():
    s = BulkSettings()
    for sh in study_shapes(3):
        phi = 0.4
        n = column_grains(sh, s, phi)
        scene = validate(tomllib.loads(column_scene_text(sh, s, 0, phi)), source="column")
        width = scene.packing.container[2]
        height = n * grain_area(sh) * s.size**2 / (phi * width)
        assert height / width == pytest.approx(s.column_aspect, rel=0.6 / n + 1e-9)
        assert scene.grains[0].count == n and scene.column.duration == s.column_time


def test_finished_runs_are_reused_and_changed_scenes_rerun(tmp_path):
    job = Job("description = 'x'\n", tmp_path / "run")
    job.folder.mkdir()
    (job.folder / "scene.toml").write_text(job.text)
    (job.folder / "summary.json").write_text(json.dumps({"settled": True, "steps": 7}))
    assert run_folder(job, perifem="/bin/false")["steps"] == 7  # not run again
    changed = Job("description = 'y'\n", job.folder)
    with pytest.raises(RuntimeError, match="failed"):
        run_folder(changed, perifem="/bin/false")
    # a finished run made from uncommitted code is reused, unless stale runs are asked to run again
    stale = Job("description = 'z'\n", tmp_path / "stale")
    stale.folder.mkdir()
    (stale.folder / "scene.toml").write_text(stale.text)
    (stale.folder / "summary.json").write_text(json.dumps({"settled": True, "steps": 3,
                                                           "provenance": {"code": {"commit": "x", "dirty": True}}}))
    assert run_folder(stale, perifem="/bin/false")["steps"] == 3
    with pytest.raises(RuntimeError, match="failed"):
        run_folder(stale, perifem="/bin/false", rerun_stale=True)
    incomplete = Job(job.text, tmp_path / "other", require=("settled", "column_height_ratio"))
    incomplete.folder.mkdir()
    (incomplete.folder / "scene.toml").write_text(job.text)
    (incomplete.folder / "summary.json").write_text(json.dumps({"settled": True}))
    with pytest.raises(RuntimeError):
        run_folder(incomplete, perifem="/bin/false")


def _rows(shapes, values, settled=True):
    rows = []
    for sh, v in zip(shapes, values):
        for k, noise in enumerate((-0.01, 0.0, 0.01)):
            summary = {"settled": settled if k < 2 else True, "packing_fraction_window": v + noise,
                       "height_window_initial": 1.0, "height_window": 1.0 - v - noise}
            rows.append(row_of(sh, k, summary, "settle"))
    return rows


def test_shape_statistics_leave_out_unsettled_runs_and_trend_tests_see_a_monotone_measure():
    shapes = study_shapes(3)[:3] + study_shapes(3)[6:]
    acc = {sh.label: {"I": [0.01 * i, 0.01 * i + 1e-3], "I_eff": [0.02 * i, 0.02 * i + 1e-3]}
           for i, sh in enumerate(shapes)}
    rows = _rows(shapes, [0.3 + 0.05 * i for i in range(6)])
    entries = [(sh, BulkSettings()) for sh in shapes]
    table = shape_rows(rows, entries, acc)
    assert table[2]["packing_fraction_window"]["mean"] == pytest.approx(0.4)
    lo, hi = table[2]["packing_fraction_window"]["ci"]
    assert lo < 0.4 < hi and hi - lo < 0.03
    tests = {(t["measure"], t["family"]): t for t in trend_tests(table)}
    assert not any(m == "coordination_number" for m, _ in tests)  # absent everywhere: no test
    pooled = tests[("packing_fraction_window", "all")]
    assert pooled["spearman"] == pytest.approx(1.0) and pooled["p"] < 0.01 and pooled["p_holm"] >= pooled["p"]
    meta = {"grains": 400, "width_grains": 18, "phi0": 0.15, "column_aspect": 1.0, "column_width_grains": 8,
            "code": {"describe": "abc"}}
    text = table_md(table, list(tests.values()), meta)
    assert "| cross hook=0.75 | 0.0105 ± 0.0005 | 0.0205 ± 0.0005 | 3 (0) / 0 (0) |" in text
    assert "Code abc." in text and "| settled packing fraction (windowed) | all | 6 | +1.00 |" in text
    # the first two replicates unsettled: only the third counts, and its interval is undefined
    unsettled = shape_rows(_rows(shapes, [0.3] * 6, settled=False), entries, acc)
    assert unsettled[0]["packing_fraction_window"]["n"] == 1 and unsettled[0]["settle_unsettled"] == 2
    assert unsettled[0]["packing_fraction_window"]["ci"] is None
    # the column piles are sized from the first two replicates (settled or not) only
    assert phi_of(rows, shapes[0].label) == pytest.approx(0.3 - 0.005)
    assert phi_of(rows[:1], shapes[0].label) is None


def test_controls_hold_area_or_outer_radius_or_move_the_contact_radius():
    from perifem.studies.bulk import CONTROLS, control_settings
    from perifem.studies.settling import circumradius

    s = BulkSettings()
    crosses = [sh for sh in study_shapes(3) if sh.family == "cross"]
    ref = crosses[1]
    for sh in crosses:
        area = control_settings(sh, s, "area", ref)
        assert grain_area(sh) * area.size**2 == pytest.approx(grain_area(ref) * s.size**2, rel=1e-12)
        outer = control_settings(sh, s, "circumradius", ref)
        assert circumradius(sh) * outer.size == pytest.approx(circumradius(ref) * s.size, rel=1e-12)
        assert area.mesh_size == s.mesh_size and area.contact_radius == s.contact_radius  # same node spacing, Rc
        rc = control_settings(sh, s, "rc1.25", ref)
        assert rc.contact_radius == pytest.approx(1.25 * s.contact_radius) and rc.size == s.size
        seeds = {validate(tomllib.loads(settle_scene(sh, control_settings(sh, s, c, ref), 0)), source="c").packing.seed
                 for c in CONTROLS}
        seeds.add(validate(tomllib.loads(settle_scene(sh, s, 0)), source="m").packing.seed)
        assert len(seeds) == len(CONTROLS) + 1  # every control draws its own start
    with pytest.raises(ValueError, match="not one of"):
        control_settings(crosses[0], s, "volume", ref)


def test_pd_check_starts_rigid_and_peridynamic_piles_alike():
    from perifem.studies.bulk import pd_check_settings

    s = BulkSettings()
    rigid, pd = pd_check_settings(s)
    sh = study_shapes(3)[0]
    a = validate(tomllib.loads(settle_scene(sh, rigid, 1)), source="r")
    b = validate(tomllib.loads(settle_scene(sh, pd, 1)), source="p")
    assert (a.model.kind, b.model.kind) == ("rigid", "peridynamic") and a.grains[0].count == b.grains[0].count == 100
    assert a.packing.seed == b.packing.seed and a.packing.container == b.packing.container
    assert a.packing.seed != validate(tomllib.loads(settle_scene(sh, s, 1)), source="m").packing.seed


def test_kn_check_pairs_with_the_main_study_runs():
    from perifem.studies.bulk import kn_check_settings

    s = BulkSettings()
    stiff = kn_check_settings(s)
    sh = study_shapes(3)[1]
    a = validate(tomllib.loads(settle_scene(sh, s, 2)), source="m")
    b = validate(tomllib.loads(settle_scene(sh, stiff, 2)), source="k")
    assert a.packing.seed == b.packing.seed and b.contact.Kn == 4 * a.contact.Kn
    assert stiff.label_suffix == " (Kn x4)"


def test_paired_checks_difference_the_same_replicates():
    from perifem.studies.bulk import kn_check_settings
    from perifem.studies.bulk_report import paired_checks

    s = BulkSettings()
    sh = study_shapes(3)[1]
    stiff = kn_check_settings(s)
    rows = [row_of(sh, k, {"settled": True, "packing_fraction_window": 0.30 + 0.01 * k}, "settle") for k in range(4)]
    rows += [row_of(sh, k, {"settled": True, "packing_fraction_window": 0.29 + 0.01 * k}, "settle", stiff.variant)
             for k in range(2)]
    [phi] = [c for c in paired_checks(rows, [(sh, s), (sh, stiff)]) if c["measure"].startswith("settled packing")]
    assert phi["pairs"] == 2 and phi["mean_difference"] == pytest.approx(-0.01)
    assert phi["main_seed_std"] == pytest.approx(np.std([0.30, 0.31, 0.32, 0.33], ddof=1))


def test_a_failing_run_does_not_stop_the_others(tmp_path):
    from perifem.studies.bulk import run_all

    done_before = Job("description = 'a'\n", tmp_path / "a")
    done_before.folder.mkdir()
    (done_before.folder / "scene.toml").write_text(done_before.text)
    (done_before.folder / "summary.json").write_text(json.dumps({"settled": True, "steps": 1}))
    failing = Job("description = 'b'\n", tmp_path / "b")
    seen = []
    out = run_all([failing, done_before], workers=1, done=lambda job, s: seen.append(job.folder.name),
                  perifem="/bin/false")
    assert out[0] is None and out[1]["steps"] == 1 and seen == ["a"]


def test_recorded_rows_stand_for_runs_whose_folders_are_gone(tmp_path):
    from perifem.studies.bulk import recorded_rows, recorded_runs, scene_digest
    sh = study_shapes(3)[0]
    text = settle_scene(sh, BulkSettings(), 0)
    gone, other = Job(text, tmp_path / "gone"), Job(text + "# changed\n", tmp_path / "other")
    row = {**row_of(sh, 0, {"settled": True, "steps": 11}, "settle", scene=scene_digest(text)),
           "code": {"commit": "abc", "dirty": True}}
    record = tmp_path / "runs.json"
    record.write_text(json.dumps({"runs": [row, {**row, "scene": None}]}))
    rows = recorded_rows(record)
    assert list(rows) == [scene_digest(text)] and recorded_rows(tmp_path / "none.json") == {}
    assert recorded_runs([gone, other], rows) == {gone.folder: row}  # a changed scene is not the same run
    assert recorded_runs([gone], rows, rerun_stale=True) == {}  # its code is stale: run it again
    # a finished run in its folder is read from there, not from the record
    gone.folder.mkdir()
    (gone.folder / "scene.toml").write_text(text)
    (gone.folder / "summary.json").write_text(json.dumps({"settled": True, "steps": 12}))
    assert recorded_runs([gone], rows) == {}
    assert run_folder(gone, perifem="/bin/false")["steps"] == 12


def test_the_pd_check_damps_its_grains_and_pairs_its_starts():
    from perifem.studies.bulk import pd_check_settings
    sh = study_shapes(3)[0]
    rigid, pd = pd_check_settings(BulkSettings(seeds=2))
    texts = [settle_scene(sh, st, 1) for st in (rigid, pd)]
    scenes = [validate(tomllib.loads(t), source="pd check") for t in texts]
    assert [sc.model.kind for sc in scenes] == ["rigid", "peridynamic"]
    assert scenes[1].materials["grain"].internal_damping == pd.internal_damping > 0
    assert scenes[0].packing.seed == scenes[1].packing.seed and scenes[0].grains[0].count == 100
    assert "internal_damping" not in settle_scene(sh, BulkSettings(), 0)  # the main study's scenes keep their text


def test_a_check_moves_a_trend_only_when_its_change_spans_the_gaps_between_shapes():
    from perifem.studies.bulk_report import check_robustness
    shapes = study_shapes(3)
    acc = {sh.label: {"I": [0.01 * i, 0.01 * i], "I_eff": [0.02 * i, 0.02 * i]} for i, sh in enumerate(shapes)}
    rows = _rows(shapes, [0.30 + 0.05 * i for i in range(len(shapes))])  # pooled: rising with I_eff, 0.05 apart
    table = shape_rows(rows, [(sh, BulkSettings()) for sh in shapes], acc)
    tests = [t for t in trend_tests(table) if t["measure"] == "packing_fraction_window" and t["family"] == "all"]
    label = tests[0]["label"]

    def robust(change: float) -> dict:
        checks = [{"check": "Kn x4", "measure": label, "differences": [0.1 * change, -change]}]
        return check_robustness(table, tests, checks)[0]

    small = robust(0.024)  # below half the gap: no two shape means can swap
    assert small["spearman_range"] == pytest.approx([1.0, 1.0]) and small["sign_kept"] and small["shift"] == 0.024
    assert not robust(1.0)["sign_kept"]  # larger than the whole spread: any order is reachable
    assert check_robustness(table, tests, []) == []


def test_the_pd_check_pairs_with_its_rigid_twin_from_the_same_draws():
    from perifem.studies.bulk import pd_check_settings
    from perifem.studies.bulk_report import checks_md, paired_checks

    sh = study_shapes(3)[0]
    rigid, pd = pd_check_settings(BulkSettings(seeds=2))
    rows = [row_of(sh, k, {"settled": True, "packing_fraction_window": 0.31 + 0.01 * k}, "settle", rigid.variant)
            for k in range(2)]
    rows += [row_of(sh, k, {"settled": True, "packing_fraction_window": 0.30 + 0.02 * k}, "settle", pd.variant)
             for k in range(2)]
    rows += [row_of(sh, k, {"settled": True, "packing_fraction_window": 0.5}, "settle") for k in range(2)]  # main
    checks = paired_checks(rows, [(sh, BulkSettings()), (sh, rigid), (sh, pd)])
    [phi] = [c for c in checks if c["measure"].startswith("settled packing")]
    assert phi["check"] == "pd 100" and phi["reference"] == sh.label + " (rigid 100)"
    np.testing.assert_allclose(phi["differences"], [-0.01, 0.0], atol=1e-12)  # pd - rigid, not pd - main
    assert all(c["check"] == "pd 100" for c in checks)  # the rigid twin is the reference, not a check
    assert f"| {sh.label} | pd 100 | rigid 100 | settled packing fraction (windowed) | 2 | -0.005 |" in checks_md(checks)


def _study_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "entanglement_study.py"
    spec = importlib.util.spec_from_file_location("entanglement_study", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_study_takes_recorded_runs_as_done_and_runs_what_is_missing(tmp_path):
    from perifem.studies.bulk import recorded_rows, scene_digest

    study = _study_script()
    shapes = study_shapes(3)[:2]
    s = BulkSettings(seeds=1)
    jobs = study.settle_jobs([(sh, s) for sh in shapes], tmp_path / "work")
    (sh0, _, _, job0), (sh1, _, _, job1) = jobs
    row = row_of(sh0, 0, {"settled": True, "packing_fraction_window": 0.3}, "settle", scene=scene_digest(job0.text))
    record = tmp_path / "runs.json"
    record.write_text(json.dumps({"runs": [row]}))
    # the recorded run stands for its job; the other has neither folder nor record: not done
    assert study.run_part(jobs, "settle", 1, True, run=False, record=recorded_rows(record)) == [row]
    # a finished run in its folder is collected, with its scene's digest
    job1.folder.mkdir(parents=True)
    (job1.folder / "scene.toml").write_text(job1.text)
    (job1.folder / "summary.json").write_text(json.dumps({"settled": True, "packing_fraction_window": 0.4}))
    got = study.run_part(jobs, "settle", 1, True, run=False, record=recorded_rows(record))
    assert got[0] == row and got[1]["packing_fraction_window"] == 0.4 and got[1]["scene"] == scene_digest(job1.text)
