r"""The time step of a run and the checks on it, one rule for every grain model.

The stability limits come from the models (peridynamic Silling-Askari bound, node-pair contact,
rigid-grain contact); this module turns them into the step used:

* ``dt = time.safety_factor x`` the smallest limit, or the scene's ``time.dt`` (refused above
  the limit unless ``time.force_dt``);
* never above ``time.t_end`` (the run makes at least one step to get there) and never above the
  travel bound :math:`f R_c / v`: no grain moves more than the fraction ``MAX_TRAVEL`` of the
  contact radius per step at the expected impact speed *v*
  (:func:`perifem.solver.model_choice.expected_impact_speed`); a stiff contact alone does not
  bound the step of a soft one, and a step of the order of the contact duration lets grains
  pass through each other unseen;
* a contact too soft to hold a grain's weight is refused (warned with ``time.force_dt``): even
  with every boundary node of the grain pressed a full contact radius into its support, the
  spring force :math:`N_b K_n V_a V_b R_c` stays below the weight :math:`m|g|`;
* a run of more than ``time.max_steps`` steps is refused before any work (calibration, steps).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from perifem.contact.law import laws_from_scene
from perifem.contact.timestep import admissible_speed, max_partners, rigid_contact_time_step
from perifem.mesh.cells import boundary_mask, lumped_volumes
from perifem.rigid.body import body_from_mesh
from perifem.solver.build import GrainSystem
from perifem.solver.model_choice import expected_impact_speed
from perifem.solver.report import run_length

__all__ = ["MAX_TRAVEL", "TimeStep", "choose_time_step", "check_before_calibration", "check_run_length", "check_run_length_early",
           "check_weight_held", "rigid_time_step", "type_supports"]

#: Largest fraction of the contact radius a grain may travel in one step at the expected impact speed.
MAX_TRAVEL = 0.1


@dataclass
class TimeStep:
    """The step used and the limits it came from (s)."""

    dt: float
    limit: float
    pd: float
    contact: float
    source: str


def _travel_bound(scene: Any, rc: float) -> tuple[float, float]:
    """The step (s) moving a grain ``MAX_TRAVEL`` Rc at the expected impact speed, and that speed (m/s)."""
    free = [t for t, g in enumerate(scene.grains) if not g.fixed]
    v = max((expected_impact_speed(scene, t) for t in free), default=0.0)
    return (MAX_TRAVEL * rc / v if v > 0 else math.inf), v


def choose_time_step(scene: Any, pd_limit: float, contact_limit: float, rc: float, contact_name: str = "contact",
                     sharper: Callable[[], float] | None = None) -> TimeStep:
    """The run's step from its stability limits (s) and the smallest contact radius ``rc`` (m).

    ``sharper`` gives a less pessimistic stability limit, asked for only when a given
    ``time.dt`` exceeds the sufficient one (the peridynamic bound).

    Raises
    ------
    ValueError
        For a given ``time.dt`` above the stability limit or the travel bound (unless
        ``time.force_dt``) or above ``time.t_end``, naming the key and the bound.
    """
    limit = min(pd_limit, contact_limit)
    source = "peridynamics (Silling-Askari)" if pd_limit <= contact_limit else contact_name
    ts = scene.time
    travel, v = _travel_bound(scene, rc)
    t_end = ts.t_end if ts.t_end is not None else math.inf
    if ts.dt is None:
        dt, what = ts.safety_factor * limit, f"{ts.safety_factor:g} x the {source} limit"
        if travel < dt:
            dt, what = travel, (f"travel bound: {MAX_TRAVEL:g} Rc = {MAX_TRAVEL * rc:.3g} m per step at the "
                                f"expected impact speed {v:.3g} m/s")
        if t_end < dt:
            dt, what = t_end, "time.t_end (one step)"
        return TimeStep(dt, limit, pd_limit, contact_limit, what)
    if ts.dt > t_end:
        raise ValueError(f"time.dt = {ts.dt:.6g} s exceeds time.t_end = {t_end:.6g} s; lower time.dt")
    if not ts.force_dt:
        if ts.dt > limit:
            sharp = min(sharper(), contact_limit) if sharper is not None and pd_limit < contact_limit else limit
            if ts.dt > sharp:
                parts = (f"peridynamics {pd_limit:.4g} s, " if math.isfinite(pd_limit) else "") + \
                    f"{contact_name} {contact_limit:.4g} s"
                raise ValueError(f"time.dt = {ts.dt:.6g} s exceeds the stable limit {sharp:.6g} s ({parts}); "
                                 "lower time.dt or set time.force_dt = true")
        if ts.dt > travel:
            raise ValueError(f"time.dt = {ts.dt:.6g} s exceeds the travel bound {travel:.6g} s (a grain at the "
                             f"expected impact speed {v:.4g} m/s moves {MAX_TRAVEL:g} Rc = {MAX_TRAVEL * rc:.3g} m "
                             "per step); lower time.dt or set time.force_dt = true")
    return TimeStep(float(ts.dt), limit, pd_limit, contact_limit, "user, forced" if ts.force_dt else "user")


def rigid_time_step(scene: Any, system: GrainSystem, laws: Any, wall_laws: dict,
                    types: set[int] | None = None) -> tuple[float, float]:
    """Contact stable step (s) of rigid grains over every pair of reference meshes and walls, and
    the smallest admissible approach speed (m/s, :func:`admissible_speed` with the translational
    reduced mass of the two grains, or the grain's against a wall or fixed grain).

    ``types``: the grain types taken as rigid bodies (rigid and fixed ones; default: all).
    """
    grains = scene.grains
    info = []
    for k, ref in enumerate(system.references):
        t = int(system.reference_type[k])
        if types is not None and t not in types:
            continue
        rho = scene.materials[grains[t].material].rho
        body = body_from_mesh(ref.points, ref.cells, rho)
        mask = boundary_mask(ref.cells, len(ref.points))
        pts = ref.points[mask]
        vmax = float(lumped_volumes(ref.points, ref.cells)[mask].max())
        lever = float(np.linalg.norm(pts - body.centroid, axis=1).max())
        info.append((t, body, pts, vmax, rho * vmax, lever, bool(grains[t].fixed)))
    limit, speed = math.inf, math.inf
    for ta, ba, pa, va, ma, la, fa in info:
        for tb, bb, pb, vb, mb, lb, fb in info:
            if fa and fb:
                continue
            law = laws.laws.get((min(ta, tb), max(ta, tb)))
            bodies = [b for b, fixed in ((ba, fa), (bb, fb)) if not fixed]
            partners = max(max_partners(pa, law.Rc), max_partners(pb, law.Rc))
            limit = min(limit, rigid_contact_time_step(law.Kn * va * vb, partners, bodies, max(la, lb), law.zeta,
                                                       ma * mb / (ma + mb)))
            m_red = 1.0 / sum(1.0 / b.mass for b in bodies)
            speed = min(speed, admissible_speed(partners * law.Kn * va * vb, m_red, law.Rc))
        for (w, t), law in wall_laws.items():
            if t == ta and not fa:
                partners = max_partners(pa, law.Rc)
                limit = min(limit, rigid_contact_time_step(law.Kn * va * va, partners, [ba], la, law.zeta, ma))
                speed = min(speed, admissible_speed(partners * law.Kn * va * va, ba.mass, law.Rc))
    return limit, speed


def check_run_length(scene: Any, dt: float, max_steps: int | None = None, what: str = "") -> int:
    """The number of steps of the run at ``dt`` (s), refused above ``time.max_steps``.

    ``max_steps`` (the command line's ``--max-steps``) caps the run first; ``what`` says which
    step was used (e.g. an undamped bound before calibration).
    """
    ts = scene.time
    n = run_length(ts, dt, max_steps)
    if n > ts.max_steps:
        reach = f"time.steps = {ts.steps}" if ts.steps else f"time.t_end = {ts.t_end:.6g} s"
        raise ValueError(f"the run needs {n:.4g} steps of dt = {dt:.4g} s{what} to reach {reach}, above "
                         f"time.max_steps = {ts.max_steps}; raise time.max_steps if this is meant, or soften the "
                         "contact (contact.Kn) or shorten the run")
    return n


def type_supports(scene: Any, system: GrainSystem) -> dict[int, tuple[float, float, int]]:
    """Per grain-type index: (mass of its heaviest grain in kg, that grain's largest boundary-node
    volume in m^dim, its number of boundary nodes), for :func:`check_weight_held`."""
    out: dict[int, tuple[float, float, int]] = {}
    for ref, t in zip(system.references, system.reference_type):
        t = int(t)
        mass = scene.materials[scene.grains[t].material].rho * ref.measure()
        if t not in out or mass > out[t][0]:
            mask = boundary_mask(ref.cells, len(ref.points))
            out[t] = (mass, float(lumped_volumes(ref.points, ref.cells)[mask].max()), int(mask.sum()))
    return out


def check_run_length_early(scene: Any, pd_limit: float, undamped_limit: float, rc: float, max_steps: int | None,
                           contact_name: str = "contact") -> int:
    """:func:`check_run_length` before the contact damping is known (before its calibration):
    at the given ``time.dt``, else at the step of the undamped contact limit ``undamped_limit``
    (damping only shortens the step, so the run is at least this long)."""
    if scene.time.dt is not None:
        return check_run_length(scene, scene.time.dt, max_steps)
    ts = choose_time_step(scene, pd_limit, undamped_limit, rc, contact_name)
    return check_run_length(scene, ts.dt, max_steps, " (the undamped bound)")


def check_before_calibration(scene: Any, system: GrainSystem, pd_limit: float,
                             contact_limit: Callable[[Any, dict], float], max_steps: int | None,
                             log: Callable[[str], None], contact_name: str = "contact") -> float:
    """The checks that need no damping ratio, run before the calibration: the weight held
    (:func:`check_weight_held`) and the run length at the undamped contact limit
    ``contact_limit(laws, wall_laws)`` (:func:`check_run_length_early`). Returns the smallest
    contact radius (m)."""
    laws, walls = laws_from_scene(scene, zeta_of=lambda e: 0.0)
    rc = min(law.Rc for law in [*laws.laws.values(), *walls.values()])
    check_weight_held(scene, type_supports(scene, system), laws, walls, log)
    check_run_length_early(scene, pd_limit, contact_limit(laws, walls), rc, max_steps, contact_name)
    return rc


def check_weight_held(scene: Any, types: dict[int, tuple[float, float, int]], laws: Any, wall_laws: dict,
                      log: Callable[[str], None]) -> None:
    """Refuse a contact too soft to hold a grain's weight within the contact radius.

    Parameters
    ----------
    types : dict
        Per grain-type index: (grain mass in kg, largest boundary-node volume in m^dim, number of
        boundary nodes).
    laws, wall_laws
        The grain-pair :class:`~perifem.contact.law.LawTable` and the (wall, type) laws.
    log
        Where the warning goes when ``time.force_dt`` lets the run go on.
    """
    g = math.sqrt(sum(c * c for c in scene.loads.gravity))
    if g == 0.0:
        return
    names = [g.name for g in scene.grains]
    supports = [(law, t, t, scene.walls[w].name) for (w, t), law in wall_laws.items()]
    supports += [(law, a, b, names[b]) for (a, b), law in laws.laws.items()]
    supports += [(law, b, a, names[a]) for (a, b), law in laws.laws.items() if a != b]
    for law, t, u, other in supports:
        if t not in types or u not in types or scene.grains[t].fixed:
            continue
        mass, vol, n_boundary = types[t]
        capacity = n_boundary * law.Kn * vol * types[u][1] * law.Rc
        if mass * g <= capacity:
            continue
        message = (f"contact {names[t]}-{other}: Kn = {law.Kn:.4g} cannot hold the weight of one grain "
                   f"{names[t]!r} ({mass * g:.4g} N): even all its {n_boundary} boundary nodes pressed "
                   f"Rc = {law.Rc:.4g} m in give {capacity:.4g} N; raise contact.Kn (to at least "
                   f"{law.Kn * mass * g / capacity:.3g})")
        if not scene.time.force_dt:
            raise ValueError(message + " or set time.force_dt = true")
        log("warning: " + message)
