"""Kinematic locking of finished 2D piles, measured again from their final placements at a finer
resolution than a run measures it.

A run's summary gives interlocked pairs and grains locked into the pile
(:func:`perifem.measures.interlock.interlocked_pairs`, :func:`~perifem.measures.interlock.locked_grains`)
at the escape test's starting pixel without refinement, so that a run of up to 100 grains is not
held up at its end: in a settled pile most grains then get no verdict. :func:`pile_locking` repeats
both tests on the run's final placements (``final_<type>.csv``: the fitted rigid poses the run's own
measures used, placed on the same reference outlines, against the same walls and contact radius)
with ``refine`` halvings of the pixel, which decide most of them. With ``refine = 0`` it gives the
run's own counts.

The locked share is reported as a bracket: certainly locked grains over all grains (lower end),
and with the undetermined ones counted locked (upper end).
"""
from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Iterable

import numpy as np

from perifem.measures import grain_polygons
from perifem.measures.contacts import scene_planes
from perifem.measures.interlock import interlocked_pairs, locked_grains
from perifem.scene.load import load_scene
from perifem.studies.pile_cache import cached_measures, final_placements, placements_digest

__all__ = ["LOCKING_KEYS", "pile_locking", "pile_polygons", "locking_table", "with_locking"]

#: The summary keys :func:`pile_locking` measures again.
LOCKING_KEYS = ("interlocked_pairs", "interlocked_pairs_per_grain", "interlock_undetermined_pairs", "locked_grains",
                "locked_fraction", "locked_undetermined")


def pile_polygons(folder: Path) -> tuple[np.ndarray, float, list]:
    """The grain outlines (m) at a finished 2D run's final placements, its largest contact radius
    (m) and its planar walls, as the run's own measures had them."""
    from perifem.solver.build import _contact_radius, _outline, place_grains, reference_mesh
    from perifem.solver.packing_measures import settled_grains

    scene = load_scene(folder / "scene.toml")
    if scene.packing.dim != 2:
        raise ValueError(f"{folder}: locking is measured in 2D only (dim = {scene.packing.dim})")
    grains = settled_grains(scene, final_placements(folder), "pile_locking")
    if any(g.fixed for g in grains):
        raise ValueError(f"{folder}: scenes with fixed grain types are not supported")
    placed = dataclasses.replace(scene, grains=tuple(grains))
    grain_ref, transforms, references, _ = place_grains(placed, [reference_mesh(g) for g in placed.grains])
    outlines = np.array([_outline(r) for r in references], dtype=object)
    rot = np.array([t.rotation for t in transforms]).reshape(-1, 2, 2)
    shift = np.array([t.translation for t in transforms]).reshape(-1, 2)
    polygons = grain_polygons(outlines, rot, shift, kind=np.asarray(grain_ref))
    gap = max(_contact_radius(scene, g) for g in scene.grains)
    return polygons, gap, scene_planes(scene.walls, scene.packing.container)


def pile_locking(folder: Path, refine: int = 2) -> dict:
    """Interlocked pairs and locked grains of the finished run in ``folder`` (module docstring).

    Parameters
    ----------
    folder : Path
        A run folder with ``scene.toml`` and the run's ``final_<type>.csv``.
    refine : int
        Halvings of the escape tests' starting pixel (>= 0; 0 = the run's own resolution).

    Returns
    -------
    dict
        :data:`LOCKING_KEYS`, ``grains``, ``locked_fraction_upper`` (undetermined counted locked),
        ``refine``, ``cpu_seconds`` and ``placements`` (a digest of the final placements measured).
    """
    if refine < 0:
        raise ValueError(f"refine = {refine} must be >= 0")
    cpu = time.process_time()
    polygons, gap, walls = pile_polygons(folder)
    pairs = interlocked_pairs(polygons, refine=refine)
    pile = locked_grains(polygons, gap, walls=walls, refine=refine)
    n = len(polygons)
    return {"grains": n, "interlocked_pairs": pairs.n_interlocked, "interlocked_pairs_per_grain": pairs.pairs_per_grain,
            "interlock_undetermined_pairs": pairs.n_undetermined, "locked_grains": int(pile.locked.sum()),
            "locked_fraction": pile.fraction, "locked_undetermined": pile.n_undetermined,
            "locked_fraction_upper": (int(pile.locked.sum()) + pile.n_undetermined) / n if n else float("nan"),
            "refine": refine, "cpu_seconds": time.process_time() - cpu,
            "placements": placements_digest(folder)}


def locking_table(folders: list[Path], cache: Path, refine: int = 2, workers: int = 1, root: Path | None = None,
                  measure: Iterable[Path] | None = None, done=None) -> dict[Path, dict]:
    """:func:`pile_locking` of every folder of ``folders`` that has finished, kept in the JSON
    ``cache`` under the folder's path relative to ``root`` (default: as given): see
    :func:`perifem.studies.pile_cache.cached_measures` (an entry is valid while its placements and
    ``refine`` are the folder's; the folders of ``measure``, default all, without one are measured).
    Returns the valid entries by folder.
    """
    return cached_measures(folders, cache, functools.partial(pile_locking, refine=refine), {"refine": refine},
                           workers=workers, root=root, measure=measure, done=done)


def with_locking(summary: dict, entry: dict | None) -> dict:
    """A run's summary with its locking keys replaced by a :func:`pile_locking` entry (and
    ``locked_fraction_upper``, ``lock_refine`` added); without an entry they are None (not
    measured at the finer resolution)."""
    keys = LOCKING_KEYS + ("locked_fraction_upper",)
    if entry is None:
        return summary | dict.fromkeys(keys + ("lock_refine",))
    return summary | {k: entry[k] for k in keys} | {"lock_refine": entry["refine"]}


def main(argv: list[str] | None = None) -> int:
    """``python -m perifem.studies.locking RUN_DIR [RUN_DIR ...] [--refine K]``: the locking
    measures of finished runs, one JSON line each."""
    import argparse

    ap = argparse.ArgumentParser(description="Kinematic locking of finished 2D piles, at a finer pixel")
    ap.add_argument("runs", type=Path, nargs="+", help="run folders (scene.toml and final_<type>.csv)")
    ap.add_argument("--refine", type=int, default=2, help="halvings of the starting pixel (default 2; a run uses 0)")
    args = ap.parse_args(argv)
    for folder in args.runs:
        print(json.dumps({"run": str(folder)} | pile_locking(folder, args.refine)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
