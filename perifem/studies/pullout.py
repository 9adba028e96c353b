r"""Pull-out test: pull single grains out of a settled pile at a slow constant speed.

For each chosen grain the pull-out scene is the run's scene with

* every free 2D grain type placed from the run's ``final_<type>.csv`` (at rest), the chosen grain
  taken out of its type into a type of its own, ``<type>_pulled``: kinematic (``fixed``), moving
  at ``speed`` against gravity (+y without gravity) whatever the forces, same shape, size and
  material, and the contact laws of its type (pairs naming the type are copied for it);
* the same walls and loads, ``[time] t_end = distance / speed``, no settle stop, no column test,
  outputs under ``<out>/<type>_<row>/``.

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

__all__ = ["choose_grains", "pull_direction", "pullout_scene", "pull_out"]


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
                  out: Path) -> Any:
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
    """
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
    rest = rows[:row] + rows[row + 1:]
    replaced = [dataclasses.replace(g, placement=_write(out / f"rest_{name}.csv", header, rest),
                                    count=len(rest))] if rest else []
    replaced.append(dataclasses.replace(g, name=pulled, placement=_write(out / f"{pulled}.csv", header, [rows[row]]),
                                        count=1, velocity=velocity, fixed=True, model="peridynamic"))
    grains[k:k + 1] = replaced
    pairs = tuple(scene.contact.pairs) + tuple(
        dataclasses.replace(p, between=tuple(pulled if b == name else b for b in p.between))
        for p in scene.contact.pairs if name in p.between)
    return dataclasses.replace(
        scene, grains=tuple(grains), contact=dataclasses.replace(scene.contact, pairs=pairs),
        time=dataclasses.replace(scene.time, t_end=distance / speed, steps=None),
        stop=dataclasses.replace(scene.stop, settle_tolerance=None, settle_window=None),
        column=dataclasses.replace(scene.column, duration=None),
        output=dataclasses.replace(scene.output, dir=str(out)))


def pull_out(scene: Any, placements: Sequence, grains: Sequence[tuple[str, int]], out: Path, *, speed: float,
             distance: float, comm: MPI.Comm = MPI.COMM_WORLD, quiet: bool = True) -> list[dict]:
    """Pull each of ``grains`` out of the settled pile in turn (collective); one dict per grain.

    Each dict holds ``type``, ``row``, ``peak`` (N), ``peak_distance`` (m), ``work`` (J),
    ``distance`` (m), ``speed`` (m/s) and the run ``folder``. See :func:`pullout_scene`.
    """
    from perifem.solver.run import run_scene

    results = []
    for name, row in grains:
        folder = Path(out) / f"{name}_{row}"
        sub = pullout_scene(scene, placements, (name, row), speed, distance, folder) if comm.rank == 0 else None
        sub = comm.bcast(sub, root=0)
        run_scene(sub, folder, quiet=quiet, comm=comm)
        res = None
        if comm.rank == 0:
            time, force = pulled_force(folder / "walls.csv", f"{name}_pulled")
            r = pullout_resistance(time - time[0], force, speed * pull_direction(scene))
            res = {"type": name, "row": int(row), "peak": r.peak, "peak_distance": r.peak_distance,
                   "work": r.work, "distance": r.distance, "speed": float(speed), "folder": str(folder)}
        results.append(comm.bcast(res, root=0))
    return results


def choose_grains(placement: Path, count: int) -> list[int]:
    """Rows of ``count`` grains of a final placement to pull: from the middle third of the pile's
    width, at heights spread evenly from the bottom to the top of those (lowest first)."""
    xy = np.loadtxt(placement, delimiter=",", skiprows=1, ndmin=2)[:, :2]
    if count < 1:
        raise ValueError(f"count = {count} must be >= 1")
    lo, hi = np.quantile(xy[:, 0], [1 / 3, 2 / 3])
    middle = np.flatnonzero((xy[:, 0] >= lo) & (xy[:, 0] <= hi))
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
                        help="pull distance, m (default: two grain sizes)")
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
                       distance=args.distance or 4 * size, quiet=False)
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
