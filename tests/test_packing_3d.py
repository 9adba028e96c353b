"""3D packings: exact mesh clearance, uniform rotations, packings that never overlap (checked by
dense point sampling, independently of the packing's own test), impossible requests refused."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from perifem.mesh.grain import mesh_grain
from perifem.mesh.rotations import matrix_quaternions, quaternion_to_matrix
from perifem.mesh.surface_3d import (Placed, Solid, clearance, point_triangle_distance,
                                     segment_segment_distance, uniform_rotations)
from perifem.packing.lattice_3d import lattice_packing_3d
from perifem.packing.random_3d import random_packing_3d

BOX = (0.0, 0.0, 0.0, 6e-3, 6e-3, 14e-3)
GAP = 5e-5


@pytest.fixture(scope="module")
def pacman() -> Solid:
    ref = mesh_grain("sphere_pacman", {"mouth": 2.0}, size=1e-3, h=4e-4)
    return Solid.from_mesh(ref.points, ref.cells)


def _tet_samples(solid: Solid, n: int, rng) -> np.ndarray:
    """Uniform points in the tetrahedral mesh (reference frame)."""
    p = solid.points[solid.tets]
    vol = np.abs(np.linalg.det(p[:, 1:] - p[:, :1]))
    k = rng.choice(len(p), n, p=vol / vol.sum())
    u = -np.log(rng.random((n, 4)))  # Dirichlet(1, 1, 1, 1): uniform barycentric
    return np.einsum("nk,nki->ni", u / u.sum(1, keepdims=True), p[k])


def _surface_samples(solid: Solid, per_face: int, rng) -> np.ndarray:
    tri = solid.surface[solid.faces]
    u = rng.random((len(tri), per_face, 2))
    u = np.where(u.sum(-1, keepdims=True) > 1, 1 - u, u)
    inner = (tri[:, None, 0] + u[..., :1] * (tri[:, None, 1] - tri[:, None, 0])
             + u[..., 1:] * (tri[:, None, 2] - tri[:, None, 0])).reshape(-1, 3)
    return np.vstack([solid.surface, inner])  # the nodes too


def _inside_brute(x: np.ndarray, solid: Solid) -> np.ndarray:
    """Point in mesh by brute force over every tetrahedron (no k-d tree, no reach)."""
    p = solid.points[solid.tets]
    T = np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1))
    lam = np.einsum("cij,ncj->nci", np.linalg.inv(T), x[:, None, :] - p[None, :, 0])
    return ((lam >= -1e-12).all(-1) & (lam.sum(-1) <= 1 + 1e-12)).any(1)


def _check_no_overlap(solid: Solid, rotations, positions, gap: float, box, rng) -> None:
    """Independent check: volume samples of every grain lie in no other grain; boundary samples of
    two grains are never closer than the gap; every boundary node keeps the gap to the box."""
    grains = [Placed(solid, r, t) for r, t in zip(rotations, positions)]
    local = _tet_samples(solid, 400, rng)
    surf = _surface_samples(solid, 6, rng)
    for i, a in enumerate(grains):
        world = local @ a.rotation.T + a.translation
        for j, b in enumerate(grains):
            if i != j and np.linalg.norm(a.centre - b.centre) < a.radius + b.radius:
                assert not _inside_brute((world - b.translation) @ b.rotation, solid).any(), (i, j)
    clouds = [surf @ g.rotation.T + g.translation for g in grains]
    owner = np.repeat(np.arange(len(grains)), len(surf))
    allpts = np.vstack(clouds)
    close = cKDTree(allpts).query_pairs(gap * (1 - 1e-9), output_type="ndarray")
    assert not np.any(owner[close[:, 0]] != owner[close[:, 1]])
    nodes = np.vstack([g.surface for g in grains])
    assert np.all(nodes >= np.array(box[:3]) + gap * (1 - 1e-9)) and np.all(nodes <= np.array(box[3:]) - gap * (1 - 1e-9))


def test_distance_primitives_match_dense_sampling():
    rng = np.random.default_rng(0)
    p, tri = rng.normal(size=(50, 3)), rng.normal(size=(50, 3, 3))
    u = rng.random((50, 1500, 2))
    u = np.where(u.sum(-1, keepdims=True) > 1, 1 - u, u)
    pts = tri[:, None, 0] + u[..., :1] * (tri[:, None, 1] - tri[:, None, 0]) + u[..., 1:] * (tri[:, None, 2] - tri[:, None, 0])
    brute = np.linalg.norm(pts - p[:, None], axis=-1).min(1)
    exact = point_triangle_distance(p, tri)
    assert np.all(exact <= brute + 1e-12) and np.all(brute - exact < 0.1)
    a, b, c, d = rng.normal(size=(4, 50, 3))
    s = np.linspace(0, 1, 201)
    seg1, seg2 = a[:, None] + s[:, None] * (b - a)[:, None], c[:, None] + s[:, None] * (d - c)[:, None]
    brute = np.linalg.norm(seg1[:, :, None] - seg2[:, None], axis=-1).min((1, 2))
    exact = segment_segment_distance(a, b, c, d)
    assert np.all(exact <= brute + 1e-12) and np.all(brute - exact < 0.04)


def test_clearance_of_two_grains_is_their_mesh_distance(pacman):
    """Against dense boundary sampling, for random poses: never above it, within the sampling resolution."""
    rng = np.random.default_rng(1)
    surf = _surface_samples(pacman, 30, rng)
    cutoff = 1e-3
    for r, dz in zip(uniform_rotations(rng, 6), (2.05e-3, 2.2e-3, 2.5e-3, 1.8e-3, 2.3e-3, 1.9e-3)):
        a = Placed(pacman, np.eye(3), np.zeros(3))
        b = Placed(pacman, r, np.array([0.0, 0.0, dz]))
        d = clearance(a, b, cutoff)
        sampled = cKDTree(surf).query(surf @ r.T + b.translation)[0].min()
        solid_hit = pacman.contains(_tet_samples(pacman, 4000, rng) @ r.T + b.translation).any()
        if solid_hit:
            assert d == 0.0
        else:
            assert d <= sampled + 1e-15 and sampled - d < 1e-4
    # one grain inside the other's mouth-free core: intersecting solids, surfaces apart
    small = Solid.from_mesh(pacman.points * 0.1, pacman.tets)
    assert clearance(Placed(pacman, np.eye(3), np.array([0.0, 0.0, 0.0])),
                     Placed(small, np.eye(3), np.array([-0.5e-3, 0.0, 0.0])), cutoff) == 0.0


def test_rotations_are_uniform_on_so3():
    """Haar measure: E[R] = 0 and E[R_ij^2] = 1/3 (within 5 standard errors); proper rotations."""
    R = uniform_rotations(np.random.default_rng(2), 20000)
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    se = 1 / np.sqrt(3 * 20000)
    assert np.abs(R.mean(0)).max() < 5 * se
    assert np.abs((R**2).mean(0) - 1 / 3).max() < 5 * np.sqrt(np.var(R[:, 0, 0] ** 2) / 20000)
    np.testing.assert_allclose(quaternion_to_matrix(matrix_quaternions(R[:50])), R[:50], atol=1e-12)


@pytest.mark.parametrize("method", ["random", "lattice", "compact"])
def test_3d_packings_never_overlap(pacman, method):
    rng = np.random.default_rng(3)
    if method == "random":
        p = random_packing_3d(pacman, 12, BOX, seed=4, packing_fraction=0.08, gap=GAP)
        assert p.packing_fraction == pytest.approx(0.08)
    else:
        p = lattice_packing_3d(pacman, 12, BOX, seed=4, gap=GAP, compact=method == "compact")
    assert len(p.positions) == 12
    _check_no_overlap(pacman, p.rotations, p.positions, GAP, BOX, rng)
    top = max(Placed(pacman, r, t).highest(2) for r, t in zip(p.rotations, p.positions))
    assert p.fill_height >= top - BOX[2]


def test_compaction_touches_what_it_lands_on(pacman):
    """Every compacted grain ends within the gap (+ the stopping tolerance) of a grain or a wall."""
    p = lattice_packing_3d(pacman, 8, BOX, seed=5, gap=GAP, compact=True)
    grains = [Placed(pacman, r, t) for r, t in zip(p.rotations, p.positions)]
    tol = 1e-3 * pacman.radius
    for i, g in enumerate(grains):
        walls = [g.lowest(a) - BOX[a] for a in range(3)] + [BOX[a + 3] - g.highest(a) for a in range(2)]
        others = [clearance(g, h, 1e-3) for j, h in enumerate(grains) if j != i]
        assert min(walls + others) <= GAP + tol


def test_packings_are_reproducible_and_avoid_obstacles(pacman):
    a = random_packing_3d(pacman, 5, BOX, seed=7, gap=GAP)
    b = random_packing_3d(pacman, 5, BOX, seed=7, gap=GAP)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    obstacles = a.placed(pacman)
    c = lattice_packing_3d(pacman, 6, BOX, seed=1, gap=GAP, obstacles=obstacles)
    for g in c.placed(pacman):
        assert min(clearance(g, o, GAP) for o in obstacles) >= GAP


@pytest.mark.parametrize("call,kwargs,fragment", [
    ("random", {"count": 40, "packing_fraction": 0.3}, "placed only"),
    ("random", {"count": 40, "packing_fraction": 0.05}, "does not fit the container height"),
    ("random", {"count": 3, "packing_fraction": 1.5}, "packing_fraction = 1.5 is outside its valid range"),
    ("random", {"count": 0}, "count = 0 must be >= 1"),
    ("lattice", {"count": 200}, "count = 200 exceeds the"),
    ("lattice", {"count": 3, "jitter": 2.0}, "jitter = 2 is outside its valid range"),
    ("lattice", {"count": 3, "container": (0, 0, 0, 1e-3, 6e-3, 6e-3)}, "smaller than one lattice cell"),
    ("lattice", {"count": 3, "gap": -1.0}, "gap = -1 must be >= 0"),
])
def test_impossible_3d_requests_are_refused(pacman, call, kwargs, fragment):
    kwargs = {"container": BOX, "seed": 1, **kwargs}
    with pytest.raises(ValueError, match=fragment):
        if call == "random":
            random_packing_3d(pacman, max_attempts_per_grain=64, **kwargs)
        else:
            lattice_packing_3d(pacman, **kwargs)
