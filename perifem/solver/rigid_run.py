r"""``perifem run`` for rigid grains: same scene, same contact nodes and law, no bonds.

Each grain is a :class:`perifem.rigid.RigidSystem` body: exact mass, centroid and inertia of its
type's reference mesh with the type's density, placed by the grain's transform, with the type's
initial velocity (and held at rest when the type is ``fixed``). Its contact nodes are the
boundary nodes of the :class:`~perifem.solver.build.GrainSystem` cloud (global ids = the cloud's
global indices, volumes and masses as in the peridynamic run), so :class:`ContactModel` (with its
MPI halo: grains are whole per rank, each rank integrates its own) and the analytic
:class:`WallSet` see exactly what they see in a peridynamic run.

Restitution -> damping ratio: the calibration pre-pass (:mod:`perifem.solver.calibration`),
which gives a pair of rigid grains the same law whether or not other kinds of grains share the
scene.

Time step: :func:`perifem.contact.timestep.rigid_contact_time_step` for every pair of reference
meshes and every (wall, type): pair stiffness Kn V_a V_b of the largest nodal volumes, the most
simultaneous springs :func:`max_partners`, the effective mass 1/m + (r x n)^2/I at the farthest
boundary node of each free body (fixed grains and walls: infinite mass), with the node dashpot;
times ``time.safety_factor``; with ``time.adaptive`` the step follows the grains' contacts
instead (:mod:`perifem.solver.adaptive_step`). A user ``time.dt`` above the limit is refused unless
``time.force_dt``. Force-controlled lids move after each step's force evaluation. The bound is a
worst case (all the springs at the farthest node of both grains; the node dashpots bring it to
0.6 of the undamped limit): in a settled pile of 12 crosses the largest linearized contact
frequency is 3.4 times lower, and the pile settles at up to 8 times the default step (4 times
the limit), never settles at 12 and blows up at 16 (``experiments/validation/rigid_dt_stability.py``).

Cost per step: the bodies move their contact nodes only (the boundary nodes; interior mesh nodes
are placed for outputs only), :class:`RigidForces` adds the grain contact and wall forces into
one buffer allocated once, and the bodies take the resultants (:class:`RigidSystem`). The
contact statistics are not reduced over ranks per step (the Verlet rebuild test and the walls'
reactions are the only per-step collectives); energies, contact counts, the settle test and the
finiteness check run at output intervals.

Outputs are those of :func:`perifem.solver.run.run_scene` (same summary keys, energy.csv,
PNGs, XDMF of all mesh nodes moved rigidly, x = c + Q(t) Q(0)^T (X - c(0))), plus ``"model":
"rigid"``, ``"model_reason"``, ``"contact_zeta"`` and, for up to ``solver.grain_history_limit``
grains, ``"grain_velocity_final"`` (centre velocities by global grain id). The "elastic" energy
is that of the contact springs (rigid grains store none).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes, ContactStats, LawTable
from perifem.contact.timestep import PenetrationMonitor
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.pd.history import EnergyHistory
from perifem.rigid import RigidBody, RigidSystem, matrix_to_quaternion
from perifem.rigid.body import body_from_mesh
from perifem.io.xdmf import FieldSeries
from perifem.solver.adaptive_step import AdaptiveStep
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.calibration import contact_laws, named_zetas
from perifem.solver.model_choice import ModelChoice, expected_impact_speed
from perifem.solver.packing_measures import packing_measures, write_final_placements
from perifem.solver.bodies import fixed_grains
from perifem.solver.rigid_surface import SampledSurfaces
from perifem.solver.report import (BulkHistory, GrainHistory, SettleWatch, WallHistory, bulk_summary, heights,
                                   non_finite_error, progress, provenance, run_length, run_logger, snapshot)
from perifem.solver.time_step import check_before_calibration, check_run_length, choose_time_step, rigid_time_step

__all__ = ["run_rigid", "build_rigid", "RigidModel", "RigidForces", "RigidGrains"]

class RigidGrains:
    """The grains of this rank as rigid bodies carrying the cloud's boundary nodes.

    Attributes
    ----------
    rigid : RigidSystem
        Bodies in the order of ``grain`` (global grain ids owned here, sorted).
    nodes : ContactNodes
        The boundary nodes (the rigid system's nodes).
    """

    def __init__(self, scene: Any, system: GrainSystem, dt: float, comm: MPI.Comm,
                 surfaces: SampledSurfaces | None = None) -> None:
        cloud = system.cloud
        self.cloud, self.comm, self.dim = cloud, comm, cloud.dim
        dim = self.dim
        self.grain = np.unique(cloud.grain)
        if len(self.grain) == 0:
            raise ValueError(f"rank {comm.rank} holds no grain: run with at most {system.n_grains} ranks")
        grains = scene.grains
        rho_t = np.array([scene.materials[g.material].rho for g in grains])
        ref_bodies = [body_from_mesh(ref.points, ref.cells, rho_t[t])
                      for ref, t in zip(system.references, system.reference_type)]
        types = system.grain_type[self.grain]
        bodies: list[RigidBody] = [ref_bodies[system.grain_ref[g]] for g in self.grain]
        R = np.array([system.transforms[g].rotation for g in self.grain])
        shift = np.array([system.transforms[g].translation for g in self.grain])
        centroid = np.array([b.centroid for b in bodies])
        position = np.einsum("nij,nj->ni", R, centroid) + shift
        orientation = np.arctan2(R[:, 1, 0], R[:, 0, 0]) if dim == 2 else \
            np.array([matrix_to_quaternion(r) for r in R])
        velocity = np.array([grains[t].velocity for t in types], float).reshape(-1, dim)
        fixed = np.array([grains[t].fixed for t in types], bool)
        self.node_index = np.flatnonzero(cloud.boundary)
        nb = np.searchsorted(self.grain, cloud.grain[self.node_index])
        node_ref = np.einsum("nji,nj->ni", R[nb], cloud.x[self.node_index] - shift[nb])
        vol, gid = cloud.volume[self.node_index], cloud.global_index[self.node_index]
        if surfaces is not None:  # contact.surface = "sampled"
            nb, node_ref, vol, gid = surfaces.nodes(self.grain, cloud.n_global)
        self.node_body = nb
        self.rigid = RigidSystem(bodies, nb, node_ref, position, orientation, velocity=velocity,
                                 gravity=scene.loads.gravity, dt=dt, fixed=fixed)
        self.nodes = ContactNodes(comm, vol, rho_t[types[nb]] * vol, self.grain[nb], types[nb], gid,
                                  np.ones(len(nb), bool))
        # every mesh node, for outputs: offsets from the centroid in the space frame at t = 0
        self.all_body = np.searchsorted(self.grain, cloud.grain)
        self.arm0 = cloud.x - position[self.all_body]
        self.q0 = self.rigid.rotation()

    def node_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of every owned mesh node (n, dim)."""
        s, b = self.rigid, self.all_body
        turn = np.einsum("bij,bkj->bik", s.rotation(), self.q0)
        arm = np.einsum("nij,nj->ni", turn[b], self.arm0)
        w = s.angular_velocity()[b]
        spin = w[:, None] * np.column_stack([-arm[:, 1], arm[:, 0]]) if self.dim == 2 else np.cross(w, arm)
        return s.x[b] + arm, s.v[b] + spin

    def grain_energy(self) -> np.ndarray:
        """Rigid-body kinetic energy (J) of each local grain."""
        s = self.rigid
        e = 0.5 * s.mass * (s.v**2).sum(axis=1)
        if self.dim == 2:
            return e + 0.5 * s.inertia * s.omega**2
        return e + 0.5 * (s.pi**2 / s.inertia).sum(axis=1)

    def max_grain_energy(self) -> float:
        """Largest per-grain rigid-body kinetic energy over all ranks (J)."""
        return self.comm.allreduce(float(self.grain_energy().max()), op=MPI.MAX)

    def kinetic_energy(self) -> float:
        """Total kinetic energy over all ranks (J)."""
        return self.comm.allreduce(self.rigid.kinetic_energy(), op=MPI.SUM)

    def momentum(self) -> np.ndarray:
        """Total linear momentum over all ranks (kg m/s)."""
        return self.comm.allreduce(self.rigid.momentum(), op=MPI.SUM)

    def finite(self) -> bool:
        """Whether every body state is finite on every rank."""
        s = self.rigid
        state = [s.x, s.v] + ([s.theta, s.omega] if self.dim == 2 else [s.q, s.pi])
        return bool(self.comm.allreduce(all(np.isfinite(a).all() for a in state), op=MPI.LAND))

    def centres(self, n_grains: int) -> tuple[np.ndarray, np.ndarray]:
        """Centre positions (m) and velocities (m/s), (n_grains, dim) each by global grain id, on
        every rank (collective)."""
        xv = np.zeros((2, n_grains, self.dim))
        xv[0, self.grain], xv[1, self.grain] = self.rigid.x, self.rigid.v
        xv = self.comm.allreduce(xv, op=MPI.SUM)
        return xv[0], xv[1]


class RigidForces:
    """The nodal force callback of a rigid run: grain contact and walls added into one buffer.

    The contact statistics of each evaluation stay local to the rank (no reduction per step):
    :meth:`global_stats` reduces the last one at output time, :meth:`global_monitor` the
    penetration record at the end. Walls reduce their reactions every evaluation (force-driven
    lids need them).
    """

    def __init__(self, rigid: RigidSystem, nodes: ContactNodes, laws: LawTable, scene: Any,
                 wall_laws: dict) -> None:
        self.rigid, self.comm = rigid, nodes.comm
        self.contact = ContactModel(nodes, laws, reduce_stats=False)
        self.walls = WallSet(nodes, [AnalyticWall.from_scene(w) for w in scene.walls], wall_laws,
                             len(scene.grains)) if scene.walls else None
        self.monitor = PenetrationMonitor()
        dim = rigid.dim
        self.stats = ContactStats()
        self.reactions = np.zeros((len(scene.walls), dim))
        self._f = np.zeros((nodes.n, dim))

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        f = self._f
        f.fill(0.0)
        self.stats = self.contact.forces(x, v, f)
        self.monitor.update(self.stats, self.rigid.steps)
        if self.walls is not None:
            self.reactions = self.walls.forces(x, v, t, f)
        return f

    def global_stats(self) -> tuple[float, float]:
        """Active pairs and the elastic energy of the contact and wall springs (J) of the last
        evaluation, over all ranks (collective)."""
        st = self.stats.reduce(self.comm)
        return st.n_active, st.energy + (self.walls.energy if self.walls is not None else 0.0)

    def global_monitor(self) -> PenetrationMonitor:
        """The penetration record over all ranks (collective): deepest ratio and overlap over
        ranks; ``violations`` is the most evaluations below the limit on one rank."""
        m, comm = self.monitor, self.comm
        if comm.size == 1:
            return m
        ratio, rank = comm.allreduce((m.worst_ratio, comm.rank), op=MPI.MIN)
        return PenetrationMonitor(m.limit, ratio, comm.allreduce(m.worst_overlap, op=MPI.MAX),
                                  comm.bcast(m.worst_step, root=rank), comm.allreduce(m.violations, op=MPI.MAX))


@dataclass
class RigidModel:
    """A rigid run ready to step.

    Attributes
    ----------
    system : GrainSystem
        The built grains (meshes, cloud).
    grains : RigidGrains
        The bodies of this rank.
    forces : RigidForces
        The force callback set on ``grains.rigid``.
    dt, limit : float
        Time step and the rigid contact stability limit (s).
    v_admissible : float
        Smallest admissible approach speed (m/s).
    zetas : dict
        Damping ratio of each contact pair by name.
    laws, wall_laws : LawTable, dict
        The calibrated contact laws of grain-type pairs and of (wall, type) pairs.
    adaptive : AdaptiveStep or None
        With ``time.adaptive``: the force callback that sets each next step.
    """

    system: GrainSystem
    grains: RigidGrains
    forces: RigidForces
    dt: float
    limit: float
    v_admissible: float
    zetas: dict
    laws: LawTable
    wall_laws: dict
    adaptive: AdaptiveStep | None = None


def build_rigid(scene: Any, comm: MPI.Comm = MPI.COMM_WORLD, log=None, max_steps: int | None = None) -> RigidModel:
    """Build the rigid model of a validated, all-rigid scene: grains, calibrated laws, time step
    (:mod:`perifem.solver.time_step`; a run above ``time.max_steps`` or a contact too soft for the
    weight is refused before the calibration), bodies and force callback."""
    log = log or (lambda line: None)
    system = build_grains(scene, comm)
    cloud = system.cloud
    dim = cloud.dim
    log(f"rigid model: {system.n_grains} grains, {cloud.n_global} nodes "
        f"({comm.allreduce(int(cloud.boundary.sum()), op=MPI.SUM)} contact nodes) on {comm.size} rank(s)")
    rc = check_before_calibration(scene, system, math.inf,
                                  lambda laws, walls: rigid_time_step(scene, system, laws, walls)[0], max_steps, log,
                                  "rigid contact")
    laws, wall_laws = contact_laws(scene, system, comm, ("rigid",) * len(scene.grains), "node", log)
    zetas = named_zetas(scene, laws, wall_laws)
    log("contact damping ratio per pair: " + ", ".join(f"{k} {z:.4g}" for k, z in zetas.items()))
    limit, v_admissible = rigid_time_step(scene, system, laws, wall_laws)
    v_expected = max(expected_impact_speed(scene, t) for t in range(len(scene.grains)))
    if v_expected > v_admissible:
        log(f"warning: expected impact speed {v_expected:.3g} m/s exceeds what contact stops within Rc/2 "
            f"({v_admissible:.3g} m/s): raise Kn or lower the speed")
    ts = choose_time_step(scene, math.inf, limit, rc, "rigid contact")
    check_run_length(scene, ts.dt, max_steps)
    dt = ts.dt
    log(f"dt = {dt:.4g} s ({ts.source}; rigid contact limit {limit:.4g} s)")
    surfaces = SampledSurfaces(scene, system, laws) if scene.contact.surface == "sampled" else None
    grains = RigidGrains(scene, system, dt, comm, surfaces)
    forces = RigidForces(grains.rigid, grains.nodes, laws, scene, wall_laws)
    adaptive = AdaptiveStep(scene, grains.rigid, forces, rc) if scene.time.adaptive else None
    grains.rigid.set_force_fn(adaptive or forces)
    if adaptive is not None:
        log(f"time.adaptive: dt re-estimated at each contact-list rebuild, first {grains.rigid.dt:.4g} s "
            f"(safety {adaptive.safety:g}, static cap {adaptive.cap:.4g} s)")
    return RigidModel(system, grains, forces, dt, limit, v_admissible, zetas, laws, wall_laws, adaptive)


def run_rigid(scene: Any, out: Path, choice: ModelChoice, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD) -> dict:
    """Run a validated scene whose grain types are all rigid; returns the summary (also
    written to ``out/summary.json``)."""
    start = time.perf_counter()
    log = run_logger(comm, quiet)
    model = build_rigid(scene, comm, log, max_steps)
    system, grains, forces, dt, limit, zetas = (model.system, model.grains, model.forces, model.dt, model.limit,
                                                model.zetas)
    cloud, walls = system.cloud, model.forces.walls
    dim = cloud.dim
    adaptive = model.adaptive
    n_steps = run_length(scene.time, dt, max_steps) if adaptive is None else adaptive.step_budget(max_steps, scene.time)
    every = max(1, scene.output.every)
    out = Path(out)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    floor = scene.packing.container[dim - 1]
    free = ~fixed_grains(scene, system.grain_type)[cloud.grain]  # fixed grains: not part of the packing
    x_all, _ = grains.node_positions()
    h0 = heights(x_all[free], cloud.volume[free], floor, comm)
    if scene.output.png:
        snapshot(out / "initial.png", x_all, cloud.grain, "initial", comm)
    series = FieldSeries(out / "fields.xdmf", system.mesh, cell_tags=system.cell_tags) if scene.output.xdmf else None
    history = EnergyHistory()
    zeros = np.zeros(cloud.n)
    wall_history = WallHistory([w.name for w in scene.walls], dim)
    grain_history = GrainHistory(system.n_grains, dim, scene.solver.grain_history_limit)
    bulk = BulkHistory()
    contacts = 0

    def output() -> float:
        nonlocal contacts
        ke = grains.kinetic_energy()
        contacts, elastic = forces.global_stats()
        t, step = grains.rigid.t, grains.rigid.steps
        history.record(step, t, ke, elastic, 0)
        x, v = grains.node_positions()
        if series is not None:
            series.write(t, {"displacement": x - cloud.x, "velocity": v, "damage": zeros,
                             "grain": cloud.grain.astype(float)})
        if walls is not None:
            wall_history.record(step, t, walls.reactions)
        if grain_history.active:
            grain_history.record(step, t, *grains.centres(system.n_grains))
        bulk.record(step, t, heights(x[free], cloud.volume[free], floor, comm), grains.max_grain_energy(), contacts)
        return ke

    output()
    p0 = grains.momentum()
    watch, t0 = SettleWatch(scene.stop.settle_tolerance, scene.stop.settle_window), time.perf_counter()
    for k in range(1, n_steps + 1):
        grains.rigid.step()
        if walls is not None:
            walls.advance(grains.rigid.last_dt)
        last = k == n_steps or (adaptive is not None and adaptive.finished())
        if k % every == 0 or last:
            if not grains.finite():
                raise non_finite_error("rigid-body state", k, grains.rigid.t, out / "fields.xdmf", history.rows[-1][1])
            ke = output()
            settled = watch.update(grains.rigid.t, grains.max_grain_energy)
            log(progress(k, n_steps, grains.rigid.t, ke, contacts, time.perf_counter() - t0))
            if settled:
                log(watch.message(grains.rigid.t))
                break
        if last:
            break
    if series is not None:
        series.close()
    monitor = forces.global_monitor()
    log(monitor.report())
    x_all, _ = grains.node_positions()
    if scene.output.png:
        snapshot(out / "final.png", x_all, cloud.grain, f"t = {grains.rigid.t:.4g} s", comm)
    history.write_csv(out / "energy.csv", comm)
    wall_history.write_csv(out / "walls.csv", comm)
    grain_history.write_csv(out / "grains.csv", comm)
    bulk.write_csv(out / "bulk.csv", comm)
    n_free = int(np.count_nonzero(~fixed_grains(scene, system.grain_type)))
    measures = {when: packing_measures(scene, system, x, model.laws.max_rc, comm)
                for when, x in (("initial", cloud.x), ("final", x_all))}
    placements = write_final_placements(scene, system, x_all, out, comm)
    summary = {
        "grains": n_free, "fixed_bodies": system.n_grains - n_free, "nodes": cloud.n_global, "bonds": 0,
        "steps": grains.rigid.steps,
        "dt": dt, "dt_limit": limit, "dt_limit_source": "rigid contact",
        "seconds": time.perf_counter() - start, "simulated_time": grains.rigid.t,
        "kinetic_energy_initial": history.rows[0][2], "kinetic_energy_final": grains.kinetic_energy(),
        "elastic_energy_final": history.rows[-1][3], "momentum_initial": p0.tolist(),
        "momentum_final": grains.momentum().tolist(),
        **bulk_summary(scene, x_all[free], cloud.volume[free], h0, comm),
        **({f"{k}{'' if when == 'final' else '_initial'}": v for when, m in measures.items() for k, v in m.items()}
           if measures["final"] is not None else {}),
        "final_placements": [str(p) for p in placements],
        "settled": watch.settled, "model": "rigid", "model_reason": "; ".join(choice.reasons), "broken_bonds": 0,
        "max_grain_rigid_energy_final": grains.max_grain_energy(),
        "wall_names": wall_history.names,
        "wall_reactions": np.reshape(wall_history.rows[-1][2:], (-1, dim)).tolist() if wall_history.rows else [],
        "energy_history": str(out / "energy.csv"), "xdmf": str(out / "fields.xdmf") if series else None,
        "png": [str(out / "initial.png"), str(out / "final.png")] if scene.output.png else [],
        "provenance": provenance(scene, comm),
        "contact_zeta": zetas,
        "deepest_penetration_ratio": monitor.worst_ratio, "penetration_ok": monitor.ok,
        "checkpoint": None, "resumed_from_step": None, "interrupted": None,
        "grain_velocity_final": grains.centres(system.n_grains)[1].tolist()
        if system.n_grains <= scene.solver.grain_history_limit else None,
        **(adaptive.summary() if adaptive is not None else {"dt_adaptive": False}),
    }
    if comm.rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log(f"wrote {out / 'summary.json'}, energy.csv" + (", fields.xdmf" if series else "")
            + "".join(f", {Path(p).name}" for p in summary["png"]))
    return summary
