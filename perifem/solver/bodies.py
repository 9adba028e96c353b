"""Meshed walls as bodies of the run: ``[[walls]] kind = "mesh"`` becomes one more grain type.

A meshed wall (PeriDEM's container and top plate) is a body given by its Gmsh mesh, in place (no
placement, no shape family). :func:`with_mesh_bodies` returns the scene with each such wall
appended to ``grains`` as a type of its own, of family :data:`MESH_BODY`, one copy at the
identity placement, under the wall's name (so the scene's contact pairs naming the wall apply
to it unchanged):

* ``fixed = true`` (the default): a kinematic body, every node moving with the wall's
  prescribed ``velocity`` (zero: at rest) whatever the forces; it carries no bonds, it is not a
  grain for the bulk measures (heights, packing fraction, settling) and the force the grains
  exert on it is recorded as its reaction (``walls.csv``);
* ``fixed = false``: a free peridynamic body of the wall's ``material``; the nodes inside its
  ``held`` boxes keep their velocity (zero) while the rest deforms (:func:`held_nodes`).

Two kinematic bodies never touch each other (their contact is skipped: both motions are
prescribed). The body's mesh size, used by ``contact_radius_factor``, is its mean edge length; its horizon is
``horizon`` when the wall gives one, else that size times the first grain type's ``horizon_factor``.
"""
from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import numpy as np

from perifem.io.gmsh22 import read_msh22

__all__ = ["HELD_TOLERANCE", "MESH_BODY", "body_contact_grain", "fixed_grains", "fixed_types", "held_nodes", "is_body",
           "with_mesh_bodies"]

#: Family name of a grain type made from a meshed wall (placed as meshed, not a shape family).
MESH_BODY = "mesh"
#: A node within this distance (m) outside a ``held`` box is inside it (PeriDEM's
#: ``util::isPointInsideCuboid`` widens its boxes by 1e-12 m).
HELD_TOLERANCE = 1e-12


def is_body(grain: Any) -> bool:
    """Whether a grain type of a run came from a meshed wall."""
    return grain.family == MESH_BODY


def _mesh_scale(path: Any) -> tuple[float, float]:
    """(half bounding-box diagonal, mean edge length over the cells' edges) of a Gmsh mesh (m)."""
    mesh = read_msh22(path)
    p, k = mesh.points, mesh.cells.shape[1]
    edges = np.concatenate([mesh.cells[:, [a, b]] for a, b in itertools.combinations(range(k), 2)])
    length = np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1)
    return 0.5 * float(np.linalg.norm(p.max(0) - p.min(0))), float(length.mean())


def with_mesh_bodies(scene: Any) -> Any:
    """The scene with its meshed walls moved to ``grains`` (module docstring); others unchanged.

    Raises
    ------
    ValueError
        ``walls[i].material``: a meshed wall without a material while no grain type has one to
        lend (its node masses enter the contact damping and time step).
    """
    bodies = [(i, w) for i, w in enumerate(scene.walls) if w.kind == "mesh"]
    if not bodies:
        return scene
    template = scene.grains[0]
    types = list(scene.grains)
    for i, w in bodies:
        size, h = _mesh_scale(w.mesh_file)
        material = w.material if w.material is not None else template.material
        types.append(dataclasses.replace(
            template, name=w.name, family=MESH_BODY, shape_file=None, params={}, size=size, mesh_size=h,
            horizon=h * template.horizon_factor if w.horizon is None else w.horizon,
            horizon_factor=template.horizon_factor if w.horizon is None else w.horizon / h,
            mesh_file=w.mesh_file, material=material, model="peridynamic", count=1, placement=None,
            velocity=tuple(w.velocity) if w.velocity is not None else (0.0,) * scene.packing.dim,
            fixed=bool(w.fixed), held=w.held))
    walls = tuple(w for w in scene.walls if w.kind != "mesh")
    return dataclasses.replace(scene, grains=tuple(types), walls=walls)


def held_nodes(scene: Any, node_type: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Whether each node (grain type ``node_type``, start position ``x`` in m) lies in one of its
    grain type's ``held`` boxes (closed, widened by :data:`HELD_TOLERANCE`)."""
    held = np.zeros(len(node_type), bool)
    dim = scene.packing.dim
    for t, g in enumerate(scene.grains):
        mine = node_type == t
        for box in g.held:
            lo, hi = np.asarray(box[:dim]) - HELD_TOLERANCE, np.asarray(box[dim:]) + HELD_TOLERANCE
            held |= mine & np.all((x >= lo) & (x <= hi), axis=1)
    return held


def body_contact_grain(grain: np.ndarray, fixed_grain: np.ndarray) -> np.ndarray:
    """Grain ids for the contact search: all kinematic bodies share one id (they never touch).

    Parameters
    ----------
    grain : ndarray (n,), int
        Global grain id of each node.
    fixed_grain : ndarray (n_grains,), bool
        Whether each global grain is kinematic.
    """
    return np.where(np.asarray(fixed_grain, bool)[grain], len(fixed_grain), grain)


def fixed_types(scene: Any) -> list[int]:
    """Indices of the kinematic grain types (fixed grains and fixed meshed bodies), in order."""
    return [t for t, g in enumerate(scene.grains) if g.fixed]


def fixed_grains(scene: Any, grain_type: np.ndarray) -> np.ndarray:
    """Per grain of the given types (e.g. ``GrainSystem.grain_type``): whether it is kinematic."""
    return np.array([scene.grains[t].fixed for t in grain_type], dtype=bool)
