"""Certified 3D accessibility (branch and bound over SO(3) cells): analytic cases, nesting,
symmetry, CLI, serial == MPI. Coarse voxels and few cells keep each test to seconds."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perifem.accessibility import rotations as rot
from perifem.accessibility.certified3d import admissible, cell_centres, cell_slope, certified_3d
from perifem.accessibility.voxel import SurfaceMesh, family_surface, mesh_solid

MESH = 0.1


@pytest.fixture(scope="module")
def ell():
    """L-shaped prism (two 1 x 0.4 x 0.6 bars): a wide concave corner that copies fill in part."""
    import gmsh

    def build():
        occ = gmsh.model.occ
        out, _ = occ.fuse([(3, occ.addBox(-0.5, -0.5, -0.3, 1.0, 0.4, 0.6))],
                          [(3, occ.addBox(-0.5, -0.5, -0.3, 0.4, 1.0, 0.6))])
        return out

    return mesh_solid(build, 0.2)


def test_cells_cover_so3_and_bound_the_displacement():
    # Hartley-Kahl: every rotation of a cell moves x by at most 2 |x| sin(min(sqrt(3) sigma, pi)/2)
    rng = np.random.default_rng(1)
    level, ijk = 3, np.array([[2, 5, 3], [0, 7, 4]])
    sigma = math.pi / 2**level
    from scipy.spatial.transform import Rotation

    for c in cell_centres(level, ijk):
        v = c + rng.uniform(-sigma, sigma, size=(500, 3))
        x = rng.normal(size=(500, 3))
        moved = np.linalg.norm(Rotation.from_rotvec(v).apply(x) - Rotation.from_rotvec(c).apply(x), axis=1)
        assert np.all(moved <= cell_slope(level) * np.linalg.norm(x, axis=1) + 1e-12)
    # the kept level-3 cells cover SO(3) and, with a group, its Dirichlet domain
    all_ijk = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    G = rot.octahedral_group()
    kept, ball, sym = admissible(level, all_ijk, G)
    assert ball > 0 and sym > 0 and len(kept) + ball + sym == 512
    probes = rot.reduce_by_symmetry(rot.super_fibonacci(4000), G)  # rotations in the domain
    v = Rotation.from_matrix(probes).as_rotvec()
    cells = np.floor((v + math.pi) / (2 * sigma)).astype(int)
    assert set(map(tuple, cells)) <= set(map(tuple, kept))


def test_face_to_face_rotations_put_faces_flush():
    import gmsh

    box = mesh_solid(lambda: [(3, gmsh.model.occ.addBox(-0.5, -0.35, -0.25, 1.0, 0.7, 0.5))], 0.2)
    normals, areas, on_hull = box.planar_faces()
    assert len(normals) == 6 and on_hull.all()  # a convex solid's faces all lie on its hull
    assert sorted(np.round(areas, 9)) == sorted([0.35] * 2 + [0.5] * 2 + [0.7] * 2)
    R = rot.face_to_face(normals[:2], normals[2:5], 3)
    assert R.shape == (2 * 3 * 3, 3, 3)
    for k, M in enumerate(R):
        i, j = divmod(k // 3, 3)
        assert np.allclose(M @ M.T, np.eye(3)) and np.isclose(np.linalg.det(M), 1.0)
        assert np.allclose(M @ normals[i], -normals[2 + j])  # the copy's face i faces the grain's face j
    pac = family_surface("sphere_pacman", {"mouth": "60deg"}, 0.15)
    n, _, hull = pac.planar_faces()
    walls = np.array([[0.5, -math.sqrt(3) / 2, 0.0], [0.5, math.sqrt(3) / 2, 0.0]])  # outward, into the mouth
    assert len(n) == 2 and not hull.any() and np.allclose(np.sort(n, axis=0), np.sort(walls, axis=0))


def test_convex_solid_bracket_is_zero():
    import gmsh

    box = mesh_solid(lambda: [(3, gmsh.model.occ.addBox(-0.5, -0.35, -0.25, 1.0, 0.7, 0.5))], 0.2)
    for refine in (1, 3):
        r = certified_3d(box, 0.12, width=0.0, max_cells=64, symmetry=None, refine=refine)
        lo, hi = r.inaccessibility_bracket
        assert 0.0 <= lo <= hi <= 1e-9  # H \\ D is empty: nothing to refine
        assert r.extra["work"]["critical_rotations"] == 0  # every face is on the hull


@pytest.mark.slow
def test_shell_cavity_is_inaccessible(shell):
    # D = ball(1) minus ball(0.6): H \ D is the closed cavity, no copy (outer radius 1) enters it,
    # so I = |cavity| / |H| = 0.6^3 for the spheres, (|H| - |D|) / |H| for the meshed polyhedron.
    exact_poly = None
    for symmetry, cells, refine in (("full", None, 1), (None, 33, 1), (None, 17, 3)):
        r = certified_3d(shell, 0.1, width=0.0, max_cells=cells, symmetry=symmetry, chunk=2, refine=refine)
        lo, hi = r.inaccessibility_bracket
        exact_poly = (r.hull_area - r.grain_area) / r.hull_area
        assert lo <= exact_poly <= hi + 1e-12
        assert r.extra["width"] == pytest.approx(r.extra["width_voxel"] + r.extra["width_rotation"])
        if symmetry == "full":  # one exact rotation: only the voxel part is left
            assert hi - lo < 0.02 and r.extra["width_rotation"] < 1e-12
    assert abs(exact_poly - 0.6**3) < 3e-3  # sagitta of the two meshed spheres


@pytest.mark.slow
def test_brackets_nested_under_refinement_and_symmetry(ell):
    runs = [certified_3d(ell, 0.1, width=0.0, max_cells=m, symmetry=None, chunk=2, aligned_spins=0)
            for m in (1, 17, 33)]
    br = [r.inaccessibility_bracket for r in runs]
    for (lo0, hi0), (lo1, hi1) in zip(br, br[1:]):
        assert lo0 <= lo1 <= hi1 <= hi0
    total = (runs[0].hull_area - runs[0].grain_area) / runs[0].hull_area
    assert br[0][1] < total - 0.02  # the identity sample alone certifies part of the corner as accessible
    for a, b in zip(runs, runs[1:]):  # the subset grows, the undecided set shrinks
        assert np.all(b.extra["accessible_lower"] >= a.extra["accessible_lower"])
        assert np.all(b.extra["undecided"] <= a.extra["undecided"])
    # the same grain with its symmetry group (the half turn about x = y), and turned by 90 degrees
    # about z: every certified bracket contains the same I, so they overlap
    sym = certified_3d(ell, 0.1, width=0.0, max_cells=17, symmetry="auto", chunk=2, aligned_spins=0)
    assert sym.extra["symmetry_order"] == 2
    Q = rot.axis_rotation((0.0, 0.0, 1.0), math.pi / 2)[0]
    turned = certified_3d(SurfaceMesh(ell.points @ Q.T, ell.triangles), 0.1, width=0.0, max_cells=17,
                          symmetry=None, chunk=2, aligned_spins=0)
    for r in (sym, turned):
        lo, hi = r.inaccessibility_bracket
        assert lo <= br[-1][1] and br[-1][0] <= hi


@pytest.mark.slow
def test_critical_rotations_and_voxel_refinement_nest(ell):
    # the same tree (17 cells) without and with the face-to-face samples, then with the band
    # refined 3x: the subset only grows, so I_upper falls and I_lower stays
    kw = dict(width=0.0, max_cells=17, symmetry=None, chunk=2)
    base = certified_3d(ell, 0.15, aligned_spins=0, **kw)
    crit = certified_3d(ell, 0.15, aligned_spins=2, **kw)
    fine = certified_3d(ell, 0.15, aligned_spins=2, refine=3, refine_rotations=12, **kw)
    assert crit.extra["work"]["critical_rotations"] == 8 * 2 * 2  # 8 faces against the 2 inner ones
    assert fine.extra["work"]["refined_rotations"] == 12 and fine.extra["work"]["fine_voxel_size"] == pytest.approx(0.05)
    (l0, h0), (l1, h1), (l2, h2) = (r.inaccessibility_bracket for r in (base, crit, fine))
    assert l0 <= l1 <= h1 <= h0 and l1 == l2 and h2 < h1 - 0.01  # the refinement decides part of the band
    assert np.all(crit.extra["accessible_lower"] >= base.extra["accessible_lower"])
    phi = fine.extra["refined_fraction"]
    assert np.all((phi >= 0) & (phi <= 1)) and not np.any(phi[~fine.extra["undecided"]])
    for r in (base, crit, fine):
        assert r.extra["width"] == pytest.approx(r.extra["width_voxel"] + r.extra["width_rotation"])


@pytest.mark.slow
def test_sphere_pacman_bracket_contains_finer_estimates():
    from perifem.accessibility.fft3d import accessibility_3d

    surf = family_surface("sphere_pacman", {"mouth": "60deg"}, MESH)
    r = certified_3d(surf, 0.15, width=0.0, max_cells=64, refine=3, refine_rotations=8)
    lo, hi = r.inaccessibility_bracket
    assert r.extra["symmetry_order"] == 2  # the half turn about x
    assert r.extra["work"]["critical_rotations"] == 2 * 2 * 8 // 2  # the half turn pairs them
    assert r.extra["work"]["supersets"] == 0  # no cell of levels 2-3 is fine enough for a superset
    fine = accessibility_3d(surf, 0.1, "nested:0")  # finer voxels, 36 rotations
    assert lo <= fine.inaccessibility <= hi
    assert lo <= fine.inaccessibility_bracket[1] and fine.inaccessibility_bracket[0] <= hi


@pytest.mark.slow
def test_cli_certified_json(capsys):
    from perifem.cli import main

    assert main(["accessibility", "sphere_pacman", "--dim", "3", "--method", "certified", "--voxel-size", "0.2",
                 "--max-cells", "65", "--width", "0.001", "--mesh-size", "0.15", "--aligned-spins", "0", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    lo, hi = d["inaccessibility_bracket"]
    assert d["method"] == "certified3d" and lo <= d["inaccessibility"] <= hi
    assert d["width"] == pytest.approx(hi - lo) and d["target_width"] == 0.001
    assert d["work"]["cells_evaluated"] == 65 and d["width_voxel"] + d["width_rotation"] == pytest.approx(hi - lo)
    assert main(["accessibility", "sphere_pacman", "--dim", "3", "--method", "certified", "--width", "-1"]) == 2
    assert "--width = -1.0" in capsys.readouterr().err
    assert main(["accessibility", "sphere_pacman", "--dim", "3", "--method", "certified", "--refine", "2"]) == 2
    assert "--refine = 2" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.mpi
def test_certified_serial_equals_mpi(ell):
    from mpi4py import MPI

    kw = dict(voxel_size=0.12, width=0.0, max_cells=21, symmetry=None, chunk=2, aligned_spins=1, refine=3,
              refine_rotations=5)
    ref = certified_3d(ell, comm=MPI.COMM_SELF, **kw)
    par = certified_3d(ell, comm=MPI.COMM_WORLD, **kw)
    assert ref.inaccessibility_bracket == par.inaccessibility_bracket
    assert ref.extra["width_voxel"] == par.extra["width_voxel"]
    assert np.array_equal(ref.extra["accessible_lower"], par.extra["accessible_lower"])
    assert np.array_equal(ref.extra["undecided"], par.extra["undecided"])
    assert np.array_equal(ref.extra["refined_fraction"], par.extra["refined_fraction"])
    assert ref.extra["work"]["by_level"] == par.extra["work"]["by_level"]


@pytest.mark.slow
def test_exact_free_test_nests_and_lowers_the_upper_end():
    # the same samples without and with the exact test on the two half balls: the subset only grows,
    # so I_upper falls (here by more than the 3x finer voxels do) and I_lower stays
    from perifem.accessibility.pieces import family_pieces

    surf = family_surface("sphere_pacman", {"mouth": "60deg"}, MESH)
    P = family_pieces("sphere_pacman", {"mouth": "60deg"})
    kw = dict(width=0.0, max_cells=17, aligned_spins=8, flush_spins=0)
    base = certified_3d(surf, 0.15, pieces=None, **kw)
    exact = certified_3d(surf, 0.15, pieces=P, **kw)
    fine = certified_3d(surf, 0.15, pieces=None, refine=3, **kw)
    both = certified_3d(surf, 0.15, pieces=P, refine=3, **kw)
    (l0, h0), (l1, h1), (l2, h2), (l3, h3) = (r.inaccessibility_bracket for r in (base, exact, fine, both))
    assert [l1, l2, l3] == pytest.approx([l0] * 3, abs=1e-12)  # the same set, summed in another order
    assert h1 <= h0 and h3 < min(h1, h2) - 0.01
    assert np.all(exact.extra["accessible_lower"] >= base.extra["accessible_lower"])
    w = both.extra["work"]
    assert w["exact_pieces"] == 2 and 0 < w["exact_margin"] < 1e-6 and 0 < w["exact_free"] < w["exact_candidates"]
    assert base.extra["work"]["exact_candidates"] == 0
    # copies resting face to face on the mouth planes decide most of the layer along them
    flush = certified_3d(surf, 0.15, pieces=P, refine=3, **(kw | {"flush_spins": 8}))
    l4, h4 = flush.inaccessibility_bracket
    assert l4 == pytest.approx(l0, abs=1e-12) and h4 < h3 - 0.01
    assert 0 < flush.extra["work"]["flush_free"] < flush.extra["work"]["flush_tested"]
    assert both.extra["work"]["flush_tested"] == 0
    with pytest.raises(ValueError, match="pieces"):
        certified_3d(surf, 0.15, pieces="exact", **kw)


@pytest.mark.slow
@pytest.mark.mpi
def test_exact_free_test_serial_equals_mpi():
    from mpi4py import MPI

    from perifem.accessibility.pieces import family_pieces

    surf = family_surface("sphere_pacman", {"mouth": "60deg"}, 0.15)
    kw = dict(voxel_size=0.15, width=0.0, max_cells=17, aligned_spins=8, refine=3, refine_rotations=6,
              pieces=family_pieces("sphere_pacman", {"mouth": "60deg"}))
    ref = certified_3d(surf, comm=MPI.COMM_SELF, **kw)
    par = certified_3d(surf, comm=MPI.COMM_WORLD, **kw)
    assert ref.inaccessibility_bracket == par.inaccessibility_bracket
    assert np.array_equal(ref.extra["refined_fraction"], par.extra["refined_fraction"])
    assert ref.extra["work"]["exact_free"] == par.extra["work"]["exact_free"] > 0


def test_cli_3d_certified_defaults_bound_the_branch_and_bound():
    # without a cost limit the 3D branch and bound would run on (its coarse bracket stays wide until
    # the refinement and flush cover that follow it): 20 s of it, unless cells or seconds are given
    import argparse

    from perifem.accessibility.cli3d import DEFAULT_TREE_SECONDS, add_3d_options, options_certified

    parser = argparse.ArgumentParser()
    add_3d_options(parser)
    assert options_certified(parser.parse_args([]))["max_seconds"] == DEFAULT_TREE_SECONDS == 20.0
    assert options_certified(parser.parse_args(["--max-cells", "9"]))["max_seconds"] is None
    opts = options_certified(parser.parse_args(["--max-seconds", "5", "--flush-spins", "3"]))
    assert opts["max_seconds"] == 5.0 and opts["flush_spins"] == 3 and opts["width"] == 0.01
    with pytest.raises(ValueError, match="--flush-spins"):
        options_certified(parser.parse_args(["--flush-spins", "-1"]))
