"""The experiment scripts: literate jupytext percent scripts that open with their title, and no
script or test reaches code through ``sys.path`` (shared code lives in :mod:`perifem.studies`)."""
from __future__ import annotations

import importlib.util
import re

import pytest
from conftest import REPO

EXPERIMENTS = REPO / "experiments"
SCRIPTS = sorted(EXPERIMENTS.glob("*.py")) + sorted((EXPERIMENTS / "validation").glob("*.py"))
SYS_PATH = re.compile(r"sys\.path\.(insert|append|extend)|sys\.path\s*(\+=|=)")


def _cells(script):
    spec = importlib.util.spec_from_file_location("docs_generate", REPO / "docs" / "generate.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    return gen.cells(script)


def _is_literate(script) -> bool:
    first = next((line for line in script.read_text().splitlines() if line.strip()), "")
    cells = _cells(script)
    return (first == "# %% [markdown]" and cells[0][0] == "markdown" and cells[0][1].startswith("# ")
            and any(kind == "code" for kind, _ in cells))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.relative_to(EXPERIMENTS).as_posix())
def test_experiment_is_a_percent_script_that_opens_with_its_title(script):
    compile(script.read_text(), str(script), "exec")
    assert _is_literate(script), (f"{script.relative_to(REPO)}: expected jupytext percent cells, the first a '# %% [markdown]' "
                      "cell opening with a '# Title' heading, then code cells")


def test_scripts_and_tests_do_not_edit_sys_path():
    files = sorted(EXPERIMENTS.rglob("*.py")) + sorted((REPO / "tests").glob("*.py"))
    found = {p.relative_to(REPO).as_posix() for p in files
             if p.name != "test_experiments.py" and SYS_PATH.search(p.read_text())}
    assert not found, f"these put folders on sys.path (import from perifem instead): {sorted(found)}"
