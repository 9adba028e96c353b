"""Benchmark of the certified 3D bracket (branch and bound over SO(3) cells; not a test).

Sphere pacman, mouth 60 degrees. In one run (run it on 2 MPI ranks):

1. the certified branch and bound for each ``--runs`` entry ``h:refine:spins:seconds[:exact[:flush]]``
   (coarse voxel, odd voxel refinement of the undecided band, face-to-face spins, wall seconds of
   branch and bound before the refinement, 1/0: with/without the exact free test on the
   pacman's two half balls, :mod:`perifem.accessibility.pieces`, default 1; spins of the flush
   cover of the mouth planes, :mod:`perifem.accessibility.flush`, default 24): the bracket after
   every chunk of cells and after the refinement (width against wall and CPU time), and the final
   width split into its voxel part and rotation part;
2. beside it, the voxel FFT method with sampled rotations (:func:`.fft3d.accessibility_3d`) at
   ``(voxel size, nested Hopf level)`` pairs of comparable cost: its certified bracket (lower end
   0 unless the covering radius is small) and its sampled bracket (rotations as sampled, not a
   bound on I).

The machine is shared: wall seconds, CPU seconds summed over the ranks, the load average before
and after, and a fixed reference workload (single-threaded FFTs on every rank) timed before and
after are recorded side by side; ``load_factor`` = reference wall seconds over its CPU seconds
(1 on an idle core), so ``seconds / load_factor`` projects a run to unloaded cores.

    mpirun -n 2 .venv/bin/python experiments/bench/bench_accessibility_certified3d.py \
        [--runs 0.1:1:8:60 0.1:3:8:60] [--fft 0.1:0]

writes ``experiments/bench/results/accessibility_certified3d.json`` (or ``--out``) and the PNG
``..._width.png`` beside it (rank 0).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

from perifem.accessibility.certified3d import certified_3d
from perifem.accessibility.cli3d import summary
from perifem.accessibility.fft3d import accessibility_3d
from perifem.accessibility.pieces import family_pieces
from perifem.accessibility.voxel import family_surface
from perifem.io.provenance import code_version

OUT = Path(__file__).parent / "results" / "accessibility_certified3d.json"
PARAMS = {"mouth": "60deg"}


def cpu_all(comm, seconds: float) -> float:
    return comm.allreduce(seconds) if comm is not None else seconds


def reference(comm) -> dict:
    """A fixed workload (8 single-threaded float64 FFTs of 96^3) on every rank: wall and CPU seconds."""
    import numpy as np
    from scipy import fft as sfft

    a = np.random.default_rng(0).random((96, 96, 96))
    if comm is not None:
        comm.Barrier()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(8):
        sfft.irfftn(sfft.rfftn(a, workers=1), s=a.shape, workers=1)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    if comm is not None:
        from mpi4py import MPI

        wall, cpu = comm.allreduce(wall, op=MPI.MAX), comm.allreduce(cpu, op=MPI.MAX)
    return {"wall_seconds": wall, "cpu_seconds": cpu, "load_factor": wall / max(cpu, 1e-9)}


@dataclass(frozen=True)
class RunSpec:
    """One certified run: voxel size (m), refinement, aligned spins, budget (s), the exact free
    test and the flush cover's spins (with the exact test)."""

    h: float
    refine: int
    spins: int
    budget: float
    exact: bool = True
    flush: int = 24

    @staticmethod
    def parse(text: str) -> "RunSpec":
        """``h:refine:spins:seconds[:exact[:flush]]`` (exact 0 or 1, default 1; flush default 24)."""
        f = text.split(":")
        if not 4 <= len(f) <= 6:
            raise argparse.ArgumentTypeError(f"run {text!r}: expected h:refine:spins:seconds[:exact[:flush]]")
        return RunSpec(float(f[0]), int(f[1]), int(f[2]), float(f[3]), bool(int(f[4])) if len(f) > 4 else True,
                       int(f[5]) if len(f) > 5 else 24)


