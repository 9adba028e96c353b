"""Benchmark: step and time step of modal grains against rigid and peridynamic grains, side by side.

Two parts, each in one invocation, so that only ratios within it are compared (the machine may be
shared):

* The stiff-crosses pile (:mod:`perifem.studies.stiff_crosses`: 1 mm hooked crosses, K = 2 GPa,
  g = 5000 m/s^2, restitution 0.5, friction 0.5, in a box) with ``--grains`` crosses, serial, run
  with ``[model] kind = "rigid"``, ``"modal"`` (``--modes`` k values, the linearized PD modes;
  each also with the modal masses times ``--mass-scale``) and ``"peridynamic"``, from the same
  packing: each model built as ``perifem run`` builds it (calibration and modes included, reported
  as ``setup_seconds``), then 20 steps and ``--steps`` timed steps (PD: ``--pd-steps``) of the
  start of the fall (few contacts). Reported per model: dt, steps per second, simulated seconds
  per wall second (the figure of merit: rate x dt) and each ratio to PD.
* The paper's scene (``experiments/scenes/paper_crosses_400.toml``, 400 crosses, 119,200 nodes)
  on ``--ranks`` ranks: rigid grains and modal grains (``--paper-modes``, with and without the
  mass scale; contact damping calibrated on rigid pairs, as the committed rigid settle of the
  scene), ``--paper-steps`` timed steps each from the scene's start (``--paper-pd-steps`` for
  peridynamic grains, 0 to leave them out). Its time to settle is projected as the committed
  rigid settle's simulated time (``experiments/results/paper_scene_rigid/summary.json``, 44 ms)
  over each leg's simulated seconds per wall second, and as that settle's wall time (487 s on 2
  ranks) over each leg's speed relative to the rigid leg, against the 10-minute target. The early
  fall has few contacts and is the cheapest part of a run: the projections are lower bounds.

Usage: ``python experiments/bench/bench_modal.py [--grains 24] [--modes 4 8] [--mass-scale 30]
[--steps N] [--pd-steps N] [--ranks 2] [--paper-modes 4 8] [--paper-steps N] [--paper-pd-steps N]
[--out PATH]``; ``--steps 0`` or ``--paper-steps 0`` leaves a part out; writes ``results/modal.json``.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from mpi_child import machine, parse_or_child, rerun  # beside this script

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "modal.json"
PAPER = HERE.parents[0] / "scenes" / "paper_crosses_400.toml"
PAPER_RIGID = HERE.parents[0] / "results" / "paper_scene_rigid" / "summary.json"
TARGET_SECONDS = 600.0  # the settle of the paper's scene with modal grains: 10 minutes on 2 cores
WARM = 20  # steps before the timing (first calls, compilation)


def build(kind: str, scene, comm) -> object:
    """The model of ``scene`` as ``perifem run`` builds it."""
    from perifem.compiled import configure
    from perifem.contact.law import damping_mode
    from perifem.solver.calibration import contact_laws
    from perifem.solver.modal_run import build_modal
    from perifem.solver.model import build_model
    from perifem.solver.model_choice import choose_models
    from perifem.solver.rigid_run import build_rigid

    configure(scene.solver.kernel, scene.solver.pd_fused)
    if kind == "rigid":
        return build_rigid(scene, comm)
    if kind == "modal":
        return build_modal(scene, comm)
    kinds = choose_models(scene).kinds
    return build_model(scene, comm, lambda sc, system: contact_laws(sc, system, comm, kinds, damping_mode(sc),
                                                                      lambda line: None), lambda line: None, None)


def timed(kind: str, scene, steps: int, comm, label: dict) -> dict:
    """Build the model, take ``WARM`` steps, then time ``steps`` steps of its engine (wall time, and
    the CPU time of the busiest rank)."""
    from mpi4py import MPI

    comm.Barrier()
    start = time.perf_counter()
    model = build(kind, scene, comm)
    engine = model.engine
    comm.Barrier()
    setup = time.perf_counter() - start
    for _ in range(WARM):
        engine.step()
    comm.Barrier()
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        engine.step()
    cpu = comm.allreduce(time.process_time() - cpu, op=MPI.MAX)
    comm.Barrier()
    rate = steps / (time.perf_counter() - start)
    dt = model.ts.dt
    out = {"model": kind, **label, "dt": dt, "dt_limit_source": model.ts.source, "steps_per_second": rate,
           "simulated_seconds_per_second": rate * dt, "cpu_seconds_per_step": cpu / steps,
           "nodes": model.system.cloud.n_global,
           "grains": model.system.n_grains, "setup_seconds": setup, "steps": steps,
           "contacts_final": engine.contact_count()}
    if kind == "modal":
        out["modes_kept"] = [m.k for m in model.modes]
    del engine, model  # freed here, at the same point on every rank (PETSc objects free collectively)
    gc.collect()
    if comm.rank == 0:
        print(f"  {kind} {label}: dt = {dt:.3g} s, {rate:.1f} steps/s, {rate * dt:.3g} simulated s per s "
              f"({out['contacts_final']} contacts)", flush=True)
    return out


def with_pd_ratios(rows: list[dict]) -> list[dict]:
    """Each row's dt, step rate and simulated time per wall second over the peridynamic row's."""
    pd = next((r for r in rows if r["model"] == "peridynamic"), None)
    if pd is not None:
        for r in rows:
            r["dt_over_pd"] = r["dt"] / pd["dt"]
            r["steps_per_second_over_pd"] = r["steps_per_second"] / pd["steps_per_second"]
            r["speed_over_pd"] = r["simulated_seconds_per_second"] / pd["simulated_seconds_per_second"]
    return rows


def pile(args: argparse.Namespace, work: Path) -> list[dict]:
    """The stiff-crosses pile, serial: rigid, modal (each k, own and scaled masses), peridynamic."""
    from mpi4py import MPI

    from perifem.scene.load import validate
    from perifem.studies.stiff_crosses import scene_text

    def scene(kind: str, steps: int, modes: int = 0, mu: float = 1.0):
        text = scene_text(kind, args.h, args.grains, args.seed, args.width, args.height, 0.02, 1e-30, steps,
                          modes=modes)
        data = tomllib.loads(text)
        if kind == "modal":
            data["model"]["mode_mass_scale"] = mu
        return validate(data, source=f"{kind}{modes}.toml", base_dir=work)

    comm = MPI.COMM_SELF
    rows = [timed("rigid", scene("rigid", args.steps), args.steps, comm, {})]
    for k in args.modes:
        for mu in (1.0, args.mass_scale):
            rows.append(timed("modal", scene("modal", args.steps, k, mu), args.steps, comm,
                              {"modes": k, "mass_scale": mu}))
    rows.append(timed("peridynamic", scene("peridynamic", args.pd_steps), args.pd_steps, comm, {}))
    return with_pd_ratios(rows)


def paper_scene(kind: str, modes: int = 0, mu: float = 1.0):
    """The paper's scene with ``kind`` grains (rigid and modal: contact damping calibrated on rigid
    pairs; modal: damping ratio 0.1 of every mode), no pictures."""
    from perifem.scene.load import load_scene

    scene = load_scene(PAPER)
    model = dataclasses.replace(scene.model, kind=kind, modes=modes if kind == "modal" else None,
                                modal_damping=0.1 if kind == "modal" else 0.0, mode_mass_scale=mu)
    contact = scene.contact if kind == "peridynamic" else dataclasses.replace(scene.contact, zeta_from="calibrated")
    return dataclasses.replace(scene, model=model, grains=tuple(dataclasses.replace(g, model=kind) for g in scene.grains),
                               contact=contact, output=dataclasses.replace(scene.output, png=False, xdmf=False))


def child(args: argparse.Namespace) -> None:
    """The paper-scene legs on COMM_WORLD; rank 0 writes their rows to ``--child``."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    rows = [timed("rigid", paper_scene("rigid"), args.paper_steps, comm, {})]
    for k in args.paper_modes:
        for mu in (1.0, args.mass_scale):
            rows.append(timed("modal", paper_scene("modal", k, mu), args.paper_steps, comm,
                              {"modes": k, "mass_scale": mu}))
    if args.paper_pd_steps:
        rows.append(timed("peridynamic", paper_scene("peridynamic"), args.paper_pd_steps, comm, {}))
    if comm.rank == 0:
        Path(args.child).write_text(json.dumps(rows))
    comm.Barrier()
    sys.stdout.flush()
    MPI.Finalize()
    os._exit(0)  # the rows are out: skip the interpreter's teardown, where freeing the peridynamic
    #              leg's parallel PETSc objects in a different order on each rank can hang


