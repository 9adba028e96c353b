"""Gmsh meshes of one reference grain per shape.

A grain type (family, parameters, physical ``size``) is meshed once with Gmsh at a uniform
target mesh size ``h``; every grain of a scene is a rigid copy of it (:mod:`.assembly`). Curved
2D families are built with exact circular arcs (:func:`perifem.shapes.planar.occ_surface`) so
that mesh areas converge to the exact ones at O(h^2); polygonal families are exact.

The result is a :class:`ReferenceMesh` of plain arrays (points, simplex cells), independent of
Gmsh's global state, from which the DOLFINx meshes are made.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from perifem.shapes import get_family

GRAIN_TAG = 1
BOUNDARY_TAG = 2


@dataclass
class ReferenceMesh:
    """Simplex mesh of one grain at its physical size, in its own (reference) frame.

    Attributes
    ----------
    family : str
        Shape family name.
    params : dict
        Checked shape parameters.
    size : float
        Scale factor from the nominal shape (unit outer radius) to metres.
    h : float
        Target mesh size (m).
    points : ndarray, shape (m, dim)
        Node coordinates (m).
    cells : ndarray, shape (c, dim + 1)
        Simplices (triangles in 2D, tetrahedra in 3D) as indices into ``points``.
    exact_measure : float
        Area (m^2) or volume (m^3) of the ideal shape at this size.
    """

    family: str
    params: dict
    size: float
    h: float
    points: np.ndarray
    cells: np.ndarray
    exact_measure: float
    meta: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return self.points.shape[1]

    def cell_measures(self) -> np.ndarray:
        """Area/volume of each simplex (m^dim)."""
        p = self.points[self.cells]
        edges = p[:, 1:, :] - p[:, :1, :]
        return np.abs(np.linalg.det(edges)) / math.factorial(self.dim)

    def measure(self) -> float:
        """Total mesh area/volume (m^dim)."""
        return float(self.cell_measures().sum())

    def measure_error(self) -> float:
        """Relative error of the mesh measure against the exact measure of the ideal shape."""
        return (self.measure() - self.exact_measure) / self.exact_measure


def mesh_size_from_horizon(horizon: float, factor: float) -> float:
    """Mesh size h = horizon / factor (m); both must be > 0."""
    if not horizon > 0:
        raise ValueError(f"horizon = {horizon:g} must be > 0 (m)")
    if not factor > 0:
        raise ValueError(f"horizon factor = {factor:g} must be > 0")
    return horizon / factor


_SESSION_DEPTH = [0]


@contextlib.contextmanager
def gmsh_session(verbose: bool = False) -> Iterator[Any]:
    """Initialise Gmsh for the duration of a block (nested blocks reuse the open session).

    Gmsh 4.8 resets the SIGINT handler on initialisation; the previous handler is restored so
    that checkpoint-on-interrupt keeps working.
    """
    import signal

    import gmsh

    if _SESSION_DEPTH[0] == 0:
        handler = signal.getsignal(signal.SIGINT)
        gmsh.initialize()
        signal.signal(signal.SIGINT, handler)
    _SESSION_DEPTH[0] += 1
    gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
    try:
        yield gmsh
    finally:
        _SESSION_DEPTH[0] -= 1
        if _SESSION_DEPTH[0] == 0:
            gmsh.finalize()


def build_grain_model(family: str, params: Mapping[str, Any] | None, size: float, h: float,
                      name: str = "grain") -> dict:
    """Build and mesh one grain in the current Gmsh session (a new model named ``name``).

    Returns the checked parameters. The grain's surface/volume carries the physical tag
    :data:`GRAIN_TAG`, its boundary :data:`BOUNDARY_TAG`.
    """
    import gmsh

    fam = get_family(family)
    checked = fam.resolve(params)
    _check_sizes(size, h)
    gmsh.model.add(name)
    if fam.dim == 2:
        from perifem.shapes.planar import occ_surface

        entities = occ_surface(family, checked)
    else:
        entities = fam.build(**checked)
    gmsh.model.occ.dilate(entities, 0, 0, 0, size, size, size)
    gmsh.model.occ.synchronize()
    _tag_and_mesh(fam.dim, h)
    return checked


def _check_sizes(size: float, h: float) -> None:
    if not size > 0:
        raise ValueError(f"size = {size:g} must be > 0 (m)")
    if not h > 0:
        raise ValueError(f"mesh size h = {h:g} must be > 0 (m)")
    if h > size:
        raise ValueError(f"mesh size h = {h:g} m must be <= the grain size {size:g} m")


def _tag_and_mesh(dim: int, h: float) -> None:
    """Tag the current model's grain (:data:`GRAIN_TAG`) and boundary (:data:`BOUNDARY_TAG`); mesh it at ``h``."""
    import gmsh

    tags = [t for d, t in gmsh.model.getEntities(dim)]
    gmsh.model.addPhysicalGroup(dim, tags, GRAIN_TAG)
    bnd = gmsh.model.getBoundary([(dim, t) for t in tags], oriented=False)
    gmsh.model.addPhysicalGroup(dim - 1, sorted({abs(t) for _, t in bnd}), BOUNDARY_TAG)
    gmsh.option.setNumber("Mesh.MeshSizeMin", h)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
    gmsh.model.mesh.generate(dim)


