r"""Symplectic time stepping of rigid grains carrying contact nodes.

Translation: velocity Verlet. Rotation:

* 2D: leapfrog of (angle, angular velocity): half kick of :math:`\omega` by the torque, drift of
  the angle, force evaluation, half kick; with the translation it is the Verlet map of a
  separable Hamiltonian, hence symplectic.
* 3D: the splitting of Dullweber, Leimkuhler & McLachlan (1997): the body-frame angular momentum
  :math:`\pi` gets half kicks by the body-frame torque :math:`Q^T\tau`; the free rotor
  :math:`H = \sum_k \pi_k^2/(2 I_k)` (principal moments) is split into its three exactly solvable
  parts, applied as :math:`R_1(h/2) R_2(h/2) R_3(h) R_2(h/2) R_1(h/2)`. Part *k* rotates :math:`\pi`
  by :math:`-\phi` and the orientation by :math:`+\phi` about principal axis *k*,
  :math:`\phi = h\pi_k/I_k`. Every part is an exact flow, so the map is symplectic and
  time-reversible, conserves the space angular momentum :math:`Q\pi` exactly and the energy to
  O(h^2) without drift. Orientations are unit quaternions of the principal frame.

Forces come from a callback ``force_fn(x, v, t) -> f`` on the contact nodes (positions, velocities,
nodal forces (n, dim)); node forces are reduced to body forces and torques with ``bincount``.
A callback that knows which nodes can carry a force before it looks (a contact provider between
two rebuilds of its candidate lists) gives them by a method ``nodes_needed(system)`` -> sorted node
indices, or None for all; with the compiled loops only those nodes are then placed and summed (the
other rows of ``x`` and ``v`` keep older values, and the forces there must be zero), which gives
the same loads bit for bit. :meth:`RigidSystem.pose` and :meth:`RigidSystem.moved_since` bound
how far any node has gone since a recorded pose without placing one.

Cost per step (2D): the body state lives in packed (N, 3) arrays (x, y, angle), so a kick or a
drift is one array operation; the contact nodes are moved with complex arithmetic, a rotation
being one complex product per node (the same floating-point operations as the 2x2 matrix
product), into buffers allocated once. ``force_fn`` gets those buffers and must not keep them.
In 3D too the nodes go into buffers allocated once. With numba the node placement, the load sums
and the 3D free-rotor drift are compiled loops (:mod:`perifem.rigid._compiled`; the same
trajectory bit for bit).
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from perifem.compiled import kernel_loader, optional_kernels
from perifem.mesh.rotations import matrix_to_quaternion, quaternion_multiply, quaternion_to_matrix
from perifem.rigid.body import GrainTemplate, RigidBody

__all__ = ["RigidSystem", "body_torque_kick", "free_rotor_drift", "principal_frames"]

ForceFn = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


@kernel_loader
def _kernels() -> Any:
    """The numba loops of the 2D step (:mod:`perifem.rigid._compiled`), or None when numba is not
    importable or the numpy kernel is chosen (``[solver] kernel``, else ``PERIFEM_RIGID_KERNEL``)."""
    return optional_kernels("perifem.rigid._compiled", "PERIFEM_RIGID_KERNEL")


def principal_frames(tensors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (n, 3) and right-handed principal axes (n, 3, 3; columns) of inertia
    tensors (n, 3, 3), in kg m^2."""
    moments, axes = np.linalg.eigh(np.asarray(tensors, float).reshape(-1, 3, 3))
    axes[np.linalg.det(axes) < 0, :, 2] *= -1
    return moments, axes


def body_torque_kick(q: np.ndarray, pi: np.ndarray, torque: np.ndarray, h: float) -> None:
    """Kick the body-frame angular momenta ``pi`` (n, 3) in place by ``h`` seconds of the
    space-frame torques (n, 3) turned into the frames of ``q`` (n, 4): pi += h Q^T tau."""
    pi += h * np.einsum("nji,nj->ni", quaternion_to_matrix(q, normalise=False), torque)


