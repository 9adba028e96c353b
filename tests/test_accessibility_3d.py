"""3D accessibility by voxel FFTs: samplers, voxelization, analytic cases, invariances, MPI.

Coarse voxels and few rotations keep the file fast; convergence is in experiments/.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from perifem.accessibility import rotations as rot
from perifem.accessibility.fft3d import accessibility_3d, detect_group
from perifem.accessibility.voxel import Solid, VoxelGrid, family_surface, mesh_solid

MESH = 0.1  # coarse surface meshes (the polyhedron is the geometry; sagitta ~1e-3)


@pytest.fixture(scope="module")
def ball():
    return family_surface("sphere_pacman", {"mouth": 0.0}, MESH)


@pytest.fixture(scope="module")
def pacman60():
    return family_surface("sphere_pacman", {"mouth": "60deg"}, MESH)


# --- rotation samplers ------------------------------------------------------------------------
def test_hopf_grid_is_uniform_and_nested():
    second = []
    for level in (0, 1, 2):
        R = rot.hopf_grid(level)
        assert R.shape == (72 * 8**level, 3, 3)
        assert np.allclose(np.einsum("kij,kil->kjl", R, R), np.eye(3))
        assert np.abs(R.mean(axis=0)).max() < 1e-12  # first moment of Haar measure (exact)
        second.append(np.abs((R**2).mean(axis=0) - 1 / 3).max())  # Haar: E[R_ij^2] = 1/3
    assert second[0] < 0.05 and second[2] < second[1] < second[0]
    n0, n1 = rot.hopf_nested(0), rot.hopf_nested(1)
    assert len(n1) == 72 + 576 and np.array_equal(n1[:72], n0)
    # HEALPix is equal-area: z of the pixel centres is uniform in [-1, 1] (up to the ring width)
    z = rot.healpix_centres(3)[:, 0]
    for z0 in (-0.9, -0.5, 0.1, 0.7):
        assert abs((z > z0).mean() - (1 - z0) / 2) < 2 / 32
    d0, _ = rot.estimate_covering_radius(rot.hopf_grid(0), probes=5000)
    d1, _ = rot.estimate_covering_radius(rot.hopf_grid(1), probes=5000)
    assert 0.35 < d1 / d0 < 0.65  # spacing halves per level


def test_super_fibonacci_and_symmetry_reduction():
    R = rot.super_fibonacci(3000)
    assert np.abs(R.mean(axis=0)).max() < 0.01
    assert np.allclose((R**2).mean(axis=0), 1 / 3, atol=0.01)
    G = rot.octahedral_group()
    assert len(G) == 24 and np.allclose(np.linalg.det(G), 1)
    red = rot.reduce_by_symmetry(R, G)
    assert abs(len(red) - 3000 / 24) < 25
    # the orbits of the kept samples are again uniform
    orbit = np.einsum("kij,gjl->kgil", red, G).reshape(-1, 3, 3)
    assert np.abs(orbit.mean(axis=0)).max() < 1e-12 + 1e-9
    # a half-turn group halves the set (generic Dirichlet centre: no ties on the Hopf grid)
    half = np.array([np.eye(3), np.diag([1.0, -1.0, -1.0])])
    assert len(rot.reduce_by_symmetry(rot.hopf_grid(0), half)) == 36


# --- voxelization -----------------------------------------------------------------------------
@pytest.mark.slow
def test_voxel_sets_are_conservative_and_volume_converges(ball):
    V = ball.volume
    assert abs(V - 4 * math.pi / 3) < 0.02  # polyhedral ball
    errs = []
    h = 0.1
    for fine in (1, 2, 4, 8):
        s = Solid(ball, h, reach=h, fine=fine)
        g = VoxelGrid(h, 13)
        errs.append(abs(s.weights(g).sum() * h**3 - V))
        assert errs[-1] <= 0.5 * ball.area * (h / fine) ** 2  # midpoint rule at spacing h / fine
        if fine != 2:  # box predicates need h/2 >= the lookup radius h_f sqrt(3)/2
            continue
        r = s.rasters(g, None, {"c": ("centre", 0.0), "in": ("inner", h / 2), "out": ("outer", h / 2)})
        assert np.all(r["in"] <= r["c"]) and np.all(r["c"] <= r["out"])
        # inner voxel boxes lie inside the unit ball (the polyhedron is inscribed), outer ones
        # include every voxel whose box reaches into the ball of radius 1 - sagitta
        c = g.coords
        corners = np.array(np.meshgrid(*[[-h / 2, h / 2]] * 3)).reshape(3, -1).T
        far = np.sqrt(((c[np.argwhere(r["in"])][:, None, :] + corners) ** 2).sum(axis=2)).max()
        assert far <= 1.0 + 1e-9
        X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
        near = np.sqrt(np.maximum(np.abs(X) - h / 2, 0) ** 2 + np.maximum(np.abs(Y) - h / 2, 0) ** 2
                       + np.maximum(np.abs(Z) - h / 2, 0) ** 2)  # distance of each box from 0
        assert np.all(r["out"][near < 0.98])
        assert r["in"].sum() * h**3 < V < r["out"].sum() * h**3
    assert errs[-1] < errs[0] / 10


def test_symmetry_detection(pacman60):
    s = Solid(pacman60, 0.06, reach=0.06, fine=2)
    G = detect_group(s)
    assert len(G) == 2 and np.allclose(G[1], np.diag([1.0, -1.0, -1.0]))  # the half turn about x


# --- analytic cases ---------------------------------------------------------------------------
def test_convex_solid_has_zero_inaccessibility(ball):
    import gmsh

    r = accessibility_3d(ball, 0.12, symmetry="full")
    lo, hi = r.inaccessibility_bracket
    assert r.extra["rotations_certified"] and r.rotations == 1
    assert lo <= 1e-3 and hi <= 1e-3 and r.inaccessibility == 0.0
    assert r.to_dict()["voxel_size"] == 0.12
    assert r.extra["correlation_dtype"] == "float64" and r.extra["correlation_roundoff"] < 1e-6
    # a box, with sampled rotations (group detected: the box's 4 rotations)
    box = mesh_solid(lambda: [(3, gmsh.model.occ.addBox(-0.5, -0.35, -0.25, 1.0, 0.7, 0.5))], 0.2)
    rb = accessibility_3d(box, 0.1, rotations="fibonacci:40")
    assert rb.extra["symmetry_order"] == 4
    assert rb.inaccessibility_bracket[0] <= 1e-9 and rb.inaccessibility_bracket[1] <= 1e-9
    assert rb.inaccessibility < 1e-9


def test_closed_shell_cavity(shell):
    exact = 0.6**3
    r = accessibility_3d(shell, 0.1, symmetry="full")
    lo, hi = r.inaccessibility_bracket
    assert lo - 3e-3 <= exact <= hi + 3e-3  # 3e-3: polyhedral sagitta of the two spheres
    assert hi - lo < 0.02
    assert abs(r.inaccessibility - exact) < 0.03
    # I from the inaccessible voxels, A from the covered ones, |D_c| from the grain voxels
    w = r.extra["hull_weight"]
    dc = ~(r.accessible | r.inaccessible) & (w > 0)
    assert math.isclose(r.accessibility + r.inaccessibility + w[dc].sum() / w.sum(), 1.0, abs_tol=1e-12)


@pytest.mark.slow
def test_extruded_ring_and_pacman_match_2d():
    """A prism ``S x [-d/2, d/2]`` moved by rotations about z and any translation: a copy that
    overlaps the slab in height must have a 2D-free cross-section, and every 2D-free placement
    at height offset 0 covers the whole column, so ``Acc ∩ H = Acc_2D(S) x [-d/2, d/2]`` with
    ``H = hull(S) x [-d/2, d/2]``: I and A equal the 2D values (z offsets add nothing)."""
    from perifem.accessibility.fft import accessibility_fft
    from perifem.shapes import get_family

    # ring prism, motions restricted to rotations about z (symmetries of the ring) + translations
    r = accessibility_3d("extruded_cshape", 0.06, rotations=rot.identity(),
                         params={"mouth": 0.0, "inner": 0.75, "depth": 1.0}, mesh_size=MESH)
    lo, hi = r.inaccessibility_bracket
    assert lo - 3e-3 <= 0.75**2 <= hi + 3e-3
    assert abs(r.inaccessibility - 0.75**2) < 0.03
    # pacman prism, 8 rotations about z vs the 2D FFT method at the same angles
    n = 8
    angles = (np.arange(n) + 0.5) * 2 * math.pi / n
    rs = rot.RotationSet(rot.axis_rotation((0, 0, 1), angles), None, "z")
    r3 = accessibility_3d("extruded_pacman", 0.07, rotations=rs,
                          params={"mouth": "60deg", "depth": 0.6}, mesh_size=MESH, symmetry=None)
    poly = get_family("pacman").make({"mouth": "60deg"}, resolution=128)
    r2 = accessibility_fft(poly, pixel=0.07, rotations=n, include_critical=False)
    lo3, hi3 = r3.extra["sampled_bracket"]
    lo2, hi2 = r2.inaccessibility_bracket
    # both brackets contain the 2D value restricted to these angles (see the module docstring)
    assert max(lo3, lo2) <= min(hi3, hi2)
    assert abs(r3.inaccessibility - r2.inaccessibility) < 0.05
    # certified path: 32 rotations about z cover the motions restricted to z rotations within
    # pi/32 (slack e = 2 rho sin(pi/64) < rho/2): both certified brackets contain the 2D I
    rc = accessibility_3d("extruded_pacman", 0.07, rotations=rot.about_axis(32),
                          params={"mouth": "60deg", "depth": 0.6}, mesh_size=MESH, symmetry=None)
    assert rc.extra["rotations_certified"] and rc.extra["rotation_slack"] > 0
    loc, hic = rc.inaccessibility_bracket
    assert loc <= hic and max(loc, lo2) <= min(hic, hi2)


def test_invariance_under_rotation_of_the_input(pacman60):
    Q = rot.super_fibonacci(7)[3]
    rs = rot.super_fibonacci(12)
    a = accessibility_3d(pacman60, 0.12, rotations=rot.RotationSet(rs, None, "a"), symmetry=None)
    b = accessibility_3d(pacman60.rotated(Q), 0.12, symmetry=None,
                         rotations=rot.RotationSet(np.einsum("ij,kjl,ml->kim", Q, rs, Q), None, "b"))
    assert abs(a.hull_area - b.hull_area) < 1e-9 and abs(a.grain_area - b.grain_area) < 1e-9
    la, ha = a.extra["sampled_bracket"]
    lb, hb = b.extra["sampled_bracket"]
    assert max(la, lb) <= min(ha, hb)
    assert abs(a.inaccessibility - b.inaccessibility) < 0.02
    assert abs(a.angular_coverage - b.angular_coverage) < 0.03


def test_writers(tmp_path, pacman60):
    import h5py

    from perifem.accessibility.cli3d import write_slices, write_xdmf

    r = accessibility_3d(pacman60, 0.15, rotations=rot.RotationSet(rot.super_fibonacci(4), None, "4"),
                         symmetry=None)
    xd, h5 = write_xdmf(tmp_path / "acc", r)
    n = r.extra["grid"].n
    with h5py.File(h5) as f:
        assert np.array_equal(f["inaccessible"][...], np.transpose(r.inaccessible, (2, 1, 0)).astype(np.uint8))
    root = ET.parse(xd).getroot()
    topo = root.find(".//Topology")
    assert topo.get("TopologyType") == "3DCoRectMesh" and topo.get("Dimensions") == f"{n + 1} {n + 1} {n + 1}"
    assert len(root.findall(".//Attribute")) >= 4
    assert write_slices(tmp_path / "s.png", r).stat().st_size > 1000


# --- MPI --------------------------------------------------------------------------------------
@pytest.mark.mpi
def test_serial_equals_mpi(pacman60):
    from mpi4py import MPI

    rs = rot.RotationSet(rot.super_fibonacci(6), None, "6")
    ref = accessibility_3d(pacman60, 0.15, rotations=rs, symmetry=None, comm=MPI.COMM_SELF)
    par = accessibility_3d(pacman60, 0.15, rotations=rs, symmetry=None, comm=MPI.COMM_WORLD)
    assert ref.inaccessibility == par.inaccessibility
    assert ref.inaccessibility_bracket == par.inaccessibility_bracket
    assert np.array_equal(ref.extra["coverage"], par.extra["coverage"], equal_nan=True)
    assert np.array_equal(ref.extra["accessible_lower"], par.extra["accessible_lower"])


# --- 3D sweeps (perifem accessibility sweep --dim 3) ------------------------------------------
SWEEP3 = dict(voxel_size=0.15, rotations="fibonacci:4", mesh_size=MESH)
MOUTHS = [math.radians(60), math.radians(90)]


def _single(mouth):
    return accessibility_3d("sphere_pacman", params={"mouth": mouth}, **SWEEP3)


def _same_row(row, r):
    lo, hi = r.inaccessibility_bracket
    assert (row["inaccessibility"], row["accessibility"], row["i_lower"], row["i_upper"]) == \
        (r.inaccessibility, r.accessibility, lo, hi)
    assert row["angular_coverage"] == r.angular_coverage and row["rotations"] == r.rotations
    assert row["voxel_size"] == r.voxel_size == SWEEP3["voxel_size"]


@pytest.mark.slow
def test_sweep_3d_equals_single_runs(tmp_path, capsys):
    import csv
    import json

    from perifem.accessibility.cli import _sweep
    from perifem.cli import build_parser, main

    argv = ["accessibility", "sweep", "sphere_pacman", "--dim", "3", "--param", "mouth", "--values", "60deg,90deg",
            "--voxel-size", "0.15", "--so3", "fibonacci:4", "--mesh-size", str(MESH), "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    singles = [_single(m) for m in MOUTHS]
    assert [r["value"] for r in rows] == MOUTHS
    for row, r in zip(rows, singles):
        _same_row(row, r)
    assert singles[1].inaccessibility < singles[0].inaccessibility  # a wider mouth admits more
    with open(tmp_path / "sphere_pacman_mouth.csv") as fh:
        table = list(csv.DictReader(fh))
    assert float(table[1]["inaccessibility"]) == rows[1]["inaccessibility"] and float(table[0]["voxel_size"]) == 0.15
    doc = json.loads((tmp_path / "sphere_pacman_mouth.json").read_text())
    assert doc["voxel_size"] == 0.15 and doc["method"] == "fft3d" and "voxel_size" in doc["columns"]
    assert doc["diagnostics"][0]["sampled_bracket"][1] == rows[0]["i_upper"]
    with pytest.raises(ValueError, match="--values or --from"):
        _sweep(build_parser().parse_args(argv + ["--from", "0deg"]))


@pytest.mark.slow
@pytest.mark.mpi
def test_sweep_3d_mpi_equals_serial():
    """2 values over 2 ranks (one value each), then 1 value over 2 ranks (its rotations split)."""
    from mpi4py import MPI

    from perifem.accessibility.sweep import run_sweep

    comm = MPI.COMM_WORLD
    for values in (MOUTHS, MOUTHS[:1]):
        par = run_sweep("sphere_pacman", "mouth", values, comm=comm, method="fft3d", **SWEEP3)
        if comm.Get_rank() != 0:
            assert par is None
            continue
        ser = run_sweep("sphere_pacman", "mouth", values, method="fft3d", **SWEEP3)
        assert par["groups"] == min(comm.Get_size(), len(values))
        assert par["rows"] == ser["rows"] and par["diagnostics"] == ser["diagnostics"]


# --- the paper's Gmsh/OCC boolean scan (baseline) ---------------------------------------------
@pytest.mark.slow
def test_gmsh_scan_baseline():
    from scipy.spatial import ConvexHull

    from perifem.accessibility.baseline3d import scan_family, translation_grid

    R = rot.super_fibonacci(1)
    ball = scan_family("sphere_pacman", {"mouth": 0.0}, R, step=1.0)
    assert ball.inaccessibility == 0.0 and math.isclose(ball.hull_area, 4 * math.pi / 3, rel_tol=1e-9)
    # copies of a unit ball overlap it exactly when |z| < 2 (OCC booleans, at any rotation)
    z = translation_grid(1.0, ball.extra["extent"])
    assert ball.extra["placements"] == len(z) and ball.extra["failed"] == 0
    assert ball.extra["free"] == int((np.linalg.norm(z, axis=1) >= 2).sum())
    pac = scan_family("sphere_pacman", {"mouth": "90deg"}, R, step=1.0)
    surf = family_surface("sphere_pacman", {"mouth": "90deg"}, 0.05)
    assert math.isclose(pac.hull_area, ConvexHull(surf.points).volume, rel_tol=2e-3)  # closed-form OCC hull
    assert math.isclose(pac.grain_area, (2 * math.pi - math.pi / 2) * 2 / 3, rel_tol=1e-9)
    assert 0.0 < pac.inaccessibility <= 1 - pac.grain_area / pac.hull_area + 1e-9