def _extract(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and simplices of the current Gmsh model (only nodes used by the cells, renumbered)."""
    import gmsh

    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)[:, :dim]
    cell_type = 2 if dim == 2 else 4
    conn = []
    for _, ent in gmsh.model.getEntities(dim):
        etypes, _, enodes = gmsh.model.mesh.getElements(dim, ent)
        for et, en in zip(etypes, enodes):
            if et != cell_type:
                raise ValueError(f"unexpected Gmsh element type {et} in a {dim}D grain mesh")
            conn.append(np.asarray(en, dtype=np.int64).reshape(-1, dim + 1))
    cells_tags = np.vstack(conn)
    index_of = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index_of[tags] = np.arange(len(tags))
    cells = index_of[cells_tags]
    used = np.unique(cells)
    renumber = np.full(len(tags), -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    return np.ascontiguousarray(coords[used]), renumber[cells]


def mesh_grain(family: str, params: Mapping[str, Any] | None = None, *, size: float = 1.0,
               h: float | None = None, horizon: float | None = None, factor: float | None = None,
               msh_path: str | Path | None = None) -> ReferenceMesh:
    """Mesh one reference grain with Gmsh.

    Parameters
    ----------
    family : str
        Shape family (see ``perifem shapes``).
    params : mapping, optional
        Shape parameters (defaults otherwise); checked against their ranges.
    size : float
        Physical scale (m): the nominal shape (unit outer radius) is multiplied by it.
    h : float, optional
        Target mesh size (m). Give either ``h`` or both ``horizon`` and ``factor`` (h = horizon/factor).
    horizon, factor : float, optional
        Peridynamic horizon (m) and the horizon-to-mesh-size ratio.
    msh_path : path, optional
        Also write the Gmsh mesh (format 4.1) there.

    Returns
    -------
    ReferenceMesh
    """
    if h is None:
        if horizon is None or factor is None:
            raise ValueError("give the mesh size h, or both horizon and factor")
        h = mesh_size_from_horizon(horizon, factor)
    elif horizon is not None or factor is not None:
        raise ValueError("give either h or horizon/factor, not both")
    fam = get_family(family)
    with gmsh_session() as gmsh:
        checked = build_grain_model(family, params, size, h)
        points, cells = _extract(fam.dim)
        if msh_path is not None:
            Path(msh_path).parent.mkdir(parents=True, exist_ok=True)
            gmsh.write(str(msh_path))
        gmsh.model.remove()
    exact = fam.measure(**checked) * size**fam.dim
    return ReferenceMesh(family, checked, float(size), float(h), points, cells, exact)


FEATURE_ANGLE = math.radians(40.0)
"""A 3D surface from a file is split into patches at edges whose dihedral angle exceeds this (Gmsh
``classifySurfaces``); each patch is remeshed at the grain's mesh size."""


def _surface_volume(points: np.ndarray, triangles: np.ndarray, components: np.ndarray) -> None:
    """A Gmsh volume bounded by a closed triangle surface (outer boundary component 0, cavities 1..).

    The triangles become one discrete surface per component; ``classifySurfaces`` splits them at
    sharp edges (:data:`FEATURE_ANGLE`) into patches that ``createGeometry`` reparametrizes, so
    that meshing at ``h`` remeshes the surface (its new nodes lie on the given triangles).
    """
    import gmsh

    base = 1
    for k in range(int(components.max()) + 1):
        tri = triangles[components == k]
        used = np.unique(tri)
        tag = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, tag, base + used, points[used].ravel())
        gmsh.model.mesh.addElementsByType(tag, 2, [], (base + tri).ravel())
    gmsh.model.mesh.classifySurfaces(FEATURE_ANGLE, True, True, math.pi)
    gmsh.model.mesh.createGeometry()
    gmsh.model.geo.synchronize()
    shells = _shells([t for _, t in gmsh.model.getEntities(2)])
    shells.sort(key=lambda faces: -_bbox_volume(faces))  # the outer boundary first
    loops = [gmsh.model.geo.addSurfaceLoop(faces) for faces in shells]
    gmsh.model.geo.addVolume(loops)
    gmsh.model.geo.synchronize()


