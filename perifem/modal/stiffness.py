r"""Linearized stiffness matrices of one reference grain, on its nodes, for the modal model.

Two discretizations of the same grain, both with the lumped nodal mass :math:`m_i = \rho V_i`
(:math:`V_i` the lumped P1 volume, :func:`perifem.rigid.body.lumped_volumes`) and interlaced
degrees of freedom (node * dim + component), in the node order of the reference mesh:

* ``"pd"``: the PMB bond operator linearized about the reference configuration. A bond *b*
  between nodes *i* and *j* of direction :math:`e_0` and length :math:`r_0` contributes
  :math:`\pm (k_b/r_0)\, e_0 e_0^T` to the blocks ii, jj (+) and ij, ji (-), with the bond
  constant :math:`k_b = g_b c J(r_0)\beta_b V_i V_j` of :class:`perifem.pd.operator.BondOperator`
  (its energy correction included when asked), so that :math:`K u` equals its
  ``stiffness_apply(u)``.
* ``"p1"``: P1 linear elasticity on the same simplex mesh (DOLFINx), plane stress in 2D (unit
  thickness), with Young's modulus *E* and Poisson's ratio :math:`\nu`.

Each comes with its *strain pairs*: node pairs whose linearized stretch
:math:`e_0\cdot(u_j - u_i)/r_0` estimates the strain, the bonds (``"pd"``, the quantity the
critical stretch bounds) or the mesh edges (``"p1"``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from scipy.spatial import cKDTree

from perifem.mesh.nodes import NodeCloud
from perifem.pd.bonds import SegmentFilter, find_bonds
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator

METHODS = ("pd", "p1")


@dataclass(frozen=True)
class Stiffness:
    """A grain's linearized stiffness and what the modal model keeps from it.

    Attributes
    ----------
    K : scipy.sparse.csr_matrix, shape (n dim, n dim)
        Symmetric stiffness (N/m; N/m per unit thickness in 2D), interlaced dofs.
    pairs : ndarray of int64, shape (p, 2)
        Strain pairs (bonds or mesh edges), node indices.
    method : str
        ``"pd"`` or ``"p1"``.
    """

    K: sp.csr_matrix
    pairs: np.ndarray
    method: str


def _pair_blocks(i: np.ndarray, j: np.ndarray, e0: np.ndarray, kr: np.ndarray, n: int) -> sp.csr_matrix:
    """Assemble sum_b kr_b (e0 e0^T) into the blocks ii, jj (+) and ij, ji (-)."""
    dim = e0.shape[1]
    g = kr[:, None, None] * e0[:, :, None] * e0[:, None, :]
    comp = np.arange(dim)
    rows, cols, vals = [], [], []
    for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append(np.broadcast_to((a[:, None] * dim + comp)[:, :, None], g.shape).ravel())
        cols.append(np.broadcast_to((b[:, None] * dim + comp)[:, None, :], g.shape).ravel())
        vals.append(sign * g.ravel())
    K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n * dim, n * dim))
    return K.tocsr()


def pd_stiffness(points: np.ndarray, volume: np.ndarray, material: PMB, correction: bool = True,
                 segment_filter: SegmentFilter | None = None) -> Stiffness:
    """Linearized PMB stiffness of one grain's nodes (serial).

    Parameters
    ----------
    points : ndarray (n, dim)
        Reference node positions (m).
    volume : ndarray (n,)
        Nodal volumes (m^dim).
    material : PMB
        Material and horizon.
    correction : bool
        Energy correction of the bond constants (as in the full peridynamic model).
    segment_filter : callable, optional
        Bond segment filter (:func:`perifem.pd.bonds.find_bonds`).
    """
    points = np.asarray(points, float)
    n, dim = points.shape
    if material.dim != dim:
        raise ValueError(f"pd_stiffness: material dim {material.dim} != points dim {dim}")
    cloud = NodeCloud(MPI.COMM_SELF, points, volume, np.zeros(n, np.int64), 0, n)
    bonds = find_bonds(cloud, material.delta, segment_filter=segment_filter)
    op = BondOperator(cloud, bonds, material, correction=correction, fused=False)
    e0 = bonds.xi * op.inv_r0[:, None]
    K = _pair_blocks(bonds.i, bonds.j, e0, op.k * op.inv_r0, n)
    return Stiffness(K, np.column_stack([bonds.i, bonds.j]), "pd")


def mesh_edges(cells: np.ndarray) -> np.ndarray:
    """Unique edges (p, 2) of a simplex mesh, sorted node pairs."""
    cells = np.asarray(cells, dtype=np.int64)
    d1 = cells.shape[1]
    a, b = np.triu_indices(d1, k=1)
    edges = np.sort(np.column_stack([cells[:, a].ravel(), cells[:, b].ravel()]), axis=1)
    return np.unique(edges, axis=0)


def p1_stiffness(points: np.ndarray, cells: np.ndarray, E: float, nu: float) -> Stiffness:
    """P1 linear-elastic stiffness of a simplex mesh, assembled by DOLFINx (serial).

    Parameters
    ----------
    points : ndarray (n, dim)
        Node coordinates (m).
    cells : ndarray (c, dim + 1)
        Triangles (2D, plane stress, unit thickness) or tetrahedra (3D).
    E : float
        Young's modulus (Pa), > 0.
    nu : float
        Poisson's ratio, in (-1, 1/2).
    """
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc

    from perifem.mesh.fem import reference_to_dolfinx
    from perifem.mesh.grain import ReferenceMesh

    if not E > 0:
        raise ValueError(f"p1_stiffness: E = {E} must be > 0")
    if not -1.0 < nu < 0.5:
        raise ValueError(f"p1_stiffness: nu = {nu} must be in (-1, 0.5)")
    points = np.asarray(points, float)
    n, dim = points.shape
    ref = ReferenceMesh("modal", {}, 1.0, 0.0, points, np.asarray(cells, np.int64), 0.0)
    msh = reference_to_dolfinx(ref, MPI.COMM_SELF)
    V = fem.VectorFunctionSpace(msh, ("CG", 1))
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    if dim == 2:
        lam = 2.0 * lam * mu / (lam + 2.0 * mu)  # plane stress
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)

    def sigma(w):
        eps = ufl.sym(ufl.grad(w))
        return 2.0 * mu * eps + lam * ufl.tr(eps) * ufl.Identity(dim)

    A = petsc.assemble_matrix(fem.form(ufl.inner(sigma(u), ufl.sym(ufl.grad(v))) * ufl.dx))
    A.assemble()
    indptr, indices, data = A.getValuesCSR()
    A.destroy()
    K_dx = sp.csr_matrix((data, indices, indptr), shape=(n * dim, n * dim))
    # DOLFINx renumbers the nodes: map its dofs back onto the reference node order
    xd = V.tabulate_dof_coordinates()[:, :dim]
    dist, node_of_dof = cKDTree(points).query(xd)
    if len(xd) != n or np.max(dist) > 1e-9 * np.ptp(points) or len(np.unique(node_of_dof)) != n:
        raise ValueError("p1_stiffness: the DOLFINx dofs do not match the mesh nodes one to one")
    perm = (node_of_dof[:, None] * dim + np.arange(dim)).ravel()  # reference dof of each DOLFINx dof
    P = sp.csr_matrix((np.ones(n * dim), (perm, np.arange(n * dim))), shape=(n * dim, n * dim))
    K = (P @ K_dx @ P.T).tocsr()
    K = 0.5 * (K + K.T)
    return Stiffness(K.tocsr(), mesh_edges(cells), "p1")
