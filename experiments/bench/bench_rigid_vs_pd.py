"""Benchmark: the same settling scene with rigid and with peridynamic grains (issue 8, Performance).

A few stiff hooked crosses (1 mm, K = 2 GPa, no Gc) dropped in a box under perigrain's
g = 5000 m/s^2 with restitution 0.5 and friction 0.5, run until every grain's rigid-body kinetic
energy stays below a tolerance for a window (``perifem run``'s settle test), once with
``[model] kind = "rigid"`` and once with ``"peridynamic"``, at each mesh size of ``--mesh-sizes``.
Reported per model: wall time, steps, dt, simulated time, whether it settled, height change
(max node height and the 95th percentile); the speedup in wall time per simulated second, and
the speedup to settle. The bulk accuracy is the difference of the two height changes over h.

The PD run is capped at ``--pd-steps`` steps to keep the benchmark at a few minutes. When it has
not settled by then, the settling speedup is estimated as (PD seconds per simulated second) x
(the rigid run's settling time) over the rigid wall time, flagged ``"settle_speedup_is_estimate"``,
and the PD height change is that of an unsettled state (not comparable). The capped PD run
covers the early, contact-poor part of the fall, whose steps are cheaper than the contact-rich
settling steps the rigid rate includes, so the estimate is biased low (a lower bound).

Usage: ``python experiments/bench/bench_rigid_vs_pd.py [--grains N] [--mesh-sizes H ...] [--pd-steps N]``
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from pathlib import Path

from mpi4py import MPI

OUT = Path(__file__).resolve().parent / "results" / "rigid_vs_pd.json"

SCENE = """
description = "bench: stiff crosses settling, rigid vs peridynamic"
[packing]
dim = 2
container = [0.0, 0.0, {width}, {height}]
seed = {seed}
height = {height}
[model]
kind = "{kind}"
[materials.stiff]
rho = 1200.0
K = 2.0e9
[[grains]]
name = "cross"
family = "cross"
params = {{ hook = 1.0, arm = 1.0, width = 0.25 }}
size = 1.0e-3
mesh_size = {h}
material = "stiff"
count = {grains}
[[walls]]
kind = "box"
name = "box"
[loads]
gravity = [0.0, -5000.0]
[time]
t_end = {t_end}
[contact]
restitution = 0.5
friction = 0.5
[stop]
settle_tolerance = {tol}
settle_window = 2.0e-4
[output]
every = {every}
xdmf = false
png = false
"""


def run(kind: str, h: float, args: argparse.Namespace, work: Path, max_steps: int | None) -> dict:
    from perifem.scene.load import load_scene
    from perifem.solver.run import run_scene

    path = work / f"{kind}_{h:g}.toml"
    path.write_text(SCENE.format(kind=kind, h=h, grains=args.grains, seed=args.seed, width=args.width,
                                 height=args.height, t_end=args.t_end, tol=args.tol,
                                 every=args.every if kind == "rigid" else 10 * args.every))
    s = run_scene(load_scene(path), work / path.stem, quiet=not args.verbose, max_steps=max_steps, comm=MPI.COMM_SELF)
    keys = ("grains", "nodes", "bonds", "steps", "dt", "seconds", "simulated_time", "settled", "height_change",
            "height_change_p95", "height_max", "height_max_initial", "packing_fraction", "kinetic_energy_final",
            "max_grain_rigid_energy_final", "model", "model_reason")
    out = {k: s[k] for k in keys}
    out["seconds_per_step"] = s["seconds"] / max(s["steps"], 1)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=6)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--width", type=float, default=8e-3)
    p.add_argument("--height", type=float, default=12e-3)
    p.add_argument("--t-end", type=float, default=0.02)
    p.add_argument("--tol", type=float, default=1e-7, help="settle tolerance per grain (J per m thickness)")
    p.add_argument("--every", type=int, default=200)
    p.add_argument("--mesh-sizes", type=float, nargs="+", default=[2e-4, 1e-4])
    p.add_argument("--pd-steps", type=int, default=100000, help="cap on the PD steps")
    p.add_argument("--verbose", action="store_true")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    cases = []
    with tempfile.TemporaryDirectory() as tmp:
        for h in args.mesh_sizes:
            rigid = run("rigid", h, args, Path(tmp), None)
            pd = run("peridynamic", h, args, Path(tmp), args.pd_steps)
            rate = (pd["seconds"] / pd["simulated_time"]) / (rigid["seconds"] / rigid["simulated_time"])
            settle = pd["seconds"] / rigid["seconds"] if pd["settled"] else \
                pd["seconds"] / pd["simulated_time"] * rigid["simulated_time"] / rigid["seconds"]
            cases.append({"mesh_size": h, "rigid": rigid, "peridynamic": pd,
                          "speedup_per_simulated_second": rate, "settle_speedup": settle,
                          "settle_speedup_is_estimate": not pd["settled"],
                          "height_change_difference_over_h": (pd["height_change"] - rigid["height_change"]) / h
                          if pd["settled"] else None})
    result = {
        "scene": {"grains": args.grains, "family": "cross", "size": 1e-3, "gravity": -5000.0,
                  "container": [args.width, args.height], "restitution": 0.5, "friction": 0.5,
                  "settle_tolerance": args.tol, "settle_window": 2e-4, "seed": args.seed, "pd_steps_cap": args.pd_steps},
        "cases": cases, "target_speedup": 100.0,
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    for case in cases:
        print(f"h = {case['mesh_size']:g} m: speedup {case['speedup_per_simulated_second']:.1f}x per simulated "
              f"second, {case['settle_speedup']:.1f}x to settle" + (" (estimate)" if case["settle_speedup_is_estimate"] else ""))
        for m in ("rigid", "peridynamic"):
            r = case[m]
            print(f"  {m}: {r['nodes']} nodes, {r['steps']} steps of {r['dt']:.3g} s, {r['seconds']:.1f} s wall, "
                  f"settled {r['settled']} at t = {r['simulated_time']:.4g} s, height change {r['height_change']:.4g} m")


if __name__ == "__main__":
    main()
