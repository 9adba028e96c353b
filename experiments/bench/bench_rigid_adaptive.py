"""Benchmark: the paper scene (400 hooked crosses) with rigid grains, fixed vs adaptive time step.

Legs, side by side in one invocation on the same ranks (default 2):

* ``fixed``: today's rigid step (``time.safety_factor`` x the static rigid contact limit), run
  for ``--fixed-steps`` steps from the start, the loop timed apart from the set-up; gives steps
  per wall second and simulated seconds per wall second. Its time to settle is projected as
  (the adaptive leg's simulated settle time) / (its simulated seconds per wall second): the early
  fall it measures has few contacts and is the cheapest part of a run, so the projection is
  optimistic for the fixed step and the speedup built on it a lower bound.
* ``adaptive``: ``time.adaptive = true`` (``--safety``), run until the settle test stops it (or
  ``time.t_end``, or ``--adaptive-steps``): wall seconds, steps, dt min/mean/max and the settled
  measures (height, p95 height, packing fraction, coordination) for the comparison with the
  committed summary of the full fixed-step settle of the same scene. A capped window instead
  gives both legs' simulated seconds per wall second over the same early part of the run and
  their projections to the committed settle time (labelled ``window_only``).

Both legs take the scene with ``[model] kind = "rigid"`` and ``contact.zeta_from = "calibrated"``
(the rigid two-grain calibration of the node dashpots for e = 0.5, as in the committed rigid run
of this scene; the scene's own "formula" is there for its peridynamic grains), no pictures.

The machine may be loaded by other jobs: compare only the legs of one invocation (ratios).

Usage: ``python experiments/bench/bench_rigid_adaptive.py [--ranks 2] [--fixed-steps 20000]
[--safety 0.35] [--seeds 1] [--out PATH]``; writes ``results/rigid_adaptive.json``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from mpi_child import machine, parse_or_child, rerun  # beside this script

HERE = Path(__file__).resolve().parent

SCENE = HERE.parents[0] / "scenes" / "paper_crosses_400.toml"
REFERENCE = HERE.parents[0] / "results" / "paper_scene_rigid" / "summary.json"
OUT = HERE / "results" / "rigid_adaptive.json"
KEYS = ("steps", "simulated_time", "seconds", "settled", "dt", "dt_limit", "dt_min", "dt_mean", "dt_max",
        "dt_estimates", "height_max", "height_p95", "height_change", "packing_fraction", "coordination_number",
        "entangled_pairs", "deepest_penetration_ratio", "penetration_ok")


def _scene(args: argparse.Namespace, adaptive: bool, seed: int):
    from perifem.scene.load import load_scene

    scene = load_scene(SCENE)
    return dataclasses.replace(
        scene, model=dataclasses.replace(scene.model, kind="rigid"),
        grains=tuple(dataclasses.replace(g, model="rigid") for g in scene.grains),
        packing=dataclasses.replace(scene.packing, seed=seed),
        contact=dataclasses.replace(scene.contact, zeta_from="calibrated"),
        time=dataclasses.replace(scene.time, adaptive=adaptive, adaptive_safety=args.safety),
        output=dataclasses.replace(scene.output, png=False, xdmf=False))


def window(args: argparse.Namespace, adaptive: bool, steps: int, seed: int) -> dict:
    """Build the rigid model (timed apart: set-up and the calibration, cached in the process after
    the first leg) and time ``steps`` steps of it alone."""
    from mpi4py import MPI

    from perifem.solver.rigid_run import build_rigid

    comm = MPI.COMM_WORLD
    comm.Barrier()
    start = time.perf_counter()
    model = build_rigid(_scene(args, adaptive, seed), comm)
    engine = model.engine
    r = engine.bodies
    comm.Barrier()
    setup = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(steps):
        engine.step()
    comm.Barrier()
    loop = time.perf_counter() - start
    out = {"seed": seed, "steps": steps, "simulated_time": r.t, "setup_seconds": setup, "loop_seconds": loop,
           "dt": model.ts.dt, "dt_limit": model.ts.limit, "steps_per_wall_second": steps / loop,
           "simulated_per_wall_second": r.t / loop, "settled": False,
           "kinetic_energy": engine.kinetic_energy(), "finite": engine.finite()}
    if model.adaptive is not None:
        out.update({k: v for k, v in model.adaptive.summary().items() if k.startswith("dt_")})
    if comm.rank == 0:
        print(json.dumps({"adaptive": adaptive, **out}), flush=True)
    return out


def leg(args: argparse.Namespace, adaptive: bool, seed: int, work: Path) -> dict:
    """One run of the paper scene with rigid grains on COMM_WORLD to its settle (or ``time.t_end``);
    the summary's keys of interest."""
    from mpi4py import MPI

    from perifem.solver.run import run_scene

    comm = MPI.COMM_WORLD
    comm.Barrier()
    start = time.perf_counter()
    s = run_scene(_scene(args, adaptive, seed), work / f"{'adaptive' if adaptive else 'fixed'}_{seed}", quiet=True,
                  comm=comm)
    wall = time.perf_counter() - start
    out = {k: s.get(k) for k in KEYS}
    out.update(seed=seed, wall_seconds=wall, steps_per_wall_second=s["steps"] / wall,
               simulated_per_wall_second=s["simulated_time"] / wall)
    if comm.rank == 0:
        print(json.dumps({"adaptive": adaptive, **out}), flush=True)
    return out


