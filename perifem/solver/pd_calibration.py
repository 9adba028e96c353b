"""Restitution -> damping ratio for peridynamic grains with grain-centre dashpots, by numerical calibration.

A linear spring-dashpot formula (Tsuji) does not describe deforming grains touching through
node-to-node springs, so the damping ratio zeta that gives a requested restitution e is found by
simulation: two copies of a grain type collide head on (the second turned by pi, no gravity, no
friction) at the expected impact speed, with the scene's contact law, ``damping = "centre"`` and
the scene's time step (a given ``time.dt``, else the same safety factor: the discrete dashpot
dissipates differently at another dt);
e = (separation speed of the centres after) / (approach speed before); zeta is bisected in
log space until e matches the target within ``rtol``. Results are cached per (grain, material,
contact law, target, speed, time step). The calibration pre-pass
(:mod:`perifem.solver.calibration`) runs it on rank 0 for every pair with a peridynamic grain type
and grain-centre dashpots.

Limits: e(zeta) must be monotone over the bracket; at very stiff contact (PeriDEM's
18 K/(pi delta^5) on soft grains) the touching nodes chatter and e stays high for any zeta: the
calibration then raises an error naming the contact stiffness (see
``experiments/validation/pd_restitution.py``).
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

from mpi4py import MPI

from perifem.contact.law import laws_from_scene
from perifem.solver.build import reference_mesh
from perifem.solver.model import build_model

_CACHE: dict[tuple, float] = {}


def _pair_scene(scene: Any, t: int, speed: float, folder: Path) -> Any:
    """The two-grain collision scene of grain type ``t`` (2D)."""
    g = scene.grains[t]
    ref = reference_mesh(g)
    law = scene.contact.law(g.name, g.name)
    rc = law.contact_radius if law.contact_radius is not None else law.contact_radius_factor * g.mesh_size
    reach = float(ref.points[:, 0].max())
    gap = 2.0 * reach + 1.05 * rc
    (folder / "a.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    (folder / "b.csv").write_text(f"x,y,theta\n{gap!r},0.0,{math.pi!r}\n")
    a = dataclasses.replace(g, name="a", placement=folder / "a.csv", count=1, velocity=(0.5 * speed, 0.0), fixed=False)
    b = dataclasses.replace(g, name="b", placement=folder / "b.csv", count=1, velocity=(-0.5 * speed, 0.0), fixed=False)
    contact = dataclasses.replace(scene.contact, Kn=law.Kn, kn_from=law.kn_from, contact_radius=law.contact_radius,
                                  contact_radius_factor=law.contact_radius_factor, friction=0.0, damping="centre",
                                  pairs=())
    size = 4.0 * reach + 2.0 * rc
    return dataclasses.replace(
        scene, grains=(a, b), walls=(), contact=contact,
        loads=dataclasses.replace(scene.loads, gravity=(0.0, 0.0)),
        packing=dataclasses.replace(scene.packing, container=(-size, -size, 2 * size, size), packing_fraction=None),
        time=dataclasses.replace(scene.time, steps=1, t_end=None))  # the run's dt: damping depends on it


def collision_restitution(scene: Any, t: int, zeta: float, speed: float, max_steps: int = 400_000) -> float:
    """Measured restitution of a head-on collision of two grains of type ``t`` at ``speed`` (m/s)."""
    with tempfile.TemporaryDirectory() as tmp:
        pair = _pair_scene(scene, t, speed, Path(tmp))
        stepper = build_model(pair, MPI.COMM_SELF, lambda sc, system: laws_from_scene(sc, zeta_of=lambda e: zeta)).stepper
        touched, quiet = False, 0
        for _ in range(max_steps):
            stepper.step()
            if stepper.stats.contacts:
                touched, quiet = True, 0
            elif touched:
                quiet += 1
                _, v = stepper.grain_centres()
                if quiet > 200 and v[1, 0] - v[0, 0] > 0:
                    return float((v[1, 0] - v[0, 0]) / speed)
    raise RuntimeError(f"calibration collision of grain type {scene.grains[t].name!r} did not end in {max_steps} steps")


def _kn(law: Any) -> str:
    return f"Kn = {law.Kn:g}" if law.Kn is not None else f"Kn from {law.kn_from}"


def calibrated_zeta(scene: Any, t: int, target: float, speed: float, rtol: float = 5e-3) -> float:
    """The damping ratio giving restitution ``target`` (in (0, 1]) for grain type ``t`` at ``speed``."""
    if target >= 1.0:
        return 0.0
    g, law = scene.grains[t], scene.contact.law(scene.grains[t].name, scene.grains[t].name)
    key = (g.family, g.shape_file, tuple(sorted(g.params.items())), g.size, g.mesh_size, g.horizon,
           dataclasses.astuple(scene.materials[g.material]), law.Kn, law.kn_from, law.contact_radius,
           law.contact_radius_factor, round(target, 6), round(speed, 9), scene.time.dt, scene.time.safety_factor)
    if key in _CACHE:
        return _CACHE[key]
    lo, hi = math.log(1e-3), math.log(5.0)
    e_hi = collision_restitution(scene, t, math.exp(hi), speed)
    if e_hi > target:
        raise ValueError(f"contact.restitution = {target:g} for grains {g.name!r} cannot be reached: even "
                         f"zeta = 5 gives e = {e_hi:.3f} (the contact is too stiff, Kn = {law.Kn}; the touching "
                         "nodes chatter); lower contact.Kn")
    e_lo = collision_restitution(scene, t, math.exp(lo), speed)
    if e_lo < target:
        raise ValueError(f"contact.restitution = {target:g} for grains {g.name!r} cannot be reached: even "
                         f"zeta = {math.exp(lo):.3g} gives e = {e_lo:.4g} ({_kn(law)}): the head-on collision itself "
                         "loses that much energy (grain vibration or spin); lower contact.restitution, or set "
                         "contact.zeta_from = \"formula\" (the spring-dashpot ratio for the requested e)")
    for _ in range(40):
        z = math.exp(0.5 * (lo + hi))
        e = collision_restitution(scene, t, z, speed)
        if abs(e - target) <= rtol * target:
            _CACHE[key] = z
            return z
        lo, hi = (math.log(z), hi) if e > target else (lo, math.log(z))
    raise ValueError(f"contact.restitution = {target:g} for grains {g.name!r} not calibrated: the bisection ended at "
                     f"zeta = {z:.4g} with e = {e:.4g} ({_kn(law)}); e(zeta) is not monotone at this contact "
                     "stiffness: change contact.Kn")
