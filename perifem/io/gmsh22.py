"""Read Gmsh meshes in MSH 2.2 ASCII format (grain and wall meshes, e.g. PeriDEM's) with numpy.

Only what a peridynamic body needs is kept: node coordinates and the simplices of the mesh's
dimension, 3-node triangles of a 2D mesh (z column zero) or 4-node tetrahedra of a 3D one (a file
with any tetrahedron is 3D). Lower-dimensional elements (points, lines and, in 3D, the boundary
triangles Gmsh writes for embedded points, curves and surfaces) are skipped, as PeriDEM's
``rw::reader::MshReader::readMesh`` skips them; any other element type is an error, as is a node
that no simplex uses (it would get no volume). :func:`regenerate` meshes a ``.geo`` file again
with Gmsh.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perifem.mesh.grain import gmsh_session

__all__ = ["SimplexMesh", "node_spacing", "read_msh22", "regenerate", "write_msh22"]

#: Gmsh element types -> number of nodes: point, line, triangle, tetrahedron.
_NODES = {15: 1, 1: 2, 2: 3, 4: 4}
#: Gmsh element type of the simplices of a 2D and a 3D mesh.
_SIMPLEX = {2: 2, 3: 4}


@dataclass(frozen=True)
class SimplexMesh:
    """A triangle mesh in the plane or a tetrahedron mesh in space.

    Attributes
    ----------
    points : ndarray, shape (n, dim)
        Node coordinates (m), in the file's node order.
    cells : ndarray, shape (m, dim + 1), int64
        Node indices (0-based into ``points``), positively oriented (counter-clockwise
        triangles, tetrahedra of positive volume).
    """

    points: np.ndarray
    cells: np.ndarray

    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return self.points.shape[1]

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return len(self.points)

    def measures(self) -> np.ndarray:
        """Signed cell areas (m^2) or volumes (m^3), positive for positively oriented cells."""
        p = self.points[self.cells]
        return np.linalg.det(p[:, 1:, :] - p[:, :1, :]) / math.factorial(self.dim)

    def measure(self) -> float:
        """Total area (m^2) or volume (m^3)."""
        return float(self.measures().sum())

    def centroid(self) -> np.ndarray:
        """Area or volume centroid (m)."""
        w = self.measures()
        mid = self.points[self.cells].mean(axis=1)
        return (w[:, None] * mid).sum(axis=0) / w.sum()

    def edges(self) -> np.ndarray:
        """The unique edges, shape (e, 2), as node index pairs."""
        k = self.cells.shape[1]
        pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
        e = np.sort(self.cells[:, np.array(pairs)].reshape(-1, 2), axis=1)
        return np.unique(e, axis=0)

    def edge_lengths(self) -> np.ndarray:
        """Lengths (m) of the unique edges."""
        e = self.edges()
        return np.linalg.norm(self.points[e[:, 1]] - self.points[e[:, 0]], axis=1)

    def min_edge(self) -> float:
        """Shortest edge length (m)."""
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


def read_msh22(path: str | Path) -> SimplexMesh:
    """Read a 2D (triangles) or 3D (tetrahedra) MSH 2.2 ASCII mesh.

    Parameters
    ----------
    path : path
        The ``.msh`` file.

    Returns
    -------
    SimplexMesh
        Nodes in file order; cells positively oriented. A file with a tetrahedron is a 3D mesh
        (its triangles are boundary faces, skipped); otherwise a 2D one, whose nodes need z = 0.

    Raises
    ------
    ValueError
        Not MSH 2.2 ASCII, a 2D mesh with z != 0, an unsupported element type, no simplex, or a
        node in no simplex.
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
    tags = nodes[:, 0].astype(np.int64)
    index = np.full(tags.max() + 1, -1, dtype=np.int64)
    index[tags] = np.arange(n)
    m = int(sec["Elements"][0])
    cells: dict[int, list[list[str]]] = {2: [], 4: []}
    for line in sec["Elements"][1:m + 1]:
        f = line.split()
        etype, ntags = int(f[1]), int(f[2])
        conn = f[3 + ntags:]
        if etype not in _NODES or len(conn) != _NODES[etype]:
            raise ValueError(f"{path}: element type {etype} is not supported (triangle or tetrahedron meshes only)")
        if etype in cells:
            cells[etype].append(conn)
    dim = 3 if cells[4] else 2
    if dim == 2 and not cells[2]:
        raise ValueError(f"{path}: no triangles or tetrahedra")
    if dim == 2 and np.any(nodes[:, 3] != 0.0):
        raise ValueError(f"{path}: a triangle mesh with nodes at z != 0 (a 3D mesh needs tetrahedra)")
    conn = index[np.asarray(cells[_SIMPLEX[dim]], dtype=np.int64)]
    if np.any(conn < 0):
        raise ValueError(f"{path}: a cell refers to an undefined node")
    unused = np.setdiff1d(np.arange(n), conn.ravel())
    if unused.size:
        what = "triangle" if dim == 2 else "tetrahedron"
        raise ValueError(f"{path}: {unused.size} node(s) belong to no {what} (first: tag {tags[unused[0]]})")
    mesh = SimplexMesh(nodes[:, 1:1 + dim].copy(), conn)
    flip = mesh.measures() < 0
    conn[flip] = conn[flip][:, [1, 0] + list(range(2, dim + 1))]
    return SimplexMesh(mesh.points, conn)


