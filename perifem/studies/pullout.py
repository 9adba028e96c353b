r"""Pull-out test: pull single grains out of a settled pile at a slow constant speed.

For each chosen grain the pull-out scene is the run's scene with

* every free 2D grain type placed from the run's ``final_<type>.csv`` (at rest), the chosen grain
  taken out of its type into a type of its own, ``<type>_pulled``: kinematic (``fixed``), moving
  at ``speed`` against gravity (+y without gravity) whatever the forces, same shape, size and
  material, and the contact laws of its type (pairs naming the type are copied for it);
* the same walls and loads, ``[time] t_end = distance / speed``, no settle stop, no column test,
  outputs under ``<out>/<type>_<row>/``;
* with ``free_within`` (m), only the grains of the pulled grain's type whose centres lie within
  that distance of the pulled centre's path (the segment it travels) stay free: those up to
  ``2 * size`` beyond (``size``: the type's size, the outer radius) are held at rest (kinematic,
  type ``<type>_held``, contact laws of the type), and the others are left out. A held grain
  touches only free grains near the path, and a left-out one could touch only a grain that moved
  a grain diameter, far more than a slow pull moves the grains beside the pulled one; the cost
  then follows the neighbourhood, not the pile. It is an approximation: the grains left out no
  longer weigh on the neighbourhood and the held ones do not give way (on a settled 30-cross pile,
  free within three diameters, the peak force came out 23 % and the work 9 % below the whole
  pile's: ``experiments/bench/bench_pullout.py``).

The force the other grains and the walls exert on the pulled grain is recorded like a wall
reaction (``walls.csv``, column ``<type>_pulled_f*``: the mean over each output interval) and
reduced by :func:`perifem.measures.pullout.pullout_resistance` to the peak resistance and the work.
The pulled type names ``model = "peridynamic"``: a moving kinematic type with that model runs on
the node-based runner, the one that moves kinematic grains and records their reactions (the
grain has no bonds, and rigid free grains stay rigid there).
A slow pull (speed well below the grains' impact speeds) makes the record quasi-static.
"""
from __future__ import annotations

import csv
import dataclasses
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from mpi4py import MPI

from perifem.measures.pullout import pullout_resistance
from perifem.solver.packing_measures import settled_grains

__all__ = ["choose_grains", "middle_third", "pull_direction", "pullout_scene", "pull_out"]


def pull_direction(scene: Any) -> np.ndarray:
    """Unit vector against gravity (+y without gravity)."""
    g = np.asarray(scene.loads.gravity, float)
    norm = float(np.linalg.norm(g))
    return -g / norm if norm > 0 else np.array([0.0, 1.0])


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _write(path: Path, header: list[str], rows: list[list[str]]) -> Path:
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows([header, *rows])
    return path


