"""XDMF time series: arrays in node-cloud order land on the right DOLFINx dofs, on any rank count."""
import numpy as np
import pytest
from mpi4py import MPI

from perifem.io.xdmf import FieldSeries
from perifem.mesh.assembly import RigidTransform, distribute, stack_grains
from perifem.mesh.fem import node_cloud, scalar_space
from perifem.mesh.grain import mesh_grain


@pytest.mark.mpi
def test_field_series_roundtrip(tmp_path_factory):
    import h5py

    comm = MPI.COMM_WORLD
    ref = comm.bcast(mesh_grain("drum", size=1e-3, h=2.5e-4) if comm.rank == 0 else None)
    asm = stack_grains([ref], [0, 0, 0], [RigidTransform.planar(g, (3e-3 * g, 0)) for g in range(3)]) \
        if comm.rank == 0 else None
    msh, tags = distribute(asm, comm)
    cloud = node_cloud(scalar_space(msh), tags)
    folder = comm.bcast(str(tmp_path_factory.mktemp("xdmf")) if comm.rank == 0 else None)
    with FieldSeries(f"{folder}/f.xdmf", msh, cell_tags=tags) as out:
        # the vector space follows the node-cloud order: its dof coordinates are the cloud's x
        vx = out.functions["displacement"].function_space.tabulate_dof_coordinates()[: cloud.n, :2]
        np.testing.assert_array_equal(vx, cloud.x)
        for step in range(2):
            out.write(0.1 * step, {"displacement": cloud.x * (step + 1), "velocity": -cloud.x,
                                   "damage": np.zeros(cloud.n), "grain": cloud.grain})
        with pytest.raises(ValueError, match="has 3 values"):
            out.write(0.3, {"displacement": np.zeros(3), "velocity": -cloud.x,
                            "damage": np.zeros(cloud.n), "grain": cloud.grain})
    comm.barrier()
    if comm.rank == 0:
        with h5py.File(f"{folder}/f.h5") as h5:
            geometry = h5["Mesh/mesh/geometry"][:]
            u = h5["Function/displacement"]
            last = u[sorted(u.keys(), key=float)[-1]][:]
        # written u = 2 x at the last step, node by node
        np.testing.assert_allclose(last[:, :2], 2 * geometry[:, :2], rtol=1e-12, atol=1e-18)
        assert geometry.shape[0] == 3 * len(ref.points)
