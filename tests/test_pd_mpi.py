"""Rank-count independence of the bond operators (PMB and LPS): one force evaluation on
COMM_WORLD (run under ``mpirun -n 2``) against a serial evaluation on COMM_SELF in the same test."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from mpi4py import MPI

from perifem.mesh.nodes import NodeCloud, lattice
from perifem.pd import LPS, PMB, BondOperator, StateOperator, find_bonds, polygon_segment_filter, sharp_time_step

H = 1e-3


def build(comm: MPI.Comm, dim: int, model: str = "pmb") -> tuple[NodeCloud, BondOperator]:
    """Two grains (split across y, so that ranks split grains) with a slit in grain 0 (2D);
    breakable PMB or LPS."""
    upper = (12 * H, 8 * H) if dim == 2 else (8 * H, 6 * H, 5 * H)
    base = lattice(comm, (0.0,) * dim, upper, H)
    grain = (base.x[:, 1] > 0.5 * upper[1]).astype(int)
    cloud = NodeCloud(comm, base.x, base.volume, grain, base.offset, base.n_global)
    segment_filter = None
    if dim == 2:
        slit = shapely.box(-1.0, 2 * H - 1e-6, 5 * H, 2 * H + 1e-6)
        lower = shapely.box(0, 0, 12 * H, 4 * H).difference(slit)
        segment_filter = polygon_segment_filter({0: lower, 1: shapely.box(0, 4 * H, 12 * H, 8 * H)})
    if model == "lps":
        mat = LPS(K=1e9, G=6e8, rho=1e3, delta=3 * H, dim=dim, Gc=0.5)
        return cloud, StateOperator(cloud, find_bonds(cloud, mat.delta, segment_filter=segment_filter), mat)
    mat = PMB(E=1e9, rho=1e3, delta=3 * H, dim=dim, Gc=0.5)
    return cloud, BondOperator(cloud, find_bonds(cloud, mat.delta, segment_filter=segment_filter), mat)


def deformation(x: np.ndarray) -> np.ndarray:
    """A smooth large deformation (rotation + non-uniform stretch that breaks some bonds)."""
    dim = x.shape[1]
    X = x / H
    u = 2e-3 * H * np.column_stack([np.sin(0.9 * X[:, 0]) * X[:, 1]] + [np.cos(0.7 * X[:, k]) * X[:, 0]
                                                                       for k in range(1, dim)])
    c, s = np.cos(0.4), np.sin(0.4)
    y = x + u
    y[:, :2] = y[:, :2] @ np.array([[c, -s], [s, c]]).T
    return y


@pytest.mark.mpi
@pytest.mark.parametrize("model", ["pmb", "lps"])
@pytest.mark.parametrize("dim", [2, 3])
def test_force_evaluation_is_rank_count_independent(dim, model):
    comm = MPI.COMM_WORLD
    cloud, op = build(comm, dim, model)
    y = deformation(cloud.x)
    f = op.forces(y).copy()
    damage = op.damage()
    energy = op.elastic_energy(y)
    dt_sharp = sharp_time_step(op, iterations=60)[0]
    gathered = comm.gather((cloud.offset, f.reshape(-1, dim), damage), root=0)
    n_bonds, n_broken = op.bonds.n_global, op.n_broken
    off_rank = comm.allreduce(int(np.count_nonzero(op.bonds.j >= cloud.offset + cloud.n)))
    assert off_rank > (0 if comm.size > 1 else -1)
    if comm.rank != 0:
        return
    order = np.argsort([g[0] for g in gathered])
    f_par = np.vstack([gathered[k][1] for k in order])
    d_par = np.concatenate([gathered[k][2] for k in order])
    s_cloud, s_op = build(MPI.COMM_SELF, dim, model)
    f_ser = s_op.forces(deformation(s_cloud.x)).reshape(-1, dim)
    assert n_bonds == s_op.bonds.n_global
    assert n_broken == s_op.n_broken > 0
    scale = np.abs(f_ser).max()
    assert np.abs(f_par - f_ser).max() <= 1e-12 * scale
    assert np.abs(d_par - s_op.damage()).max() <= 1e-12
    assert energy == pytest.approx(s_op.elastic_energy(deformation(s_cloud.x)), rel=1e-12)
    assert dt_sharp == pytest.approx(sharp_time_step(s_op, iterations=60)[0], rel=1e-10)


@pytest.mark.mpi
def test_fused_pass_only_where_every_bond_is_local():
    """Split grains: the fused force pass is declined by default (the matrix products serve the
    off-rank partners) and refused when asked for, on every rank alike; whole on one rank: taken."""
    from perifem.pd.kernels import local_force_kernel
    if local_force_kernel() is None:
        pytest.skip("numba not importable")
    comm = MPI.COMM_WORLD
    cloud, op = build(comm, 2)
    assert op.fused is (comm.size == 1)
    if comm.size == 1:
        assert BondOperator(cloud, op.bonds, op.material, fused=True).fused
    else:
        with pytest.raises(ValueError, match="bonds reach off-rank nodes"):
            BondOperator(cloud, op.bonds, op.material, fused=True)
