"""Rigid grains inside a peridynamic run (mixed scenes, 2D): nodes that move as one body.

In a scene with rigid and peridynamic grain types, the rigid grains keep their nodes (contact
happens node to node, as for every grain) but carry no bonds: after each force evaluation the
nodal forces of a rigid grain are summed into its force F and torque T about its centre of mass,
and the body is stepped with the same velocity-Verlet (leapfrog) splitting as the nodes:

    half kick   V += dt/2 (F/M + g),  w += dt/2 T/I
    drift       c += dt V,            theta += dt w
    place       x = c + R(theta) r0,  v = V + w x (x - c)

with M the sum of the nodal masses, I = sum m |r0|^2 and r0 the nodes' offsets from the centre at
the start. In 2D the rotation is exact (I is constant). The nodal kinetic energy of a rigid grain
is then exactly its rigid-body energy 1/2 M |V|^2 + 1/2 I w^2, so every diagnostic of the stepper
holds unchanged. Grains are whole per rank, so every body is stepped by the rank that owns it.
"""
from __future__ import annotations

import numpy as np

__all__ = ["RigidGrains"]


class RigidGrains:
    """The rigid grains of one rank, as bodies over their nodes (module docstring).

    Parameters
    ----------
    x, v : ndarray (n, 2)
        Initial node positions (m) and velocities (m/s) of all owned nodes.
    mass : ndarray (n,)
        Nodal masses (kg, per unit thickness).
    grain : ndarray (n,), int
        Global grain id of every owned node.
    rigid_grain : ndarray (n_grains,), bool
        Which global grains are rigid.
    """

    def __init__(self, x: np.ndarray, v: np.ndarray, mass: np.ndarray, grain: np.ndarray,
                 rigid_grain: np.ndarray) -> None:
        if x.shape[1] != 2:
            raise ValueError("rigid grains beside peridynamic ones are implemented in 2D only")
        self.nodes = np.flatnonzero(np.asarray(rigid_grain, bool)[grain])
        self.gid, local = np.unique(grain[self.nodes], return_inverse=True)
        self.local = local
        n = len(self.gid)
        m = mass[self.nodes]
        self.m = m
        self.M = np.bincount(local, weights=m, minlength=n)
        xn = x[self.nodes]
        self.c = np.stack([np.bincount(local, weights=m * xn[:, d], minlength=n) for d in range(2)], 1) / self.M[:, None]
        self.r0 = xn - self.c[local]
        self.I = np.bincount(local, weights=m * np.einsum("nd,nd->n", self.r0, self.r0), minlength=n)
        vn = v[self.nodes]
        self.V = np.stack([np.bincount(local, weights=m * vn[:, d], minlength=n) for d in range(2)], 1) / self.M[:, None]
        u = vn - self.V[local]
        self.w = np.bincount(local, weights=m * (self.r0[:, 0] * u[:, 1] - self.r0[:, 1] * u[:, 0]),
                             minlength=n) / np.where(self.I > 0, self.I, 1.0)
        self.theta = np.zeros(n)
        self.F = np.zeros((n, 2))
        self.T = np.zeros(n)

    @property
    def n(self) -> int:
        """Number of rigid grains on this rank."""
        return len(self.gid)

    def collect(self, f: np.ndarray) -> None:
        """Sum the nodal forces (N) of the last evaluation into body forces and torques."""
        fn = f[self.nodes]
        r = self._offsets()
        self.F = np.stack([np.bincount(self.local, weights=fn[:, d], minlength=self.n) for d in range(2)], 1)
        self.T = np.bincount(self.local, weights=r[:, 0] * fn[:, 1] - r[:, 1] * fn[:, 0], minlength=self.n)

    def kick(self, h: float, gravity: np.ndarray) -> None:
        """Advance the body velocities by ``h`` seconds with the collected loads and gravity."""
        self.V += h * (self.F / self.M[:, None] + gravity)
        self.w += h * self.T / np.where(self.I > 0, self.I, np.inf)

    def drift(self, dt: float) -> None:
        """Advance centres and angles by ``dt`` seconds."""
        self.c += dt * self.V
        self.theta += dt * self.w

    def _offsets(self) -> np.ndarray:
        th = self.theta[self.local]
        cs, sn = np.cos(th), np.sin(th)
        r0 = self.r0
        return np.column_stack([cs * r0[:, 0] - sn * r0[:, 1], sn * r0[:, 0] + cs * r0[:, 1]])

    def place(self, x: np.ndarray, v: np.ndarray, positions: bool = True) -> None:
        """Write the rigid nodes' positions (optionally) and velocities into ``x``, ``v``."""
        r = self._offsets()
        if positions:
            x[self.nodes] = self.c[self.local] + r
        w = self.w[self.local]
        v[self.nodes] = self.V[self.local] + np.column_stack([-w * r[:, 1], w * r[:, 0]])

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(global grain ids, rows c_x, c_y, theta, V_x, V_y, w, F_x, F_y, T) for checkpoints."""
        return self.gid, np.column_stack([self.c, self.theta, self.V, self.w, self.F, self.T])

    def set_state(self, rows: np.ndarray) -> None:
        """Restore :meth:`state` rows (same grain order)."""
        self.c, self.theta = rows[:, 0:2].copy(), rows[:, 2].copy()
        self.V, self.w = rows[:, 3:5].copy(), rows[:, 5].copy()
        self.F, self.T = rows[:, 6:8].copy(), rows[:, 8].copy()
