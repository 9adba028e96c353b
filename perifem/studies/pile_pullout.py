"""Pull-out forces of a finished 2D pile, from its final placements: grains at one depth below the
surface pulled out at a slow constant speed.

:func:`pile_pullout` picks ``grains`` grains of the middle third of the pile's width whose centres
lie closest to ``depth`` grain sizes (the outer radius) below the highest centre there
(:func:`depth_grains`: every shape's grains are pulled from under the same overburden, not from
the bottom, where a pulled grain would lift the whole column), pulls each in turn with
:func:`perifem.studies.pullout.pull_out` (the whole pile free, its walls in place) against gravity
at ``speed`` over ``distance`` sizes, and reports the peak resistance and the work of each, and
their medians over the grains in units of the pulled grain's weight rho |D| g (N per m of
thickness) and of its weight times its size (J per m). The median, because the pulls are
heavy-tailed: in a settled pile of hooked crosses one grain of three came out at 2 weights and
another jammed at 200 (its hooks caught, the grains above arched against the walls).
:func:`pullout_table` measures each pile in a fresh process.

``python -m perifem.studies.pile_pullout RUN_DIR [--grains 3] [--depth 2] [--speed 0.02]
[--distance 4] [--statistic median]`` prints the measure as one JSON line.
"""
from __future__ import annotations

import functools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from perifem.studies.pile_cache import cached_measures, final_placements, placements_digest

__all__ = ["PULLOUT_KEYS", "depth_grains", "pile_pullout", "pullout_table", "with_pullout"]

#: The keys :func:`with_pullout` puts into a run's summary.
PULLOUT_KEYS = ("pullout_peak_weight", "pullout_work_weight", "pulled_grains")

#: The settings a pull-out measure depends on (:func:`pile_pullout`'s keywords).
DEFAULTS = {"grains": 3, "depth": 2.0, "speed": 0.02, "distance": 4.0, "statistic": "median"}


def depth_grains(placement: Path, count: int, depth: float) -> list[int]:
    """Rows of the ``count`` grains of a final placement in the middle third of the pile's width
    (:func:`perifem.studies.pullout.middle_third`) whose centres lie closest to ``depth`` (m, >= 0) below the highest centre of that third,
    shallowest first."""
    from perifem.studies.pullout import middle_third

    if count < 1 or not depth >= 0:
        raise ValueError(f"depth_grains: count = {count} must be >= 1 and depth = {depth} >= 0")
    xy, middle = middle_third(placement)
    below = xy[middle, 1].max() - xy[middle, 1]
    pick = middle[np.argsort(np.abs(below - depth), kind="stable")[:count]]
    return [int(r) for r in pick[np.argsort(-xy[pick, 1], kind="stable")]]


def pile_pullout(folder: Path, grains: int = 3, depth: float = 2.0, speed: float = 0.02,
                 distance: float = 4.0, statistic: str = "median") -> dict:
    """The pull-out measure of the finished run in ``folder`` (module docstring; in this process).

    Parameters
    ----------
    folder : Path
        A 2D run folder with ``scene.toml`` and ``final_<type>.csv`` of one free grain type.
    grains : int
        Grains to pull (>= 1), one after the other, each from the settled pile.
    depth, distance : float
        Depth of the pulled centres below the highest one, and the pull distance, in units of the
        grain size (its outer radius, m).
    speed : float
        Pull speed (m/s, > 0).
    statistic : {"median", "mean"}
        How the pulled grains' values are summed up.

    Returns
    -------
    dict
        ``pullout_peaks`` (N/m) and ``pullout_works`` (J/m) per pulled grain, their ``statistic``
        over the grain's weight (``pullout_peak_weight``) and over its weight times its size
        (``pullout_work_weight``), ``pulled_grains``, ``rows``, ``grain_weight`` (N/m),
        ``grain_size`` (m), the settings under :data:`DEFAULTS`' names, ``cpu_seconds`` and
        ``placements`` (a digest).
    """
    if statistic not in ("median", "mean"):
        raise ValueError(f"pile_pullout: statistic = {statistic!r} is not 'median' or 'mean'")
    from mpi4py import MPI

    from perifem.scene.load import load_scene
    from perifem.shapes import get_family
    from perifem.studies.pullout import pull_out

    cpu = time.process_time()
    scene = load_scene(folder / "scene.toml")
    placements = final_placements(folder)
    if len(placements) != 1:
        raise ValueError(f"{folder}: the pull-out measure takes piles of one grain type ({len(placements)} here)")
    name = placements[0].stem[len("final_"):]
    g = next(t for t in scene.grains if t.name == name)
    weight = (scene.materials[g.material].rho * get_family(g.family).exact_measure(g.params) * g.size**2
              * float(np.linalg.norm(scene.loads.gravity)))
    if not weight > 0:
        raise ValueError(f"{folder}: the pull-out measure needs gravity and a grain of positive mass")
    rows = depth_grains(placements[0], grains, depth * g.size)
    with tempfile.TemporaryDirectory() as tmp:
        pulls = pull_out(scene, placements, [(name, r) for r in rows], Path(tmp), speed=speed,
                         distance=distance * g.size, comm=MPI.COMM_SELF)
    peaks, works = [p["peak"] for p in pulls], [p["work"] for p in pulls]
    total = np.median if statistic == "median" else np.mean
    return {"pullout_peaks": peaks, "pullout_works": works, "rows": rows, "pulled_grains": len(rows),
            "pullout_peak_weight": float(total(peaks)) / weight,
            "pullout_work_weight": float(total(works)) / (weight * g.size), "grain_weight": weight,
            "grain_size": g.size, "grains": grains, "depth": depth, "speed": speed, "distance": distance,
            "statistic": statistic,
            "cpu_seconds": time.process_time() - cpu, "placements": placements_digest(folder)}


