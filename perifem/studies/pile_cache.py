"""Measures of finished piles taken again from their final placements, cached by run folder.

A study measures some things from a finished run's final placements after the run (the locking
at a finer pixel, :mod:`perifem.studies.locking`; the pull-out forces,
:mod:`perifem.studies.pile_pullout`). :func:`cached_measures` keeps each measure in a JSON cache
under the folder's path; an entry is valid while the run's placements (their digest,
:func:`placements_digest`) and the measure's settings are those it was made with.
"""
from __future__ import annotations

import hashlib
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from perifem.io.provenance import code_version

__all__ = ["final_placements", "placements_digest", "cached_measures"]


def final_placements(folder: Path) -> list[Path]:
    """The finished run's ``final_<type>.csv`` files in ``folder``, sorted; an error if there are none."""
    paths = sorted(Path(folder).glob("final_*.csv"))
    if not paths:
        raise FileNotFoundError(f"{folder}: no final_<type>.csv (the run has not finished)")
    return paths


def placements_digest(folder: Path) -> str:
    """A digest (16 hex digits) of the names and contents of the run's final placements."""
    h = hashlib.sha256()
    for p in final_placements(folder):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def cached_measures(folders: list[Path], cache: Path, measure_fn: Callable[[Path], dict],
                    settings: Mapping[str, Any], workers: int = 1, root: Path | None = None,
                    measure: Iterable[Path] | None = None,
                    done: Callable[[Path, dict], None] | None = None) -> dict[Path, dict]:
    """``measure_fn(folder)`` of every folder of ``folders`` that has finished, kept in the JSON
    ``cache`` under the folder's path relative to ``root`` (default: as given).

    ``measure_fn`` returns a dict holding ``settings`` (the values the measure depends on) and
    ``placements`` (:func:`placements_digest` of what it measured); it must be picklable (a
    module-level function or a :func:`functools.partial` of one). An entry is valid while its
    placements and ``settings`` are the folder's. The folders of ``measure`` (default: all of
    ``folders``; ``()``: none) without a valid entry are measured (``workers`` processes at a
    time; ``done(folder, entry)`` after each; the cache is written after each); the others without
    one are left out. Returns the valid entries by folder, each with the ``code`` that made it.
    """
    table = json.loads(cache.read_text()) if cache.exists() else {}
    wanted = set(folders if measure is None else measure)
    valid, todo = {}, []
    for f in folders:
        key = str(f.relative_to(root) if root is not None else f)
        if not list(f.glob("final_*.csv")):
            continue
        old = table.get(key)
        if old is not None and all(old.get(k) == v for k, v in settings.items()) \
                and old.get("placements") == placements_digest(f):
            valid[f] = old
        elif f in wanted:
            todo.append((key, f))
    if not todo:
        return valid
    code = code_version()
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        for (key, f), entry in zip(todo, pool.map(measure_fn, [f for _, f in todo])):
            table[key] = valid[f] = entry | {"code": code}
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps(table, indent=1, sort_keys=True))
            if done is not None:
                done(f, valid[f])
    return valid
