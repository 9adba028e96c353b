r"""Grains as bodies carrying their contact nodes: what the rigid and the modal engines share.

An all-rigid scene (:mod:`perifem.solver.rigid_run`) and an all-modal one
(:mod:`perifem.solver.modal_run`) step their grains as bodies, a
:class:`perifem.rigid.RigidSystem` or a :class:`perifem.modal.ModalSystem`, that move only their
contact nodes (the boundary nodes of the :class:`~perifem.solver.build.GrainSystem` cloud). Both
evaluate the same forces on those nodes (:class:`BodyForces`: grain contact, then the analytic
walls, into one buffer), sum the same reactions (walls, fixed grain types) and give the run loop
(:func:`perifem.solver.run.run_model`) the same measures: :class:`BodyEngine` holds all of that
once, the subclasses only what differs (how bodies are built, what kinetic and elastic energy
they add, how every mesh node is placed for outputs).

:func:`calibrated_body_step` is the common build step: the checks before the calibration
(:func:`perifem.solver.time_step.check_before_calibration`), the calibration pre-pass of rigid
pairs (:func:`perifem.solver.calibration.contact_laws`), the stability limit of the model, the
impact-speed warning and the step (:func:`perifem.solver.time_step.choose_time_step`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes, ContactStats, LawTable
from perifem.contact.timestep import PenetrationMonitor
from perifem.contact.walls import AnalyticWall, WallSet
from perifem.solver.bodies import fixed_types
from perifem.solver.build import GrainSystem
from perifem.solver.calibration import contact_laws, named_zetas
from perifem.solver.engine import ReactionSums, body_sums
from perifem.solver.model_choice import expected_impact_speed
from perifem.solver.rigid_nodes import grain_poses, rigid_body_energy
from perifem.solver.time_step import (TimeStep, check_before_calibration, check_run_length, choose_time_step,
                                      rigid_time_step)

__all__ = ["BodyEngine", "BodyForces", "BodyModel", "INNER_SKIN", "calibrated_body_step"]

#: The inner contact list's skin, in units of the Verlet skin (:class:`perifem.contact.ContactModel`).
INNER_SKIN = 0.25


class BodyForces:
    """The nodal force callback of a body engine: grain contact and walls added into one buffer.

    Between two rebuilds of the grain-contact and wall candidate lists only the nodes of those
    candidates (and of the contact halo) can carry a force: :meth:`nodes_needed` tells a
    :class:`~perifem.rigid.RigidSystem` so, from a bound on its bodies' motion since each list's
    build (:meth:`~perifem.rigid.RigidSystem.moved_since`: the centre's shift plus the chord of the
    rotation at the farthest node), and the lists take that bound for their own displacement
    checks. An evaluation that rebuilds a list gets every node. Rigid runs without the adaptive
    step also keep an inner contact list (skin :data:`INNER_SKIN` times the Verlet skin), so an
    evaluation reads the nodes of the pairs within about a quarter skin of contact only. The forces are those of the full
    evaluation bit for bit (a list rebuilt at another step holds the same pairs within reach;
    only pairs out of reach differ). Without a plan (modal bodies, the adaptive step) the lists
    measure the displacement of every node.

    The contact statistics of each evaluation stay local to the rank (no reduction per step):
    :meth:`global_stats` reduces the last one at output time, ``monitor.reduced`` the
    penetration record at the end. Walls reduce their reactions every evaluation only when a force
    drives one of them (its motion needs them); otherwise they stay local too
    (:attr:`perifem.contact.walls.WallSet.defer`), and the reaction sums and energies are reduced at
    output time. ``nodal`` holds the nodal forces of the last evaluation.

    Parameters
    ----------
    bodies
        The integrator (its ``dim`` and ``steps`` are read).
    nodes : ContactNodes
    laws, wall_laws : LawTable, dict
    scene
        The validated scene (its walls and grain types).
    """

    def __init__(self, bodies: Any, nodes: ContactNodes, laws: LawTable, scene: Any, wall_laws: dict) -> None:
        self.bodies, self.comm = bodies, nodes.comm
        skin = scene.contact.skin * laws.max_rc
        planned = hasattr(bodies, "moved_since") and not scene.time.adaptive  # the adaptive step reads the list
        self.contact = ContactModel(nodes, laws, skin=skin, reduce_stats=False,
                                    inner_skin=INNER_SKIN * skin if planned else 0.0)
        walls = [AnalyticWall.from_scene(w) for w in scene.walls]
        self.walls = WallSet(nodes, walls, wall_laws, len(scene.grains), skin_factor=scene.contact.skin,
                             defer=all(w.force is None for w in walls)) if walls else None
        self.monitor = PenetrationMonitor()
        self.stats = ContactStats()
        self.reactions = np.zeros((len(scene.walls), bodies.dim))
        self.nodal = np.zeros((nodes.n, bodies.dim))
        # body poses when the Verlet list was built, the inner list taken, the wall list built
        self._built: list = [None, None, None]
        self._planned: tuple | None = None  # the bounds nodes_needed gave the next evaluation
        self._live: tuple[np.ndarray, np.ndarray] | None = None  # nodes read: over the inner list, taking it

    def _counts(self) -> tuple[int, int, int]:
        c = self.contact
        return c.builds, c.inner_builds, self.walls.builds if self.walls is not None else 0

    def nodes_needed(self, system: Any) -> np.ndarray | None:
        """The nodes the next evaluation reads and can put a force on, sorted, or None for all of
        them (an evaluation that rebuilds the Verlet or the wall list; collective: one reduction of
        the bounds).

        Parameters
        ----------
        system : RigidSystem
            The bodies carrying the nodes (``pose``, ``moved_since``, ``t``).
        """
        self._planned = None
        contact, walls, built = self.contact, self.walls, self._built
        inner = contact.inner_skin > 0
        if built[0] is None or (inner and built[1] is None) or (walls is not None and built[2] is None) \
                or contact.verlet.stale:
            return None  # the lists measure every node (first evaluation, a restored list)
        moved = np.array([system.moved_since(built[0]), system.moved_since(built[1]) if inner else 0.0])
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, moved, op=MPI.MAX)
        moved_walls = system.moved_since(built[2]) if walls is not None else 0.0
        due = (contact.rebuild_due(moved[0]), contact.inner_due(moved[1]),
               walls is not None and walls.rebuild_due(moved_walls, system.t))
        self._planned = ((np.inf if due[0] else moved[0], np.inf if due[1] else moved[1]),
                         np.inf if due[2] else moved_walls)
        if due[0] or due[2]:
            return None
        return self._live[1] if due[1] else self._live[0]

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        f = self.nodal
        f.fill(0.0)
        planned, self._planned = self._planned or (None, None), None
        before = self._counts()
        self.stats = self.contact.forces(x, v, f, moved=planned[0])
        self.monitor.update(self.stats, self.bodies.steps)
        if self.walls is not None:
            self.reactions = self.walls.forces(x, v, t, f, moved=planned[1])
        rebuilt = [now != then for now, then in zip(self._counts(), before)]
        if any(rebuilt) and hasattr(self.bodies, "pose"):
            pose = self.bodies.pose()
            self._built = [pose if r else old for r, old in zip(rebuilt, self._built)]
            verlet = self._live[1] if self._live is not None and not (rebuilt[0] or rebuilt[2]) else \
                self._marked(self.contact.read_nodes(verlet=True))
            self._live = self._marked(self.contact.read_nodes()), verlet
        return f

    def _marked(self, contact_nodes: list[np.ndarray]) -> np.ndarray:
        """The sorted union of the nodes ``contact_nodes`` and of the wall candidates' nodes."""
        mask = np.zeros(len(self.nodal), bool)
        for nodes in contact_nodes + ([self.walls.candidate_nodes] if self.walls is not None else []):
            mask[nodes] = True
        return np.flatnonzero(mask)

    def global_stats(self) -> tuple[float, float]:
        """Active pairs and the elastic energy of the contact and wall springs (J) of the last
        evaluation, over all ranks (collective)."""
        st = self.stats.reduce(self.comm)
        return st.n_active, st.energy + (self.walls.global_values()[1] if self.walls is not None else 0.0)


