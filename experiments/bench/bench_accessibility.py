"""Benchmark: exact per-rotation accessibility vs the paper's Algorithm 1.

Run from the repository root::

    .venv/bin/python experiments/bench/bench_accessibility.py [--quick] [--no-sweep]

1. Time and error of the exact method and of the baseline (Algorithm 1 vectorized with
   shapely 2, translation step 0.2, plus finer steps 0.1 and 0.05 to show its error vs cost)
   on pacman (mouth 60 deg), C-shape (mouth 30 deg) and cross (hook 1), against a reference
   from the exact method at a fine rotation step and arc resolution.
2. The full Figure 3 sweep (pacman and C-shape mouth in [0, pi], cross hook in [0.4, 2.0),
   ~50 values each) with every value converged to 1e-3 in I (rotation refinement ``tol``),
   on 2 MPI ranks, timed.

Writes ``experiments/bench/results/accessibility.json``, ``accessibility.md`` and
``accessibility_error_vs_cost.png``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

from perifem.accessibility.baseline import accessibility_baseline
from perifem.accessibility.exact import accessibility_family
from perifem.shapes import get_family

OUT = ROOT / "experiments" / "bench" / "results"
CASES = [("pacman", {"mouth": math.radians(60)}), ("cshape", {"mouth": math.radians(30)}),
         ("cross", {"hook": 1.0})]
SWEEPS = [("pacman", "mouth", 0.0, math.pi, 50), ("cshape", "mouth", 0.0, math.pi, 50),
          ("cross", "hook", 0.4, 1.99, 50)]
SWEEP_OPTIONS = {"resolution": 128, "rotations": 36, "tol": 1e-3, "coverage": False, "arc_check": True}


def exact_run(family: str, params: dict, **kw) -> dict:
    r = accessibility_family(family, params, **kw)
    return {"I": r.inaccessibility, "A": r.accessibility, "bracket": list(r.inaccessibility_bracket),
            "rotations": r.rotations, "seconds": r.seconds, "arc_segments": r.arc_segments,
            "coverage": r.angular_coverage}


def bench_cases(quick: bool) -> list[dict]:
    rows = []
    for family, params in CASES:
        fam = get_family(family)
        ref = exact_run(family, params, resolution=128 if quick else 256, rotations=72 if quick else 144,
                        tol=1e-4, coverage=False, arc_check=False)
        i_ref = ref["I"]
        entry = {"family": family, "params": params, "reference": ref, "runs": []}
        for label, kw in [("exact 36 rot/turn", dict(rotations=36)),
                          ("exact 72 rot/turn", dict(rotations=72)),
                          ("exact 72 + coverage", dict(rotations=72, coverage=True))]:
            kw = dict(dict(resolution=128, coverage=False, arc_check=False), **kw)
            run = exact_run(family, params, **kw)
            run.update(method="exact", label=label, rel_error=abs(run["I"] - i_ref) / i_ref)
            entry["runs"].append(run)
        res = 128 if fam.curved else None
        for step in ((0.2,) if quick else (0.2, 0.1, 0.05)):
            b = accessibility_baseline(fam.make(params, resolution=res), step=step)
            entry["runs"].append({"method": "baseline", "label": f"baseline step {step}", "I": b.inaccessibility,
                                  "A": b.accessibility, "seconds": b.seconds, "rotations": b.rotations,
                                  "rel_error": abs(b.inaccessibility - i_ref) / i_ref})
        base = next(r for r in entry["runs"] if r["label"] == "baseline step 0.2")
        for r in entry["runs"]:
            r["speedup_vs_baseline_0.2"] = base["seconds"] / r["seconds"]
        entry["baseline_seconds_at_5pct"] = baseline_time_at(entry["runs"], 0.05)
        best = next(r for r in entry["runs"] if r["label"] == "exact 36 rot/turn")
        entry["speedup_at_5pct"] = entry["baseline_seconds_at_5pct"] / best["seconds"]
        rows.append(entry)
        print(f"{family}: I_ref = {i_ref:.5f}; " + "; ".join(
            f"{r['label']}: I={r['I']:.5f} err={100 * r['rel_error']:.1f}% {r['seconds']:.2f}s" for r in entry["runs"]),
            flush=True)
    return rows


def baseline_time_at(runs: list[dict], error: float) -> float:
    """Baseline wall time extrapolated to a relative error ``error``: power law time ~ error^p fitted
    through the baseline runs (steps 0.2, 0.1, 0.05); NaN with fewer than two runs."""
    b = [r for r in runs if r["method"] == "baseline"]
    if len(b) < 2:
        return float("nan")
    slope, icpt = np.polyfit(np.log([r["rel_error"] for r in b]), np.log([r["seconds"] for r in b]), 1)
    return float(np.exp(icpt + slope * math.log(error)))


SWEEP_SCRIPT = """
import json, sys, numpy as np
from mpi4py import MPI
from perifem.accessibility.sweep import run_sweep
fam, param, lo, hi, n, opts = json.loads(sys.argv[1])
res = run_sweep(fam, param, list(np.linspace(lo, hi, n)), comm=MPI.COMM_WORLD, **opts)
if res is not None:
    print("RESULT" + json.dumps(res, default=float))
