r"""Which mechanics each grain type gets: ``[model] kind`` / ``grains.model``.

``peridynamic``, ``rigid`` and ``modal`` are taken as given (``modal``: every grain type of the scene,
none fixed; a scene mixing modal grains with other models is refused). ``auto`` picks ``rigid``
when the grains of a type cannot deform noticeably, ``modal`` (a rigid body plus its lowest
elastic modes, :mod:`perifem.solver.modal_run`) when they deform elastically but cannot break,
and ``peridynamic`` when they may break or strain beyond the linear range, judged from two
strain estimates:

* impact: :math:`\varepsilon_{imp} = v/c`, the largest expected approach speed over the bar wave
  speed :math:`c = \sqrt{E/\rho}` (the strain behind the front of a bar hitting a rigid wall at
  *v*). :math:`v = \sqrt{v_{rel}^2 + 2|g|H}`: :math:`v_{rel}` is the largest initial speed of a
  grain relative to a wall (its speed) or to a grain of another type (the velocity difference),
  :math:`H` the container height along gravity (free fall over the whole container);
* static load: :math:`\varepsilon_{st} = \rho |g| H / E`, the weight of a full column at the
  bottom.

Since :math:`v^2 \ge 2|g|H`, :math:`\varepsilon_{st} \le \varepsilon_{imp}^2 / 2`: a type whose
impact strain is below the linear bound (``LINEAR_STRAIN``) strains less than 5e-5 under the
weight of the container's column. Modal grains chosen by ``auto`` therefore carry the impacts'
vibrations and strains (restitution, contact duration, the strain watched against :math:`s_0`)
more than a changed settled shape: where the weight deforms the grains enough to change the
packing, the impacts strain them beyond the linear range and ``auto`` takes peridynamics.

The larger of the two is compared with the critical stretch :math:`s_0` of the type's PMB
material (from Gc and the horizon): rigid below ``RIGID_FRACTION`` times :math:`s_0`, modal
below ``MODAL_FRACTION`` times :math:`s_0` (a margin for the stress concentrations the estimates
miss), peridynamic above. A material without Gc (bonds never break) is compared with the
small-strain bound ``SMALL_STRAIN`` (rigid below) and the linear bound ``LINEAR_STRAIN`` (modal
below: the modes are those of the linearized grain) instead, and the reason says so.

Modal grains run only in scenes where every grain type is modal and free: when a type's choice is
modal, the other ``auto`` types chosen rigid become modal too (modes that barely ring cost little),
and when the scene cannot run modal grains (a type given or chosen peridynamic or rigid by
name, or a fixed type) the modal choices become peridynamic (the model that covers deformation
beside any other), each reason saying so. The reasons are log lines naming the numbers;
``summary.json`` carries them as ``model_reason``.

Mixed scenes (rigid and peridynamic types in one run) are run by the peridynamic runner, the
rigid grains moving as bodies over their nodes (:mod:`perifem.solver.rigid_nodes`), in 2D and 3D.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from perifem.pd.material import PMB, young_modulus

__all__ = ["ModelChoice", "choose_models", "expected_impact_speed", "LINEAR_STRAIN", "MODAL_FRACTION",
           "RIGID_FRACTION", "SMALL_STRAIN"]

#: ``auto`` takes rigid when the expected strain is below this fraction of the critical stretch.
RIGID_FRACTION = 0.1
#: ``auto`` takes modal (elastic, unbroken grains) below this fraction of the critical stretch.
MODAL_FRACTION = 0.5
#: Rigid strain bound for materials that never break (no Gc).
SMALL_STRAIN = 1e-3
#: Modal strain bound for materials that never break (no Gc): the linear range of the modes.
LINEAR_STRAIN = 1e-2


@dataclass(frozen=True)
class ModelChoice:
    """Per grain type: ``"peridynamic"``, ``"rigid"`` or ``"modal"``, and why (log lines)."""

    kinds: tuple[str, ...]
    reasons: tuple[str, ...]

    @property
    def all_rigid(self) -> bool:
        """Whether every grain type is rigid."""
        return all(k == "rigid" for k in self.kinds)

    @property
    def all_modal(self) -> bool:
        """Whether every grain type is modal (rigid body plus elastic modes)."""
        return all(k == "modal" for k in self.kinds)


def _fall_height(scene: Any) -> tuple[float, float]:
    """|g| (m/s^2) and the container height along gravity (m)."""
    g = np.asarray(scene.loads.gravity, float)
    dim = scene.packing.dim
    box = np.asarray(scene.packing.container, float)
    g_abs = float(np.linalg.norm(g))
    if g_abs == 0.0:
        return 0.0, 0.0
    extent = box[dim:] - box[:dim]
    return g_abs, float(np.abs(extent @ (g / g_abs)))


def expected_impact_speed(scene: Any, t: int) -> float:
    """Largest expected approach speed (m/s) of a grain of type ``t``: sqrt(v_rel^2 + 2|g|H).

    ``v_rel`` is the type's initial speed (against a wall or a resting grain) or its velocity
    difference to another type, whichever is larger; ``H`` the container height along gravity.
    """
    v = [np.asarray(g.velocity, float) for g in scene.grains]
    v_rel = max([float(np.linalg.norm(v[t]))] + [float(np.linalg.norm(v[t] - w)) for w in v])
    g_abs, height = _fall_height(scene)
    return math.sqrt(v_rel**2 + 2.0 * g_abs * height)


def _auto(scene: Any, t: int) -> tuple[str, str]:
    g = scene.grains[t]
    m = scene.materials[g.material]
    dim = scene.packing.dim
    E = young_modulus(m, dim)
    gc = None if (m.Gc is None or math.isinf(m.Gc)) else float(m.Gc)
    pmb = PMB(E=E, rho=m.rho, delta=g.horizon, dim=dim, Gc=gc, influence=m.influence)
    v = expected_impact_speed(scene, t)
    g_abs, height = _fall_height(scene)
    impact = v / pmb.wave_speed
    static = m.rho * g_abs * height / E
    strain = max(impact, static)
    if gc is None:
        rigid, modal = SMALL_STRAIN, LINEAR_STRAIN
        what = (f"the small-strain bound {SMALL_STRAIN:g} and the linear bound {LINEAR_STRAIN:g} "
                "(no Gc: bonds never break)")
    else:
        rigid, modal = RIGID_FRACTION * pmb.s0, MODAL_FRACTION * pmb.s0
        what = (f"{RIGID_FRACTION:g} s0 = {rigid:.3g} and {MODAL_FRACTION:g} s0 = {modal:.3g} (critical stretch "
                f"s0 = {pmb.s0:.3g} from Gc = {gc:g} J/m^2)")
    kind = "rigid" if strain < rigid else "modal" if strain < modal else "peridynamic"
    where = {"rigid": "below both of", "modal": "between", "peridynamic": "not below either of"}[kind]
    reason = (f"grains[{t}] {g.name!r}: model auto -> {kind}: impact strain v/c = {v:.3g} m/s / "
              f"{pmb.wave_speed:.4g} m/s = {impact:.3g}, static strain rho g H / E = {static:.3g} "
              f"(g = {g_abs:g} m/s^2, H = {height:g} m); the larger, {strain:.3g}, is {where} {what}")
    return kind, reason


def _settle_modal(kinds: list, reasons: list, auto: list) -> None:
    """Make the ``auto`` choices of a scene with modal choices runnable (see the module docstring)."""
    if not any(kinds[t] == "modal" for t in auto):
        return
    others = [k for t, k in enumerate(kinds) if t not in auto or k == "peridynamic"]
    if any(k != "modal" for k in others):  # a given or chosen non-modal type, or a fixed one (None)
        for t in auto:
            if kinds[t] == "modal":
                kinds[t] = "peridynamic"
                reasons[t] += ("; the scene cannot run modal grains (a fixed, peridynamic or given rigid "
                               "grain type beside them): peridynamic")
        return
    for t in auto:
        if kinds[t] == "rigid":
            kinds[t] = "modal"
            reasons[t] += "; modal, as another type's grains are modal (modal grains run only among modal grains)"


def choose_models(scene: Any) -> ModelChoice:
    """The model of each grain type of ``scene`` (see the module docstring)."""
    kinds, reasons, auto = [], [], []
    for t, g in enumerate(scene.grains):
        if g.fixed and any(g.velocity) and g.model == "peridynamic":  # the runner that moves kinematic grains
            kind, reason = "peridynamic", f"grains[{t}] {g.name!r}: fixed, moving, model peridynamic (no bonds)"
        elif g.fixed:  # kinematic: takes the model of the free types below
            kind, reason = None, f"grains[{t}] {g.name!r}: fixed (moves as prescribed; no mechanics of its own)"
        elif g.model == "auto":
            kind, reason = _auto(scene, t)
            auto.append(t)
        else:
            kind, reason = g.model, f"grains[{t}] {g.name!r}: model {g.model} (given)"
        kinds.append(kind)
        reasons.append(reason)
    _settle_modal(kinds, reasons, auto)
    if "modal" in kinds and any(k not in ("modal", None) for k in kinds) or "modal" in kinds and None in kinds:
        raise ValueError("grains: " + "; ".join(reasons) + ": modal grains run only in scenes where every grain "
                         "type is modal and free (mixed modal scenes and fixed grain types are not supported yet)")
    free = "rigid" if "rigid" in kinds else "modal" if "modal" in kinds else "peridynamic"
    return ModelChoice(tuple(free if k is None else k for k in kinds), tuple(reasons))
