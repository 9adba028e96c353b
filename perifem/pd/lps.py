r"""State-based linear peridynamic solid (LPS; PeriDEM's ``PDState``) as PETSc bond products.

Constitutive model (Silling et al. 2007)
----------------------------------------
With reference bond length :math:`r_0 = |\xi|`, extension :math:`e = |\eta| - r_0`, influence
:math:`\omega = J(r_0)\,\beta` (``"linear"``: :math:`J = 1 - r_0/\delta`, PeriDEM's type 1;
``"constant"``: 1; :math:`\beta` the partial-volume weight) and :math:`d` = dim:

.. math:: m_i = \sum_j \omega r_0^2 V_j, \qquad
          \theta_i = \frac{d}{m_i} \sum_j \mu\, \omega\, r_0\, e\, V_j, \qquad
          e^d_{ij} = e - \theta_i r_0 / d,

.. math:: W_i = \tfrac12 k' \theta_i^2 + \frac{a}{2 m_i} \sum_j \mu\,\omega\, (e^d_{ij})^2 V_j,
          \qquad t_{ij} = \frac{\partial W_i}{\partial e_{ij}}
          = \frac{d\,k'\,\theta_i}{m_i}\,\omega r_0 + \frac{a}{m_i}\,\omega\, e^d_{ij}.

The constants follow from matching :math:`W` to linear elasticity for homogeneous strain
(interior point, continuum sums): an isotropic strain :math:`\varepsilon I` gives
:math:`e = \varepsilon r_0`, :math:`\theta = d \varepsilon = \operatorname{tr}\varepsilon`,
:math:`e^d = 0`, so :math:`W = k'\theta^2/2` and :math:`k'` is the bulk modulus; a pure shear
:math:`\operatorname{diag}(\gamma, -\gamma[, 0])` gives :math:`\theta = 0` and
:math:`\sum \omega e^2 V = m \gamma^2 \langle (n_1^2 - n_2^2)^2\rangle_{\rm dir}`, the average
being 1/2 (2D) and 4/15 (3D), so :math:`W = 2 G \gamma^2` needs :math:`a = 8G` (2D) and
:math:`a = 15G` (3D).

* 3D: :math:`k' = K`, :math:`a = 15 G`, i.e. :math:`t = (3K\theta/m)\,\omega r_0 + (15G/m)\,\omega e^d`;
  :math:`E = 9KG/(3K+G)`, :math:`\nu = (3K-2G)/(2(3K+G))`.
* 2D (unit thickness): :math:`k' = K_2` the in-plane bulk modulus, :math:`a = 8G`, i.e.
  :math:`t = (2K_2\theta/m)\,\omega r_0 + (8G/m)\,\omega e^d`. ``plane="stress"`` (default, the
  plane-stress reduction of the 3D K, G; PeriDEM's PDState ignores its plane-strain flag, see
  ``convention`` below):
  :math:`K_2 = 9KG/(3K+4G)`, and the in-plane :math:`E_2 = 4K_2G/(K_2+G)` and
  :math:`\nu_2 = (K_2-G)/(K_2+G)` equal the 3D E and nu. ``plane="strain"``:
  :math:`K_2 = K + G/3`, :math:`E_2 = E/(1-\nu^2)`, :math:`\nu_2 = \nu/(1-\nu)`.

``convention="peridem"`` reproduces PeriDEM's ``PDState`` literally (its ``material.h`` and
``demModel.cpp``): the 3D force state :math:`J(r\theta(3K/m - \alpha/3) + e\alpha)`,
:math:`\alpha = 15G/m`, with :math:`\theta = (3/m)\sum \omega r_0 e V` in 2D as well. Written in the
2D form above this is :math:`k' = 9K/4` and :math:`a = 15G`, i.e. an in-plane shear modulus
:math:`15G/8`: for nu = 1/4 the 2D grains are twice as stiff (:math:`E_2 = 2E`) as the K, G they
were given. Its critical stretch is PeriDEM's
:math:`s_0 = \sqrt{G_c / ((3G + (3/4)^4 (K - 5G/3))\,\delta)}` (3D, J = 1 formula, all dims).

The weighted volume :math:`m_i` is the discrete sum (so :math:`\theta` is exact for isotropic
strain at every node, surfaces included) over the *reference* bonds; broken bonds
(:math:`\mu = 0`) drop out of the dilatation and the force, :math:`m_i` stays.

Operator
--------
The bond force is pairwise, :math:`T_b = t_{ij} + t_{ji}` along the deformed bond, with
:math:`c_1 = d k' - a/d`:

.. math:: T_b = \mu\,\omega \left[c_1 r_0 \left(\frac{\theta_i}{m_i} + \frac{\theta_j}{m_j}\right)
          + a\, e \left(\frac1{m_i} + \frac1{m_j}\right)\right], \qquad
          F = B^T\!\left(-T \tfrac{V_i V_j}{|\eta|} \circ \eta\right).

Beyond PMB's ``B y`` and ``B^T``, the dilatation is one scalar product ``W^T`` (the incident sum
of :class:`~perifem.pd.operator.BondOperator`) and its value at both bond ends one more, ``A``
(nb x n, +1 at i and j). The elementwise work is two passes over the bonds: the extension
pass (|eta|, breaking, the dilatation integrand) and, after the two products, PMB's force
kernel with per-step coefficients (fused numba loops when numba is importable, else chunked
numpy; :meth:`StateOperator.forces`). Total momentum is conserved exactly (equal and opposite bond forces
along the deformed bond: no torque either). Bonds break in tension at the critical stretch
:attr:`LPS.s0`: by default that of the PMB material with the same (in-plane) bulk modulus and
influence function (:attr:`LPS.equivalent_pmb`), PeriDEM's formula with ``convention="peridem"``.
(PeriDEM also breaks in compression, ``|s| > s0``, and pushes broken-bond partners apart with
its contact law; neither is modelled here.)
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from perifem.mesh.nodes import NodeCloud
from perifem.pd.bonds import Bonds
from perifem.pd.kernels import CHUNK, numba_jit, squared_lengths
from perifem.pd.material import PMB
from perifem.pd.matrices import pair_matrix
from perifem.pd.operator import BondOperator

LPS_INFLUENCES = {"constant": "constant", "linear": "conical"}
"""LPS influence names -> the equivalent :class:`PMB` influence names."""

ExtensionKernel = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray,
                            np.ndarray], int]
"""``n = kernel(eta, r0, wr0, rc2, breaking, q, flags)``: ``q <- wr0 (|eta| - r0)`` (the
dilatation integrand); when ``breaking``, ``flags`` marks the n bonds with |eta|^2 > rc2."""


def numpy_extension_kernel(eta: np.ndarray, r0: np.ndarray, wr0: np.ndarray, rc2: np.ndarray,
                           breaking: bool, q: np.ndarray, flags: np.ndarray) -> int:
    """Chunked in-place numpy implementation of :data:`ExtensionKernel`."""
    nb = len(eta)
    m = min(CHUNK, max(nb, 1))
    r2_buf, t_buf = np.empty(m), np.empty(m)
    count = 0
    for a in range(0, nb, CHUNK):
        b = min(a + CHUNK, nb)
        e, r2, t = eta[a:b], r2_buf[: b - a], t_buf[: b - a]
        squared_lengths(e, r2, t)
        if breaking:
            np.greater(r2, rc2[a:b], out=flags[a:b])
            count += int(np.count_nonzero(flags[a:b]))
        np.sqrt(r2, out=t)
        np.subtract(t, r0[a:b], out=t)
        np.multiply(wr0[a:b], t, out=q[a:b])
    return count


@functools.lru_cache(maxsize=None)
def _numba_extension_kernel() -> ExtensionKernel | None:
    """One fused pass per bond (numba), or None when numba is not importable."""
    jit = numba_jit()
    if jit is None:
        return None

    @jit
    def pass2(e, r0, wr0, rc2, breaking, q, flags):  # pragma: no cover - compiled
        count = 0
        for b in range(r0.shape[0]):
            x, y = e[2 * b], e[2 * b + 1]
            r2 = x * x + y * y
            over = breaking and r2 > rc2[b]
            flags[b] = over
            count += over
            q[b] = wr0[b] * (np.sqrt(r2) - r0[b])
        return count

    @jit
    def pass3(e, r0, wr0, rc2, breaking, q, flags):  # pragma: no cover - compiled
        count = 0
        for b in range(r0.shape[0]):
            x, y, z = e[3 * b], e[3 * b + 1], e[3 * b + 2]
            r2 = x * x + y * y + z * z
            over = breaking and r2 > rc2[b]
            flags[b] = over
            count += over
            q[b] = wr0[b] * (np.sqrt(r2) - r0[b])
        return count

    def fused(eta: np.ndarray, r0: np.ndarray, wr0: np.ndarray, rc2: np.ndarray, breaking: bool,
              q: np.ndarray, flags: np.ndarray) -> int:
        return (pass2 if eta.shape[1] == 2 else pass3)(eta.reshape(-1), r0, wr0, rc2, breaking, q, flags)

    return fused


def get_extension_kernel(name: str) -> ExtensionKernel:
    """The extension kernel matching PMB's kernel ``name`` ("numpy" or "numba")."""
    fused = _numba_extension_kernel() if name == "numba" else None
    return fused if fused is not None else numpy_extension_kernel


