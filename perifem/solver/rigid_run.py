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
are placed for outputs only), :class:`~perifem.solver.body_engine.BodyForces` adds the grain contact and wall forces into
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

from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactNodes, LawTable
from perifem.rigid import RigidSystem
from perifem.solver.adaptive_step import AdaptiveStep
from perifem.solver.body_engine import BodyEngine, BodyModel, calibrated_body_step
from perifem.solver.build import GrainSystem, build_grains
from perifem.solver.rigid_nodes import mesh_bodies
from perifem.solver.rigid_surface import SampledSurfaces
from perifem.solver.time_step import rigid_time_step

__all__ = ["build_rigid", "RigidEngine"]


class RigidEngine(BodyEngine):
    """The grains of this rank as rigid bodies carrying the cloud's boundary nodes: the run loop's
    engine of an all-rigid scene (:class:`~perifem.solver.body_engine.BodyEngine`).

    Every mesh node is placed only when asked (:meth:`node_state`, at outputs).

    Parameters
    ----------
    scene, system
        The validated all-rigid scene and its built grains.
    dt : float
        Time step (s).
    comm : MPI.Comm
    laws, wall_laws : LawTable, dict
        The contact laws of grain-type pairs and of (wall, type) pairs.
    surfaces : SampledSurfaces, optional
        With ``contact.surface = "sampled"``: the contact nodes resampled on each boundary.

    Attributes
    ----------
    bodies : RigidSystem
        Bodies in the order of ``grain`` (global grain ids owned here, sorted).
    """

    kind = "rigid"
    non_finite = "rigid-body state"

    def __init__(self, scene: Any, system: GrainSystem, dt: float, comm: MPI.Comm, laws: LawTable,
                 wall_laws: dict, surfaces: SampledSurfaces | None = None) -> None:
        super().__init__(scene, system, comm)
        cloud, types = self.cloud, self.types
        rho_t = np.array([scene.materials[g.material].rho for g in scene.grains])
        bodies = mesh_bodies(scene, system, self.grain)
        position, orientation, velocity = self.initial_poses(scene, np.array([b.centroid for b in bodies]))
        fixed = np.array([scene.grains[t].fixed for t in types], bool)
        node_index = np.flatnonzero(cloud.boundary)
        nb = np.searchsorted(self.grain, cloud.grain[node_index])
        node_ref = np.einsum("nji,nj->ni", self.R[nb], cloud.x[node_index] - self.shift[nb])
        vol, gid = cloud.volume[node_index], cloud.global_index[node_index]
        if surfaces is not None:  # contact.surface = "sampled"
            nb, node_ref, vol, gid = surfaces.nodes(self.grain, cloud.n_global)
        rigid = RigidSystem(bodies, nb, node_ref, position, orientation, velocity=velocity,
                            gravity=scene.loads.gravity, dt=dt, fixed=fixed)
        self.attach(scene, rigid, ContactNodes(comm, vol, rho_t[types[nb]] * vol, self.grain[nb], types[nb],
                                               gid, np.ones(len(nb), bool)), laws, wall_laws)
        # every mesh node, for outputs: offsets from the centroid in the space frame at t = 0
        self.all_body = np.searchsorted(self.grain, cloud.grain)
        self.arm0 = cloud.x - position[self.all_body]
        self.q0 = rigid.rotation()

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of every owned mesh node (n, dim)."""
        s, b = self.bodies, self.all_body
        turn = np.einsum("bij,bkj->bik", s.rotation(), self.q0)
        arm = np.einsum("nij,nj->ni", turn[b], self.arm0)
        w = s.angular_velocity()[b]
        spin = w[:, None] * np.column_stack([-arm[:, 1], arm[:, 0]]) if self.dim == 2 else np.cross(w, arm)
        return s.x[b] + arm, s.v[b] + spin

    def restore_bodies(self, rows: np.ndarray, t: float, steps: int) -> None:
        """Set the bodies' checkpoint rows (:meth:`RigidSystem.state`), time (s) and step count."""
        self.bodies.set_state(rows)
        self.bodies.t, self.bodies.steps = t, steps


def build_rigid(scene: Any, comm: MPI.Comm = MPI.COMM_WORLD, log=None, max_steps: int | None = None) -> BodyModel:
    """Build the rigid model of a validated, all-rigid scene: grains, calibrated laws, time step
    (:mod:`perifem.solver.time_step`; a run above ``time.max_steps`` or a contact too soft for the
    weight is refused before the calibration), bodies and force callback."""
    log = log or (lambda line: None)
    system = build_grains(scene, comm)
    cloud = system.cloud
    log(f"rigid model: {system.n_grains} grains, {cloud.n_global} nodes "
        f"({comm.allreduce(int(cloud.boundary.sum()), op=MPI.SUM)} contact nodes) on {comm.size} rank(s)")

    def limit_of(laws: LawTable, wall_laws: dict) -> float:
        return rigid_time_step(scene, system, laws, wall_laws)[0]

    laws, wall_laws, ts, v_admissible, rc = calibrated_body_step(scene, system, comm, log, max_steps, limit_of,
                                                                 "rigid contact")
    log(f"dt = {ts.dt:.4g} s ({ts.source}; rigid contact limit {ts.contact:.4g} s)")
    surfaces = SampledSurfaces(scene, system, laws) if scene.contact.surface == "sampled" else None
    engine = RigidEngine(scene, system, ts.dt, comm, laws, wall_laws, surfaces)
    if scene.time.adaptive:
        engine.adaptive = adaptive = AdaptiveStep(scene, engine.bodies, engine.forces, rc)
        engine.bodies.set_force_fn(adaptive)
        log(f"time.adaptive: dt re-estimated at each contact-list rebuild, first {engine.bodies.dt:.4g} s "
            f"(safety {adaptive.safety:g}, static cap {adaptive.cap:.4g} s)")
    return BodyModel(system, engine, ts, v_admissible, laws, wall_laws)