def certified_run(surf, spec: RunSpec, comm) -> dict:
    h, refine, spins, budget, exact, flush = (spec.h, spec.refine, spec.spins, spec.budget, spec.exact, spec.flush)
    r = certified_3d(surf, h, width=1e-3, max_seconds=budget, comm=comm, refine=int(refine), aligned_spins=int(spins),
                     pieces=family_pieces("sphere_pacman", PARAMS) if exact else None, flush_spins=int(flush))
    s = summary(r)
    lo, hi = r.inaccessibility_bracket
    return {"voxel_size": h, "refine": int(refine), "fine_voxel_size": h / int(refine), "aligned_spins": int(spins),
            "budget_seconds": budget, "exact_test": bool(exact), "flush_spins": int(flush) if exact else 0, "bracket": [lo, hi], "width": hi - lo,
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
        ax.semilogx(t, [p["i_upper"] - p["i_lower"] for p in run["trace"]], ".-",
                    label=f"certified, h={run['voxel_size']:g}, refine {run['refine']}, spins {run['aligned_spins']}"
                          + (", exact test" if run.get("exact_test") else ""))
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
    ap.add_argument("--runs", nargs="+", type=RunSpec.parse,
                    default=[RunSpec.parse(r) for r in ("0.1:1:0:60", "0.1:1:8:60", "0.1:3:8:60", "0.1:5:8:60")],
                    help="certified runs h:refine:spins:seconds[:exact[:flush]] (exact 0/1, default 1; flush spins, "
                         "default 24)")
    ap.add_argument("--fft", nargs="*", default=["0.1:0"], help="voxel size:nested Hopf level pairs")
    ap.add_argument("--out", type=Path, default=OUT, help="results JSON (the PNG goes beside it)")
    a = ap.parse_args()
    comm = None
    try:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None
    except ImportError:
        pass
    rank = 0 if comm is None else comm.Get_rank()
    surf = family_surface("sphere_pacman", PARAMS)
    res = {"code": code_version(), "machine": platform.processor() or platform.machine(),
           "ranks": 1 if comm is None else comm.Get_size(),
           "load_average_before": os.getloadavg(), "reference_before": reference(comm),
           "case": {"family": "sphere_pacman", "params": PARAMS}, "certified": [], "fft_sampled": []}
    for spec in a.runs:
        res["certified"].append(certified_run(surf, spec, comm))
        if rank == 0:
            print({k: v for k, v in res["certified"][-1].items() if k != "trace"}, flush=True)
    for spec in a.fft:
        h, level = spec.split(":")
        res["fft_sampled"].append(fft_run(surf, float(h), int(level), comm))
        if rank == 0:
            print(res["fft_sampled"][-1], flush=True)
    res["load_average_after"] = os.getloadavg()
    res["reference_after"] = reference(comm)
    load = 0.5 * (res["reference_before"]["load_factor"] + res["reference_after"]["load_factor"])
    for run in res["certified"]:
        run["projected_unloaded_seconds"] = run["seconds"] / load
    if rank == 0:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=1, default=float))
        plot(res, a.out.with_name(a.out.stem + "_width.png"))
        best = min(res["certified"], key=lambda r: r["width"])
        print(f"best certified width {best['width']:.4f} (voxel {best['width_voxel']:.4f}, rotation "
              f"{best['width_rotation']:.4f}) at h = {best['voxel_size']}, refine {best['refine']}, "
              f"{best['seconds']:.0f} s wall ({best['projected_unloaded_seconds']:.0f} s projected unloaded), "
              f"{best['cpu_seconds_all_ranks']:.0f} CPU s; load {res['load_average_before'][0]:.1f} -> "
              f"{res['load_average_after'][0]:.1f}, load factor {load:.2f}", flush=True)


if __name__ == "__main__":
    main()