@dataclass(frozen=True)
class LPS:
    """Linear peridynamic solid with its horizon.

    Parameters
    ----------
    K, G : float
        Bulk and shear moduli (Pa) of the 3D material.
    rho : float
        Mass density (kg/m^3; kg/m^2 per unit thickness in 2D).
    delta : float
        Horizon (m).
    dim : int
        2 or 3.
    Gc : float or None
        Fracture energy (J/m^2; J/m in 2D); ``None``: bonds never break.
    influence : {"linear", "constant"}
        J = 1 - r/delta (PeriDEM's influence type 1) or 1.
    plane : {"stress", "strain"}
        2D reduction (ignored in 3D and for ``convention="peridem"``).
    convention : {"continuum", "peridem"}
        Constants matched to K, G (module docstring) or PeriDEM's literal ones (same in 3D
        except the critical stretch).
    """

    K: float
    G: float
    rho: float
    delta: float
    dim: int
    Gc: float | None = None
    influence: str = "linear"
    plane: str = "stress"
    convention: str = "continuum"

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"LPS: dim = {self.dim} must be 2 or 3")
        for name in ("K", "G", "rho", "delta"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LPS: {name} = {getattr(self, name)} must be > 0")
        if self.Gc is not None and not self.Gc > 0:
            raise ValueError(f"LPS: Gc = {self.Gc} must be > 0 (or None for unbreakable bonds)")
        if self.influence not in LPS_INFLUENCES:
            raise ValueError(f"LPS: influence {self.influence!r} is not one of {tuple(LPS_INFLUENCES)}")
        if self.plane not in ("stress", "strain"):
            raise ValueError(f"LPS: plane {self.plane!r} is not 'stress' or 'strain'")
        if self.convention not in ("continuum", "peridem"):
            raise ValueError(f"LPS: convention {self.convention!r} is not 'continuum' or 'peridem'")

    @property
    def _peridem_2d(self) -> bool:
        return self.dim == 2 and self.convention == "peridem"

    @property
    def bulk(self) -> float:
        """k' (Pa): K in 3D, the in-plane bulk modulus K_2 in 2D (9K/4 for PeriDEM's 2D)."""
        if self.dim == 3:
            return self.K
        if self._peridem_2d:
            return 2.25 * self.K
        if self.plane == "stress":
            return 9.0 * self.K * self.G / (3.0 * self.K + 4.0 * self.G)
        return self.K + self.G / 3.0

    @property
    def shear(self) -> float:
        """(In-plane) shear modulus of the model (Pa): G (15G/8 for PeriDEM's 2D)."""
        return 1.875 * self.G if self._peridem_2d else self.G

    @property
    def shear_coefficient(self) -> float:
        """a (Pa): 15 G in 3D, 8 :attr:`shear` in 2D."""
        return (15.0 if self.dim == 3 else 8.0) * self.shear

    @property
    def dilatation_coefficient(self) -> float:
        """c_1 = d k' - a/d (Pa)."""
        d = self.dim
        return d * self.bulk - self.shear_coefficient / d

    @property
    def E(self) -> float:
        """Young's modulus of the model (Pa): 9KG/(3K+G) in 3D, the in-plane 4 K_2 G_2/(K_2+G_2) in 2D."""
        k, g = self.bulk, self.shear
        return 9.0 * k * g / (3.0 * k + g) if self.dim == 3 else 4.0 * k * g / (k + g)

    @property
    def nu(self) -> float:
        """Poisson's ratio of the model: (3K-2G)/(2(3K+G)) in 3D, (K_2-G_2)/(K_2+G_2) in 2D."""
        k, g = self.bulk, self.shear
        return (3.0 * k - 2.0 * g) / (2.0 * (3.0 * k + g)) if self.dim == 3 else (k - g) / (k + g)

    @property
    def equivalent_pmb(self) -> PMB:
        """The PMB material with the same (in-plane) bulk modulus, horizon and influence."""
        E_pmb = (4.0 / 3.0 if self.dim == 2 else 1.5) * self.bulk  # PMB: K = 3E/4 (2D), 2E/3 (3D)
        return PMB(E=E_pmb, rho=self.rho, delta=self.delta, dim=self.dim, Gc=self.Gc,
                   influence=LPS_INFLUENCES[self.influence])

    @property
    def c(self) -> float:
        """Micromodulus of :attr:`equivalent_pmb` (Pa/m^(dim+1))."""
        return self.equivalent_pmb.c

    @property
    def s0(self) -> float:
        """Critical stretch: that of :attr:`equivalent_pmb`, or PeriDEM's formula (module
        docstring) for ``convention="peridem"``; ``inf`` when Gc is None."""
        if self.Gc is None or self.convention == "continuum":
            return self.equivalent_pmb.s0
        K, G = self.K, self.G
        return math.sqrt(self.Gc / ((3.0 * G + 0.75**4 * (K - 5.0 * G / 3.0)) * self.delta))

    @property
    def wave_speed(self) -> float:
        """Bar wave speed sqrt(E/rho) (m/s)."""
        return math.sqrt(self.E / self.rho)

    def J(self, r: np.ndarray) -> np.ndarray:
        """Influence function at bond lengths ``r`` (m)."""
        return self.equivalent_pmb.J(r)


class StateOperator(BondOperator):
    """LPS forces, damage and energies of the bonds owned by this rank.

    Same interface as :class:`~perifem.pd.operator.BondOperator` (so
    :class:`~perifem.pd.integrator.VelocityVerlet` runs it unchanged): B, W, the bond mask,
    breaking and damage are inherited; forces, energies and the linearized stiffness are the
    LPS ones (module docstring).

    Parameters
    ----------
    cloud : NodeCloud
        Owned nodes.
    bonds : Bonds
        Bonds of this rank.
    material : LPS
        Material; ``material.delta`` should equal ``bonds.delta``.
    kernel : {"numpy", "numba"}, optional
        Elementwise passes: the extension pass here and PMB's force kernel
        (:mod:`perifem.pd.kernels`); default numba when importable.
    matrix : {"maij", "aij"}, optional
        Storage of B (:mod:`perifem.pd.matrices`).
    """

    def __init__(self, cloud: NodeCloud, bonds: Bonds, material: LPS, kernel: str | None = None,
                 matrix: str | None = None) -> None:
        super().__init__(cloud, bonds, material, correction=False, kernel=kernel, matrix=matrix,
                         fused=False)  # the state-based forces need the bond buffer
        n, nb = self.n, self.nb
        pcomm = PETSc.Comm(self.comm)
        self.A = pair_matrix(pcomm, bonds.i, bonds.j, 1.0, 1.0, n)
        self._node = np.zeros(n)
        self._ends = np.zeros(nb)
        self._nodev = PETSc.Vec().createWithArray(self._node, size=(n, None), comm=pcomm)
        self._endsv = PETSc.Vec().createWithArray(self._ends, size=(nb, None), comm=pcomm)
        self.timings["dilatation"] = 0.0

        self.omega = material.J(self.r0) * bonds.beta
        self.m = self.incident_sum(self.omega * self.r0**2)
        # nodes without bonds here (grains of another operator's material) carry no state: 1/m = 0
        self.inv_m = np.divide(1.0, self.m, out=np.zeros_like(self.m), where=self.m > 0)
        self._q_ends = self.end_sum(self.inv_m)  # 1/m_i + 1/m_j
        self._vv = bonds.vol_i * bonds.vol_j
        self._dim_inv_m2 = self.dim * self.inv_m**2  # theta/m per unit incident sum
        self._t = np.zeros(nb)
        self._extension = get_extension_kernel(self.kernel_name)
        self._wmu = self.omega.copy()
        self._update_coefficients()

    def _update_coefficients(self) -> None:
        """Per-bond factors of the masked influence: mu omega r0, and T V_i V_j = k1 (theta_i/m_i
        + theta_j/m_j) + k2 e with k1 = c1 r0 mu omega V_i V_j, k2 = a (1/m_i + 1/m_j) mu omega V_i V_j."""
        mat = self.material
        wvv = self._wmu * self._vv
        self._wr0 = self._wmu * self.r0
        self._k1 = mat.dilatation_coefficient * self.r0 * wvv
        self._k2 = mat.shear_coefficient * self._q_ends * wvv
        self._k2r0 = self._k2 * self.r0

    # --- products ------------------------------------------------------------------------------
    def end_sum(self, p: np.ndarray) -> np.ndarray:
        """p_i + p_j for every bond (A p) of a nodal scalar ``p`` (n,), shape (nb,); a copy."""
        self._node[:] = p
        self.A.mult(self._nodev, self._endsv)
        return self._ends.copy()

    def dilatation(self, e: np.ndarray) -> np.ndarray:
        """theta_i = (d/m_i) sum_j mu omega r0 e V_j of bond extensions ``e`` (m), shape (n,)."""
        return self.dim * self.inv_m * self.incident_sum(self._wr0 * e)

    def _end_dilatations(self, e: np.ndarray) -> np.ndarray:
        """theta_i/m_i + theta_j/m_j of every bond for bond extensions ``e`` (m): the dilatation
        (one W^T product) at both bond ends (one A product); a view of a buffer."""
        np.multiply(self._wr0, e, out=self._q)
        return self._ends_from_integrand()

    def _ends_from_integrand(self) -> np.ndarray:
        """theta_i/m_i + theta_j/m_j from the dilatation integrand mu omega r0 e in ``_q``."""
        self.W.multTranspose(self._qv, self._sv)
        np.multiply(self._s, self._dim_inv_m2, out=self._node)
        self.A.mult(self._nodev, self._endsv)
        return self._ends

    # --- forces --------------------------------------------------------------------------------
    def forces(self, y: np.ndarray, break_bonds: bool = True) -> np.ndarray:
        """Nodal forces (N) at positions ``y`` (m), flat (n * dim,), breaking over-stretched bonds.

        With T V_i V_j = k1 (theta_i/m_i + theta_j/m_j) + k2 (r - r0), the bond vector is scaled
        by -T V_i V_j / r = kappa/r - k2 with kappa = k2 r0 - k1 (...): PMB's fused kernel
        (:mod:`perifem.pd.kernels`) with per-step ``kmu = kappa``, ``kmu_r0 = k2``.
        The result is a view of an internal buffer, overwritten by the next call.
        """
        t0 = time.perf_counter()
        eta = self.bond_vectors(y)
        t1 = time.perf_counter()
        n_over = self._extension(eta, self.r0, self._wr0, self._rc2, break_bonds, self._q, self._flags)
        if n_over:
            idx = np.flatnonzero(self._flags)
            self._break(idx)
            self._q[idx] = 0.0
        t2 = time.perf_counter()
        ends = self._ends_from_integrand()
        t3 = time.perf_counter()
        t = self._t
        np.multiply(self._k1, ends, out=t)
        np.subtract(self._k2r0, t, out=t)
        self._kernel(eta, t, self._k2, self._rc2, False, self._flags)
        t4 = time.perf_counter()
        f = self._transpose()
        t5 = time.perf_counter()
        tm = self.timings
        tm["matmult"] += t1 - t0
        tm["elementwise"] += (t2 - t1) + (t4 - t3)
        tm["dilatation"] += t3 - t2
        tm["transpose"] += t5 - t4
        return f

    def _break(self, idx: np.ndarray) -> None:
        super()._break(idx)
        self._wmu[idx] = 0.0
        self._update_coefficients()

    def set_mask(self, mu: np.ndarray) -> None:
        super().set_mask(mu)
        self._wmu[:] = np.where(self.mu, self.omega, 0.0)
        self._update_coefficients()

    # --- energies (collective) -----------------------------------------------------------------
    def bond_energy(self, y: np.ndarray) -> np.ndarray:
        """Not defined for a state-based model (the energy is per node): use :meth:`energy_density`."""
        raise NotImplementedError("StateOperator: the LPS energy is per node; use energy_density")

    def energy_density(self, y: np.ndarray) -> np.ndarray:
        """Elastic energy density W_i of each owned node (J/m^dim), module docstring.

        The deviatoric sum uses sum mu omega (e - theta r0/d)^2 V = S_2 - 2 theta^2 m / d^2 +
        theta^2 m_mu / d^2 (S_2 = sum mu omega e^2 V, m_mu the intact weighted volume).
        """
        mat, d = self.material, self.dim
        e = self.stretch(y) * self.r0
        theta = self.dilatation(e)
        s2 = self.incident_sum(self._wmu * e * e)
        m_mu = self.incident_sum(self._wmu * self.r0**2)
        dev = s2 + theta**2 * (m_mu - 2.0 * self.m) / d**2
        return 0.5 * mat.bulk * theta**2 + 0.5 * mat.shear_coefficient * self.inv_m * dev

    def elastic_energy(self, y: np.ndarray) -> float:
        """Total elastic energy sum W_i V_i (J; J per unit thickness in 2D) over all ranks."""
        local = float(self.energy_density(y) @ self.cloud.volume)
        return self.comm.allreduce(local, op=MPI.SUM)

    # --- stiffness -----------------------------------------------------------------------------
    def stiffness_sum(self) -> np.ndarray:
        """The Silling-Askari analogue of PMB's sum_j c/r0 V_j (Pa/m^2), a Gershgorin-type row sum
        of the linearized stiffness per V_i: sum_j mu omega V_j [a (1/m_i + 1/m_j)
        + |c_1| d r0 (R_i/m_i^2 + R_j/m_j^2)], R_i = sum_k mu omega r0 V_k (the dilatation
        couplings). Heuristic, not a proven bound: its limit measured 0.40-0.59 of the sharp
        one on lattices (delta = 3h, nu from 0.02 to 0.43, 2D and 3D)."""
        mat = self.material
        R = self.incident_sum(self._wr0)
        coupling = self.end_sum(R * self.inv_m**2)
        q = self._wmu * (mat.shear_coefficient * self._q_ends
                         + abs(mat.dilatation_coefficient) * self.dim * self.r0 * coupling)
        return self.incident_sum(q)

    def stiffness_apply(self, u: np.ndarray) -> np.ndarray:
        """Linearized stiffness about the reference, K u = B^T (T(e0 . B u) V_i V_j e0) (N).

        ``u`` is flat (n * dim,) in m; returns a new array.
        """
        du = self.bond_vectors(u)
        e0 = self.bonds.xi * self.inv_r0[:, None]
        e = np.einsum("ij,ij->i", du, e0)
        tvv = self._k1 * self._end_dilatations(e) + self._k2 * e
        np.multiply(e0, tvv[:, None], out=du)
        return self._transpose().copy()
