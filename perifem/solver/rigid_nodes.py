r"""Rigid grains as bodies: their exact mass properties, their poses, and the rigid grains of a
peridynamic run (mixed scenes, 2D and 3D).

:func:`mesh_bodies` and :func:`grain_poses` give the bodies of every engine that steps grains as
bodies (:mod:`perifem.solver.body_engine`): the exact mass, centroid and inertia of each grain's
reference mesh with its type's density, and the centre, orientation (2D angle, 3D unit
quaternion) and velocity the grain's placement gives it.

In a scene with rigid and peridynamic grain types, the rigid grains keep their nodes (contact
happens node to node, as for every grain) but carry no bonds. :class:`RigidNodes` steps them as
bodies of :class:`perifem.rigid.RigidSystem`, the all-rigid runs' integrator, whose contact nodes
are all of the grain's nodes. The node stepper (:class:`~perifem.solver.stepper.CoupledStepper`)
splits its step in RigidSystem's own order:

    half kick   :meth:`RigidNodes.kick` (the loads of the last evaluation and the weight)
    drift       :meth:`RigidNodes.drift`, then :meth:`RigidNodes.place` (x = c + R r0, v = V + w x r)
    forces      the stepper's nodal forces on the grain's nodes, summed into force and torque
                at the nodes just placed (:meth:`RigidNodes.collect`)
    half kick   and the nodes' velocities placed

so a free rigid grain in a mixed run follows the all-rigid run to rounding: the same bodies
(exact inertia of the mesh), the same 2D rotation and 3D free-rotor splitting.

The mass is the mesh's, which is the sum of the nodal masses (lumped P1 volumes), and so is the
centroid; the inertia is the mesh's, not the nodes' (a nodal sum misses each cell's own inertia:
17% at h = R/2 in 3D, O(h^2)). So a rigid grain's momentum is its nodes' to rounding, but its
kinetic energy and angular momentum are the body's: the stepper reports the body energy of its
rigid grains (:meth:`RigidNodes.energy`). Grains are whole per rank, so every body is stepped by
the rank that owns it (a rank may own none).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from perifem.mesh.rotations import matrix_to_quaternion
from perifem.rigid import RigidBody, RigidSystem
from perifem.rigid.body import body_from_mesh
from perifem.solver.build import GrainSystem
from perifem.solver.rigid_fit import rigid_fit

__all__ = ["RigidNodes", "grain_poses", "mesh_bodies", "rigid_body_energy", "rigid_nodes"]


def mesh_bodies(scene: Any, system: GrainSystem, grains: np.ndarray) -> list[RigidBody]:
    """Exact mass (kg), centroid (m, reference frame) and inertia of each grain of ``grains``
    (global ids) from its reference mesh and its type's density."""
    rho = [scene.materials[scene.grains[int(t)].material].rho for t in system.reference_type]
    ref_bodies = [body_from_mesh(ref.points, ref.cells, r) for ref, r in zip(system.references, rho)]
    return [ref_bodies[system.grain_ref[g]] for g in grains]


