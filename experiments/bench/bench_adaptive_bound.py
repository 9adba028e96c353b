"""Benchmark: the adaptive step's critical-step bound along its pair normals against the isotropic one,
at the same states of a settling pile.

The pile of 12 stiff hooked crosses of ``experiments/validation/rigid_adaptive_dt.py`` (1 mm,
g = 5000 m/s^2, e = 0.5, friction 0.5) settles serially with ``time.adaptive`` (safety
``--safety``). At every estimate of the step, the springs within reach at the static cap
(:meth:`perifem.solver.adaptive_step.AdaptiveStep._springs`) give two bounds of the critical
step: the one the run uses (each pair along its normal, :mod:`perifem.rigid.critical_step`) and
the isotropic one it replaced (k' = k max(1, kappa) in every direction, inverse effective masses
1/m + |r|^2/I_min). Reported: the ratio of the two steps (per-normal over isotropic: how much
longer a step the normals allow) over the estimates with springs, and the run's summary.

Usage: ``python experiments/bench/bench_adaptive_bound.py [--seed 1] [--safety 0.35] [--out PATH]``;
writes ``results/adaptive_bound.json``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from mpi_child import machine  # beside this script
from perifem.rigid.critical_step import ContactEnds, critical_step
from perifem.scene.load import load_scene
from perifem.solver.adaptive_step import AdaptiveStep
from perifem.solver.run import run_scene
from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parent / "results" / "adaptive_bound.json"


def both_limits(step: AdaptiveStep, x: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(per-normal, isotropic) critical steps (s) of the springs within reach at the cap."""
    s = step._springs(x, v)
    horizon, fall = step._reach(step.cap)
    m = s["gap"] < horizon * s["closing"] + fall
    if not m.any():
        return math.inf, math.inf
    normal = ContactEnds(*(s[f][m] for f in ("body", "lever", "k", "c", "w_self", "w_other", "normal", "kappa")),
                         (s["wt_self"][m], s["wt_other"][m]))
    scale = np.maximum(1.0, s["kappa"][m])
    iso = ContactEnds(s["body"][m], s["lever"][m], s["k"][m] * scale, s["c"][m] * np.sqrt(scale), s["wt_self"][m],
                      s["wt_other"][m])
    r = step.rigid
    return tuple(float(critical_step(r.mass, r.inertia, e)[0].min()) for e in (normal, iso))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--safety", type=float, default=0.35)
    p.add_argument("--grains", type=int, default=12)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    rows: list[tuple[float, float, float]] = []
    original = AdaptiveStep._estimate

    def recording(self: AdaptiveStep, x: np.ndarray, v: np.ndarray, t: float) -> None:
        rows.append((t, *both_limits(self, x, v)))
        original(self, x, v, t)

    AdaptiveStep._estimate = recording
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "pile.toml"
            path.write_text(scene_text("rigid", 2e-4, args.grains, args.seed, 8e-3, 24e-3, 0.02, 1e-7, 200))
            scene = load_scene(path)
            scene = dataclasses.replace(scene, time=dataclasses.replace(scene.time, adaptive=True,
                                                                        adaptive_safety=args.safety))
            start = time.perf_counter()
            summary = run_scene(scene, Path(tmp) / "out", quiet=True, comm=MPI.COMM_SELF)
            wall = time.perf_counter() - start
    finally:
        AdaptiveStep._estimate = original
    ratios = [n / i for _, n, i in rows if math.isfinite(n) and math.isfinite(i)]
    out = {"seed": args.seed, "grains": args.grains, "safety": args.safety, "estimates": len(rows),
           "estimates_with_springs": len(ratios),
           "step_ratio_normal_over_isotropic": {
               "median": statistics.median(ratios), "min": min(ratios), "max": max(ratios),
               "mean": statistics.mean(ratios)} if ratios else None,
           "run": {k: summary.get(k) for k in ("steps", "settled", "simulated_time", "height_max", "dt", "dt_min",
                                               "dt_mean", "dt_max")},
           "wall_seconds": wall, "machine": machine(),
           "samples": [{"t": t, "normal_s": n, "isotropic_s": i} for t, n, i in rows[:: max(1, len(rows) // 200)]]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}))


if __name__ == "__main__":
    main()
