r"""Contact law between node pairs: normal penalty, symmetric damping, friction.

For two nodes *a*, *b* of different grains at distance :math:`r < R_c` (unit vector *e* from *a*
to *b*, overlap :math:`\delta = R_c - r`):

* normal spring: force density :math:`-K_n \delta V_b e` on *a*, i.e. the pair force
  :math:`k\delta` with :math:`k = K_n V_a V_b`, equal and opposite on *b* (repulsive only:
  pairs beyond :math:`R_c` exert nothing);
* normal damping, symmetric per pair so that Newton's third law holds with unequal volumes:
  :math:`c = 2\zeta\sqrt{k\, m_{ab}}`, :math:`m_{ab} = m_a m_b/(m_a + m_b)`, acting on the
  approach speed :math:`v_n = (v_a - v_b)\cdot e`. The total normal force
  :math:`F_n = k\delta + c v_n` is **clipped to** :math:`F_n \ge 0`: while separating fast, the
  dashpot would otherwise pull the nodes together (an attractive, "sticky" contact). The clip
  makes the restitution differ from the linear-oscillator (Tsuji) value; see :mod:`.calibrate`;
* Coulomb friction with a Cundall-Strack tangential spring :math:`k_t = \kappa k` and dashpot
  :math:`c_t = 2\zeta\sqrt{k_t m_{ab}}`. The spring elongation :math:`\xi` is per-pair history
  (keyed by the global ids of the two nodes): every evaluation it is turned into the current
  tangent plane (length kept) and grows by the tangential part of the relative displacement of
  *a* with respect to *b* since the previous evaluation. The trial force on *a*,
  :math:`F_t = -k_t\xi - c_t v_t`, opposes the relative tangential motion (PeriDEM points it
  along the relative velocity: not repeated here). When :math:`|F_t| > \mu F_n` the pair slides:
  :math:`F_t \leftarrow \mu F_n F_t/|F_t|` and the spring is reset to :math:`\xi = -F_t/k_t`.
  A pair that leaves :math:`R_c` forgets its history.

Walls use the same law with the wall as the mirror image of the node: :math:`V_b = V_a`,
:math:`m_{ab} = m_a` (infinitely heavy wall), *r* the signed distance of the node from the plane;
the wall's :math:`K_n` is thus a stiffness per unit grain-node volume squared, in the units of the
grain-grain :math:`K_n`.

The relative displacement is taken from positions (not ``v dt``), so the history needs no time
step and an evaluation repeated at the same positions adds nothing; with velocity Verlet it
equals :math:`v_{n+1/2}\Delta t` exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from perifem.contact.kernels import pair_kernel, run_pair_kernel
from perifem.pd.material import bulk_modulus

__all__ = ["ContactNodes", "PairLaw", "LawTable", "laws_from_scene", "PairHistory", "PairResult", "evaluate_pairs",
           "kn_from_materials",
           "bulk_modulus", "tsuji_zeta"]


def tsuji_zeta(restitution: float) -> float:
    r"""Damping ratio of a linear spring-dashpot with restitution *e* (Tsuji 1992).

    :math:`\zeta = -\ln e / \sqrt{\pi^2 + \ln^2 e}`; 0 for e = 1. Only a starting value for
    node-to-node contact with a clipped normal force (:func:`perifem.contact.calibrate.calibrate_zeta`).
    """
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution = {restitution} must be in (0, 1]")
    ln = math.log(restitution)
    return -ln / math.sqrt(math.pi**2 + ln**2)


def kn_from_materials(K_a: float, K_b: float, horizon: float) -> float:
    """PeriDEM's normal stiffness Kn = 18 K_eff / (pi horizon^5), K_eff the harmonic mean (N/m^7).

    The same formula in 2D and 3D (PeriDEM's choice); ``horizon`` is the smaller horizon of the pair.
    """
    if not (K_a > 0 and K_b > 0 and horizon > 0):
        raise ValueError("kn_from_materials: moduli and horizon must be > 0")
    k_eff = 2.0 * K_a * K_b / (K_a + K_b)
    return 18.0 * k_eff / (math.pi * horizon**5)


@dataclass(frozen=True)
class PairLaw:
    """Contact law of one pair of grain types (or a grain type and a wall).

    Attributes
    ----------
    Kn : float
        Normal penalty stiffness (N/m^7 in 3D; N/m^6 per unit thickness in 2D): pair force
        Kn (Rc - r) V_a V_b.
    Rc : float
        Contact radius (m).
    zeta : float
        Damping ratio of the normal (and tangential) dashpot, >= 0.
    mu : float
        Coulomb friction coefficient, >= 0 (0: no tangential force at all).
    kt_ratio : float
        Tangential over normal spring stiffness kappa (default 2/7, the value of a uniform
        elastic sphere in Mindlin's theory with nu ~ 0.3 is close to it).
    """

    Kn: float
    Rc: float
    zeta: float = 0.0
    mu: float = 0.0
    kt_ratio: float = 2.0 / 7.0

    def __post_init__(self) -> None:
        if not (self.Kn > 0 and self.Rc > 0):
            raise ValueError(f"PairLaw: Kn = {self.Kn} and Rc = {self.Rc} must be > 0")
        if self.zeta < 0 or self.mu < 0 or self.kt_ratio <= 0:
            raise ValueError("PairLaw: zeta, mu must be >= 0 and kt_ratio > 0")


_FIELDS = ("Kn", "Rc", "zeta", "mu", "kt_ratio")


@dataclass
class LawTable:
    """Laws for every unordered pair of ``n_types`` grain types, as lookup arrays.

    Parameters
    ----------
    n_types : int
    laws : mapping (i, j) -> PairLaw
        Every unordered pair of types 0..n_types-1 (i <= j) must be given (or ``default``).
    default : PairLaw, optional
        Law of pairs not in ``laws``.
    """

    n_types: int
    laws: Mapping[tuple[int, int], PairLaw] = field(default_factory=dict)
    default: PairLaw | None = None

    def __post_init__(self) -> None:
        n = self.n_types
        self.table = {f: np.empty((n, n)) for f in _FIELDS}
        for i in range(n):
            for j in range(i, n):
                law = self.laws.get((i, j), self.laws.get((j, i), self.default))
                if law is None:
                    raise ValueError(f"LawTable: no contact law for grain types ({i}, {j})")
                for f in _FIELDS:
                    self.table[f][i, j] = self.table[f][j, i] = getattr(law, f)

    @staticmethod
    def uniform(law: PairLaw) -> "LawTable":
        """One law for a single grain type."""
        return LawTable(1, default=law)

    @property
    def max_rc(self) -> float:
        """Largest contact radius of any pair (m)."""
        return float(self.table["Rc"].max())

    def lookup(self, ta: np.ndarray, tb: np.ndarray) -> dict[str, np.ndarray]:
        """Per-pair law arrays for type arrays ``ta``, ``tb``."""
        return {f: self.table[f][ta, tb] for f in _FIELDS}


class PairHistory:
    """Tangential spring elongation per contact pair, keyed by an int64 pair key (sorted).

    ``xi`` (m, dim) is the spring elongation, ``rel`` (m, dim) the relative position of the pair
    at the last evaluation (for the displacement increment).
    """

    def __init__(self, dim: int) -> None:
        self.keys = np.zeros(0, dtype=np.int64)
        self.xi = np.zeros((0, dim))
        self.rel = np.zeros((0, dim))

    def __len__(self) -> int:
        return len(self.keys)

    def fetch(self, keys: np.ndarray, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spring and previous relative position of the pairs ``keys`` (sorted, unique).

        New pairs get xi = 0 and their current relative position ``rel`` (no increment).
        """
        xi = np.zeros_like(rel)
        prev = rel.copy()
        if len(self.keys) and len(keys):
            pos = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
            hit = self.keys[pos] == keys
            xi[hit] = self.xi[pos[hit]]
            prev[hit] = self.rel[pos[hit]]
        return xi, prev

    def store(self, keys: np.ndarray, xi: np.ndarray, rel: np.ndarray) -> None:
        """Replace the history by that of the active pairs ``keys`` (sorted)."""
        self.keys, self.xi, self.rel = keys, xi, rel


@dataclass
class PairResult:
    """Per-pair outcome of :func:`evaluate_pairs`.

    Attributes
    ----------
    force : ndarray (m, dim)
        Force on node *a* (N); *b* gets the opposite.
    xi : ndarray (m, dim)
        Updated tangential spring elongation (m).
    energy : ndarray (m,)
        Elastic energy of the normal and tangential springs (J).
    sliding : ndarray (m,), bool
        Pairs at the Coulomb limit.
    normal : ndarray (m,)
        Clipped normal force magnitude (N).
    """

    force: np.ndarray
    xi: np.ndarray
    energy: np.ndarray
    sliding: np.ndarray
    normal: np.ndarray


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _norm(a: np.ndarray) -> np.ndarray:
    """Row norms, the same operations as ``np.linalg.norm(a, axis=1)`` without its overhead."""
    return np.sqrt(np.add.reduce(a * a, axis=1))


def evaluate_pairs(e: np.ndarray, r: np.ndarray, v_rel: np.ndarray, rel: np.ndarray, rel_prev: np.ndarray,
                   xi_old: np.ndarray, k: np.ndarray, m_red: np.ndarray, law: Mapping[str, np.ndarray]
                   ) -> PairResult:
    """Contact forces of active pairs (vectorized; see the module docstring for the law).

    Parameters
    ----------
    e : ndarray (m, dim)
        Unit vectors from *a* towards *b* (for a wall: minus the wall normal).
    r : ndarray (m,)
        Distances (m), below ``law["Rc"]`` (may be negative for a node behind a wall).
    v_rel : ndarray (m, dim)
        Velocity of *a* relative to *b* (m/s).
    rel, rel_prev : ndarray (m, dim)
        Position of *a* relative to *b* (or to a material point of the wall) now and at the last
        evaluation (m).
    xi_old : ndarray (m, dim)
        Tangential spring elongation from the history (m).
    k : ndarray (m,)
        Normal pair stiffness Kn V_a V_b (N/m).
    m_red : ndarray (m,)
        Reduced mass of the pair (kg).
    law : mapping
        Per-pair arrays ``Rc``, ``zeta``, ``mu``, ``kt_ratio``.

    Uses the compiled kernel of :mod:`perifem.contact.kernels` when numba is importable (same
    floating-point operations), else numpy.
    """
    kernel = pair_kernel()
    if kernel is not None:
        return PairResult(*run_pair_kernel(kernel, e, r, v_rel, rel, rel_prev, xi_old, k, m_red, law))
    delta = law["Rc"] - r
    zeta = law["zeta"]
    vn = _rowdot(v_rel, e)
    fn = np.maximum(k * delta + 2.0 * zeta * np.sqrt(k * m_red) * vn, 0.0)
    force = -fn[:, None] * e
    energy = 0.5 * k * delta**2
    mu = law["mu"]
    fr = mu > 0
    if len(r) == 0 or not fr.any():
        return PairResult(force, np.zeros_like(xi_old), energy, np.zeros(len(r), dtype=bool), fn)
    sel = slice(None) if fr.all() else np.flatnonzero(fr)  # all pairs frictional: views, no gathers
    ef, kt = e[sel], law["kt_ratio"][sel] * k[sel]
    old = xi_old[sel]
    turned = old - _rowdot(old, ef)[:, None] * ef
    n_old, n_new = _norm(old), _norm(turned)
    scale = np.divide(n_old, n_new, out=np.ones_like(n_old), where=n_new > 1e-300)
    turned *= scale[:, None]
    step = rel[sel] - rel_prev[sel]
    step -= _rowdot(step, ef)[:, None] * ef
    xf = turned + step
    vt = v_rel[sel] - vn[sel][:, None] * ef
    ft = -kt[:, None] * xf - (2.0 * zeta[sel] * np.sqrt(kt * m_red[sel]))[:, None] * vt
    ft_norm = _norm(ft)
    limit = mu[sel] * fn[sel]
    slide = ft_norm > limit
    ft *= np.divide(limit, ft_norm, out=np.ones_like(limit), where=slide)[:, None]  # x 1 where sticking
    xf = np.where(slide[:, None], -ft / kt[:, None], xf)
    force[sel] += ft
    energy[sel] += 0.5 * kt * _rowdot(xf, xf)
    if isinstance(sel, slice):
        return PairResult(force, xf, energy, slide, fn)
    xi = np.zeros_like(xi_old)
    sliding = np.zeros(len(r), dtype=bool)
    xi[sel], sliding[sel] = xf, slide
    return PairResult(force, xi, energy, sliding, fn)


@dataclass
class ContactNodes:
    """What the contact model needs to know of the owned nodes of one rank.

    Attributes
    ----------
    comm : MPI.Comm
    volume : ndarray (n,)
        Nodal volumes (m^dim).
    mass : ndarray (n,)
        Nodal masses rho V (kg) for the pair damping.
    grain : ndarray (n,), int
        Global grain id.
    gtype : ndarray (n,), int
        Grain type (index into the :class:`LawTable`).
    gid : ndarray (n,), int
        Global node id (unique over all ranks; keys of the friction history).
    boundary : ndarray (n,), bool
        Contact candidates (grain surface nodes).
    """

    comm: Any
    volume: np.ndarray
    mass: np.ndarray
    grain: np.ndarray
    gtype: np.ndarray
    gid: np.ndarray
    boundary: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.volume)
        self.volume = np.asarray(self.volume, dtype=float)
        self.mass = np.asarray(self.mass, dtype=float)
        for name in ("grain", "gtype", "gid"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.int64))
        self.boundary = np.asarray(self.boundary, dtype=bool)
        if any(len(getattr(self, f)) != n for f in ("mass", "grain", "gtype", "gid", "boundary")):
            raise ValueError("ContactNodes: all arrays must have the same length")
        if np.any(self.volume <= 0) or np.any(self.mass <= 0):
            raise ValueError("ContactNodes: volumes and masses must be > 0")

    @property
    def n(self) -> int:
        """Number of owned nodes."""
        return len(self.volume)

    @staticmethod
    def from_cloud(cloud: Any, density: float | np.ndarray, grain_type: np.ndarray | None = None
                   ) -> "ContactNodes":
        """From a :class:`perifem.mesh.nodes.NodeCloud`.

        Parameters
        ----------
        density : float or ndarray (n_grains,)
            Mass density (kg/m^dim), one value or one per global grain id.
        grain_type : ndarray (n_grains,), optional
            Type of each global grain id (default: all type 0).
        """
        rho = np.asarray(density, dtype=float)
        rho_n = rho[cloud.grain] if rho.ndim else np.full(cloud.n, float(rho))
        gtype = np.asarray(grain_type)[cloud.grain] if grain_type is not None else np.zeros(cloud.n, np.int64)
        return ContactNodes(cloud.comm, cloud.volume, rho_n * cloud.volume, cloud.grain, gtype,
                            cloud.global_index, cloud.boundary)


