"""Profile of a modal step in a dense pile: where the CPU time of one step goes, per rank, for one or
more code versions side by side.

The state is a checkpoint of a modal run of the paper scene (``experiments/scenes/paper_crosses_400.toml``
with ``--set`` overrides, by default those of its modal settle: k = 4 modes, modal masses times 30,
contact damping calibrated on rigid pairs): ``--checkpoint DIR`` holds the ``checkpoint.h5`` of
``perifem run ... --out DIR`` (written on the rank count it is read on; it is only read); without
it, the scene's start (the fall, no contacts yet). Each code
version (``--code`` repository roots, put first on ``PYTHONPATH``; default this checkout) builds the
model as ``perifem run`` does, restores the checkpoint, runs ``--warm`` steps, then ``--steps``
steps under cProfile with the process CPU clock as its timer on every rank.

Every rank reports its CPU and wall seconds per step, the contact counts, the Verlet builds during
the profiled steps, the CPU seconds spent inside MPI calls (on a shared machine a rank waiting for
the other spins there: that share is load, not work) and the own CPU seconds of the 25 costliest
functions. Compare versions by the CPU seconds per step outside MPI (``work_cpu_ms``).

Usage: ``python experiments/bench/profile_modal_step.py [--checkpoint DIR] [--ranks 2] [--code ROOT ...]
[--steps 300] [--warm 20] [--set KEY=VALUE ...] [--out PATH]``; writes
``results/profile_modal_step.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mpi_child import machine, profiled_steps  # beside this script

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "profile_modal_step.json"
PAPER = HERE.parents[0] / "scenes" / "paper_crosses_400.toml"
SETTLE = ["model.kind=modal", "model.modes=4", "model.mode_mass_scale=30", "contact.zeta_from=calibrated",
          "output.xdmf=false", "output.png=false"]


def profile(args: argparse.Namespace) -> dict:
    """Build, restore, warm up and profile on COMM_WORLD (every rank); this rank's row."""
    from mpi4py import MPI

    from perifem.compiled import configure
    from perifem.io.provenance import code_version
    from perifem.scene.load import load_scene
    from perifem.solver.bodies import with_mesh_bodies
    from perifem.solver.checkpoint import CHECKPOINT, RunRecord, read_checkpoint
    from perifem.solver.modal_run import build_modal
    from perifem.solver.report import BulkHistory, GrainHistory, SettleWatch, WallHistory
    from perifem.pd.history import EnergyHistory

    comm = MPI.COMM_WORLD
    scene = with_mesh_bodies(load_scene(PAPER, args.set))
    configure(scene.solver.kernel, scene.solver.pd_fused)
    model = build_modal(scene, comm)
    engine = model.engine
    record = RunRecord(EnergyHistory(), WallHistory([w.name for w in scene.walls], 2),
                       SettleWatch(scene.stop.settle_tolerance, scene.stop.settle_window),
                       GrainHistory(model.system.n_grains, 2, scene.solver.grain_history_limit), BulkHistory())
    if args.checkpoint is not None:
        read_checkpoint(Path(args.checkpoint) / CHECKPOINT, engine, record, comm)
    for _ in range(args.warm):
        engine.step()
    contact = engine.forces.contact
    builds = contact.builds
    stats, wall, cpu = profiled_steps(engine, args.steps, comm, time.process_time)
    mpi = sum(v[2] for (f, _, n), v in stats.items() if "mpi4py.MPI.Comm" in n)
    return {"code": code_version(), "rank": comm.rank, "ranks": comm.size, "steps_before": engine.step_count - args.steps,
            "steps": args.steps, "simulated_time": engine.time, "dt": engine.dt, "wall_s": wall, "cpu_s": cpu,
            "cpu_ms_per_step": 1e3 * cpu / args.steps, "mpi_cpu_s": mpi,
            "work_cpu_ms": 1e3 * (cpu - mpi) / args.steps, "contact_nodes": engine.bodies.n,
            "candidates": len(contact.pa), "active_pairs": len(contact.last_active[0]),
            "verlet_builds": contact.builds - builds,
            "top_own_s": [{"function": f"{f.split('perifem/')[-1]}:{n}", "calls": v[1], "own_s": v[2],
                           "cumulative_s": v[3]}
                          for (f, _, n), v in sorted(stats.items(), key=lambda kv: -kv[1][2])[:25]]}


def child(args: argparse.Namespace) -> None:
    from mpi4py import MPI

    rows = MPI.COMM_WORLD.gather(profile(args), root=0)
    if MPI.COMM_WORLD.rank == 0:
        Path(args.child).write_text(json.dumps(rows))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=None, help="folder of a modal run's checkpoint.h5")
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--code", type=Path, nargs="+", default=[HERE.parents[1]], help="repository roots")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--warm", type=int, default=20)
    p.add_argument("--set", nargs="*", default=SETTLE, help="scene overrides (KEY=VALUE)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args)
        return
    result = {"checkpoint": args.checkpoint and str(args.checkpoint), "overrides": args.set, "machine_before": machine(), "runs": []}
    for root in args.code:
        env = dict(os.environ, PYTHONPATH=str(root.resolve()), OMPI_ALLOW_RUN_AS_ROOT="1",
                   OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "child.json"
            subprocess.run(["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(args.ranks), sys.executable,
                            __file__, *(["--checkpoint", str(args.checkpoint)] if args.checkpoint else []),
                            "--steps", str(args.steps), "--warm", str(args.warm), "--set", *args.set,
                            "--child", str(out)], env=env, check=True)
            rows = json.loads(out.read_text())
        for r in rows:
            r["root"] = str(root)
            print(f"{root} rank {r['rank']}: {r['cpu_ms_per_step']:.2f} ms CPU/step, {r['work_cpu_ms']:.2f} outside "
                  f"MPI, {1e3 * r['wall_s'] / r['steps']:.1f} ms wall/step; {r['active_pairs']} active pairs, "
                  f"{r['verlet_builds']} Verlet builds")
        result["runs"] += rows
        result.setdefault("load_average_after", []).append(machine()["load_average"])
    result["machine_after"] = machine()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
