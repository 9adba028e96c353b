"""Benchmark: the same settling scene with rigid and with peridynamic grains.

A few stiff hooked crosses (1 mm, K = 2 GPa, no Gc) dropped in a box under perigrain's
g = 5000 m/s^2 with restitution 0.5 and friction 0.5, run until every grain's rigid-body kinetic
energy stays below a tolerance for a window (``perifem run``'s settle test), once with
``[model] kind = "rigid"`` and once with ``"peridynamic"``, each with its damping calibrated to
the restitution (rigid: node dashpots calibrated by a two-grain collision,
:func:`perifem.solver.calibration.contact_laws`; peridynamic: grain-centre dashpots,
``contact.damping = "centre"``, with the spring-dashpot damping ratio for e = 0.5,
``zeta_from = "formula"``: the head-on collision of two peridynamic crosses already gives
e = 0.16 at zeta = 0.001, so no calibrated ratio reaches 0.5). Reported per model: wall time
(set-up included) and the process's CPU time (one thread: robust to other jobs on the machine), steps, dt, simulated time, whether it settled, height change (max node height
and its 95th percentile) and the seconds per step.

Two kinds of case, by mesh size:

* ``--settle`` sizes (default 2e-4 and 1e-4 m, the paper's mesh size): both models run until they settle (PD capped at
  ``--pd-cap`` steps). The speedup is PD wall time / rigid wall time (and the same in CPU time), at equal accuracy when the
  height changes agree (``height_change_difference_over_h``; the seed-to-seed spread of that
  difference is measured by ``experiments/validation/stiff_crosses_rigid_vs_pd.py``). A second,
  capped PD run of ``--pd-steps`` steps gives the extrapolated estimate below for the same scene,
  so its bias is measured (``extrapolation_bias`` = true PD wall time to settle / estimate).
* ``--extrapolate`` sizes (default none): the rigid run settles, PD runs ``--pd-steps`` steps;
  the PD time to settle is *estimated* as (PD wall seconds per simulated second) x (rigid settle
  time), labelled ``"settle_speedup_is_estimate"``. The capped run covers the early, contact-poor
  fall, whose steps are cheaper than the contact-rich settling ones, and PD grains may need
  another time to settle: the settle case measures how far off that is. Wall times include the
  set-up, in particular each model's one-off restitution calibration (cached per process: the
  settle case's capped PD run reuses the calibration of its full run, the extrapolate case's PD
  run pays its own, which inflates its rate over only ``--pd-steps`` steps).

The speedup's factors: the dt ratio and the cost-per-step ratio, PD over rigid
(``speedup ~ dt ratio x step-cost ratio x PD/rigid simulated settle-time ratio``).

Usage: ``python experiments/bench/bench_rigid_vs_pd.py [--settle H ...] [--extrapolate H ...]
[--pd-steps N] [--pd-cap N] [--out PATH]``; writes ``results/rigid_vs_pd.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from mpi4py import MPI

from perifem.studies.stiff_crosses import GRAVITY, SETTLE_WINDOW, scene_text

OUT = Path(__file__).resolve().parent / "results" / "rigid_vs_pd.json"

KEYS = ("grains", "nodes", "bonds", "steps", "dt", "seconds", "simulated_time", "settled", "height_change",
        "height_change_p95", "height_max", "height_max_initial", "packing_fraction", "kinetic_energy_final",
        "max_grain_rigid_energy_final", "model", "model_reason")


def run(kind: str, h: float, args: argparse.Namespace, work: Path, max_steps: int | None, tag: str = "") -> dict:
    """One run of the bench scene; the summary's keys of interest plus seconds per step."""
    from perifem.scene.load import load_scene
    from perifem.solver.run import run_scene

    path = work / f"{kind}_{h:g}{tag}.toml"
    path.write_text(scene_text(kind, h, args.grains, args.seed, args.width, args.height, args.t_end,
                               args.tol, args.every if kind == "rigid" else 10 * args.every))
    cpu = time.process_time()
    s = run_scene(load_scene(path), work / path.stem, quiet=not args.verbose, max_steps=max_steps, comm=MPI.COMM_SELF)
    out = {k: s[k] for k in KEYS}
    out["cpu_seconds"] = time.process_time() - cpu  # robust to other jobs on the machine (one thread)
    out["seconds_per_step"] = s["seconds"] / max(s["steps"], 1)
    print(f"  {kind}{tag} h = {h:g}: {s['steps']} steps of {s['dt']:.3g} s in {s['seconds']:.1f} s, "
          f"t = {s['simulated_time']:.4g} s, settled {s['settled']}, height change {s['height_change']:.4g} m",
          flush=True)
    return out


