r"""Modal grains: a rigid body plus elastic modal amplitudes in its floating (mean-axis) frame.

Kinematics
----------
Node *i* of a grain of centre :math:`c`, rotation :math:`R` and modal amplitudes :math:`q` is at

.. math:: x_i = c + R\,(X_i + \Phi_i q), \qquad
          \dot x_i = \dot c + \omega\times R(X_i + \Phi_i q) + R\,\Phi_i \dot q,

with :math:`X_i` its reference offset from the centre of mass and :math:`\Phi_i` its rows of the
mass-normalized modes (:class:`perifem.modal.modes.ModeSet`), which are M-orthogonal to the rigid
modes: the nodes' centre of mass is exactly :math:`c` and their linear momentum exactly
:math:`M\dot c`.

Dynamics
--------
Kinetic energy is taken block-diagonal: :math:`\tfrac12 M|\dot c|^2 + \tfrac12\omega\cdot I\omega +
\tfrac12|\dot q|^2`, with the undeformed lumped inertia :math:`I` (the terms neglected, inertia
change and Coriolis/centrifugal coupling, are of order :math:`|\Phi q|^2` and
:math:`\omega/\omega_1`). With the elastic energy :math:`\tfrac12\sum_k\omega_k^2 q_k^2` and the
contact forces :math:`f_i` (space frame) on the deformed nodes, the equations of motion are

.. math:: M\ddot c = \sum_i f_i + Mg, \qquad \dot{(I\omega)} = \sum_i (x_i - c)\times f_i, \qquad
          \ddot q_k + 2\zeta_k\omega_k\dot q_k + \omega_k^2 q_k = \sum_i \Phi_{ik}^T R^T f_i,

the generalized forces of the contact potential in the coordinates (c, R, q): an undamped grain
with conservative contacts conserves the sum of these energies and the contact energy.

Stepping: the kick/drift split of :class:`perifem.rigid.integrator.RigidSystem` for (c, R) (velocity
Verlet; 3D: the Dullweber-Leimkuhler-McLachlan rotor splitting), and for q: half kick, drift,
forces, half kick, the damping explicit in the first and implicit in the second half kick (each
mode is then the central-difference scheme of a damped oscillator). Stable step:
:math:`(2/\omega_k)(\sqrt{1+\zeta_k^2}-\zeta_k)` minimised over the retained modes
(:meth:`ModalSystem.modal_time_step`); the contact limit with the effective mass of a contact
node, :math:`1/m_{eff} = 1/M + |r|^2/I_{min} + \max_{|n|=1}|\Phi_i^T n|^2`
(:meth:`ModalSystem.contact_time_step`); and both together, :math:`2/\sqrt{\omega_{max}^2 +
n k/m_{eff}}` (:meth:`ModalSystem.time_step`), a bound on the coupled grain-and-springs system.

Strain: :meth:`ModalSystem.max_strain` gives each grain's largest linearized stretch of its strain
pairs (bonds or mesh edges) from its amplitudes, to compare with the critical stretch.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from perifem.contact.timestep import damped_limit
from perifem.modal.modes import ModeSet
from perifem.rigid.body import RigidBody, body_from_nodes
from perifem.rigid.integrator import RigidSystem

__all__ = ["ModalSystem", "contact_inverse_mass"]

ForceFn = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


def _principal_axes(inertia: np.ndarray) -> np.ndarray:
    """Principal axes P (columns, det +1) of a 3D inertia tensor, as the rigid integrator takes them."""
    _, P = np.linalg.eigh(inertia)
    if np.linalg.det(P) < 0:
        P[:, 2] *= -1
    return P


def _modal_compliance(ph: np.ndarray) -> np.ndarray:
    """Largest |Phi_i^T n|^2 over unit directions n (1/kg) of each node's mode rows ``ph`` (n, dim, k):
    the top eigenvalue of sum_k Phi_ik Phi_ik^T (at most its trace, sum_k |Phi_ik|^2)."""
    return np.linalg.eigvalsh(np.einsum("ndk,nek->nde", ph, ph))[:, -1] if ph.shape[2] else np.zeros(len(ph))


def _inverse_mass(mass: np.ndarray, inertia_min: np.ndarray, arm: np.ndarray, phi2: np.ndarray) -> np.ndarray:
    """Inverse effective mass (1/kg) of nodes at offsets ``arm`` (n, dim) from the centre of grains of
    ``mass`` (kg) and smallest principal moment ``inertia_min`` (kg m^2) whose mode rows have the
    modal compliance ``phi2`` (1/kg, :func:`_modal_compliance`): 1/M + |r|^2/I_min + max_n |Phi_i^T n|^2."""
    return 1.0 / mass + np.einsum("nd,nd->n", arm, arm) / inertia_min + phi2


def contact_inverse_mass(modes: ModeSet, body: RigidBody) -> float:
    """Largest inverse effective mass (1/kg) of a boundary node of a grain of ``modes`` and
    ``body`` (its mass, centroid and inertia), the one of :meth:`ModalSystem.contact_time_step`."""
    sel = modes.boundary
    arm = modes.points[sel] - body.centroid
    inertia = body.inertia if modes.dim == 2 else np.linalg.eigvalsh(body.inertia).min()
    phi2 = _modal_compliance(modes.phi.reshape(len(modes.points), modes.dim, modes.k)[sel])
    return float(_inverse_mass(np.full(len(arm), body.mass), np.full(len(arm), inertia), arm, phi2).max())


class ModalSystem:
    """Modal grains with contact nodes (see the module docstring).

    Parameters
    ----------
    modes : sequence of ModeSet
        One per grain type.
    types : ndarray (N,), int
        Type of each grain (index into ``modes``).
    position : ndarray (N, dim)
        Centres of mass (m).
    orientation : ndarray (N,) or (N, 4)
        2D angles (rad) or 3D unit quaternions (w, x, y, z) of the reference frames.
    velocity, omega : ndarray, optional
        Centre velocities (m/s) and angular velocities (rad/s; 3D in the space frame).
    zeta : float or sequence of ndarray
        Modal damping ratios: one value for all modes, or one array (k,) per type.
    nodes : {"boundary", "all"}
        Which nodes carry contact forces (``"all"`` for diagnostics).
    force_fn : callable, optional
        ``force_fn(x, v, t)`` -> nodal forces (n, dim) (N) on the contact nodes; ``x``, ``v`` are
        work arrays (copy what must be kept).
    gravity : array-like (dim,), optional
        m/s^2.
    dt : float, optional
        Time step (s); default 0.8 times :meth:`modal_time_step`.
    bodies : sequence of RigidBody, optional
        Mass, centroid and inertia of each mode set's grain (e.g. the exact ones of its mesh,
        :func:`perifem.rigid.body.body_from_mesh`); default: those of the lumped nodal masses.

    Attributes
    ----------
    q, qdot : ndarray (N, k_max)
        Modal amplitudes (m kg^1/2) and rates, zero-padded beyond each type's k.
    node_body : ndarray (n,)
        Grain of each contact node.
    node_index : ndarray (n,)
        Each contact node's index in its mode set's points.
    node_mass, node_volume : ndarray (n,)
        Lumped masses (kg) and volumes (m^dim) of the contact nodes.
    """

    def __init__(self, modes: Sequence[ModeSet], types: Sequence[int], position: np.ndarray,
                 orientation: np.ndarray, velocity: np.ndarray | None = None, omega: np.ndarray | None = None,
                 zeta: float | Sequence[np.ndarray] = 0.0, nodes: str = "boundary",
                 force_fn: ForceFn | None = None, gravity: Sequence[float] | None = None,
                 dt: float | None = None, bodies: Sequence[RigidBody] | None = None) -> None:
        if nodes not in ("boundary", "all"):
            raise ValueError(f"ModalSystem: nodes = {nodes!r} is not 'boundary' or 'all'")
        self.modes = list(modes)
        self.types = np.asarray(types, dtype=np.int64)
        self.dim = dim = self.modes[0].dim
        if any(m.dim != dim for m in self.modes):
            raise ValueError("ModalSystem: every mode set must have the same dimension")
        if len(self.types) == 0 or self.types.min() < 0 or self.types.max() >= len(self.modes):
            raise ValueError(f"ModalSystem: types must be indices into the {len(self.modes)} mode sets")
        nb = len(self.types)
        if bodies is None:
            bodies = [body_from_nodes(m.points, m.volume, m.rho) for m in self.modes]
        elif len(bodies) != len(self.modes):
            raise ValueError(f"ModalSystem: {len(bodies)} bodies for {len(self.modes)} mode sets")
        empty = np.zeros((0, dim))
        self.rigid = RigidSystem([bodies[t] for t in self.types], np.zeros(0, np.int64), empty, position,
                                 orientation, velocity=velocity, omega=omega, gravity=gravity)
        k_max = max(m.k for m in self.modes)
        self.k_max = k_max
        self.q, self.qdot = np.zeros((nb, k_max)), np.zeros((nb, k_max))
        self.omega_modes = np.zeros((nb, k_max))
        self.zeta = np.zeros((nb, k_max))
        # per type: every node's offset X and mode rows in the rigid integrator's body frame
        frames, self._mesh_frames = [], []
        for t, (m, b) in enumerate(zip(self.modes, bodies)):
            sel = m.boundary if nodes == "boundary" else np.ones(len(m.points), bool)
            X_all = m.points - b.centroid
            ph_all = m.phi.reshape(len(m.points), dim, m.k)
            if dim == 3:
                P = _principal_axes(b.inertia)
                X_all, ph_all = X_all @ P, np.einsum("de,ndk->nek", P, ph_all)
            z = np.full(m.k, float(zeta)) if np.ndim(zeta) == 0 else np.asarray(zeta[t], float)
            if z.shape != (m.k,) or np.any(z < 0):
                raise ValueError(f"ModalSystem: zeta of type {t} must be {m.k} values >= 0")
            frames.append((sel, X_all[sel], ph_all[sel], z))
            self._mesh_frames.append((X_all, np.ascontiguousarray(ph_all.reshape(len(m.points) * dim, m.k))))
        # nodes ordered by type, then grain: per type, one dense product maps amplitudes to nodes
        self._blocks = []
        node_body, node_index, X, volume, mass, phi2 = [], [], [], [], [], []
        first = 0
        for t, (sel, Xt, ph, z) in enumerate(frames):
            grains = np.flatnonzero(self.types == t)
            m = self.modes[t]
            self.omega_modes[grains, :m.k] = m.omega
            self.zeta[grains, :m.k] = z
            size = len(grains) * len(Xt)
            self._blocks.append((grains, m.k, slice(first, first + size),
                                 np.ascontiguousarray(ph.reshape(len(Xt) * dim, m.k))))
            first += size
            node_body.append(np.repeat(grains, len(Xt)))
            node_index.append(np.tile(np.flatnonzero(sel), len(grains)))
            X.append(np.tile(Xt, (len(grains), 1)))
            volume.append(np.tile(m.volume[sel], len(grains)))
            mass.append(np.tile(m.mass[sel], len(grains)))
            phi2.append(np.tile(_modal_compliance(ph), len(grains)))
        self.node_body, self.node_index = np.concatenate(node_body), np.concatenate(node_index)
        self.node_type = self.types[self.node_body]
        self._X = np.vstack(X)
        self.node_volume, self.node_mass = np.concatenate(volume), np.concatenate(mass)
        self._node_phi2 = np.concatenate(phi2)
        self._w2 = self.omega_modes**2
        self.force_fn = force_fn
        self.t, self.steps = 0.0, 0
        self.dt = 0.8 * self.modal_time_step() if dt is None else float(dt)
        if not self.dt > 0:
            raise ValueError(f"ModalSystem: dt = {self.dt} must be > 0")
        self._modal_force = np.zeros((nb, k_max))
        self._update_loads()

    # --- kinematics ------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of contact nodes."""
        return len(self.node_body)

    def _node_rotation(self, b: np.ndarray | None = None) -> np.ndarray:
        """(cos, sin) of the grain ``b`` of each node (default: the contact nodes'; 2D, (2, n)), or
        its rotation matrix (3D, (n, 3, 3))."""
        b = self.node_body if b is None else b
        if self.dim == 2:
            theta = self.rigid.theta
            return np.stack([np.cos(theta), np.sin(theta)])[:, b]
        return self.rigid.rotation()[b]

    def _rotate(self, R: np.ndarray, a: np.ndarray, inverse: bool = False) -> np.ndarray:
        """R a (or R^T a) per node, a (n, dim)."""
        if self.dim == 2:
            c, s = R[0], (-R[1] if inverse else R[1])
            return np.column_stack([c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1]])
        return np.einsum("nji,nj->ni" if inverse else "nij,nj->ni", R, a)

    def _modal_to_nodes(self, amplitudes: np.ndarray) -> np.ndarray:
        """Body-frame nodal displacements (n, dim) of modal amplitudes (N, k_max)."""
        out = np.empty((self.n, self.dim))
        for grains, k, nodes, ph in self._blocks:
            out[nodes] = (amplitudes[grains, :k] @ ph.T).reshape(-1, self.dim)
        return out

    def _placed(self, b: np.ndarray, X: np.ndarray, u: np.ndarray, udot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Space-frame positions and velocities of nodes of grains ``b`` with body-frame offsets
        ``X``, elastic displacements ``u`` and their rates ``udot`` (n, dim each)."""
        R = self._node_rotation(b)
        arm = self._rotate(R, X + u)
        w = self.rigid.angular_velocity()[b]
        spin = np.column_stack([-w * arm[:, 1], w * arm[:, 0]]) if self.dim == 2 else np.cross(w, arm)
        return self.rigid.x[b] + arm, self.rigid.v[b] + spin + self._rotate(R, udot)

    def node_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) of the contact nodes on the deformed grains, (n, dim)."""
        return self._placed(self.node_body, self._X, self._modal_to_nodes(self.q), self._modal_to_nodes(self.qdot))

    def mesh_node_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every node of every grain (not only the contact nodes) on the deformed grains, for outputs.

        Returns
        -------
        x, v : ndarray (m, dim)
            Positions (m) and velocities (m/s), grain by grain (ascending), each grain's nodes in
            the order of its mode set's points.
        grain, node : ndarray (m,)
            The grain of each row and its node index in the mode set's points.
        """
        parts = []
        for g, t in enumerate(self.types):
            X, ph = self._mesh_frames[t]
            k = self.modes[t].k
            parts.append((np.full(len(X), g), np.arange(len(X)), X, (ph @ self.q[g, :k]).reshape(-1, self.dim),
                          (ph @ self.qdot[g, :k]).reshape(-1, self.dim)))
        grain, node, X, u, udot = (np.concatenate(a) for a in zip(*parts))
        x, v = self._placed(grain, X, u, udot)
        return x, v, grain, node

    def _update_loads(self) -> None:
        """Loads of the current state: gravity, plus the nodal forces of ``force_fn`` when set."""
        if self.force_fn is None:
            self.collect_forces(None, None)
            return
        x, v = self.node_state()
        self.collect_forces(np.asarray(self.force_fn(x, v, self.t), dtype=float).reshape(-1, self.dim), x)

    def collect_forces(self, f: np.ndarray | None, x: np.ndarray | None) -> None:
        """Rigid forces, torques (gravity included) and modal forces from nodal forces.

        Parameters
        ----------
        f : ndarray (n, dim) or None
            Space-frame forces on the contact nodes (N); None: gravity only.
        x : ndarray (n, dim) or None
            The contact node positions these forces act at (:meth:`node_state` of the current state).
        """
        rig, nb, dim = self.rigid, len(self.types), self.dim
        rig.force[:] = rig.mass[:, None] * rig.gravity[None, :]
        if f is None:
            rig.torque[:] = 0.0
            self._modal_force[:] = 0.0
            return
        b = self.node_body
        arm = x - rig.x[b]
        for d in range(dim):
            rig.force[:, d] += np.bincount(b, weights=f[:, d], minlength=nb)
        if dim == 2:
            rig.torque[:] = np.bincount(b, weights=arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0], minlength=nb)
        else:
            tn = np.cross(arm, f)
            for d in range(3):
                rig.torque[:, d] = np.bincount(b, weights=tn[:, d], minlength=nb)
        f_body = self._rotate(self._node_rotation(), f, inverse=True)
        for grains, k, nodes, ph in self._blocks:
            self._modal_force[grains, :k] = f_body[nodes].reshape(len(grains), ph.shape[0]) @ ph

    # --- stepping --------------------------------------------------------------------------------
    def kick(self, h: float, implicit_damping: bool) -> None:
        """Kick of the velocities over ``h`` (s) by the current loads."""
        self.rigid._kick(h)
        acc = self._modal_force - self._w2 * self.q
        if implicit_damping:
            self.qdot[:] = (self.qdot + h * acc) / (1.0 + 2.0 * h * self.zeta * self.omega_modes)
        else:
            self.qdot += h * (acc - 2.0 * self.zeta * self.omega_modes * self.qdot)

    def drift(self, h: float) -> None:
        """Drift of the positions, orientations and amplitudes over ``h`` (s)."""
        self.rigid._drift(h)
        self.q += h * self.qdot

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt``."""
        h = self.dt
        for _ in range(n):
            self.kick(0.5 * h, implicit_damping=False)
            self.drift(h)
            self.t += h
            self.rigid.t = self.t
            self.steps += 1
            self._update_loads()
            self.kick(0.5 * h, implicit_damping=True)

    def set_force_fn(self, force_fn: ForceFn | None) -> None:
        """Set the nodal force callback and re-evaluate the loads."""
        self.force_fn = force_fn
        self._update_loads()

    def set_amplitudes(self, q: np.ndarray | None = None, qdot: np.ndarray | None = None) -> None:
        """Set modal amplitudes (N, k_max) and/or rates, and re-evaluate the loads."""
        if q is not None:
            self.q[:] = q
        if qdot is not None:
            self.qdot[:] = qdot
        active = self.omega_modes > 0
        self.q[~active], self.qdot[~active] = 0.0, 0.0
        self._update_loads()

    # --- checkpoint ------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Every float the next step reads, one row per grain (checkpoints): the rigid state with its
        last loads (:meth:`RigidSystem.state`), then the amplitudes, their rates and the last modal
        forces (k_max each). Time and step count are ``t`` and ``steps``."""
        return np.hstack([self.rigid.state(), self.q, self.qdot, self._modal_force])

    def restore(self, rows: np.ndarray, t: float, steps: int) -> None:
        """Set the rows of :meth:`state` (same grains), the time (s) and the step count, without
        evaluating the forces (that would advance the friction history once more): the run then
        continues bit for bit."""
        rows = np.asarray(rows, float)
        k = self.k_max
        width = rows.shape[1] - 3 * k if rows.ndim == 2 else -1
        if rows.shape[0] != len(self.types) or width != self.rigid.state().shape[1]:
            raise ValueError(f"ModalSystem.restore: state rows of shape {rows.shape}, expected "
                             f"({len(self.types)}, {self.rigid.state().shape[1] + 3 * k})")
        self.rigid.set_state(rows[:, :width])
        self.q[:], self.qdot[:], self._modal_force[:] = (rows[:, width + i * k:width + (i + 1) * k] for i in range(3))
        self.t, self.steps = float(t), int(steps)
        self.rigid.t = self.t

    # --- step limits -----------------------------------------------------------------------------
    def modal_time_step(self) -> float:
        """Stable step of the retained modes (s), min over modes of (2/w)(sqrt(1+zeta^2) - zeta)."""
        w, z = self.omega_modes.ravel(), self.zeta.ravel()
        return min((damped_limit(float(a), float(b)) for a, b in zip(w[w > 0], z[w > 0])), default=np.inf)

    def _contact_omega2(self, k_pair: float, n_springs: int) -> float:
        """Largest n k / m_eff over the contact nodes (1/s^2), 1/m_eff = 1/M + |r|^2/I_min + max_n |Phi_i^T n|^2."""
        b = self.node_body
        rig = self.rigid
        inertia = rig.inertia if self.dim == 2 else rig.inertia.min(axis=1)
        inv_m = _inverse_mass(rig.mass[b], inertia[b], self._X, self._node_phi2)
        return float(n_springs * k_pair * inv_m.max())

    def contact_time_step(self, k_pair: float, n_springs: int, zeta: float = 0.0) -> float:
        """Stable step (s) of ``n_springs`` node springs of stiffness ``k_pair`` (N/m) on one contact
        node of a grain against a fixed wall, alone: omega^2 = n k / m_eff (the largest over nodes);
        ``zeta``: the pair damping ratio on m_eff."""
        return damped_limit(math.sqrt(self._contact_omega2(k_pair, n_springs)), zeta)

    def time_step(self, k_pair: float, n_springs: int, zeta: float = 0.0) -> float:
        """Stable step (s) of the retained modes and the contact springs together (undamped bound).

        The stiffness of the grain in its mass-normalized coordinates is the modal diagonal plus the
        contact springs, so (Weyl) its largest eigenvalue is at most
        omega_max^2 + n k / m_eff; the step is the damped central-difference limit of that
        frequency with the larger of ``zeta`` and the modal damping ratios.
        """
        w2 = float(self._w2.max(initial=0.0)) + self._contact_omega2(k_pair, n_springs)
        return damped_limit(math.sqrt(w2), max(float(zeta), float(self.zeta.max(initial=0.0))))

    # --- invariants and diagnostics --------------------------------------------------------------
    def modal_energy(self) -> tuple[float, float]:
        """(kinetic, elastic) energy of the modes (J): sum qdot^2/2, sum w^2 q^2/2."""
        return 0.5 * float((self.qdot**2).sum()), 0.5 * float((self._w2 * self.q**2).sum())

    def grain_energy(self) -> tuple[np.ndarray, np.ndarray]:
        """Per grain (N,): rigid-body kinetic energy, and modal (kinetic + elastic) energy (J)."""
        rig = self.rigid
        rigid = 0.5 * rig.mass * (rig.v**2).sum(axis=1)
        rigid += 0.5 * rig.inertia * rig.omega**2 if self.dim == 2 else 0.5 * (rig.pi**2 / rig.inertia).sum(axis=1)
        return rigid, 0.5 * (self.qdot**2 + self._w2 * self.q**2).sum(axis=1)

    def energy(self) -> float:
        """Rigid kinetic plus modal kinetic and elastic energy (J); gravity and contact excluded."""
        return self.rigid.kinetic_energy() + sum(self.modal_energy())

    def momentum(self) -> np.ndarray:
        """Linear momentum of the rigid parts (kg m/s), equal to the nodes' total momentum."""
        return self.rigid.momentum()

    def angular_momentum(self) -> np.ndarray | float:
        """Angular momentum of the rigid parts about the origin (kg m^2/s)."""
        return self.rigid.angular_momentum()

    def max_strain(self) -> np.ndarray:
        """Largest linearized stretch of each grain's strain pairs (N,), dimensionless."""
        out = np.zeros(len(self.types))
        for t, m in enumerate(self.modes):
            sel = self.types == t
            if sel.any() and m.k:
                out[sel] = np.abs(self.q[sel, :m.k] @ m.stretch_matrix.T).max(axis=1)
        return out
