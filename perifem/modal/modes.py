r"""Elastic modes of one grain type: computed once, rigid modes removed, cached on disk.

The generalized problem :math:`K\phi = \omega^2 M\phi` (lumped mass :math:`M = \rho V`) is solved
for the lowest eigenpairs (:func:`perifem.modal.eigen.lowest_eigenpairs`). A free grain has
exactly 3 (2D) or 6 (3D) zero eigenvalues; more means a disconnected bond network or mesh, or a
mechanism, and is refused. The computed vectors are then made exactly M-orthogonal to the exact
rigid modes (:func:`perifem.modal.eigen.rigid_modes`) and re-diagonalized in that subspace
(Rayleigh-Ritz), so that an elastic displacement :math:`\Phi q` moves neither the centre of mass
(:math:`\sum_i m_i \phi_i = 0`) nor, to first order, the orientation
(:math:`\sum_i m_i X_i\times\phi_i = 0`): the frame of the rigid part is the mean-axis frame.

How many modes: ``k`` (a count) or ``cutoff`` (all modes with :math:`\omega \le` cutoff, rad/s).

Cache: one ``.npz`` per grain type under ``cache_dir`` (default ``$PERIFEM_MODES_CACHE`` or
``~/.cache/perifem/modes``), named by a SHA-256 of the mesh (points, cells), the material (E,
rho, influence, energy correction, Poisson's ratio for P1), the horizon, the method, the segment
filter's label and k or the cut-off.
"""
from __future__ import annotations

import dataclasses

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg

from perifem.modal.eigen import lowest_eigenpairs, rigid_modes
from perifem.modal.stiffness import METHODS, Stiffness, p1_stiffness, pd_stiffness
from perifem.pd.bonds import SegmentFilter
from perifem.pd.material import PMB
from perifem.rigid.body import boundary_mask, lumped_volumes

RIGID_TOL = 1e-8
"""An eigenvalue below RIGID_TOL times the mean K_ii / M_ii counts as a rigid (zero) mode."""


