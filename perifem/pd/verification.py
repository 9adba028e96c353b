"""Numerical verification of the PD models: measured E, nu and wave speed on lattices.

The lattice helpers take an optional operator ``factory(cloud, bonds)`` (e.g. a
:class:`~perifem.pd.lps.StateOperator` of an LPS material); by default they build the PMB
:class:`BondOperator` of the given E.

Shared by the tests (which assert bounds) and ``experiments/pd_verification.py`` (which reports
the numbers and their convergence): one measurement, two uses.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
from mpi4py import MPI

from perifem.mesh.nodes import NodeCloud, lattice
from perifem.pd.bonds import Bonds, find_bonds
from perifem.pd.integrator import VelocityVerlet
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator

SELF = MPI.COMM_SELF

OperatorFactory = Callable[[NodeCloud, Bonds], BondOperator]
"""``op = factory(cloud, bonds)``: an operator with the BondOperator interface (its material's
``delta`` equal to ``bonds.delta``)."""


def box_body(dim: int, n: int, m: float, E: float, rho: float, h: float = 1e-3, Gc: float | None = None,
             influence: str = "constant", correction: bool = True, segment_filter=None,
             factory: OperatorFactory | None = None) -> tuple[NodeCloud, BondOperator]:
    """Box lattice of n^dim nodes of spacing h (m), horizon m h, and its operator: PMB of
    modulus E (and Gc, influence, correction), or ``factory(cloud, bonds)`` when given."""
    cloud = lattice(SELF, (0.0,) * dim, (n * h,) * dim, h)
    bonds = find_bonds(cloud, m * h, segment_filter=segment_filter)
    if factory is not None:
        return cloud, factory(cloud, bonds)
    mat = PMB(E=E, rho=rho, delta=m * h, dim=dim, Gc=Gc, influence=influence)
    return cloud, BondOperator(cloud, bonds, mat, correction=correction)


def uniaxial(x: np.ndarray, eps: float, nu: float) -> np.ndarray:
    """Homogeneous uniaxial-stress deformation along x (lateral contraction -nu eps)."""
    dim = x.shape[1]
    return x @ np.diag([1.0 + eps] + [1.0 - nu * eps] * (dim - 1))


def interior_modulus(dim: int, m: float, E: float = 1e9, rho: float = 1e3,
                     influence: str = "constant", factory: OperatorFactory | None = None
                     ) -> tuple[float, float]:
    """(E, nu) of the bulk, measured.

    E = 2 W / eps^2 from the energy density W of the centre node of a box whose centre sees only
    full horizons two layers deep, under uniaxial stress; nu is the lateral contraction that
    minimises W at fixed axial strain (zero lateral stress).
    """
    n = 2 * (2 * math.ceil(m + 0.5) + 1) + 1
    cloud, op = box_body(dim, n, m, E, rho, influence=influence, factory=factory)
    eps = 1e-6
    centre = np.argmin(np.linalg.norm(cloud.x - cloud.x.mean(axis=0), axis=1))
    nus = op.material.nu + np.array([-0.1, 0.0, 0.1])
    W = [op.energy_density(uniaxial(cloud.x, eps, nu))[centre] for nu in nus]
    a, b, _ = np.polyfit(nus, W, 2)
    return 2 * W[1] / eps**2, -b / (2 * a)


def plate_modulus(dim: int, n: int, m: float, E: float = 1e9, rho: float = 1e3,
                  factory: OperatorFactory | None = None) -> float:
    """E from the total elastic energy of a whole unit plate / box of n^dim nodes (free surfaces)."""
    cloud, op = box_body(dim, n, m, E, rho, h=1.0 / n, factory=factory)
    eps = 1e-6
    return 2 * op.elastic_energy(uniaxial(cloud.x, eps, op.material.nu)) / eps**2


def strip_wave_speed(E: float = 1e9, rho: float = 1e3, h: float = 1e-3, m: float = 3.0,
                     width_horizons: float = 8.0, wavelength_horizons: float = 40.0) -> tuple[float, float]:
    """Measured speed of a smooth right-going pulse in a free 2D strip, and sqrt(E/rho) (m/s).

    The pulse (cos^2 profile of length ``wavelength_horizons`` delta) starts with the velocity of
    a right-going bar wave; the velocity-weighted centroid near the peak is tracked over eight
    intervals and fitted by a line.
    """
    delta = m * h
    lam = wavelength_horizons * delta
    n_x, n_y = round(2.4 * lam / h), round(width_horizons * delta / h)
    cloud = lattice(SELF, (0.0, 0.0), (n_x * h, n_y * h), h)
    mat = PMB(E=E, rho=rho, delta=delta, dim=2)
    op = BondOperator(cloud, find_bonds(cloud, delta), mat)
    integ = VelocityVerlet(op, quiet=True)
    c = mat.wave_speed
    x = cloud.x[:, 0]
    xi = (x - 0.6 * lam) / lam
    inside = np.abs(xi) < 0.5
    amp = 1e-6
    y = cloud.x.copy()
    y[:, 0] += amp * np.where(inside, np.cos(np.pi * xi) ** 2, 0.0)
    v = np.zeros_like(y)
    v[:, 0] = c * amp * np.pi / lam * np.where(inside, np.sin(2 * np.pi * xi), 0.0)  # -c du/dx
    integ.set_positions(y)
    integ.set_velocity(v)
    column = np.rint(x / h - 0.5).astype(int)
    centres = (np.arange(n_x) + 0.5) * h

    def pulse_position() -> float:
        profile = np.bincount(column, weights=integ.v[0::2], minlength=n_x)
        near = np.abs(centres - centres[np.argmax(profile)]) < 0.5 * lam
        w = near * np.clip(profile, 0.0, None)
        return float(np.sum(w * centres) / np.sum(w))

    steps = int(1.0 * lam / c / integ.dt) // 8
    times, positions = [], []
    for _ in range(8):
        integ.run(steps)
        times.append(integ.time)
        positions.append(pulse_position())
    return float(np.polyfit(times, positions, 1)[0]), c


def rotation_matrix(dim: int, angle: float) -> np.ndarray:
    """A proper rotation by ``angle`` (rad): in the plane (2D) or about the axis (1, 2, 3)/sqrt(14) (3D)."""
    c, s = math.cos(angle), math.sin(angle)
    if dim == 2:
        return np.array([[c, -s], [s, c]])
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + s * k + (1 - c) * k @ k
