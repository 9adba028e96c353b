"""Velocity-Verlet (or PeriDEM's central-difference) stepping of peridynamic grains with contact,
walls and gravity.

All owned nodes of a rank advance together: accelerations are the sum of the peridynamic bond
forces (one :class:`~perifem.pd.operator.BondOperator` per material), the node-to-node contact
forces (boundary nodes), the wall forces and gravity, over the nodal masses. Velocity-dependent
forces (contact damping, friction) see the half-step velocity v(t + dt/2), the usual DEM choice
that keeps the scheme explicit. Fixed nodes (fixed grains, meshed wall bodies) are kinematic:
they keep the velocity they were given (zero: at rest) whatever the forces, and the force on
them is their reaction; they are left out of the kinetic energy, momentum and settling measures.
Rigid grains of a mixed scene move as bodies over their nodes (:mod:`perifem.solver.rigid_nodes`).

``scheme = "central_difference"`` steps as PeriDEM's ``DEMModel::integrateCD`` does (symplectic
Euler: ``v += dt a(x)``, then ``x += dt v``, then the forces at the new positions). Its positions
are those of velocity Verlet started from ``v0 + (dt/2) a0`` instead of ``v0`` (both are the
leapfrog scheme); its velocities are the half-step ones, which velocity Verlet reports only
after its first half kick. Keeping PeriDEM's scheme makes imported scenes follow PeriDEM's
trajectories exactly, not an offset of ``dt/2 a`` in velocity from the first step on.

Per-grain rigid-body kinetic energy (centre velocity and spin, from nodal momenta) measures
settling: undamped peridynamic vibration never dies out, the motion of grain centres does.

The node updates (kicks, drift, accelerations, grain centre velocities, the runaway check) run as
numba loops (:mod:`perifem.solver._compiled`) with numpy's operations in numpy's order: the same
trajectory bit for bit, in one pass each; ``[solver] kernel = "numpy"`` (or
``PERIFEM_STEP_KERNEL=numpy``) keeps the numpy path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactStats
from perifem.contact.timestep import PenetrationMonitor
from perifem.contact.walls import WallSet
from perifem.mesh.nodes import NodeCloud
from perifem.pd.integrator import silling_askari_time_step
from perifem.pd.operator import BondOperator
from perifem.solver.engine import ReactionSums, body_sums
from perifem.solver.internal_damping import InternalDamping
from perifem.solver.rigid_fit import step_kernels
from perifem.solver.rigid_nodes import RigidNodes


@dataclass
class StepStats:
    """What the last force evaluation saw."""

    contacts: int = 0
    min_distance_ratio: float = 1.0
    wall_reactions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    contact: ContactStats = field(default_factory=ContactStats)


class CoupledStepper:
    """Velocity Verlet (or central difference) for all nodes of the grains of one rank (collective
    methods); the :class:`~perifem.solver.engine.Engine` of peridynamic and mixed runs.

    Parameters
    ----------
    cloud : NodeCloud
    mass : ndarray (n,)
        Nodal masses (kg).
    operators : sequence of BondOperator
        Peridynamic operators (their bonds; forces add).
    contact : ContactModel, optional
    walls : WallSet, optional
    gravity : array-like (dim,)
        m/s^2.
    dt : float
        Time step (s).
    fixed : ndarray (n,), bool, optional
        Kinematic nodes: they move with the velocity given by :meth:`set_velocity` (default
        at rest).
    body : ndarray (n,), int, optional
        Per node, the index of the kinematic body it belongs to (0..n_bodies-1; -1 for free
        nodes): :meth:`body_reactions` sums the forces on each.
    providers : sequence, optional
        More forces after contact, each with ``forces(x, v, out)`` (e.g. PeriDEM's dashpots).
    rigid : RigidNodes, optional
        The grains of this rank that move as rigid bodies over their nodes
        (:func:`perifem.solver.rigid_nodes.rigid_nodes`).
    runaway_factor : float
        A node farther from its reference position than this times the extent of all grains
        stops the run (:meth:`finite`; ``[solver] runaway_factor``).
    scheme : {"verlet", "central_difference"}
        Velocity Verlet, or PeriDEM's central difference (module docstring; ``time.scheme``).
    internal : InternalDamping, optional
        The grains' material damping (:mod:`perifem.solver.internal_damping`): their internal
        velocities decay over each half step, before the first kick and after the second
        (velocity Verlet only).

    The contact model sees the node velocities, or, when its ``damping`` is ``"centre"``, the
    velocity of each node's grain centre (mass-weighted mean over the grain; grains are whole on
    a rank).
    """

    def __init__(self, cloud: NodeCloud, mass: np.ndarray, operators: Sequence[BondOperator],
                 contact: ContactModel | None, walls: WallSet | None, gravity: Sequence[float],
                 dt: float, fixed: np.ndarray | None = None, body: np.ndarray | None = None,
                 providers: Sequence = (), rigid: RigidNodes | None = None, runaway_factor: float = 1e6,
                 scheme: str = "verlet", internal: InternalDamping | None = None) -> None:
        if scheme not in ("verlet", "central_difference"):
            raise ValueError(f"time.scheme = {scheme!r} is not 'verlet' or 'central_difference'")
        if internal is not None and internal.active and scheme != "verlet":
            raise ValueError("materials.*.internal_damping needs time.scheme = 'verlet' (the damping decays the "
                             "velocities over each half step)")
        self.scheme = scheme
        self.internal = internal if internal is not None and internal.active else None
        self.cloud, self.comm, self.dim = cloud, cloud.comm, cloud.dim
        self.mass = np.asarray(mass, dtype=float)
        self.operators, self.contact, self.walls = list(operators), contact, walls
        self.providers = list(providers)
        self.gravity = np.asarray(gravity, dtype=float)
        self.dt = float(dt)
        self.fixed = np.zeros(cloud.n, bool) if fixed is None else np.asarray(fixed, bool)
        self._free_mass = np.where(self.fixed, 0.0, self.mass)
        self.body = np.full(cloud.n, -1, np.int64) if body is None else np.asarray(body, np.int64)
        self.n_bodies = int(self.comm.allreduce(int(self.body.max()) + 1 if cloud.n else 0, op=MPI.MAX))
        self._body_nodes = np.flatnonzero(self.body >= 0)
        n_walls = len(walls.walls) if walls is not None else 0
        self.reactions = ReactionSums(n_walls, self.n_bodies, self.dim, self.comm)
        self.penetration = PenetrationMonitor()
        self.x = cloud.x.copy()
        self.v = np.zeros_like(self.x)
        self.a = np.zeros_like(self.x)
        self.time, self.step_count = 0.0, 0
        self.stats = StepStats()
        self._force = np.zeros_like(self.x)
        lo = self.comm.allreduce(float(cloud.x.min()) if cloud.n else np.inf, op=MPI.MIN)
        hi = self.comm.allreduce(float(cloud.x.max()) if cloud.n else -np.inf, op=MPI.MAX)
        # largest displacement (m) taken as physical: runaway_factor times the extent of the grains
        self.runaway_span = runaway_factor * max(hi - lo, np.finfo(float).tiny)
        _, self._local_grain = np.unique(cloud.grain, return_inverse=True)
        self._grain_mass = np.bincount(self._local_grain, weights=self.mass)
        self.rigid = rigid
        self._node_ke_mass = self._free_mass.copy()  # the rigid grains' energy is their bodies'
        if rigid is not None:
            self._node_ke_mass[rigid.nodes] = 0.0
        self._accelerations(self.v)

    def set_velocity(self, v: np.ndarray) -> None:
        """Set nodal velocities (n, dim) in m/s (fixed nodes keep theirs from then on; a rigid
        grain takes the rigid motion closest to its nodes' velocities)."""
        self.v[:] = v
        if self.rigid is not None:
            self.rigid.fit_velocity(self.x, self.v, self.mass)
            self.rigid.place(self.x, self.v, positions=False)
        self._accelerations(self.v)

    def _accelerations(self, v: np.ndarray) -> None:
        f = self._force
        y = self.x.reshape(-1)
        ops = self.operators
        if ops:
            f[:] = ops[0].forces(y).reshape(-1, self.dim)
        else:
            f[:] = 0.0
        for op in ops[1:]:
            f += op.forces(y).reshape(-1, self.dim)
        if self.contact is None:
            st = ContactStats()
        else:
            st = self.contact.forces(self.x, self.centre_velocity(v) if self.contact.damping == "centre" else v, f)
        for provider in self.providers:
            provider.forces(self.x, v, f)
        reactions = self.walls.forces(self.x, v, self.time, f) if self.walls is not None else np.zeros((0, self.dim))
        self.stats = StepStats(st.n_active, st.min_distance_ratio, reactions, st)
        kernels = step_kernels()
        if kernels is not None:
            kernels.accelerate(f, self.mass, self.gravity, self.fixed, self.a)
        else:
            np.divide(f, self.mass[:, None], out=self.a)
            self.a += self.gravity
            self.a[self.fixed] = 0.0
        if self.rigid is not None:
            self.rigid.collect(f)
            self.a[self.rigid.nodes] = 0.0

    def step(self) -> None:
        """One step: half kick, drift, forces at v(t + dt/2), half kick (``"central_difference"``:
        full kick, drift, forces).

        Raises ``FloatingPointError`` on every rank when a position became NaN/Inf or ran away
        (:meth:`finite`; checked after the drift, before the forces, so that the neighbour search
        never sees it).
        """
        verlet, body, kernels = self.scheme == "verlet", self.rigid, step_kernels()
        half = 0.5 * self.dt if verlet else self.dt  # the first kick
        if self.internal is not None:
            self.internal.decay(self.x, self.v, half)
        if kernels is not None:
            kernels.kick_drift(self.v.reshape(-1), self.a.reshape(-1), self.x.reshape(-1), half, self.dt)
        else:
            self.v += half * self.a
            self.x += self.dt * self.v
        if body is not None:
            body.kick(half)
            body.drift(self.dt)
            body.place(self.x, self.v)
        self.time += self.dt
        self.step_count += 1
        if not self.finite():
            raise FloatingPointError(f"non-finite or runaway positions at step {self.step_count}")
        if self.walls is not None:
            self.walls.advance(self.dt)
        self._accelerations(self.v)
        if verlet:
            if kernels is not None:
                kernels.kick(self.v.reshape(-1), self.a.reshape(-1), half)
            else:
                self.v += half * self.a
            if body is not None:
                body.kick(half)
                body.place(self.x, self.v, positions=False)
            if self.internal is not None:
                self.internal.decay(self.x, self.v, half)
        self.penetration.update(self.stats.contact, self.step_count)
        self.reactions.add(self.stats.wall_reactions, self._local_body_forces() if self.n_bodies else None)

    def centre_velocity(self, v: np.ndarray) -> np.ndarray:
        """Per node: the velocity of its grain's centre of mass (m/s)."""
        g = self._local_grain
        kernels = step_kernels()
        if kernels is not None:
            out = np.empty_like(v)
            kernels.grain_mean_velocity(g, self.mass, v, self._grain_mass, out)
            return out
        centre = np.stack([np.bincount(g, weights=self.mass * v[:, d], minlength=len(self._grain_mass))
                           for d in range(self.dim)], 1) / self._grain_mass[:, None]
        return centre[g]

    # --- diagnostics (collective) ------------------------------------------------------------
    non_finite = "or runaway positions"

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of the owned nodes (the stepper's arrays)."""
        return self.x, self.v

    def contact_count(self) -> int:
        """Active contact pairs at the last force evaluation (over all ranks)."""
        return self.stats.contacts

    def broken_bonds(self) -> int:
        """Broken bonds of all operators over all ranks."""
        return sum(op.n_broken for op in self.operators)

    def kinetic_energy(self) -> float:
        """Total kinetic energy (J) of the free nodes, the rigid grains' that of their bodies, over
        all ranks."""
        rigid = float(self.rigid.energy().sum()) if self.rigid is not None else 0.0
        return self.comm.allreduce(0.5 * float(np.einsum("n,nd,nd->", self._node_ke_mass, self.v, self.v)) + rigid,
                                   op=MPI.SUM)

    def momentum(self) -> np.ndarray:
        """Total linear momentum of the free nodes (kg m/s; per unit thickness in 2D) over all ranks."""
        return self.comm.allreduce(np.einsum("n,nd->d", self._free_mass, self.v), op=MPI.SUM)

    def _local_body_forces(self) -> np.ndarray:
        """Sum of the forces (N) on the nodes of each kinematic body on this rank, (n_bodies, dim)."""
        return body_sums(self.body[self._body_nodes], self._force[self._body_nodes], self.n_bodies)

    def body_reactions(self) -> np.ndarray:
        """Force (N) the grains exert on each kinematic body at the last evaluation, (n_bodies, dim)."""
        return self.comm.allreduce(self._local_body_forces(), op=MPI.SUM)

    def mean_reactions(self) -> np.ndarray:
        """Reactions (N) of the analytic walls, then of the kinematic bodies, averaged over the steps
        since the last call (the current ones if none), (n_walls + n_bodies, dim); resets the sums.

        The time average is what balances the weight of a resting packing: the instantaneous
        reaction carries the undamped peridynamic vibration.
        """
        def current() -> np.ndarray:
            walls = self.stats.wall_reactions if self.reactions.n_walls else np.zeros((0, self.dim))
            return np.vstack([walls, self.body_reactions()])

        return self.reactions.mean(current)

    def elastic_energy(self) -> float:
        """Total bond energy (J) over all ranks."""
        y = self.x.reshape(-1)
        return float(sum(op.elastic_energy(y) for op in self.operators))

    def damage(self) -> np.ndarray:
        """Nodal damage (broken bond volume fraction), the largest over the operators."""
        out = np.zeros(self.cloud.n)
        for op in self.operators:
            np.maximum(out, op.damage(), out=out)
        return out

    def grain_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (m) and centre velocity (m/s) of every grain, over all ranks.

        Returns arrays (n_grains, dim) indexed by global grain id (collective: a sum reduction;
        grains are whole per rank).
        """
        g = self.cloud.grain
        n_grains = int(self.comm.allreduce(int(g.max()) + 1 if len(g) else 0, op=MPI.MAX))
        sums = np.zeros((n_grains, 2 * self.dim + 1))
        sums[:, 0] = np.bincount(g, weights=self.mass, minlength=n_grains)
        for d in range(self.dim):
            sums[:, 1 + d] = np.bincount(g, weights=self.mass * self.x[:, d], minlength=n_grains)
            sums[:, 1 + self.dim + d] = np.bincount(g, weights=self.mass * self.v[:, d], minlength=n_grains)
        sums = self.comm.allreduce(sums, op=MPI.SUM)
        mass = sums[:, :1]
        return sums[:, 1:1 + self.dim] / mass, sums[:, 1 + self.dim:] / mass

    def grain_rigid_energy(self) -> np.ndarray:
        """Rigid-body kinetic energy (J) of each grain on this rank: centre motion plus spin.

        Indexed by global grain id (zeros for grains of other ranks and for kinematic grains;
        whole grains per rank).
        """
        g = self.cloud.grain
        n_grains = int(self.comm.allreduce(int(g.max()) + 1 if len(g) else 0, op=MPI.MAX))
        mass = self._free_mass
        m = np.bincount(g, weights=mass, minlength=n_grains)
        safe = np.where(m > 0, m, 1.0)
        p = np.stack([np.bincount(g, weights=mass * self.v[:, d], minlength=n_grains)
                      for d in range(self.dim)], 1)
        c = np.stack([np.bincount(g, weights=mass * self.x[:, d], minlength=n_grains)
                      for d in range(self.dim)], 1) / safe[:, None]
        energy = 0.5 * np.einsum("gd,gd->g", p, p) / safe
        r = self.x - c[g]
        u = self.v - (p / safe[:, None])[g]
        if self.dim == 2:
            ang = np.bincount(g, weights=mass * (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0]), minlength=n_grains)
            inertia = np.bincount(g, weights=mass * np.einsum("nd,nd->n", r, r), minlength=n_grains)
            energy += 0.5 * ang**2 / np.where(inertia > 0, inertia, 1.0)
        else:
            ang = np.stack([np.bincount(g, weights=mass * w, minlength=n_grains)
                            for w in np.cross(r, u).T], 1)
            rr = np.einsum("nd,nd->n", r, r)
            tensor = np.zeros((n_grains, 3, 3))
            for i in range(3):
                for j in range(3):
                    w = mass * ((rr if i == j else 0.0) - r[:, i] * r[:, j])
                    tensor[:, i, j] = np.bincount(g, weights=w, minlength=n_grains)
            ok = m > 0
            omega = np.zeros_like(ang)
            omega[ok] = np.linalg.solve(tensor[ok], ang[ok][..., None])[..., 0]
            energy += 0.5 * np.einsum("gd,gd->g", ang, omega)
        if self.rigid is not None:
            energy[self.rigid.gid] = self.rigid.energy()
        return energy

    def max_grain_rigid_energy(self) -> float:
        """Largest per-grain rigid-body kinetic energy (J) over all ranks."""
        e = self.grain_rigid_energy()
        return self.comm.allreduce(float(e.max()) if e.size else 0.0, op=MPI.MAX)

    def finite(self) -> bool:
        """Whether every node stayed within ``runaway_span`` of its reference position on every
        rank (False for NaN/Inf too, and before squares overflow in the neighbour search)."""
        kernels = step_kernels()
        if kernels is not None:
            ok = bool(kernels.within(self.x.reshape(-1), self.cloud.x.reshape(-1), self.runaway_span))
        else:
            ok = bool(np.all(np.abs(self.x - self.cloud.x) < self.runaway_span))
        return bool(self.comm.allreduce(ok, op=MPI.LAND))


def stable_time_step(operators: Sequence[BondOperator], contact_limit: float) -> tuple[float, dict]:
    """The smaller of the peridynamic (Silling-Askari) and contact limits (s), with both."""
    pd = min((silling_askari_time_step(op) for op in operators), default=math.inf)
    return min(pd, contact_limit), {"pd_silling_askari": pd, "contact": contact_limit}
