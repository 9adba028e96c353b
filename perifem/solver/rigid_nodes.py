r"""Rigid grains inside a peridynamic run (mixed scenes, 2D and 3D): nodes that move as one body.

In a scene with rigid and peridynamic grain types, the rigid grains keep their nodes (contact
happens node to node, as for every grain) but carry no bonds: after each force evaluation the
nodal forces of a rigid grain are summed into its force F and torque T about its centre of mass
(lever arms r = x - c), and the body is stepped with the same velocity-Verlet (leapfrog)
splitting as the nodes, the splitting of the all-rigid integrator (:mod:`perifem.rigid.integrator`):

    half kick   V += dt/2 (F/M + g),  spin += dt/2 T
    drift       c += dt V,            orientation: exact rotation over dt
    place       x = c + R r0,         v = V + w x (x - c)

with M the sum of the nodal masses m and r0 the nodes' offsets from the centre in the body frame.

* 2D: angle theta (R(theta) r0, r0 the offsets at the start), spin I w with
  :math:`I = \sum m |r_0|^2`, constant, so the rotation theta += dt w is exact.
* 3D: unit quaternion q of the principal frame, body-frame angular momentum :math:`\pi`, the exact
  inertia tensor of the nodes :math:`J = \sum m (|r|^2 \mathbb 1 - r r^T)` with principal moments
  :math:`I_k` and axes P (r0 = P^T r at the start, so R(q) = P then): the torque kicks
  :math:`\pi += h Q^T T` and the drift is the free-rotor splitting
  :math:`R_1(h/2) R_2(h/2) R_3(h) R_2(h/2) R_1(h/2)` of the all-rigid 3D bodies
  (:func:`~perifem.rigid.integrator.body_torque_kick`, :func:`~perifem.rigid.integrator.free_rotor_drift`),
  which conserves the space angular momentum :math:`Q\pi` exactly; w = Q (pi / I).

Since :math:`\sum m r = 0` and the inertia is that of the nodes themselves, the nodal kinetic
energy :math:`\frac12\sum m |V + w \times r|^2` of a rigid grain equals its rigid-body energy
:meth:`RigidGrains.energy`, :math:`\frac12 M|V|^2 + \frac12 I w^2` (2D) or
:math:`\frac12 M|V|^2 + \frac12\sum_k \pi_k^2/I_k` (3D), to rounding, and so do its momentum and
angular momentum: every diagnostic of the stepper holds unchanged. Grains are whole per rank, so
every body is stepped by the rank that owns it (a rank may own none).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from perifem.mesh.rotations import matrix_to_quaternion, quaternion_to_matrix
from perifem.rigid.integrator import body_torque_kick, free_rotor_drift, principal_frames

__all__ = ["RigidGrains", "PlanarRigidGrains", "SpatialRigidGrains", "rigid_grains"]


class RigidGrains(ABC):
    """The rigid grains of one rank, as bodies over their nodes (module docstring): the
    translation and the bookkeeping shared by 2D and 3D; the rotation is the subclass's.

    Parameters
    ----------
    x, v : ndarray (n, dim)
        Initial node positions (m) and velocities (m/s) of all owned nodes.
    mass : ndarray (n,)
        Nodal masses (kg; per unit thickness in 2D).
    grain : ndarray (n,), int
        Global grain id of every owned node.
    rigid_grain : ndarray (n_grains,), bool
        Which global grains are rigid.

    Attributes
    ----------
    c, V, F : ndarray (n_rigid, dim)
        Centres of mass (m), their velocities (m/s), the nodal force sums of the last evaluation (N).
    """

    #: names of the state arrays, in the order of :meth:`state` (subclasses)
    fields: tuple[str, ...] = ()

    def __init__(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray, grain: np.ndarray,
                 rigid_grain: np.ndarray) -> None:
        self.dim = dim = x.shape[1]
        self.nodes = np.flatnonzero(np.asarray(rigid_grain, bool)[grain])
        self.gid, self.local = np.unique(grain[self.nodes], return_inverse=True)
        self.m = m = mass[self.nodes]
        self.M = np.bincount(self.local, weights=m, minlength=self.n)
        xn, vn = x[self.nodes], v[self.nodes]
        self.c = self._sum(m[:, None] * xn) / self.M[:, None]
        self.r0 = xn - self.c[self.local]
        self.V = self._sum(m[:, None] * vn) / self.M[:, None]
        self.F = np.zeros((self.n, dim))
        self._start_rotation(vn - self.V[self.local])
        self.r = self._offsets()

    @property
    def n(self) -> int:
        """Number of rigid grains on this rank."""
        return len(self.gid)

    def _sum(self, values: np.ndarray) -> np.ndarray:
        """Per-grain sums (n_rigid, k) of nodal values (n_nodes, k)."""
        return np.stack([np.bincount(self.local, weights=values[:, d], minlength=self.n)
                         for d in range(values.shape[1])], 1).reshape(self.n, values.shape[1])

    def collect(self, f: np.ndarray) -> None:
        """Sum the nodal forces (N) of the last evaluation into body forces and torques."""
        fn = f[self.nodes]
        self.F = self._sum(fn)
        self._collect_torque(fn)

    def kick(self, h: float, gravity: np.ndarray) -> None:
        """Advance the body velocities by ``h`` seconds with the collected loads and gravity."""
        self.V += h * (self.F / self.M[:, None] + gravity)
        self._kick_spin(h)

    def drift(self, dt: float) -> None:
        """Advance centres and orientations by ``dt`` seconds."""
        self.c += dt * self.V
        self._rotate(dt)
        self.r = self._offsets()

    def place(self, x: np.ndarray, v: np.ndarray, positions: bool = True) -> None:
        """Write the rigid nodes' positions (optionally) and velocities into ``x``, ``v``."""
        if positions:
            x[self.nodes] = self.c[self.local] + self.r
        v[self.nodes] = self.V[self.local] + self._spin_velocity()

    def energy(self) -> np.ndarray:
        """Rigid-body kinetic energy (J) of each grain on this rank, (n_rigid,): translation plus
        rotation (equal to the grain's nodal kinetic energy, module docstring)."""
        return 0.5 * self.M * np.einsum("nd,nd->n", self.V, self.V) + self._spin_energy()

    def _widths(self) -> list[int]:
        return [1 if getattr(self, name).ndim == 1 else getattr(self, name).shape[1] for name in self.fields]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(global grain ids, one row per grain: the arrays of :attr:`fields`, side by side) for
        checkpoints."""
        rows = np.column_stack([getattr(self, name) for name in self.fields])
        return self.gid, rows.reshape(self.n, sum(self._widths()))

    def set_state(self, rows: np.ndarray) -> None:
        """Restore :meth:`state` rows (same grain order)."""
        widths = self._widths()
        if rows.shape[1] != sum(widths):
            raise ValueError(f"rigid grain state rows have {rows.shape[1]} columns, expected {sum(widths)}")
        start = 0
        for name, width in zip(self.fields, widths):
            setattr(self, name, rows[:, start:start + width].reshape(getattr(self, name).shape).copy())
            start += width
        self.r = self._offsets()

    # --- rotation (the subclass's) --------------------------------------------------------------
    @abstractmethod
    def _start_rotation(self, u: np.ndarray) -> None:
        """Inertia and spin from the nodes' velocities ``u`` relative to their centre (m/s)."""

    @abstractmethod
    def _offsets(self) -> np.ndarray:
        """The lever arms x - c (m) of the current orientation, (n_nodes, dim)."""

    @abstractmethod
    def _collect_torque(self, fn: np.ndarray) -> None:
        """Torques about the centres of the nodal forces ``fn`` (N) at the arms :attr:`r`."""

    @abstractmethod
    def _kick_spin(self, h: float) -> None:
        """Advance the spin by ``h`` seconds of the collected torques."""

    @abstractmethod
    def _rotate(self, dt: float) -> None:
        """Advance the orientations by ``dt`` seconds of free rotation."""

    @abstractmethod
    def _spin_velocity(self) -> np.ndarray:
        """w x r (m/s) at every node, (n_nodes, dim)."""

    @abstractmethod
    def _spin_energy(self) -> np.ndarray:
        """Rotational kinetic energy (J) of each grain."""


