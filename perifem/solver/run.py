"""``perifem run SCENE.toml``: peridynamic grains with contact and walls, from a scene file.

The run, in order, with every check before the first step:

1. validate the scene, mesh and place the grains, distribute them whole per rank; meshed walls
   become kinematic bodies (:mod:`perifem.solver.bodies`);
2. build one bond operator (PMB, or the state-based LPS) per (material, horizon) group, bonds filtered by the grain
   meshes (no bond across a mouth), the contact model of the boundary nodes and the walls;
3. time step: the smaller of the peridynamic (Silling-Askari) and contact limits times the
   scene's safety factor; a user ``dt`` above it is refused (naming ``time.dt`` and the limit)
   unless ``time.force_dt``; the largest initial approach speed is checked against what the
   contact can stop within Rc/2;
4. step with velocity Verlet; every ``output.every`` steps: XDMF fields, energy history and a
   progress line (step, simulated time, kinetic energy, contacts, ETA) on rank 0; stop at
   ``t_end``/``steps`` or when every grain's rigid-body kinetic energy stays below
   ``stop.settle_tolerance`` for ``stop.settle_window``; NaN/Inf stops with an error;
5. write ``summary.json`` (heights, packing fraction, steps, seconds, provenance) and PNG
   snapshots of the initial and final packing.

Material moduli: the PMB micromodulus is built from Young's modulus E; a material given by its
bulk modulus K gets the E of the bond-based model with that K (nu = 1/3 in 2D plane stress,
E = 4K/3; nu = 1/4 in 3D, E = 3K/2).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes
from perifem.contact.law import LawTable, bulk_modulus, damping_mode, laws_from_scene
from perifem.contact.peridem_damping import PeriDEMDashpots
from perifem.contact.timestep import PenetrationMonitor, admissible_speed, max_partners, node_contact_time_step
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.pd.bonds import Bonds, find_bonds
from perifem.pd.history import EnergyHistory
from perifem.pd.lps import LPS, StateOperator
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator
from perifem.pd.segment import mesh_segment_filter
from perifem.solver.bodies import body_contact_grain, fixed_grains, fixed_types, is_body, with_mesh_bodies
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.checkpoint import CHECKPOINT, RunRecord, StopSignal, read_checkpoint, write_checkpoint
from perifem.solver.packing_measures import packing_measures, write_final_placements
from perifem.solver.report import (BulkHistory, GrainHistory, SettleWatch, WallHistory, bulk_summary, heights,
                                   non_finite_error, progress, provenance, run_length, run_logger, snapshot)
from perifem.solver.stepper import CoupledStepper, stable_time_step


def young_modulus(material: Any, dim: int) -> float:
    """E (Pa) of a scene material for the bond-based model (see the module docstring)."""
    if material.E is not None:
        return float(material.E)
    return float(material.K) * (4.0 / 3.0 if dim == 2 else 1.5)


def shear_modulus(material: Any) -> float:
    """G (Pa) of a scene material for the state-based model: G, or from nu (K or E given)."""
    if material.G is not None:
        return float(material.G)
    if material.nu is None:
        raise ValueError(f"materials.{material.name}: model = 'lps' needs G or nu besides K or E")
    K = bulk_modulus(material)
    return 3.0 * K * (1.0 - 2.0 * material.nu) / (2.0 * (1.0 + material.nu))


def _subset(bonds: Bonds, keep: np.ndarray, comm: MPI.Comm) -> Bonds:
    return Bonds(bonds.i[keep], bonds.j[keep], bonds.xi[keep], bonds.vol_i[keep], bonds.vol_j[keep],
                 bonds.beta[keep], bonds.delta, comm.allreduce(int(keep.sum()), op=MPI.SUM))


def bond_operators(scene: Any, system: GrainSystem, rigid_type: np.ndarray | None = None) -> list[BondOperator]:
    """One PMB or LPS operator per (material, horizon) group of the deformable grain types
    (not fixed, not in ``rigid_type``) (collective)."""
    cloud, comm = system.cloud, system.cloud.comm
    dim = cloud.dim
    seg = mesh_segment_filter(system.references, system.grain_ref, system.transforms)
    node_type = system.node_type
    groups: dict[tuple[str, float], list[int]] = {}
    for t, g in enumerate(scene.grains):
        if not g.fixed and not (rigid_type is not None and rigid_type[t]):  # kinematic and rigid: no bonds
            groups.setdefault((g.material, g.horizon), []).append(t)
    ops = []
    for (mat_name, horizon), types in groups.items():
        m = scene.materials[mat_name]
        gc = None if (m.Gc is None or math.isinf(m.Gc)) else m.Gc
        if m.model == "lps" and m.convention == "peridem":  # PeriDEM's bond family: no segment filter
            from perifem.peridem.gmsh22 import node_spacing

            h_ref = np.array([node_spacing(r.points) for r in system.references])
            bonds = find_bonds(cloud, horizon, peridem_h=h_ref[system.grain_ref][cloud.grain])
        else:
            bonds = find_bonds(cloud, horizon, seg)
        index = bonds.i - cloud.offset
        subset = _subset(bonds, np.isin(node_type[index], types), comm)
        if m.model == "lps":
            material = LPS(K=bulk_modulus(m), G=shear_modulus(m), rho=m.rho, delta=horizon, dim=dim, Gc=gc,
                           influence="linear" if m.influence == "conical" else "constant",
                           convention=m.convention)
            ops.append(StateOperator(cloud, subset, material))
        else:
            material = PMB(E=young_modulus(m, dim), rho=m.rho, delta=horizon, dim=dim, Gc=gc,
                           influence=m.influence)
            ops.append(BondOperator(cloud, subset, material))
    return ops


@dataclass
class TimeStep:
    """The step used and the limits it came from (s)."""

    dt: float
    limit: float
    pd: float
    contact: float
    source: str


def contact_time_limit(scene: Any, system: GrainSystem, laws: Any, wall_laws: dict) -> float:
    """Contact stable step (s): node pairs of every grain-type pair and every wall, with damping."""
    limit = math.inf
    refs = {int(t): system.references[k] for k, t in enumerate(system.reference_type)}
    from perifem.rigid.body import boundary_mask, lumped_volumes

    vmax, partners = {}, {}
    for t, ref in refs.items():
        vol = lumped_volumes(ref.points, ref.cells)
        vmax[t] = float(vol.max())
        mask = boundary_mask(ref.cells, len(ref.points))
        partners[t] = ref.points[mask]
    rho = {t: scene.materials[g.material].rho for t, g in enumerate(scene.grains)}
    for (a, b), law in laws.laws.items():
        if a in refs and b in refs:
            p = max_partners(partners[a], law.Rc)
            limit = min(limit, node_contact_time_step(law.Kn, vmax[a], rho[a], vmax[b], rho[b], law.zeta, p))
    for (w, t), law in wall_laws.items():
        if t in refs:
            p = max_partners(partners[t], law.Rc)
            limit = min(limit, node_contact_time_step(law.Kn, vmax[t], rho[t], vmax[t], math.inf, law.zeta, p))
    return limit


def choose_time_step(scene: Any, ops: list[BondOperator], contact_limit: float) -> TimeStep:
    """Apply the safety factor; refuse a user dt above the limit unless forced."""
    limit, parts = stable_time_step(ops, contact_limit)
    source = "peridynamics (Silling-Askari)" if parts["pd_silling_askari"] <= contact_limit else "contact"
    ts = scene.time
    if ts.dt is None:
        return TimeStep(ts.safety_factor * limit, limit, parts["pd_silling_askari"], contact_limit,
                        f"{ts.safety_factor:g} x the {source} limit")
    if ts.dt > limit and not ts.force_dt:
        sharp = limit
        if parts["pd_silling_askari"] < contact_limit:  # the sufficient PD bound may be pessimistic
            from perifem.pd.integrator import sharp_time_step

            sharp = min(min(sharp_time_step(op)[0] for op in ops), contact_limit)
        if ts.dt > sharp:
            raise ValueError(f"time.dt = {ts.dt:.6g} s exceeds the stable limit {sharp:.6g} s "
                             f"(peridynamics {parts['pd_silling_askari']:.4g} s, contact {contact_limit:.4g} s); "
                             "lower time.dt or set time.force_dt = true")
    return TimeStep(float(ts.dt), limit, parts["pd_silling_askari"], contact_limit,
                    "user, forced" if ts.force_dt else "user")


def peridem_dashpots(scene: Any, system: GrainSystem, cloud: Any, grain_rho: np.ndarray, fixed_grain: np.ndarray,
                     zeta: np.ndarray, laws: Any, contact: ContactModel) -> PeriDEMDashpots:
    """PeriDEM's particle-level dashpots of a scene (``contact.damping = "peridem"``)."""
    K = np.array([bulk_modulus(scene.materials[g.material]) for g in scene.grains])
    K_eff = 2.0 * np.outer(K, K) / np.add.outer(K, K)
    radius = np.array([system.references[k].size for k in system.grain_ref])
    site = np.array([t.translation for t in system.transforms], float).reshape(len(radius), -1)
    wall = np.array([is_body(scene.grains[t]) for t in system.grain_type], bool)
    wall_nodes = np.concatenate(cloud.comm.allgather(cloud.global_index[wall[cloud.grain]]))
    return PeriDEMDashpots(cloud.comm, cloud.grain, cloud.volume, cloud.x, site, system.grain_type, radius,
                           grain_rho, fixed_grain, wall, wall_nodes, zeta, K_eff, laws.table["Rc"], contact)