def write_msh22(mesh: SimplexMesh, path: str | Path) -> Path:
    """Write ``mesh`` as MSH 2.2 ASCII: its nodes (tags from 1, file order) and its cells
    (triangles or tetrahedra, physical and elementary tag 1), which :func:`read_msh22` reads back."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    xyz = np.zeros((mesh.n_nodes, 3))
    xyz[:, :mesh.dim] = mesh.points
    nodes = [f"{i + 1} {x!r} {y!r} {z!r}" for i, (x, y, z) in enumerate(xyz.tolist())]
    etype = _SIMPLEX[mesh.dim]
    cells = [f"{i + 1} {etype} 2 1 1 " + " ".join(str(c + 1) for c in row) for i, row in enumerate(mesh.cells.tolist())]
    path.write_text("\n".join(["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$Nodes", str(mesh.n_nodes), *nodes,
                               "$EndNodes", "$Elements", str(len(cells)), *cells, "$EndElements"]) + "\n")
    return path


def regenerate(geo: str | Path, out: str | Path, dim: int = 2) -> Path:
    """Mesh a Gmsh ``.geo`` file in ``dim`` dimensions and write it as MSH 2.2 ASCII.

    Parameters
    ----------
    geo : path
        Gmsh geometry script (PeriDEM's, with its characteristic lengths).
    out : path
        The ``.msh`` file to write (its folder is created).
    dim : {2, 3}
        Mesh dimension. A 2D mesh is written whole; a 3D one as Gmsh's command line writes it
        by default (what PeriDEM's set-up runs): the elements of the physical groups and their
        nodes only, so that a geometry point outside every tetrahedron is not a node.

    Returns
    -------
    Path
        ``out``.
    """
    geo, out = Path(geo), Path(out)
    if dim not in (2, 3):
        raise ValueError(f"regenerate: dim = {dim} must be 2 or 3")
    if not geo.is_file():
        raise ValueError(f"{geo}: no such .geo file to regenerate the mesh from")
    out.parent.mkdir(parents=True, exist_ok=True)
    with gmsh_session() as gmsh:
        gmsh.clear()
        try:
            gmsh.open(str(geo))
            gmsh.model.mesh.generate(dim)
            gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
            gmsh.option.setNumber("Mesh.Binary", 0)
            gmsh.option.setNumber("Mesh.SaveAll", 1 if dim == 2 else 0)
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