"""


def bench_sweep(ranks: int = 2) -> list[dict]:
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = []
    for fam, param, lo, hi, n in SWEEPS:
        arg = json.dumps([fam, param, lo, hi, n, SWEEP_OPTIONS])
        t0 = time.perf_counter()
        proc = subprocess.run(["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks),
                               sys.executable, "-c", SWEEP_SCRIPT, arg], env=env, capture_output=True,
                              text=True, check=True)
        wall = time.perf_counter() - t0
        res = json.loads(proc.stdout.split("RESULT", 1)[1])
        widths = [r["i_upper"] - r["i_lower"] for r in res["rows"]]
        out.append({"family": fam, "param": param, "values": n, "ranks": ranks, "wall_seconds": wall,
                    "compute_seconds": res["seconds"], "max_bracket_width": max(widths),
                    "rows": res["rows"]})
        print(f"sweep {fam}/{param}: {n} values on {ranks} ranks in {wall:.1f} s "
              f"(max I bracket width {max(widths):.2e})", flush=True)
    return out


def plot(cases: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for k, entry in enumerate(cases):
        for method, marker in (("exact", "o"), ("baseline", "s")):
            runs = [r for r in entry["runs"] if r["method"] == method]
            ax.loglog([r["seconds"] for r in runs], [max(r["rel_error"], 1e-5) for r in runs], marker + "-",
                      color=f"C{k}", label=f"{entry['family']} {method}", ms=4)
    ax.axhline(0.05, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("relative error in I (floored at 1e-5)")
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def markdown(cases: list[dict], sweeps: list[dict]) -> str:
    lines = ["| case | method | I | rel. error | time (s) | speed-up vs baseline 0.2 |",
             "|---|---|---|---|---|---|"]
    for e in cases:
        ref = e["reference"]
        lines.append(f"| {e['family']} | reference (res {ref['arc_segments']}, {ref['rotations']} rot) | "
                     f"{ref['I']:.5f} [{ref['bracket'][0]:.5f}, {ref['bracket'][1]:.5f}] | - | {ref['seconds']:.2f} | - |")
        for r in e["runs"]:
            lines.append(f"| {e['family']} | {r['label']} | {r['I']:.5f} | {100 * r['rel_error']:.2f}% | "
                         f"{r['seconds']:.3f} | {r['speedup_vs_baseline_0.2']:.1f}x |")
    lines += ["", "| case | baseline time extrapolated to 5% error (s) | exact 36 rot/turn (s) | speed-up at 5% |",
              "|---|---|---|---|"]
    for e in cases:
        t36 = next(r for r in e["runs"] if r["label"] == "exact 36 rot/turn")["seconds"]
        lines.append(f"| {e['family']} | {e['baseline_seconds_at_5pct']:.0f} | {t36:.2f} | {e['speedup_at_5pct']:.0f}x |")
    if sweeps:
        lines += ["", "| sweep | values | ranks | wall (s) | max I bracket width |", "|---|---|---|---|---|"]
        for s in sweeps:
            lines.append(f"| {s['family']} {s['param']} | {s['values']} | {s['ranks']} | {s['wall_seconds']:.1f} | "
                         f"{s['max_bracket_width']:.2e} |")
        lines.append(f"| **total** | {sum(s['values'] for s in sweeps)} | 2 | "
                     f"{sum(s['wall_seconds'] for s in sweeps):.1f} | |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarser reference, baseline at step 0.2 only")
    ap.add_argument("--no-sweep", action="store_true", help="skip the Figure 3 sweep timing")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    cases = bench_cases(args.quick)
    sweeps = [] if args.no_sweep else bench_sweep()
    data = {"cases": cases, "sweeps": sweeps, "sweep_options": SWEEP_OPTIONS,
            "machine": {"cpus": os.cpu_count(), "load_average": os.getloadavg()}}
    (OUT / "accessibility.json").write_text(json.dumps(data, indent=1, default=float))
    (OUT / "accessibility.md").write_text(markdown(cases, sweeps))
    plot(cases, OUT / "accessibility_error_vs_cost.png")
    print(markdown(cases, sweeps))


if __name__ == "__main__":
    main()
