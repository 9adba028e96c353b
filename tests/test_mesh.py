"""Gmsh grain meshes read into DOLFINx: nodal volumes, convergence, many-grain assembly, ranks."""

import numpy as np
import pytest
from mpi4py import MPI

from perifem.mesh.assembly import RigidTransform, distribute, grain_parts, stack_grains
from perifem.mesh.fem import global_measure, node_cloud, reference_to_dolfinx, scalar_space, write_xdmf
from perifem.mesh.grain import mesh_grain, mesh_size_from_horizon


def _ref(comm, *args, **kwargs):
    """Mesh on rank 0 and broadcast (Gmsh is serial)."""
    ref = mesh_grain(*args, **kwargs) if comm.rank == 0 else None
    return comm.bcast(ref, root=0)


@pytest.mark.parametrize("family,params", [("cross", {"hook": 1.0}), ("cross", {"hook": 0.5, "arm": 0.72}),
                                           ("hexagon", {}), ("triangle", {}), ("drum", {})])
def test_polygonal_mesh_area_exact(family, params):
    ref = mesh_grain(family, params, size=1e-3, h=1e-4)
    assert ref.measure() == pytest.approx(ref.exact_measure, rel=1e-12)
    space = scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF))
    assert global_measure(space) == pytest.approx(ref.exact_measure, rel=1e-12)


