"""Which result files are older than the code they depend on.

A result file records the commit that made it: a JSON file holds ``{"code": {"commit", "dirty"}}``
(a run's ``summary.json`` under ``provenance``; any JSON object with a ``code`` entry at its top
or under ``provenance`` counts); any other file takes the record of the JSON file of its own
stem beside it (``pile50.md`` of ``pile50.json``), else of the ``summary.json`` in its folder. :func:`stale_results` names each file

* ``no provenance``: no record found (made before commits were recorded, or by hand);
* ``uncommitted code``: made from a working tree with changes (``dirty``);
* ``unknown commit``: the commit is not in this repository's history;
* ``code changed since``: a commit after it touches one of the code paths (by default the
  measures, the solvers and what they run on), listed with the newest such commit.

``python -m perifem.studies.provenance DIR`` prints them and exits with status 1 when any is
named (``experiments/results_check.py`` is the same check).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence

from perifem.io.provenance import ROOT, _git

#: Code the results depend on (paths relative to the repository root).
CODE_PATHS = ("perifem/measures", "perifem/solver", "perifem/contact", "perifem/rigid", "perifem/pd",
              "perifem/packing", "perifem/scene", "perifem/mesh", "perifem/shapes", "perifem/accessibility")


def oldest_commit(commits: Sequence[str]) -> str | None:
    """The commit of ``commits`` made first (by committer time), one not in this repository's
    history counting as the oldest; None for none. A record of results made with several commits
    is only as recent as this one."""
    def made(commit: str) -> float:
        when = _git("log", "-1", "--format=%ct", commit, "--")
        return float(when) if when and when.strip().isdigit() else float("-inf")

    return min(commits, key=made) if commits else None


def recorded_code(data) -> dict | None:
    """The ``code`` record of a loaded JSON document, or None."""
    if not isinstance(data, dict):
        return None
    for holder in (data, data.get("provenance")):
        if isinstance(holder, dict) and isinstance(holder.get("code"), dict):
            return holder["code"]
    return None


def _record_of(path: Path, cache: dict) -> dict | None:
    if path.suffix == ".json":
        try:
            return recorded_code(json.loads(path.read_text()))
        except (OSError, ValueError):
            return None
    for source in (path.with_suffix(".json"), path.parent / "summary.json"):  # its own JSON, then the folder's
        if source not in cache:
            cache[source] = _record_of(source, cache) if source.is_file() else None
        if cache[source] is not None:
            return cache[source]
    return None


def stale_reason(code: dict | None, code_paths: Sequence[str] = CODE_PATHS, cache: dict | None = None) -> str | None:
    """Why a result recorded with ``code`` does not match the code now (module doc), or None.

    ``cache`` (commit -> the newest later commit touching ``code_paths``) saves git calls over
    many results."""
    cache = {} if cache is None else cache
    commit = code.get("commit") if code else None
    if not commit:
        return "no provenance"
    if code.get("dirty"):
        return f"uncommitted code (made at {code.get('describe') or commit})"
    if commit not in cache:
        known = _git("cat-file", "-e", f"{commit}^{{commit}}") is not None
        cache[commit] = _git("log", "-1", "--format=%h %s", f"{commit}..HEAD", "--", *code_paths) if known else None
    if cache[commit] is None:
        return f"unknown commit {commit[:12]}"
    if cache[commit]:
        return f"code changed since {commit[:12]}: {cache[commit]}"
    return None


def stale_results(folder: str | Path, code_paths: Sequence[str] = CODE_PATHS) -> list[tuple[Path, str]]:
    """(file, reason) for every result file under ``folder`` that does not match the code (module doc).

    Files whose name starts with a dot are skipped; so is everything when ``folder`` holds none.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"results folder {folder} does not exist")
    cache: dict = {}
    newest: dict = {}
    out = []
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith(".")):
        why = stale_reason(_record_of(path, cache), code_paths, newest)
        if why is not None:
            out.append((path, why))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the stale result files under each folder given; status 1 when any is named."""
    import argparse

    parser = argparse.ArgumentParser(prog="results-check", description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="result folders to check")
    args = parser.parse_args(argv)
    named = [item for f in args.folders for item in stale_results(f)]
    for path, reason in named:
        print(f"{path}: {reason}")
    if not named:
        print(f"all result files match the code at {ROOT}")
    return 1 if named else 0


if __name__ == "__main__":
    sys.exit(main())
