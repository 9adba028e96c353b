"""Benchmark: certified 2D accessibility bracket width against time, beside the sampled method.

Run from the repository root::

    .venv/bin/python experiments/bench/bench_accessibility_certified.py [--seconds 60] [--quick]
    .venv/bin/python experiments/bench/bench_accessibility_certified.py --sweep 50   # + Figure 3 sweep, 2 ranks

1. Pacman (mouth 60 deg), C-shape (mouth 30 deg), cross (hooks 1 and 1.5564) and
   a square with a slot in each side (w = h = 0.5, analytic I = w h - pi w^2/8): the certified
   bracket (I_lower, I_upper) after each branch-and-bound round, with its wall time, up to
   ``--seconds`` or the default width 1e-3; the process CPU time of the whole run beside it
   (on a loaded machine the CPU time is close to the quiet-machine wall time).
2. In the same run, the sampled method (exact at sampled rotations) with doubling rotation
   counts up to the certified run's time: its I and its actual error, which is known exactly
   for the slotted square and bounded by the certified bracket otherwise
   (``I_sampled − I_upper <= error <= I_sampled − I_lower``; ``error_vs_estimate`` is
   ``I_sampled`` minus the certified midpoint, within half the width of the true error). The
   run at equal time is the last one that took no longer than the certified run.
3. The load: the 1-minute load average and the time of a fixed reference case (pacman 60 deg,
   sampled, 72 rotations) before and after, so that timings can be scaled to a quiet machine.
3. ``--sweep N``: the Figure 3 sweeps (N values each) certified to 1e-3 on 2 MPI ranks, timed.

Writes ``experiments/bench/results/accessibility_certified.json``.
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

ROOT = Path(__file__).resolve().parents[2]

import shapely
from shapely.geometry import box

from perifem.accessibility.certified import accessibility_certified, accessibility_certified_family
from perifem.accessibility.exact import accessibility, accessibility_family

OUT = ROOT / "experiments" / "bench" / "results"
CASES = [("pacman", {"mouth": math.radians(60)}, None), ("cshape", {"mouth": math.radians(30)}, None),
         ("cross", {"hook": 1.0}, None), ("cross", {"hook": 1.5564}, None), ("slotted_square", {"w": 0.5, "h": 0.5}, None)]
"""(family, parameters, arc segments per turn of the certified run; None: chosen from the width)."""
SWEEPS = [("pacman", "mouth", "0", "180deg"), ("cshape", "mouth", "0", "180deg"), ("cross", "hook", "0.4", "1.99")]


def slotted_square(w: float, h: float):
    slot = box(-w / 2, 1 - h, w / 2, 1.0)
    slots = [shapely.affinity.rotate(slot, 90 * k, origin=(0, 0)) for k in range(4)]
    return box(-1, -1, 1, 1).difference(shapely.union_all(slots))


def certified(family: str, params: dict, seconds: float, resolution: int | None):
    if family == "slotted_square":
        return accessibility_certified(slotted_square(**params), symmetry=4, max_seconds=seconds)
    return accessibility_certified_family(family, params, resolution=resolution, max_seconds=seconds)


def reference_seconds() -> float:
    """Wall time of a fixed reference case (pacman 60 deg, sampled, 72 rotations)."""
    t0 = time.perf_counter()
    accessibility_family("pacman", {"mouth": math.radians(60)}, rotations=72, coverage=False, arc_check=False)
    return time.perf_counter() - t0


def load() -> dict:
    return {"loadavg_1min": os.getloadavg()[0], "reference_seconds": reference_seconds()}


def sampled(family: str, params: dict, rotations: int):
    if family == "slotted_square":
        return accessibility(slotted_square(**params), symmetry=4, rotations=rotations, coverage=False)
    return accessibility_family(family, params, rotations=rotations, coverage=False, arc_check=False)


def bench_case(family: str, params: dict, seconds: float, resolution: int | None) -> dict:
    cpu = time.process_time()
    c = certified(family, params, seconds, resolution)
    cpu = time.process_time() - cpu
    lo, hi = c.inaccessibility_bracket
    exact = params["w"] * params["h"] - math.pi * params["w"] ** 2 / 8 if family == "slotted_square" else None
    runs, rotations = [], 36
    while True:
        s = sampled(family, params, rotations)
        err = [s.inaccessibility - hi, s.inaccessibility - lo] if exact is None else [s.inaccessibility - exact] * 2
        runs.append({"rotations": rotations, "evaluated": s.rotations, "I": s.inaccessibility,
                     "seconds": s.seconds, "error_range": err, "error_vs_estimate": s.inaccessibility - 0.5 * (lo + hi)})
        print(f"  sampled {rotations:5d} rotations: I = {s.inaccessibility:.6f}, error in "
              f"[{err[0]:.2e}, {err[1]:.2e}], {s.seconds:.1f} s", flush=True)
        if s.seconds >= c.seconds or rotations >= 4608:
            break
        rotations *= 2
    equal = max((r for r in runs if r["seconds"] <= c.seconds), key=lambda r: r["seconds"], default=runs[0])
    print(f"{family}: certified [{lo:.6f}, {hi:.6f}] width {hi - lo:.2e} in {c.seconds:.1f} s ({cpu:.1f} s CPU, "
          f"{c.extra['work']['intervals']} intervals, stopped by {c.extra['work']['stopped']}); sampled at equal "
          f"time: {equal['rotations']} rotations, error vs estimate {equal['error_vs_estimate']:.2e}", flush=True)
    return {"family": family, "params": params, "exact": exact, "arc_segments": c.arc_segments,
            "sampled_at_equal_time": equal,
            "certified": {"bracket": [lo, hi], "width": hi - lo, "seconds": c.seconds, "cpu_seconds": cpu,
                          "work": c.extra["work"],
                          "history": [dict(zip(("seconds", "intervals", "lower", "upper"), h))
                                      for h in c.extra["history"]]},
            "sampled": runs}


def bench_sweeps(n: int) -> list[dict]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    out = []
    for family, param, a, b in SWEEPS:
        from perifem.shapes import parse_value

        step = (parse_value(b) - parse_value(a)) / (n - 1)
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", str(ROOT / ".venv/bin/perifem"),
               "accessibility", "sweep", family, "--param", param, "--from", a, "--to", b, "--step", repr(step),
               "--out", str(OUT / "certified_sweep"), "--json"]
        t0 = time.perf_counter()
        res = json.loads(subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout)
        wall = time.perf_counter() - t0
        widths = [r["i_upper"] - r["i_lower"] for r in res["rows"]]
        out.append({"family": family, "values": len(widths), "wall_seconds": wall, "max_width": max(widths),
                    "certified_to_1e-3": sum(w <= 1e-3 for w in widths)})
        print(f"sweep {family}: {len(widths)} values in {wall:.0f} s on 2 ranks, max width {max(widths):.2e}",
              flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="cost limit of each certified run (s)")
    ap.add_argument("--quick", action="store_true", help="10 s per certified run")
    ap.add_argument("--sweep", type=int, default=0, help="also time the Figure 3 sweeps with N values each")
    ap.add_argument("--out", default=str(OUT / "accessibility_certified.json"))
    args = ap.parse_args()
    seconds = 10.0 if args.quick else args.seconds
    before = load()
    result = {"seconds_limit": seconds, "load_before": before,
              "cases": [bench_case(f, p, seconds, n) for f, p, n in CASES]}
    result["load_after"] = load()
    if args.sweep:
        result["sweeps"] = bench_sweeps(args.sweep)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
