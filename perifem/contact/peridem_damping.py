r"""PeriDEM's particle-centre normal damping (``contact.damping = "peridem"``), for imported scenes.

PeriDEM (prashjha/PeriDEM, ``src/model/dem/demModel.cpp``, ``DEMModel::computeContactForces``)
damps contact at the level of particles, not of touching node pairs. perifem reproduces that
function's law, so that an imported scene means what it meant there:

* **Coefficient** (``DEMModel::setupContact``): per pair of zones,
  :math:`\beta_n = B\,(-2\ln e)/\sqrt{\pi^2 + \ln^2 e}`, with ``Epsilon`` *e* and
  ``Beta_n_Factor`` *B*; here :math:`\beta_n = 2\zeta`, where the pair's ``zeta`` is Tsuji's ratio of
  *e* times ``damping_factor`` (:func:`perifem.contact.law.tsuji_zeta`). The dashpot constant is
  :math:`c = \beta_n\sqrt{\kappa R_c M}`, with :math:`\kappa = 2K_iK_j/(K_i + K_j)` (PeriDEM's
  ``util::equivalentMass`` of the two bulk moduli), :math:`R_c` the pair's contact radius, and
  :math:`M = 2m_im_j/(m_i + m_j)` (the same function of the two particle masses, i.e. *twice*
  the reduced mass), :math:`m = \rho\pi R^2` with *R* the particle's bounding radius (the grain
  ``size``). PeriDEM uses the disc area :math:`\pi R^2` in 3D too (dimensionally a 2D area);
  this mode keeps it, for parity: native scenes should use ``damping = "centre"``.
* **Particle pairs**: when the centres of particles *i*, *j* are closer than
  :math:`R_i + R_j + 1.01 R_c`, with *n* the unit vector from the centre of *i* to that of *j*,
  the force on *i* is :math:`F_i = c\,\min(0, (v_j - v_i)\cdot n)\,n` (only approach is damped),
  :math:`F_j = -F_i`.
* **Particle and wall**: for every node *k* of a wall (a meshed body) that lies within
  :math:`R_c` of at least one node of particle *i*, the same with :math:`v_j \to v_k`, *n* from the
  centre of *i* to node *k*, and :math:`M = m_i` (no factor 2). The wall feels nothing.
* **Centre**: a particle's centre position and velocity are those of **one node**, the node of its
  reference mesh nearest to the shape's centre (``particle::RefParticle``'s centre node), not the
  centre of mass: the dashpot sees that node's peridynamic vibration.
* **Spreading**: the force on a particle is applied as the force density :math:`F/(\pi R^2)` on
  each of its nodes, i.e. the nodal force :math:`F V_{\rm node}/(\pi R^2)` (the particle's total is
  F times its mesh area over :math:`\pi R^2`). Fixed particles damp others like particles (their
  mass enters *M*) and are not moved.
"""
from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

__all__ = ["PeriDEMDashpots", "peridem_beta", "peridem_equivalent"]


