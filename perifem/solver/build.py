"""From a validated scene to the grains of a run: reference meshes, placements, one distributed mesh.

Each grain type is meshed once (Gmsh, from its family or its ``shape_file``, or read from its ``mesh_file``); a grain is a rigid copy of
its type's reference mesh, placed from the type's placement CSV or by the seeded random packing
of :mod:`perifem.packing`. A CSV ``size`` column scales a copy: copies of one type at different
sizes get one reference mesh per distinct size. All copies go into one DOLFINx mesh distributed
grain-aware over the ranks (:mod:`perifem.mesh.assembly`), whose owned P1 nodes form the
:class:`~perifem.mesh.nodes.NodeCloud` every model works on.
"""
from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from mpi4py import MPI

from perifem.io.gmsh22 import read_msh22
from perifem.mesh.assembly import RigidTransform, distribute, stack_grains
from perifem.mesh.fem import node_cloud, scalar_space
from perifem.mesh.grain import ReferenceMesh, mesh_grain, mesh_shape
from perifem.mesh.nodes import NodeCloud
from perifem.mesh.rotations import quaternion_to_matrix
from perifem.packing.lattice_2d import lattice_packing
from perifem.packing.random_2d import deposition_packing, random_packing
from perifem.packing.placed_3d import intersecting_pairs, pack_3d
from perifem.shapes.user import read_shape
from perifem.solver.bodies import is_body
from perifem.solver.collective import on_root


@dataclass
class GrainSystem:
    """The grains of a scene on this rank.

    Attributes
    ----------
    references : list of ReferenceMesh
        One reference mesh per (grain type, size).
    reference_type : ndarray, shape (n_refs,)
        Scene grain-type index of each reference mesh.
    grain_ref : ndarray, shape (n_grains,)
        Reference-mesh index of each grain (global grain numbering).
    transforms : list of RigidTransform
        Placement of each grain.
    mesh, cell_tags
        The distributed DOLFINx mesh and its per-cell grain tags.
    cloud : NodeCloud
        Owned nodes (P1 dof order).
    node_type : ndarray, shape (n_owned,)
        Scene grain-type index of each owned node.
    """

    references: list[ReferenceMesh]
    reference_type: np.ndarray
    grain_ref: np.ndarray
    transforms: list[RigidTransform]
    mesh: Any
    cell_tags: Any
    cloud: NodeCloud

    @property
    def grain_type(self) -> np.ndarray:
        """Scene grain-type index of each grain."""
        return self.reference_type[self.grain_ref]

    @property
    def node_type(self) -> np.ndarray:
        """Scene grain-type index of each owned node."""
        return self.grain_type[self.cloud.grain]

    @property
    def n_grains(self) -> int:
        """Number of grains."""
        return len(self.grain_ref)


