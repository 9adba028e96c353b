r"""Internal (material) damping of peridynamic grains: their deformation rates decay, their rigid motion does not.

A grain's node velocities split into the rigid motion that fits them best (mass-weighted least
squares), :math:`v_i^{rig} = \bar v + \omega\times(x_i - \bar x)` with the centre of mass
:math:`\bar x`, its velocity :math:`\bar v` and :math:`\omega = I^{-1}L` from the nodes' angular
momentum :math:`L` and inertia :math:`I` about :math:`\bar x`, and the rest, the internal motion
(vibration, deformation rate). ``materials.<name>.internal_damping`` = :math:`\gamma` (1/s) adds
the force :math:`-\gamma m_i (v_i - v_i^{rig})` on every node of a grain of that material: it sums
to zero and has no moment about :math:`\bar x`, so each grain's momentum and angular momentum
are kept exactly.

Stepping: as the velocity damping of :class:`perifem.pd.integrator.VelocityVerlet`, the internal
velocity decays exactly, :math:`v - v^{rig} \leftarrow (v - v^{rig})\,e^{-\gamma h}` over
:math:`h` = dt/2 before the first half kick and after the second: no step limit. The fit
(:func:`perifem.solver.rigid_fit.rigid_fit`) and the decay run as the step's numba loops when
those are on, with numpy's operations in numpy's order (the same bits).

Modes: on the elastic modes (mass-orthogonal to the rigid ones) the force is :math:`-\gamma\dot q_k`,
the modal damping ratio :math:`\zeta_k = \gamma / (2\omega_k)` (every mode's amplitude decays at
the rate :math:`\gamma/2`): the modal grains of :mod:`perifem.solver.modal_run` take that ratio
from the same key, so the two models describe the same damped material. Rigid grains have no
internal motion.
"""
from __future__ import annotations

import numpy as np

from perifem.solver.rigid_fit import RigidFit, rigid_fit, step_kernels

__all__ = ["InternalDamping"]


class InternalDamping:
    """Exact decay of the internal velocities of the grains of one rank (grains are whole on a rank).

    Parameters
    ----------
    grain : ndarray (n,), int
        Grain of each node (any ids).
    mass : ndarray (n,)
        Nodal masses (kg; kg/m in 2D).
    rate : ndarray (n,)
        gamma (1/s) of each node's material, >= 0; nodes of rate 0 (and ``skip`` ones) are left alone.
    skip : ndarray (n,), bool, optional
        Nodes never touched (kinematic nodes, grains moving as rigid bodies).
    """

    def __init__(self, grain: np.ndarray, mass: np.ndarray, rate: np.ndarray, skip: np.ndarray | None = None) -> None:
        rate = np.asarray(rate, float)
        if np.any(~(rate >= 0)):
            raise ValueError("internal damping: every rate must be >= 0 (1/s)")
        on = rate > 0
        if skip is not None:
            on &= ~np.asarray(skip, bool)
        self.nodes = np.flatnonzero(on)
        _, self._grain = np.unique(np.asarray(grain)[self.nodes], return_inverse=True)
        self._mass = np.asarray(mass, float)[self.nodes]
        self._rate = rate[self.nodes]
        self._n = int(self._grain.max()) + 1 if len(self.nodes) else 0
        self._total = np.bincount(self._grain, weights=self._mass, minlength=self._n)
        self._factor: tuple[float, np.ndarray] = (np.nan, np.ones(0))

    @property
    def active(self) -> bool:
        """Whether any node is damped."""
        return len(self.nodes) > 0

    def _fit(self, x: np.ndarray, v: np.ndarray) -> RigidFit:
        """The damped grains' best-fitting rigid motions at positions ``x``, velocities ``v``."""
        return rigid_fit(self._grain, self._n, self._mass, x, v, nodes=self.nodes, total=self._total)

    def rigid_velocity(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The best-fitting rigid velocity of each damped node's grain at that node, (k, dim) (m/s)."""
        fit, g = self._fit(x, v), self._grain
        r = x[self.nodes] - fit.centre[g]
        if x.shape[1] == 2:
            w = fit.spin[g]
            return fit.velocity[g] + np.column_stack([-w * r[:, 1], w * r[:, 0]])
        return fit.velocity[g] + np.cross(fit.spin[g], r)

    def decay(self, x: np.ndarray, v: np.ndarray, h: float) -> None:
        """Multiply the internal part of the damped nodes' velocities ``v`` (in place) by
        exp(-gamma h), at positions ``x`` (m), over ``h`` (s)."""
        if not self.active:
            return
        if self._factor[0] != h:
            self._factor = (h, np.exp(-self._rate * h))
        factor = self._factor[1]
        kernels = step_kernels()
        if kernels is not None and x.flags.c_contiguous and v.flags.c_contiguous:
            fit = self._fit(x, v)
            kernels.relax_to_rigid(self.nodes, self._grain, x, v, fit.centre, fit.velocity,
                                   fit.spin.reshape(self._n, -1), factor)
            return
        rigid = self.rigid_velocity(x, v)
        v[self.nodes] = rigid + (v[self.nodes] - rigid) * factor[:, None]
