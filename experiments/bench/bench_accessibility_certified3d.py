"""Benchmark of the certified 3D bracket (branch and bound over SO(3) cells; not a test).

Sphere pacman, mouth 60 degrees. In one run (run it on 2 MPI ranks):

1. the certified branch and bound at each voxel size of ``--voxel-sizes`` for ``--budget`` wall
   seconds each: the bracket after every chunk of cells (width against wall and CPU time), and
   the final width split into its voxel part and rotation part;
2. beside it, the voxel FFT method with sampled rotations (:func:`.fft3d.accessibility_3d`) at
   ``(voxel size, nested Hopf level)`` pairs of comparable cost: its certified bracket (lower end
   0 unless the covering radius is small) and its sampled bracket (rotations as sampled, not a
   bound on I).

The machine is shared: wall seconds, CPU seconds summed over the ranks and the load average
before and after are recorded side by side.

    mpirun -n 2 .venv/bin/python experiments/bench/bench_accessibility_certified3d.py \
        [--voxel-sizes 0.07 0.05] [--budget 240] [--fft 0.1:0 0.07:1]

writes ``experiments/bench/results/accessibility_certified3d.json`` and ``..._width.png`` (rank 0).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from perifem.accessibility.certified3d import certified_3d
from perifem.accessibility.cli3d import summary
from perifem.accessibility.fft3d import accessibility_3d
from perifem.accessibility.voxel import family_surface

OUT = Path(__file__).parent / "results" / "accessibility_certified3d.json"
PARAMS = {"mouth": "60deg"}


def cpu_all(comm, seconds: float) -> float:
    return comm.allreduce(seconds) if comm is not None else seconds


def certified_run(surf, h: float, budget: float, comm) -> dict:
    r = certified_3d(surf, h, width=1e-3, max_seconds=budget, comm=comm)
    s = summary(r)
    lo, hi = r.inaccessibility_bracket
    return {"voxel_size": h, "budget_seconds": budget, "bracket": [lo, hi], "width": hi - lo,
            "width_voxel": s["width_voxel"], "width_rotation": s["width_rotation"], "estimate": r.inaccessibility,
            "seconds": r.seconds, "cpu_seconds_all_ranks": s["work"]["cpu_seconds_all_ranks"],
            "work": {k: v for k, v in s["work"].items() if k != "trace"},
            "trace": [dict(zip(("seconds", "cpu_seconds_rank0", "cells", "i_lower", "i_upper"), t))
                      for t in s["work"]["trace"]]}


def fft_run(surf, h: float, level: int, comm) -> dict:
    c0 = time.process_time()
    r = summary(accessibility_3d(surf, h, level, comm=comm))
    lo, hi = r["inaccessibility_bracket"]
    slo, shi = r["sampled_bracket"]
    return {"voxel_size": h, "level": level, "rotations": r["rotations"], "seconds": r["seconds"],
            "cpu_seconds_all_ranks": cpu_all(comm, time.process_time() - c0), "estimate": r["inaccessibility"],
            "certified_bracket": [lo, hi], "certified_width": hi - lo, "sampled_bracket": [slo, shi],
            "sampled_width": shi - slo}


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for run in res["certified"]:
        t = [p["seconds"] for p in run["trace"]]
        ax.semilogx(t, [p["i_upper"] - p["i_lower"] for p in run["trace"]], "-", label=f"certified B&B, h={run['voxel_size']:g}")
    for run in res["fft_sampled"]:
        ax.semilogx([run["seconds"]], [run["certified_width"]], "s", label=f"FFT certified, h={run['voxel_size']:g} L{run['level']}")
        ax.semilogx([run["seconds"]], [run["sampled_width"]], "o", mfc="none",
                    label=f"FFT sampled (not a bound), h={run['voxel_size']:g} L{run['level']}")
    ax.axhline(0.01, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("wall seconds (2 ranks, shared machine)")
    ax.set_ylabel("bracket width in I")
    ax.set_title("sphere pacman 60 deg: certified bracket width vs time", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--voxel-sizes", type=float, nargs="+", default=[0.07, 0.05])
    ap.add_argument("--budget", type=float, default=240.0, help="wall seconds per certified run")
    ap.add_argument("--fft", nargs="*", default=["0.1:0", "0.07:1"], help="voxel size:nested Hopf level pairs")
    a = ap.parse_args()
    comm = None
    try:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None
    except ImportError:
        pass
    rank = 0 if comm is None else comm.Get_rank()
    surf = family_surface("sphere_pacman", PARAMS)
    res = {"machine": platform.processor() or platform.machine(), "ranks": 1 if comm is None else comm.Get_size(),
           "load_average_before": os.getloadavg(), "case": {"family": "sphere_pacman", "params": PARAMS},
           "certified": [], "fft_sampled": []}
    for h in a.voxel_sizes:
        res["certified"].append(certified_run(surf, h, a.budget, comm))
        if rank == 0:
            print({k: v for k, v in res["certified"][-1].items() if k != "trace"}, flush=True)
    for spec in a.fft:
        h, level = spec.split(":")
        res["fft_sampled"].append(fft_run(surf, float(h), int(level), comm))
        if rank == 0:
            print(res["fft_sampled"][-1], flush=True)
    res["load_average_after"] = os.getloadavg()
    if rank == 0:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(res, indent=1, default=float))
        plot(res, OUT.with_name("accessibility_certified3d_width.png"))
        best = min(res["certified"], key=lambda r: r["width"])
        print(f"best certified width {best['width']:.4f} (voxel {best['width_voxel']:.4f}, rotation "
              f"{best['width_rotation']:.4f}) at h = {best['voxel_size']}, {best['seconds']:.0f} s wall, "
              f"{best['cpu_seconds_all_ranks']:.0f} CPU s; load {res['load_average_before'][0]:.1f} -> "
              f"{res['load_average_after'][0]:.1f}", flush=True)


if __name__ == "__main__":
    main()
