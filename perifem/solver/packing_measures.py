"""Contact graph, interlocking and bulk packing fraction of a run's grains (2D).

The rigid pose of every free grain is fitted to its nodes (:func:`perifem.measures.rigid_fit`,
volume-weighted Kabsch from the initial placement, so a deformed peridynamic grain gets its best
rigid pose), its reference outline is placed there, and
:func:`perifem.measures.summary.pile_measures` gives the keys listed there: contacts and
coordination at 1, 1.1 and 1.25 times the largest contact radius of the scene, contacts carrying
force (node pairs of the free grains' boundary nodes within it), hull-overlap pairs (Definition 3,
exact), interlocked pairs and grains locked into the pile, the bulk packing fraction in a window.
Walls are the scene's planes and boxes (:func:`perifem.measures.contacts.scene_planes`).

Fixed grains and meshed bodies are left out. 3D scenes: :mod:`perifem.solver.measures_3d`.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from mpi4py import MPI

from perifem.measures import grain_polygons, rigid_fit
from perifem.measures.contacts import scene_planes
from perifem.measures.summary import pile_measures
from perifem.mesh.rotations import matrix_quaternions
from perifem.solver.bodies import fixed_grains
from perifem.solver.measures_3d import measures_3d

__all__ = ["packing_measures", "settled_grains", "write_final_placements"]

# 3D grain overlap is estimated by sampling the hull intersection, and penalty contact lets grains
# interpenetrate by up to the contact radius: a pair counts as overlapping above 1% of the smaller grain.
OVERLAP_TOLERANCE_3D = 1e-2


def _poses(system: Any, x: np.ndarray, comm: MPI.Comm) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Global grain ids, rotations (n, 2, 2) and translations (n, 2) of the current poses (rank 0)."""
    cloud = system.cloud
    ids, local = np.unique(cloud.grain, return_inverse=True)
    rot, shift, _ = rigid_fit(cloud.x, x, grain=local, weights=cloud.volume, n_grains=len(ids))
    parts = comm.gather((ids, rot, shift), root=0)
    if comm.rank != 0:
        return None
    ids = np.concatenate([p[0] for p in parts])
    rot, shift = np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts])
    r0 = np.array([system.transforms[g].rotation for g in ids])
    t0 = np.array([system.transforms[g].translation for g in ids])
    return ids, rot @ r0, np.einsum("gij,gj->gi", rot, t0) + shift


def packing_measures(scene: Any, system: Any, x: np.ndarray, gap: float, comm: MPI.Comm) -> dict:
    """Coordination and entanglement of the free grains at node positions ``x`` (collective).

    Parameters
    ----------
    scene, system
        The run's scene and :class:`~perifem.solver.build.GrainSystem`.
    x : ndarray (n_owned, dim)
        Current node positions (m).
    gap : float
        Contact distance between outlines (m): the largest contact radius.

    Returns
    -------
    dict
        The same on every rank (3D: :func:`perifem.solver.measures_3d.measures_3d`).
    """
    from perifem.solver.build import _outline

    poses = _poses(system, x, comm)
    cloud = system.cloud
    contact = cloud.boundary & ~fixed_grains(scene, system.grain_type[cloud.grain])
    parts = comm.gather((x[contact], cloud.grain[contact], cloud.volume[contact]), root=0)
    out = None
    if comm.rank == 0 and system.cloud.dim == 3:
        out = measures_3d(scene, system, *poses, gap, OVERLAP_TOLERANCE_3D)
    elif comm.rank == 0:
        ids, rot, shift = poses
        free = ~fixed_grains(scene, system.grain_type[ids])
        outlines = np.array([_outline(r) for r in system.references], dtype=object)
        polygons = grain_polygons(outlines, rot[free], shift[free], kind=system.grain_ref[ids[free]])
        points, grain, volume = (np.concatenate(c) for c in zip(*parts))
        index = np.zeros(int(ids.max()) + 1, np.int64)
        index[ids[free]] = np.arange(np.count_nonzero(free))  # global grain id -> polygon index
        out = pile_measures(polygons, gap, scene_planes(scene.walls, scene.packing.container),
                            nodes=(points, index[grain], volume))
    return comm.bcast(out, root=0)


def write_final_placements(scene: Any, system: Any, x: np.ndarray, folder: Any, comm: MPI.Comm) -> list:
    """``final_<type>.csv`` per free grain type: x, y, theta (3D: x, y, z, qw, qx, qy, qz) of each
    grain's fitted pose.

    The files are placement CSVs (``grains.placement``): a scene that starts from the settled
    packing (e.g. the free-standing column test, side walls removed). Returns the paths (rank 0;
    empty elsewhere).
    """
    from pathlib import Path

    poses = _poses(system, x, comm)
    if comm.rank != 0:
        return []
    ids, rot, shift = poses
    if system.cloud.dim == 2:
        angles, header = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])[:, None], "x,y,theta,size"
    else:
        angles, header = matrix_quaternions(rot), "x,y,z,qw,qx,qy,qz,size"
    paths = []
    for t, g in enumerate(scene.grains):
        mine = np.flatnonzero(system.grain_type[ids] == t)
        if g.fixed or not len(mine):
            continue
        mine = mine[np.argsort(ids[mine])]
        size = np.array([system.references[k].size for k in system.grain_ref[ids[mine]]])
        rows = np.column_stack([shift[mine], angles[mine], size])
        path = Path(folder) / f"final_{g.name}.csv"
        np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.17g")
        paths.append(path)
    return paths


def settled_grains(scene: Any, placements: Sequence, what: str) -> list:
    """The scene's grain types placed at rest from a run's ``final_<type>.csv`` files (the inverse
    of :func:`write_final_placements`); fixed types are kept as they are.

    ``what`` names the caller in the error raised for a free type without a final placement.
    """
    dim = scene.packing.dim
    by_name = {Path(p).stem[len("final_"):]: Path(p) for p in placements}
    grains = []
    for g in scene.grains:
        if g.fixed:
            grains.append(g)
            continue
        if g.name not in by_name:
            raise ValueError(f"{what}: no final placement of grain type {g.name!r}")
        rows = np.loadtxt(by_name[g.name], delimiter=",", skiprows=1, ndmin=2)
        grains.append(dataclasses.replace(g, placement=by_name[g.name], count=len(rows), velocity=(0.0,) * dim))
    return grains
