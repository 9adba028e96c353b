"""PeriDEM's particle-centre normal damping (``contact.damping = "peridem"``), for imported scenes.

PeriDEM (Jha et al.) damps contact at the level of particles, not of touching nodes; perifem
reproduces its law so that an imported scene means what it meant there:

* between two particles i, j whose bounding circles (radius R, the grain ``size``) come within
  1.01 Rc, ``F_i = c min(0, (v_j - v_i) . n) n`` with the centre velocities v, the centre-to-centre
  unit vector n, and ``c = beta sqrt(K Rc M)``: K the pair's effective bulk modulus (harmonic
  mean), Rc its contact radius, M the reduced mass of the bounding discs rho pi R^2 (2D; balls in
  3D); F_j = -F_i. Only approach is damped (the min);
* between a particle and each node of a wall (a meshed body) within Rc of one of its nodes, the
  same with v_j, n towards that node and M the particle's disc mass;
* fixed particles (kinematic grains that are not walls) damp like particles but feel nothing;
* the force on a particle is spread over its nodes as a force density F / (pi R^2), i.e. nodal
  force F V_node / (pi R^2), so it moves the centre and excites no vibration.

``beta = damping_factor * (-ln e) / sqrt(pi^2 + ln^2 e)`` per pair: restitution e and
``damping_factor`` (PeriDEM's ``Beta_n_Factor``). That PeriDEM derives ``Beta_n`` from
``Epsilon`` with this linear spring-dashpot formula is an assumption of the importer (PeriDEM's
input documents the key, not the formula); the rest follows PeriDEM's contact code. Note that
``K Rc`` is not the stiffness of the node springs (Kn V^2 per touching pair, usually orders of
magnitude larger): the same beta damps far less here than in ``damping = "centre"``.
"""
from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

__all__ = ["PeriDEMDashpots"]


