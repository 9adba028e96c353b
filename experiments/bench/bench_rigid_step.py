"""Benchmark: cost of a rigid step, in CPU seconds, and a digest of the trajectory it gives.

Runs ``--steps`` fixed steps of the paper scene (``paper``: 400 hooked crosses, rigid, as in
:mod:`bench_rigid_adaptive`), of :mod:`bench_3d`'s 200 branched cubes (``cubes``) or of a settle
pile of the entanglement study (``study``: 400 crosses of hook 1.25) on the ranks of ``mpirun``,
after untimed steps up to ``--warm-time`` simulated seconds (a later phase of the run: the fall,
the pile), and records, per block of ``--block`` steps, the wall and CPU seconds of every rank
(the set-up timed apart), and the SHA-256 of every rank's body state (``RigidSystem.state()``)
at the end. Meant to be run twice side by side on the same ranks, once with ``PYTHONPATH`` on
the code before a change and once after: equal digests say the trajectories are the same bit for
bit, the CPU seconds per step say what the change saved (CPU time, not wall time: the machine may
be shared; the two runs see the same load when started together).

Usage: ``mpirun -n 2 python experiments/bench/bench_rigid_step.py --case paper --steps 2000
[--warm-time T] --label after --out PATH``; writes one JSON object to ``PATH``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

from mpi4py import MPI

from mpi_child import machine  # beside this script
from profile_rigid_step import SCENES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", choices=tuple(SCENES), default="paper")
    p.add_argument("--warm-time", type=float, default=0.0, help="untimed steps up to this simulated time (s)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--block", type=int, default=250)
    p.add_argument("--label", default="")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    from perifem.solver.rigid_run import build_rigid

    comm = MPI.COMM_WORLD
    scene = SCENES[args.case](False)
    model = build_rigid(scene, comm)
    engine = model.engine
    while engine.time < args.warm_time:
        engine.step()
    warm_steps = engine.step_count
    blocks = []
    for start in range(0, args.steps, args.block):
        comm.Barrier()
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(min(args.block, args.steps - start)):
            engine.step()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        c = engine.forces.contact
        blocks.append({"steps": engine.step_count, "wall_s": wall, "cpu_s": cpu, "candidates": len(c.pa),
                       "active_pairs": len(c.last_active[0])})
    digest = hashlib.sha256(engine.bodies.state().tobytes()).hexdigest()
    rows = comm.gather({"rank": comm.rank, "blocks": blocks, "state_sha256": digest}, root=0)
    if comm.rank == 0:
        cpu = [sum(b["cpu_s"] for b in r["blocks"]) for r in rows]
        out = {"case": args.case, "label": args.label, "ranks": comm.size, "warm_time": args.warm_time,
               "warm_steps": warm_steps, "steps": args.steps, "dt": model.ts.dt,
               "simulated_time": engine.time, "cpu_s_per_step_max_rank": max(cpu) / args.steps,
               "wall_s_per_step": sum(b["wall_s"] for b in rows[0]["blocks"]) / args.steps,
               "machine": machine(), "ranks_detail": rows}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
        print(json.dumps({k: v for k, v in out.items() if k != "ranks_detail"}))


if __name__ == "__main__":
    main()