@dataclass
class Model:
    """What a peridynamic run steps: grains, operators, contact, walls, time step, stepper."""

    system: GrainSystem
    ops: list
    n_bonds: int
    laws: Any
    wall_laws: dict
    walls: WallSet | None
    ts: TimeStep
    stepper: CoupledStepper


def build_model(scene: Any, comm: MPI.Comm, zeta_of=None, log=lambda message: None) -> Model:
    """Grains, bond operators, contact, walls, time step and stepper of a scene (collective).

    ``zeta_of`` maps a contact restitution to the damping ratio; default: calibrated numerically
    for grain-centre damping in 2D (:mod:`perifem.solver.pd_calibration`) unless
    ``contact.zeta_from = "formula"``, Tsuji's formula otherwise.
    """
    system = build_grains(scene, comm)
    cloud = system.cloud
    dim = cloud.dim
    log(f"{system.n_grains} grains, {cloud.n_global} nodes on {comm.size} rank(s)")
    from perifem.solver.model_choice import choose_models

    kinds = choose_models(scene).kinds
    rigid_type = np.array([k == "rigid" and not g.fixed for k, g in zip(kinds, scene.grains)], bool)
    if rigid_type.any():
        log(f"{int(rigid_type[system.grain_type].sum())} grains move as rigid bodies over their nodes "
            "(perifem.solver.rigid_nodes)")
    ops = bond_operators(scene, system, rigid_type)
    n_bonds = sum(op.bonds.n_global for op in ops)
    grain_rho = np.array([scene.materials[scene.grains[t].material].rho for t in system.grain_type])
    nodes = ContactNodes.from_cloud(cloud, grain_rho, system.grain_type)
    mode = damping_mode(scene)
    if zeta_of is None and mode == "centre" and dim == 2 and scene.contact.zeta_from == "calibrated":
        from perifem.solver.pd_calibration import calibrated_zeta_of, calibration_type

        zeta_of = calibrated_zeta_of(scene, comm)
        log("contact: restitution -> damping ratio calibrated by a two-grain collision of "
            f"'{scene.grains[calibration_type(scene)].name}' (perifem.solver.pd_calibration)")
    laws, wall_laws = laws_from_scene(scene) if zeta_of is None else laws_from_scene(scene, zeta_of=zeta_of)
    fixed_grain = fixed_grains(scene, system.grain_type)
    providers = []
    if mode == "peridem":  # particle-level dashpots instead of node-pair ones
        beta = laws.table["zeta"].copy()
        laws = LawTable(laws.n_types, {k: dataclasses.replace(law, zeta=0.0) for k, law in laws.laws.items()})
    if mode == "centre":  # the grain-pair dashpots act on grain masses (see ContactModel)
        _, local = np.unique(cloud.grain, return_inverse=True)
        nodes = dataclasses.replace(nodes, mass=np.bincount(local, weights=nodes.mass)[local])
    kinematic = fixed_grain[cloud.grain]  # infinite mass in the pair dashpots, one grain id for the search
    contact = ContactModel(dataclasses.replace(nodes, grain=body_contact_grain(cloud.grain, fixed_grain),
                                               mass=np.where(kinematic, np.inf, nodes.mass)), laws,
                           damping="node" if mode == "peridem" else mode)
    if mode == "peridem":
        providers.append(peridem_dashpots(scene, system, cloud, grain_rho, fixed_grain, beta, laws, contact))
    walls = WallSet(nodes, [AnalyticWall.from_scene(w) for w in scene.walls], wall_laws, len(scene.grains)) \
        if scene.walls else None
    ts = choose_time_step(scene, ops, contact_time_limit(scene, system, laws, wall_laws))
    log(f"dt = {ts.dt:.4g} s ({ts.source}; stability margin limit/dt = {ts.limit / ts.dt:.3g}; PD limit "
        f"{ts.pd:.4g} s, contact limit {ts.contact:.4g} s); {n_bonds} bonds")
    if ts.dt > ts.limit:
        log(f"warning: time.dt is {ts.dt / ts.limit:.3g} x the estimated stable limit (time.force_dt = true)")
    mass = grain_rho[cloud.grain] * cloud.volume
    body_of_type = {t: k for k, t in enumerate(fixed_types(scene))}
    body = np.array([body_of_type.get(int(t), -1) for t in system.grain_type], np.int64)[cloud.grain]
    stepper = CoupledStepper(cloud, mass, ops, contact, walls, scene.loads.gravity, ts.dt, fixed_grain[cloud.grain],
                             body, providers, rigid_type[system.grain_type])
    velocity = np.array([scene.grains[t].velocity for t in system.grain_type], float).reshape(-1, dim)
    stepper.set_velocity(velocity[cloud.grain])
    vmax = comm.allreduce(float(np.abs(stepper.v).max()) if cloud.n else 0.0, op=MPI.MAX)
    stiff = min(law.Kn for law in laws.laws.values())
    v_admissible = admissible_speed(stiff * float(cloud.volume.max()) ** 2, float(mass.max()),
                                    min(law.Rc for law in laws.laws.values()))
    if vmax > v_admissible:
        log(f"warning: initial speed {vmax:.3g} m/s exceeds what contact stops within Rc/2 "
            f"({v_admissible:.3g} m/s): raise Kn or lower the speed")

    return Model(system, ops, n_bonds, laws, wall_laws, walls, ts, stepper)


