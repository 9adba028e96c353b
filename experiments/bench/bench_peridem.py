"""Benchmark on PeriDEM's own scene `compression_large_set`: steps/s and node-steps/s, serial and 2 ranks.

The scene (350 state-based PD grains, 29,420 grain nodes, two meshed wall bodies of 3,231 nodes,
dt = 2.5e-6 s) is imported from the shared PeriDEM decks (located relative to the repository) unchanged (``perifem
import-peridem``) and stepped from its start for the first 1,000 and then 4,000 steps at the
scene's own dt, as PeriDEM's run would be: bond forces (LPS, the dilatation as one more sparse
product), contact search and forces of all boundary nodes (grains and walls), kinematic walls,
gravity. Node-steps count every node of the scene (walls included, as PeriDEM counts them); per
core = per rank. The split (seconds per step, the slowest rank): the bond operators' own clocks over
the timed steps; contact (search, forces, centre velocities) from timing those calls again on the
final state; the rest (kicks, drift, walls, checks) is the remainder. PeriDEM itself reaches about 0.4
million node-steps per second on one core of this kind of machine; the target is 4x.

``--scene SCENE.toml --legs A B`` times a perifem scene the same way instead, e.g. the paper's
400 crosses (``make bench-paper-scene``: ``experiments/scenes/paper_crosses_400.toml``, legs 200
and 600, ``results/paper_scene.json``), with ``--settle-time`` (simulated s) projected to a wall
time at the measured rate (set-up included).

``--peridem PATH`` (PeriDEM's executable or build folder; ``make bench-peridem PERIDEM=PATH``) times
PeriDEM in the same run, one thread, on the same deck: two runs of 200 and 1,200 steps (output
only at their start and end), whose difference is PeriDEM's time for 1,000 steps without its
set-up; the ratio to perifem's first 1,000 steps, serial, is reported (``speedup_vs_peridem``).

``--deck FOLDER`` times another PeriDEM deck the same way, e.g. the 3D ``twop_circ_3D`` stored with
perifem (``experiments/scenes/peridem/twop_circ_3D``: its meshes are made again from the ``.geo``
files, for perifem and for PeriDEM), written to ``results/peridem_<deck>.json``.

Usage: ``python experiments/bench/bench_peridem.py [--out PATH] [--ranks 2] [--peridem PATH] [--deck FOLDER]
[--scene TOML --legs A B --settle-time T]`` (``make bench-peridem``)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from mpi4py import MPI
from mpi_child import machine, rerun

ROOT = Path(__file__).resolve().parents[2]
DECKS = Path(os.environ.get("PERIFEM_PERIDEM_DECKS", ROOT.parent / "shared" / "peer-scenes" / "peridem"))
SCENE = DECKS / "compression_large_set" / "input_0.yaml"
OUT = ROOT / "experiments" / "bench" / "results" / "peridem.json"
LEGS = (1000, 4000)  # steps timed: the first 1,000, then the next 3,000 up to 4,000
PERIDEM_NODE_STEPS = 4.0e5  # PeriDEM on one core of this kind of machine


def bench_scene(folder: Path, scene: Path | None, deck: Path = SCENE):
    """The perifem scene ``scene``, or PeriDEM's deck ``deck`` (its ``input_0.yaml``) converted into
    ``folder`` (rank 0; meshed from its ``.geo`` files when it has no ``.msh``), loaded on every rank."""
    from perifem.peridem.convert import import_peridem
    from perifem.scene.load import load_scene

    comm = MPI.COMM_WORLD
    if scene is not None:
        return load_scene(scene)
    if comm.rank == 0:
        import_peridem(deck, folder / "scene.toml", regenerate_meshes=not any(deck.parent.glob("*.msh")))
    comm.barrier()
    return load_scene(folder / "scene.toml")


def _slowest(seconds: float) -> float:
    return MPI.COMM_WORLD.allreduce(seconds, op=MPI.MAX)


def run(folder: Path, scene_path: Path | None = None, leg_ends: tuple = LEGS, deck: Path = SCENE) -> dict:
    """Build the model, step to each of ``leg_ends``, time the split; one dict (rank 0's view)."""
    from perifem.contact.law import damping_mode
    from perifem.solver.bodies import with_mesh_bodies
    from perifem.solver.calibration import contact_laws
    from perifem.solver.model import build_model
    from perifem.solver.model_choice import choose_models

    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    scene = with_mesh_bodies(bench_scene(folder, scene_path, deck))
    kinds = choose_models(scene).kinds  # the contact laws of perifem run (its calibration pre-pass)
    model = build_model(scene, comm, lambda sc, system: contact_laws(sc, system, comm, kinds, damping_mode(sc)))
    setup = _slowest(time.perf_counter() - t0)
    st = model.stepper
    nodes = st.cloud.n_global
    legs, done, total = [], 0, 0.0
    for op in st.operators:  # their own clocks, read over the timed legs: the in-step bond time
        op.timings.update(dict.fromkeys(op.timings, 0.0))
    for end in leg_ends:
        comm.barrier()
        t = time.perf_counter()
        for _ in range(end - done):
            st.step()
        sec = _slowest(time.perf_counter() - t)
        legs.append({"steps": end - done, "from_step": done, "seconds": sec, "steps_per_second": (end - done) / sec,
                     "node_steps_per_second_per_core": nodes * (end - done) / sec / comm.size})
        done, total = end, total + sec
    bond = _slowest(sum(sum(op.timings.values()) for op in st.operators)) / done
    reps = 50
    f = st.x * 0.0
    t = time.perf_counter()
    for _ in range(reps):
        st.contact.forces(st.x, st.centre_velocity(st.v), f)
    contact = _slowest(time.perf_counter() - t) / reps
    return {"ranks": comm.size, "nodes": nodes, "grains": int(sum(not scene.grains[t].fixed for t in model.system.grain_type)),
            "bonds": model.n_bonds, "dt": st.dt, "setup_seconds": setup, "legs": legs,
            "steps": done, "seconds": total, "steps_per_second": done / total,
            "node_steps_per_second_per_core": nodes * done / total / comm.size,
            "split_seconds_per_step": {"bond_operators": bond, "contact": contact,
                                       "rest": total / done - bond - contact},
            "contacts_final": st.stats.contacts, "kinetic_energy_final": st.kinetic_energy(),
            "simulated_time": st.time}


def time_peridem(binary: Path, folder: Path, short: int = 200, long: int = 1200, deck: Path = SCENE) -> dict:
    """PeriDEM's seconds for ``long - short`` steps of the deck (difference of two runs, one thread)."""
    from perifem.peridem.parity import prepare_deck, run_peridem

    seconds = {}
    for steps in (short, long):
        deck_copy = prepare_deck(deck.parent, folder / f"peridem_{steps}", steps=steps, every=steps)
        seconds[steps] = run_peridem(binary, deck_copy, threads=1)
    sec = seconds[long] - seconds[short]
    return {"binary": str(binary), "threads": 1, "runs_seconds": {str(k): v for k, v in seconds.items()},
            "steps": long - short, "seconds": sec, "steps_per_second": (long - short) / sec}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="JSON report (default results/peridem.json, or "
                        "results/peridem_<deck>.json with --deck)")
    parser.add_argument("--deck", type=Path, help="folder of another PeriDEM deck (default: compression_large_set)")
    parser.add_argument("--ranks", type=int, default=2, help="ranks of the parallel re-run (0: skip)")
    parser.add_argument("--scene", type=Path, help="a perifem scene instead of PeriDEM's deck")
    parser.add_argument("--legs", type=int, nargs="+", default=list(LEGS), help="step counts timed (increasing)")
    parser.add_argument("--settle-time", type=float, help="simulated time (s) projected to a wall time at the rate")
    parser.add_argument("--peridem", type=Path, help="PeriDEM executable or build folder: time it side by side")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    deck = SCENE if args.deck is None else args.deck.resolve() / "input_0.yaml"
    out = args.out or (OUT if args.deck is None else OUT.with_name(f"peridem_{deck.parent.name}.json"))
    comm = MPI.COMM_WORLD
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None))
        res = run(folder, args.scene, tuple(args.legs), deck)
    if args.settle_time:
        res["settle_time"] = args.settle_time
        res["steps_to_settle"] = math.ceil(args.settle_time / res["dt"])
        res["projected_seconds_to_settle"] = res["setup_seconds"] + res["steps_to_settle"] / res["steps_per_second"]
    if comm.rank == 0:
        print(f"bench-peridem: {res['ranks']} rank(s): {res['steps_per_second']:.1f} steps/s, "
              f"{res['node_steps_per_second_per_core']:.3e} node-steps/s/core "
              f"({res['node_steps_per_second_per_core'] / PERIDEM_NODE_STEPS:.1f}x PeriDEM's 1-core rate)", flush=True)
    if args.child is not None:
        if comm.rank == 0:
            args.child.write_text(json.dumps(res))
        return 0
    results = [res]
    peridem = None
    if args.peridem is not None and args.scene is None:
        with tempfile.TemporaryDirectory() as tmp:
            peridem = time_peridem(args.peridem, Path(tmp), deck=deck)
        first = res["legs"][0]
        peridem["perifem_steps_per_second_first_leg"] = first["steps_per_second"]
        peridem["speedup_vs_peridem"] = first["steps_per_second"] / peridem["steps_per_second"]
        print(f"bench-peridem: PeriDEM {peridem['steps_per_second']:.2f} steps/s (1 thread), perifem "
              f"{first['steps_per_second']:.2f} steps/s (1 rank): {peridem['speedup_vs_peridem']:.1f}x", flush=True)
    if args.ranks > 1:
        child_args = [] if args.scene is None else ["--scene", str(args.scene), "--legs", *map(str, args.legs)]
        if args.deck is not None:
            child_args += ["--deck", str(args.deck), "--legs", *map(str, args.legs)]
        if args.settle_time:
            child_args += ["--settle-time", repr(args.settle_time)]
        results.append(rerun(__file__, args.ranks, child_args))
    scene = os.path.relpath(deck, ROOT) if args.scene is None else args.scene.resolve().relative_to(ROOT)
    name = "peridem" if args.deck is None else f"peridem_{deck.parent.name}"
    report = {"benchmark": name if args.scene is None else args.scene.stem, "scene": str(scene),
              "peridem_node_steps_per_second_one_core": PERIDEM_NODE_STEPS,
              "machine": machine(),
              "notes": "steps from the scene's start at its own dt; node-steps count all nodes (walls "
                       "included); per core = per rank; seconds of the slowest rank",
              "cases": results}
    if peridem is not None:
        report["peridem_side_by_side"] = peridem
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"bench-peridem: wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
