"""The documentation: it builds without a warning, its generated parts match their sources, and
nothing a user reads points outside the repository or at the project's issue tracker."""
from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest
from conftest import REPO

from perifem.scene.load import load_scene

DOCS = REPO / "docs"
USER_FACING = [REPO / "README.md", DOCS, REPO / "perifem"]
# what a user cannot follow: the team's notes, folders beside the repository, issue numbers
FORBIDDEN = re.compile(r"design\.md|\.\./shared|/work/shared|[Ii]ssue [0-9]+|\(issue")


def _generate():
    spec = importlib.util.spec_from_file_location("docs_generate", DOCS / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _optional_pages() -> set[str]:
    """Pages other parts of the project contribute (docs/conf.py), which may be absent."""
    text = (DOCS / "conf.py").read_text()
    return set(re.findall(r'"(\w+)"', re.search(r"OPTIONAL_PAGES = \[(.*?)\]", text).group(1)))


def test_generated_pages_are_current():
    stale = _generate().stale()
    assert not stale, f"stale: {stale}; run `.venv/bin/python docs/generate.py`"


def test_stale_table_is_detected_and_rewritten(tmp_path, monkeypatch):
    gen = _generate()
    page = tmp_path / "page.md"
    page.write_text("# t\n\n<!-- generated:bench_contact -->\nold numbers\n<!-- /generated:bench_contact -->\n")
    for name, value in (("ROOT", tmp_path), ("DOCS", tmp_path), ("EXPERIMENT_PAGES", tmp_path / "experiments"),
                        ("SCRIPTS", [])):
        monkeypatch.setattr(gen, name, value)
    assert gen.stale() == ["page.md"]
    gen.write()
    text = page.read_text()
    assert "old numbers" not in text and "| grains | boundary nodes |" in text
    assert gen.stale() == []


def test_literate_script_becomes_prose_and_code(tmp_path, monkeypatch):
    gen = _generate()
    monkeypatch.setattr(gen, "ROOT", tmp_path)
    script = tmp_path / "study.py"
    script.write_text("# %% [markdown]\n# # Title\n#\n# Some *prose*.\n\n# %%\nimport math\n\n"
                      "# a comment in code\nx = math.pi\n# %% [markdown]\n# ## Next\n# more\n")
    page = gen.literate_page(script)
    assert "# Title\n\nSome *prose*." in page
    assert "```python\nimport math\n\n# a comment in code\nx = math.pi\n```" in page
    assert "## Next\nmore" in page
    assert page.index("# Title") < page.index("import math") < page.index("## Next")


def test_script_without_cell_markers_is_refused(tmp_path):
    script = tmp_path / "study.py"
    script.write_text("# # Title\n#\n# Some *prose*.\nimport math\n")
    with pytest.raises(ValueError, match="study.py: no '# %%' cell markers"):
        _generate().cells(script)


def test_markdown_cell_with_code_is_refused(tmp_path):
    script = tmp_path / "study.py"
    script.write_text("# %% [markdown]\n# # Title\nx = 1\n")
    with pytest.raises(ValueError, match="study.py:3: a markdown cell holds a line"):
        _generate().cells(script)


def test_sphinx_builds_without_warnings(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-4000:]
    assert (tmp_path / "html" / "scene_reference.html").exists()


def test_nothing_user_facing_points_outside_the_repository():
    files = [p for root in USER_FACING for p in ([root] if root.is_file() else root.rglob("*"))
             if p.suffix in (".md", ".py", ".toml") and "_build" not in p.parts]
    hits = [f"{p.relative_to(REPO)}:{n}: {line.strip()}" for p in files
            for n, line in enumerate(p.read_text().splitlines(), 1) if FORBIDDEN.search(line)]
    assert not hits, "\n".join(hits)


def test_readme_is_one_page_and_its_links_and_scenes_exist():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    optional = {f"docs/{p}.md" for p in _optional_pages()}
    for target in re.findall(r"\]\(([^)#\s]+)\)", text):
        if not re.match(r"\w+://", target) and target not in optional:
            assert (REPO / target).exists(), f"README links a missing file: {target}"
    scenes = set(re.findall(r"experiments/\S+\.toml", text))
    assert scenes
    for scene in scenes:
        load_scene(REPO / scene)  # the tour's scene files are valid
