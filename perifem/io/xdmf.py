"""XDMF time series of nodal fields for ParaView, written in parallel through DOLFINx.

The particle models keep their state as arrays over the owned nodes of a
:class:`~perifem.mesh.nodes.NodeCloud` made by :func:`perifem.mesh.fem.node_cloud`, i.e. in the
P1 dof order of the DOLFINx mesh. :class:`FieldSeries` copies such arrays into DOLFINx P1
Functions (vector fields with block size = dim) and appends them to one XDMF file per run, with
the simulated time as the XDMF time value. In ParaView, "Warp By Vector" with the displacement
shows the deformed grains.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np


class FieldSeries:
    """An XDMF file holding the mesh once and nodal fields at many times.

    Parameters
    ----------
    path : path
        The ``.xdmf`` file (its ``.h5`` companion is written beside it).
    msh : dolfinx.mesh.Mesh
        The mesh whose P1 dofs the arrays follow.
    vector_fields, scalar_fields : sequence of str
        Names of the fields written at every call of :meth:`write`.
    cell_tags : dolfinx MeshTags, optional
        Written once with the mesh (e.g. the grain tags).
    """

    def __init__(self, path: str | Path, msh, vector_fields=("displacement", "velocity"),
                 scalar_fields=("damage", "grain"), cell_tags=None) -> None:
        from dolfinx import fem, io

        self.path = Path(path)
        if msh.comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        msh.comm.barrier()
        vspace = fem.VectorFunctionSpace(msh, ("CG", 1))
        sspace = fem.FunctionSpace(msh, ("CG", 1))
        self.functions = {name: fem.Function(vspace, name=name) for name in vector_fields}
        self.functions.update({name: fem.Function(sspace, name=name) for name in scalar_fields})
        self.n_owned = sspace.dofmap.index_map.size_local
        self._file = io.XDMFFile(msh.comm, str(self.path), "w")
        self._file.write_mesh(msh)
        if cell_tags is not None:
            self._file.write_meshtags(cell_tags)

    def write(self, t: float, fields: Mapping[str, np.ndarray]) -> None:
        """Append the fields at time ``t`` (s); arrays are over owned nodes, (n, dim) or (n,)."""
        unknown = set(fields) - set(self.functions)
        if unknown:
            raise ValueError(f"FieldSeries: unknown field(s) {sorted(unknown)}; "
                             f"declared: {sorted(self.functions)}")
        for name, f in self.functions.items():
            if name not in fields:
                raise ValueError(f"FieldSeries: field {name!r} missing at t = {t:g} s")
            values = np.asarray(fields[name], dtype=np.float64).ravel()
            bs = f.function_space.dofmap.index_map_bs
            if values.size != self.n_owned * bs:
                raise ValueError(f"FieldSeries: field {name!r} has {values.size} values, "
                                 f"expected {self.n_owned * bs}")
            f.x.array[: values.size] = values
            f.x.scatter_forward()
            self._file.write_function(f, t)

    def close(self) -> None:
        """Close the file (also done on garbage collection by DOLFINx)."""
        self._file.close()

    def __enter__(self) -> "FieldSeries":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
