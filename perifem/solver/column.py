r"""Free-standing-column test: after a run, the final packing stands
on its floor alone.

The column scene is the run's scene with

* every free grain type placed from the run's ``final_<type>.csv`` (fitted rigid poses, at
  rest: the settled packing's residual velocities are dropped);
* only the walls that hold the packing up: planes whose normal points against gravity
  (n . g < 0), the floor face of a box (its face facing against gravity, as a plane) and meshed
  bodies; side walls and lids are removed;
* the container widened by its width (3D: and depth) on each side (grains may spread out), ``[time] t_end =
  [column] duration``, no settle stop, outputs under ``<out>/column/``.

Reported (``summary.json``, keys ``column_*``): the column's maximum and 95th-percentile heights,
their ratios to the run's final ones (1 = the column stands, < 1 = it collapsed), the collapse
``height_max - column_height_max`` (m), and the lateral spread of the grain centres (their
largest horizontal extent) over their spread before (``column_spread``, 1 = none).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.solver.packing_measures import settled_grains

__all__ = ["column_scene", "column_measures", "run_with_column"]


def _holding_walls(scene: Any) -> tuple:
    """The walls that hold the packing up, a box reduced to its floor face (see the module doc)."""
    g = np.asarray(scene.loads.gravity, float)
    if not np.any(g):
        raise ValueError("[column]: the column test needs gravity ([loads] gravity is zero)")
    dim = len(g)
    kept = []
    for w in scene.walls:
        if w.kind == "mesh":
            kept.append(w)
        elif w.kind == "plane":
            if float(np.dot(w.normal, g)) < 0.0:
                kept.append(w)
        else:
            lo, hi = np.asarray(w.bounds[:dim], float), np.asarray(w.bounds[dim:], float)
            axis = int(np.argmax(np.abs(g)))
            normal = np.zeros(dim)
            normal[axis] = -np.sign(g[axis])
            point = lo if normal[axis] > 0 else hi  # the lower face for gravity along -axis
            kept.append(dataclasses.replace(w, kind="plane", point=tuple(point), normal=tuple(normal), bounds=None))
    return tuple(kept)


def column_scene(scene: Any, placements: list, duration: float, out: Path) -> Any:
    """The column scene of a finished run (module docstring).

    Parameters
    ----------
    scene : Scene
        The run's validated scene (2D or 3D).
    placements : list of path
        The run's ``final_<type>.csv`` files.
    duration : float
        Simulated time of the column run (s).
    out : Path
        The column run's output folder.
    """
    dim = scene.packing.dim
    grains = settled_grains(scene, placements, "[column]")
    lo, hi = np.array(scene.packing.container[:dim], float), np.array(scene.packing.container[dim:], float)
    width = (hi - lo) * (np.arange(dim) < dim - 1)  # horizontal extents, 0 vertically
    packing = dataclasses.replace(scene.packing, container=(*(lo - width), *(hi + width)))
    return dataclasses.replace(
        scene, grains=tuple(grains), walls=_holding_walls(scene), packing=packing,
        time=dataclasses.replace(scene.time, t_end=duration, steps=None),
        stop=dataclasses.replace(scene.stop, settle_tolerance=None, settle_window=None),
        column=dataclasses.replace(scene.column, duration=None),
        output=dataclasses.replace(scene.output, dir=str(out)))


def _centre_spread(placements: list, dim: int) -> float:
    x = np.vstack([np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)[:, : dim - 1] for p in placements])
    return float(np.ptp(x, axis=0).max())


def column_measures(run: dict, column: dict) -> dict:
    """The ``column_*`` summary entries from the run's and the column run's summaries."""
    dim = len(run["momentum_final"])  # the spatial dimension of the run
    before, after = _centre_spread(run["final_placements"], dim), _centre_spread(column["final_placements"], dim)
    return {
        "column_duration": column["simulated_time"],
        "column_height_max": column["height_max"], "column_height_p95": column["height_p95"],
        "column_height_ratio": column["height_max"] / run["height_max"],
        "column_height_ratio_p95": column["height_p95"] / run["height_p95"],
        "column_collapse": run["height_max"] - column["height_max"],
        "column_spread": after / before if before > 0 else float("nan"),
        "column_steps": column["steps"], "column_seconds": column["seconds"],
    }


def run_with_column(run, scene: Any, out: Path, comm: MPI.Comm, **kwargs) -> dict:
    """``run(scene, out, comm=comm, **kwargs)``, then the column test when ``[column] duration`` is
    set: its entries are added to the returned summary and to ``out/summary.json``."""
    import json

    summary = run(scene, out, comm=comm, **kwargs)
    duration = scene.column.duration
    if duration is None:
        return summary
    summary = comm.bcast(summary if comm.rank == 0 else None, root=0)
    placements = summary["final_placements"]
    folder = Path(out) / "column"
    kwargs.pop("resume", None)
    kwargs.pop("max_steps", None)
    col = run(column_scene(scene, placements, duration, folder), folder, comm=comm, **kwargs)
    col = comm.bcast(col if comm.rank == 0 else None, root=0)
    summary.update(column_measures(summary, col))
    if comm.rank == 0:
        (Path(out) / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