def peridem_equivalent(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """PeriDEM's ``util::equivalentMass``: 2 a b / (a + b) (twice the reduced value; a for a = b)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return 2.0 * a * b / (a + b)


def peridem_beta(restitution: float, beta_n_factor: float) -> float:
    r"""PeriDEM's :math:`\beta_n = B(-2\ln e)/\sqrt{\pi^2 + \ln^2 e}` (``DEMModel::setupContact``)."""
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution = {restitution} must be in (0, 1]")
    ln = math.log(restitution)
    return beta_n_factor * (-2.0 * ln) / math.sqrt(math.pi**2 + ln**2)


class PeriDEMDashpots:
    """PeriDEM's particle-level dashpots as a force provider (module docstring).

    Parameters
    ----------
    comm : MPI.Comm
    grain, volume : ndarray (n,)
        Owned nodes: global grain id and volume (m^dim).
    x0 : ndarray (n, dim)
        Owned nodes' initial positions (m): each particle's centre node is its node nearest to
        ``site``.
    site : ndarray (n_grains, dim)
        Where each grain's reference centre was placed (m).
    grain_type : ndarray (n_grains,), int
        Type of every global grain.
    radius, rho : ndarray (n_grains,)
        Bounding radius (m) and density (kg/m^dim) of every grain.
    kinematic : ndarray (n_grains,), bool
        Fixed grains and meshed bodies: not moved by the dashpots.
    wall : ndarray (n_grains,), bool
        Meshed bodies: they damp through their nodes, not as particles.
    wall_nodes : ndarray, int
        Global node ids of all wall nodes (every rank).
    zeta, K, Rc : ndarray (n_types, n_types)
        The pair's damping ratio (beta_n = 2 zeta), effective bulk modulus
        2 K_i K_j / (K_i + K_j) (Pa) and contact radius (m) per type pair.
    contact : ContactModel
        Its last active node pairs give the particle-to-wall-node contacts.
    """

    def __init__(self, comm: MPI.Comm, grain: np.ndarray, volume: np.ndarray, x0: np.ndarray, site: np.ndarray,
                 grain_type: np.ndarray, radius: np.ndarray, rho: np.ndarray, kinematic: np.ndarray,
                 wall: np.ndarray, wall_nodes: np.ndarray, zeta: np.ndarray, K: np.ndarray, Rc: np.ndarray,
                 contact) -> None:
        self.comm, self.contact = comm, contact
        self.grain, self.volume = np.asarray(grain, np.int64), np.asarray(volume, float)
        self.gtype = np.asarray(grain_type)
        self.radius, self.rho = np.asarray(radius, float), np.asarray(rho, float)
        self.kinematic = np.asarray(kinematic, bool)
        self.beta, self.K, self.Rc = 2.0 * np.asarray(zeta, float), np.asarray(K, float), np.asarray(Rc, float)
        self.n_grains = len(self.radius)
        wall = np.asarray(wall, bool)
        self.particles = np.flatnonzero(~wall)
        self.wall_nodes = np.asarray(wall_nodes, np.int64)
        self.shared_id = self.n_grains  # the contact search's id of every kinematic body
        self.disc = math.pi * self.radius**2  # PeriDEM's particle "volume", in 2D and 3D alike
        self.centre_node = self._centre_nodes(np.asarray(x0, float), np.asarray(site, float), wall)
        self.share = np.where(self.kinematic[self.grain], 0.0, self.volume / self.disc[self.grain])[:, None]

    def _centre_nodes(self, x0: np.ndarray, site: np.ndarray, wall: np.ndarray) -> np.ndarray:
        """Owned node index of each particle's centre node (-1: not on this rank, or a wall)."""
        n = len(self.grain)
        dist = np.linalg.norm(x0 - site[self.grain], axis=1) if n else np.zeros(0)
        best = np.full(self.n_grains, np.inf)
        np.minimum.at(best, self.grain, dist)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, best, op=MPI.MIN)
        mine = np.full(self.n_grains, -1, np.int64)
        hit = np.flatnonzero(dist == best[self.grain])
        mine[self.grain[hit[::-1]]] = hit[::-1]  # the first such node of the rank
        owner = np.where(mine >= 0, self.comm.rank, self.comm.size).astype(np.int64)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, owner, op=MPI.MIN)  # one rank owns each centre node
        mine[(owner != self.comm.rank) | wall] = -1
        return mine

    def _centres(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dim = x.shape[1]
        cv = np.zeros((self.n_grains, 2 * dim))
        g = np.flatnonzero(self.centre_node >= 0)
        cv[g, :dim], cv[g, dim:] = x[self.centre_node[g]], v[self.centre_node[g]]
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, cv, op=MPI.SUM)
        return cv[:, :dim], cv[:, dim:]

    def _grain_pairs(self, xc: np.ndarray, vc: np.ndarray, force: np.ndarray) -> None:
        f = self.particles
        if len(f) < 2:
            return
        reach = 2.0 * self.radius[f].max() + 1.01 * self.Rc.max()
        ij = cKDTree(xc[f]).query_pairs(reach, output_type="ndarray")
        if not len(ij):
            return
        i, j = f[ij[:, 0]], f[ij[:, 1]]
        ti, tj = self.gtype[i], self.gtype[j]
        d = xc[j] - xc[i]
        dist = np.linalg.norm(d, axis=1)
        near = dist < self.radius[i] + self.radius[j] + 1.01 * self.Rc[ti, tj]
        i, j, ti, tj, d, dist = i[near], j[near], ti[near], tj[near], d[near], dist[near]
        n = d / np.maximum(dist, 1e-300)[:, None]
        M = peridem_equivalent(self.rho[i] * self.disc[i], self.rho[j] * self.disc[j])
        c = self.beta[ti, tj] * np.sqrt(self.K[ti, tj] * self.Rc[ti, tj] * M)
        vn = np.minimum(np.einsum("pd,pd->p", vc[j] - vc[i], n), 0.0)
        fp = (c * vn)[:, None] * n
        for k in range(xc.shape[1]):
            force[:, k] += np.bincount(i, weights=fp[:, k], minlength=self.n_grains)
            force[:, k] -= np.bincount(j, weights=fp[:, k], minlength=self.n_grains)

    def _wall_nodes(self, xc: np.ndarray, vc: np.ndarray, force: np.ndarray) -> None:
        cm = self.contact
        if not hasattr(cm, "last_active"):
            return
        a, b, X, V = cm.last_active
        grain, ctype, gid = cm.c_grain, cm.c_type, cm.c_gid
        body_b = np.isin(gid[b], self.wall_nodes)
        body_a = np.isin(gid[a], self.wall_nodes)
        mixed = body_a ^ body_b
        node = np.where(body_b, a, b)[mixed]  # the particle's node (index into X)
        other = np.where(body_b, b, a)[mixed]  # the wall node
        mine = (node < cm.nb) & (grain[node] != self.shared_id)  # free particles of this rank
        node, other = node[mine], other[mine]
        if not len(node):
            return
        g = grain[node]
        key = np.unique(g * (int(gid.max()) + 1) + gid[other], return_index=True)[1]  # distinct (particle, node)
        g, other = g[key], other[key]
        tg, tb = ctype[node[key]], ctype[other]
        d = X[other] - xc[g]
        n = d / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
        c = self.beta[tg, tb] * np.sqrt(self.K[tg, tb] * self.Rc[tg, tb] * self.rho[g] * self.disc[g])
        vn = np.minimum(np.einsum("pd,pd->p", V[other] - vc[g], n), 0.0)
        fp = (c * vn)[:, None] * n
        for k in range(xc.shape[1]):
            force[:, k] += np.bincount(g, weights=fp[:, k], minlength=self.n_grains)

    def grain_forces(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Dashpot force on every grain (n_grains, dim) in N (collective; after the contact
        model's evaluation of the same state). The wall-node part is complete for the grains
        whose nodes this rank owns (grains are whole on a rank), zero for the others."""
        xc, vc = self._centres(x, v)
        force = np.zeros((self.n_grains, x.shape[1]))
        self._grain_pairs(xc, vc, force)
        self._wall_nodes(xc, vc, force)  # grains are whole on a rank: its wall nodes are there too
        return force

    def forces(self, x: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        """Add the dashpot forces (N) on the owned nodes to ``out`` (collective)."""
        out += self.grain_forces(x, v)[self.grain] * self.share
