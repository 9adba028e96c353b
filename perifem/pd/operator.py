r"""The PMB bond operator as distributed PETSc matrices.

With one block row per owned bond (block size = dim), the bond-difference matrix ``B`` (-1 at
node i, +1 at node j; MPIAIJ, stored as MAIJ over the scalar pair matrix, see
:mod:`perifem.pd.matrices`) maps nodal positions y to deformed bond vectors
:math:`\eta = B y`. The bond forces are elementwise, and the nodal forces (N) are

.. math:: F = B^T (t \circ \eta), \qquad t_b = k_b \mu_b \left(\frac1{r_b} - \frac1{r_{0b}}\right),
          \quad k_b = g_b\, c\, J(r_{0b})\, \beta_b V_i V_j,

with :math:`g_b` the optional energy correction (1 without it). This is
:math:`g c J s \mu e V_i V_j` on node i and its negative on node j (total momentum is
conserved exactly: each bond adds equal and opposite forces). Breaking (stretch above ``s0``) only
zeroes the irreversible mask :math:`\mu`. A second, scalar matrix ``W`` (nb x n) with the volume of
the *other* end, V_j in column i and V_i in column j, gives node sums over incident bonds,
:math:`(W^T q)_i = \sum_{b \ni i} q_b V_{other}`: the damage
:math:`1 - \sum \mu V_j / \sum V_j`, the elastic energy density, and the Silling-Askari sums.
PETSc's scatter inside MatMult / MatMultTranspose supplies the off-rank partners.

The elementwise part is one fused pass per bond (numba) or in-place numpy ufuncs on cache-sized
chunks (:mod:`perifem.pd.kernels`). When no bond of any rank reaches an off-rank node (grains
whole on a rank, as in the bulk scenes), :meth:`BondOperator.forces` skips the three passes and
their bond buffer: one compiled pass gathers both ends, computes the force and scatter-adds it,
with the products' floating-point operations in their order (equal forces, bit for bit),
1.3-2x faster (``make bench-pd``). ``[solver] pd_fused = false`` (or ``PERIFEM_PD_FUSED=false``)
keeps the matrix products.
"""
from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from perifem.compiled import pd_fused
from perifem.mesh.nodes import NodeCloud
from perifem.pd.bonds import Bonds
from perifem.pd.kernels import get_kernel, local_force_kernel
from perifem.pd.matrices import difference_matrix, pair_matrix
from perifem.pd.material import PMB