def child(args: argparse.Namespace) -> None:
    from mpi4py import MPI

    if args.adaptive_steps:  # windows of the same start of the run, loops timed alone
        fixed = window(args, False, args.fixed_steps, args.seeds[0])
        adaptive = [window(args, True, args.adaptive_steps, seed) for seed in args.seeds]
    else:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(MPI.COMM_WORLD.bcast(tmp if MPI.COMM_WORLD.rank == 0 else None))
            fixed = window(args, False, args.fixed_steps, args.seeds[0])
            adaptive = [leg(args, True, seed, work) for seed in args.seeds]
    if MPI.COMM_WORLD.rank == 0:
        Path(args.child).write_text(json.dumps({"fixed": fixed, "adaptive": adaptive}))


def summarize(fixed: dict, adaptive: list[dict], ranks: int, safety: float) -> dict:
    """Ratios of the legs; when the adaptive leg did not settle (a capped window), the rates and the
    projections of both to the committed fixed-step settle time."""
    first = adaptive[0]
    ref = json.loads(REFERENCE.read_text())
    rate_ratio = first["simulated_per_wall_second"] / fixed["simulated_per_wall_second"]
    out = {
        "scene": str(SCENE.relative_to(HERE.parents[1])), "ranks": ranks, "safety": safety,
        "fixed": fixed, "adaptive": adaptive,
        "simulated_per_wall_second_ratio_adaptive_over_fixed": rate_ratio,
        "step_cost_ratio_adaptive_over_fixed": fixed["steps_per_wall_second"] / first["steps_per_wall_second"],
        "mean_dt_ratio_adaptive_over_fixed": first["simulated_time"] / first["steps"] / fixed["dt"],
        "reference_fixed_settle": {k: ref.get(k) for k in ("steps", "seconds", "simulated_time", "height_max",
                                                           "height_p95", "packing_fraction", "coordination_number")},
        "note": "one invocation on a shared machine: compare the legs' ratios, not absolute seconds",
    }
    if first["settled"]:
        projected = first["simulated_time"] / fixed["simulated_per_wall_second"]
        out.update(fixed_projected_settle_wall_seconds=projected,
                   speedup_settle_lower_bound=projected / first["wall_seconds"])  # adaptive: set-up included
    else:  # both windows cover the same early part of the run only
        t_ref = ref["simulated_time"]
        out.update(window_only=True,
                   fixed_projected_settle_wall_seconds=t_ref / fixed["simulated_per_wall_second"],
                   adaptive_projected_settle_wall_seconds_at_window_rate=t_ref / first["simulated_per_wall_second"])
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--fixed-steps", type=int, default=20000)
    p.add_argument("--safety", type=float, default=0.35)
    p.add_argument("--adaptive-steps", type=int, default=None, help="cap on the adaptive legs (a window)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    args = parse_or_child(p, OUT, child)
    if args is None:
        return
    before = machine()
    got = rerun(__file__, args.ranks, ["--fixed-steps", str(args.fixed_steps), "--safety", str(args.safety),
                                       "--seeds", *map(str, args.seeds)]
                + (["--adaptive-steps", str(args.adaptive_steps)] if args.adaptive_steps else []))
    result = summarize(got["fixed"], got["adaptive"], args.ranks, args.safety)
    result.update(machine_before=before, machine_after=machine())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k not in ("fixed", "adaptive")}, indent=1))


if __name__ == "__main__":
    main()
