r"""Rigid-body data of a grain: mass, centroid and inertia from its simplex mesh or its node cloud.

Exact moments of a P1 simplex mesh: for a simplex *T* with vertices :math:`p_0..p_d`,
:math:`\int_T x\,dV = |T| \bar p` and
:math:`\int_T x x^T dV = \frac{|T|}{(d+1)(d+2)}\big(\sum_k p_k p_k^T + (\sum_k p_k)(\sum_k p_k)^T\big)`.
The inertia about the centroid *c* is :math:`I = \rho \int |x - c|^2` in 2D (polar moment, unit
thickness) and the tensor :math:`\rho(\mathrm{tr}\,S_c\,\mathbb 1 - S_c)`,
:math:`S_c = \int (x-c)(x-c)^T`, in 3D. The lumped version (:func:`body_from_nodes`) replaces the
integrals by nodal sums with the lumped P1 volumes; its inertia misses the self-inertia of each
node's cell (O(h^2) relative).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perifem.mesh.cells import boundary_mask, lumped_volumes

__all__ = ["GrainTemplate", "RigidBody", "body_from_mesh", "body_from_nodes", "simplex_moments"]


@dataclass(frozen=True)
class RigidBody:
    """Mass properties of one grain in its reference frame.

    Attributes
    ----------
    mass : float
        kg (kg per unit thickness in 2D).
    centroid : ndarray (dim,)
        Centre of mass in the reference frame (m).
    inertia : float or ndarray (3, 3)
        Moment of inertia about the centroid: polar (kg m^2) in 2D, tensor in 3D.
    """

    mass: float
    centroid: np.ndarray
    inertia: float | np.ndarray

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return len(self.centroid)


def simplex_moments(points: np.ndarray, cells: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Measure, first moment (dim,) and second moment tensor (dim, dim) of a simplex mesh (exact)."""
    dim = points.shape[1]
    p = points[cells]
    meas = np.abs(np.linalg.det(p[:, 1:, :] - p[:, :1, :])) / math.factorial(dim)
    s = p.sum(axis=1)
    first = (meas[:, None] * s / (dim + 1)).sum(axis=0)
    outer = np.einsum("ckd,cke->cde", p, p) + np.einsum("cd,ce->cde", s, s)
    second = np.einsum("c,cde->de", meas, outer) / ((dim + 1) * (dim + 2))
    return float(meas.sum()), first, second


def _inertia(mass: float, second_c: np.ndarray) -> float | np.ndarray:
    dim = len(second_c)
    if dim == 2:
        return float(np.trace(second_c)) * mass
    return (np.trace(second_c) * np.eye(3) - second_c) * mass


def body_from_mesh(points: np.ndarray, cells: np.ndarray, rho: float) -> RigidBody:
    """Exact mass, centroid and inertia of a simplex mesh of density ``rho`` (kg/m^dim)."""
    meas, first, second = simplex_moments(np.asarray(points, float), np.asarray(cells))
    c = first / meas
    second_c = second / meas - np.outer(c, c)
    return RigidBody(rho * meas, c, _inertia(rho * meas, second_c))


def body_from_nodes(x: np.ndarray, volume: np.ndarray, rho: float) -> RigidBody:
    """Lumped mass properties from a node cloud (nodal volumes, e.g. a :class:`NodeCloud` of one grain)."""
    meas = float(volume.sum())
    c = (volume[:, None] * x).sum(axis=0) / meas
    r = x - c
    second_c = np.einsum("n,nd,ne->de", volume, r, r) / meas
    return RigidBody(rho * meas, c, _inertia(rho * meas, second_c))


@dataclass(frozen=True)
class GrainTemplate:
    """A grain type for the rigid model: mass properties and its boundary (contact) nodes.

    Attributes
    ----------
    body : RigidBody
        Exact mass properties of the mesh.
    points : ndarray (m, dim)
        Boundary nodes in the reference frame (m).
    volume : ndarray (m,)
        Their lumped P1 volumes (m^dim), as the peridynamic model would give them.
    rho : float
        Density (kg/m^dim).
    """

    body: RigidBody
    points: np.ndarray
    volume: np.ndarray
    rho: float

    @staticmethod
    def from_mesh(points: np.ndarray, cells: np.ndarray, rho: float) -> "GrainTemplate":
        """From a simplex mesh (e.g. ``ReferenceMesh.points``, ``.cells``)."""
        points = np.asarray(points, float)
        mask = boundary_mask(cells, len(points))
        return GrainTemplate(body_from_mesh(points, cells, rho), points[mask],
                             lumped_volumes(points, cells)[mask], float(rho))
