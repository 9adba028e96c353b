r"""The rigid model of ``perifem run``: same scene, same contact nodes and law, no bonds.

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

:class:`RigidEngine` is the run loop's :class:`~perifem.solver.engine.Engine` of an all-rigid
scene (:func:`perifem.solver.run.run_model`: the outputs, summary keys, checkpoints and resume
of every model; XDMF of all mesh nodes moved rigidly, x = c + Q(t) Q(0)^T (X - c(0))). The
reactions of the walls and of the fixed grain types are summed every step and averaged at each
output. The "elastic" energy is that of the contact springs (rigid grains store none).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes, ContactStats, LawTable
from perifem.contact.timestep import PenetrationMonitor
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.rigid import RigidBody, RigidSystem, matrix_to_quaternion
from perifem.rigid.body import body_from_mesh
from perifem.solver.adaptive_step import AdaptiveStep
from perifem.solver.bodies import fixed_types
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.calibration import contact_laws, named_zetas
from perifem.solver.engine import ReactionSums, body_sums
from perifem.solver.model_choice import expected_impact_speed
from perifem.solver.rigid_surface import SampledSurfaces
from perifem.solver.time_step import (TimeStep, check_before_calibration, check_run_length, choose_time_step,
                                      rigid_time_step)

__all__ = ["build_rigid", "RigidModel", "RigidEngine", "RigidForces"]

class RigidForces:
    """The nodal force callback of a rigid run: grain contact and walls added into one buffer.

    The contact statistics of each evaluation stay local to the rank (no reduction per step):
    :meth:`global_stats` reduces the last one at output time, ``monitor.reduced`` the
    penetration record at the end. Walls reduce their reactions every evaluation (force-driven
    lids need them). ``nodal`` holds the nodal forces of the last evaluation.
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
        self.nodal = np.zeros((nodes.n, dim))

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        f = self.nodal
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


class RigidEngine:
    """The grains of this rank as rigid bodies carrying the cloud's boundary nodes: the run loop's
    engine of an all-rigid scene (:class:`~perifem.solver.engine.Engine`).

    A step is one :meth:`RigidSystem.step` (the contact nodes only), then the walls' motion; the
    reactions of the walls and of the fixed grain types (the sums of the nodal forces on their
    contact nodes) are added to :attr:`reactions`. Every mesh node is placed only when asked
    (:meth:`node_state`, at outputs).

    Parameters
    ----------
    scene, system
        The validated all-rigid scene and its built grains.
    dt : float
        Time step (s).
    comm : MPI.Comm
    laws, wall_laws : LawTable, dict
        The contact laws of grain-type pairs and of (wall, type) pairs.

    Attributes
    ----------
    rigid : RigidSystem
        Bodies in the order of ``grain`` (global grain ids owned here, sorted).
    nodes : ContactNodes
        The boundary nodes (the rigid system's nodes).
    forces : RigidForces
        The force callback set on ``rigid``.
    """

    non_finite = "rigid-body state"

    def __init__(self, scene: Any, system: GrainSystem, dt: float, comm: MPI.Comm, laws: LawTable,
                 wall_laws: dict, surfaces: SampledSurfaces | None = None) -> None:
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
        self.forces = RigidForces(self.rigid, self.nodes, laws, scene, wall_laws)
        self.rigid.set_force_fn(self.forces)
        self.walls, self.dt, self.n_grains = self.forces.walls, float(dt), system.n_grains
        kinematic = fixed_types(scene)  # the bodies of the wall reactions, by fixed type
        body_of_type = np.full(len(grains), -1, np.int64)
        body_of_type[kinematic] = np.arange(len(kinematic))
        node_body = body_of_type[types[nb]]
        self._body_nodes = np.flatnonzero(node_body >= 0)
        self._body, self.n_bodies = node_body[self._body_nodes], len(kinematic)
        self.reactions = ReactionSums(len(self.forces.reactions), self.n_bodies, dim, comm)
        self.penetration = self.forces.monitor

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return self.rigid.t

    @property
    def step_count(self) -> int:
        """Steps taken."""
        return self.rigid.steps

    def step(self) -> None:
        """One step of the bodies, then of the walls; the reactions are summed."""
        self.rigid.step()
        if self.walls is not None:
            self.walls.advance(self.rigid.last_dt)
        self.reactions.add(self.forces.reactions, self._local_body_forces() if self.n_bodies else None)

    def _local_body_forces(self) -> np.ndarray:
        return body_sums(self._body, self.forces.nodal[self._body_nodes], self.n_bodies)

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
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

    def max_grain_rigid_energy(self) -> float:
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

    def grain_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre positions (m) and velocities (m/s), (n_grains, dim) each by global grain id, on
        every rank (collective)."""
        xv = np.zeros((2, self.n_grains, self.dim))
        xv[0, self.grain], xv[1, self.grain] = self.rigid.x, self.rigid.v
        xv = self.comm.allreduce(xv, op=MPI.SUM)
        return xv[0], xv[1]

    def elastic_energy(self) -> float:
        """Energy of the contact and wall springs at the last evaluation (J; collective)."""
        return self.forces.global_stats()[1]

    def contact_count(self) -> int:
        """Active contact pairs at the last evaluation (collective)."""
        return self.forces.global_stats()[0]

    def mean_reactions(self) -> np.ndarray:
        """Reactions (N) of the walls, then of the fixed grain types, averaged over the steps since
        the last call (the current ones if none); resets the sums (collective)."""
        def current() -> np.ndarray:
            bodies = self.comm.allreduce(self._local_body_forces(), op=MPI.SUM)
            return np.vstack([np.reshape(self.forces.reactions, (-1, self.dim)), bodies])

        return self.reactions.mean(current)

    def damage(self) -> np.ndarray:
        """Zeros: rigid grains do not break."""
        return np.zeros(self.cloud.n)

    def broken_bonds(self) -> int:
        """Zero: rigid grains have no bonds."""
        return 0


@dataclass
class RigidModel:
    """A rigid run ready to step.

    Attributes
    ----------
    system : GrainSystem
        The built grains (meshes, cloud).
    engine : RigidEngine
        The bodies of this rank and their force callback (``engine.forces``).
    ts : TimeStep
        Time step and the rigid contact stability limit (s).
    v_admissible : float
        Smallest admissible approach speed (m/s).
    laws, wall_laws : LawTable, dict
        The calibrated contact laws of grain-type pairs and of (wall, type) pairs.
    n_bonds : int
        Zero (the peridynamic model's bond count).
    adaptive : AdaptiveStep or None
        With ``time.adaptive``: the force callback that sets each next step.
    """

    system: GrainSystem
    engine: RigidEngine
    ts: TimeStep
    v_admissible: float
    laws: LawTable
    wall_laws: dict
    n_bonds: int = 0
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
    engine = RigidEngine(scene, system, dt, comm, laws, wall_laws, surfaces)
    adaptive = AdaptiveStep(scene, engine.rigid, engine.forces, rc) if scene.time.adaptive else None
    if adaptive is not None:
        engine.rigid.set_force_fn(adaptive)
        log(f"time.adaptive: dt re-estimated at each contact-list rebuild, first {engine.rigid.dt:.4g} s "
            f"(safety {adaptive.safety:g}, static cap {adaptive.cap:.4g} s)")
    return RigidModel(system, engine, ts, v_admissible, laws, wall_laws, adaptive=adaptive)
