r"""The lowest eigenpairs of :math:`K\phi = \lambda M\phi` (SLEPc, shift-and-invert), and the
exact rigid-body modes of a node set.

A free grain's stiffness is singular (its rigid motions cost no energy), so the spectral
transformation uses a small *negative* shift :math:`\sigma = -10^{-4}\,\overline{K_{ii}/M_{ii}}`:
:math:`K - \sigma M` is then symmetric positive definite and factorized once (LU), and the
eigenvalues nearest :math:`\sigma` (the rigid zeros first, then the lowest elastic ones) converge
fastest. :math:`M` is the diagonal lumped mass.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc


def _petsc_aij(A: sp.csr_matrix) -> PETSc.Mat:
    A = A.tocsr()
    A.sort_indices()
    return PETSc.Mat().createAIJWithArrays(A.shape, (A.indptr.astype(PETSc.IntType),
                                                     A.indices.astype(PETSc.IntType), A.data),
                                           comm=PETSc.COMM_SELF)


def lowest_eigenpairs(K: sp.csr_matrix, m_diag: np.ndarray, nev: int, tol: float = 1e-10
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The ``nev`` eigenpairs of K phi = lambda M phi nearest 0 from above (serial).

    Parameters
    ----------
    K : sparse (N, N)
        Symmetric positive semi-definite stiffness (N/m).
    m_diag : ndarray (N,)
        Diagonal of the lumped mass matrix (kg), > 0.
    nev : int
        Number of eigenpairs, 1 <= nev < N.
    tol : float
        Relative residual tolerance of SLEPc.

    Returns
    -------
    lam : ndarray (nev,)
        Eigenvalues (1/s^2), ascending.
    phi : ndarray (N, nev)
        Eigenvectors, M-orthonormal.
    """
    from slepc4py import SLEPc

    N = K.shape[0]
    if not 1 <= nev < N:
        raise ValueError(f"lowest_eigenpairs: nev = {nev} must be in [1, {N - 1}] (number of dofs - 1)")
    m_diag = np.asarray(m_diag, float)
    if m_diag.shape != (N,) or np.any(m_diag <= 0):
        raise ValueError("lowest_eigenpairs: the lumped masses must be > 0, one per dof")
    A = _petsc_aij(K)
    B = _petsc_aij(sp.diags(m_diag).tocsr())
    sigma = -1e-4 * float(np.mean(K.diagonal() / m_diag))
    eps = SLEPc.EPS().create(comm=PETSc.COMM_SELF)
    eps.setOperators(A, B)
    eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
    eps.setDimensions(nev, min(N, max(2 * nev + 1, nev + 16)))
    eps.setTarget(sigma)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(sigma)
    ksp = st.getKSP()
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    eps.setTolerances(tol, 1000)
    eps.solve()
    nconv = eps.getConverged()
    if nconv < nev:
        raise RuntimeError(f"lowest_eigenpairs: SLEPc converged {nconv} of {nev} eigenpairs")
    lam = np.empty(nconv)
    vecs = np.empty((N, nconv))
    vr = A.createVecRight()
    for k in range(nconv):
        lam[k] = eps.getEigenpair(k, vr).real
        vecs[:, k] = vr.array
    for obj in (vr, eps, A, B):
        obj.destroy()
    order = np.argsort(lam)[:nev]
    lam, vecs = lam[order], vecs[:, order]
    norms = np.sqrt(np.einsum("ik,i,ik->k", vecs, m_diag, vecs))
    return lam, vecs / norms


def rigid_modes(points: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Exact rigid-body modes of a node set, M-orthonormal (lumped nodal masses).

    Translations along each axis and rotations about the centre of mass: 3 in 2D, 6 in 3D.

    Parameters
    ----------
    points : ndarray (n, dim)
        Node positions (m).
    mass : ndarray (n,)
        Nodal masses (kg).

    Returns
    -------
    ndarray (n dim, 3 or 6)
        Interlaced dofs.
    """
    points = np.asarray(points, float)
    n, dim = points.shape
    c = (mass[:, None] * points).sum(axis=0) / mass.sum()
    r = points - c
    cols = [np.tile(np.eye(dim)[a], n) for a in range(dim)]
    if dim == 2:
        cols.append(np.column_stack([-r[:, 1], r[:, 0]]).ravel())
    else:
        cols += [np.cross(np.eye(3)[a], r).ravel() for a in range(3)]
    G = np.column_stack(cols)
    m = np.repeat(mass, dim)
    L = np.linalg.cholesky(G.T @ (m[:, None] * G))
    return np.linalg.solve(L, G.T).T