def grain_poses(scene: Any, system: GrainSystem, grains: np.ndarray,
                centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (m), orientations (2D angles in rad, 3D unit quaternions) and centre velocities (m/s)
    at t = 0 of the grains ``grains`` (global ids) whose reference centroids are ``centroid`` (n, dim)."""
    dim = system.cloud.dim
    R = np.array([system.transforms[g].rotation for g in grains]).reshape(-1, dim, dim)
    shift = np.array([system.transforms[g].translation for g in grains]).reshape(-1, dim)
    position = np.einsum("nij,nj->ni", R, np.asarray(centroid).reshape(-1, dim)) + shift
    orientation = np.arctan2(R[:, 1, 0], R[:, 0, 0]) if dim == 2 else \
        np.array([matrix_to_quaternion(r) for r in R]).reshape(-1, 4)
    types = system.grain_type[grains]
    velocity = np.array([scene.grains[t].velocity for t in types], float).reshape(-1, dim)
    return position, orientation, velocity


def rigid_body_energy(frame: RigidSystem) -> np.ndarray:
    """Rigid-body kinetic energy (J) of each body of ``frame``: translation plus rotation."""
    e = 0.5 * frame.mass * (frame.v**2).sum(axis=1)
    if frame.dim == 2:
        return e + 0.5 * frame.inertia * frame.omega**2
    return e + 0.5 * (frame.pi**2 / frame.inertia).sum(axis=1)


class RigidNodes:
    """The rigid grains of one rank in a node stepper: a :class:`RigidSystem` whose contact nodes
    are every node of its grains (module docstring).

    Parameters
    ----------
    bodies : RigidSystem
        One body per rigid grain, its contact nodes in the order of ``nodes`` (none on a rank that
        owns no rigid grain of a scene that has some).
    nodes : ndarray (n,), int
        The stepper's indices of those nodes.
    gid : ndarray (n_rigid,), int
        Global grain id of each body.
    dim : int
    """

    def __init__(self, bodies: RigidSystem, nodes: np.ndarray, gid: np.ndarray, dim: int) -> None:
        self.bodies, self.nodes, self.gid, self.dim = bodies, nodes, gid, dim
        self._x = bodies.node_state()[0]  # the nodes' positions at the last placement

    @property
    def n(self) -> int:
        """Number of rigid grains on this rank."""
        return len(self.gid)

    def collect(self, f: np.ndarray) -> None:
        """Sum the nodal forces (N) ``f`` of the last evaluation (all the stepper's nodes) into body
        forces and torques (with the weight), at the node positions of the last :meth:`place`."""
        self.bodies.apply_node_forces(f[self.nodes], self._x)

    def kick(self, h: float) -> None:
        """Advance the body velocities by ``h`` seconds of the collected loads."""
        self.bodies.kick(h)

    def drift(self, h: float) -> None:
        """Advance centres and orientations by ``h`` seconds."""
        self.bodies.drift(h)

    def place(self, x: np.ndarray, v: np.ndarray, positions: bool = True) -> None:
        """Write the rigid nodes' positions (optionally) and velocities into ``x``, ``v``."""
        xn, vn = self.bodies.node_state()
        self._x = xn
        if positions:
            x[self.nodes] = xn
        v[self.nodes] = vn

    def fit_velocity(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray) -> None:
        """Set each body's centre velocity and spin to the rigid motion closest to the nodal
        velocities ``v`` (m/s; mass-weighted least squares, exact for a rigid velocity field)."""
        s = self.bodies
        fit = rigid_fit(s.node_body, self.n, mass[self.nodes], x, v, nodes=self.nodes, centre=s.x)
        s.v[:] = fit.velocity
        if s.dim == 2:
            s.omega[:] = fit.spin
        else:
            s.pi[:] = s.inertia * np.einsum("nji,nj->ni", s.rotation(), fit.spin)
        s.hold_fixed()

    def energy(self) -> np.ndarray:
        """Rigid-body kinetic energy (J) of each grain on this rank, (n_rigid,)."""
        return rigid_body_energy(self.bodies)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(global grain ids, :meth:`RigidSystem.state` rows) for checkpoints."""
        return self.gid, self.bodies.state()

    def set_state(self, rows: np.ndarray) -> None:
        """Restore :meth:`state` rows (same grain order), without evaluating the forces."""
        self.bodies.set_state(rows)
        self._x = self.bodies.node_state()[0]


def rigid_nodes(scene: Any, system: GrainSystem, rigid_grain: np.ndarray) -> RigidNodes | None:
    """The rigid grains (``rigid_grain``: per global grain) of this rank over the cloud's nodes,
    at rest in their placements (None when the scene has none)."""
    if not np.any(rigid_grain):
        return None
    cloud = system.cloud
    dim = cloud.dim
    nodes = np.flatnonzero(np.asarray(rigid_grain, bool)[cloud.grain])
    gid = np.unique(cloud.grain[nodes])  # none on a rank that owns no rigid grain
    bodies = mesh_bodies(scene, system, gid)
    position, orientation, _ = grain_poses(scene, system, gid, np.array([b.centroid for b in bodies]))
    b = np.searchsorted(gid, cloud.grain[nodes])
    R = np.array([system.transforms[g].rotation for g in gid]).reshape(-1, dim, dim)
    shift = np.array([system.transforms[g].translation for g in gid]).reshape(-1, dim)
    node_ref = np.einsum("nji,nj->ni", R[b], cloud.x[nodes] - shift[b])
    return RigidNodes(RigidSystem(bodies, b, node_ref, position, orientation, gravity=scene.loads.gravity),
                      nodes, gid, dim)
