"""Contact surfaces sampled from the contact radius (perifem.mesh.contact_surface) and their use
by rigid runs (contact.surface = "sampled")."""
import dataclasses
import math

import numpy as np
import pytest
from conftest import VALIDATION, build_scene, scene_data
from mpi4py import MPI

from perifem.mesh.cells import boundary_mask, lumped_volumes
from perifem.mesh.contact_surface import (contact_surface, contact_thickness, flat_contact_error, sample_boundary,
                                          spacing_for_accuracy)
from perifem.mesh.grain import mesh_grain
from perifem.scene.load import SceneError, load_scene
from perifem.solver.run import run_scene


def _ball(level: int) -> tuple[np.ndarray, np.ndarray]:
    """A tetrahedral mesh of the unit ball: an icosphere of ``level`` refinements joined to the centre."""
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    pts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        mid: dict = {}

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = pts[a] + pts[b]
                pts.append(p / np.linalg.norm(p))
                mid[key] = len(pts) - 1
            return mid[key]
        f = [tri for a, b, c in f for tri in ((a, m(a, b), m(c, a)), (b, m(b, c), m(a, b)), (c, m(c, a), m(b, c)),
                                               (m(a, b), m(b, c), m(c, a)))]
    points = np.vstack([np.zeros(3), np.array(pts)])
    return points, np.array([(0, a + 1, b + 1, c + 1) for a, b, c in f])


def test_disk_perimeter_is_kept_and_converges_with_the_mesh():
    errors = []
    for h in (2e-4, 1e-4, 5e-5):
        ref = mesh_grain("circle", size=1e-3, h=h)
        p, w = sample_boundary(ref.points, ref.cells, 0.3e-4)
        mask = boundary_mask(ref.cells, len(ref.points))
        b = ref.points[mask]
        order = np.argsort(np.arctan2(b[:, 1], b[:, 0]))
        polygon = float(np.linalg.norm(np.diff(np.vstack([b[order], b[order][:1]]), axis=0), axis=1).sum())
        assert w.sum() == pytest.approx(polygon, rel=1e-12)  # the samples stand for the mesh boundary exactly
        gaps = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
        assert gaps.max() <= 0.3e-4 * (1 + 1e-9)  # at most the spacing apart along the outline
        assert np.allclose(np.linalg.norm(p, axis=1), 1e-3, atol=1e-3 * (h / 1e-3) ** 2)  # on the outline
        errors.append(abs(w.sum() - 2 * math.pi * 1e-3) / (2 * math.pi * 1e-3))
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5  # second order in h


def test_hexagon_corners_are_samples():
    ref = mesh_grain("hexagon", size=1e-3, h=1e-4)
    p, w = sample_boundary(ref.points, ref.cells, 0.7e-4)
    b = ref.points[boundary_mask(ref.cells, len(ref.points))]
    c = b.mean(axis=0)
    corners = b[np.argsort(np.linalg.norm(b - c, axis=1))[-6:]]  # the six vertices: farthest from the centre
    for corner in corners:
        assert np.linalg.norm(p - corner, axis=1).min() < 1e-12
    side = np.linalg.norm(corners - c, axis=1).mean()  # a regular hexagon: side = circumradius
    assert w.sum() == pytest.approx(6 * side, rel=1e-9)


def test_sphere_area_is_kept_and_converges():
    errors = []
    for level in (1, 2, 3):
        points, cells = _ball(level)
        p, w = sample_boundary(points, cells, 0.1)
        tri = points[np.sort(cells[:, 1:], axis=1)]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        assert w.sum() == pytest.approx(area, rel=1e-12)
        assert np.all(np.linalg.norm(p, axis=1) <= 1 + 1e-12) and len(p) >= area / 0.1**2
        errors.append(abs(area - 4 * math.pi) / (4 * math.pi))
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5


def test_contact_volume_is_the_mesh_boundary_volume():
    ref = mesh_grain("cross", {"hook": 0.5, "arm": 1.0, "width": 0.25}, size=1e-3, h=1e-4)
    mask = boundary_mask(ref.cells, len(ref.points))
    s = contact_surface(ref.points, ref.cells, 0.95e-4, 0.05)
    assert s.volume.sum() == pytest.approx(lumped_volumes(ref.points, ref.cells)[mask].sum(), rel=1e-12)
    assert contact_thickness(ref.points, ref.cells) == pytest.approx(s.volume.sum() / s.measure.sum(), rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_flat_contact_error_converges_and_sets_the_spacing(dim):
    errors = [flat_contact_error(c, 0.5, dim) for c in (0.4, 0.2, 0.1, 0.05)]
    assert errors[-1] < 2e-3 and errors[-1] < errors[0] / 10
    s = spacing_for_accuracy(1e-4, 0.05, 0.5, dim)
    assert flat_contact_error(s / 1e-4, 0.5, dim) <= 0.05
    assert spacing_for_accuracy(1e-4, 0.01, 0.5, dim) < s  # a tighter tolerance, a finer surface


def test_sampled_surface_needs_the_adaptive_step():
    data = scene_data(VALIDATION / "two_grain_collision.toml", {"contact.surface": "sampled"})
    with pytest.raises(SceneError, match=r"contact\.surface"):
        build_scene(data)
    data = scene_data(VALIDATION / "two_grain_collision.toml",
                      {"contact.surface": "sampled", "time.adaptive": True, "contact.surface_tolerance": 1.0})
    with pytest.raises(SceneError, match=r"contact\.surface_tolerance"):
        build_scene(data)


def test_collision_with_the_sampled_surface(tmp_path):
    """Head-on disks on their sampled surfaces: the calibrated restitution (4 %, the step noise of
    the fixed-step run) and momentum to round-off."""
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    scene = dataclasses.replace(scene, contact=dataclasses.replace(scene.contact, surface="sampled",
                                                                   surface_tolerance=0.05),
                                time=dataclasses.replace(scene.time, adaptive=True, adaptive_safety=0.35,
                                                         steps=None, t_end=3e-4))
    s = run_scene(scene, tmp_path, quiet=True, comm=MPI.COMM_SELF)
    v = np.array(s["grain_velocity_final"])
    assert v[1, 0] - v[0, 0] == pytest.approx(0.5, rel=0.04)
    assert np.abs(np.array(s["momentum_final"])).max() < 1e-12
    assert s["penetration_ok"]
