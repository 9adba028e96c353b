r"""The rigid motion closest to a set of node velocities, per group of nodes (grain).

For the nodes :math:`i` of a group with masses :math:`m_i`, positions :math:`x_i` and velocities
:math:`v_i`, the rigid velocity field :math:`\bar v + \omega\times(x_i - c)` about a centre
:math:`c` that fits them best (mass-weighted least squares) has the group's mean velocity
:math:`\bar v = \sum m_i v_i / \sum m_i` and :math:`\omega = J^{-1} L`, with the nodes' angular
momentum :math:`L = \sum m_i\, r_i\times(v_i - \bar v)` and inertia
:math:`J = \sum m_i (|r_i|^2 I - r_i r_i^T)` about :math:`c`, :math:`r_i = x_i - c` (2D: the scalar
spin :math:`L_z / \sum m_i |r_i|^2`). The centre is the nodes' centre of mass unless given (a
rigid body's own centre); the fit is exact for a rigid velocity field about any centre.

Used by the internal damping of peridynamic grains (:mod:`perifem.solver.internal_damping`) and
by the rigid grains of a node stepper taking nodal velocities (:mod:`perifem.solver.rigid_nodes`).
The sums run through :func:`perifem.solver._compiled.rigid_moments` when the step's numba loops
are on (the same operations in the same order, so the same bits), else numpy's ``bincount``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from perifem.compiled import kernel_loader, optional_kernels

__all__ = ["RigidFit", "rigid_fit", "step_kernels"]


@kernel_loader
def step_kernels():
    """The node step's numba loops, :mod:`perifem.solver._compiled`, or None (no numba, or the
    numpy kernel chosen: ``[solver] kernel``, else ``PERIFEM_STEP_KERNEL``)."""
    return optional_kernels("perifem.solver._compiled", "PERIFEM_STEP_KERNEL")


class RigidFit(NamedTuple):
    """Per group: the centre ``centre`` (g, dim) in m, the velocity ``velocity`` (g, dim) in m/s
    and the angular velocity ``spin`` (rad/s; (g,) in 2D, (g, 3) in 3D) of the fitted rigid motion."""

    centre: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray


def _moments(group: np.ndarray, count: int, mass: np.ndarray, total: np.ndarray, x: np.ndarray,
             v: np.ndarray, centre: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """numpy: (centre, mean velocity, angular momentum (g, 1 or 3), inertia (g, 1 or 9)) per group
    (``x``, ``v``: the fitted nodes' rows)."""
    dim = x.shape[1]

    def sums(values: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(group, weights=values[:, j], minlength=count)
                         for j in range(values.shape[1])], 1)

    if centre is None:
        centre = sums(mass[:, None] * x) / total[:, None]
    mean = sums(mass[:, None] * v) / total[:, None]
    r, u = x - centre[group], v - mean[group]
    rr = (r * r).sum(1)
    if dim == 2:
        return centre, mean, sums((mass * (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0]))[:, None]), sums((mass * rr)[:, None])
    inertia = mass[:, None, None] * (rr[:, None, None] * np.eye(3) - r[:, :, None] * r[:, None, :])
    return centre, mean, sums(mass[:, None] * np.cross(r, u)), sums(inertia.reshape(-1, 9))


def rigid_fit(group: np.ndarray, count: int, mass: np.ndarray, x: np.ndarray, v: np.ndarray,
              nodes: np.ndarray | None = None, centre: np.ndarray | None = None,
              total: np.ndarray | None = None) -> RigidFit:
    """The best-fitting rigid motion of each group of nodes (module docstring).

    Parameters
    ----------
    group : ndarray (n,), int
        Group (0 .. count-1) of each fitted node; every group has nodes.
    count : int
        Number of groups.
    mass : ndarray (n,)
        Masses of the fitted nodes (kg; kg/m in 2D).
    x, v : ndarray (N, dim)
        Node positions (m) and velocities (m/s).
    nodes : ndarray (n,), int, optional
        The rows of ``x`` and ``v`` fitted (default all, n = N).
    centre : ndarray (count, dim), optional
        The centre of each group's rotation (m); default the nodes' centre of mass.
    total : ndarray (count,), optional
        Each group's mass (``bincount(group, mass)``), when known.

    Returns
    -------
    RigidFit
        Per group: the centre, the velocity of the centre and the angular velocity.
    """
    group, mass = np.asarray(group), np.asarray(mass, float)
    if nodes is None:
        nodes = np.arange(len(x))
    if total is None:
        total = np.bincount(group, weights=mass, minlength=count)
    dim = x.shape[1]
    kernels = step_kernels()
    if kernels is not None:
        given = centre is not None
        c = np.array(centre, float) if given else np.zeros((count, dim))
        mean, moment = np.zeros((count, dim)), np.zeros((count, 1 if dim == 2 else 3))
        inertia = np.zeros((count, 1 if dim == 2 else 9))
        kernels.rigid_moments(nodes, group, mass, total, np.ascontiguousarray(x, float),
                              np.ascontiguousarray(v, float), c, given, mean, moment, inertia)
    else:
        c, mean, moment, inertia = _moments(group, count, mass, total, x[nodes], v[nodes], centre)
    if dim == 2:
        return RigidFit(c, mean, moment[:, 0] / inertia[:, 0])
    return RigidFit(c, mean, np.linalg.solve(inertia.reshape(-1, 3, 3), moment[:, :, None])[:, :, 0])