class PlanarRigidGrains(RigidGrains):
    """2D rigid grains: angle ``theta`` (rad, from the start), angular velocity ``w`` (rad/s),
    polar inertia ``I`` (kg m^2 per unit thickness), torque ``T`` (N m)."""

    fields = ("c", "theta", "V", "w", "F", "T")

    def _start_rotation(self, u: np.ndarray) -> None:
        r0, m, n = self.r0, self.m, self.n
        self.I = np.bincount(self.local, weights=m * np.einsum("nd,nd->n", r0, r0), minlength=n)
        self.w = np.bincount(self.local, weights=m * (r0[:, 0] * u[:, 1] - r0[:, 1] * u[:, 0]),
                             minlength=n) / np.where(self.I > 0, self.I, 1.0)
        self.theta = np.zeros(n)
        self.T = np.zeros(n)

    def _offsets(self) -> np.ndarray:
        th = self.theta[self.local]
        cs, sn = np.cos(th), np.sin(th)
        r0 = self.r0
        return np.column_stack([cs * r0[:, 0] - sn * r0[:, 1], sn * r0[:, 0] + cs * r0[:, 1]])

    def _collect_torque(self, fn: np.ndarray) -> None:
        r = self.r
        self.T = np.bincount(self.local, weights=r[:, 0] * fn[:, 1] - r[:, 1] * fn[:, 0], minlength=self.n)

    def _kick_spin(self, h: float) -> None:
        self.w += h * self.T / np.where(self.I > 0, self.I, np.inf)

    def _rotate(self, dt: float) -> None:
        self.theta += dt * self.w

    def _spin_velocity(self) -> np.ndarray:
        w, r = self.w[self.local], self.r
        return np.column_stack([-w * r[:, 1], w * r[:, 0]])

    def _spin_energy(self) -> np.ndarray:
        return 0.5 * self.I * self.w**2