def _in_process(folder: Path, **settings) -> dict:
    """:func:`pile_pullout` in a fresh Python process (the pulls start MPI, which must not start in
    a forked worker); the child's measure, as its JSON line."""
    cmd = [sys.executable, "-m", "perifem.studies.pile_pullout", str(folder)]
    cmd += [a for k, v in settings.items() for a in (f"--{k}", str(v))]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {done.returncode}):\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def pullout_table(folders: list[Path], cache: Path, workers: int = 1, root: Path | None = None,
                  measure: Iterable[Path] | None = None, done: Callable[[Path, dict], None] | None = None,
                  **settings) -> dict[Path, dict]:
    """:func:`pile_pullout` of the finished folders, cached in the JSON ``cache`` by folder
    (:func:`perifem.studies.pile_cache.cached_measures`: valid while the placements and the
    settings, :data:`DEFAULTS` updated by ``settings``, are the folder's; the folders of
    ``measure``, default all, without a valid entry are measured, each in its own process)."""
    unknown = set(settings) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"pullout_table: unknown settings {sorted(unknown)} (known: {', '.join(DEFAULTS)})")
    full = DEFAULTS | settings
    return cached_measures(folders, cache, functools.partial(_in_process, **full), full, workers=workers,
                           root=root, measure=measure, done=done)


def with_pullout(summary: dict, entry: dict | None) -> dict:
    """A run's summary with the :data:`PULLOUT_KEYS` of a :func:`pile_pullout` entry (None without one)."""
    return summary | ({k: entry[k] for k in PULLOUT_KEYS} if entry is not None else dict.fromkeys(PULLOUT_KEYS))


def main(argv: list[str] | None = None) -> int:
    """``python -m perifem.studies.pile_pullout RUN_DIR``: the pull-out measure as one JSON line."""
    import argparse

    ap = argparse.ArgumentParser(description="Pull grains at one depth out of a finished 2D pile")
    ap.add_argument("run", type=Path, help="run folder (scene.toml and final_<type>.csv)")
    ap.add_argument("--grains", type=int, default=DEFAULTS["grains"], help="grains to pull (default 3)")
    ap.add_argument("--depth", type=float, default=DEFAULTS["depth"],
                    help="depth of the pulled centres below the highest one, in grain sizes (default 2)")
    ap.add_argument("--speed", type=float, default=DEFAULTS["speed"], help="pull speed, m/s (default 0.02)")
    ap.add_argument("--distance", type=float, default=DEFAULTS["distance"],
                    help="pull distance, in grain sizes (default 4)")
    ap.add_argument("--statistic", choices=("median", "mean"), default=DEFAULTS["statistic"],
                    help="how the pulled grains' values are summed up (default median)")
    args = ap.parse_args(argv)
    entry = pile_pullout(args.run, args.grains, args.depth, args.speed, args.distance, args.statistic)
    print(json.dumps(entry), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
