"""The results check names result files older than the code they depend on."""
import json

import pytest

from perifem.io.provenance import _git, code_version
from perifem.studies.provenance import stale_results

HEAD = _git("rev-parse", "HEAD")
pytestmark = pytest.mark.skipif(HEAD is None, reason="not a git checkout: no commits to compare with")


def _summary(folder, code):
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"height_max": 1.0, "provenance": {"code": code}}))
    (folder / "bulk.csv").write_text("step,time\n0,0\n")  # takes the folder's record


def test_results_check_names_stale_dirty_unknown_and_unrecorded_files(tmp_path):
    # a commit older than the last change to the measures: the parent of that change
    changed = _git("log", "-1", "--format=%H", "--", "perifem/measures")
    before = _git("rev-parse", f"{changed}^")
    _summary(tmp_path / "fresh", {"commit": HEAD, "dirty": False})
    _summary(tmp_path / "old", {"commit": before, "dirty": False})
    _summary(tmp_path / "dirty", {"commit": HEAD, "dirty": True, "describe": "x-dirty"})
    _summary(tmp_path / "lost", {"commit": "0" * 40, "dirty": False})
    (tmp_path / "loose.json").write_text("{}")
    (tmp_path / "old" / "pile.json").write_text(json.dumps({"code": {"commit": HEAD, "dirty": False}}))
    (tmp_path / "old" / "pile.md").write_text("| a |\n")  # takes its own JSON's record, not the folder's
    (tmp_path / "old" / "other.md").write_text("| b |\n")
    named = {p.relative_to(tmp_path).as_posix(): why for p, why in stale_results(tmp_path)}
    assert "old/pile.md" not in named and "old/pile.json" not in named
    assert named["old/other.md"] == named["old/summary.json"]
    assert not any(k.startswith("fresh/") for k in named)
    assert named["old/summary.json"].startswith(f"code changed since {before[:12]}")
    assert named["old/bulk.csv"] == named["old/summary.json"]
    assert named["dirty/summary.json"].startswith("uncommitted code")
    assert named["lost/summary.json"].startswith("unknown commit")
    assert named["loose.json"] == "no provenance"
    # the code paths decide: nothing under them changed since HEAD
    assert stale_results(tmp_path / "old", code_paths=("no/such/path",)) == []


def test_runs_record_the_commit_and_the_scene(tmp_path):
    from perifem.solver.report import provenance
    from perifem.scene.load import load_scene
    from mpi4py import MPI

    text = """
[packing]
container = [0.0, 0.0, 0.01, 0.01]
packing_fraction = 0.1
[materials.m]
rho = 1000.0
K = 1.0e9
[[grains]]
name = "g"
family = "circle"
size = 1.0e-3
mesh_size = 5.0e-4
material = "m"
count = 2
[time]
steps = 1
"""
    (tmp_path / "s.toml").write_text(text)
    p = provenance(load_scene(tmp_path / "s.toml"), MPI.COMM_SELF, code_version())
    assert p["code"] == code_version() and p["code"]["commit"] == HEAD
    assert p["scene_text"] == text and len(p["scene_sha256"]) == 64


def test_dirty_means_changed_code_not_changed_results(tmp_path, monkeypatch):
    """A study that rewrites its committed results while its runs go on records clean code; a
    changed module makes it dirty."""
    import subprocess

    import perifem.io.provenance as prov

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    (tmp_path / "perifem").mkdir()
    (tmp_path / "experiments" / "results").mkdir(parents=True)
    (tmp_path / "perifem" / "m.py").write_text("x = 1\n")
    (tmp_path / "experiments" / "study.py").write_text("y = 1\n")
    (tmp_path / "experiments" / "results" / "r.json").write_text("{}\n")
    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    monkeypatch.setattr(prov, "ROOT", tmp_path)
    assert prov.code_version()["dirty"] is False
    (tmp_path / "experiments" / "results" / "r.json").write_text('{"new": 1}\n')
    clean = prov.code_version()
    assert clean["dirty"] is False and not clean["describe"].endswith("-dirty")
    (tmp_path / "experiments" / "study.py").write_text("y = 2\n")
    dirty = prov.code_version()
    assert dirty["dirty"] is True and dirty["describe"].endswith("-dirty")


def test_a_record_of_runs_from_several_commits_is_as_old_as_its_oldest_run(tmp_path):
    """The study's record takes the code of its oldest run, which the check then names stale; one
    commit not in the history counts as the oldest."""
    from perifem.studies.bulk_report import _runs_code
    from perifem.studies.provenance import oldest_commit

    changed = _git("log", "-1", "--format=%H", "--", "perifem/measures")
    before = _git("rev-parse", f"{changed}^")
    rows = [{"code": {"commit": HEAD, "dirty": False}}, {"code": {"commit": before, "dirty": False}},
            {"code": {"commit": HEAD, "dirty": False}}]
    code = _runs_code(rows, {"commit": HEAD, "dirty": False})
    assert code["commit"] == before and code["run_commits"] == sorted({HEAD, before}) and not code["dirty"]
    (tmp_path / "runs.json").write_text(json.dumps({"code": code, "runs": rows}))
    assert [p.name for p, _ in stale_results(tmp_path)] == ["runs.json"]
    assert _runs_code(rows[:1] * 2, None)["commit"] == HEAD
    assert oldest_commit([HEAD, "0" * 40, before]) == "0" * 40 and oldest_commit([]) is None
