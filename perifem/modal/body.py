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

Stepping
--------
A splitting into the free motion and the contact kicks (the impulse method): half kick of
(c, R) and of :math:`\dot q` by the loads, the free drift over the step (velocity Verlet of
:class:`perifem.rigid.integrator.RigidSystem` for (c, R); 3D: the Dullweber-Leimkuhler-McLachlan
rotor splitting) together with the *exact* propagator of each damped modal oscillator
(:func:`oscillator_flow`), the loads, half kick. Free modes are exact at any step, and the
modal damping sets no limit. With ``mass_scale`` = mu every modal mass is mu (the rates kicked by
force / mu, the modes ringing at omega / sqrt(mu), static compliance kept, modal kinetic energy
mu qdot^2 / 2); in the bound below a mode then weighs c_k / mu at the frequency omega_k / sqrt(mu).

Stable step. Per degree of freedom *j* (rigid or modal, mass-normalized) the free map is
:math:`q' = a_j q + b_j \dot q`, :math:`\dot q' = c_j q + a_j \dot q` (rigid: :math:`a = 1,
b = h`; undamped mode: :math:`a = \cos\xi_j`, :math:`b = \sin\xi_j/\omega_j`,
:math:`\xi_j = h\omega_j`), so the undamped scheme on contact springs of stiffness matrix
:math:`K \ge 0` is the two-step recursion :math:`q_{n+1} + q_{n-1} = (2a - hbK)q_n`. Where
every :math:`b_j > 0` (:math:`\xi_j < \pi`) this is the symmetric pencil
:math:`B^{-1}(q_{n+1} + q_{n-1}) = (2aB^{-1} - hK)q_n`: stable iff
:math:`h^2\lambda_{max}(C^{1/2}KC^{1/2}) \le 4`, with the compliance weights
:math:`c_j = 2b_j/(h(1+a_j))`: 1 for the rigid motion, :math:`2\tan(\xi/2)/\xi` for a mode
(:func:`mode_weight`: 1.09 at :math:`\xi = 1`, 1.56 at 2, unbounded at :math:`\pi`, where the
impulse method resonates). For one contact node the largest eigenvalue is at most
:math:`n k` times the effective inverse mass

.. math:: \frac1M + \frac{|r|^2}{I_{min}} + \max_{|n|=1} \sum_k c_k\,(\Phi_{ik}^T n)^2,

and :math:`h^2` times it increases with *h*: the step is the largest *h* with
:math:`h^2 n k / m_{eff}(h) \le 4` (:func:`contact_step`), no mode turning more than
``MAX_PHASE`` per step (:meth:`ModalSystem.contact_time_step`): a bound on the contact springs
with the modes' compliance, not on the mode frequencies themselves (a run keeps only the modes
that this step resolves, :func:`perifem.solver.modal_run.modal_time_step`). It is checked
against the spectral radius of the linearized step map in the tests.

Strain: :meth:`ModalSystem.max_strain` gives each grain's largest linearized stretch of its strain
pairs (bonds or mesh edges) from its amplitudes, to compare with the critical stretch.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np

from perifem.compiled import kernel_loader, optional_kernels
from perifem.contact.timestep import damped_limit
from perifem.modal.modes import ModeSet
from perifem.rigid.body import RigidBody, body_from_nodes
from perifem.rigid.integrator import RigidSystem

__all__ = ["ModalSystem", "contact_inverse_mass", "contact_step", "mode_weight", "oscillator_flow", "spring_step_map",
           "MAX_PHASE"]

ForceFn = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


def _principal_axes(inertia: np.ndarray) -> np.ndarray:
    """Principal axes P (columns, det +1) of a 3D inertia tensor, as the rigid integrator takes them."""
    _, P = np.linalg.eigh(inertia)
    if np.linalg.det(P) < 0:
        P[:, 2] *= -1
    return P


#: Largest phase (rad) a retained mode turns per step: the response of a mode to the contact kicks
#: is that of a smooth force to within c - 1 = 9 % (:func:`mode_weight`).
MAX_PHASE = 1.0


@kernel_loader
def _kernels() -> Any:
    """The numba loops of the 2D step (:mod:`perifem.modal._compiled`), or None when numba is not
    importable or the numpy kernel is chosen (``[solver] kernel``, else ``PERIFEM_MODAL_KERNEL``)."""
    return optional_kernels("perifem.modal._compiled", "PERIFEM_MODAL_KERNEL")


