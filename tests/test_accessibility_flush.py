"""The flush cover of :mod:`perifem.accessibility.flush`: every voxel it decides lies in a copy of the
meshed grain that is free, checked on the meshes themselves (winding numbers), not on the pieces."""
from __future__ import annotations

import math

import numpy as np
import pytest

from perifem.accessibility.fft3d import volumes
from perifem.accessibility.flush import SQRT2, flush_cover, inner_radii
from perifem.accessibility.pieces import pieces_for
from perifem.accessibility.rotations import face_to_face
from perifem.accessibility.voxel import Solid, VoxelGrid, family_surface

PARAMS = {"mouth": "60deg"}


def winding(surf, x: np.ndarray) -> np.ndarray:
    """Winding numbers of the closed mesh ``surf`` at points ``x`` (n, 3) (Van Oosterom and Strackee)."""
    tri = surf.points[surf.triangles]
    a, b, c = (tri[None, :, k, :] - x[:, None, :] for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    num = np.einsum("ntd,ntd->nt", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ntd,ntd->nt", a, b) * lc + np.einsum("ntd,ntd->nt", b, c) * la
           + np.einsum("ntd,ntd->nt", c, a) * lb)
    return 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * math.pi)


@pytest.fixture(scope="module")
def pacman():
    surf = family_surface("sphere_pacman", PARAMS, 0.15)
    return surf, pieces_for("auto", surf, "sphere_pacman", PARAMS)


def test_face_rotations_turn_the_copy_face_against_the_grain_face():
    rng = np.random.default_rng(3)
    for a, b in [rng.normal(size=(2, 3)), [[1.0, 0, 0], [1.0, 0, 0]], [[1.0, 0, 0], [-1.0, 0, 0]]]:
        a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
        Rs = face_to_face(a, b, 6)  # the rotations the flush cover uses
        assert all(np.allclose(R @ a, -b, atol=1e-14) and np.allclose(R.T @ R, np.eye(3), atol=1e-14) for R in Rs)
        spins = [math.acos(np.clip((np.trace(Rs[0].T @ R) - 1) / 2, -1, 1)) for R in Rs]
        assert spins == pytest.approx([0, math.pi / 3, 2 * math.pi / 3, math.pi, 2 * math.pi / 3, math.pi / 3], abs=1e-7)


def test_inner_radii_of_the_meshed_sphere(pacman):
    surf, P = pacman
    r = inner_radii(P, surf)
    # the sagitta of triangles of side about the mesh size 0.15: 1 - r ~ 0.15^2 / 6
    assert np.all((r < 1.0) & (r > 1.0 - 0.15**2))
    off = type(surf)(surf.points * np.where(np.arange(len(surf.points)) == 7, 1.01, 1.0)[:, None], surf.triangles)
    with pytest.raises(ValueError, match="off the sphere"):
        inner_radii(P, off)


@pytest.mark.slow
def test_flush_cover_lies_in_free_copies_of_the_mesh(pacman):
    surf, P = pacman
    h = 0.1
    grid = VoxelGrid(h, 12)
    w_D, w_H, _, _ = volumes(Solid(surf, h, reach=h, fine=2), grid)
    free = np.clip(w_H - w_D, 0.0, None)
    witnesses: dict = {}
    stats: dict = {}
    w = flush_cover(P, surf, grid, free > 0, free, spins=8, witnesses=witnesses, stats=stats)
    covered = np.flatnonzero(w.ravel() > 0)
    assert len(covered) > 40 and set(covered) == set(witnesses)  # the layer along both mouth planes
    assert 0 < stats["flush_free"] < stats["flush_tested"]
    lost = free.ravel()[covered] - w.ravel()[covered]  # only the slice under the lifted copy
    assert np.all((lost >= 0) & (lost <= SQRT2 * 1e-6 / h + 1e-15))
    # every point of the voxel lies in its copy or in the grain (a voxel straddling the face has its
    # grain side in the grain); the copy and the grain share no interior point (lattice points of
    # each inside the other, and every vertex of each outside the other)
    corners = np.stack(np.meshgrid(*[[-0.5, 0.0, 0.5]] * 3, indexing="ij"), axis=-1).reshape(27, 3) * h
    lattice = np.stack(np.meshgrid(*[np.linspace(-1, 1, 15)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    inside_grain = lattice[winding(surf, lattice) > 0.5]
    rng = np.random.default_rng(0)
    for k in rng.choice(covered, size=12, replace=False):
        R, z = witnesses[int(k)]
        centre = grid.coords[np.array(np.unravel_index(k, free.shape))]
        in_copy = winding(surf, (centre + corners - z) @ R) > 0.5  # in the copy's own frame
        assert np.all(in_copy | (winding(surf, centre + corners) > 0.5)) and in_copy.any()
        copy_pts = inside_grain @ R.T + z
        assert np.all(winding(surf, copy_pts) < 0.5)
        assert np.all(winding(surf, (inside_grain - z) @ R) < 0.5)
        assert np.all(winding(surf, surf.points @ R.T + z) < 0.5 + 1e-6)


def test_flush_cover_needs_half_balls_about_one_centre(pacman):
    from perifem.accessibility.flush import applies
    from perifem.accessibility.pieces import ConvexPieces

    surf, P = pacman
    assert applies(P) and not applies(None)
    moved = ConvexPieces(P.centres + [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], P.radii, P.normals, P.margin)
    ball = ConvexPieces(np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)))
    assert not applies(moved) and not applies(ball)
    grid = VoxelGrid(0.2, 6)
    with pytest.raises(ValueError, match="one centre"):
        flush_cover(moved, surf, grid, np.ones((13,) * 3, bool), np.ones((13,) * 3))
