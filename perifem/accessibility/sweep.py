"""Parameter sweeps of the accessibility, split over MPI ranks, in 2D and 3D.

Values are dealt round-robin over groups of ranks (value ``i`` to group ``i % groups``), or,
given their expected costs, largest first to the least-loaded group (:func:`balanced_groups`;
:func:`previous_costs` reads them from an earlier sweep's JSON); every group computes its values
and rank 0 gathers the rows in the original order. The 2D methods
(:func:`.exact.accessibility_family`, :func:`.certified.accessibility_certified_family`, the
baseline) run on one rank each (``groups = size``).
The 3D voxel FFT method (``method="fft3d"``, :func:`.fft3d.accessibility_3d`) also splits the
rotations: with more ranks than values the ranks form ``groups = len(values)`` sub-communicators
(``comm.Split``) and each group deals its value's rotations over its ranks. Each row is a
deterministic function of its value (the 3D rotation split OR-reduces the covered sets), so
serial and parallel runs give identical tables; wall times are kept out of the table (CSV) and
go to the JSON file only.

The dimension hook is :data:`METHODS`: per method, the dimension, whether it takes a
communicator, and the function computing an :class:`.result.AccessibilityResult`; 3D tables
have the extra column ``voxel_size`` (:func:`table_columns`) and their JSON the top-level key
``voxel_size`` and per-row ``diagnostics`` (sampled bracket, covering radius, rotation set).

Examples
--------
``mpirun -n 2 perifem accessibility sweep --family pacman --param mouth --from 0deg --to 95deg --step 2deg``
``mpirun -n 2 perifem accessibility sweep sphere_pacman --dim 3 --param mouth --values 45deg 60deg 90deg --voxel-size 0.07``
"""
from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np

TABLE_COLUMNS = ("value", "accessibility", "inaccessibility", "i_lower", "i_upper",
                 "angular_coverage", "grain_area", "hull_area", "rotations", "arc_segments")
"""Columns of the sweep table (CSV); identical for serial and parallel runs."""


def sweep_values(start: float, stop: float, step: float) -> np.ndarray:
    """``start, start + step, ...`` up to ``stop`` inclusive (within 1e-9 of a step)."""
    if not step > 0:
        raise ValueError(f"step = {step!r} must be > 0")
    if stop < start:
        raise ValueError(f"--to ({stop:g}) must be >= --from ({start:g})")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(n)


def table_columns(method: str = "exact") -> tuple[str, ...]:
    """Columns of the sweep table of ``method``: :data:`TABLE_COLUMNS`, plus ``voxel_size`` in 3D."""
    return TABLE_COLUMNS + (("voxel_size",) if _method(method).dim == 3 else ())


def balanced_groups(costs: Sequence[float], groups: int) -> np.ndarray:
    """Group of each value: largest expected cost first, each to the group with the least cost
    so far (ties: the lower group), so that the groups finish close together.

    Parameters
    ----------
    costs : sequence of float
        Expected cost of each value (any unit, >= 0).
    groups : int
        Number of groups (>= 1).

    Returns
    -------
    ndarray of int, the group of each value (deterministic).
    """
    costs = np.asarray(costs, float)
    if groups < 1:
        raise ValueError(f"groups = {groups!r} must be >= 1")
    if not (np.isfinite(costs).all() and (costs >= 0).all()):
        raise ValueError("costs: expected costs must be finite and >= 0")
    load, owner = np.zeros(groups), np.zeros(len(costs), int)
    for i in np.argsort(-costs, kind="stable"):
        g = int(np.argmin(load))
        owner[i], load[g] = g, load[g] + costs[i]
    return owner


def previous_costs(path: str | Path, values: Sequence[float], method: str | None = None) -> list[float] | None:
    """Expected cost of each value from an earlier sweep's JSON (:func:`write_sweep`): its row
    times, interpolated linearly in the swept parameter; None when the file does not exist or
    (``method`` given) holds another method's sweep."""
    path = Path(path)
    if not path.exists():
        return None
    old = json.loads(path.read_text())
    if method is not None and old.get("method") != method:
        return None
    x = np.array([r["value"] for r in old["rows"]], float)
    order = np.argsort(x)
    return np.interp(np.asarray(values, float), x[order], np.asarray(old["row_seconds"], float)[order]).tolist()


