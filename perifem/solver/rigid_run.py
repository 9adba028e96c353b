r"""``perifem run`` for rigid grains: same scene, same contact nodes and law, no bonds.

Each grain is a :class:`perifem.rigid.RigidSystem` body: exact mass, centroid and inertia of its
type's reference mesh with the type's density, placed by the grain's transform, with the type's
initial velocity (and held at rest when the type is ``fixed``). Its contact nodes are the
boundary nodes of the :class:`~perifem.solver.build.GrainSystem` cloud (global ids = the cloud's
global indices, volumes and masses as in the peridynamic run), so :class:`ContactModel` (with its
MPI halo: grains are whole per rank, each rank integrates its own) and the analytic
:class:`WallSet` see exactly what they see in a peridynamic run.

Restitution -> damping ratio: a node-pair dashpot on rigid grains acts on the grain's mass
through the rigid constraint, so Tsuji's zeta gives far too little damping (e = 0.5 needs zeta
~3.7 on 1 mm disks, Tsuji says 0.22). With ``restitution_map = "calibrated"`` (default) every
grain-type pair gets :func:`perifem.contact.calibrate.calibrate_zeta` on the two-grain head-on
collision of the lighter type's template with the pair's law, at the scene's expected impact
speed (:func:`perifem.solver.model_choice.expected_impact_speed`, 1 m/s when nothing moves);
results are cached per (mesh, density, law, target, speed) in the process and computed on rank 0.
A wall gets the calibrated zeta of its grain type against itself: with the wall as the mirror
node (infinite mass) the pair damping is sqrt(2) larger and the effective mass twice, so the
grain-level damping ratio is the same. 3D (no 3D calibration yet) and ``"tsuji"`` use Tsuji's
value.

Time step: :func:`perifem.contact.timestep.rigid_contact_time_step` for every pair of reference
meshes and every (wall, type): pair stiffness Kn V_a V_b of the largest nodal volumes, the most
simultaneous springs :func:`max_partners`, the effective mass 1/m + (r x n)^2/I at the farthest
boundary node of each free body (fixed grains and walls: infinite mass), with the node dashpot;
times ``time.safety_factor``. A user ``time.dt`` above the limit is refused unless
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
"rigid"``, ``"model_reason"``, ``"contact_zeta"`` and, for up to 100 grains,
``"grain_velocity_final"`` (centre velocities by global grain id). The "elastic" energy is that
of the contact springs (rigid grains store none).
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes, ContactStats, LawTable
from perifem.contact.law import laws_from_scene
from perifem.contact.timestep import PenetrationMonitor, admissible_speed, max_partners, rigid_contact_time_step
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.pd.history import EnergyHistory
from perifem.rigid import GrainTemplate, RigidBody, RigidSystem, matrix_to_quaternion
from perifem.rigid.body import body_from_mesh, boundary_mask, lumped_volumes
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.collective import on_root
from perifem.solver.model_choice import ModelChoice, expected_impact_speed
from perifem.solver.packing_measures import packing_measures, write_final_placements
from perifem.solver.report import (SettleWatch, WallHistory, bulk_summary, heights, non_finite_error, progress,
                                   provenance, run_length, run_logger, snapshot)

__all__ = ["run_rigid", "build_rigid", "RigidModel", "RigidForces", "calibrated_laws", "rigid_time_step", "RigidGrains"]

_ZETA_CACHE: dict[tuple, float] = {}


def _mesh_key(points: np.ndarray, cells: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(points).tobytes() + np.ascontiguousarray(cells).tobytes()).hexdigest()


def _calibrated_zeta(ref: Any, rho: float, law: Any, target: float, speed: float) -> float:
    """calibrate_zeta on the head-on collision of two copies of ``ref``, cached in the process."""
    from perifem.contact.calibrate import calibrate_zeta

    if target >= 1.0:
        return 0.0
    key = (_mesh_key(ref.points, ref.cells), rho, law.Kn, law.Rc, law.kt_ratio, target, round(speed, 12))
    if key not in _ZETA_CACHE:
        template = GrainTemplate.from_mesh(ref.points, ref.cells, rho)
        _ZETA_CACHE[key] = calibrate_zeta(target, template, replace(law, zeta=0.0, mu=0.0), speed)[0]
    return _ZETA_CACHE[key]


def calibrated_laws(scene: Any, system: GrainSystem, comm: MPI.Comm, restitution_map: str = "calibrated"
                    ) -> tuple[LawTable, dict, dict[str, float]]:
    """Contact laws of the scene with zeta from the restitution (see the module docstring).

    Returns the grain-pair table, the (wall, type) laws and the zeta of each pair by name
    (``"a-b"``), identical on every rank (computed on rank 0).
    """
    if restitution_map not in ("calibrated", "tsuji"):
        raise ValueError(f"restitution_map = {restitution_map!r}: use 'calibrated' or 'tsuji'")
    laws, wall_laws = laws_from_scene(scene)
    grains, dim = scene.grains, scene.packing.dim

    def calibrate() -> dict:
        first_ref: dict[int, Any] = {}
        for ref, t in zip(system.references, system.reference_type):
            first_ref.setdefault(int(t), ref)
        rho = [scene.materials[g.material].rho for g in grains]
        mass = {t: rho[t] * first_ref[t].measure() for t in first_ref}
        speed = {t: expected_impact_speed(scene, t) or 1.0 for t in range(len(grains))}
        zetas = {}
        for (a, b), law in laws.laws.items():
            if a not in first_ref or b not in first_ref:
                continue
            t = a if mass[a] <= mass[b] else b
            target = scene.contact.law(grains[a].name, grains[b].name).restitution
            zetas[(a, b)] = _calibrated_zeta(first_ref[t], rho[t], law, target, max(speed[a], speed[b]))
        for (w, t), law in wall_laws.items():
            if t in first_ref:
                target = scene.contact.law(grains[t].name, scene.walls[w].name).restitution
                zetas[("wall", w, t)] = _calibrated_zeta(first_ref[t], rho[t], law, target, speed[t])
        return zetas

    zetas = on_root(comm, calibrate) if restitution_map == "calibrated" and dim == 2 else {}
    pairs = {k: replace(law, zeta=zetas.get(k, law.zeta)) for k, law in laws.laws.items()}
    walls = {(w, t): replace(law, zeta=zetas.get(("wall", w, t), law.zeta)) for (w, t), law in wall_laws.items()}
    named = {f"{grains[a].name}-{grains[b].name}": law.zeta for (a, b), law in pairs.items()}
    named.update({f"{grains[t].name}-{scene.walls[w].name}": law.zeta for (w, t), law in walls.items()})
    return LawTable(len(grains), pairs), walls, named


def rigid_time_step(scene: Any, system: GrainSystem, laws: LawTable, wall_laws: dict) -> tuple[float, float]:
    """Contact stable step (s) of rigid grains over every pair of reference meshes and walls, and
    the smallest admissible approach speed (m/s, :func:`admissible_speed` with the translational
    reduced mass of the two grains, or the grain's against a wall or fixed grain)."""
    grains = scene.grains
    info = []
    for k, ref in enumerate(system.references):
        t = int(system.reference_type[k])
        rho = scene.materials[grains[t].material].rho
        body = body_from_mesh(ref.points, ref.cells, rho)
        mask = boundary_mask(ref.cells, len(ref.points))
        pts = ref.points[mask]
        vmax = float(lumped_volumes(ref.points, ref.cells)[mask].max())
        lever = float(np.linalg.norm(pts - body.centroid, axis=1).max())
        info.append((t, body, pts, vmax, rho * vmax, lever, bool(grains[t].fixed)))
    limit, speed = math.inf, math.inf
    for ta, ba, pa, va, ma, la, fa in info:
        for tb, bb, pb, vb, mb, lb, fb in info:
            if fa and fb:
                continue
            law = laws.laws.get((min(ta, tb), max(ta, tb)))
            bodies = [b for b, fixed in ((ba, fa), (bb, fb)) if not fixed]
            partners = max(max_partners(pa, law.Rc), max_partners(pb, law.Rc))
            limit = min(limit, rigid_contact_time_step(law.Kn * va * vb, partners, bodies, max(la, lb), law.zeta,
                                                       ma * mb / (ma + mb)))
            m_red = 1.0 / sum(1.0 / b.mass for b in bodies)
            speed = min(speed, admissible_speed(partners * law.Kn * va * vb, m_red, law.Rc))
        for (w, t), law in wall_laws.items():
            if t == ta and not fa:
                partners = max_partners(pa, law.Rc)
                limit = min(limit, rigid_contact_time_step(law.Kn * va * va, partners, [ba], la, law.zeta, ma))
                speed = min(speed, admissible_speed(partners * law.Kn * va * va, ba.mass, law.Rc))
    return limit, speed


class RigidGrains:
    """The grains of this rank as rigid bodies carrying the cloud's boundary nodes.

    Attributes
    ----------
    rigid : RigidSystem
        Bodies in the order of ``grain`` (global grain ids owned here, sorted).
    nodes : ContactNodes
        The boundary nodes (the rigid system's nodes).
    """

    def __init__(self, scene: Any, system: GrainSystem, dt: float, comm: MPI.Comm) -> None:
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
        self.node_body = np.searchsorted(self.grain, cloud.grain[self.node_index])
        nb = self.node_body
        node_ref = np.einsum("nji,nj->ni", R[nb], cloud.x[self.node_index] - shift[nb])
        self.rigid = RigidSystem(bodies, nb, node_ref, position, orientation, velocity=velocity,
                                 gravity=scene.loads.gravity, dt=dt, fixed=fixed)
        vol = cloud.volume[self.node_index]
        self.nodes = ContactNodes(comm, vol, rho_t[types[nb]] * vol, cloud.grain[self.node_index], types[nb],
                                  cloud.global_index[self.node_index], np.ones(len(nb), bool))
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

    def velocities(self, n_grains: int) -> np.ndarray:
        """Centre velocities (n_grains, dim) by global grain id, on every rank."""
        v = np.zeros((n_grains, self.dim))
        v[self.grain] = self.rigid.v
        return self.comm.allreduce(v, op=MPI.SUM)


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


def build_rigid(scene: Any, comm: MPI.Comm = MPI.COMM_WORLD, restitution_map: str = "calibrated",
                log=None) -> RigidModel:
    """Build the rigid model of a validated, all-rigid scene: grains, calibrated laws, time step
    (the scene's ``time.dt`` is checked against the limit), bodies and force callback."""
    log = log or (lambda line: None)
    system = build_grains(scene, comm)
    cloud = system.cloud
    dim = cloud.dim
    log(f"rigid model: {system.n_grains} grains, {cloud.n_global} nodes "
        f"({comm.allreduce(int(cloud.boundary.sum()), op=MPI.SUM)} contact nodes) on {comm.size} rank(s)")
    laws, wall_laws, zetas = calibrated_laws(scene, system, comm, restitution_map)
    log("contact damping ratio per pair (" + ("calibrated restitution" if restitution_map == "calibrated"
                                               and dim == 2 else "Tsuji") + "): "
        + ", ".join(f"{k} {z:.4g}" for k, z in zetas.items()))
    limit, v_admissible = rigid_time_step(scene, system, laws, wall_laws)
    v_expected = max(expected_impact_speed(scene, t) for t in range(len(scene.grains)))
    if v_expected > v_admissible:
        log(f"warning: expected impact speed {v_expected:.3g} m/s exceeds what contact stops within Rc/2 "
            f"({v_admissible:.3g} m/s): raise Kn or lower the speed")
    ts = scene.time
    if ts.dt is None:
        dt, source = ts.safety_factor * limit, "rigid contact"
    else:
        if ts.dt > limit and not ts.force_dt:
            raise ValueError(f"time.dt = {ts.dt:.6g} s exceeds the stable limit {limit:.6g} s (rigid contact); "
                             "lower time.dt or set time.force_dt = true")
        dt, source = float(ts.dt), "user"
    log(f"dt = {dt:.4g} s (rigid contact limit {limit:.4g} s; {'given' if source == 'user' else 'safety factor'})")
    grains = RigidGrains(scene, system, dt, comm)
    forces = RigidForces(grains.rigid, grains.nodes, laws, scene, wall_laws)
    grains.rigid.set_force_fn(forces)
    return RigidModel(system, grains, forces, dt, limit, v_admissible, zetas, laws, wall_laws)


def run_rigid(scene: Any, out: Path, choice: ModelChoice, quiet: bool = False, max_steps: int | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD, restitution_map: str = "calibrated") -> dict:
    """Run a validated scene whose grain types are all rigid; returns the summary (also
    written to ``out/summary.json``). ``restitution_map``: ``"calibrated"`` or ``"tsuji"``."""
    from perifem.io.xdmf import FieldSeries

    start = time.perf_counter()
    log = run_logger(comm, quiet)
    model = build_rigid(scene, comm, restitution_map, log)
    system, grains, forces, dt, limit, zetas = (model.system, model.grains, model.forces, model.dt, model.limit,
                                                model.zetas)
    cloud, walls = system.cloud, model.forces.walls
    dim = cloud.dim
    n_steps = run_length(scene.time, dt, max_steps)
    every = max(1, scene.output.every)
    out = Path(out)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    floor = scene.packing.container[dim - 1]
    x_all, _ = grains.node_positions()
    h0 = heights(x_all, cloud.volume, floor, comm)
    if scene.output.png:
        snapshot(out / "initial.png", x_all, cloud.grain, "initial", comm)
    series = FieldSeries(out / "fields.xdmf", system.mesh, cell_tags=system.cell_tags) if scene.output.xdmf else None
    history = EnergyHistory()
    zeros = np.zeros(cloud.n)
    wall_history = WallHistory([w.name for w in scene.walls], dim)
    contacts = 0

    def output() -> float:
        nonlocal contacts
        ke = grains.kinetic_energy()
        contacts, elastic = forces.global_stats()
        history.record(grains.rigid.steps, grains.rigid.t, ke, elastic, 0)
        if series is not None:
            x, v = grains.node_positions()
            series.write(grains.rigid.t, {"displacement": x - cloud.x, "velocity": v, "damage": zeros,
                                          "grain": cloud.grain.astype(float)})
        if walls is not None:
            wall_history.record(grains.rigid.steps, grains.rigid.t, walls.reactions)
        return ke

    output()
    p0 = grains.momentum()
    watch, t0 = SettleWatch(scene.stop.settle_tolerance, scene.stop.settle_window), time.perf_counter()
    for k in range(1, n_steps + 1):
        grains.rigid.step()
        if walls is not None:
            walls.advance(dt)
        if k % every == 0 or k == n_steps:
            if not grains.finite():
                raise non_finite_error("rigid-body state", k, grains.rigid.t, out / "fields.xdmf", history.rows[-1][1])
            ke = output()
            settled = watch.update(grains.rigid.t, grains.max_grain_energy)
            log(progress(k, n_steps, grains.rigid.t, ke, contacts, time.perf_counter() - t0))
            if settled:
                log(watch.message(grains.rigid.t))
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
    measures = {when: packing_measures(scene, system, x, model.laws.max_rc, comm)
                for when, x in (("initial", cloud.x), ("final", x_all))}
    placements = write_final_placements(scene, system, x_all, out, comm)
    summary = {
        "grains": system.n_grains, "nodes": cloud.n_global, "bonds": 0, "steps": grains.rigid.steps,
        "dt": dt, "dt_limit": limit, "dt_limit_source": "rigid contact",
        "seconds": time.perf_counter() - start, "simulated_time": grains.rigid.t,
        "kinetic_energy_initial": history.rows[0][2], "kinetic_energy_final": grains.kinetic_energy(),
        "elastic_energy_final": history.rows[-1][3], "momentum_initial": p0.tolist(),
        "momentum_final": grains.momentum().tolist(),
        **bulk_summary(scene, x_all, cloud.volume, h0, comm),
        **({f"{k}{'' if when == 'final' else '_initial'}": v for when, m in measures.items() for k, v in m.items()}
           if measures["final"] is not None else {}),
        "final_placements": [str(p) for p in placements],
        "settled": watch.settled, "model": "rigid", "model_reason": "; ".join(choice.reasons), "broken_bonds": 0,
        "max_grain_rigid_energy_final": grains.max_grain_energy(),
        "wall_reactions": np.asarray(forces.reactions).tolist(),
        "energy_history": str(out / "energy.csv"), "xdmf": str(out / "fields.xdmf") if series else None,
        "png": [str(out / "initial.png"), str(out / "final.png")] if scene.output.png else [],
        "provenance": provenance(scene, comm),
        "contact_zeta": zetas, "restitution_map": restitution_map if dim == 2 else "tsuji",
        "deepest_penetration_ratio": monitor.worst_ratio, "penetration_ok": monitor.ok,
    }
    if system.n_grains <= 100:
        summary["grain_velocity_final"] = grains.velocities(system.n_grains).tolist()
    if comm.rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log(f"wrote {out / 'summary.json'}, energy.csv" + (", fields.xdmf" if series else "")
            + (", initial.png, final.png" if scene.output.png else ""))
    return summary