def mode_weight(omega: np.ndarray, h: float) -> np.ndarray:
    """Compliance weights c = 2 tan(xi/2) / xi (xi = h omega) of modes ``omega`` (rad/s) on contacts
    stepped with ``h`` (s) (see the module docstring): 1 for ``h = 0``, inf from xi = pi."""
    xi = h * np.asarray(omega, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(xi > 0, 2.0 * np.tan(0.5 * xi) / xi, 1.0)
    return np.where(xi < np.pi, c, np.inf)


def _modal_compliance(ph: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Largest sum_k weight_k (Phi_ik^T n)^2 over unit directions n (1/kg) of each node's mode rows
    ``ph`` (n, dim, k): the top eigenvalue of sum_k weight_k Phi_ik Phi_ik^T."""
    if not ph.shape[2]:
        return np.zeros(len(ph))
    if not np.all(np.isfinite(weight)):  # a mode turned by pi or more per step: no bound
        return np.full(len(ph), np.inf)
    return np.linalg.eigvalsh(np.einsum("ndk,k,nek->nde", ph, weight, ph))[:, -1]


def contact_inverse_mass(modes: ModeSet, body: RigidBody, h: float = 0.0, mass_scale: float = 1.0) -> float:
    """Largest inverse effective mass (1/kg) of a boundary node of a grain of ``modes`` and ``body``
    (its mass, centroid and inertia) on a contact stepped with ``h`` (s):
    1/M + |r|^2/I_min + max_n sum_k (c_k / mu) (Phi_ik^T n)^2 with the weights c_k of
    :func:`mode_weight` at the frequencies omega_k / sqrt(mu) of the modal masses ``mass_scale`` = mu
    (``h = 0``: every mode's compliance once). ``h^2`` times it increases with ``h``."""
    sel = modes.boundary
    arm = modes.points[sel] - body.centroid
    inertia = body.inertia if modes.dim == 2 else np.linalg.eigvalsh(body.inertia).min()
    ph = modes.phi.reshape(len(modes.points), modes.dim, modes.k)[sel]
    phi2 = _modal_compliance(ph, mode_weight(modes.omega / math.sqrt(mass_scale), h) / mass_scale)
    return float((1.0 / body.mass + np.einsum("nd,nd->n", arm, arm) / inertia + phi2).max())


def contact_step(stiffness: float, inverse_mass: Callable[[float], float], zeta: float = 0.0,
                 h_max: float = math.inf) -> float:
    """Largest step h <= ``h_max`` (s) with h sqrt(stiffness inverse_mass(h)) <= 2 (sqrt(1 + zeta^2) - zeta).

    Parameters
    ----------
    stiffness : float
        n k: the springs on one contact node (N/m).
    inverse_mass : callable
        ``inverse_mass(h)`` (1/kg), with h^2 inverse_mass(h) increasing (:func:`contact_inverse_mass`
        or a sum of two), at least that of the rigid grain.
    zeta : float
        Damping ratio of the springs' dashpots.
    h_max : float
        Largest step asked (s), e.g. ``MAX_PHASE`` over the highest mode.
    """
    target = 2.0 * (math.sqrt(1.0 + zeta * zeta) - zeta)

    def stable(h: float) -> bool:
        return h * math.sqrt(stiffness * inverse_mass(h)) <= target

    hi = min(h_max, damped_limit(math.sqrt(stiffness * inverse_mass(0.0)), zeta))  # c >= 1: an upper bound
    if not math.isfinite(hi) or inverse_mass(hi) <= inverse_mass(0.0) or stable(hi):
        return hi  # without modes: the rigid grain's step as such
    lo = 0.0
    for _ in range(200):  # bisection: stable at lo, not at hi
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        if hi - lo <= 1e-13 * hi:
            break
    return lo


def oscillator_flow(omega: np.ndarray, zeta: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """Exact propagator over ``h`` (s) of the damped oscillators q'' + 2 zeta omega q' + omega^2 q = 0.

    Returns (a, b, c, d), arrays of the shape of ``omega`` (rad/s) and ``zeta``:
    q(h) = a q + b q', q'(h) = c q + d q'. Under-, critically and over-damped alike (from the
    exponentials of the two roots, whose real parts are never positive); omega = 0: a free drift.
    """
    omega, zeta = np.broadcast_arrays(np.asarray(omega, float), np.asarray(zeta, float))
    decay = zeta * omega
    s = omega * np.sqrt((zeta * zeta - 1.0).astype(complex))  # the roots are -decay +- s
    ep, em = np.exp((s - decay) * h), np.exp((-s - decay) * h)
    ech = 0.5 * (ep + em)  # exp(-decay h) cosh(s h)
    small = np.abs(s * h) < 1e-4
    safe = np.where(small, 1.0, s)
    esh = np.where(small, np.exp(-decay * h) * h * (1.0 + (s * h) ** 2 / 6.0), 0.5 * (ep - em) / safe)  # e sinh(sh)/s
    a, b = (ech + decay * esh).real, esh.real
    c, d = (-omega * omega * esh).real, (ech - decay * esh).real
    return a, b, c, d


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
    dt : float
        Time step (s), e.g. a fraction of :meth:`contact_time_step` (required; any step is stable
        for the modes themselves).
    bodies : sequence of RigidBody, optional
        Mass, centroid and inertia of each mode set's grain (e.g. the exact ones of its mesh,
        :func:`perifem.rigid.body.body_from_mesh`); default: those of the lumped nodal masses.
    mass_scale : float
        mu >= 1: every modal mass times mu, mu qdd + 2 zeta sqrt(mu) omega qd + omega^2 q = force
        (frequencies omega / sqrt(mu), damping ratios and static compliance kept; modal kinetic
        energy mu qdot^2 / 2). 1: the grain's own modes.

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
                 dt: float | None = None, bodies: Sequence[RigidBody] | None = None,
                 mass_scale: float = 1.0) -> None:
        if nodes not in ("boundary", "all"):
            raise ValueError(f"ModalSystem: nodes = {nodes!r} is not 'boundary' or 'all'")
        if not mass_scale >= 1.0:
            raise ValueError(f"ModalSystem: mass_scale = {mass_scale} must be >= 1")
        self.mass_scale = float(mass_scale)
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
        node_body, node_index, X, volume, mass = [], [], [], [], []
        first = 0
        for t, (sel, Xt, ph, z) in enumerate(frames):
            grains = np.flatnonzero(self.types == t)
            m = self.modes[t]
            self.omega_modes[grains, :m.k] = m.omega
            self.zeta[grains, :m.k] = z
            size = len(grains) * len(Xt)
            if size:  # a type without grains here (a rank may hold none of it) has no block
                self._blocks.append((grains, m.k, slice(first, first + size),
                                     np.ascontiguousarray(ph.reshape(len(Xt) * dim, m.k))))
            first += size
            node_body.append(np.repeat(grains, len(Xt)))
            node_index.append(np.tile(np.flatnonzero(sel), len(grains)))
            X.append(np.tile(Xt, (len(grains), 1)))
            volume.append(np.tile(m.volume[sel], len(grains)))
            mass.append(np.tile(m.mass[sel], len(grains)))
        self.node_body, self.node_index = np.concatenate(node_body), np.concatenate(node_index)
        self.node_type = self.types[self.node_body]
        self._X = np.vstack(X)
        self._xn, self._vn = np.empty((len(self._X), dim)), np.empty((len(self._X), dim))  # contact state buffers
        self._work = np.empty((3, len(self._X), dim))  # elastic displacements, rates, body-frame forces
        self.node_volume, self.node_mass = np.concatenate(volume), np.concatenate(mass)
        self._bodies = list(bodies)
        self._w2 = self.omega_modes**2
        self.force_fn = force_fn
        self.t, self.steps = 0.0, 0
        if dt is None:
            raise ValueError("ModalSystem: dt is required (e.g. a fraction of contact_time_step)")
        self.dt = dt
        self._modal_force = np.zeros((nb, k_max))
        self._update_loads()

    @property
    def dt(self) -> float:
        """Time step (s); setting it recomputes the modal propagators."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        value = float(value)
        if not value > 0:
            raise ValueError(f"ModalSystem: dt = {value} must be > 0")
        self._dt = value
        self._flow = oscillator_flow(self.omega_modes / math.sqrt(self.mass_scale), self.zeta, value)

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

    def _modal_to_nodes(self, amplitudes: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Body-frame nodal displacements (n, dim) of modal amplitudes (N, k_max) (into ``out``)."""
        out = np.empty((self.n, self.dim)) if out is None else out
        for grains, k, nodes, ph in self._blocks:  # in place: the block of a type's nodes is contiguous
            np.matmul(amplitudes[grains, :k], ph.T, out=out[nodes].reshape(len(grains), -1))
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
        """Positions (m) and velocities (m/s) of the contact nodes on the deformed grains, (n, dim) (new arrays)."""
        x, v = self._contact_state()
        return x.copy(), v.copy()

    def _contact_state(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`node_state` in work arrays (2D with the numba loops: buffers overwritten each call)."""
        kernels = _kernels() if self.dim == 2 else None
        if kernels is None:
            return self._placed(self.node_body, self._X, self._modal_to_nodes(self.q), self._modal_to_nodes(self.qdot))
        u, udot = self._modal_to_nodes(self.q, self._work[0]), self._modal_to_nodes(self.qdot, self._work[1])
        kernels.place_nodes_2d(self.rigid._pos, self.rigid._vel, self.node_body, self._X, u, udot, self._xn, self._vn)
        return self._xn, self._vn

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
        x, v = self._contact_state()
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
        rig, dim = self.rigid, self.dim
        rig.force[:] = rig.mass[:, None] * rig.gravity[None, :]
        if f is None:
            rig.torque[:] = 0.0
            self._modal_force[:] = 0.0
            return
        kernels = _kernels() if dim == 2 else None
        if kernels is not None:
            f_body = self._work[2]
            kernels.loads_2d(x, np.ascontiguousarray(f), rig._pos, self.node_body, rig._load[:, :2].copy(), rig._load,
                             f_body)
        else:
            self._loads(f, x)
            f_body = self._rotate(self._node_rotation(), f, inverse=True)
        for grains, k, nodes, ph in self._blocks:
            self._modal_force[grains, :k] = f_body[nodes].reshape(len(grains), ph.shape[0]) @ ph

    def _loads(self, f: np.ndarray, x: np.ndarray) -> None:
        """Rigid forces (gravity set) and torques of nodal forces ``f`` at ``x`` (numpy path)."""
        rig, nb, dim = self.rigid, len(self.types), self.dim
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

    # --- stepping --------------------------------------------------------------------------------
    def kick(self, h: float) -> None:
        """Kick of the rigid velocities and the modal rates over ``h`` (s) by the current loads."""
        self.rigid.kick(h)
        self.qdot += (h / self.mass_scale) * self._modal_force

    def drift(self) -> None:
        """Free motion over ``dt``: the rigid drift and the exact damped flow of every mode."""
        self.rigid.drift(self._dt)
        a, b, c, d = self._flow
        self.q[:], self.qdot[:] = a * self.q + b * self.qdot, c * self.q + d * self.qdot

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt``: half kick, drift, loads, half kick."""
        h = self._dt
        for _ in range(n):
            self.kick(0.5 * h)
            self.drift()
            self.t += h
            self.rigid.t = self.t
            self.steps += 1
            self._update_loads()
            self.kick(0.5 * h)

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

    # --- step limit ------------------------------------------------------------------------------
    def contact_time_step(self, k_pair: float, n_springs: int, zeta: float = 0.0) -> float:
        """Stable step (s) of ``n_springs`` node springs of stiffness ``k_pair`` (N/m) on one contact
        node of a grain against a fixed wall, its highest mode turning at most ``MAX_PHASE`` per
        step: :func:`contact_step` with the node's effective inverse mass
        (:func:`contact_inverse_mass`), the smallest over the grain types; ``zeta``: the pair
        damping ratio."""
        mu = self.mass_scale
        return min(contact_step(n_springs * k_pair, lambda h, m=m, b=b: contact_inverse_mass(m, b, h, mu), zeta,
                                MAX_PHASE * math.sqrt(mu) / m.omega.max() if m.k else math.inf)
                   for m, b in zip(self.modes, self._bodies))

    # --- invariants and diagnostics --------------------------------------------------------------
    def modal_energy(self) -> tuple[float, float]:
        """(kinetic, elastic) energy of the modes (J): sum mu qdot^2/2, sum w^2 q^2/2."""
        return 0.5 * self.mass_scale * float((self.qdot**2).sum()), 0.5 * float((self._w2 * self.q**2).sum())

    def static_energy(self, f: np.ndarray, modes: Sequence[ModeSet] | None = None) -> np.ndarray:
        """Per grain (N,): strain energy (J) of the static solution of a mode set under nodal forces.

        At rest under space-frame forces ``f`` on the contact nodes, each mode balances its load,
        w_k^2 q_k = phi_k^T R^T f (uniform gravity and the rigid-body acceleration load no mode: the
        modes are mass-orthogonal to the rigid ones), with strain energy
        sum_k (phi_k^T R^T f)^2 / (2 w_k^2). With the retained modes (the default) this is the
        energy a settled grain must reach; with more modes of the same meshes, the gap is the
        static compliance the retained ones miss (residual flexibility).

        Parameters
        ----------
        f : ndarray (n, dim)
            Forces on the contact nodes (N; N/m in 2D), in the order of :meth:`node_state`.
        modes : sequence of ModeSet, optional
            Per grain type, modes of the same reference mesh (default: the retained ones).
        """
        modes = self.modes if modes is None else list(modes)
        dim = self.dim
        if len(modes) != len(self.modes) or any(not np.array_equal(m.points, r.points) for m, r in zip(modes, self.modes)):
            raise ValueError("ModalSystem.static_energy: modes must be one set per grain type, on the same meshes")
        f_body = self._rotate(self._node_rotation(), np.asarray(f, float).reshape(self.n, dim), inverse=True)
        out = np.zeros(len(self.types))
        for t, m in enumerate(modes):
            grains = np.flatnonzero(self.types == t)
            on = self.types[self.node_body] == t
            if not len(grains) or not m.k:
                continue
            fb = f_body[on]
            if dim == 3:  # back from the principal axes to the mesh frame of the modes
                fb = fb @ _principal_axes(self._bodies[t].inertia).T
            load = np.zeros((len(grains), len(m.points) * dim))
            rows = np.searchsorted(grains, self.node_body[on])
            for d in range(dim):
                np.add.at(load, (rows, self.node_index[on] * dim + d), fb[:, d])
            out[grains] = 0.5 * ((load @ m.phi) ** 2 / m.omega**2).sum(axis=1)
        return out

    def grain_energy(self) -> tuple[np.ndarray, np.ndarray]:
        """Per grain (N,): rigid-body kinetic energy, and modal (kinetic + elastic) energy (J)."""
        rig = self.rigid
        rigid = 0.5 * rig.mass * (rig.v**2).sum(axis=1)
        rigid += 0.5 * rig.inertia * rig.omega**2 if self.dim == 2 else 0.5 * (rig.pi**2 / rig.inertia).sum(axis=1)
        return rigid, 0.5 * (self.mass_scale * self.qdot**2 + self._w2 * self.q**2).sum(axis=1)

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


def spring_step_map(s: ModalSystem, node: int, k_pair: float, h: float) -> np.ndarray:
    """The linearized step map (2 n, 2 n) of the first grain of a 2D :class:`ModalSystem` held by an
    isotropic spring ``k_pair`` (N/m) at contact node ``node``, over a step ``h`` (s), in the
    mass-normalized coordinates (centre, angle, amplitudes) and their rates: its spectral radius is
    1 where the scheme is stable (a check of :func:`contact_step`)."""
    modes, body = s.modes[0], s.rigid
    X = s._X[node]
    ph = modes.phi.reshape(len(modes.points), 2, modes.k)[s.node_index[node]]
    scale = np.concatenate([np.full(2, body.mass[0] ** -0.5), [body.inertia[0] ** -0.5], np.ones(modes.k)])
    J = np.hstack([np.eye(2), [[-X[1]], [X[0]]], ph]) * scale
    n = 3 + modes.k
    a, b, c, d = oscillator_flow(np.concatenate([np.zeros(3), modes.omega]), np.zeros(n), h)
    free = np.block([[np.diag(a), np.diag(b)], [np.diag(c), np.diag(d)]])
    kick = np.eye(2 * n)
    kick[n:, :n] = -0.5 * h * k_pair * (J.T @ J)
    return kick @ free @ kick