@pytest.mark.parametrize("family,params", [("pacman", {"mouth": "60deg"}), ("circle", {})])
def test_curved_mesh_area_converges_second_order(family, params):
    hs = [0.2, 0.1, 0.05]
    errs = []
    for h in hs:
        ref = mesh_grain(family, params, h=h)
        lumped = global_measure(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
        assert lumped == pytest.approx(ref.measure(), rel=1e-12)  # lumped mass sums to the mesh area
        errs.append(abs(lumped - ref.exact_measure) / ref.exact_measure)
    orders = np.log(np.array(errs[:-1]) / errs[1:]) / np.log(2.0)
    assert np.all(orders > 1.7), orders
    assert errs[-1] < 2e-3


def test_cshape_mesh_area_within_second_order_bound():
    # inscribed chords lose area on the outer arc and gain it on the inner one: the signed error
    # partly cancels and is not monotone in h, but it stays below the single-arc h^2 bound
    for h in (0.2, 0.1, 0.05):
        ref = mesh_grain("cshape", {"mouth": "30deg"}, h=h)
        lumped = global_measure(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
        assert abs(lumped - ref.exact_measure) / ref.exact_measure < 0.2 * h**2


def test_mesh_size_options():
    assert mesh_size_from_horizon(1e-3, 4) == 2.5e-4
    ref = mesh_grain("hexagon", size=1e-3, horizon=1e-3, factor=4)
    assert ref.h == 2.5e-4
    with pytest.raises(ValueError, match="not both"):
        mesh_grain("hexagon", h=0.1, horizon=0.3, factor=3)
    with pytest.raises(ValueError, match="h = -0.1 must be > 0"):
        mesh_grain("hexagon", h=-0.1)
    with pytest.raises(ValueError, match="size = 0 must be > 0"):
        mesh_grain("hexagon", size=0.0, h=0.1)
    with pytest.raises(ValueError, match="horizon factor = 0 must be > 0"):
        mesh_grain("hexagon", horizon=1.0, factor=0.0)


def test_msh_written(tmp_path):
    import gmsh

    path = tmp_path / "cross.msh"
    ref = mesh_grain("cross", h=0.1, msh_path=path)
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.open(str(path))
    tags, _, _ = gmsh.model.mesh.getNodes()
    gmsh.finalize()
    assert len(tags) == len(ref.points)


def test_grain_parts_keep_neighbours_together_and_balance_work():
    # a 12 x 3 lattice of grains of unequal work, numbered column by column so that index blocks
    # would interleave in x
    ix, iy = np.meshgrid(np.arange(12), np.arange(3), indexing="ij")
    centres = np.column_stack([ix.ravel(), iy.ravel()]).astype(float)
    weights = np.where(np.arange(36) % 2, 50.0, 5.0)
    for parts in (1, 2, 3, 4):
        part = grain_parts(centres, weights, parts)
        load = np.bincount(part, weights, minlength=parts)
        assert load.max() - load.min() <= 55
        # cuts normal to x (the long axis): each part is a range of columns
        for p in range(parts):
            cols = np.unique(ix.ravel()[part == p])
            assert np.array_equal(cols, np.arange(cols.min(), cols.max() + 1))
            assert np.all(np.isin(ix.ravel()[np.isin(ix.ravel(), cols)], cols))
    # cuts restricted to y give horizontal layers
    part = grain_parts(centres, np.ones(36), 3, axes=[1])
    assert np.array_equal(part, iy.ravel())


def test_cell_ranks_send_whole_grains_by_position():
    ref = mesh_grain("cross", {"hook": 0.75}, size=1e-3, h=3e-4)
    # grain g at x = 3 mm * (g % 4), y = 3 mm * (g // 4): index blocks would mix rows
    transforms = [RigidTransform.planar(0.3 * g, (3e-3 * (g % 4), 3e-3 * (g // 4))) for g in range(8)]
    asm = stack_grains([ref], [0] * 8, transforms)
    dest = asm.cell_ranks(2)
    per_grain = [np.unique(dest[asm.cell_grain == g]) for g in range(8)]
    assert all(len(p) == 1 for p in per_grain)
    assert [int(p[0]) for p in per_grain] == [0, 0, 1, 1] * 2


def test_rigid_copies_preserve_area_and_tag_grains():
    ref = mesh_grain("cross", {"hook": 0.75}, size=1e-3, h=1.5e-4)
    transforms = [RigidTransform.planar(0.7 * g, (3e-3 * g, 1e-3 * g)) for g in range(4)]
    asm = stack_grains([ref], [0] * 4, transforms)
    msh, tags = distribute(asm, MPI.COMM_SELF)
    cloud = node_cloud(scalar_space(msh), tags)
    assert cloud.n_global == 4 * len(ref.points)
    for g in range(4):
        assert cloud.volume[cloud.grain == g].sum() == pytest.approx(ref.exact_measure, rel=1e-12)
        centre = np.average(cloud.x[cloud.grain == g], axis=0, weights=cloud.volume[cloud.grain == g])
        assert centre == pytest.approx(transforms[g].translation, abs=1e-12)
    # boundary nodes of each copy: those of the reference grain
    assert cloud.boundary.sum() == 4 * np.count_nonzero(_reference_boundary(ref))


def _reference_boundary(ref):
    from collections import Counter

    edges = np.sort(ref.cells[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    count = Counter(map(tuple, edges))
    mask = np.zeros(len(ref.points), dtype=bool)
    mask[[i for e, c in count.items() if c == 1 for i in e]] = True
    return mask


def test_xdmf_roundtrip(tmp_path):
    from dolfinx import io

    ref = mesh_grain("pacman", h=0.2)
    msh = reference_to_dolfinx(ref, MPI.COMM_SELF)
    path = write_xdmf(tmp_path / "p.xdmf", msh)
    with io.XDMFFile(MPI.COMM_SELF, str(path), "r") as f:
        back = f.read_mesh(name="mesh")
    assert back.topology.index_map(2).size_global == len(ref.cells)


@pytest.mark.mpi
def test_same_volume_and_nodes_on_any_rank_count():
    comm = MPI.COMM_WORLD
    ref = _ref(comm, "cross", {"hook": 1.0}, size=1e-3, h=1e-4)
    cloud = node_cloud(scalar_space(reference_to_dolfinx(ref, comm)))
    total = comm.allreduce(cloud.volume.sum(), op=MPI.SUM)
    assert total == pytest.approx(ref.exact_measure, rel=1e-12)
    nodes = np.vstack(comm.allgather(cloud.x))
    vols = np.concatenate(comm.allgather(cloud.volume))
    serial = node_cloud(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
    key = lambda x: np.lexsort(np.round(x.T[::-1] * 1e12))  # rank-independent order (1e-12 m)
    assert nodes.shape == serial.x.shape
    np.testing.assert_allclose(nodes[key(nodes)], serial.x[key(serial.x)], atol=1e-15)
    np.testing.assert_allclose(vols[key(nodes)], serial.volume[key(serial.x)], rtol=1e-12)


@pytest.mark.mpi
def test_grain_partition_keeps_grains_on_one_rank():
    comm = MPI.COMM_WORLD
    ref = _ref(comm, "hexagon", size=1e-3, h=2e-4)
    transforms = [RigidTransform.planar(0.1 * g, (2.5e-3 * g, 0.0)) for g in range(6)]
    asm = stack_grains([ref], [0] * 6, transforms) if comm.rank == 0 else None
    msh, tags = distribute(asm, comm)
    cloud = node_cloud(scalar_space(msh), tags)
    mine = set(np.unique(cloud.grain).tolist())
    everyone = comm.allgather(mine)
    assert sum(len(s) for s in everyone) == 6  # no grain on two ranks
    for g in mine:
        assert cloud.volume[cloud.grain == g].sum() == pytest.approx(ref.exact_measure, rel=1e-12)
    assert comm.allreduce(cloud.n, op=MPI.SUM) == 6 * len(ref.points)
    write_xdmf("/tmp/perifem-test-grains.xdmf" if comm.size == 1 else f"/tmp/perifem-test-grains-{comm.size}.xdmf",
               msh, tags)


def test_polyhedral_solid_mesh_volume_exact():
    ref = mesh_grain("extruded_cross", {"hook": 0.75, "depth": 0.5}, h=0.15)
    assert ref.dim == 3
    space = scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF))
    assert global_measure(space) == pytest.approx(ref.exact_measure, rel=1e-12)


def test_curved_solid_mesh_volume_converges():
    errs = []
    for h in (0.4, 0.2, 0.1):
        ref = mesh_grain("sphere_pacman", {"mouth": "90deg"}, h=h)
        lumped = global_measure(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
        errs.append(abs(lumped - ref.exact_measure) / ref.exact_measure)
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert np.all(orders > 1.6), orders


def test_node_cloud_outlives_its_mesh():
    """PETSc objects built on a cloud's communicator stay valid after the mesh object is dropped
    (a DOLFINx mesh frees its duplicated communicator with itself)."""
    import gc

    from petsc4py import PETSc

    ref = mesh_grain("hexagon", h=0.3)
    cloud = node_cloud(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
    gc.collect()
    vec = PETSc.Vec().createWithArray(cloud.volume.copy(), comm=PETSc.Comm(cloud.comm))
    assert vec.sum() == pytest.approx(ref.measure(), rel=1e-12)
    vec.destroy()
