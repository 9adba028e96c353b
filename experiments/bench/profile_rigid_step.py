"""Profile of a rigid step: where the time of one step goes, on 1 or more ranks, in 2D and 3D.

Cases (``--cases``):

* ``paper``: the paper scene (``experiments/scenes/paper_crosses_400.toml``, 400 hooked
  crosses) with rigid grains, as :mod:`bench_rigid_adaptive` takes it
  (``contact.zeta_from = "calibrated"``; ``--adaptive`` for ``time.adaptive``): ``--warm`` steps
  run first, then more up to ``--warm-time`` simulated seconds (the fall, to reach a pile with
  contacts), then ``--steps`` steps under cProfile on every rank;
* ``cubes``: the 200 branched cubes of :mod:`bench_3d`'s settle (serial or on the ranks), the same
  warm-up and profiled steps;
* ``study``: a settle pile of the entanglement study (400 crosses of hook 1.25 dropped from the
  study's dilute start), the same warm-up and profiled steps.

Every rank writes the cProfile table of its profiled steps (own seconds, ``tottime``, of the 25
costliest functions and the cumulative seconds of the step's parts: node placement and load sums in
:class:`perifem.rigid.RigidSystem`, grain contact forces and search, walls, the adaptive estimate).

Usage: ``python experiments/bench/profile_rigid_step.py [--ranks 1 2] [--cases paper cubes]
[--steps 300] [--warm 2000] [--warm-time T] [--adaptive] [--out PATH]``; writes ``results/profile_rigid_step.json``.
The machine may be shared: the shares of a step are what to read, not the absolute seconds.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from mpi_child import machine, parse_or_child, profiled_steps, rerun  # beside this script

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "profile_rigid_step.json"
PAPER = HERE.parents[0] / "scenes" / "paper_crosses_400.toml"

#: (file suffix, function) of the parts of a step, cumulative seconds.
PARTS = {
    "step": ("rigid/integrator.py", "step"),
    "update_loads": ("rigid/integrator.py", "update_loads"),
    "move_nodes": ("rigid/integrator.py", "_move_nodes_2d"),
    "node_state_3d": ("rigid/integrator.py", "node_state"),
    "free_rotor_drift": ("rigid/integrator.py", "free_rotor_drift"),
    "contact_forces": ("contact/__init__.py", "forces"),
    "contact_compiled": ("contact/__init__.py", "_compiled_forces"),
    "contact_rebuild": ("contact/__init__.py", "_rebuild"),
    "max_displacement": ("contact/search.py", "max_displacement"),
    "halo_update": ("contact/halo.py", "update"),
    "walls": ("contact/walls.py", "forces"),
    "adaptive_estimate": ("solver/adaptive_step.py", "_estimate"),
}


def paper_scene(adaptive: bool):
    """The paper scene with rigid grains (as in bench_rigid_adaptive)."""
    from perifem.scene.load import load_scene

    scene = load_scene(PAPER)
    return dataclasses.replace(
        scene, model=dataclasses.replace(scene.model, kind="rigid"),
        grains=tuple(dataclasses.replace(g, model="rigid") for g in scene.grains),
        contact=dataclasses.replace(scene.contact, zeta_from="calibrated"),
        time=dataclasses.replace(scene.time, adaptive=adaptive),
        output=dataclasses.replace(scene.output, png=False, xdmf=False))


def cubes_scene(adaptive: bool):
    """bench_3d's 200-grain settle scene (seed 1)."""
    from bench_3d import settle_scene

    from perifem.scene.load import load_scene

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(settle_scene("branched_cube", 200, 1, "rigid", 5e-4, 0.3))
        scene = load_scene(path)
    return dataclasses.replace(scene, time=dataclasses.replace(scene.time, adaptive=adaptive))


def study_scene(adaptive: bool, shape: int = 2, replicate: int = 0):
    """A settle pile of the entanglement study (``perifem.studies.bulk``; shape 2: crosses of hook
    1.25, 400 grains, 43,200 contact nodes) at the study's settings."""
    from perifem.scene.load import load_scene
    from perifem.studies.bulk import BulkSettings, settle_scene, study_shapes

    text = settle_scene(study_shapes()[shape], BulkSettings(), replicate)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(text.replace("[time]\n", "[time]\nadaptive = true\n") if adaptive else text)
        scene = load_scene(path)
    return dataclasses.replace(scene, output=dataclasses.replace(scene.output, png=False, xdmf=False))


SCENES = {"paper": paper_scene, "cubes": cubes_scene, "study": study_scene}


def profile_case(case: str, args: argparse.Namespace) -> dict:
    """Warm-up, then ``args.steps`` profiled steps of ``case`` on COMM_WORLD (every rank)."""
    from mpi4py import MPI

    from perifem.solver.rigid_run import build_rigid

    comm = MPI.COMM_WORLD
    scene = SCENES[case](args.adaptive)
    model = build_rigid(scene, comm)
    engine = model.engine
    for _ in range(args.warm):
        engine.step()
    while engine.time < args.warm_time:
        engine.step()
    stats, wall, cpu = profiled_steps(engine, args.steps, comm)

    def cum(suffix: str, name: str) -> float:
        return sum(v[3] for (f, _, n), v in stats.items() if f.endswith(suffix) and n == name)

    c = engine.forces.contact
    out = {"case": case, "rank": comm.rank, "ranks": comm.size, "adaptive": args.adaptive,
           "warm_steps": args.warm, "warm_time": args.warm_time, "steps_before": engine.step_count - args.steps,
           "steps": args.steps, "wall_s": wall, "cpu_s": cpu, "contact_nodes": len(engine.bodies.node_body),
           "candidates": len(c.pa), "active_pairs": len(c.last_active[0]), "verlet_builds": c.builds,
           "simulated_time": engine.time, "dt_last": engine.bodies.last_dt,
           "parts_cumulative_s": {k: cum(*v) for k, v in PARTS.items()},
           "top_own_s": [{"function": f"{f.split('perifem/')[-1]}:{n}", "calls": v[1], "own_s": v[2],
                          "cumulative_s": v[3]}
                         for (f, _, n), v in sorted(stats.items(), key=lambda kv: -kv[1][2])[:25]]}
    return out


def child(args: argparse.Namespace) -> None:
    from mpi4py import MPI

    rows = [profile_case(case, args) for case in args.cases]
    got = MPI.COMM_WORLD.gather(rows, root=0)
    if MPI.COMM_WORLD.rank == 0:
        Path(args.child).write_text(json.dumps([r for rank in got for r in rank]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--cases", nargs="+", choices=tuple(SCENES), default=["paper", "cubes"])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--warm", type=int, default=2000)
    p.add_argument("--warm-time", type=float, default=0.0, help="then steps until this simulated time (s)")
    p.add_argument("--adaptive", action="store_true")
    args = parse_or_child(p, OUT, child)
    if args is None:
        return
    result = {"machine_before": machine(), "runs": []}
    for ranks in args.ranks:
        flags = ["--cases", *args.cases, "--steps", str(args.steps), "--warm", str(args.warm),
                 "--warm-time", str(args.warm_time)] + (["--adaptive"] if args.adaptive else [])
        result["runs"] += rerun(__file__, ranks, flags)
    result["machine_after"] = machine()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    for r in result["runs"]:
        print(r["case"], r["ranks"], r["rank"], f"{r['wall_s']:.2f}s wall {r['cpu_s']:.2f}s cpu", r["active_pairs"],
              {k: round(v, 3) for k, v in r["parts_cumulative_s"].items()})


if __name__ == "__main__":
    main()
