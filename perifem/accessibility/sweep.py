"""Parameter sweeps of the accessibility, split over MPI ranks.

Values are dealt round-robin (value ``i`` to rank ``i % size``), every rank computes its
values with :func:`.exact.accessibility_family` (or the baseline), and rank 0 gathers the rows
in the original order. Each row is a deterministic function of its value, so serial and
parallel runs give identical tables; wall times are kept out of the table (CSV) and go to the
JSON file only.

Example
-------
``mpirun -n 2 perifem accessibility sweep --family pacman --param mouth --from 0deg --to 95deg --step 2deg``
"""
from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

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


def compute_row(family: str, param: str, value: float, fixed: Mapping[str, Any] | None = None,
                method: str = "exact", **kwargs) -> dict[str, Any]:
    """One table row: the accessibility of ``family`` with ``param = value``."""
    from perifem.accessibility.baseline import accessibility_baseline
    from perifem.accessibility.exact import accessibility_family
    from perifem.shapes import get_family

    params = dict(fixed or {})
    params[param] = float(value)
    if method == "exact":
        r = accessibility_family(family, params, **kwargs)
    elif method == "baseline":
        fam = get_family(family)
        res = kwargs.get("resolution", 128) if fam.curved else None
        r = accessibility_baseline(fam.make(params, resolution=res), arc_segments=res)
    else:
        raise ValueError(f"sweep method {method!r} is not one of exact, baseline")
    lo, hi = r.inaccessibility_bracket
    row = {"value": float(value), "accessibility": r.accessibility, "inaccessibility": r.inaccessibility,
           "i_lower": lo, "i_upper": hi, "angular_coverage": r.angular_coverage,
           "grain_area": r.grain_area, "hull_area": r.hull_area, "rotations": r.rotations,
           "arc_segments": r.arc_segments if r.arc_segments is not None else ""}
    return {"row": row, "seconds": r.seconds}


def run_sweep(family: str, param: str, values: Sequence[float], fixed: Mapping[str, Any] | None = None,
              comm: Any = None, method: str = "exact", **kwargs) -> dict[str, Any] | None:
    """Compute a sweep, splitting ``values`` round-robin over the ranks of ``comm``.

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
    method : {"exact", "baseline"}
    **kwargs
        Passed to :func:`.exact.accessibility_family`.

    Returns
    -------
    dict or None
        On rank 0: ``{"family", "param", "fixed", "rows", "seconds", "row_seconds", "ranks"}``;
        None on the other ranks.
    """
    rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
    t0 = time.perf_counter()
    mine = [(i, compute_row(family, param, v, fixed, method, **kwargs))
            for i, v in enumerate(values) if i % size == rank]
    gathered = [mine] if comm is None else comm.gather(mine, root=0)
    elapsed = time.perf_counter() - t0
    if comm is not None:
        elapsed = comm.allreduce(elapsed, op=_mpi_max())
    if rank != 0:
        return None
    merged = sorted((item for part in gathered for item in part), key=lambda t: t[0])
    return {"family": family, "param": param, "fixed": dict(fixed or {}), "method": method,
            "options": {k: v for k, v in kwargs.items()},
            "rows": [m[1]["row"] for m in merged], "row_seconds": [m[1]["seconds"] for m in merged],
            "seconds": elapsed, "ranks": size}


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
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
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