class BondOperator:
    """PMB forces, damage and energies of the bonds owned by this rank.

    Parameters
    ----------
    cloud : NodeCloud
        Owned nodes (global contiguous numbering = vector layout).
    bonds : Bonds
        Bonds of this rank (from :func:`perifem.pd.bonds.find_bonds`).
    material : PMB
        Material; ``material.delta`` should equal ``bonds.delta``.
    correction : bool
        Energy (surface and quadrature) correction: scale each bond by ``(g_i + g_j)/2`` with
        ``g_i = int_H J r dV / sum_j J r0 beta V_j``, the ratio of the continuum to the discrete
        energy density of node i under an isotropic stretch. Interior nodes then have the
        continuum energy for isotropic strain whatever the node spacing, and nodes near a free
        surface recover the bonds they miss (Le & Bobaru 2018's energy method).
    kernel : {"numpy", "numba"}, optional
        Elementwise kernel (:mod:`perifem.pd.kernels`); default numba when importable.
    matrix : {"maij", "aij"}, optional
        Storage of B (:mod:`perifem.pd.matrices`); default MAIJ over the scalar pair matrix.
    fused : bool, optional
        Evaluate forces in one compiled pass over the bonds (needs numba and every bond local on
        every rank). Default: when possible, unless switched off (:func:`perifem.compiled.pd_fused`);
        True where it is not possible is an error.

    Attributes
    ----------
    mu : ndarray of bool, shape (nb,)
        Unbroken-bond mask (irreversible).
    fused : bool
        Whether :meth:`forces` takes the fused pass.
    timings : dict
        Accumulated seconds of ``matmult``, ``elementwise``, ``transpose`` (or ``fused``) in
        :meth:`forces` and ``damage`` in :meth:`damage`.
    """

    def __init__(self, cloud: NodeCloud, bonds: Bonds, material: PMB, correction: bool = True,
                 kernel: str | None = None, matrix: str | None = None, fused: bool | None = None) -> None:
        if material.dim != cloud.dim:
            raise ValueError(f"BondOperator: material dim {material.dim} != cloud dim {cloud.dim}")
        if not np.isclose(material.delta, bonds.delta, rtol=1e-12):
            raise ValueError(f"BondOperator: material delta {material.delta} != bond delta {bonds.delta}")
        self.cloud, self.bonds, self.material = cloud, bonds, material
        self.comm = cloud.comm
        dim, n, nb = cloud.dim, cloud.n, bonds.n
        self.dim, self.n, self.nb = dim, n, nb
        pcomm = PETSc.Comm(self.comm)

        self.matrix_storage, self.B, self._S = difference_matrix(pcomm, bonds.i, bonds.j, n, dim, matrix)
        self.W = pair_matrix(pcomm, bonds.i, bonds.j, bonds.vol_j, bonds.vol_i, n)

        # PETSc vectors wrapping numpy buffers (numpy writes are seen by MatMult directly).
        self._y = np.zeros(n * dim)
        self._eta = np.zeros(nb * dim)
        self._f = np.zeros(n * dim)
        self._q = np.zeros(nb)
        self._s = np.zeros(n)
        self._yv = PETSc.Vec().createWithArray(self._y, size=(n * dim, None), bsize=dim, comm=pcomm)
        self._etav = PETSc.Vec().createWithArray(self._eta, size=(nb * dim, None), bsize=dim, comm=pcomm)
        self._fv = PETSc.Vec().createWithArray(self._f, size=(n * dim, None), bsize=dim, comm=pcomm)
        self._qv = PETSc.Vec().createWithArray(self._q, size=(nb, None), comm=pcomm)
        self._sv = PETSc.Vec().createWithArray(self._s, size=(n, None), comm=pcomm)
        self.kernel_name, self._kernel = get_kernel(kernel)
        self._flags = np.zeros(nb, dtype=bool)
        self.timings = {"matmult": 0.0, "elementwise": 0.0, "transpose": 0.0, "damage": 0.0}
        self._fused = self._fused_pass(fused)
        self.fused = self._fused is not None
        if self.fused:
            self.timings["fused"] = 0.0

        self.r0 = bonds.length
        self.inv_r0 = 1.0 / self.r0
        self.k = material.c * material.J(self.r0) * bonds.beta * bonds.vol_i * bonds.vol_j
        if correction:
            self.k *= self._correction_factors()
        self.mu = np.ones(nb, dtype=bool)
        self._kmu = self.k.copy()
        self._kmu_r0 = self.k * self.inv_r0
        self._rc2 = self._critical_r2()
        self.n_broken_local = 0
        self._volume_sum = self.incident_sum(np.ones(nb))
        self._damage = np.zeros(n)
        self._damage_stale = False

    def _fused_pass(self, wanted: bool | None) -> tuple | None:
        """(kernel, local i, local j) of the fused force pass, or None (collective)."""
        required = bool(wanted)
        if wanted is None:
            wanted = pd_fused()
        if not wanted:
            return None
        kernel = local_force_kernel() if self.kernel_name == "numba" else None
        lo, hi = self.cloud.offset, self.cloud.offset + self.n
        local = bool(np.all((self.bonds.j >= lo) & (self.bonds.j < hi)))
        local = self.comm.allreduce(local, op=MPI.LAND)
        if required and (kernel is None or not local):
            why = "numba kernel unavailable" if kernel is None else "bonds reach off-rank nodes"
            raise ValueError(f"BondOperator: fused=True impossible ({why})")
        if kernel is None or not local:
            return None
        return kernel, (self.bonds.i - lo).astype(np.int32), (self.bonds.j - lo).astype(np.int32)

    def _correction_factors(self) -> np.ndarray:
        """Per-bond factors (g_i + g_j)/2 of the energy correction (collective)."""
        mat, dim = self.material, self.dim
        discrete = self.incident_sum(mat.J(self.r0) * self.r0 * self.bonds.beta)
        continuum = (2.0 if dim == 2 else 4.0) * np.pi * mat.moment(dim)
        g = continuum / np.where(discrete > 0, discrete, continuum)
        g_i = g[self.bonds.i - self.cloud.offset]
        g_j = self.bond_vectors(np.repeat(g, dim))[:, 0] + g_i
        return 0.5 * (g_i + g_j)

    # --- core products -----------------------------------------------------------------------
    def bond_vectors(self, y: np.ndarray) -> np.ndarray:
        """Deformed bond vectors B y, shape (nb, dim) (m); a view of an internal buffer."""
        self._y[:] = y.reshape(-1)
        self.B.mult(self._yv, self._etav)
        return self._eta.reshape(self.nb, self.dim)

    def _transpose(self) -> np.ndarray:
        """B^T applied to the bond buffer, shape (n * dim,) (a view of an internal buffer)."""
        self.B.multTranspose(self._etav, self._fv)
        return self._f

    def incident_sum(self, q: np.ndarray) -> np.ndarray:
        """Node sums over incident bonds, sum_{b ni i} q_b V_other (W^T q), shape (n,); a copy."""
        self._q[:] = q
        self.W.multTranspose(self._qv, self._sv)
        return self._s.copy()

    # --- forces --------------------------------------------------------------------------------
    def forces(self, y: np.ndarray, break_bonds: bool = True) -> np.ndarray:
        """Nodal forces (N) at positions ``y`` (m), flat (n * dim,), breaking over-stretched bonds.

        The result is a view of an internal buffer, overwritten by the next call.
        """
        if self._fused is not None:
            return self._fused_forces(y, break_bonds)
        t0 = time.perf_counter()
        eta = self.bond_vectors(y)
        t1 = time.perf_counter()
        self._elementwise(eta, break_bonds)
        t2 = time.perf_counter()
        f = self._transpose()
        t3 = time.perf_counter()
        tm = self.timings
        tm["matmult"] += t1 - t0
        tm["elementwise"] += t2 - t1
        tm["transpose"] += t3 - t2
        return f

    def _fused_forces(self, y: np.ndarray, break_bonds: bool) -> np.ndarray:
        """:meth:`forces` in one compiled pass over the (local) bonds."""
        t0 = time.perf_counter()
        kernel, i, j = self._fused
        if kernel(self.dim, y.reshape(-1), i, j, self._kmu, self._kmu_r0, self._rc2, break_bonds,
                  self._flags, self._f):
            idx = np.flatnonzero(self._flags)
            self._flags[idx] = False
            self._break(idx)
        self.timings["fused"] += time.perf_counter() - t0
        return self._f

    def _elementwise(self, eta: np.ndarray, break_bonds: bool) -> None:
        """eta <- t * eta in place (t = k mu (1/r - 1/r0)); over-stretched bonds break."""
        if self._kernel(eta, self._kmu, self._kmu_r0, self._rc2, break_bonds, self._flags):
            self._break(np.flatnonzero(self._flags))

    def _critical_r2(self) -> np.ndarray:
        """Squared critical bond lengths (r0 (1 + s0))^2 (m^2); inf without fracture."""
        return (self.r0 * (1.0 + self.material.s0)) ** 2

    def _break(self, idx: np.ndarray) -> None:
        """Break bonds ``idx`` (local indices) for good."""
        self.mu[idx] = False
        self._kmu[idx] = 0.0
        self._kmu_r0[idx] = 0.0
        self._rc2[idx] = np.inf
        self.n_broken_local += len(idx)
        self._damage_stale = True

    def set_mask(self, mu: np.ndarray) -> None:
        """Replace the unbroken-bond mask (e.g. to restore a saved state or pre-break a notch)."""
        mu = np.asarray(mu, dtype=bool)
        if mu.shape != (self.nb,):
            raise ValueError(f"set_mask: expected shape ({self.nb},), got {mu.shape}")
        self.mu[:] = mu
        self._kmu[:] = np.where(mu, self.k, 0.0)
        self._kmu_r0[:] = self._kmu * self.inv_r0
        self._rc2[:] = np.where(mu, self._critical_r2(), np.inf)
        self.n_broken_local = int(np.count_nonzero(~mu))
        self._damage_stale = True

    # --- diagnostics (collective) --------------------------------------------------------------
    @property
    def n_broken(self) -> int:
        """Broken bonds over all ranks."""
        return self.comm.allreduce(self.n_broken_local, op=MPI.SUM)

    def stretch(self, y: np.ndarray) -> np.ndarray:
        """Bond stretches (|eta| - r0)/r0 at positions ``y``, shape (nb,)."""
        eta = self.bond_vectors(y)
        return np.sqrt(np.einsum("ij,ij->i", eta, eta)) * self.inv_r0 - 1.0

    def bond_energy(self, y: np.ndarray) -> np.ndarray:
        """Elastic energy of each bond, k mu s^2 r0 / 2 (J), shape (nb,)."""
        s = self.stretch(y)
        return 0.5 * self._kmu * s * s * self.r0

    def elastic_energy(self, y: np.ndarray) -> float:
        """Total elastic energy (J; J per unit thickness in 2D) over all ranks."""
        return self.comm.allreduce(float(self.bond_energy(y).sum()), op=MPI.SUM)

    def energy_density(self, y: np.ndarray) -> np.ndarray:
        """Elastic energy density of each owned node, half its bonds' energy over V_i (J/m^dim)."""
        b = self.bonds
        return 0.5 * self.incident_sum(self.bond_energy(y) / (b.vol_i * b.vol_j))

    def damage(self) -> np.ndarray:
        """Damage of each owned node, 1 - sum(mu V_j)/sum(V_j) over its bonds, in [0, 1] (a copy).

        Recomputed (one W^T product) only when some rank broke bonds since the last call; the
        check costs one small allreduce.
        """
        t0 = time.perf_counter()
        if self.comm.allreduce(self._damage_stale, op=MPI.LOR):
            total = self._volume_sum
            intact = self.incident_sum(self.mu.astype(float))
            self._damage = np.where(total > 0, 1.0 - intact / np.where(total > 0, total, 1.0), 0.0)
            self._damage_stale = False
        self.timings["damage"] += time.perf_counter() - t0
        return self._damage.copy()

    def stiffness_sum(self) -> np.ndarray:
        """sum_j c J beta V_j / r0 over intact bonds of each owned node (Pa/m^2)."""
        b = self.bonds
        return self.incident_sum(self._kmu_r0 / (b.vol_i * b.vol_j))

    def stiffness_apply(self, u: np.ndarray) -> np.ndarray:
        """Linearized stiffness about the reference, K u = B^T (k mu / r0 (e0 . B u) e0) (N).

        ``u`` is flat (n * dim,) in m; returns a new array.
        """
        du = self.bond_vectors(u)
        e0 = self.bonds.xi * self.inv_r0[:, None]
        g = np.einsum("ij,ij->i", du, e0) * self._kmu_r0
        du[:] = e0 * g[:, None]
        return self._transpose().copy()
