"""Contact between grains and with walls, as a pure force provider.

:class:`ContactModel` adds the node-to-node contact forces between grains to a nodal force array:
``stats = model.forces(x, v, out)`` with the positions and velocities of the owned nodes of the
rank (the halo of other ranks' boundary nodes is exchanged inside, collectively). Walls are a
separate provider, :class:`perifem.contact.walls.WallSet`. The law is in :mod:`.law`, search in
:mod:`.search`, the MPI halo in :mod:`.halo`, time-step limits in :mod:`.timestep`, the
restitution calibration in :mod:`.calibrate`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from perifem.contact.halo import Halo
from perifem.contact.kernels import grain_kernel, max_distance, within_reach
from perifem.contact.law import (ContactNodes, LawTable, PairHistory, PairLaw, bulk_modulus, evaluate_pairs,
                                 kn_from_materials, laws_from_scene, tsuji_zeta)
from perifem.contact.search import VerletList, brute_force_pairs, candidate_pairs
from perifem.contact.walls import AnalyticWall, WallSet

__all__ = ["AnalyticWall", "WallSet", "ContactModel", "ContactNodes", "ContactStats", "LawTable", "PairLaw",
           "bulk_modulus",
           "brute_force_pairs", "candidate_pairs", "kn_from_materials", "laws_from_scene", "tsuji_zeta"]


@dataclass
class ContactStats:
    """Outcome of one contact evaluation (global over ranks after :meth:`reduce`; pairs with a
    halo node count 1/2 on each of the two ranks that evaluate them).

    Attributes
    ----------
    n_candidates : int
        Pairs in the Verlet list.
    n_active : int
        Pairs within their contact radius.
    n_sliding : int
        Active pairs at the Coulomb limit.
    min_distance_ratio : float
        Smallest r / Rc over active pairs (1 when none): the deepest penetration.
    max_overlap : float
        Largest Rc - r over active pairs (m; 0 when none).
    max_partners : int
        Most active partners of one node.
    energy : float
        Elastic energy of the contact springs (J).
    rebuilt : bool
        Whether the Verlet list (and halo) was rebuilt in this evaluation.
    """

    n_candidates: int = 0
    n_active: int = 0
    n_sliding: int = 0
    min_distance_ratio: float = 1.0
    max_overlap: float = 0.0
    max_partners: int = 0
    energy: float = 0.0
    rebuilt: bool = False

    def reduce(self, comm: MPI.Comm) -> "ContactStats":
        """Global values (collective): sums of counts and energy, extremes of the rest."""
        if comm.size == 1:
            return self
        s = np.array([self.n_active, self.n_sliding, self.energy, self.n_candidates], dtype=float)
        m = np.array([-self.min_distance_ratio, self.max_overlap, self.max_partners], dtype=float)
        comm.Allreduce(MPI.IN_PLACE, s, op=MPI.SUM)
        comm.Allreduce(MPI.IN_PLACE, m, op=MPI.MAX)
        return ContactStats(int(round(s[3])), int(round(s[0])), int(round(s[1])), float(-m[0]), float(m[1]),
                            int(m[2]), float(s[2]),
                            self.rebuilt)


class ContactModel:
    """Node-to-node contact forces between grains (see :mod:`perifem.contact.law`).

    Parameters
    ----------
    nodes : ContactNodes
        Owned nodes of this rank (only ``boundary`` ones take part).
    laws : LawTable
        Law of each pair of grain types.
    skin : float, optional
        Verlet skin (m); default half the largest contact radius.
    reduce_stats : bool
        Return global :class:`ContactStats` (two small allreduces per call).
    damping : {"node", "centre"}
        ``"node"``: each pair's dashpot acts on the relative velocity of its two nodes with their
        reduced node mass. ``"centre"`` (PeriDEM's choice for particles): the caller passes the
        velocity of each node's grain centre as ``v`` and the grain masses as ``nodes.mass``;
        the dashpots of the active pairs between two grains then share ``2 zeta sqrt(K M_red)``
        in proportion to their spring forces (K: the summed stiffness of those pairs, M_red: the
        grains' reduced mass), so that zeta is the damping ratio of the grain-to-grain spring,
        peridynamic vibration is not what gets damped, and clipping each pair's normal force at
        zero is clipping the grain-to-grain force.
    inner_skin : float
        With the compiled pass (node damping): a second, inner list (m) of the candidates within
        their contact radius plus ``inner_skin``, taken from the Verlet list whenever a node has
        moved more than ``inner_skin / 2`` since it was taken; each evaluation then runs over the
        inner list only. The Verlet list reaches ``skin + inner_skin`` beyond the contact radius
        (so that every inner list it gives is complete) and is rebuilt, as without an inner list,
        once a node has moved more than ``skin / 2``. Only the cost depends on it: the forces are
        the same bit for bit. Default 0: no inner list.
    """

    def __init__(self, nodes: ContactNodes, laws: LawTable, skin: float | None = None,
                 reduce_stats: bool = True, damping: str = "node", inner_skin: float = 0.0) -> None:
        if damping not in ("node", "centre"):
            raise ValueError(f"ContactModel: damping = {damping!r} is not 'node' or 'centre'")
        self.damping = damping
        self.nodes, self.laws = nodes, laws
        self.comm = nodes.comm
        self.bidx = np.flatnonzero(nodes.boundary)
        self.nb = len(self.bidx)
        self.skin = 0.5 * laws.max_rc if skin is None else float(skin)
        self.inner_skin = float(inner_skin) if damping == "node" and grain_kernel() is not None else 0.0
        self.verlet = VerletList(laws.max_rc, self.skin + self.inner_skin)
        self._inner: tuple[np.ndarray, ...] | None = None  # the inner list's pair arrays (kernel order)
        self._x_inner: np.ndarray | None = None  # owned positions when it was taken (measured checks)
        self.inner_builds = 0
        self.halo = Halo(self.comm)
        self.history: PairHistory | None = None
        self.reduce_stats = reduce_stats
        local_max = int(nodes.gid.max()) + 1 if nodes.n else 0
        self.key_base = int(self.comm.allreduce(local_max, op=MPI.MAX))
        self._ints = np.column_stack([nodes.gid[self.bidx], nodes.grain[self.bidx], nodes.gtype[self.bidx]])
        self._vm = np.column_stack([nodes.volume[self.bidx], nodes.mass[self.bidx]])
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None  # zero sums and counts of the kernel
        self._halo_rows: tuple[np.ndarray, np.ndarray] | None = None  # owned + halo positions, velocities

    @property
    def builds(self) -> int:
        """Number of Verlet-list builds so far."""
        return self.verlet.builds

    def _rebuild(self, xb: np.ndarray, vb: np.ndarray, replay: bool = False) -> tuple[np.ndarray, np.ndarray]:
        dim = xb.shape[1]
        radius = self.verlet.radius
        floats = np.hstack([xb, vb, self._vm]) if self.comm.size > 1 else np.zeros((0, 2 * dim + 2))
        ints_h, floats_h = self.halo.build(xb, self._ints, floats, radius)
        if len(ints_h):
            ints = np.vstack([self._ints, ints_h])
            vol = np.concatenate([self._vm[:, 0], floats_h[:, 2 * dim]])
            mass = np.concatenate([self._vm[:, 1], floats_h[:, 2 * dim + 1]])
            X = np.vstack([xb, floats_h[:, :dim]])
            V = np.vstack([vb, floats_h[:, dim:2 * dim]])
        else:  # no halo: the owned rows themselves
            ints, vol, mass, X, V = self._ints, self._vm[:, 0], self._vm[:, 1], xb, vb
        self.c_gid, self.c_grain, self.c_type = ints[:, 0], ints[:, 1], ints[:, 2]
        need = np.arange(len(X)) < self.nb
        pairs = self.verlet.build(X, self.c_grain, self.c_gid, need, x_ref=xb, replay=replay)
        a, b = pairs[:, 0], pairs[:, 1]
        self.pa, self.pb = a, b
        self.plaw = self.laws.lookup(self.c_type[a], self.c_type[b])
        self.pk = self.plaw["Kn"] * vol[a] * vol[b]
        self.pm = 1.0 / (1.0 / mass[a] + 1.0 / mass[b])  # reduced mass; an infinite (kinematic) one is exact
        self.pkey = self.c_gid[a] * self.key_base + self.c_gid[b]
        self.pweight = np.where((a < self.nb) & (b < self.nb), 1.0, 0.5)
        self.n_candidates = self._count(slice(None))
        return X, V

    def _with_halo(self, xb: np.ndarray, vb: np.ndarray, hx: np.ndarray, hv: np.ndarray) -> tuple[np.ndarray,
                                                                                                np.ndarray]:
        """Owned then halo rows of the positions and velocities, in buffers kept between steps
        (the values of ``np.vstack``; valid until the next evaluation)."""
        n, dim = len(xb) + len(hx), xb.shape[1]
        if self._halo_rows is None or self._halo_rows[0].shape != (n, dim):
            self._halo_rows = (np.empty((n, dim)), np.empty((n, dim)))
        X, V = self._halo_rows
        X[:len(xb)], X[len(xb):], V[:len(xb)], V[len(xb):] = xb, hx, vb, hv
        return X, V

    def _count(self, which: np.ndarray) -> float:
        """Pairs counted once over all ranks: a pair with a halo node weighs 1/2 on each rank."""
        w = float(self.pweight[which].sum())
        return w if self.comm.size > 1 else int(round(w))

    def rebuild_due(self, moved: float) -> bool:
        """Whether the Verlet list is rebuilt when no node of any rank has moved more than
        ``moved`` (m) since its build."""
        return self.verlet.builds == 0 or moved > 0.5 * self.skin

    def inner_due(self, moved: float) -> bool:
        """Whether the inner list is taken again when no node of any rank has moved more than
        ``moved`` (m) since it was taken (never without an inner list)."""
        return self.inner_skin > 0 and (self._inner is None or moved > 0.5 * self.inner_skin)

    def read_nodes(self, verlet: bool = False) -> list[np.ndarray]:
        """Indices (into the owned nodes; unsorted, repeated) of the owned nodes that an evaluation
        reads: those of the pairs it runs over (the inner list, if any; ``verlet``: the Verlet
        list's, which taking an inner list reads) and those the halo sends."""
        a, b = (self.pa, self.pb) if verlet else self._pair_arrays()[:2]
        serial = self.comm.size == 1  # no halo: every node of a pair is owned
        return [self.bidx[side if serial else side[side < self.nb]] for side in (a, b)] + \
            [self.bidx[self.halo.send_index]]

    def _pair_arrays(self) -> tuple[np.ndarray, ...]:
        """The pairs an evaluation runs over: (a, b, Rc, zeta, mu, kt_ratio, k, m_red, key, weight)."""
        if self._inner is not None:
            return self._inner
        law = self.plaw
        return (self.pa, self.pb, law["Rc"], law["zeta"], law["mu"], law["kt_ratio"], self.pk, self.pm, self.pkey,
                self.pweight)

    def _take_inner(self, rows: tuple[np.ndarray, ...], measured: bool) -> None:
        """The inner list from the Verlet list at the positions ``rows`` (owned, then halo)."""
        self._inner = None
        full = self._pair_arrays()
        near = within_reach(*rows, self.pa, self.pb, self.plaw["Rc"], self.inner_skin)
        self._inner = tuple(np.ascontiguousarray(arr[near]) for arr in full)
        self._x_inner = rows[0].copy() if measured else None
        self.inner_builds += 1

    def forces(self, x: np.ndarray, v: np.ndarray, out: np.ndarray, moved: float | None = None) -> ContactStats:
        """Add the contact forces (N) of the current state to ``out`` (collective).

        Parameters
        ----------
        x, v : ndarray (n, dim)
            Positions (m) and velocities (m/s) of the owned nodes.
        out : ndarray (n, dim)
            Nodal forces, added to in place.
        moved : (float, float), optional
            Bounds (m) on how far any node of any rank has moved since the Verlet list was built
            and since the inner list was taken, given by a caller that knows them without
            measuring (:meth:`rebuild_due` and :meth:`inner_due` then say what this evaluation
            rebuilds; only the rows of :meth:`read_nodes`, or of ``read_nodes(verlet=True)`` when
            the inner list is taken, are read unless the Verlet list is rebuilt). Default:
            measured from ``x`` (collective).
        """
        every = self.nb == len(x)  # every node is a boundary node: no copies
        xb, vb = (x, v) if every else (x[self.bidx], v[self.bidx])
        dim = x.shape[1]
        if self.history is None:
            self.history = PairHistory(dim)
        measured = moved is None
        if measured:
            inner_old = self._x_inner is not None and self._x_inner.shape == xb.shape
            moved = np.array([self.verlet.max_displacement(xb) if self.nb else 0.0,
                              max_distance(xb, self._x_inner) if inner_old else np.inf])
            if self.comm.size > 1:
                self.comm.Allreduce(MPI.IN_PLACE, moved, op=MPI.MAX)
        rebuilt = self.rebuild_due(moved[0])
        inner = self.inner_due(moved[1]) or (self.inner_skin > 0 and (rebuilt or self.verlet.stale))
        if rebuilt:
            X, V = self._rebuild(xb, vb)
            xb, vb, hx, hv = X[:self.nb], V[:self.nb], X[self.nb:], V[self.nb:]
        else:
            if self.verlet.stale:  # restored: the saved list, from its build positions (collective)
                self._rebuild(self.verlet.x_built, vb, replay=True)
            hx, hv = self.halo.update(xb, vb)
        kernel = grain_kernel() if self.damping == "node" else None
        if kernel is not None:  # owned and halo rows apart: no copy of the owned ones
            rows = tuple(np.ascontiguousarray(r) for r in (xb, vb, hx, hv))
            if inner:
                self._take_inner((rows[0], rows[2]), measured)
            return self._compiled_forces(kernel, rows, out, every,
                                         ContactStats(n_candidates=self.n_candidates, rebuilt=bool(rebuilt)))
        if not rebuilt:
            X, V = self._with_halo(xb, vb, hx, hv) if len(hx) else (xb, vb)
        a, b = self.pa, self.pb
        d = X[b] - X[a]
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        act = np.flatnonzero(r < self.plaw["Rc"])
        self._last = (a[act], b[act], xb, vb, hx, hv)
        stats = ContactStats(n_candidates=self.n_candidates, rebuilt=bool(rebuilt))
        if len(act):
            aa, bb, ra = a[act], b[act], r[act]
            e = d[act] / np.maximum(ra, 1e-300)[:, None]
            rel = -d[act]
            keys = self.pkey[act]
            xi_old, rel_prev = self.history.fetch(keys, rel)
            law = {f: self.plaw[f][act] for f in ("Rc", "zeta", "mu", "kt_ratio")}  # what the law reads
            k_act, m_act = self.pk[act], self.pm[act]
            if self.damping == "centre":
                _, grain_pair = np.unique(self.c_grain[aa] * self.key_base + self.c_grain[bb], return_inverse=True)
                spring = k_act * (law["Rc"] - ra)
                k_grains = np.bincount(grain_pair, weights=k_act)[grain_pair]
                f_grains = np.bincount(grain_pair, weights=spring)[grain_pair]
                share = spring / f_grains  # the grain dashpot is shared like the spring force
                m_act = m_act * k_grains * share**2 / k_act
            res = evaluate_pairs(e, ra, V[aa] - V[bb], rel, rel_prev, xi_old, k_act, m_act, law)
            self.history.store(keys, res.xi, rel)
            n_all = len(X)
            idx = np.concatenate([aa, bb])
            acc = np.empty((self.nb, dim))
            for k in range(dim):  # loop over the spatial dimension only
                w = np.concatenate([res.force[:, k], -res.force[:, k]])
                acc[:, k] = np.bincount(idx, weights=w, minlength=n_all)[:self.nb]
            if every:
                out += acc
            else:
                out[self.bidx] += acc
            partners = np.bincount(idx, minlength=n_all)[:self.nb]
            stats.n_active = self._count(act)
            stats.n_sliding = self._count(act[res.sliding])
            stats.min_distance_ratio = float((ra / law["Rc"]).min())
            stats.max_overlap = float((law["Rc"] - ra).max())
            stats.max_partners = int(partners.max()) if self.nb else 0
            stats.energy = float((res.energy * self.pweight[act]).sum())
        else:
            self.history.store(np.zeros(0, np.int64), np.zeros((0, dim)), np.zeros((0, dim)))
        return stats.reduce(self.comm) if self.reduce_stats else stats

    @property
    def last_active(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The active pairs of the last evaluation ``(a, b)`` and the positions and velocities of the
        owned then halo nodes they index (for grain-level providers: PeriDEM's dashpots; valid
        until the next evaluation)."""
        if not hasattr(self, "_last"):
            raise AttributeError("last_active: no evaluation yet")
        a, b, xb, vb, hx, hv = self._last
        X, V = self._with_halo(xb, vb, hx, hv) if len(hx) else (xb, vb)
        return a, b, X, V

    def _compiled_forces(self, kernel, rows: tuple[np.ndarray, ...], out: np.ndarray, every: bool,
                         stats: ContactStats) -> ContactStats:
        """:meth:`forces` by the compiled pass (node damping; the same forces as the numpy path) over
        ``rows`` = owned positions, velocities, halo positions, velocities."""
        h = self.history
        xb, vb, hx, hv = rows
        dim = xb.shape[1]
        if self._scratch is None or self._scratch[0].shape != (self.nb, dim):
            self._scratch = (np.zeros((self.nb, dim)), np.zeros(self.nb, np.int64))
        sums = out if every else np.zeros((self.nb, dim))  # the kernel adds at the touched nodes only
        pairs = self._pair_arrays()
        keys, xi, rel, act, w_act, w_slide, ratio, overlap, most, energy = kernel(
            xb, vb, hx, hv, *pairs, self.nb, h.keys, h.xi, h.rel, sums, *self._scratch)
        self.history.store(keys, xi, rel)
        self._last = (pairs[0][act], pairs[1][act], xb, vb, hx, hv)
        if len(act):
            if not every:
                out[self.bidx] += sums
            serial = self.comm.size == 1
            stats.n_active = int(round(w_act)) if serial else w_act
            stats.n_sliding = int(round(w_slide)) if serial else w_slide
            stats.min_distance_ratio, stats.max_overlap = float(ratio), float(overlap)
            stats.max_partners, stats.energy = int(most), float(energy)
        return stats.reduce(self.comm) if self.reduce_stats else stats

