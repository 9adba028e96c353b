"""3D packings of a scene's ``count`` grain types around the grains already placed.

Each grain type is packed in turn by the scene's ``[packing] method`` (random sequential
addition, :mod:`.random_3d`; jittered face-centred cubic lattice or its compaction,
:mod:`.lattice_3d`), keeping ``gap`` to the grains placed from CSVs, to meshed bodies and to the
types packed before it. :func:`intersecting_pairs` finds placed grains that interpenetrate.
"""
from __future__ import annotations

from typing import Any

from scipy.spatial import cKDTree

from perifem.mesh.assembly import RigidTransform
from perifem.mesh.surface_3d import Placed, Solid
from perifem.packing.lattice_3d import lattice_packing_3d
from perifem.packing.random_3d import random_packing_3d


def pack_3d(scene: Any, refs: list, random_types: list[int], references: list, grain_ref: list[int],
            transforms: list[RigidTransform], gap: float) -> list[tuple[int, RigidTransform]]:
    """Placements (grain type, transform) of the ``count`` grains of ``random_types``.

    Parameters
    ----------
    scene : Scene
        The validated 3D scene (its ``[packing]`` and ``grains``).
    refs : list of ReferenceMesh
        Reference mesh of each grain type (tetrahedra, m).
    random_types : list of int
        The grain types to pack, in order.
    references, grain_ref, transforms
        The grains already placed: reference meshes, reference index of each grain, its pose.
    gap : float
        Smallest distance between grains and to the container (m), e.g. the contact radius.
    """
    solids: dict[int, Solid] = {}

    def solid(ref: Any) -> Solid:
        return solids.setdefault(id(ref), Solid.from_mesh(ref.points, ref.cells))

    obstacles = [Placed(solid(references[k]), tr.rotation, tr.translation) for k, tr in zip(grain_ref, transforms)]
    pk = scene.packing
    out: list[tuple[int, RigidTransform]] = []
    for n, t in enumerate(random_types):
        grain, count, seed = solid(refs[t]), scene.grains[t].count, pk.seed + 7919 * n
        if pk.method == "random":
            packing = random_packing_3d(grain, count, pk.container, seed=seed, gap=gap, obstacles=obstacles,
                                        packing_fraction=pk.packing_fraction if len(random_types) == 1 else None,
                                        height=pk.height)
        else:
            packing = lattice_packing_3d(grain, count, pk.container, seed=seed, gap=gap, layout="fcc",
                                         compact=pk.method == "compact", obstacles=obstacles)
        out += [(t, RigidTransform(r, p)) for r, p in zip(packing.rotations, packing.positions)]
        obstacles += packing.placed(grain)
    return out


def intersecting_pairs(references: list, grain_ref: list[int], transforms: list[RigidTransform],
                       depth: float) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of placed 3D grains of which one has a boundary node inside the other
    deeper than ``depth`` (m).

    With node-to-node contact of radius Rc, a node that lies less than Rc inside another grain is
    still within Rc of that grain's nodes (they lie on its surface) and is pushed out; a settled
    packing has such nodes. A node deeper than Rc is in no contact: an overlap.
    """
    solids: dict[int, Solid] = {}
    placed = [Placed(solids.setdefault(k, Solid.from_mesh(references[k].points, references[k].cells)),
                     tr.rotation, tr.translation) for k, tr in zip(grain_ref, transforms)]
    if len(placed) < 2:
        return []

    def deep(a: Placed, b: Placed) -> bool:
        inside = a.surface[b.contains(a.surface)]
        return bool(len(inside)) and bool((b.surface_distance(inside, depth) >= depth).any())

    near = sorted(cKDTree([g.centre for g in placed]).query_pairs(2 * max(g.radius for g in placed)))
    return [(i, j) for i, j in near if deep(placed[i], placed[j]) or deep(placed[j], placed[i])]