def laws_from_scene(scene: Any, zeta_of=tsuji_zeta) -> tuple[LawTable, dict[tuple[int, int], PairLaw]]:
    """Contact laws of a validated scene: grain-type pairs and (analytic wall, grain type) pairs.

    Grain types are numbered in ``scene.grains`` order, walls in ``scene.walls`` order. Kn is the
    pair's ``Kn``, else :func:`kn_from_materials` with the smaller horizon (a wall: the wall's
    ``stiffness``, else the same formula with the wall's material, or the grain's when it has
    none); Rc is ``contact_radius``, else ``contact_radius_factor`` times the smaller mesh size
    (a wall: the grain's). ``zeta_of`` maps the restitution to the damping ratio (Tsuji by
    default; pass a calibrated map, see :mod:`perifem.contact.calibrate`), times the pair's
    ``damping_factor``.

    The damping mode (``"node"`` or ``"centre"``) is not part of a :class:`PairLaw`: it is a
    property of the :class:`~perifem.contact.ContactModel` (see :func:`damping_mode`).
    """
    grains = list(scene.grains)
    mats = scene.materials

    def make(law: Any, K_a: float, K_b: float, horizon: float, h: float, kn: float | None = None) -> PairLaw:
        Kn = kn if kn is not None else (law.Kn if law.Kn is not None else kn_from_materials(K_a, K_b, horizon))
        Rc = law.contact_radius if law.contact_radius is not None else law.contact_radius_factor * h
        return PairLaw(Kn, Rc, zeta_of(law.restitution) * law.damping_factor, law.friction)

    K = [bulk_modulus(mats[g.material]) for g in grains]
    pairs = {}
    for i, gi in enumerate(grains):
        for j in range(i, len(grains)):
            gj = grains[j]
            pairs[(i, j)] = make(scene.contact.law(gi.name, gj.name), K[i], K[j], min(gi.horizon, gj.horizon),
                                 min(gi.mesh_size, gj.mesh_size))
    walls = {}
    for w_i, w in enumerate(scene.walls):
        for t, g in enumerate(grains):
            K_w = bulk_modulus(mats[w.material]) if w.material is not None else K[t]
            walls[(w_i, t)] = make(scene.contact.law(g.name, w.name), K[t], K_w, g.horizon, g.mesh_size,
                                   kn=w.stiffness)
    return LawTable(len(grains), pairs), walls


def damping_mode(scene: Any) -> str:
    """The one contact damping mode of a scene's grain pairs (``"node"`` or ``"centre"``).

    Raises
    ------
    ValueError
        Grain pairs with different modes (a ContactModel has one).
    """
    names = [g.name for g in scene.grains]
    modes = {scene.contact.law(a, b).damping for i, a in enumerate(names) for b in names[i:]}
    if len(modes) > 1:
        raise ValueError(f"contact.damping: grain pairs mix the modes {sorted(modes)}; use one for all pairs")
    return modes.pop()