def run_scene(scene: Any, out: Path, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, zeta_of=None, resume: bool = False) -> dict:
    """Run a validated scene; returns the summary (also written to ``out/summary.json``).

    Then, with ``[column] duration``, the free-standing-column test from the final packing
    (:mod:`perifem.solver.column`, in ``out/column``; run again in full after a ``resume``).
    See :func:`run_model` for the arguments.
    """
    from perifem.solver.column import run_with_column

    return run_with_column(run_model, scene, Path(out), comm, quiet=quiet, max_steps=max_steps, zeta_of=zeta_of,
                           resume=resume)


def run_model(scene: Any, out: Path, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, zeta_of=None, resume: bool = False) -> dict:
    """Run a validated scene with its model(s); returns the summary (also in ``out/summary.json``).

    ``zeta_of`` maps a contact restitution to the damping ratio (default: Tsuji's formula) for
    peridynamic grains; calibration studies pass their own. ``out/checkpoint.h5`` is written every
    ``output.checkpoint_every`` steps, at the end and on SIGTERM/SIGINT (which end the run
    cleanly); ``resume`` continues from it (same rank count; :mod:`perifem.solver.checkpoint`).
    """
    from perifem.io.xdmf import FieldSeries

    start = time.perf_counter()
    log = run_logger(comm, quiet)
    from perifem.solver.model_choice import choose_models

    scene = with_mesh_bodies(scene)
    choice = choose_models(scene)
    for line in choice.reasons:
        log(line)
    if choice.all_rigid:
        from perifem.solver.rigid_run import run_rigid

        if resume:
            raise ValueError("--resume: checkpoints cover peridynamic runs only, not the rigid model")
        return run_rigid(scene, out, choice, quiet=quiet, max_steps=max_steps, comm=comm)
    model = build_model(scene, comm, zeta_of, log)
    system, ops, n_bonds, ts, stepper = model.system, model.ops, model.n_bonds, model.ts, model.stepper
    cloud, dim = system.cloud, system.cloud.dim
    n_steps = run_length(scene.time, ts.dt, max_steps)
    every = max(1, scene.output.every)
    out = Path(out)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    floor = scene.packing.container[dim - 1]
    history = EnergyHistory()
    bodies = fixed_types(scene)
    wall_history = WallHistory([w.name for w in scene.walls] + [scene.grains[t].name for t in bodies], dim)
    free = ~stepper.fixed
    grain_history = GrainHistory(system.n_grains, dim)
    penetration = PenetrationMonitor()
    watch = SettleWatch(scene.stop.settle_tolerance, scene.stop.settle_window)
    bulk = BulkHistory()
    record = RunRecord(history, wall_history, watch, penetration, grain_history, bulk)
    k0 = read_checkpoint(out / CHECKPOINT, stepper, record, comm) if resume else 0
    if resume:
        log(f"resumed from {out / CHECKPOINT} at step {k0} (t = {stepper.time:.6g} s)")
    else:
        record.h0 = heights(stepper.x[free], cloud.volume[free], floor, comm)
    h0 = record.h0
    if scene.output.png and not resume:
        snapshot(out / "initial.png", stepper.x, cloud.grain, "initial", comm)
    xdmf = out / ("fields.xdmf" if not resume else f"fields_from_step{k0}.xdmf")
    series = FieldSeries(xdmf, system.mesh, cell_tags=system.cell_tags) if scene.output.xdmf else None

    def output() -> float:
        ke, ee = stepper.kinetic_energy(), stepper.elastic_energy()
        history.record(stepper.step_count, stepper.time, ke, ee, sum(op.n_broken for op in ops))
        if series is not None:
            series.write(stepper.time, {"displacement": stepper.x - cloud.x, "velocity": stepper.v,
                                        "damage": stepper.damage(), "grain": cloud.grain.astype(float)})
        if wall_history.names:
            wall_history.record(stepper.step_count, stepper.time, stepper.mean_reactions())
        if grain_history.active:
            grain_history.record(stepper.step_count, stepper.time, *stepper.grain_centres())
        bulk.record(stepper.step_count, stepper.time, heights(stepper.x[free], cloud.volume[free], floor, comm),
                    stepper.max_grain_rigid_energy(), stepper.stats.contacts)
        return ke

    if not resume:
        output()
        record.p0 = stepper.momentum()
    p0, t0, seconds0 = record.p0, time.perf_counter(), record.seconds
    checkpoint_every, signum = scene.output.checkpoint_every, 0

    def checkpoint() -> None:
        record.seconds = seconds0 + time.perf_counter() - start
        write_checkpoint(out / CHECKPOINT, stepper, record, comm)

    with StopSignal() as stop:
        for k in range(k0 + 1, n_steps + 1):
            try:
                stepper.step()
            except FloatingPointError:
                raise non_finite_error("or runaway positions", k, stepper.time, xdmf, history.rows[-1][1]) from None
            penetration.update(stepper.stats.contact, k)
            if k % every == 0 or k == n_steps:
                ke = output()
                settled = watch.update(stepper.time, lambda: bulk.rows[-1][4])
                log(progress(k, n_steps, stepper.time, ke, stepper.stats.contacts, time.perf_counter() - t0))
                if settled:
                    log(watch.message(stepper.time))
                    break
            signum = stop.requested(comm)
            if signum:
                break
            if checkpoint_every and k % checkpoint_every == 0 and k < n_steps:
                checkpoint()
        checkpoint()
    if signum:
        log(f"stopped by {signal.Signals(signum).name} at step {stepper.step_count} (t = {stepper.time:.6g} s); "
            f"checkpoint {out / CHECKPOINT}: continue with --resume")
    log(penetration.report())
    if series is not None:
        series.close()
    if scene.output.png:
        snapshot(out / "final.png", stepper.x, cloud.grain, f"t = {stepper.time:.4g} s", comm)
    history.write_csv(out / "energy.csv", comm)
    wall_history.write_csv(out / "walls.csv", comm)
    grain_history.write_csv(out / "grains.csv", comm)
    bulk.write_csv(out / "bulk.csv", comm)
    n_free = int(np.count_nonzero(~fixed_grains(scene, system.grain_type)))
    measures = {when: packing_measures(scene, system, x, model.laws.max_rc, comm)
                for when, x in (("initial", cloud.x), ("final", stepper.x))}
    placements = write_final_placements(scene, system, stepper.x, out, comm)
    summary = {
        "grains": n_free, "fixed_bodies": system.n_grains - n_free, "nodes": cloud.n_global, "bonds": n_bonds,
        "steps": stepper.step_count,
        "dt": ts.dt, "dt_limit": ts.limit, "dt_limit_source": ts.source,
        "seconds": seconds0 + time.perf_counter() - start, "simulated_time": stepper.time,
        "kinetic_energy_initial": history.rows[0][2], "kinetic_energy_final": stepper.kinetic_energy(),
        "elastic_energy_final": stepper.elastic_energy(), "momentum_initial": p0.tolist(),
        "momentum_final": stepper.momentum().tolist(),
        **bulk_summary(scene, stepper.x[free], cloud.volume[free], h0, comm),
        **({f"{k}{'' if when == 'final' else '_initial'}": v for when, m in measures.items() for k, v in m.items()}
           if measures["final"] is not None else {}),
        "settled": watch.settled, "model": "mixed" if "rigid" in choice.kinds else "peridynamic",
        "model_reason": "; ".join(choice.reasons),
        "broken_bonds": sum(op.n_broken for op in ops),
        "max_grain_rigid_energy_final": stepper.max_grain_rigid_energy(),
        "wall_names": wall_history.names,
        "wall_reactions": np.reshape(wall_history.rows[-1][2:], (-1, dim)).tolist() if wall_history.rows else [],
        "deepest_penetration_ratio": penetration.worst_ratio, "penetration_ok": penetration.ok,
        "energy_history": str(out / "energy.csv"), "xdmf": str(xdmf) if series else None,
        "final_placements": [str(p) for p in placements], "checkpoint": str(out / CHECKPOINT),
        "resumed_from_step": k0 if resume else None,
        "interrupted": signal.Signals(signum).name if signum else None,
        "png": [str(out / "initial.png"), str(out / "final.png")] if scene.output.png else [],
        "provenance": provenance(scene, comm),
    }
    if comm.rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log(f"wrote {out / 'summary.json'}, {out / 'fields.xdmf'}, energy.csv, initial.png, final.png")
    return summary


def _main(args: argparse.Namespace) -> int:
    from perifem.scene.load import load_scene

    scene = load_scene(args.scene)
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
    p.add_argument("--max-steps", type=int, help="stop after this many steps at the latest")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.h5 (written every output.checkpoint_every steps, at "
                   "the end and on SIGTERM/SIGINT; same rank count)")
    p.set_defaults(func=_main)
