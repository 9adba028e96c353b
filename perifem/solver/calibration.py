r"""The contact laws of a scene, one pre-pass for every model: stiffness, radius, friction and the
damping ratio of every pair from its restitution.

Kn, Rc and friction come from the scene (:func:`perifem.contact.law.laws_from_scene`). The damping
ratio zeta of a pair depends only on the pair itself (its two grain types, or a grain type and a
wall, their models and the contact's damping mode), never on which other bodies the scene holds:

* ``contact.zeta_from = "formula"``: Tsuji's linear spring-dashpot value
  :math:`-\ln e/\sqrt{\pi^2 + \ln^2 e}` times the pair's ``damping_factor``;
* ``"calibrated"`` (2D and 3D), a pair of rigid grains (or a rigid grain and a wall or fixed body) with
  node dashpots: :func:`perifem.contact.calibrate.calibrate_zeta` on the head-on collision of two
  rigid copies of the lighter type at the scene's expected impact speed
  (:func:`perifem.solver.model_choice.expected_impact_speed`, 1 m/s when nothing moves); a wall
  gets the calibrated zeta of its grain type against itself (with the wall as the mirror node of
  infinite mass the pair damping is sqrt(2) larger and the effective mass twice, so the
  grain-level damping ratio is the same). A node dashpot on rigid grains acts on the grain's mass
  through the rigid constraint, so Tsuji's zeta gives far too little damping (e = 0.5 needs zeta
  ~3.7 on 1 mm disks, Tsuji says 0.22);
* ``"calibrated"`` (2D; 3D peridynamic pairs take Tsuji's value), a pair with a peridynamic grain type and grain-centre dashpots: the
  two-grain collision of that type (:mod:`perifem.solver.pd_calibration`), times
  ``damping_factor``;
* any other pair (peridynamic grains with node dashpots, PeriDEM's particle dashpots, rigid grains
  with centre dashpots): Tsuji's value.

A calibration collision that cannot end (a contact too soft: the grains sink into each other)
raises, naming the pair; with ``time.force_dt`` it is warned and the pair keeps Tsuji's value.

Each calibration is cached in the process (per mesh, material, law, target, speed and step) and
computed on rank 0; every rank gets the same table.
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Any, Callable

import numpy as np
from mpi4py import MPI

from perifem.contact.calibrate import calibrate_zeta
from perifem.contact.law import LawTable, PairLaw, laws_from_scene
from perifem.mesh.contact_surface import contact_surface
from perifem.rigid.body import GrainTemplate, body_from_mesh
from perifem.solver.build import GrainSystem
from perifem.solver.collective import on_root
from perifem.solver.model_choice import expected_impact_speed
from perifem.solver.pd_calibration import calibrated_zeta

__all__ = ["contact_laws", "named_zetas"]

_RIGID_CACHE: dict[tuple, float] = {}


def _mesh_key(points: np.ndarray, cells: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(points).tobytes() + np.ascontiguousarray(cells).tobytes()).hexdigest()


def _rigid_zeta(ref: Any, rho: float, law: PairLaw, target: float, speed: float,
                surface_tolerance: float | None = None) -> float:
    """calibrate_zeta on the head-on collision of two rigid copies of ``ref`` (contact nodes: the
    mesh's boundary nodes, or its sampled contact surface at ``surface_tolerance``), cached in the process."""
    if target >= 1.0:
        return 0.0
    key = (_mesh_key(ref.points, ref.cells), rho, law.Kn, law.Rc, law.kt_ratio, target, round(speed, 12),
           surface_tolerance)
    if key not in _RIGID_CACHE:
        if surface_tolerance is None:
            template = GrainTemplate.from_mesh(ref.points, ref.cells, rho)
        else:
            surface = contact_surface(ref.points, ref.cells, law.Rc, surface_tolerance)
            template = GrainTemplate(body_from_mesh(ref.points, ref.cells, rho), surface.points, surface.volume, rho)
        _RIGID_CACHE[key] = calibrate_zeta(target, template, dataclasses.replace(law, zeta=0.0, mu=0.0), speed)[0]
    return _RIGID_CACHE[key]


def _names(scene: Any, key: tuple) -> str:
    g = scene.grains
    return f"{g[key[0]].name}-{g[key[1]].name}" if key[0] != "wall" else f"{g[key[2]].name}-{scene.walls[key[1]].name}"


def named_zetas(scene: Any, laws: LawTable, wall_laws: dict) -> dict[str, float]:
    """The damping ratio of every pair by name (``"a-b"``, ``"grain-wall"``), for ``summary.json``."""
    named = {_names(scene, k): law.zeta for k, law in laws.laws.items()}
    named.update({_names(scene, ("wall", w, t)): law.zeta for (w, t), law in wall_laws.items()})
    return named


def contact_laws(scene: Any, system: GrainSystem, comm: MPI.Comm, kinds: tuple[str, ...], mode: str,
                 log: Callable[[str], None] = lambda line: None) -> tuple[LawTable, dict]:
    """The contact laws of ``scene`` with the damping ratio of each pair (see the module docstring).

    Parameters
    ----------
    kinds : tuple of str
        Model of each grain type (:func:`perifem.solver.model_choice.choose_models`).
    mode : {"node", "centre", "peridem"}
        The contact's damping mode (all-rigid runs: ``"node"``).

    Returns
    -------
    laws, wall_laws
        The grain-pair :class:`LawTable` and the (wall index, grain type) -> PairLaw map.
    """
    laws, wall_laws = laws_from_scene(scene)
    grains = scene.grains
    calibrate = scene.contact.zeta_from == "calibrated"
    keys = list(laws.laws) + [("wall", w, t) for (w, t) in wall_laws]

    def pair_of(key: tuple) -> tuple[int, ...]:
        return key if key[0] != "wall" else (key[2],)

    def method(key: tuple) -> str:
        types = pair_of(key)
        if calibrate and mode == "node" and all(kinds[t] == "rigid" for t in types):
            return "rigid collision"
        if calibrate and mode == "centre" and scene.packing.dim == 2 and any(kinds[t] == "peridynamic" and not grains[t].fixed for t in types):
            return "peridynamic collision"
        return "formula"

    how = {key: method(key) for key in keys}

    sampled = scene.contact.surface_tolerance if scene.contact.surface == "sampled" else None

    def compute() -> dict:
        first_ref: dict[int, Any] = {}
        for ref, t in zip(system.references, system.reference_type):
            first_ref.setdefault(int(t), ref)
        rho = [scene.materials[g.material].rho for g in grains]
        zetas = {}
        for key in keys:
            types = pair_of(key)
            other = grains[types[-1]].name if key[0] != "wall" else scene.walls[key[1]].name
            spec = scene.contact.law(grains[types[0]].name, other)
            if how[key] == "rigid collision":
                if any(t not in first_ref for t in types):
                    continue
                t = min(types, key=lambda u: rho[u] * first_ref[u].measure())
                speed = max(expected_impact_speed(scene, u) or 1.0 for u in types)
                law = laws.laws[key] if key[0] != "wall" else wall_laws[key[1:]]
                try:
                    zetas[key] = _rigid_zeta(first_ref[t], rho[t], law, spec.restitution, speed, sampled)
                except ValueError as err:
                    if not scene.time.force_dt:
                        raise
                    log(f"warning: {_names(scene, key)}: the damping calibration failed ({err}); Tsuji's ratio "
                        f"{law.zeta:.4g} kept (time.force_dt = true)")
            elif how[key] == "peridynamic collision":
                t = next(u for u in types if kinds[u] == "peridynamic" and not grains[u].fixed)
                speed = max(expected_impact_speed(scene, t), 1e-3)
                zetas[key] = calibrated_zeta(scene, t, spec.restitution, speed) * spec.damping_factor
        return zetas

    zetas = on_root(comm, compute) if any(h != "formula" for h in how.values()) else {}
    if zetas:
        log("contact damping ratio calibrated by two-grain collisions: " +
            ", ".join(f"{_names(scene, k)} {z:.4g} ({how[k]})" for k, z in zetas.items()))
    pairs = {k: dataclasses.replace(law, zeta=zetas.get(k, law.zeta)) for k, law in laws.laws.items()}
    walls = {(w, t): dataclasses.replace(law, zeta=zetas.get(("wall", w, t), law.zeta))
             for (w, t), law in wall_laws.items()}
    return LawTable(len(grains), pairs), walls