def project(rows: list[dict], ranks: int) -> dict:
    """Each paper-scene leg's projected settle wall time: the committed rigid settle's simulated
    time over the leg's simulated seconds per wall second (this machine, as loaded now); and the
    committed rigid settle's wall time (the machine as it was for that run) times the leg's cost
    per simulated second relative to the rigid leg, in wall time and in CPU time (steadier on a
    shared machine; the target is judged on it)."""
    ref = json.loads(PAPER_RIGID.read_text())
    rigid = next(r for r in rows if r["model"] == "rigid")
    for r in rows:
        r["projected_settle_seconds"] = ref["simulated_time"] / r["simulated_seconds_per_second"]
        r["speed_over_rigid"] = r["simulated_seconds_per_second"] / rigid["simulated_seconds_per_second"]
        r["cpu_cost_over_rigid"] = r["cpu_seconds_per_step"] / rigid["cpu_seconds_per_step"] * rigid["dt"] / r["dt"]
        r["projected_settle_seconds_as_reference"] = ref["seconds"] / r["speed_over_rigid"]
        r["projected_settle_seconds_cpu_as_reference"] = ref["seconds"] * r["cpu_cost_over_rigid"]
        r["within_target"] = r["projected_settle_seconds_cpu_as_reference"] <= TARGET_SECONDS
    return {"scene": str(PAPER.relative_to(HERE.parents[1])), "ranks": ranks, "rows": with_pd_ratios(rows),
            "settle_simulated_time": ref["simulated_time"], "settle_reference_seconds": ref["seconds"],
            "settle_reference": str(PAPER_RIGID.relative_to(HERE.parents[1])), "target_seconds": TARGET_SECONDS,
            "note": "early fall (few contacts): projections are lower bounds; the reference settle ran on 2 "
                    "ranks of this machine less loaded"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=24)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--h", type=float, default=2e-4, help="mesh size (m)")
    p.add_argument("--width", type=float, default=16e-3)
    p.add_argument("--height", type=float, default=24e-3)
    p.add_argument("--modes", type=int, nargs="*", default=[4, 8])
    p.add_argument("--mass-scale", type=float, default=30.0, help="the scaled modal masses' factor")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--pd-steps", type=int, default=300)
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--paper-modes", type=int, nargs="*", default=[4])
    p.add_argument("--paper-steps", type=int, default=2000)
    p.add_argument("--paper-pd-steps", type=int, default=200)
    args = parse_or_child(p, OUT, child)
    if args is None:
        return
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        os.environ.setdefault("PERIFEM_MODES_CACHE", str(work / "modes"))
        rows = None
        if args.steps:
            print("stiff-crosses pile, serial:", flush=True)
            rows = pile(args, work)
        paper = None
        if args.paper_steps:
            print(f"paper scene, {args.ranks} ranks:", flush=True)
            forwarded = ["--mass-scale", str(args.mass_scale), "--paper-steps", str(args.paper_steps),
                         "--paper-pd-steps", str(args.paper_pd_steps), "--paper-modes", *map(str, args.paper_modes)]
            paper = project(rerun(__file__, args.ranks, forwarded), args.ranks)
            for r in paper["rows"]:
                print(f"  {r['model']} {r.get('modes', '')} x{r.get('mass_scale', '')}: projected settle "
                      f"{r['projected_settle_seconds']:.0f} s here; as the reference rigid settle "
                      f"{r['projected_settle_seconds_as_reference']:.0f} s (wall), "
                      f"{r['projected_settle_seconds_cpu_as_reference']:.0f} s (CPU) (target {TARGET_SECONDS:.0f} s)",
                      flush=True)
    result = {"bench": "modal vs rigid vs peridynamic grains: stiff-crosses pile and the paper's scene",
              "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "child"},
              "pile": rows, "paper_scene": paper,
              "machine": {**machine(), "note": "shared machine: compare ratios within this run only"},
              "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