class PeriDEMDashpots:
    """PeriDEM's particle-level dashpots as a force provider (module docstring).

    Parameters
    ----------
    comm : MPI.Comm
    grain, volume, mass : ndarray (n,)
        Owned nodes: global grain id, volume (m^dim), mass (kg).
    grain_type : ndarray (n_grains,), int
        Type of every global grain.
    radius, rho : ndarray (n_grains,)
        Bounding radius (m) and density (kg/m^dim) of every grain.
    kinematic : ndarray (n_grains,), bool
        Fixed grains and meshed bodies: not damped themselves.
    wall : ndarray (n_grains,), bool
        Meshed bodies: they damp through their nodes, not as particles.
    wall_nodes : ndarray, int
        Global node ids of all wall nodes (every rank).
    beta, K, Rc : ndarray (n_types, n_types)
        Damping coefficient, effective bulk modulus (Pa) and contact radius (m) per type pair.
    contact : ContactModel
        Its last active node pairs give the particle-to-body-node contacts.
    """

    def __init__(self, comm: MPI.Comm, grain: np.ndarray, volume: np.ndarray, mass: np.ndarray,
                 grain_type: np.ndarray, radius: np.ndarray, rho: np.ndarray, kinematic: np.ndarray,
                 wall: np.ndarray, wall_nodes: np.ndarray, beta: np.ndarray, K: np.ndarray, Rc: np.ndarray,
                 contact) -> None:
        self.comm, self.contact = comm, contact
        self.grain, self.volume, self.mass = np.asarray(grain), np.asarray(volume, float), np.asarray(mass, float)
        self.gtype = np.asarray(grain_type)
        self.radius, self.rho = np.asarray(radius, float), np.asarray(rho, float)
        self.kinematic = np.asarray(kinematic, bool)
        self.beta, self.K, self.Rc = (np.asarray(a, float) for a in (beta, K, Rc))
        self.n_grains = len(self.radius)
        self.particles = np.flatnonzero(~np.asarray(wall, bool))
        self.wall_nodes = np.asarray(wall_nodes, np.int64)
        self.shared_id = self.n_grains  # the contact search's id of every kinematic body
        self._share: np.ndarray | None = None  # per node: volume over the disc area (0: kinematic)

    def _disc_mass(self, g: np.ndarray, dim: int) -> np.ndarray:
        r = self.radius[g]
        return self.rho[g] * (math.pi * r**2 if dim == 2 else 4.0 / 3.0 * math.pi * r**3)

    def _centres(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dim = x.shape[1]
        sums = np.zeros((self.n_grains, 2 * dim + 1))
        sums[:, 0] = np.bincount(self.grain, weights=self.mass, minlength=self.n_grains)
        for d in range(dim):
            sums[:, 1 + d] = np.bincount(self.grain, weights=self.mass * x[:, d], minlength=self.n_grains)
            sums[:, 1 + dim + d] = np.bincount(self.grain, weights=self.mass * v[:, d], minlength=self.n_grains)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, sums, op=MPI.SUM)
        m = np.where(sums[:, :1] > 0, sums[:, :1], 1.0)
        return sums[:, 1:1 + dim] / m, sums[:, 1 + dim:] / m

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
        dim = xc.shape[1]
        mi, mj = self._disc_mass(i, dim), self._disc_mass(j, dim)
        c = self.beta[ti, tj] * np.sqrt(self.K[ti, tj] * self.Rc[ti, tj] * mi * mj / (mi + mj))
        vn = np.minimum(np.einsum("pd,pd->p", vc[j] - vc[i], n), 0.0)
        fp = (c * vn)[:, None] * n
        for k in range(dim):
            force[:, k] += np.bincount(i, weights=fp[:, k], minlength=self.n_grains)
            force[:, k] -= np.bincount(j, weights=fp[:, k], minlength=self.n_grains)

    def _body_nodes(self, xc: np.ndarray, vc: np.ndarray, force: np.ndarray) -> None:
        cm = self.contact
        if not hasattr(cm, "last_active"):
            return
        a, b, X, V = cm.last_active
        grain, ctype, gid = cm.c_grain, cm.c_type, cm.c_gid
        body_b = np.isin(gid[b], self.wall_nodes)
        body_a = np.isin(gid[a], self.wall_nodes)
        mixed = body_a ^ body_b
        node = np.where(body_b, a, b)[mixed]  # the particle's node (index into X)
        other = np.where(body_b, b, a)[mixed]  # the body node
        mine = (node < cm.nb) & (grain[node] != self.shared_id)  # free particles of this rank
        node, other = node[mine], other[mine]
        if not len(node):
            return
        g = grain[node]
        key = np.unique(g * (int(gid.max()) + 1) + gid[other], return_index=True)[1]  # distinct (particle, node)
        g, other = g[key], other[key]
        tg, tb = ctype[node[key]], ctype[other]
        dim = xc.shape[1]
        d = X[other] - xc[g]
        n = d / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
        c = self.beta[tg, tb] * np.sqrt(self.K[tg, tb] * self.Rc[tg, tb] * self._disc_mass(g, dim))
        vn = np.minimum(np.einsum("pd,pd->p", V[other] - vc[g], n), 0.0)
        fp = (c * vn)[:, None] * n
        for k in range(dim):
            force[:, k] += np.bincount(g, weights=fp[:, k], minlength=self.n_grains)

    def forces(self, x: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        """Add the dashpot forces (N) on the owned nodes to ``out`` (collective; after the contact
        model's evaluation of the same state)."""
        dim = x.shape[1]
        xc, vc = self._centres(x, v)
        force = np.zeros((self.n_grains, dim))
        self._grain_pairs(xc, vc, force)
        self._body_nodes(xc, vc, force)
        if self._share is None:
            r = self.radius[self.grain]
            area = math.pi * r**2 if dim == 2 else 4.0 / 3.0 * math.pi * r**3
            self._share = np.where(self.kinematic[self.grain], 0.0, self.volume / area)[:, None]
        out += force[self.grain] * self._share
