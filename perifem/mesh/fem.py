"""DOLFINx side of the grain meshes: P1 spaces, nodal volumes, node clouds, XDMF.

Nodal volumes are the lumped P1 mass, V_i = integral of the hat function phi_i, assembled with
:func:`dolfinx.fem.petsc.assemble_vector` and summed over the ranks sharing a node. They add up
to the mesh area/volume exactly, and a node cloud built here uses the P1 dof numbering, so model
vectors and DOLFINx Functions share one layout.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.mesh.grain import ReferenceMesh
from perifem.mesh.nodes import NodeCloud


def scalar_space(msh):
    """The continuous P1 space on ``msh``."""
    from dolfinx import fem

    return fem.FunctionSpace(msh, ("CG", 1))


def nodal_volumes(space) -> np.ndarray:
    """Lumped P1 mass of the owned dofs: V_i = integral of phi_i (m^dim)."""
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc
    from petsc4py import PETSc

    v = ufl.TestFunction(space)
    vec = petsc.assemble_vector(fem.form(v * ufl.dx))
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    values = vec.array.copy()
    vec.destroy()
    return values


def dof_grain(space, cell_grain) -> np.ndarray:
    """Grain index of every local dof (owned and ghost), from the per-cell grain tags."""
    msh = space.mesh
    tdim = msh.topology.dim
    n_cells = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
    grain_of_cell = np.full(n_cells, -1, dtype=np.int64)
    grain_of_cell[cell_grain.indices] = cell_grain.values
    cell_dofs = space.dofmap.list.array.reshape(n_cells, -1)
    imap = space.dofmap.index_map
    out = np.full(imap.size_local + imap.num_ghosts, -1, dtype=np.int64)
    out[cell_dofs.ravel()] = np.repeat(grain_of_cell, cell_dofs.shape[1])
    return out


def boundary_dofs(space) -> np.ndarray:
    """Boolean mask over local dofs: on an exterior facet (a grain's surface)."""
    from dolfinx import fem, mesh as dmesh

    msh = space.mesh
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    facets = dmesh.exterior_facet_indices(msh.topology)
    dofs = fem.locate_dofs_topological(space, tdim - 1, facets)
    imap = space.dofmap.index_map
    mask = np.zeros(imap.size_local + imap.num_ghosts, dtype=bool)
    mask[dofs] = True
    return mask


def node_cloud(space, cell_grain=None) -> NodeCloud:
    """The owned P1 nodes of ``space`` as a :class:`NodeCloud` (dof numbering, nodal volumes, grains)."""
    imap = space.dofmap.index_map
    n = imap.size_local
    gdim = space.mesh.geometry.dim
    x = space.tabulate_dof_coordinates()[:n, :gdim]
    grain = dof_grain(space, cell_grain)[:n] if cell_grain is not None else np.zeros(n, dtype=np.int64)
    return NodeCloud(space.mesh.comm, x, nodal_volumes(space), grain, imap.local_range[0],
                     imap.size_global, boundary_dofs(space)[:n], owner=space.mesh)


def reference_to_dolfinx(ref: ReferenceMesh, comm: MPI.Comm, root: int = 0):
    """Distribute one reference grain mesh over ``comm`` (DOLFINx's default partitioner).

    Returns
    -------
    dolfinx.mesh.Mesh
    """
    import ufl
    from dolfinx import mesh as dmesh

    dim = ref.dim
    cell = "triangle" if dim == 2 else "tetrahedron"
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", cell, 1))
    if comm.rank == root:
        cells, x = ref.cells, ref.points
    else:
        cells, x = np.empty((0, dim + 1), dtype=np.int64), np.empty((0, dim))
    return dmesh.create_mesh(comm, cells, x, domain)


def global_measure(space) -> float:
    """Sum of the nodal volumes over all ranks (m^dim)."""
    return space.mesh.comm.allreduce(float(nodal_volumes(space).sum()), op=MPI.SUM)


def write_xdmf(path: str | Path, msh, cell_tags=None, functions=()) -> Path:
    """Write a mesh (and optional cell tags and P1 functions) to XDMF, in parallel."""
    from dolfinx import io

    path = Path(path)
    if msh.comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
    msh.comm.barrier()
    with io.XDMFFile(msh.comm, str(path), "w") as xdmf:
        xdmf.write_mesh(msh)
        if cell_tags is not None:
            xdmf.write_meshtags(cell_tags)
        for f in functions:
            xdmf.write_function(f)
    return path