def read_placement(path: Path, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of a placement CSV: positions (n, dim) m, rotations (n, dim, dim), sizes (n,) or NaN."""
    with open(path, newline="") as f:
        rows = [{(k or "").strip(): (v or "").strip() for k, v in r.items()} for r in csv.DictReader(f)]
    pos = np.array([[float(r[c]) for c in ("x", "y", "z")[:dim]] for r in rows]).reshape(-1, dim)
    if dim == 2:
        rot = np.array([RigidTransform.planar(float(r["theta"]), (0, 0)).rotation for r in rows])
    else:
        q = np.array([[float(r[c]) for c in ("qw", "qx", "qy", "qz")] for r in rows])
        rot = quaternion_to_matrix(q)
    size = np.array([float(r["size"]) if r.get("size") not in (None, "") else math.nan for r in rows])
    return pos, rot.reshape(-1, dim, dim), size


def reference_mesh(grain: Any) -> ReferenceMesh:
    """Mesh one grain type of a scene (serial: call on one rank)."""
    if grain.mesh_file is not None:
        mesh = read_msh22(grain.mesh_file)
        ref = ReferenceMesh(grain.family, dict(grain.params), grain.size, grain.mesh_size,
                            mesh.points, mesh.cells, float("nan"), {"mesh_file": str(grain.mesh_file)})
        ref.exact_measure = ref.measure()
        return ref
    if grain.shape_file is not None:
        return mesh_shape(read_shape(grain.shape_file), size=grain.size, h=grain.mesh_size)
    return mesh_grain(grain.family, dict(grain.params), size=grain.size, h=grain.mesh_size)


def scaled(ref: ReferenceMesh, size: float) -> ReferenceMesh:
    """The reference mesh of a grain of the same shape at another ``size`` (m)."""
    k = size / ref.size
    return dataclasses.replace(ref, size=size, h=ref.h * k, points=ref.points * k,
                               exact_measure=ref.exact_measure * k**ref.dim)


def _outline(ref: ReferenceMesh) -> shapely.Geometry:
    """The 2D outline of a reference mesh (union of its triangles)."""
    return shapely.union_all(shapely.polygons(ref.points[ref.cells]))


def place_grains(scene: Any, refs: list[ReferenceMesh]
                 ) -> tuple[list[int], list[RigidTransform], list[ReferenceMesh], list[int]]:
    """Placements of every grain (serial).

    Returns (grain_ref, transforms, references, reference_type): types with a placement CSV and
    meshed bodies (:mod:`perifem.solver.bodies`, at the identity) are placed first; random types
    are packed after them, avoiding the grains already placed.
    """
    dim = scene.packing.dim
    references, reference_type, key_of = [], [], {}
    grain_ref: list[int] = []
    transforms: list[RigidTransform] = []

    def ref_index(t: int, size: float) -> int:
        key = (t, round(size, 15))
        if key not in key_of:
            key_of[key] = len(references)
            references.append(scaled(refs[t], size) if size != refs[t].size else refs[t])
            reference_type.append(t)
        return key_of[key]

    for t, g in enumerate(scene.grains):
        if is_body(g):  # a meshed wall, where its mesh lies
            grain_ref.append(ref_index(t, g.size))
            transforms.append(RigidTransform(np.eye(dim), np.zeros(dim)))
        if g.placement is None:
            continue
        pos, rot, sizes = read_placement(g.placement, dim)
        for p, r, s in zip(pos, rot, sizes):
            grain_ref.append(ref_index(t, g.size if math.isnan(s) else s))
            transforms.append(RigidTransform(r, p))
    depth = max((_contact_radius(scene, g) for g in scene.grains), default=0.0)
    check_no_overlap(references, reference_type, grain_ref, transforms, depth)
    random_types = [t for t, g in enumerate(scene.grains) if g.placement is None and not is_body(g)]
    if random_types:
        if dim == 3:
            gap = max(_contact_radius(scene, scene.grains[t]) for t in random_types)
            for t, tr in pack_3d(scene, refs, random_types, references, grain_ref, transforms, gap):
                grain_ref.append(ref_index(t, scene.grains[t].size))
                transforms.append(tr)
            return grain_ref, transforms, references, reference_type
        obstacles = [shapely.affinity.affine_transform(_outline(references[k]),
                                                       [*tr.rotation.ravel(), *tr.translation])
                     for k, tr in zip(grain_ref, transforms)]
        pk = scene.packing
        gap = max(_contact_radius(scene, scene.grains[t]) for t in random_types)
        for n, t in enumerate(random_types):
            g = scene.grains[t]
            if pk.method == "random":
                packing = random_packing(_outline(refs[t]), g.count, pk.container, seed=pk.seed + 7919 * n,
                                         packing_fraction=pk.packing_fraction if len(random_types) == 1 else None,
                                         height=pk.height, gap=gap, obstacles=obstacles)
            elif pk.method == "deposition":
                packing = deposition_packing(_outline(refs[t]), g.count, pk.container, seed=pk.seed + 7919 * n,
                                             packing_fraction=pk.packing_fraction, gap=gap, obstacles=obstacles)
            else:
                packing = lattice_packing(_outline(refs[t]), g.count, pk.container, seed=pk.seed + 7919 * n,
                                          gap=gap, layout="hexagonal", compact=pk.method == "compact",
                                          obstacles=obstacles)
            for a, z in zip(packing.angles, packing.positions):
                grain_ref.append(ref_index(t, g.size))
                transforms.append(RigidTransform.planar(float(a), z))
            obstacles += list(packing.polygons(_outline(refs[t])))
    return grain_ref, transforms, references, reference_type


def check_no_overlap(references: list[ReferenceMesh], reference_type: list[int], grain_ref: list[int],
                     transforms: list[RigidTransform], depth: float = 0.0) -> None:
    """Refuse placed grains that overlap (2D: an intersection of positive area; 3D: a boundary node
    of one more than ``depth`` (m, the contact radius) inside the other's mesh), naming the CSVs.

    Raises
    ------
    ValueError
        ``grains[i].placement``: the first overlapping pair, by row, with the overlap area.
    """
    if not grain_ref:
        return
    if references[0].dim == 3:
        pairs = intersecting_pairs(references, grain_ref, transforms, depth)
        if pairs:
            _refuse_overlap(reference_type, grain_ref, *pairs[0], f"a boundary node of one lies more than {depth:.3g} m "
                            f"inside the other; {len(pairs)} such pair(s)")
        return
    outlines = [_outline(r) for r in references]
    placed = np.array([shapely.affinity.affine_transform(outlines[k], [*tr.rotation.ravel(), *tr.translation])
                       for k, tr in zip(grain_ref, transforms)])
    a, b = shapely.STRtree(placed).query(placed, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    if not len(a):
        return
    area = shapely.area(shapely.intersection(placed[a], placed[b]))
    tol = 1e-9 * min(shapely.area(placed))
    bad = np.flatnonzero(area > tol)
    if not len(bad):
        return
    _refuse_overlap(reference_type, grain_ref, int(a[bad[0]]), int(b[bad[0]]),
                    f"area {area[bad[0]]:.3g} m^2 > 0; {len(bad)} overlapping pair(s)")


def _refuse_overlap(reference_type: list[int], grain_ref: list[int], i: int, j: int, how: str) -> None:
    types = [int(reference_type[k]) for k in grain_ref]
    rows = _rows_by_type(types)
    raise ValueError(f"grains[{types[i]}].placement row {rows[i] + 1} and grains[{types[j]}].placement row "
                     f"{rows[j] + 1} overlap ({how} in all): initial grains must not overlap")


def _rows_by_type(types: list[int]) -> list[int]:
    seen: dict[int, int] = {}
    rows = []
    for t in types:
        rows.append(seen.get(t, 0))
        seen[t] = rows[-1] + 1
    return rows


def _contact_radius(scene: Any, grain: Any) -> float:
    """Contact radius (m) of a grain type with itself, from the scene's contact law."""
    law = scene.contact.law(grain.name, grain.name)
    return law.contact_radius if law.contact_radius is not None else law.contact_radius_factor * grain.mesh_size


def _cut_axes(gravity) -> list[int] | None:
    """Axes the rank cuts may be normal to: those across gravity (grains fall along their cut), or all."""
    g = np.asarray(gravity, dtype=float)
    across = [k for k in range(len(g)) if g[k] == 0.0]
    return across if np.any(g != 0.0) and across else None


def build_grains(scene: Any, comm: MPI.Comm = MPI.COMM_WORLD) -> GrainSystem:
    """Mesh, place and distribute the grains of ``scene`` (collective).

    Gmsh and the packing run on rank 0; the result is broadcast, then the DOLFINx mesh is
    distributed whole grains per rank, neighbouring grains on one rank, the cuts between ranks
    along gravity.
    """
    grain_ref, transforms, references, reference_type = on_root(
        comm, lambda: place_grains(scene, [reference_mesh(g) for g in scene.grains]))
    asm = stack_grains(references, grain_ref, transforms) if comm.rank == 0 else None
    msh, tags = distribute(asm, comm, cut_axes=_cut_axes(scene.loads.gravity))
    cloud = node_cloud(scalar_space(msh), tags)
    return GrainSystem(references, np.asarray(reference_type, dtype=np.int64),
                       np.asarray(grain_ref, dtype=np.int64), transforms, msh, tags, cloud)