def _shells(faces: list[int]) -> list[list[int]]:
    """Group surface patches into closed shells (patches sharing a curve are in one shell)."""
    import gmsh

    owner = {f: f for f in faces}

    def root(f: int) -> int:
        while owner[f] != f:
            f = owner[f]
        return f

    by_curve: dict[int, int] = {}
    for f in faces:
        for c in gmsh.model.getBoundary([(2, f)], oriented=False):
            other = by_curve.setdefault(abs(c[1]), f)
            owner[root(f)] = root(other)
    groups: dict[int, list[int]] = {}
    for f in faces:
        groups.setdefault(root(f), []).append(f)
    return list(groups.values())


def _bbox_volume(faces: list[int]) -> float:
    import gmsh

    box = np.array([gmsh.model.getBoundingBox(2, f) for f in faces])
    return float(np.prod(box[:, 3:].max(axis=0) - box[:, :3].min(axis=0)))


def mesh_shape(shape: Any, *, size: float, h: float, msh_path: str | Path | None = None) -> ReferenceMesh:
    """Mesh one grain of the user's own shape (:mod:`perifem.shapes.user`) with Gmsh.

    Parameters
    ----------
    shape : UserPolygon or UserSurface
        The nominal shape (centroid at the origin, outer radius 1).
    size : float
        Physical outer radius (m): the nominal shape is multiplied by it.
    h : float
        Target mesh size (m).
    msh_path : path, optional
        Also write the Gmsh mesh (format 4.1) there.

    Returns
    -------
    ReferenceMesh
        ``family`` is ``"file:<name>"``; ``exact_measure`` is the area/volume of the polygon or
        polyhedron at this size (a 2D mesh matches it to round-off; a 3D one up to the chords
        of the remeshed curved patches).
    """
    import gmsh

    _check_sizes(size, h)
    with gmsh_session():
        gmsh.model.add("grain")
        if shape.dim == 2:
            from perifem.shapes.planar import occ_polygon

            entities = occ_polygon(shape.polygon)
            gmsh.model.occ.dilate(entities, 0, 0, 0, size, size, size)
            gmsh.model.occ.synchronize()
        else:
            _surface_volume(shape.points * size, shape.triangles, shape.components)
        _tag_and_mesh(shape.dim, h)
        points, cells = _extract(shape.dim)
        if msh_path is not None:
            Path(msh_path).parent.mkdir(parents=True, exist_ok=True)
            gmsh.write(str(msh_path))
        gmsh.model.remove()
    return ReferenceMesh(f"file:{shape.source.name}", {}, float(size), float(h), points, cells,
                         shape.measure * size**shape.dim, {"shape_file": str(shape.source)})