class _Method(NamedTuple):
    dim: int
    takes_comm: bool
    compute: Callable[..., Any]


def _exact(family, params, comm, **kwargs):
    from perifem.accessibility.exact import accessibility_family

    return accessibility_family(family, params, **kwargs)


def _certified(family, params, comm, **kwargs):
    from perifem.accessibility.certified import accessibility_certified_family

    return accessibility_certified_family(family, params, **kwargs)


def _baseline(family, params, comm, **kwargs):
    from perifem.accessibility.baseline import accessibility_baseline
    from perifem.shapes import get_family

    fam = get_family(family)
    res = kwargs.get("resolution", 128) if fam.curved else None
    return accessibility_baseline(fam.make(params, resolution=res), arc_segments=res)


def _fft3d(family, params, comm, **kwargs):
    from perifem.accessibility.fft3d import accessibility_3d

    return accessibility_3d(family, params=params, comm=comm, **kwargs)


METHODS = {"exact": _Method(2, False, _exact), "certified": _Method(2, False, _certified),
           "baseline": _Method(2, False, _baseline), "fft3d": _Method(3, True, _fft3d)}
"""Sweep methods: dimension, whether the method splits its own work over a communicator, and
``compute(family, params, comm, **kwargs) -> AccessibilityResult``."""

DIAGNOSTICS_3D = ("sampled_bracket", "rotations_certified", "covering_radius", "rotation_set", "grid_size")
"""Per-row diagnostics of 3D sweeps (from ``AccessibilityResult.extra``), JSON only."""


def _method(method: str) -> _Method:
    if method not in METHODS:
        raise ValueError(f"sweep method {method!r} is not one of {', '.join(METHODS)}")
    return METHODS[method]


def compute_row(family: str, param: str, value: float, fixed: Mapping[str, Any] | None = None,
                method: str = "exact", comm: Any = None, **kwargs) -> dict[str, Any]:
    """One table row: the accessibility of ``family`` with ``param = value``.

    Returns ``{"row", "seconds", "diagnostics", "work"}`` (diagnostics: None in 2D; work: the
    certified method's cost record, else None). ``comm`` is passed
    to the methods that split their own work (3D: the rotations).
    """
    m = _method(method)
    params = dict(fixed or {})
    params[param] = float(value)
    r = m.compute(family, params, comm, **kwargs)
    lo, hi = r.inaccessibility_bracket
    row = {"value": float(value), "accessibility": r.accessibility, "inaccessibility": r.inaccessibility,
           "i_lower": lo, "i_upper": hi, "angular_coverage": r.angular_coverage,
           "grain_area": r.grain_area, "hull_area": r.hull_area, "rotations": r.rotations,
           "arc_segments": r.arc_segments if r.arc_segments is not None else ""}
    diag = None
    if m.dim == 3:
        row["voxel_size"] = float(r.voxel_size)
        diag = {k: (list(r.extra[k]) if isinstance(r.extra.get(k), tuple) else r.extra.get(k)) for k in DIAGNOSTICS_3D}
    return {"row": row, "seconds": r.seconds, "diagnostics": diag, "work": r.extra.get("work")}


