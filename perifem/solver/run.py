"""``perifem run SCENE.toml``: grains with contact and walls, from a scene file.

The run, in order, with every check before the first step:

1. validate the scene (``-o key.path=value`` overrides first), choose the model of each grain type
   (:mod:`perifem.solver.model_choice`);
2. build the model and its stepping engine (:mod:`perifem.solver.engine`): all-rigid scenes
   :mod:`perifem.solver.rigid_run` (bodies over their contact nodes), all-modal ones
   :mod:`perifem.solver.modal_run` (bodies and elastic modes over their contact nodes), the others
   :mod:`perifem.solver.model` (grains, bond operators, contact, walls, time step), the contact
   laws coming from the calibration pre-pass (:mod:`perifem.solver.calibration`) once the run is
   known to fit ``time.max_steps``;
3. step with velocity Verlet, whatever the engine; every ``output.every`` steps: XDMF fields,
   energy history, time-averaged wall reactions, grain centres, bulk measures and a progress
   line (step, simulated time, kinetic energy, contacts, ETA) on rank 0; checkpoints every
   ``output.checkpoint_every`` steps and on SIGTERM/SIGINT (which, as ``--max-steps``, stop the run
   between outputs: a resume writes the rows of the uninterrupted run); stop at ``t_end``/``steps`` or when
   every grain's rigid-body kinetic energy stays below ``stop.settle_tolerance`` for
   ``stop.settle_window``; NaN/Inf stops with an error;
4. write ``summary.json`` (heights, packing fraction, steps, seconds, provenance; the same keys
   for every model) and PNG snapshots of the initial and final packing.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.compiled import configure
from perifem.contact.law import damping_mode, laws_from_scene
from perifem.io.provenance import code_version
from perifem.io.xdmf import FieldSeries
from perifem.pd.history import EnergyHistory
from perifem.scene.load import load_scene
from perifem.solver.adaptive_step import fixed_step_summary
from perifem.solver.bodies import fixed_grains, fixed_types, with_mesh_bodies
from perifem.solver.calibration import contact_laws, named_zetas
from perifem.solver.checkpoint import CHECKPOINT, RunRecord, StopSignal, read_checkpoint, write_checkpoint
from perifem.solver.column import run_with_column
from perifem.solver.model import build_model
from perifem.solver.model_choice import choose_models
from perifem.solver.packing_measures import packing_measures, write_final_placements
from perifem.solver.report import (BulkHistory, GrainHistory, SettleWatch, WallHistory, bulk_summary, heights,
                                   non_finite_error, progress, provenance, run_length, run_logger, snapshot)
from perifem.solver.modal_run import build_modal
from perifem.solver.rigid_run import build_rigid
from perifem.solver.vertical import Vertical


def run_scene(scene: Any, out: Path, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, zeta_of=None, resume: bool = False) -> dict:
    """Run a validated scene; returns the summary (also written to ``out/summary.json``).

    Then, with ``[column] duration``, the free-standing-column test from the final packing
    (:mod:`perifem.solver.column`, in ``out/column``; run again in full after a ``resume``).
    See :func:`run_model` for the arguments.
    """
    return run_with_column(run_model, scene, Path(out), comm, quiet=quiet, max_steps=max_steps, zeta_of=zeta_of,
                           resume=resume)


def run_model(scene: Any, out: Path, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, zeta_of=None, resume: bool = False) -> dict:
    """Run a validated scene with its model(s); returns the summary (also in ``out/summary.json``).

    All-rigid scenes are stepped by :class:`~perifem.solver.rigid_run.RigidEngine`
    (:func:`~perifem.solver.rigid_run.build_rigid`), all-modal ones by
    :class:`~perifem.solver.modal_run.ModalEngine` (:func:`~perifem.solver.modal_run.build_modal`), the others by
    :class:`~perifem.solver.stepper.CoupledStepper` (:func:`~perifem.solver.model.build_model`);
    the loop, outputs, checkpoints and summary keys are the same. ``zeta_of`` maps a contact
    restitution to the damping ratio of every pair (calibration studies pass their own; the
    rigid and modal models always take their calibration); default: the calibration pre-pass
    (:func:`perifem.solver.calibration.contact_laws`). ``out/checkpoint.h5`` is written every
    ``output.checkpoint_every`` steps, at the end and on SIGTERM/SIGINT (which end the run
    cleanly); ``resume`` continues from it (same rank count; :mod:`perifem.solver.checkpoint`).
    """
    start = time.perf_counter()
    code = comm.bcast(code_version() if comm.rank == 0 else None, root=0)  # the code this run imported (git on rank 0)
    log = run_logger(comm, quiet)
    scene = with_mesh_bodies(scene)
    configure(scene.solver.kernel, scene.solver.pd_fused)
    choice = choose_models(scene)
    for line in choice.reasons:
        log(line)
    if choice.all_rigid:
        model = build_rigid(scene, comm, log, max_steps)
    elif scene.time.adaptive:
        raise ValueError("time.adaptive = true is for all-rigid runs; this one is not: " + "; ".join(choice.reasons))
    elif choice.all_modal:
        model = build_modal(scene, comm, log, max_steps)
    else:
        if zeta_of is None:
            def laws_of(sc, system):
                return contact_laws(sc, system, comm, choice.kinds, damping_mode(sc), log)
        else:
            def laws_of(sc, system):
                return laws_from_scene(sc, zeta_of=zeta_of)
        model = build_model(scene, comm, laws_of, log, max_steps)
    system, ts, engine = model.system, model.ts, model.engine
    cloud, dim = system.cloud, system.cloud.dim
    adaptive = model.adaptive

    def budget(cap: int | None) -> int:
        return run_length(scene.time, ts.dt, cap) if adaptive is None else adaptive.step_budget(cap, scene.time)

    n_steps = budget(max_steps)
    cut = n_steps < budget(None)  # --max-steps ends this leg before the run's end: no output row there
    every = max(1, scene.output.every)
    out = Path(out)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    vertical = Vertical.of_scene(scene)
    history = EnergyHistory()
    wall_history = WallHistory([w.name for w in scene.walls] + [scene.grains[t].name for t in fixed_types(scene)], dim)
    free = ~fixed_grains(scene, system.grain_type)[cloud.grain]  # fixed grains: not part of the packing
    grain_history = GrainHistory(system.n_grains, dim, scene.solver.grain_history_limit)
    watch = SettleWatch(scene.stop.settle_tolerance, scene.stop.settle_window)
    bulk = BulkHistory()
    record = RunRecord(history, wall_history, watch, grain_history, bulk)
    k0 = read_checkpoint(out / CHECKPOINT, engine, record, comm) if resume else 0
    x, _ = engine.node_state()
    if resume:
        log(f"resumed from {out / CHECKPOINT} at step {k0} (t = {engine.time:.6g} s)")
    else:
        record.h0 = heights(x[free], cloud.volume[free], vertical, comm)
    h0 = record.h0
    if scene.output.png and not resume:
        snapshot(out / "initial.png", x, cloud.grain, "initial", comm)
    xdmf = out / ("fields.xdmf" if not resume else f"fields_from_step{k0}.xdmf")
    series = FieldSeries(xdmf, system.mesh, cell_tags=system.cell_tags) if scene.output.xdmf else None

    def output() -> tuple[float, int]:
        ke, ee, contacts = engine.kinetic_energy(), engine.elastic_energy(), engine.contact_count()
        history.record(engine.step_count, engine.time, ke, ee, engine.broken_bonds())
        x, v = engine.node_state()
        if series is not None:
            series.write(engine.time, {"displacement": x - cloud.x, "velocity": v, "damage": engine.damage(),
                                       "grain": cloud.grain.astype(float)})
        if wall_history.names:
            wall_history.record(engine.step_count, engine.time, engine.mean_reactions())
        if grain_history.active:
            grain_history.record(engine.step_count, engine.time, *engine.grain_centres())
        bulk.record(engine.step_count, engine.time, heights(x[free], cloud.volume[free], vertical, comm),
                    engine.max_grain_rigid_energy(), contacts)
        return ke, contacts

    if not resume:
        output()
        record.p0 = engine.momentum()
    p0, t0, seconds0 = record.p0, time.perf_counter(), record.seconds
    leg = (engine.step_count, engine.time)  # where this leg starts (a resume: the checkpoint)
    t_end = scene.time.t_end if scene.time.t_end is not None else math.inf
    checkpoint_every, signum, capped = scene.output.checkpoint_every, 0, False

    def checkpoint() -> None:
        record.seconds = seconds0 + time.perf_counter() - start
        write_checkpoint(out / CHECKPOINT, engine, record, comm)

    with StopSignal() as stop:
        for k in range(k0 + 1, n_steps + 1):
            try:
                engine.step()
            except FloatingPointError:
                raise non_finite_error(engine.non_finite, k, engine.time, xdmf, history.rows[-1][1]) from None
            # the run's own end (not a --max-steps cut: that stops as a signal does, between outputs)
            end = (k == n_steps and not cut) or (adaptive is not None and adaptive.finished())
            if k % every == 0 or end:
                if not engine.finite():
                    raise non_finite_error(engine.non_finite, k, engine.time, xdmf, history.rows[-1][1])
                ke, contacts = output()
                settled = watch.update(engine.time, lambda: bulk.rows[-1][4])
                log(progress(k, n_steps, engine.time, ke, contacts, time.perf_counter() - t0, leg, t_end))
                if settled:
                    log(watch.message(engine.time))
                    break
            signum = stop.requested(comm)
            if signum:
                break
            if end:
                break
            if k == n_steps:
                capped = True
                break
            if checkpoint_every and k % checkpoint_every == 0:
                checkpoint()
        checkpoint()
    if signum or capped:
        log(f"stopped by {signal.Signals(signum).name if signum else '--max-steps'} at step {engine.step_count} "
            f"(t = {engine.time:.6g} s); checkpoint {out / CHECKPOINT}: continue with --resume")
    penetration = engine.penetration.reduced(comm)
    log(penetration.report())
    if series is not None:
        series.close()
    x, _ = engine.node_state()
    if scene.output.png:
        snapshot(out / "final.png", x, cloud.grain, f"t = {engine.time:.4g} s", comm)
    history.write_csv(out / "energy.csv", comm)
    wall_history.write_csv(out / "walls.csv", comm)
    grain_history.write_csv(out / "grains.csv", comm)
    bulk.write_csv(out / "bulk.csv", comm)
    n_free = int(np.count_nonzero(~fixed_grains(scene, system.grain_type)))
    measures = {when: packing_measures(scene, system, y, model.laws.max_rc, comm)
                for when, y in (("initial", cloud.x), ("final", x))}
    placements = write_final_placements(scene, system, x, out, comm)
    summary = {
        "grains": n_free, "fixed_bodies": system.n_grains - n_free, "nodes": cloud.n_global, "bonds": model.n_bonds,
        "steps": engine.step_count,
        "dt": ts.dt, "dt_limit": ts.limit, "dt_limit_source": ts.source,
        **(adaptive.summary() if adaptive is not None else fixed_step_summary(ts.dt)),
        "seconds": seconds0 + time.perf_counter() - start, "simulated_time": engine.time,
        "kinetic_energy_initial": history.rows[0][2], "kinetic_energy_final": engine.kinetic_energy(),
        "elastic_energy_final": engine.elastic_energy(), "momentum_initial": p0.tolist(),
        "momentum_final": engine.momentum().tolist(),
        **bulk_summary(scene, x[free], cloud.volume[free], h0, comm),
        **({f"{k}{'' if when == 'final' else '_initial'}": v for when, m in measures.items() for k, v in m.items()}
           if measures["final"] is not None else {}),
        "settled": watch.settled,
        "model": "rigid" if choice.all_rigid else "modal" if choice.all_modal else
                 "mixed" if "rigid" in choice.kinds else "peridynamic",
        "model_reason": "; ".join(choice.reasons),
        "broken_bonds": engine.broken_bonds(),
        "max_grain_rigid_energy_final": engine.max_grain_rigid_energy(),
        "wall_names": wall_history.names,
        "wall_reactions": np.reshape(wall_history.rows[-1][2:], (-1, dim)).tolist() if wall_history.rows else [],
        "deepest_penetration_ratio": penetration.worst_ratio, "penetration_ok": penetration.ok,
        "energy_history": str(out / "energy.csv"), "xdmf": str(xdmf) if series else None,
        "final_placements": [str(p) for p in placements], "checkpoint": str(out / CHECKPOINT),
        "resumed_from_step": k0 if resume else None,
        "interrupted": signal.Signals(signum).name if signum else None,
        "png": [str(out / p) for p in ("initial.png", "final.png")
                if scene.output.png and not (resume and p == "initial.png")],
        "provenance": provenance(scene, comm, code), "contact_zeta": named_zetas(scene, model.laws, model.wall_laws),
        "grain_velocity_final": engine.grain_centres()[1].tolist() if grain_history.active else None,
    }
    if comm.rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log(f"wrote {out / 'summary.json'}, energy.csv" + (f", {xdmf.name}" if series else "")
            + "".join(f", {Path(p).name}" for p in summary["png"]))
    return summary


def _main(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene, args.override or ())
    out = Path(args.out) if args.out else Path(scene.output.dir)
    run_scene(scene, out, quiet=args.quiet, max_steps=args.max_steps, resume=args.resume)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem run``."""
    p = sub.add_parser("run", help="run a scene (peridynamic grains, contact, walls)",
                       description="Validate SCENE.toml, build the grains, and step them; writes XDMF "
                       "fields, energy.csv, summary.json and PNG snapshots to --out (default: the "
                       "scene's output.dir). Works under mpirun.")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", help="output folder")
    p.add_argument("-o", "--override", action="append", metavar="KEY.PATH=VALUE",
                   help="set a scene key before validation, e.g. -o time.dt=1e-7 -o grains[0].velocity=[1,0] "
                   "-o materials.stiff.K=2e9 (a TOML value; an empty value removes the key); repeatable")
    p.add_argument("--max-steps", type=int, help="stop after this many steps at the latest")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.h5 (written every output.checkpoint_every steps, at "
                   "the end and on SIGTERM/SIGINT; same rank count)")
    p.set_defaults(func=_main)
