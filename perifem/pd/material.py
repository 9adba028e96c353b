r"""Prototype microelastic brittle (PMB) material: micromodulus and critical stretch.

Bond-based peridynamics with pair potential
:math:`w(\xi, s) = \tfrac12\, c\, J(r)\, s^2\, r` per unit volume squared, where
:math:`r = |\xi|`, :math:`s` is the bond stretch and :math:`J` the influence function. The bond
force density is :math:`f = c J(r) s\, e` (force per volume squared); the force on node *i* from
bond *ij* is :math:`f\, V_i V_j`.

Influence functions and their moments
-------------------------------------
``"constant"``: :math:`J = 1`; ``"conical"``: :math:`J = 1 - r/\delta`. Everything below depends
on :math:`J` only through the moments :math:`M_k = \int_0^\delta J(r)\, r^k\, dr`, i.e.
:math:`\delta^{k+1}/(k+1)` (constant) and :math:`\delta^{k+1}/((k+1)(k+2))` (conical).

Micromodulus (matched to the bulk modulus)
------------------------------------------
Under an isotropic uniform strain :math:`\varepsilon_{ij} = s\,\delta_{ij}` every bond has stretch
*s*, so the strain-energy density of a bulk point is
:math:`W = \tfrac12 \int_H w\, dV = \tfrac14 c s^2 \int_H J r\, dV`.

* 3D: :math:`\int_H J r\, dV = 4\pi M_3`, so :math:`W = \pi c s^2 M_3`. Linear elasticity gives
  :math:`W = \tfrac92 K s^2`, hence :math:`c = 9K / (2\pi M_3)`. A bond-based model has
  :math:`\nu = 1/4` in 3D, so :math:`K = E / (3(1-2\nu)) = 2E/3` and :math:`c = 3E/(\pi M_3)`.
  For :math:`J = 1`: :math:`c = 18K/(\pi\delta^4)`; conical: :math:`c = 90K/(\pi\delta^4)`.
* 2D plane stress, unit thickness: :math:`\int_H J r\, dA = 2\pi M_2`, so
  :math:`W = \tfrac12 \pi c s^2 M_2`; linear elasticity gives :math:`W = 2 K_2 s^2` with the
  plane-stress bulk modulus :math:`K_2 = E/(2(1-\nu))`, and :math:`\nu = 1/3` for a bond-based 2D
  model, so :math:`K_2 = 3E/4` and :math:`c = 4K_2/(\pi M_2) = 3E/(\pi M_2)`.
  For :math:`J = 1`: :math:`c = 9E/(\pi\delta^3)`; conical: :math:`c = 36E/(\pi\delta^3)`.

The constant is built from Young's modulus *E* of the model (the bulk modulus follows from the
fixed Poisson ratio); a uniaxial test recovers this *E* (``tests/test_pd.py``).

Critical stretch (from the fracture energy)
-------------------------------------------
Breaking every bond that crosses a plane, each at stretch :math:`s_0`, must cost :math:`G_c` per
unit area. Bonds of length :math:`\xi` from points at height :math:`z < \xi` below the plane cross
it when their polar angle :math:`\phi < \arccos(z/\xi)`.

* 3D: :math:`G_c = \int_0^\delta dz \int_z^\delta d\xi \int_0^{\arccos(z/\xi)} w_0\, 2\pi \xi^2
  \sin\phi\, d\phi` with :math:`w_0 = \tfrac12 c s_0^2 J \xi`; the inner integral is
  :math:`1 - z/\xi`, and :math:`\int_0^\xi (1 - z/\xi)\,dz = \xi/2`, so
  :math:`G_c = \tfrac{\pi}{2} c s_0^2 M_4` and :math:`s_0 = \sqrt{2 G_c/(\pi c M_4)}`
  (:math:`J = 1`: :math:`s_0 = \sqrt{5 G_c/(9 K \delta)}`).
* 2D: :math:`G_c = \int_0^\delta dz \int_z^\delta d\xi\; 2\arccos(z/\xi)\, w_0\, \xi` and
  :math:`\int_0^\xi \arccos(z/\xi)\, dz = \xi`, so :math:`G_c = c s_0^2 M_3` and
  :math:`s_0 = \sqrt{G_c/(c M_3)}` (:math:`J = 1`: :math:`s_0 = \sqrt{4\pi G_c/(9 E \delta)}`).

Both constants are checked numerically in ``tests/test_pd.py`` (lattice sums at a large
horizon-to-spacing ratio).

Moduli of a scene material
--------------------------
A scene material gives K or E (and optionally nu or G). :func:`bulk_modulus`: K, or
E/(3(1 - 2 nu)) (nu = 1/4 when not given; with G, K = E G/(3(3G - E))). :func:`young_modulus`:
the E of the bond-based model, E given, or from K with the model's fixed Poisson ratio (nu = 1/3 in
2D plane stress, E = 4K/3; nu = 1/4 in 3D, E = 3K/2). :func:`shear_modulus` (the state-based
model): G, or 3K(1 - 2 nu)/(2(1 + nu)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

INFLUENCES = ("constant", "conical")


def bulk_modulus(material: Any) -> float:
    """Bulk modulus K (Pa) of a scene material (see the module docstring).

    ``material`` is a :class:`perifem.scene.Material` (or anything with ``K``, ``E``, ``nu``, ``G``).
    """
    if material.K is not None:
        return float(material.K)
    E = float(material.E)
    if material.G is not None:
        return E * material.G / (3.0 * (3.0 * material.G - E))
    nu = 0.25 if material.nu is None else float(material.nu)
    return E / (3.0 * (1.0 - 2.0 * nu))


def young_modulus(material: Any, dim: int) -> float:
    """E (Pa) of a scene material for the bond-based model (see the module docstring)."""
    if material.E is not None:
        return float(material.E)
    return float(material.K) * (4.0 / 3.0 if dim == 2 else 1.5)


def shear_modulus(material: Any) -> float:
    """G (Pa) of a scene material for the state-based model: G, or from nu (K or E given)."""
    if material.G is not None:
        return float(material.G)
    if material.nu is None:
        raise ValueError(f"materials.{material.name}: model = 'lps' needs G or nu besides K or E")
    K = bulk_modulus(material)
    return 3.0 * K * (1.0 - 2.0 * material.nu) / (2.0 * (1.0 + material.nu))


@dataclass(frozen=True)
class PMB:
    """PMB material with its horizon.

    Parameters
    ----------
    E : float
        Young's modulus of the model (Pa); 2D is plane stress with unit thickness.
    rho : float
        Mass density (kg/m^3; kg/m^2 per unit thickness in 2D).
    delta : float
        Horizon (m).
    dim : int
        2 or 3.
    Gc : float or None
        Fracture energy (J/m^2; J/m per unit thickness in 2D); ``None``: bonds never break.
    influence : {"constant", "conical"}
        Influence function J(r): 1 or 1 - r/delta.
    """

    E: float
    rho: float
    delta: float
    dim: int
    Gc: float | None = None
    influence: str = "constant"

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"PMB: dim = {self.dim} must be 2 or 3")
        for name in ("E", "rho", "delta"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PMB: {name} = {getattr(self, name)} must be > 0")
        if self.Gc is not None and not self.Gc > 0:
            raise ValueError(f"PMB: Gc = {self.Gc} must be > 0 (or None for unbreakable bonds)")
        if self.influence not in INFLUENCES:
            raise ValueError(f"PMB: influence {self.influence!r} is not one of {INFLUENCES}")

    @property
    def nu(self) -> float:
        """Poisson's ratio fixed by the bond-based model: 1/3 (2D plane stress), 1/4 (3D)."""
        return 1.0 / 3.0 if self.dim == 2 else 0.25

    @property
    def K(self) -> float:
        """Bulk modulus (Pa): plane-stress E/(2(1-nu)) in 2D, E/(3(1-2nu)) in 3D."""
        nu = self.nu
        return self.E / (2 * (1 - nu)) if self.dim == 2 else self.E / (3 * (1 - 2 * nu))

    def moment(self, k: int) -> float:
        """M_k = int_0^delta J(r) r^k dr (m^(k+1))."""
        d = self.delta ** (k + 1)
        return d / (k + 1) if self.influence == "constant" else d / ((k + 1) * (k + 2))

    @property
    def c(self) -> float:
        """Micromodulus (Pa/m^(dim+1)): 3E/(pi M_2) in 2D, 3E/(pi M_3) in 3D."""
        return 3.0 * self.E / (math.pi * self.moment(self.dim))

    @property
    def s0(self) -> float:
        """Critical stretch (dimensionless); ``inf`` when Gc is None."""
        if self.Gc is None:
            return math.inf
        if self.dim == 2:
            return math.sqrt(self.Gc / (self.c * self.moment(3)))
        return math.sqrt(2.0 * self.Gc / (math.pi * self.c * self.moment(4)))

    @property
    def wave_speed(self) -> float:
        """Bar wave speed sqrt(E/rho) (m/s)."""
        return math.sqrt(self.E / self.rho)

    def J(self, r: np.ndarray) -> np.ndarray:
        """Influence function at bond lengths ``r`` (m)."""
        r = np.asarray(r, dtype=float)
        return np.ones_like(r) if self.influence == "constant" else 1.0 - r / self.delta