def run_sweep(family: str, param: str, values: Sequence[float], fixed: Mapping[str, Any] | None = None,
              comm: Any = None, method: str = "exact", costs: Sequence[float] | None = None,
              **kwargs) -> dict[str, Any] | None:
    """Compute a sweep, splitting ``values`` (and in 3D the rotations) over the ranks of ``comm``.

    Parameters
    ----------
    family, param : str
        Family and swept parameter.
    values : sequence of float
        Parameter values (radians for angles).
    fixed : mapping, optional
        Other parameters.
    comm : mpi4py communicator, optional
        None: serial.
    method : {"exact", "certified", "baseline", "fft3d"}
        ``"exact"``: exact at sampled rotations; ``"certified"``: guaranteed bracket (columns
        ``i_lower``, ``i_upper``; the width and work of each row go to ``row_work``).
    costs : sequence of float, optional
        Expected cost of each value: values go to groups by :func:`balanced_groups` instead of
        round-robin (the table is the same either way).
    **kwargs
        Passed to the method (:func:`.exact.accessibility_family`, or
        :func:`.fft3d.accessibility_3d`: ``voxel_size``, ``rotations``, ...).

    Returns
    -------
    dict or None
        On rank 0: ``{"family", "param", "fixed", "method", "options", "columns", "rows",
        "row_seconds", "seconds", "ranks", "groups", "group_of_value"}``, for the certified method ``"row_work"``,
        in 3D also ``"voxel_size"`` and ``"diagnostics"``; None on the other ranks.
    """
    m = _method(method)
    if len(values) == 0:
        raise ValueError("values: the sweep needs at least one value")
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    groups = min(size, len(values)) if m.takes_comm else size
    sub = None
    if comm is not None and groups < size:
        sub = comm.Split(rank % groups, rank)
    if costs is not None and len(costs) != len(values):
        raise ValueError(f"costs: {len(costs)} expected costs for {len(values)} values")
    owner = np.arange(len(values)) % groups if costs is None else balanced_groups(costs, groups)
    t0 = time.perf_counter()
    mine = [(i, compute_row(family, param, v, fixed, method, comm=sub, **kwargs))
            for i, v in enumerate(values) if owner[i] == rank % groups]
    if sub is not None:
        if sub.Get_rank() != 0:
            mine = []
        sub.Free()
    gathered = [mine] if comm is None else comm.gather(mine, root=0)
    elapsed = time.perf_counter() - t0
    if comm is not None:
        elapsed = comm.allreduce(elapsed, op=_mpi_max())
    if rank != 0:
        return None
    merged = sorted((item for part in gathered for item in part), key=lambda t: t[0])
    out = {"family": family, "param": param, "fixed": dict(fixed or {}), "method": method,
           "options": {k: v for k, v in kwargs.items()}, "columns": list(table_columns(method)),
           "rows": [r["row"] for _, r in merged], "row_seconds": [r["seconds"] for _, r in merged],
           "seconds": elapsed, "ranks": size, "groups": groups, "group_of_value": owner.tolist()}
    if method == "certified":
        out["row_work"] = [r["work"] for _, r in merged]
    if m.dim == 3:
        out["voxel_size"] = merged[0][1]["row"]["voxel_size"]
        out["diagnostics"] = [r["diagnostics"] for _, r in merged]
    return out


def _mpi_max():
    from mpi4py import MPI

    return MPI.MAX


def write_sweep(result: Mapping[str, Any], out_dir: str | Path, plot: bool = True) -> dict[str, Path]:
    """Write ``<family>_<param>.csv`` (the table), ``.json`` (table + timings) and ``.png`` (A and I)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{result['family']}_{result['param']}"
    paths = {"csv": out / f"{stem}.csv", "json": out / f"{stem}.json"}
    with open(paths["csv"], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=result["columns"])
        w.writeheader()
        for row in result["rows"]:
            w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in row.items()})
    clean = json.loads(json.dumps(result, default=float).replace("NaN", "null"))
    paths["json"].write_text(json.dumps(clean, indent=1))
    if plot:
        paths["png"] = out / f"{stem}.png"
        plot_sweep(result, paths["png"])
    return paths


def plot_sweep(result: Mapping[str, Any], path: str | Path) -> None:
    """A and I (with its bracket) against the swept parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    x = np.array([r["value"] for r in rows])
    angle = result["param"] in ("mouth",)
    xs = np.degrees(x) if angle else x
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot(xs, [r["accessibility"] for r in rows], "o-", ms=3, label="A")
    ax.plot(xs, [r["inaccessibility"] for r in rows], "s-", ms=3, label="I")
    ax.fill_between(xs, [r["i_lower"] for r in rows], [r["i_upper"] for r in rows], alpha=0.3,
                    color="C1", label="I bracket")
    ax.set_xlabel(f"{result['param']} ({'deg' if angle else 'nominal units'})")
    ax.set_ylabel("fraction of hull area")
    ax.set_title(f"{result['family']}: accessibility vs {result['param']}")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