@dataclass
class ModeSet:
    """The retained elastic modes of one grain type, in its reference frame.

    Attributes
    ----------
    method : str
        ``"pd"`` (linearized peridynamics) or ``"p1"`` (P1 elasticity).
    points : ndarray (n, dim)
        Reference node positions (m).
    volume : ndarray (n,)
        Lumped nodal volumes (m^dim).
    rho : float
        Density (kg/m^dim).
    omega : ndarray (k,)
        Angular frequencies (rad/s), ascending.
    phi : ndarray (n dim, k)
        Mass-normalized mode shapes (phi^T M phi = 1; m kg^-1/2), interlaced dofs, M-orthogonal to
        the rigid modes.
    rigid_eigenvalues : ndarray (3 or 6,)
        The near-zero eigenvalues found (1/s^2), a check of the rigid-mode detection.
    pairs : ndarray (p, 2)
        Strain pairs (bonds or mesh edges).
    boundary : ndarray (n,), bool
        Surface nodes (contact candidates).
    key : str
        Cache key.
    """

    method: str
    points: np.ndarray
    volume: np.ndarray
    rho: float
    omega: np.ndarray
    phi: np.ndarray
    rigid_eigenvalues: np.ndarray
    pairs: np.ndarray
    boundary: np.ndarray
    key: str = ""
    _stretch: np.ndarray | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.points.shape[1]

    @property
    def k(self) -> int:
        """Number of retained modes."""
        return len(self.omega)

    @property
    def mass(self) -> np.ndarray:
        """Nodal masses rho V (kg)."""
        return self.rho * self.volume

    def lowest(self, k: int) -> "ModeSet":
        """The mode set of the ``k`` lowest modes (0 <= k <= :attr:`k`)."""
        if not 0 <= k <= self.k:
            raise ValueError(f"ModeSet.lowest: k = {k} is not in [0, {self.k}]")
        if k == self.k:
            return self
        return dataclasses.replace(self, omega=self.omega[:k], phi=self.phi[:, :k], _stretch=None)

    @property
    def stretch_matrix(self) -> np.ndarray:
        """Linearized stretch of every strain pair per unit modal amplitude, (p, k) (kg^-1/2)."""
        if self._stretch is None:
            i, j = self.pairs[:, 0], self.pairs[:, 1]
            xi = self.points[j] - self.points[i]
            r0 = np.sqrt(np.einsum("pd,pd->p", xi, xi))
            e0 = xi / r0[:, None]
            ph = self.phi.reshape(len(self.points), self.dim, self.k)
            self._stretch = np.einsum("pd,pdk->pk", e0, ph[j] - ph[i]) / r0[:, None]
        return self._stretch

    def nodal_strain(self, q: np.ndarray) -> np.ndarray:
        """Strain estimate of each node for modal amplitudes ``q`` (k,): the largest |stretch| of
        its strain pairs (dimensionless; compare with the critical stretch)."""
        s = np.abs(self.stretch_matrix @ np.asarray(q, float))
        out = np.zeros(len(self.points))
        np.maximum.at(out, self.pairs[:, 0], s)
        np.maximum.at(out, self.pairs[:, 1], s)
        return out

    def save(self, path: str | Path) -> Path:
        """Write to ``path`` (.npz), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
        np.savez(tmp, method=self.method, points=self.points, volume=self.volume, rho=self.rho,
                 omega=self.omega, phi=self.phi, rigid_eigenvalues=self.rigid_eigenvalues,
                 pairs=self.pairs, boundary=self.boundary, key=self.key)
        os.replace(tmp, path)
        return path

    @staticmethod
    def load(path: str | Path) -> "ModeSet":
        """Read a file written by :meth:`save`."""
        with np.load(path) as z:
            return ModeSet(str(z["method"]), z["points"], z["volume"], float(z["rho"]), z["omega"], z["phi"],
                           z["rigid_eigenvalues"], z["pairs"], z["boundary"], str(z["key"]))


def solve_modes(stiffness: Stiffness, points: np.ndarray, volume: np.ndarray, rho: float,
                k: int | None = None, cutoff: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Elastic modes of a stiffness: (omega (k,), phi (n dim, k), rigid eigenvalues).

    Exactly one of ``k`` (number of modes, >= 1) and ``cutoff`` (rad/s, > 0) is given.
    """
    if (k is None) == (cutoff is None):
        raise ValueError("modes: give exactly one of k (mode count) and cutoff (rad/s)")
    if k is not None and not (isinstance(k, (int, np.integer)) and k >= 1):
        raise ValueError(f"modes: k = {k} must be an integer >= 1")
    if cutoff is not None and not cutoff > 0:
        raise ValueError(f"modes: cutoff = {cutoff} rad/s must be > 0")
    points = np.asarray(points, float)
    n, dim = points.shape
    n_rigid = 3 if dim == 2 else 6
    n_elastic = n * dim - n_rigid
    K = stiffness.K
    m = np.repeat(rho * np.asarray(volume, float), dim)
    want = k if k is not None else 8
    if want > n_elastic - 1:
        raise ValueError(f"modes: k = {want} exceeds the {n_elastic - 1} elastic modes this mesh can give "
                         f"({n} nodes)")
    while True:
        lam, vecs = lowest_eigenpairs(K, m, n_rigid + want)
        if k is not None or np.sqrt(max(lam[-1], 0.0)) > cutoff or want >= n_elastic - 1:
            break
        want = min(2 * want, n_elastic - 1)
    zero = lam < RIGID_TOL * float(np.mean(K.diagonal() / m))
    if np.count_nonzero(zero) != n_rigid or not np.all(zero[:n_rigid]):
        raise ValueError(f"modes ({stiffness.method}): {np.count_nonzero(zero)} zero-energy modes, expected "
                         f"{n_rigid} rigid ones: the grain's {'bond network' if stiffness.method == 'pd' else 'mesh'} "
                         "is disconnected or has a mechanism (horizon too small for the mesh?)")
    G = rigid_modes(points, rho * np.asarray(volume, float))
    V = vecs - G @ (G.T @ (m[:, None] * vecs))
    s, U = np.linalg.eigh(V.T @ (m[:, None] * V))
    keep = s > 1e-6 * s.max()
    W = V @ (U[:, keep] / np.sqrt(s[keep]))
    lam_r, Y = scipy.linalg.eigh(W.T @ (K @ W))
    omega = np.sqrt(np.clip(lam_r, 0.0, None))
    phi = W @ Y
    count = k if k is not None else int(np.count_nonzero(omega <= cutoff))
    if count == 0:
        raise ValueError(f"modes: cutoff = {cutoff:.6g} rad/s is below the lowest elastic frequency "
                         f"{omega[0]:.6g} rad/s")
    return omega[:count], np.ascontiguousarray(phi[:, :count]), lam[:n_rigid]


