"""Read 2D Gmsh meshes in MSH 2.2 ASCII format (grain and wall meshes, e.g. PeriDEM's) with numpy.

Only what a 2D peridynamic body needs is kept: node coordinates (the z column must be zero) and
the 3-node triangles. Points and lines of the file (Gmsh writes them for embedded points and
boundary curves) are skipped; any other element type is an error, as is a node that no triangle
uses (it would get no volume). :func:`regenerate` meshes a ``.geo`` file again with Gmsh.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perifem.mesh.grain import gmsh_session

__all__ = ["TriMesh", "node_spacing", "read_msh22", "regenerate"]

#: Gmsh element types: number of nodes of those that may appear besides triangles (type 2).
_SKIPPED_TYPES = {15: 1, 1: 2}
_TRIANGLE = 2


@dataclass(frozen=True)
class TriMesh:
    """A planar triangle mesh.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
        Node coordinates (m), in the file's node order.
    triangles : ndarray, shape (m, 3), int64
        Node indices (0-based into ``points``), counter-clockwise.
    """

    points: np.ndarray
    triangles: np.ndarray

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return len(self.points)

    def areas(self) -> np.ndarray:
        """Signed triangle areas (m^2), positive for counter-clockwise triangles."""
        a, b, c = (self.points[self.triangles[:, k]] for k in range(3))
        return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    def area(self) -> float:
        """Total area (m^2)."""
        return float(self.areas().sum())

    def centroid(self) -> np.ndarray:
        """Area centroid (m)."""
        w = self.areas()
        mid = self.points[self.triangles].mean(axis=1)
        return (w[:, None] * mid).sum(axis=0) / w.sum()

    def edge_lengths(self) -> np.ndarray:
        """Lengths (m) of the unique edges."""
        e = np.sort(self.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        e = np.unique(e, axis=0)
        return np.linalg.norm(self.points[e[:, 1]] - self.points[e[:, 0]], axis=1)

    def min_edge(self) -> float:
        """Shortest edge length (m): the mesh size PeriDEM's contact radius factor multiplies."""
        return float(self.edge_lengths().min())


def _sections(text: str, path: Path) -> dict[str, list[str]]:
    """Map ``$Name`` to the lines up to ``$EndName``."""
    out: dict[str, list[str]] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("$") and not line.startswith("$End"):
            name = line[1:]
            try:
                end = lines.index(f"$End{name}", i + 1)
            except ValueError:
                raise ValueError(f"{path}: section ${name} has no $End{name}") from None
            out[name] = lines[i + 1:end]
            i = end
        i += 1
    return out


def read_msh22(path: str | Path) -> TriMesh:
    """Read a 2D MSH 2.2 ASCII mesh.

    Parameters
    ----------
    path : path
        The ``.msh`` file.

    Returns
    -------
    TriMesh
        Nodes in file order; triangles made counter-clockwise.

    Raises
    ------
    ValueError
        Not MSH 2.2 ASCII, a 3D node, an unsupported element type, or a node in no triangle.
    """
    path = Path(path)
    sec = _sections(path.read_text(), path)
    for name in ("MeshFormat", "Nodes", "Elements"):
        if name not in sec:
            raise ValueError(f"{path}: no ${name} section (not a Gmsh mesh file)")
    version, filetype = sec["MeshFormat"][0].split()[:2]
    if not version.startswith("2.") or filetype != "0":
        raise ValueError(f"{path}: MSH format {version} (file type {filetype}); expected 2.2 ASCII")
    n = int(sec["Nodes"][0])
    nodes = np.loadtxt(sec["Nodes"][1:n + 1], ndmin=2)
    if nodes.shape != (n, 4):
        raise ValueError(f"{path}: $Nodes announces {n} nodes, read {nodes.shape[0]}")
    if np.any(nodes[:, 3] != 0.0):
        raise ValueError(f"{path}: nodes with z != 0; only 2D meshes are supported")
    tags = nodes[:, 0].astype(np.int64)
    index = np.full(tags.max() + 1, -1, dtype=np.int64)
    index[tags] = np.arange(n)
    m = int(sec["Elements"][0])
    tris = []
    for line in sec["Elements"][1:m + 1]:
        f = line.split()
        etype, ntags = int(f[1]), int(f[2])
        conn = f[3 + ntags:]
        if etype == _TRIANGLE:
            tris.append(conn)
        elif etype not in _SKIPPED_TYPES or len(conn) != _SKIPPED_TYPES[etype]:
            raise ValueError(f"{path}: element type {etype} is not supported (2D triangle meshes only)")
    if not tris:
        raise ValueError(f"{path}: no triangles")
    tri = index[np.asarray(tris, dtype=np.int64)]
    if np.any(tri < 0):
        raise ValueError(f"{path}: a triangle refers to an undefined node")
    unused = np.setdiff1d(np.arange(n), tri.ravel())
    if unused.size:
        raise ValueError(f"{path}: {unused.size} node(s) belong to no triangle (first: tag {tags[unused[0]]})")
    mesh = TriMesh(nodes[:, 1:3].copy(), tri)
    flip = mesh.areas() < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return TriMesh(mesh.points, tri)


def regenerate(geo: str | Path, out: str | Path) -> Path:
    """Mesh a Gmsh ``.geo`` file in 2D and write it as MSH 2.2 ASCII.

    Parameters
    ----------
    geo : path
        Gmsh geometry script (PeriDEM's, with its characteristic lengths).
    out : path
        The ``.msh`` file to write (its folder is created).

    Returns
    -------
    Path
        ``out``.
    """
    geo, out = Path(geo), Path(out)
    if not geo.is_file():
        raise ValueError(f"{geo}: no such .geo file to regenerate the mesh from")
    out.parent.mkdir(parents=True, exist_ok=True)
    with gmsh_session() as gmsh:
        gmsh.clear()
        try:
            gmsh.open(str(geo))
            gmsh.model.mesh.generate(2)
            gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
            gmsh.option.setNumber("Mesh.Binary", 0)
            gmsh.option.setNumber("Mesh.SaveAll", 1)
            gmsh.write(str(out))
        finally:
            gmsh.clear()
    return out


def node_spacing(points: np.ndarray) -> float:
    """PeriDEM's mesh size of a particle: the smallest distance between two of its nodes (m)
    (``fe::Mesh::computeMeshSize``, ``util::computeMeshSize``)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(points).query(points, k=2)
    return float(d[:, 1].min())