def pullout_scene(scene: Any, placements: Sequence, grain: tuple[str, int], speed: float, distance: float,
                  out: Path, free_within: float | None = None) -> Any:
    """The pull-out scene of one grain (module docstring); writes its placement CSVs into ``out``.

    Parameters
    ----------
    scene : Scene
        The settled run's validated scene (2D).
    placements : sequence of path
        The run's ``final_<type>.csv`` files.
    grain : (type name, row)
        The grain to pull: its type and its row in that type's final placement.
    speed, distance : float
        Pull speed (m/s, > 0) and distance (m, > 0).
    out : Path
        The pull run's output folder (created).
    free_within : float, optional
        Distance (m, > 0) from the pulled centre's path within which the grains stay free (module
        docstring); default: every grain free.
    """
    if free_within is not None and not free_within > 0:
        raise ValueError(f"pull-out: free_within = {free_within!r} m must be > 0")
    if scene.packing.dim != 2:
        raise ValueError("pull-out: 2D scenes only (final placements are 2D poses)")
    if not speed > 0 or not distance > 0:
        raise ValueError(f"pull-out: speed = {speed!r} m/s and distance = {distance!r} m must be > 0")
    name, row = grain
    by_name = {Path(p).stem[len("final_"):]: Path(p) for p in placements}
    if name not in by_name:
        raise ValueError(f"pull-out: no final placement of grain type {name!r} (have {sorted(by_name)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pulled = f"{name}_pulled"
    velocity = tuple(float(c) for c in speed * pull_direction(scene))
    grains = settled_grains(scene, placements, "pull-out")
    k = next(i for i, g in enumerate(grains) if g.name == name and not g.fixed)
    g = grains[k]
    header, rows = _rows(g.placement)
    if not 0 <= row < len(rows):
        raise ValueError(f"pull-out: grain row {row} is outside 0..{len(rows) - 1} of type {name!r}")
    xy = np.array([[float(r[header.index("x")]), float(r[header.index("y")])] for r in rows])
    gap = _path_distance(xy, xy[row], distance * pull_direction(scene))
    near = np.inf if free_within is None else free_within
    free = [r for i, r in enumerate(rows) if i != row and gap[i] <= near]
    held = [r for i, r in enumerate(rows) if near < gap[i] <= near + 2 * g.size]
    held_name = f"{name}_held"
    replaced = [dataclasses.replace(g, placement=_write(out / f"rest_{name}.csv", header, free),
                                    count=len(free))] if free else []
    if held:
        replaced.append(dataclasses.replace(g, name=held_name, placement=_write(out / f"{held_name}.csv", header, held),
                                            count=len(held), fixed=True))
    replaced.append(dataclasses.replace(g, name=pulled, placement=_write(out / f"{pulled}.csv", header, [rows[row]]),
                                        count=1, velocity=velocity, fixed=True, model="peridynamic"))
    grains[k:k + 1] = replaced
    pairs = tuple(scene.contact.pairs) + tuple(
        dataclasses.replace(p, between=tuple(copy if b == name else b for b in p.between))
        for copy in ((pulled, held_name) if held else (pulled,)) for p in scene.contact.pairs if name in p.between)
    return dataclasses.replace(
        scene, grains=tuple(grains), contact=dataclasses.replace(scene.contact, pairs=pairs),
        time=dataclasses.replace(scene.time, t_end=distance / speed, steps=None),
        stop=dataclasses.replace(scene.stop, settle_tolerance=None, settle_window=None),
        column=dataclasses.replace(scene.column, duration=None),
        output=dataclasses.replace(scene.output, dir=str(out)))


def _path_distance(points: np.ndarray, start: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """Distance (m) of ``points`` (n, 2) from the segment from ``start`` to ``start + travel``."""
    rel = points - start
    s = np.clip(rel @ travel / float(travel @ travel), 0.0, 1.0)
    return np.hypot(*(rel - s[:, None] * travel).T)


def pull_out(scene: Any, placements: Sequence, grains: Sequence[tuple[str, int]], out: Path, *, speed: float,
             distance: float, free_within: float | None = None, comm: MPI.Comm = MPI.COMM_WORLD,
             quiet: bool = True) -> list[dict]:
    """Pull each of ``grains`` out of the settled pile in turn (collective); one dict per grain.

    Each dict holds ``type``, ``row``, ``peak`` (N), ``peak_distance`` (m), ``work`` (J),
    ``distance`` (m), ``speed`` (m/s), ``free_within`` (m or None) and the run ``folder``. See
    :func:`pullout_scene`.
    """
    from perifem.solver.run import run_scene

    results = []
    for name, row in grains:
        folder = Path(out) / f"{name}_{row}"
        sub = pullout_scene(scene, placements, (name, row), speed, distance, folder, free_within) \
            if comm.rank == 0 else None
        sub = comm.bcast(sub, root=0)
        run_scene(sub, folder, quiet=quiet, comm=comm)
        res = None
        if comm.rank == 0:
            time, force = pulled_force(folder / "walls.csv", f"{name}_pulled")
            r = pullout_resistance(time - time[0], force, speed * pull_direction(scene))
            res = {"type": name, "row": int(row), "peak": r.peak, "peak_distance": r.peak_distance,
                   "work": r.work, "distance": r.distance, "speed": float(speed), "free_within": free_within,
                   "folder": str(folder)}
        results.append(comm.bcast(res, root=0))
    return results


def middle_third(placement: Path) -> tuple[np.ndarray, np.ndarray]:
    """The centres (m, (n, 2)) of a final placement and the rows of those in the middle third of
    the pile's width (between the 1/3 and 2/3 quantiles of x)."""
    xy = np.loadtxt(placement, delimiter=",", skiprows=1, ndmin=2)[:, :2]
    lo, hi = np.quantile(xy[:, 0], [1 / 3, 2 / 3])
    return xy, np.flatnonzero((xy[:, 0] >= lo) & (xy[:, 0] <= hi))


def choose_grains(placement: Path, count: int) -> list[int]:
    """Rows of ``count`` grains of a final placement to pull: from the middle third of the pile's
    width (:func:`middle_third`), at heights spread evenly from the bottom to the top of those
    (lowest first)."""
    if count < 1:
        raise ValueError(f"count = {count} must be >= 1")
    xy, middle = middle_third(placement)
    middle = middle[np.argsort(xy[middle, 1])]
    pick = np.unique(np.round(np.linspace(0, len(middle) - 1, min(count, len(middle)))).astype(int))
    return [int(r) for r in middle[pick]]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m perifem.studies.pullout RUN_DIR``: pull grains out of a settled run's pile.

    Reads the run's ``summary.json`` (its scene and final placements), pulls ``--grains`` grains of
    the first free type (:func:`choose_grains`) and writes ``RUN_DIR/pullout/pullout.json``.
    """
    import argparse
    import json

    from perifem.io.provenance import code_version
    from perifem.scene.load import load_scene

    parser = argparse.ArgumentParser(prog="pullout", description="Pull grains out of a settled pile.")
    parser.add_argument("run", type=Path, help="folder of a finished 2D run (with summary.json)")
    parser.add_argument("--scene", type=Path, help="its scene file (default: the one summary.json names)")
    parser.add_argument("--grains", type=int, default=3, help="grains to pull (default 3)")
    parser.add_argument("--speed", type=float, default=0.01, help="pull speed, m/s (default 0.01)")
    parser.add_argument("--distance", type=float, default=None,
                        help="pull distance, m (default: two grain diameters)")
    parser.add_argument("--free-within", type=float, default=None,
                        help="grains farther than this from the pulled grain's path are held or left out, m "
                             "(default: every grain free)")
    args = parser.parse_args(argv)
    summary = json.loads((args.run / "summary.json").read_text())
    scene = load_scene(args.scene or summary["provenance"]["scene"])
    placements = [args.run / Path(p).name for p in summary["final_placements"]]
    if not placements:
        raise ValueError(f"{args.run}/summary.json lists no final placements (a 2D run of free grains?)")
    name = Path(placements[0]).stem[len("final_"):]
    size = next(g.size for g in scene.grains if g.name == name)
    rows = choose_grains(placements[0], args.grains)
    out = args.run / "pullout"
    results = pull_out(scene, placements, [(name, r) for r in rows], out, speed=args.speed,
                       distance=args.distance or 4 * size,
                       free_within=args.free_within, quiet=False)
    if MPI.COMM_WORLD.rank == 0:
        (out / "pullout.json").write_text(json.dumps({"code": code_version(), "run": str(args.run),
                                                      "results": results}, indent=2))
        for r in results:
            print(f"{r['type']} row {r['row']}: peak {r['peak']:.4g} N at {r['peak_distance']:.3g} m, "
                  f"work {r['work']:.4g} J over {r['distance']:.3g} m")
    return 0


def pulled_force(walls_csv: Path, body: str) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and the force (N, (m, 2)) on kinematic body ``body`` from a run's ``walls.csv``."""
    data = np.genfromtxt(walls_csv, delimiter=",", names=True)
    missing = [c for c in (f"{body}_fx", f"{body}_fy") if c not in data.dtype.names]
    if missing:
        raise ValueError(f"{walls_csv}: no column {missing[0]!r} (columns: {', '.join(data.dtype.names)})")
    data = np.atleast_1d(data)
    return data["time"], np.column_stack([data[f"{body}_fx"], data[f"{body}_fy"]])


if __name__ == "__main__":
    import sys

    sys.exit(main())