def _digest(*arrays: np.ndarray, **params) -> str:
    h = hashlib.sha256(json.dumps(params, sort_keys=True).encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


def default_cache_dir() -> Path:
    """``$PERIFEM_MODES_CACHE``, else ``~/.cache/perifem/modes``."""
    env = os.environ.get("PERIFEM_MODES_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "perifem" / "modes"


def grain_modes(points: np.ndarray, cells: np.ndarray, material: PMB, method: str = "pd", *,
                k: int | None = None, cutoff: float | None = None, nu: float | None = None,
                correction: bool = True, segment_filter: SegmentFilter | None = None, segment_label: str = "",
                cache_dir: str | Path | None = None, use_cache: bool = True) -> ModeSet:
    """The elastic modes of one grain type, from the cache or computed (and cached).

    Parameters
    ----------
    points, cells : ndarray
        The grain's reference simplex mesh (m), e.g. ``ReferenceMesh.points``, ``.cells``.
    material : PMB
        Young's modulus, density and horizon; ``"pd"`` uses it as is.
    method : {"pd", "p1"}
        Linearized peridynamics or P1 elasticity.
    k, cutoff : int or float
        Number of modes, or the largest retained angular frequency (rad/s); exactly one.
    nu : float, optional
        Poisson's ratio of ``"p1"`` (default: the bond-based value ``material.nu``, the same
        material as ``"pd"``).
    correction : bool
        Energy correction of the bond constants (``"pd"``).
    segment_filter : callable, optional
        Bond segment filter (``"pd"``); give a ``segment_label`` that identifies it in the cache key.
    cache_dir : path, optional
        Cache folder (default :func:`default_cache_dir`).
    use_cache : bool
        Read and write the cache.
    """
    if method not in METHODS:
        raise ValueError(f"modes: method {method!r} is not one of {METHODS}")
    points = np.asarray(points, float)
    cells = np.asarray(cells, np.int64)
    if points.ndim != 2 or points.shape[1] != material.dim:
        raise ValueError(f"modes: points must be (n, {material.dim}) for a {material.dim}D material")
    if segment_filter is not None and not segment_label:
        raise ValueError("modes: a segment_filter needs a segment_label for the cache key")
    nu_p1 = material.nu if nu is None else float(nu)
    key = _digest(points, cells, method=method, E=material.E, rho=material.rho, horizon=material.delta,
                  influence=material.influence, correction=bool(correction), segment=segment_label,
                  nu=nu_p1 if method == "p1" else None, k=k, cutoff=cutoff)
    path = Path(cache_dir or default_cache_dir()) / f"{method}-{key}.npz"
    if use_cache and path.exists():
        return ModeSet.load(path)
    volume = lumped_volumes(points, cells)
    if method == "pd":
        stiff = pd_stiffness(points, volume, material, correction, segment_filter)
    else:
        stiff = p1_stiffness(points, cells, material.E, nu_p1)
    omega, phi, rigid = solve_modes(stiff, points, volume, material.rho, k=k, cutoff=cutoff)
    modes = ModeSet(method, points, volume, float(material.rho), omega, phi, rigid, stiff.pairs,
                    boundary_mask(cells, len(points)), key)
    if use_cache:
        modes.save(path)
    return modes
