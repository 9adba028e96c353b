r"""``time.adaptive``: the step of a rigid run from the contacts its grains have now.

Every ``ESTIMATE_EVERY`` steps and at every rebuild of the contact candidate list (Verlet list,
:mod:`perifem.contact.search`) the critical step is bounded
(:func:`perifem.rigid.critical_step.critical_step`) from the springs that can act before the
next estimate: the candidate node pairs closer than :math:`R_c + T v_{close} + |g| T^2`,
:math:`T = 2 n \Delta t` (twice the :math:`n` = ``ESTIMATE_EVERY`` steps to the next estimate),
with the pair's approach speed :math:`v_{close}` and gravity (a grain resting on the floor still
accelerates onto it), and the nodes as close to a wall plane. A grain knocked towards a neighbour
after an estimate is seen at the next one, or sooner at the rebuild its motion triggers once it has
moved a quarter of the contact radius (half the Verlet skin); the safety factor covers those steps.
The reach grows with the step: the step from the springs within reach at the static cap is safe
(fewer springs are within its own, shorter reach); it is doubled (up to the cap) while the
springs within the reach of the doubled step allow it.
Each pair is a spring along its normal (the unit vector between its two nodes now; a wall's
normal for a node near a wall), :math:`k = K_n V_a V_b` (N/m), with the tangential spring
:math:`\kappa k` across it when the pair has friction; each end weighs the normal part with the
inverse effective masses of the two grains along that normal, :math:`w_n = 1/m + (r\times n)^T
I^{-1} (r\times n)` (1/kg), the tangential part with their bounds :math:`1/m + |r|^2/I_{min}`
(the per-pair form of :mod:`perifem.rigid.critical_step`; the node of another rank's grain brings
its mass, lever and inverse inertia through the contact halo at each estimate). A settled pile has few
active springs against many candidates (a pile of 12 crosses: 22 of 126), so taking every
candidate would bound the step 3 times lower. The step is

.. math:: \Delta t = \min\big(f \min_{ranks} \min_b \Delta t_{c,b},\; \Delta t_{static},\; t_{end} - t\big)

with :math:`f` = ``time.adaptive_safety`` and :math:`\Delta t_{static}` the static guards of
:func:`perifem.solver.time_step.choose_time_step` without a stability limit (the travel bound
0.1 Rc at the expected impact speed, ``time.t_end``). The run's finiteness check at output
intervals (the blow-up guard) is unchanged.

Leapfrog with a changing step: each step is one symmetric kick(h/2) drift(h) kick(h/2) with the
same *h* (:meth:`perifem.rigid.RigidSystem.step` reads ``dt`` at the start of each step); a new
estimate, made in the force evaluation after the drift, takes effect at the next step. Each step
is then second order and time-symmetric, and the global error stays O(h^2) for a step that varies
with the state; symplecticity over the whole run (no secular energy drift) is not kept, which a
damped settling run does not need.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.rigid import RigidSystem
from perifem.rigid.critical_step import ContactEnds, critical_step, inverse_effective_mass
from perifem.solver.time_step import choose_time_step

__all__ = ["AdaptiveStep", "ESTIMATE_EVERY"]

#: Steps between two estimates of the critical step (and one at every contact-list rebuild).
ESTIMATE_EVERY = 50


class AdaptiveStep:
    """The force callback of a rigid run with ``time.adaptive``: forces, then the next step.

    Parameters
    ----------
    scene : Scene
        The validated scene (``time.adaptive_safety``, ``time.t_end``, guards).
    rigid : RigidSystem
        The bodies (their ``dt`` is set here before every step).
    forces : callable
        The run's force callback with ``contact`` (:class:`perifem.contact.ContactModel`) and
        ``walls`` (:class:`perifem.contact.walls.WallSet` or None).
    rc : float
        Smallest contact radius (m), for the travel bound.
    """

    def __init__(self, scene: Any, rigid: RigidSystem, forces: Any, rc: float) -> None:
        self.rigid, self.forces, self.comm = rigid, forces, forces.contact.comm
        self.safety = float(scene.time.adaptive_safety)
        self.t_end = scene.time.t_end if scene.time.t_end is not None else math.inf
        self.cap = choose_time_step(scene, math.inf, math.inf, rc).dt
        s = rigid
        if forces.contact.nb != len(s.node_body):
            raise ValueError("AdaptiveStep: the contact nodes must be the rigid system's nodes")
        self.g = float(np.linalg.norm(s.gravity))
        self.estimate, self.limit = self.cap, math.inf
        self.estimates, self._builds, self._steps, self._estimated = 0, -1, s.steps, s.steps
        self.dt_min, self.dt_max, self.limit_min, self.limit_max = math.inf, 0.0, math.inf, 0.0

    _STATE = ("estimate", "limit", "estimates", "_builds", "_steps", "_estimated", "dt_min", "dt_max", "limit_min",
              "limit_max")

    def state(self) -> np.ndarray:
        """The controller's state (checkpoints): the bodies' next step (s), then :attr:`_STATE`."""
        return np.array([self.rigid.dt] + [getattr(self, name) for name in self._STATE], float)

    def restore(self, row: np.ndarray) -> None:
        """Set :meth:`state` (the contact list restored with its build count, so that the next
        estimates come at the steps of the run that saved it)."""
        self.rigid.dt = float(row[0])
        for name, value in zip(self._STATE, row[1:]):
            setattr(self, name, int(value) if name in ("estimates", "_builds", "_steps", "_estimated") else float(value))

    def __call__(self, x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        f = self.forces(x, v, t)
        s, c = self.rigid, self.forces.contact
        if s.steps > self._steps:  # a step of s.dt was just taken
            self.dt_min, self.dt_max, self._steps = min(self.dt_min, s.dt), max(self.dt_max, s.dt), s.steps
        rebuilt = c.builds != self._builds  # the same on every rank (a collective decision), as the step count
        if rebuilt:
            self._builds = c.builds
        if rebuilt or s.steps - self._estimated >= ESTIMATE_EVERY:
            self._estimate(x, v, t)
        left = self.t_end - t
        s.dt = min(self.estimate, left) if left > 0 else self.estimate
        return f

    def finished(self) -> bool:
        """Whether the run has reached ``time.t_end`` (to round-off)."""
        return self.rigid.t >= self.t_end * (1.0 - 1e-12)

    def step_budget(self, max_steps: int | None, time: Any) -> int:
        """Most steps of the run loop: ``--max-steps``, else ``time.steps``, else ``time.max_steps``
        (the loop stops at ``time.t_end``)."""
        return max_steps if max_steps is not None else (time.steps or time.max_steps)

    def _reach(self, dt: float) -> tuple[float, float]:
        """(T, |g| T^2) of the reach at step ``dt`` (s, m; module docstring)."""
        horizon = 2.0 * ESTIMATE_EVERY * dt
        return horizon, self.g * horizon**2

    def _mobility(self, x: np.ndarray) -> np.ndarray:
        """Per owned node and its halo copies: 1/m (1/kg), the space-frame lever (m), the
        space-frame inverse inertia (1/(kg m^2); 2D one column, 3D 9) and the bound
        1/m + |r|^2/I_min (1/kg), zeros on fixed bodies (collective: the halo exchange)."""
        s, c = self.rigid, self.forces.contact
        nb = s.node_body
        free = (~s.fixed).astype(float)
        if s.dim == 2:
            inv_inertia = (free / s.inertia)[:, None]
        else:
            Q = s.rotation()
            inv_inertia = np.einsum("bij,bj,bkj->bik", Q, free[:, None] / s.inertia, Q).reshape(-1, 9)
        bound = inverse_effective_mass(s.mass[nb], s.inertia[nb], s.r_body, s.fixed[nb])
        rows = np.column_stack([(free / s.mass)[nb], x - s.x[nb], inv_inertia[nb], bound])
        halo = c.halo.update(rows)[0]
        return np.vstack([rows, halo]) if len(halo) else rows

    @staticmethod
    def _along(mob: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Inverse effective masses (1/kg) along the unit ``normal`` (e, dim) at the nodes of the
        ``mob`` rows (e, :meth:`_mobility` columns): 1/m + (r x n)^T I^-1 (r x n)."""
        dim = normal.shape[1]
        arm = mob[:, 1:1 + dim]
        if dim == 2:
            turn = arm[:, 0] * normal[:, 1] - arm[:, 1] * normal[:, 0]
            return mob[:, 0] + mob[:, 3] * turn**2
        turn = np.cross(arm, normal)
        return mob[:, 0] + np.einsum("ei,eij,ej->e", turn, mob[:, 4:13].reshape(-1, 3, 3), turn)

    def _to_body(self, body: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Space-frame directions (e, dim) turned into the (principal) frames of ``body``."""
        s = self.rigid
        if s.dim == 2:
            c, sn = np.cos(s.theta[body]), np.sin(s.theta[body])
            return np.column_stack([c * normal[:, 0] + sn * normal[:, 1], -sn * normal[:, 0] + c * normal[:, 1]])
        return np.einsum("eji,ej->ei", s.rotation()[body], normal)

    def _springs(self, x: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        """Every spring end within reach at the cap: its body, lever and normal (body frame), normal
        k (N/m) and c (N s/m), kappa (tangential over normal stiffness, 0 without friction), the
        inverse effective masses of both sides along the normal and their bounds (the tangential
        split), gap and approach speed (module docstring)."""
        c, s = self.forces.contact, self.rigid
        nb = s.node_body
        horizon, fall = self._reach(self.cap)
        a, b = c.pa, c.pb
        X, V = c.last_active[2], c.last_active[3]  # owned and halo nodes of the last evaluation
        d = X[b] - X[a]
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        closing = np.maximum(-np.einsum("ij,ij->i", d, V[b] - V[a]) / np.maximum(r, 1e-300), 0.0)  # m/s
        gap = r - c.plaw["Rc"]
        near = np.flatnonzero(gap < horizon * closing + fall)
        a, b, gap, closing = a[near], b[near], gap[near], closing[near]
        normal = d[near] / np.maximum(r[near], 1e-300)[:, None]
        law = {f: c.plaw[f][near] for f in ("mu", "kt_ratio", "zeta")}
        kappa = np.where(law["mu"] > 0, law["kt_ratio"], 0.0)
        k = c.pk[near]
        damp = 2.0 * law["zeta"] * np.sqrt(k * c.pm[near])
        mob = self._mobility(x)  # collective
        wa, wb = self._along(mob[a], normal), self._along(mob[b], normal)
        parts = []
        for me, other, w_me, w_other in ((a, b, wa, wb), (b, a, wb, wa)):
            own = me < c.nb
            i = me[own]
            parts.append((nb[i], s.r_body[i], self._to_body(nb[i], normal[own]), k[own], damp[own], kappa[own],
                          w_me[own], w_other[own], mob[i, -1], mob[other[own], -1], gap[own],
                          closing[own]))
        walls = self.forces.walls
        if walls is not None and len(walls.walls):
            gt = c.nodes.gtype[c.bidx]
            dist = (x @ walls.normal.T) - np.einsum("pd,pd->p", walls.plane_points(s.t), walls.normal)[None, :]
            plane_v = np.einsum("pd,pd->p", walls.wall_velocity[walls.plane_wall], walls.normal)
            speed = np.maximum(plane_v[None, :] - v @ walls.normal.T, 0.0)  # approach speed (m/s)
            gap_w = dist - walls.table["Rc"][walls.plane_wall[None, :], gt[:, None]]
            node, plane = np.nonzero(gap_w < horizon * speed + fall)
            wall = walls.plane_wall[plane]
            kw = walls.table["Kn"][wall, gt[node]] * c.nodes.volume[c.bidx][node] ** 2
            kappa_w = np.where(walls.table["mu"][wall, gt[node]] > 0, walls.table["kt_ratio"][wall, gt[node]], 0.0)
            dw = 2.0 * walls.table["zeta"][wall, gt[node]] * np.sqrt(kw * c.nodes.mass[c.bidx][node])
            n_w = walls.normal[plane]
            parts.append((nb[node], s.r_body[node], self._to_body(nb[node], n_w), kw, dw, kappa_w,
                          self._along(mob[node], n_w), np.zeros(len(node)), mob[node, -1], np.zeros(len(node)),
                          gap_w[node, plane], speed[node, plane]))
        names = ("body", "lever", "normal", "k", "c", "kappa", "w_self", "w_other", "wt_self", "wt_other", "gap",
                 "closing")
        return {f: np.concatenate([p[i] for p in parts]) for i, f in enumerate(names)}

    def _estimate(self, x: np.ndarray, v: np.ndarray, t: float) -> None:
        """The next steps' dt from the springs that can act before the next estimate (collective)."""
        s = self.rigid
        springs = self._springs(x, v)

        def limit_at(dt: float) -> float:  # the critical step of the springs within reach at step dt
            horizon, fall = self._reach(dt)
            m = springs["gap"] < horizon * springs["closing"] + fall
            ends = ContactEnds(*(springs[f][m] for f in ("body", "lever", "k", "c", "w_self", "w_other", "normal",
                                                          "kappa")), (springs["wt_self"][m], springs["wt_other"][m]))
            limit, _ = critical_step(s.mass, s.inertia, ends)
            local = float(limit.min()) if len(limit) else math.inf
            return self.comm.allreduce(local, op=MPI.MIN) if self.comm.size > 1 else local

        # the springs within reach grow with the step: the step from those within reach at the cap
        # is safe; it doubles while the springs within the reach of the doubled step allow it
        self.limit = limit_at(self.cap)
        self.estimate = min(self.safety * self.limit, self.cap)
        while self.estimate < self.cap:
            longer = min(2.0 * self.estimate, self.cap)
            limit = limit_at(longer)
            if self.safety * limit < longer:
                break
            self.estimate, self.limit = longer, limit
        self.estimates, self._estimated = self.estimates + 1, s.steps
        if math.isfinite(self.limit):
            self.limit_min, self.limit_max = min(self.limit_min, self.limit), max(self.limit_max, self.limit)

    def summary(self) -> dict:
        """Keys for ``summary.json``: the steps taken (s), the estimates and the guard (the keys of
        :func:`fixed_step_summary`)."""
        s = self.rigid
        return {"dt_adaptive": True, "adaptive_safety": self.safety, "dt_min": self.dt_min, "dt_max": self.dt_max,
                "dt_mean": s.t / s.steps if s.steps else None, "dt_estimates": self.estimates,
                "dt_critical_min": self.limit_min if math.isfinite(self.limit_min) else None,
                "dt_critical_max": self.limit_max or None, "dt_static_cap": self.cap,
                "reached_t_end": self.finished() if math.isfinite(self.t_end) else None}


def fixed_step_summary(dt: float) -> dict:
    """The keys of :meth:`AdaptiveStep.summary` for a run at the fixed step ``dt`` (s)."""
    return {"dt_adaptive": False, "adaptive_safety": None, "dt_min": dt, "dt_max": dt, "dt_mean": dt,
            "dt_estimates": 0, "dt_critical_min": None, "dt_critical_max": None, "dt_static_cap": None,
            "reached_t_end": None}