class BodyEngine:
    """The grains of this rank as bodies carrying the cloud's boundary nodes (the run loop's
    :class:`~perifem.solver.engine.Engine` of all-rigid and all-modal scenes).

    A subclass builds its integrator (``bodies``: ``step()``, ``dt``, ``t``, ``steps``,
    ``state()``, ``set_force_fn``) from :meth:`initial_poses` and calls :meth:`attach`; it gives
    ``kind`` (the checkpoint's engine name), :meth:`node_state`, :meth:`restore_bodies`, the
    energies its bodies add (:meth:`internal_energy`) and, when its bodies are not a
    :class:`RigidSystem`, :attr:`frame`.

    A step is one step of the bodies, then of the walls over the same step; the reactions of the
    walls and of the fixed grain types (the sums of the nodal forces on their contact nodes) are
    added to :attr:`reactions`.

    Parameters
    ----------
    scene, system
        The validated scene and its built grains.
    comm : MPI.Comm

    Attributes
    ----------
    grain : ndarray
        The global grain ids owned here, sorted: the order of the bodies.
    bodies
        The integrator (set by :meth:`attach`).
    nodes : ContactNodes
        The contact nodes (set by :meth:`attach`).
    forces : BodyForces
        The force callback set on the bodies.
    """

    kind = ""
    non_finite = "body state"
    adaptive = None  # rigid runs with time.adaptive: the AdaptiveStep force callback

    def __init__(self, scene: Any, system: GrainSystem, comm: MPI.Comm) -> None:
        cloud = system.cloud
        self.cloud, self.comm, self.dim, self.n_grains = cloud, comm, cloud.dim, system.n_grains
        self.grain = np.unique(cloud.grain)
        if len(self.grain) == 0:
            raise ValueError(f"rank {comm.rank} holds no grain: run with at most {system.n_grains} ranks")
        self.types = system.grain_type[self.grain]
        self.R = np.array([system.transforms[g].rotation for g in self.grain])
        self.shift = np.array([system.transforms[g].translation for g in self.grain])
        self.system = system

    def initial_poses(self, scene: Any, centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (m), orientations (2D angles, 3D unit quaternions) and centre velocities (m/s)
        of the local grains at t = 0, from their reference centroids ``centroid`` (n, dim)
        (:func:`perifem.solver.rigid_nodes.grain_poses`)."""
        return grain_poses(scene, self.system, self.grain, centroid)

    def attach(self, scene: Any, bodies: Any, nodes: ContactNodes, laws: LawTable, wall_laws: dict) -> None:
        """Set the force callback on ``bodies`` over ``nodes`` and the reaction sums."""
        self.bodies, self.nodes, self.dt = bodies, nodes, float(bodies.dt)
        self.forces = BodyForces(bodies, nodes, laws, scene, wall_laws)
        bodies.set_force_fn(self.forces)
        self.walls, self.penetration = self.forces.walls, self.forces.monitor
        kinematic = fixed_types(scene)  # the bodies of the fixed-type reactions
        body_of_type = np.full(len(scene.grains), -1, np.int64)
        body_of_type[kinematic] = np.arange(len(kinematic))
        node_body = body_of_type[nodes.gtype]
        self._body_nodes = np.flatnonzero(node_body >= 0)
        self._body, self.n_bodies = node_body[self._body_nodes], len(kinematic)
        self.reactions = ReactionSums(len(self.forces.reactions), self.n_bodies, self.dim, self.comm,
                                      local_walls=self.walls is not None and self.walls.defer)

    @property
    def frame(self) -> Any:
        """The :class:`~perifem.rigid.RigidSystem` of the grains' rigid motion: the bodies
        themselves (a subclass whose bodies carry more gives their rigid part)."""
        return self.bodies

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return self.bodies.t

    @property
    def step_count(self) -> int:
        """Steps taken."""
        return self.bodies.steps

    def step(self) -> None:
        """One step of the bodies, then of the walls; the reactions are summed."""
        h = self.bodies.dt  # read at the start of the step (an adaptive step sets the next one)
        self.bodies.step()
        if self.walls is not None:
            self.walls.advance(h)
        self.reactions.add(self.forces.reactions, self._local_body_forces() if self.n_bodies else None)

    def _local_body_forces(self) -> np.ndarray:
        return body_sums(self._body, self.forces.nodal[self._body_nodes], self.n_bodies)

    def internal_energy(self) -> tuple[float, float]:
        """Kinetic and elastic energy (J) of this rank's bodies beyond their rigid motion."""
        return 0.0, 0.0

    def _sum(self, value: float) -> float:
        return self.comm.allreduce(value, op=MPI.SUM)

    def max_grain_rigid_energy(self) -> float:
        """Largest per-grain rigid-body kinetic energy over all ranks (J)."""
        return self.comm.allreduce(float(rigid_body_energy(self.frame).max()), op=MPI.MAX)

    def kinetic_energy(self) -> float:
        """Total kinetic energy over all ranks (J)."""
        return self._sum(self.frame.kinetic_energy() + self.internal_energy()[0])

    def elastic_energy(self) -> float:
        """Energy of the bodies and of the contact and wall springs at the last evaluation (J; collective)."""
        return self._sum(self.internal_energy()[1]) + self.forces.global_stats()[1]

    def momentum(self) -> np.ndarray:
        """Total linear momentum over all ranks (kg m/s)."""
        return self.comm.allreduce(self.frame.momentum(), op=MPI.SUM)

    def finite(self) -> bool:
        """Whether every body state is finite on every rank."""
        return bool(self.comm.allreduce(bool(np.isfinite(self.bodies.state()).all()), op=MPI.LAND))

    def grain_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre positions (m) and velocities (m/s), (n_grains, dim) each by global grain id, on
        every rank (collective)."""
        xv = np.zeros((2, self.n_grains, self.dim))
        xv[0, self.grain], xv[1, self.grain] = self.frame.x, self.frame.v
        xv = self.comm.allreduce(xv, op=MPI.SUM)
        return xv[0], xv[1]

    def contact_count(self) -> int:
        """Active contact pairs at the last evaluation (collective)."""
        return self.forces.global_stats()[0]

    def mean_reactions(self) -> np.ndarray:
        """Reactions (N) of the walls, then of the fixed grain types, averaged over the steps since
        the last call (the current ones if none); resets the sums (collective)."""
        def current() -> np.ndarray:
            bodies = self.comm.allreduce(self._local_body_forces(), op=MPI.SUM)
            walls = self.walls.global_values()[0] if self.walls is not None else self.forces.reactions
            return np.vstack([np.reshape(walls, (-1, self.dim)), bodies])

        return self.reactions.mean(current)

    def damage(self) -> np.ndarray:
        """Zeros: rigid and modal grains do not break."""
        return np.zeros(self.cloud.n)

    def broken_bonds(self) -> int:
        """Zero: rigid and modal grains have no bonds."""
        return 0


@dataclass
class BodyModel:
    """A rigid or modal run ready to step.

    Attributes
    ----------
    system : GrainSystem
        The built grains (meshes, cloud).
    engine : BodyEngine
        The bodies of this rank and their force callback (``engine.forces``).
    ts : TimeStep
        Time step and the model's contact stability limit (s).
    v_admissible : float
        Smallest admissible approach speed (m/s) of the rigid bodies.
    laws, wall_laws : LawTable, dict
        The calibrated contact laws of grain-type pairs and of (wall, type) pairs.
    modes : list of ModeSet, optional
        Modal runs: the retained modes per reference mesh.
    n_bonds : int
        Zero (the peridynamic model's bond count).
    """

    system: GrainSystem
    engine: BodyEngine
    ts: TimeStep
    v_admissible: float
    laws: LawTable
    wall_laws: dict
    modes: list | None = None
    n_bonds: int = 0

    @property
    def adaptive(self) -> Any:
        """Rigid runs with ``time.adaptive``: the force callback that sets each next step (else None)."""
        return self.engine.adaptive


def calibrated_body_step(scene: Any, system: GrainSystem, comm: MPI.Comm, log: Callable[[str], None],
                         max_steps: int | None, limit_of: Callable[[LawTable, dict], float], name: str,
                         calibrated: str = "") -> tuple[LawTable, dict, TimeStep, float, float]:
    """Contact laws, time step and admissible speed of a body model (collective).

    ``limit_of(laws, wall_laws)`` is the model's stable step (s), called last with the calibrated
    laws (the time step's contact limit ``ts.contact``); ``name`` names it in the step's
    source. A run above ``time.max_steps`` or a contact too soft for the weight is refused before
    the calibration; the laws are those of rigid pairs (``calibrated``: a note on the log line).

    Returns
    -------
    laws, wall_laws, ts, v_admissible, rc
        ... and the smallest contact radius (m).
    """
    rc = check_before_calibration(scene, system, math.inf, limit_of, max_steps, log, name)
    laws, wall_laws = contact_laws(scene, system, comm, ("rigid",) * len(scene.grains), "node", log)
    zetas = named_zetas(scene, laws, wall_laws)
    log(f"contact damping ratio per pair{calibrated}: " + ", ".join(f"{k} {z:.4g}" for k, z in zetas.items()))
    limit = limit_of(laws, wall_laws)
    _, v_admissible = rigid_time_step(scene, system, laws, wall_laws)
    v_expected = max(expected_impact_speed(scene, t) for t in range(len(scene.grains)))
    if v_expected > v_admissible:
        log(f"warning: expected impact speed {v_expected:.3g} m/s exceeds what contact stops within Rc/2 "
            f"({v_admissible:.3g} m/s): raise Kn or lower the speed")
    ts = choose_time_step(scene, math.inf, limit, rc, name)
    check_run_length(scene, ts.dt, max_steps)
    return laws, wall_laws, ts, v_admissible, rc
