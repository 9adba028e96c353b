"""Exact free test of copies of a grain made of convex pieces: sound (never frees an overlapping
copy), exact at an analytic contact, the mesh containment check and its margin."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perifem.accessibility.pieces import ConvexPieces, family_pieces, pieces_for
from perifem.accessibility.voxel import family_surface, mesh_solid

MOUTH = {"mouth": "60deg"}


def _in_pacman(x: np.ndarray) -> np.ndarray:
    """Interior of the analytic sphere pacman (unit ball minus the wedge |azimuth| < 30 deg)."""
    return (np.linalg.norm(x, axis=1) < 1) & (np.abs(np.arctan2(x[:, 1], x[:, 0])) > math.pi / 6)


def test_certified_free_copies_never_overlap():
    P = family_pieces("sphere_pacman", MOUTH)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (60000, 3))
    pts = pts[_in_pacman(pts)]
    certified = overlapping = 0
    for seed in range(12):
        R = Rotation.random(random_state=seed).as_matrix()
        z = rng.uniform(-2.1, 2.1, (600, 3))
        free = P.free(R, z)
        hit = np.array([_in_pacman((pts - zz) @ R).any() for zz in z])  # a point of D inside the copy
        assert not np.any(free & hit)
        certified += int(free.sum())
        overlapping += int(hit.sum())
    assert certified > 500 and overlapping > 500  # both kinds occur among the poses


def test_free_exact_at_analytic_contacts():
    # two balls: free iff |z| >= 2, whatever the rotation
    ball = family_pieces("sphere_pacman", {"mouth": 0.0})
    R = Rotation.random(random_state=1).as_matrix()
    u = np.array([0.36, -0.48, 0.8])
    assert ball.free(R, np.array([(2 + 1e-7) * u, (2 - 1e-7) * u])).tolist() == [True, False]
    # the pacman and its copy shifted by s along +x: the copy's back enters the mouth until the
    # circle where the balls' spheres meet (x = s/2, radius sqrt(1 - s^2/4)) touches the walls at
    # 30 degrees: s = sqrt(3). Gilbert's iterates reach an edge-on-sphere gap of 3e-4 in 32 steps,
    # 1e-4 in about 100
    P = family_pieces("sphere_pacman", MOUTH)
    s = math.sqrt(3.0)
    ex = np.array([1.0, 0.0, 0.0])
    z = np.array([(s + 3e-4) * ex, (s + 1e-4) * ex, (s - 1e-6) * ex])
    assert P.free(np.eye(3), z).tolist() == [True, False, False]
    assert P.free(np.eye(3), z, iterations=200).tolist() == [True, True, False]
    # turned by the half turn about x (a symmetry): the same contact
    Rx = Rotation.from_rotvec([math.pi, 0, 0]).as_matrix()
    assert P.free(Rx, z, iterations=200).tolist() == [True, True, False]


def test_pieces_contain_the_mesh_and_a_short_margin_leaks():
    import gmsh

    pac = family_surface("sphere_pacman", MOUTH, 0.15)
    P = pieces_for("auto", pac, "sphere_pacman", MOUTH)
    assert len(P) == 2 and 0 < P.margin < 1e-6  # mesh vertices on the analytic surface
    # a cube [-1, 1]^3 is not inside the unit ball: the margin must reach its corners
    cube = mesh_solid(lambda: [(3, gmsh.model.occ.addBox(-1, -1, -1, 2, 2, 2))], 0.5)
    ball = ConvexPieces(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)))
    assert ball.margin_needed(cube) == pytest.approx(math.sqrt(3) - 1)
    with pytest.raises(ValueError, match="margin"):
        ball.check(cube)
    # the copy turned 45 degrees about z at x = 2.1: its corner reaches x = 2.1 - sqrt(2) < 1, so the
    # cubes overlap; the short margin certifies it free (a leak), the needed one does not
    R = Rotation.from_rotvec([0, 0, math.pi / 4]).as_matrix()
    z = np.array([[2.1, 0.0, 0.0]])
    assert 2.1 - math.sqrt(2) < 1
    assert ball.free(R, z)[0]
    grown = pieces_for(ball, cube, None, None)
    grown.check(cube)
    assert not grown.free(R, z)[0]
    assert grown.free(R, np.array([[2 * math.sqrt(3) + 1e-6, 0.0, 0.0]]))[0]
    with pytest.raises(ValueError, match="pieces"):
        pieces_for("exact", pac, "sphere_pacman", MOUTH)