class SpatialRigidGrains(RigidGrains):
    """3D rigid grains: unit quaternion ``q`` (n, 4) of the principal frame, body-frame angular
    momentum ``pi`` (kg m^2/s), principal moments ``inertia`` (kg m^2) of the nodal inertia
    tensor, torque ``T`` (N m, space frame); ``r0`` are the offsets in the principal frame."""

    fields = ("c", "q", "V", "pi", "F", "T")

    def _start_rotation(self, u: np.ndarray) -> None:
        r, m, n = self.r0, self.m, self.n
        rr = np.einsum("nd,nd->n", r, r)
        tensor = self._sum((m[:, None] * (rr[:, None] * np.eye(3).reshape(1, 9)
                                          - np.einsum("ni,nj->nij", r, r).reshape(-1, 9)))).reshape(n, 3, 3)
        self.inertia, axes = principal_frames(tensor)
        self.r0 = np.einsum("nji,nj->ni", axes[self.local], r)  # offsets in the principal frame
        self.q = np.array([matrix_to_quaternion(P) for P in axes]).reshape(n, 4)  # once per grain
        angular = self._sum(m[:, None] * np.cross(r, u))
        self.pi = np.einsum("nji,nj->ni", self._rotation(), angular)
        self.T = np.zeros((n, 3))

    def _rotation(self) -> np.ndarray:
        return quaternion_to_matrix(self.q, normalise=False)

    def angular_velocity(self) -> np.ndarray:
        """Space-frame angular velocities (n_rigid, 3) in rad/s."""
        return np.einsum("nij,nj->ni", self._rotation(), self.pi / self.inertia)

    def _offsets(self) -> np.ndarray:
        return np.einsum("nij,nj->ni", self._rotation()[self.local], self.r0)

    def _collect_torque(self, fn: np.ndarray) -> None:
        self.T = self._sum(np.cross(self.r, fn))

    def _kick_spin(self, h: float) -> None:
        body_torque_kick(self.q, self.pi, self.T, h)

    def _rotate(self, dt: float) -> None:
        self.q = free_rotor_drift(self.q, self.pi, self.inertia, dt)

    def _spin_velocity(self) -> np.ndarray:
        return np.cross(self.angular_velocity()[self.local], self.r)

    def _spin_energy(self) -> np.ndarray:
        return 0.5 * np.einsum("nk,nk->n", self.pi, self.pi / self.inertia)


def rigid_grains(x: np.ndarray, v: np.ndarray, mass: np.ndarray, grain: np.ndarray,
                 rigid_grain: np.ndarray) -> RigidGrains:
    """The rigid grains of one rank for the dimension of ``x`` (see :class:`RigidGrains`)."""
    cls = PlanarRigidGrains if x.shape[1] == 2 else SpatialRigidGrains
    return cls(x, v, mass, grain, rigid_grain)