def factors(rigid: dict, pd: dict) -> dict:
    """The speedup's factors: dt ratio, cost-per-step ratio (PD over rigid)."""
    return {"dt_ratio": rigid["dt"] / pd["dt"], "step_cost_ratio": pd["seconds_per_step"] / rigid["seconds_per_step"]}


def rate(r: dict) -> float:
    """Wall seconds per simulated second."""
    return r["seconds"] / r["simulated_time"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=6)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--width", type=float, default=8e-3)
    p.add_argument("--height", type=float, default=12e-3)
    p.add_argument("--t-end", type=float, default=0.02)
    p.add_argument("--tol", type=float, default=1e-7, help="settle tolerance per grain (J per m thickness)")
    p.add_argument("--every", type=int, default=200)
    p.add_argument("--settle", type=float, nargs="*", default=[2e-4, 1e-4], help="mesh sizes: both models settle")
    p.add_argument("--extrapolate", type=float, nargs="*", default=[],
                   help="mesh sizes: rigid settles, PD runs --pd-steps and is extrapolated")
    p.add_argument("--pd-steps", type=int, default=100000, help="steps of the capped PD runs")
    p.add_argument("--pd-cap", type=int, default=4000000, help="cap on the PD steps of a settle case")
    p.add_argument("--verbose", action="store_true")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    cases = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for h in args.settle:
            rigid = run("rigid", h, args, work, None)
            pd = run("peridynamic", h, args, work, args.pd_cap)
            capped = run("peridynamic", h, args, work, args.pd_steps, "_capped")
            estimate = rate(capped) * rigid["simulated_time"]
            cases.append({"mesh_size": h, "kind": "settle", "rigid": rigid, "peridynamic": pd,
                          "peridynamic_capped": capped, **factors(rigid, pd),
                          "speedup_per_simulated_second": rate(pd) / rate(rigid),
                          "settle_speedup": pd["seconds"] / rigid["seconds"] if pd["settled"] else None,
                          "settle_speedup_cpu": pd["cpu_seconds"] / rigid["cpu_seconds"] if pd["settled"] else None,
                          "settle_speedup_is_estimate": not pd["settled"],
                          "settle_speedup_estimate": estimate / rigid["seconds"],
                          "extrapolation_bias": pd["seconds"] / estimate if pd["settled"] else None,
                          "height_change_difference_over_h": (pd["height_change"] - rigid["height_change"]) / h
                          if pd["settled"] and rigid["settled"] else None})
        for h in args.extrapolate:
            rigid = run("rigid", h, args, work, None)
            pd = run("peridynamic", h, args, work, args.pd_steps)
            cases.append({"mesh_size": h, "kind": "extrapolate", "rigid": rigid, "peridynamic": pd,
                          **factors(rigid, pd),
                          "speedup_per_simulated_second": rate(pd) / rate(rigid),
                          "settle_speedup": rate(pd) * rigid["simulated_time"] / rigid["seconds"],
                          "settle_speedup_is_estimate": True, "height_change_difference_over_h": None})
    result = {
        "scene": {"grains": args.grains, "family": "cross", "size": 1e-3, "gravity": -GRAVITY,
                  "container": [args.width, args.height], "restitution": 0.5, "friction": 0.5,
                  "settle_tolerance": args.tol, "settle_window": SETTLE_WINDOW, "seed": args.seed,
                  "pd_steps": args.pd_steps, "pd_cap": args.pd_cap},
        "cases": cases, "target_speedup": 100.0,
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    for c in cases:
        speed = (f"{c['settle_speedup']:.1f}x to settle" + (" (estimate)" if c["settle_speedup_is_estimate"] else "")
                 if c["settle_speedup"] is not None else "no settle comparison")
        print(f"h = {c['mesh_size']:g} m ({c['kind']}): {speed}; {c['speedup_per_simulated_second']:.1f}x per "
              f"simulated second = dt ratio {c['dt_ratio']:.2f} x step-cost ratio {c['step_cost_ratio']:.2f}")


if __name__ == "__main__":
    main()
