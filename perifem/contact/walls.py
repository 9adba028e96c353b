"""Analytic walls: planes (half-spaces), boxes (inside of), moving lids; same law as grain contact.

A plane holds the grains on the side its unit normal *n* points to. A boundary node at signed
distance ``s = (x - p) . n`` below the pair's contact radius feels the law of
:mod:`perifem.contact.law` with the wall as its mirror node (volume V_i, infinite mass): normal
force ``Kn V_i^2 (Rc - s) + c v_n`` (clipped >= 0) along *n*, friction with per-(node, plane)
history. A box is its 2 dim inward-facing faces. Walls move with a prescribed constant velocity
(point p(t) = p0 + u t), or, for a plane with ``force`` and ``mass``, as a lid along its normal
driven by that force and the grains' reaction (:meth:`WallSet.advance`, symplectic Euler with the
reaction of the last evaluation: stable and accurate while the lid's contact frequency
sqrt(k_contact / mass) times dt stays well below 1, i.e. for a lid much heavier than a node).

The reaction of a wall is the total force the grains exert on it (N; minus the sum of the wall
forces on the nodes), summed over ranks.

Search: the (node, plane) candidates closer than Rc + skin are kept between evaluations and
rebuilt once the nodes and the planes together have moved more than the skin (the largest node
displacement plus the largest plane displacement since the build: a signed distance changes by
at most that much), so an evaluation looks at the candidates only; the forces are those of the
full search, bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from mpi4py import MPI

from perifem.contact.kernels import max_distance, wall_kernel
from perifem.contact.law import _FIELDS, ContactNodes, PairHistory, PairLaw, evaluate_pairs

__all__ = ["AnalyticWall", "WallSet"]


@dataclass(frozen=True)
class AnalyticWall:
    """One analytic wall.

    Attributes
    ----------
    name : str
    kind : {"plane", "box"}
    point, normal : tuple of float
        A point on the plane (m) and the unit normal towards the grains (plane).
    bounds : tuple of float
        Box [lower..., upper...] (m) holding the grains inside (box).
    velocity : tuple of float, optional
        Prescribed velocity (m/s).
    force : tuple of float, optional
        Prescribed force (N) on a force-controlled plane (with ``mass``, kg).
    """

    name: str
    kind: str = "plane"
    point: tuple = ()
    normal: tuple = ()
    bounds: tuple = ()
    velocity: tuple | None = None
    force: tuple | None = None
    mass: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("plane", "box"):
            raise ValueError(f"AnalyticWall {self.name!r}: kind {self.kind!r} is not 'plane' or 'box'")
        if self.force is not None and (self.kind != "plane" or not (self.mass or 0) > 0):
            raise ValueError(f"AnalyticWall {self.name!r}: a force-controlled wall is a plane with a mass > 0")

    @staticmethod
    def from_scene(wall: Any) -> "AnalyticWall":
        """From a validated :class:`perifem.scene.Wall` of kind plane or box."""
        if wall.kind == "mesh":
            raise ValueError(f"wall {wall.name!r}: meshed walls are not analytic walls")
        return AnalyticWall(wall.name, wall.kind, wall.point or (), wall.normal or (), wall.bounds or (),
                            wall.velocity, wall.force, wall.mass)

    def planes(self, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """Points and unit normals (k, dim) of the faces."""
        if self.kind == "plane":
            n = np.asarray(self.normal, float)
            return np.asarray(self.point, float)[None, :], (n / np.linalg.norm(n))[None, :]
        lo, hi = np.asarray(self.bounds[:dim], float), np.asarray(self.bounds[dim:], float)
        eye = np.eye(dim)
        return np.vstack([np.tile(lo, (dim, 1)), np.tile(hi, (dim, 1))]), np.vstack([eye, -eye])


class WallSet:
    """Forces of analytic walls on the boundary nodes of this rank.

    Parameters
    ----------
    nodes : ContactNodes
        Owned nodes (only ``boundary`` ones touch walls).
    walls : sequence of AnalyticWall
    laws : mapping (wall index, grain type) -> PairLaw, or a PairLaw for all
        The wall's Kn is per unit grain-node volume squared (mirror node, see module docstring).
    n_types : int
        Number of grain types.
    skin : float, optional
        Search skin (m), > 0; default ``skin_factor`` times the largest contact radius.
    skin_factor : float
        The default skin in units of the largest contact radius (0.5).
    defer : bool
        Keep the reactions, spring energy and deepest overlap of each evaluation on this rank
        (:meth:`global_values` reduces them when asked): for walls that no force drives, whose
        motion needs no reaction. Default: reduced every evaluation.
    """

    def __init__(self, nodes: ContactNodes, walls: Sequence[AnalyticWall],
                 laws: Mapping[tuple[int, int], PairLaw] | PairLaw, n_types: int = 1,
                 skin: float | None = None, skin_factor: float = 0.5, defer: bool = False) -> None:
        self.nodes, self.walls = nodes, list(walls)
        self.comm = nodes.comm
        self.bidx = np.flatnonzero(nodes.boundary)
        dim = None
        pts, nrm, owner = [], [], []
        for w_i, w in enumerate(self.walls):
            dim = len(w.point) if w.kind == "plane" else len(w.bounds) // 2
            p, n = w.planes(dim)
            pts.append(p), nrm.append(n), owner.append(np.full(len(p), w_i))
        self.p0 = np.vstack(pts) if pts else np.zeros((0, 1))
        self.normal = np.vstack(nrm) if nrm else np.zeros((0, 1))
        self.plane_wall = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        nw = len(self.walls)
        self.table = {f: np.empty((nw, n_types)) for f in _FIELDS}
        for w_i in range(nw):
            for t in range(n_types):
                law = laws if isinstance(laws, PairLaw) else laws[(w_i, t)]
                for f in _FIELDS:
                    self.table[f][w_i, t] = getattr(law, f)
        self.offset = np.zeros_like(self.p0)  # displacement of force-controlled planes (m)
        self.wall_velocity = np.array([w.velocity if w.velocity is not None else (0.0,) * (dim or 0)
                                       for w in self.walls], float).reshape(nw, -1)
        self.reactions = np.zeros((nw, dim or 0))
        self.history = PairHistory(dim or 1)
        self.max_overlap, self.energy = 0.0, 0.0
        self.skin = skin_factor * float(self.table["Rc"].max(initial=0.0)) if skin is None else float(skin)
        if nw and not self.skin > 0:
            raise ValueError(f"WallSet: skin = {self.skin} must be > 0")
        self.builds = 0
        if defer and any(w.force is not None for w in self.walls):
            raise ValueError("WallSet: defer keeps the reactions local; a force-driven wall needs them every step")
        self.defer = bool(defer)
        self._moving = np.array([w.force is None for w in self.walls], dtype=bool)[self.plane_wall]
        self._built: tuple[np.ndarray, np.ndarray] | None = None  # node and plane positions at the build
        # no wall moves: the planes stay at p0 (p0 + 0 t + 0, the same values)
        self._static = not np.any(self.wall_velocity) and all(w.force is None for w in self.walls)

    def rebuild_due(self, node_move: float, t: float) -> bool:
        """Whether the candidates are rebuilt at time ``t`` (s) when no node has moved more than
        ``node_move`` (m) since their build."""
        if self._built is None:
            return True
        return node_move + max_distance(self.plane_points(t), self._built[1]) > self.skin

    @property
    def candidate_nodes(self) -> np.ndarray:
        """Indices (into the owned nodes) of the nodes of the current candidates (unsorted, repeated)."""
        return self.bidx[self._cand["node"]] if self._built is not None else np.zeros(0, np.int64)

    def _candidates(self, xb: np.ndarray, P: np.ndarray, node_move: float | None) -> None:
        """(Re)build the (node, plane) candidates within Rc + skin when the old ones may miss a pair
        (``node_move``: a bound on the nodes' displacement since the build, m; None: measured)."""
        if self._built is not None and self._built[0].shape == xb.shape:
            x_old, p_old = self._built
            node_move = max_distance(xb, x_old) if node_move is None else node_move
            if node_move + max_distance(P, p_old) <= self.skin:
                return
        gt = self.nodes.gtype[self.bidx]
        s = np.einsum("npd,pd->np", xb[:, None, :] - P[None, :, :], self.normal)
        rc = self.table["Rc"][self.plane_wall[None, :], gt[:, None]]
        node, plane = np.nonzero(s < rc + self.skin)
        keys = self.nodes.gid[self.bidx][node] * len(P) + plane
        order = np.argsort(keys, kind="stable")
        node, plane, keys = node[order], plane[order], keys[order]
        wall = self.plane_wall[plane]
        vol = self.nodes.volume[self.bidx][node]
        law = {f: self.table[f][wall, gt[node]] for f in _FIELDS}
        self._cand = {"node": node, "plane": plane, "wall": wall, "keys": keys, "law": law,
                      "k": law["Kn"] * vol**2, "mass": self.nodes.mass[self.bidx][node], "normal": self.normal[plane]}
        self._built = (xb.copy(), P.copy())
        self.builds += 1

    def plane_points(self, t: float) -> np.ndarray:
        """Current points of the planes (m) at time ``t`` (s)."""
        if self._static:
            return self.p0
        drift = np.where(self._moving[:, None], self.wall_velocity[self.plane_wall] * t, 0.0)
        return self.p0 + drift + self.offset

    def forces(self, x: np.ndarray, v: np.ndarray, t: float, out: np.ndarray,
               moved: float | None = None) -> np.ndarray:
        """Add wall forces (N) on the owned nodes to ``out``; return the reactions (n_walls, dim).

        ``moved``: a bound (m) on how far any node has moved since the candidates' build, given by
        a caller that knows it without measuring (then only the candidates' rows of ``x`` and ``v``
        are read); None: measured from ``x``.

        Collective (one gather of the reactions, energy and overlap), unless ``defer`` is set:
        then the three stay this rank's (no collective each step; :meth:`global_values` reduces
        them when asked; only for walls that no force drives, whose motion needs the reactions).
        Also sets ``max_overlap`` (m) and ``energy`` (J).
        """
        dim = x.shape[1]
        nw = len(self.walls)
        if nw == 0:
            return np.zeros((0, dim))
        xb = x if len(self.bidx) == len(x) else x[self.bidx]  # every node is a boundary node: no copy
        P = self.plane_points(t)
        self._candidates(xb, P, moved)
        c = self._cand
        kernel = wall_kernel()
        if kernel is not None:
            react = np.zeros((nw, dim))
            h = self.history
            law = c["law"]
            keys, xi, rel, overlap, energy = kernel(
                np.ascontiguousarray(xb), v, self.bidx, c["node"], c["plane"], c["wall"], c["keys"], c["normal"], P,
                law["Rc"], law["zeta"], law["mu"], law["kt_ratio"], c["k"], c["mass"], self.wall_velocity,
                h.keys, h.xi, h.rel, out, react)
            self.history.store(keys, xi, rel)
            return self._reduced(react, overlap, energy)
        rel = xb[c["node"]] - P[c["plane"]]
        s = np.einsum("nd,nd->n", rel, c["normal"])
        hit = np.flatnonzero(s < c["law"]["Rc"])
        node, wall, keys = c["node"][hit], c["wall"][hit], c["keys"][hit]
        law = {f: arr[hit] for f, arr in c["law"].items()}
        rel, s = rel[hit], s[hit]
        xi_old, rel_prev = self.history.fetch(keys, rel)
        res = evaluate_pairs(-c["normal"][hit], s, v[self.bidx[node]] - self.wall_velocity[wall], rel, rel_prev,
                             xi_old, c["k"][hit], c["mass"][hit], law)
        self.history.store(keys, res.xi, rel)
        touched, pair_node = np.unique(node, return_inverse=True)  # pairs of one node are summed in key order
        acc = np.empty((len(touched), dim))
        react = np.zeros((nw, dim))
        for k in range(dim):  # spatial dimension only
            acc[:, k] = np.bincount(pair_node, weights=res.force[:, k], minlength=len(touched))
            react[:, k] = -np.bincount(wall, weights=res.force[:, k], minlength=nw)
        out[self.bidx[touched]] += acc
        overlap = float((law["Rc"] - s).max()) if len(node) else 0.0
        return self._reduced(react, overlap, float(res.energy.sum()))

    def global_values(self) -> tuple[np.ndarray, float, float]:
        """The reactions (n_walls, dim), spring energy (J) and deepest overlap (m) of the last
        evaluation over all ranks (collective when ``defer`` is set)."""
        if self.defer and self.comm.size > 1:
            return self._gather(self.reactions, self.energy, self.max_overlap)
        return self.reactions, self.energy, self.max_overlap

    def _gather(self, react: np.ndarray, energy: float, overlap: float) -> tuple[np.ndarray, float, float]:
        """Every rank's reactions and energy summed in rank order (the same sums on every rank) and
        the largest overlap: one collective."""
        mine = np.concatenate([react.ravel(), [energy, overlap]])
        every = np.empty((self.comm.size, len(mine)))
        self.comm.Allgather(mine, every)
        total = every[0, :-2].reshape(react.shape).copy()
        for row in every[1:]:
            total += row[:-2].reshape(react.shape)
        return total, float(every[:, -2].sum()), float(every[:, -1].max())

    def _reduced(self, react: np.ndarray, overlap: float, energy: float) -> np.ndarray:
        """The reactions, energy and overlap over ranks (:meth:`_gather`; this rank's with
        ``defer``); keep and return the reactions."""
        if self.comm.size > 1 and not self.defer:
            react, energy, overlap = self._gather(react, energy, overlap)
        self.reactions, self.max_overlap, self.energy = react, overlap, energy
        return react

    def advance(self, dt: float) -> None:
        """Move force-controlled planes by one step (s) along their normal: symplectic Euler with
        the prescribed force plus the last reactions."""
        for w_i, w in enumerate(self.walls):
            if w.force is None:
                continue
            plane = np.flatnonzero(self.plane_wall == w_i)
            n = self.normal[plane[0]]
            accel = float(np.dot(np.asarray(w.force, float) + self.reactions[w_i], n)) / w.mass
            self.wall_velocity[w_i] += dt * accel * n
            self.offset[plane] += dt * self.wall_velocity[w_i]
