"""Bond filter from grain meshes: no bond crosses a mouth, in 2D and 3D, on rigid copies."""
import math

import numpy as np
import pytest
import shapely
from mpi4py import MPI

from perifem.mesh.assembly import RigidTransform, distribute, stack_grains
from perifem.mesh.fem import node_cloud, scalar_space
from perifem.mesh.grain import mesh_grain
from perifem.pd.bonds import find_bonds
from perifem.pd.segment import mesh_segment_filter


def _end_rows(bonds, cloud) -> tuple[np.ndarray, np.ndarray]:
    """Cloud rows of both ends of every bond (a serial cloud holds every node)."""
    index = {g: k for k, g in enumerate(cloud.global_index)}
    return np.array([index[i] for i in bonds.i]), np.array([index[j] for j in bonds.j])


def _mouth_depth(bonds, cloud, transforms, mouth, samples=64):
    """Per bond: how deep (m) its segment enters the open mouth, the wedge |angle| < mouth/2 in
    the grain's frame (<= 0: it does not). Dense analytic test, independent of the meshes."""
    a, b = _end_rows(bonds, cloud)
    g = cloud.grain[a]
    rot = np.stack([transforms[k].rotation for k in g])
    t = np.stack([transforms[k].translation for k in g])
    s = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = cloud.x[a][:, None, :] + s * (cloud.x[b] - cloud.x[a])[:, None, :]
    local = np.einsum("nji,nsj->nsi", rot, pts - t[:, None, :])
    x, y = local[..., 0], local[..., 1]
    # distance into the wedge from its nearer face (positive inside the mouth)
    return (x * np.sin(mouth / 2) - np.abs(y) * np.cos(mouth / 2)).max(axis=1)


@pytest.mark.parametrize("family,h", [("pacman", 1e-4), pytest.param("sphere_pacman", 1.6e-4, marks=pytest.mark.slow)])
def test_bonds_removed_exactly_where_they_cross_the_mouth(family, h):
    mouth = math.radians(40)
    ref = mesh_grain(family, {"mouth": mouth}, size=1e-3, h=h)
    dim = ref.dim
    angle = 0.8
    rot = np.eye(dim)
    rot[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    transforms = [RigidTransform(rot, np.full(dim, 2e-3)), RigidTransform(np.eye(dim), np.zeros(dim))]
    msh, tags = distribute(stack_grains([ref], [0, 0], transforms), MPI.COMM_SELF)
    cloud = node_cloud(scalar_space(msh), tags)
    delta = 3.5 * h
    plain = find_bonds(cloud, delta)
    filtered = find_bonds(cloud, delta, mesh_segment_filter([ref], [0, 0], transforms))
    depth = _mouth_depth(plain, cloud, transforms, mouth)
    crossing = depth > 1e-9
    assert crossing.sum() > 0  # the test can fail
    kept = np.isin(plain.i * cloud.n_global + plain.j, filtered.i * cloud.n_global + filtered.j)
    # no bond through the mouth survives, but for a few cutting the apex corner by < h/4 (sampling)
    assert np.all(depth[kept & crossing] < h / 4)
    assert np.count_nonzero(kept & crossing) <= 0.001 * plain.n
    # and almost nothing else is dropped (chords leaving a faceted curved surface, whose
    # triangulation need not be exactly convex)
    assert np.count_nonzero(~kept & ~crossing) <= 0.001 * plain.n


@pytest.mark.parametrize("family,params", [("pacman", {"mouth": math.radians(40)}), ("cross", {})])
def test_verdict_on_a_bond_does_not_depend_on_its_chunk(family, params):
    """Each bond is sampled by its own length: the filter keeps the same bonds whether a bond is
    judged alone or among others (ranks hold different bonds, and 1 and 2 ranks must agree; sampling
    at the chunk's longest bond changed the verdict on 2 pacman and 6 cross bonds grazing a corner)."""
    h = 1e-4
    ref = mesh_grain(family, params, size=1e-3, h=h)
    transforms = [RigidTransform(np.eye(2), np.zeros(2))]
    msh, tags = distribute(stack_grains([ref], [0], transforms), MPI.COMM_SELF)
    cloud = node_cloud(scalar_space(msh), tags)
    bonds = find_bonds(cloud, 3.5 * h)
    a, b = _end_rows(bonds, cloud)
    xi, xj = cloud.x[a], cloud.x[b]
    grain = np.zeros(len(xi), dtype=np.int64)
    together = mesh_segment_filter([ref], [0], transforms)(xi, xj, grain)
    alone = mesh_segment_filter([ref], [0], transforms, chunk=1)(xi, xj, grain)
    assert np.count_nonzero(~together) > 0
    assert np.array_equal(together, alone)


def test_polygon_filter_is_exact_in_2d():
    from perifem.pd.bonds import polygon_segment_filter
    from perifem.shapes import get_family

    mouth, h = math.radians(40), 1e-4
    ref = mesh_grain("pacman", {"mouth": mouth}, size=1e-3, h=h)
    tr = [RigidTransform.planar(0.0, (0.0, 0.0))]
    msh, tags = distribute(stack_grains([ref], [0], tr), MPI.COMM_SELF)
    cloud = node_cloud(scalar_space(msh), tags)
    poly = shapely.affinity.scale(get_family("pacman").make({"mouth": mouth}, resolution=2048),
                                  1e-3, 1e-3, origin=(0, 0))
    bonds = find_bonds(cloud, 3.5 * h, polygon_segment_filter([poly], tolerance=h / 100))
    assert np.all(_mouth_depth(bonds, cloud, tr, mouth) <= h / 100 + 1e-12)


def test_matches_polygon_filter_in_2d():
    from perifem.pd.bonds import polygon_segment_filter
    from perifem.shapes import get_family

    ref = mesh_grain("cross", {"hook": 1.0}, size=1e-3, h=1e-4)
    tr = [RigidTransform.planar(0.0, (0.0, 0.0))]
    msh, tags = distribute(stack_grains([ref], [0], tr), MPI.COMM_SELF)
    cloud = node_cloud(scalar_space(msh), tags)
    poly = shapely.affinity.scale(get_family("cross").make({"hook": 1.0}), 1e-3, 1e-3, origin=(0, 0))
    a = find_bonds(cloud, 4e-4, mesh_segment_filter([ref], [0], tr))
    b = find_bonds(cloud, 4e-4, polygon_segment_filter([poly], tolerance=1e-9))
    kept_a, kept_b = set(zip(a.i, a.j)), set(zip(b.i, b.j))
    assert kept_b <= kept_a  # the exact filter's bonds all pass the sampled one
    # the sampled filter (spacing h/4) may keep bonds that cut a re-entrant corner by less than that
    x = dict(zip(cloud.global_index, map(tuple, cloud.x)))
    extra = [shapely.LineString([x[i], x[j]]) for i, j in kept_a - kept_b]
    assert len(extra) < 0.01 * len(kept_b)
    outside = [seg.difference(poly).length for seg in extra]
    assert max(outside, default=0.0) < ref.h / 4