def _rotate_axis(q: np.ndarray, pi: np.ndarray, moments: np.ndarray, k: int, h: float) -> np.ndarray:
    """Exact flow of the part pi_k^2 / (2 I_k) over ``h``: pi turned by -phi, q by +phi about axis k."""
    phi = h * pi[:, k] / moments[:, k]
    c, s = np.cos(phi), np.sin(phi)
    i, j = (k + 1) % 3, (k + 2) % 3
    pi_i, pi_j = pi[:, i].copy(), pi[:, j].copy()
    pi[:, i] = c * pi_i + s * pi_j
    pi[:, j] = -s * pi_i + c * pi_j
    dq = np.zeros((len(phi), 4))
    dq[:, 0] = np.cos(0.5 * phi)
    dq[:, 1 + k] = np.sin(0.5 * phi)
    return quaternion_multiply(q, dq)


def free_rotor_drift(q: np.ndarray, pi: np.ndarray, moments: np.ndarray, h: float) -> np.ndarray:
    """The free-rotor flow over ``h`` seconds (module docstring): R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2).

    Parameters
    ----------
    q : ndarray (n, 4)
        Unit quaternions of the principal frames.
    pi : ndarray (n, 3)
        Body-frame angular momenta (kg m^2/s), turned in place.
    moments : ndarray (n, 3)
        Principal moments (kg m^2).
    h : float

    Returns
    -------
    ndarray (n, 4)
        The new orientations, normalised.
    """
    kernels = _kernels()
    if kernels is not None and pi.flags.c_contiguous:
        q = np.array(q, float, order="C")
        kernels.free_rotor_drift(q, pi, np.ascontiguousarray(moments, float), float(h))
    else:
        for k, frac in ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)):
            q = _rotate_axis(q, pi, moments, k, frac * h)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class RigidSystem:
    """Rigid grains with contact nodes, stepped by the symplectic scheme of the module docstring.

    Parameters
    ----------
    bodies : sequence of RigidBody
        One per grain; none is allowed (a rank that owns no grain: every step then does nothing).
    node_body : ndarray (n,), int
        Body of each contact node.
    node_ref : ndarray (n, dim)
        Node positions in the body's reference frame (m; the frame of ``RigidBody.centroid``).
    position : ndarray (N, dim)
        Centroid positions (m); with no bodies, its shape (0, dim) gives the dimension.
    orientation : ndarray (N,) or (N, 4)
        2D angles (rad) or 3D unit quaternions (w, x, y, z) of the reference frames.
    velocity : ndarray (N, dim), optional
        Centroid velocities (m/s).
    omega : ndarray (N,) or (N, 3), optional
        Angular velocities (rad/s; 3D in the space frame).
    force_fn : callable, optional
        ``force_fn(x, v, t)`` -> nodal forces (n, dim) in N. ``x`` and ``v`` are work buffers
        overwritten at the next step: copy what must be kept.
    gravity : array-like (dim,), optional
        m/s^2.
    dt : float
        Time step (s).
    fixed : ndarray (N,), bool, optional
        Bodies held at rest.
    """

    def __init__(self, bodies: Sequence[RigidBody], node_body: np.ndarray, node_ref: np.ndarray,
                 position: np.ndarray, orientation: np.ndarray, velocity: np.ndarray | None = None,
                 omega: np.ndarray | None = None, force_fn: ForceFn | None = None,
                 gravity: Sequence[float] | None = None, dt: float = 1e-6,
                 fixed: np.ndarray | None = None) -> None:
        nb = len(bodies)
        if nb == 0 and (np.ndim(position) != 2 or np.shape(position)[1] not in (2, 3)):
            raise ValueError(f"RigidSystem: without bodies, position must be a (0, dim) array (dim 2 or 3), "
                             f"not of shape {np.shape(position)}")
        self.dim = dim = len(bodies[0].centroid) if nb else np.shape(position)[1]
        self.mass = np.array([b.mass for b in bodies], float)
        self.node_body = np.asarray(node_body, dtype=np.int64)
        centroid = np.array([b.centroid for b in bodies], float).reshape(nb, dim)
        r0 = np.asarray(node_ref, float) - centroid[self.node_body]
        self.force_fn, self.dt, self.t, self.steps = force_fn, float(dt), 0.0, 0
        self.last_dt = self.dt
        self.gravity = np.zeros(dim) if gravity is None else np.asarray(gravity, float)
        self.fixed = np.zeros(nb, bool) if fixed is None else np.asarray(fixed, bool)
        n = len(self.node_body)
        if dim == 2:
            self.inertia = np.array([float(b.inertia) for b in bodies])
            self.r_body = r0
            # packed state: (x, y, angle), (vx, vy, omega), (fx, fy, torque); views keep the names
            self._pos, self._vel, self._load = np.zeros((nb, 3)), np.zeros((nb, 3)), np.zeros((nb, 3))
            self.x, self.theta = self._pos[:, :2], self._pos[:, 2]
            self.v, self.omega = self._vel[:, :2], self._vel[:, 2]
            self.force, self.torque = self._load[:, :2], self._load[:, 2]
            self.x[:] = np.asarray(position, float).reshape(nb, dim)
            self.theta[:] = np.asarray(orientation, float).reshape(nb)
            if omega is not None:
                self.omega[:] = np.asarray(omega, float).reshape(nb)
            # kick divisors (mass, mass, inertia); inf holds a fixed body: h F / inf = 0
            self._divisor = np.column_stack([self.mass, self.mass, self.inertia])
            self._divisor[self.fixed] = np.inf
            self._r_complex = r0[:, 0] + 1j * r0[:, 1]
            # rotation, centre, i omega, centre velocity per body, gathered to the nodes (rows stay
            # contiguous and products go to a separate buffer: numpy's strided or in-place complex
            # product takes another loop that rounds differently)
            self._body_rows = np.zeros((4, nb), complex)
            self._node_rows = np.zeros((4, n), complex)
            self._arm, self._xn, self._vn, self._moment = (np.zeros(n, complex) for _ in range(4))
            self._force_index = (2 * self.node_body[:, None] + np.arange(2)).ravel()
        else:
            self.x = np.array(position, float).reshape(nb, dim)
            self.inertia, axes = principal_frames(np.array([b.inertia for b in bodies], float).reshape(nb, 3, 3))
            # principal frame Q = R(q_user) P; node offsets in the principal frame
            self.r_body = np.einsum("nji,nj->ni", axes[self.node_body], r0)
            q_user = np.array(orientation, float).reshape(nb, 4)
            q_axes = np.array([matrix_to_quaternion(P) for P in axes]).reshape(nb, 4)
            self.q = quaternion_multiply(q_user / np.linalg.norm(q_user, axis=1, keepdims=True), q_axes)
            w_space = np.zeros((nb, 3)) if omega is None else np.array(omega, float).reshape(nb, 3)
            self.pi = self.inertia * np.einsum("nji,nj->ni", quaternion_to_matrix(self.q, normalise=False), w_space)
            self.v = np.zeros((nb, dim))
            self.force, self.torque = np.zeros((nb, dim)), np.zeros((nb, 3))
            self._xn3, self._vn3 = np.zeros((n, 3)), np.zeros((n, 3))  # node buffers of the kernel
            self._mass_divisor = np.where(self.fixed, np.inf, self.mass)[:, None]
            self._free = (~self.fixed).astype(float)[:, None]
        self._all = np.arange(n, dtype=np.int64)  # the nodes placed and summed without a plan
        self.r_max = np.zeros(nb)  # farthest contact node from each centroid (m)
        np.maximum.at(self.r_max, self.node_body, np.linalg.norm(self.r_body, axis=1))
        if velocity is not None:
            self.v[:] = np.asarray(velocity, float).reshape(nb, dim)
        self.hold_fixed()
        self.update_loads()

    def hold_fixed(self) -> None:
        """Zero the centre velocity and the spin of the fixed bodies."""
        self.v[self.fixed] = 0.0
        if self.dim == 2:
            self.omega[self.fixed] = 0.0
        else:
            self.pi[self.fixed] = 0.0

    @staticmethod
    def from_templates(templates: Sequence[GrainTemplate], types: Sequence[int], position: np.ndarray,
                       orientation: np.ndarray, **kwargs) -> "RigidSystem":
        """Grains of the given types (indices into ``templates``) at centroid ``position``.

        Sets ``node_volume``, ``node_mass`` (rho V) and ``node_type`` of the contact nodes; the
        other keyword arguments go to :class:`RigidSystem`.
        """
        types = np.asarray(types, dtype=np.int64)
        sizes = np.array([len(templates[t].points) for t in types])
        node_body = np.repeat(np.arange(len(types)), sizes)
        node_ref = np.vstack([templates[t].points for t in types])
        system = RigidSystem([templates[t].body for t in types], node_body, node_ref, position, orientation,
                             **kwargs)
        system.node_volume = np.concatenate([templates[t].volume for t in types])
        system.node_mass = np.concatenate([templates[t].volume * templates[t].rho for t in types])
        system.node_type = np.repeat(types, sizes)
        return system

    def set_force_fn(self, force_fn: ForceFn | None) -> None:
        """Set the nodal force callback and re-evaluate the loads of the current state."""
        self.force_fn = force_fn
        self.update_loads()

    # --- kinematics --------------------------------------------------------------------------
    def rotation(self) -> np.ndarray:
        """Rotation matrices (N, dim, dim) from the body (principal in 3D) frame to space."""
        if self.dim == 2:
            c, s = np.cos(self.theta), np.sin(self.theta)
            return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return quaternion_to_matrix(self.q, normalise=False)

    def angular_velocity(self) -> np.ndarray:
        """Space-frame angular velocities (N,) in 2D, (N, 3) in 3D (rad/s)."""
        if self.dim == 2:
            return self.omega
        return np.einsum("nij,nj->ni", self.rotation(), self.pi / self.inertia)

    def pose(self) -> np.ndarray:
        """A copy of the body poses (2D: x, y, angle per body; 3D: centre, then the quaternion), for
        :meth:`moved_since`."""
        return self._pos.copy() if self.dim == 2 else np.hstack([self.x, self.q])

    def moved_since(self, pose: np.ndarray) -> float:
        """An upper bound (m) on how far any contact node has moved since the bodies had ``pose``
        (:meth:`pose`): per body |c - c0| + 2 sin(phi/2) r_max, with phi the angle of the rotation
        between the two orientations and r_max the farthest node from the centroid."""
        if len(self.mass) == 0:
            return 0.0
        d = self.dim
        kernels = _kernels()
        if d == 2 and kernels is not None:
            return float(kernels.moved_since_2d(self._pos, pose, self.r_max))
        now = self.pose()
        shift = np.sqrt(((now[:, :d] - pose[:, :d]) ** 2).sum(axis=1))
        if d == 2:
            chord = 2.0 * np.abs(np.sin(0.5 * (now[:, 2] - pose[:, 2])))
        else:  # |vector part| of conj(q0) q = sin(phi/2)
            chord = 2.0 * np.linalg.norm(quaternion_multiply(pose[:, 3:] * [1.0, -1.0, -1.0, -1.0], now[:, 3:])[:, 1:],
                                         axis=1)
        return float((shift + chord * self.r_max).max())

    def _move_nodes_2d(self, live: np.ndarray | None = None) -> None:
        """Node positions, velocities and lever arms into the complex buffers (2D; the compiled
        loop places the nodes ``live`` only, when given)."""
        kernels = _kernels()
        if kernels is not None:
            kernels.move_nodes_2d(self._pos, self._vel, self.node_body, self.r_body, self._all if live is None else live,
                                  self._xn.view(float).reshape(-1, 2), self._vn.view(float).reshape(-1, 2))
            return
        rows = self._body_rows
        rows[0].real, rows[0].imag = np.cos(self.theta), np.sin(self.theta)
        rows[1].real, rows[1].imag = self.x[:, 0], self.x[:, 1]
        rows[2].imag = self.omega
        rows[3].real, rows[3].imag = self.v[:, 0], self.v[:, 1]
        g = np.take(rows, self.node_body, axis=1, out=self._node_rows)
        np.multiply(g[0], self._r_complex, out=self._arm)
        np.add(g[1], self._arm, out=self._xn)
        np.multiply(g[2], self._arm, out=self._vn)  # omega x arm = i omega arm
        np.add(g[3], self._vn, out=self._vn)

    def _move_nodes_3d(self, live: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Node positions and velocities (n, 3) of the current state (3D; the kernel writes them, of
        the nodes ``live`` only when given, into buffers allocated once, the numpy path returns
        new arrays)."""
        R = self.rotation()
        w = np.einsum("nij,nj->ni", R, self.pi / self.inertia)  # angular_velocity() without a second R
        kernels = _kernels()
        if kernels is not None:
            kernels.move_nodes_3d(self.x, self.v, R, w, self.node_body, self.r_body, self._all if live is None else live,
                                  self._xn3, self._vn3)
            return self._xn3, self._vn3
        b = self.node_body
        arm = np.einsum("nij,nj->ni", R[b], self.r_body)
        return self.x[b] + arm, self.v[b] + np.cross(w[b], arm)

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of the contact nodes, (n, dim) each (new arrays)."""
        if self.dim == 2:
            self._move_nodes_2d()
            return self._xn.view(float).reshape(-1, 2).copy(), self._vn.view(float).reshape(-1, 2).copy()
        xn, vn = self._move_nodes_3d()
        return xn.copy(), vn.copy()

    def update_loads(self) -> None:
        """Body forces (gravity plus the node forces of ``force_fn``) and torques of the current state."""
        if self.force_fn is None:
            self.force[:] = self.mass[:, None] * self.gravity[None, :]
            self.torque[:] = 0.0
            return
        plan = getattr(self.force_fn, "nodes_needed", None)
        live = plan(self) if plan is not None and _kernels() is not None else None
        if self.dim == 2:
            self._move_nodes_2d(live)
            n = len(self.node_body)
            xn, vn = self._xn.view(float).reshape(n, 2), self._vn.view(float).reshape(n, 2)
        else:
            xn, vn = self._move_nodes_3d(live)
        self.apply_node_forces(self.force_fn(xn, vn, self.t), xn, live)

    def apply_node_forces(self, f: np.ndarray, xn: np.ndarray, live: np.ndarray | None = None) -> None:
        """Body forces (gravity plus the nodal forces ``f``, N, (n, dim)) and the torques of ``f``
        acting at the contact node positions ``xn`` (m, (n, dim): those of the current state, as
        :meth:`node_state` gives them); ``live``: the compiled loops sum those nodes only (sorted
        indices; ``f`` is zero elsewhere)."""
        nb, dim = len(self.mass), self.dim
        weight = self.mass[:, None] * self.gravity[None, :]
        f = np.ascontiguousarray(f, dtype=float)
        kernels = _kernels()
        if dim == 2:
            if kernels is not None:
                kernels.loads_2d(xn, f, self._pos, self.node_body, self._all if live is None else live, weight,
                                 self._load)
                return
            # lever arm x - c from the positions; torque Im(conj(arm) f) = arm_x f_y - arm_y f_x
            n = len(self.node_body)
            lever = self._arm
            np.subtract(xn, self.x[self.node_body], out=lever.view(float).reshape(n, 2))
            np.conjugate(lever, out=lever)
            moment = np.multiply(lever, f.view(complex).reshape(n), out=self._moment)  # not in place: rounding
            np.add(weight, np.bincount(self._force_index, weights=f.reshape(-1), minlength=2 * nb).reshape(nb, 2),
                   out=self.force)
            self.torque[:] = np.bincount(self.node_body, weights=moment.imag, minlength=nb)
            return
        if kernels is not None:
            kernels.loads_3d(xn, f, self.x, self.node_body, self._all if live is None else live, weight, self.force,
                             self.torque)
            return
        arm = xn - self.x[self.node_body]
        self.force[:] = weight
        for k in range(dim):  # spatial dimension only
            self.force[:, k] += np.bincount(self.node_body, weights=f[:, k], minlength=nb)
        tn = np.cross(arm, f)
        for k in range(3):
            self.torque[:, k] = np.bincount(self.node_body, weights=tn[:, k], minlength=nb)

    # --- stepping ----------------------------------------------------------------------------
    def kick(self, h: float) -> None:
        """Advance the centre velocities and the spins by ``h`` seconds of the current loads (fixed
        bodies stay at rest)."""
        if self.dim == 2:
            self._vel += h * self._load / self._divisor
            return
        self.v += h * self.force / self._mass_divisor
        body_torque_kick(self.q, self.pi, self.torque * self._free, h)

    def drift(self, h: float) -> None:
        """Advance the centres and the orientations by ``h`` seconds of free motion (2D: constant
        velocities; 3D: the free-rotor flow)."""
        if self.dim == 2:
            self._pos += h * self._vel
            return
        self.x += h * self.v
        self.q = free_rotor_drift(self.q, self.pi, self.inertia, h)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt``, read at the start of each step (``last_dt``: the last
        step taken, s); the force callback may set ``dt`` for the next step."""
        for _ in range(n):
            h = self.last_dt = self.dt
            self.kick(0.5 * h)
            self.drift(h)
            self.t += h
            self.steps += 1
            self.update_loads()
            self.kick(0.5 * h)

    # --- checkpoints -------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Every float the next step reads, one row per body (checkpoints): 2D x, y, angle,
        vx, vy, omega, fx, fy, torque; 3D x (3), quaternion (4), v (3), body angular momentum
        (3), force (3), torque (3). Time and step count are ``t`` and ``steps``."""
        if self.dim == 2:
            return np.hstack([self._pos, self._vel, self._load])
        return np.hstack([self.x, self.q, self.v, self.pi, self.force, self.torque])

    def set_state(self, rows: np.ndarray) -> None:
        """Restore :meth:`state` rows (same body order), without evaluating the forces."""
        if self.dim == 2:
            self._pos[:], self._vel[:], self._load[:] = rows[:, 0:3], rows[:, 3:6], rows[:, 6:9]
            return
        self.x[:], self.q, self.v[:] = rows[:, 0:3], rows[:, 3:7].copy(), rows[:, 7:10]
        self.pi[:], self.force[:], self.torque[:] = rows[:, 10:13], rows[:, 13:16], rows[:, 16:19]

    # --- invariants --------------------------------------------------------------------------
    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy (J)."""
        trans = 0.5 * float((self.mass * (self.v**2).sum(axis=1)).sum())
        if self.dim == 2:
            return trans + 0.5 * float((self.inertia * self.omega**2).sum())
        return trans + 0.5 * float((self.pi**2 / self.inertia).sum())

    def momentum(self) -> np.ndarray:
        """Total linear momentum (kg m/s)."""
        return (self.mass[:, None] * self.v).sum(axis=0)

    def angular_momentum(self) -> np.ndarray | float:
        """Total angular momentum about the origin (kg m^2/s): scalar in 2D, (3,) in 3D."""
        mv = self.mass[:, None] * self.v
        if self.dim == 2:
            orbital = float((self.x[:, 0] * mv[:, 1] - self.x[:, 1] * mv[:, 0]).sum())
            return orbital + float((self.inertia * self.omega).sum())
        spin = np.einsum("nij,nj->ni", self.rotation(), self.pi)
        return np.cross(self.x, mv).sum(axis=0) + spin.sum(axis=0)
