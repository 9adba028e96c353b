"""The user's own grains: outlines and closed surfaces read from files, checked, normalized, and used
by accessibility (2D exact, 3D voxel) and by scenes (meshed by Gmsh, peridynamic and rigid grains).

Analytic answers: a convex polygon has I = A = 0; an L-shape's notch is wholly accessible
(I = 0, A = notch / hull = 1/7); a square ring of inner over outer side r/R has I = (r/R)^2; a
hand-written pacman polygon gives the family's I; a cube is convex in 3D. Mesh areas of polygons
equal the polygon's to round-off, as do the volumes of a cube and of a cube with a cubic cavity.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.accessibility.exact import accessibility
from perifem.cli import main
from perifem.shapes.user import ShapeFileError, cyclic_symmetry, read_polygon, read_shape, read_surface

SQUARE = [(0, 0), (2, 0), (2, 2), (0, 2)]
L_SHAPE = [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]
REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, name: str, ring, fmt: str) -> Path:
    """The ring (list of (x, y)) in one of the 2D formats."""
    closed = list(ring) + [ring[0]]
    path = tmp_path / name
    if fmt == "wkt":
        path = path.with_suffix(".wkt")
        path.write_text("POLYGON ((" + ", ".join(f"{x!r} {y!r}" for x, y in closed) + "))\n")
    elif fmt in ("geojson", "feature", "collection"):
        geom = {"type": "Polygon", "coordinates": [[list(map(float, p)) for p in closed]]}
        data = {"geojson": geom, "feature": {"type": "Feature", "properties": {}, "geometry": geom},
                "collection": {"type": "FeatureCollection",
                               "features": [{"type": "Feature", "properties": {}, "geometry": geom}]}}[fmt]
        path = path.with_suffix(".geojson")
        path.write_text(json.dumps(data))
    else:
        header = "x,y\n" if fmt == "csv_header" else "# no header\n"
        path = path.with_suffix(".csv")
        path.write_text(header + "".join(f"{x!r},{y!r}\n" for x, y in ring))
    return path


FORMATS = ("wkt", "geojson", "feature", "collection", "csv_header", "csv")


# --- 2D: reading and normalization --------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_gives_the_same_normalized_outline(tmp_path, fmt):
    shape = read_polygon(_write(tmp_path, "l", L_SHAPE, fmt))
    ref = read_polygon(_write(tmp_path, "ref", L_SHAPE, "wkt"))
    assert shape.polygon.equals_exact(ref.polygon, 1e-15)
    # centroid of the L (area 3) and outer radius about it, in file units
    c = 5.0 / 6.0
    assert shape.centroid == pytest.approx([c, c], abs=1e-15)
    assert shape.scale == pytest.approx(math.hypot(2 - c, c), rel=1e-15)
    assert shape.measure == pytest.approx(3.0 / shape.scale**2, rel=1e-14)
    assert np.asarray(shape.polygon.centroid.coords[0]) == pytest.approx([0, 0], abs=1e-15)
    assert shape.polygon.exterior.is_ccw


def test_symmetry_is_found_about_the_centroid(tmp_path):
    from perifem.shapes.planar import cross

    assert read_polygon(_write(tmp_path, "sq", SQUARE, "csv")).symmetry == 4
    assert read_polygon(_write(tmp_path, "l", L_SHAPE, "csv")).symmetry == 1
    assert cyclic_symmetry(cross()) == 4


# --- 2D: accessibility --------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["wkt", "collection", "csv"])
def test_convex_and_l_shape_accessibility(tmp_path, fmt):
    square = read_polygon(_write(tmp_path, "sq", SQUARE, fmt))
    r = accessibility(square.polygon, symmetry=square.symmetry, coverage=False)
    assert r.inaccessibility == 0.0 and r.accessibility == pytest.approx(0.0, abs=1e-12)
    ell = read_polygon(_write(tmp_path, "l", L_SHAPE, fmt))
    r = accessibility(ell.polygon, symmetry=ell.symmetry, coverage=False)
    assert r.inaccessibility == pytest.approx(0.0, abs=1e-12)
    assert r.accessibility == pytest.approx(1.0 / 7.0, rel=1e-9)  # notch 1 over hull 3.5 (file units)


def test_square_ring_hole_is_inaccessible(tmp_path):
    path = tmp_path / "ring.wkt"
    path.write_text("POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (1 1, 1 3, 3 3, 3 1, 1 1))")
    shape = read_polygon(path)
    assert len(shape.polygon.interiors) == 1
    r = accessibility(shape.polygon, symmetry=shape.symmetry, coverage=False)
    assert r.inaccessibility == pytest.approx((2.0 / 4.0) ** 2, rel=1e-9)


def test_square_ring_certified_bracket_through_the_cli(tmp_path, capsys):
    """The CLI's default (certified) method on a file: the bracket holds I = (r/R)^2 = 1/4."""
    path = tmp_path / "ring.wkt"
    path.write_text("POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (1 1, 1 3, 3 3, 3 1, 1 1))")
    assert main(["accessibility", "--polygon", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    lo, hi = out["bracket"]["inaccessibility"]
    assert lo - 1e-12 <= 0.25 <= hi + 1e-12 and hi - lo <= 1e-3


def _pacman_ring(mouth: float, resolution: int) -> list[tuple[float, float]]:
    """The apex and the arc of a unit pacman, written out vertex by vertex."""
    n = math.ceil(resolution * (2 * math.pi - mouth) / (2 * math.pi) - 1e-9)
    angles = [mouth / 2 + k * (2 * math.pi - mouth) / n for k in range(n + 1)]
    return [(math.cos(t), math.sin(t)) for t in angles] + [(0.0, 0.0)]


def test_hand_written_pacman_matches_the_family_through_the_cli(tmp_path, capsys):
    path = _write(tmp_path, "pacman", _pacman_ring(math.pi / 3, 64), "csv_header")
    # the same 64-gon both ways: the per-rotation method (the certified default brackets the
    # family's true circular arcs instead, so its value differs from the polygon's)
    assert main(["accessibility", "--polygon", str(path), "--method", "sampled", "--json", "--no-coverage"]) == 0
    user = json.loads(capsys.readouterr().out)
    assert main(["accessibility", "pacman", "--set", "mouth=60deg", "--resolution", "64", "--method", "sampled",
                 "--json", "--no-coverage", "--no-arc-check"]) == 0
    family = json.loads(capsys.readouterr().out)
    assert set(user) == set(family)
    assert user["inaccessibility"] > 1e-3
    for key in ("inaccessibility", "accessibility"):
        assert user[key] == pytest.approx(family[key], rel=1e-7), key
    assert user["grain_area"] / user["hull_area"] == pytest.approx(family["grain_area"] / family["hull_area"],
                                                                   rel=1e-12)


# --- 2D: defects --------------------------------------------------------------------------------
POLYGON_DEFECTS = [
    ("bow.csv", "0,0\n2,0\n0,2\n2,2\n", "self-intersecting boundary at (1, 1)"),
    ("touch.wkt", "POLYGON ((0 0, 2 0, 2 2, 1 0, 0 2, 0 0))", "touches itself at (1, 0)"),
    ("two.wkt", "MULTIPOLYGON (((0 0, 1 0, 1 1, 0 0)), ((3 3, 4 3, 4 4, 3 3)))", "several parts"),
    ("two.geojson", json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}] * 2}),
     "several parts: a FeatureCollection of 2 features"),
    ("cut.wkt", "POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (2 0, 4 2, 2 4, 0 2, 2 0))", "several parts: the holes cut"),
    ("out.wkt", "POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (5 5, 5 6, 6 6, 6 5, 5 5))", "hole lies outside the outline"),
    ("line.csv", "0,0\n1,1\n3,3\n", "zero area"),
    ("few.csv", "0,0\n1,0\n0,0\n", "too few vertices: the outline has 2 distinct vertices"),
    ("nan.csv", "x,y\n0,0\n1,nan\n1,1\n", "line 3: y = nan is not finite"),
    ("nan.wkt", "POLYGON ((0 0, 1 0, NaN 1, 0 0))", "vertex 3 of the outline is not finite"),
    ("text.csv", "x,y\n0,0\n1,zero\n1,1\n", "line 3: 'zero' is not a number"),
    ("header.csv", "u,v\n0,0\n1,0\n1,1\n", "must name the columns x and y"),
    ("line.geojson", json.dumps({"type": "LineString", "coordinates": [[0, 0], [1, 1]]}), "expected a Polygon"),
    ("grain.txt", "0,0\n1,0\n1,1\n", "unknown shape-file extension '.txt'"),
]


@pytest.mark.parametrize("name, text, defect", POLYGON_DEFECTS, ids=[d[0] for d in POLYGON_DEFECTS])
def test_polygon_defects_name_the_file_and_the_defect(tmp_path, name, text, defect):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ShapeFileError) as err:
        read_shape(path)
    assert str(err.value).startswith(f"{path}: ") and defect in str(err.value)


def test_cli_reports_a_bad_polygon(tmp_path, capsys):
    path = tmp_path / "bow.csv"
    path.write_text("0,0\n2,0\n0,2\n2,2\n")
    assert main(["accessibility", "--polygon", str(path)]) == 2
    assert "bow.csv: self-intersecting boundary at (1, 1)" in capsys.readouterr().err


# --- 3D -----------------------------------------------------------------------------------------
CUBE_POINTS = 2.0 * np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
CUBE_QUADS = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
CUBE_TRIS = np.vstack([CUBE_QUADS[:, [0, 1, 2]], CUBE_QUADS[:, [0, 2, 3]]])
CUBE_VOLUME = 8.0 / (3.0 * math.sqrt(3.0))  # the cube of outer radius 1: half-side 1/sqrt(3)


def _mesh(path: Path, points, cells, **kw) -> Path:
    import meshio

    meshio.write(path, meshio.Mesh(np.asarray(points, dtype=float), cells), **kw)
    return path


@pytest.mark.parametrize("name, cells, kw", [
    ("cube.stl", [("triangle", CUBE_TRIS)], {}),
    ("cube_inward.stl", [("triangle", CUBE_TRIS[:, ::-1])], {}),
    ("cube.obj", [("quad", CUBE_QUADS)], {}),
    ("cube.msh", [("triangle", CUBE_TRIS)], {"file_format": "gmsh22", "binary": False}),
])
def test_cube_in_every_format(tmp_path, name, cells, kw):
    shape = read_surface(_mesh(tmp_path / name, CUBE_POINTS, cells, **kw))
    assert len(shape.points) == 8 and len(shape.triangles) == 12 and shape.cavities == 0
    assert shape.centroid == pytest.approx([1, 1, 1], abs=1e-14)
    assert shape.scale == pytest.approx(math.sqrt(3.0), rel=1e-14)
    assert shape.measure == pytest.approx(CUBE_VOLUME, rel=1e-13)  # outward after reading, whatever the file


def test_cube_is_convex_through_the_cli(tmp_path, capsys):
    path = _mesh(tmp_path / "cube.stl", CUBE_POINTS, [("triangle", CUBE_TRIS)])
    assert main(["accessibility", "--dim", "3", "--mesh", str(path), "--voxel-size", "0.15", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["method"] == "fft3d" and r["inaccessibility"] == 0.0 and r["inaccessibility_bracket"] == [0.0, 0.0]


def test_extruded_cross_surface_file_matches_the_family(tmp_path):
    """The family's own Gmsh surface, written to OBJ and read back, gives the family's voxel result
    (the file is rescaled to unit outer radius: the voxel side follows)."""
    from perifem.accessibility.fft3d import accessibility_3d
    from perifem.accessibility.voxel import SurfaceMesh, family_surface

    surf = family_surface("extruded_cross", {}, mesh_size=0.3)
    shape = read_surface(_mesh(tmp_path / "cross.obj", surf.points, [("triangle", surf.triangles)]))
    assert shape.scale == pytest.approx(surf.rho, rel=1e-12)
    h, opts = 0.1, {"bracket": False, "rotations": "z:4", "symmetry": None}  # quarter turns about z: fast
    family = accessibility_3d(surf, voxel_size=h, **opts)
    user = accessibility_3d(SurfaceMesh(shape.points, shape.triangles), voxel_size=h / shape.scale, **opts)
    assert family.inaccessibility > 0
    assert user.inaccessibility == pytest.approx(family.inaccessibility, rel=1e-9)
    assert user.grain_area * shape.scale**3 == pytest.approx(family.grain_area, rel=1e-9)


def _cube_with_cavity(tmp_path: Path) -> Path:
    inner = 0.5 + CUBE_POINTS / 4  # side 0.5 inside side 2
    return _mesh(tmp_path / "hollow.obj", np.vstack([CUBE_POINTS, inner]),
                 [("triangle", np.vstack([CUBE_TRIS, CUBE_TRIS + 8]))])


def test_cavity_is_part_of_the_grain(tmp_path):
    shape = read_surface(_cube_with_cavity(tmp_path))
    assert shape.cavities == 1
    assert shape.measure * shape.scale**3 == pytest.approx(8.0 - 0.125, rel=1e-13)


def _tetra(points) -> list:
    return [("triangle", np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]))]


SURFACE_DEFECTS = [
    ("open.stl", CUBE_POINTS, [("triangle", CUBE_TRIS[:-1])], "open surface: the edge"),
    ("flip.obj", CUBE_POINTS, [("triangle", np.vstack([CUBE_TRIS[:1, ::-1], CUBE_TRIS[1:]]))],
     "inconsistent orientation: triangles"),
    ("fin.obj", np.vstack([CUBE_POINTS, [[3.0, 3.0, 0.0]]]),
     [("triangle", np.vstack([CUBE_TRIS, [[0, 4, 8], [4, 0, 8]]]))], "non-manifold edge (0, 0, 0) - (2, 0, 0)"),
    ("kiss.obj", np.vstack([CUBE_POINTS, CUBE_POINTS + 2]), [("triangle", np.vstack([CUBE_TRIS, CUBE_TRIS + 8]))],
     "non-manifold vertex (2, 2, 2)"),
    ("apart.stl", np.vstack([CUBE_POINTS, CUBE_POINTS + 5]), [("triangle", np.vstack([CUBE_TRIS, CUBE_TRIS + 8]))],
     "several parts: 2 separate closed surfaces"),
    ("flat.obj", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], _tetra(None), "zero volume"),
    ("few.obj", CUBE_POINTS[:3], [("triangle", np.array([[0, 1, 2], [0, 2, 1]]))], "too few vertices: 3"),
    ("nan.obj", np.vstack([CUBE_POINTS[:3], [[np.nan, 0, 1]]]), _tetra(None), "vertex 3 is not finite"),
    ("solid.msh", CUBE_POINTS[:4], [("tetra", np.array([[0, 1, 2, 3]]))],
     "a volume mesh (tetra) without its surface triangles"),
    ("grain.vtk", CUBE_POINTS, [("triangle", CUBE_TRIS)], "unknown shape-file extension '.vtk'"),
]


@pytest.mark.parametrize("name, points, cells, defect", SURFACE_DEFECTS, ids=[d[0] for d in SURFACE_DEFECTS])
def test_surface_defects_name_the_file_and_the_defect(tmp_path, name, points, cells, defect):
    kw = {"file_format": "gmsh22", "binary": False} if name.endswith(".msh") else {}
    path = _mesh(tmp_path / name, points, cells, **kw)
    with pytest.raises(ShapeFileError) as err:
        read_shape(path)
    assert str(err.value).startswith(f"{path}: ") and defect in str(err.value)


def test_cavity_with_an_island_is_several_parts(tmp_path):
    island = 0.7 + CUBE_POINTS / 20  # inside the cavity [0.5, 1]^3
    path = _mesh(tmp_path / "island.obj", np.vstack([CUBE_POINTS, 0.5 + CUBE_POINTS / 4, island]),
                 [("triangle", np.vstack([CUBE_TRIS, CUBE_TRIS + 8, CUBE_TRIS + 16]))])
    with pytest.raises(ShapeFileError, match="lies inside a cavity"):
        read_surface(path)


# --- meshing ------------------------------------------------------------------------------------
def test_meshes_keep_the_polygon_area_and_the_polyhedron_volume(tmp_path):
    from perifem.mesh.grain import mesh_shape

    size = 1e-3
    ell = read_polygon(_write(tmp_path, "l", L_SHAPE, "csv"))
    ref = mesh_shape(ell, size=size, h=0.15 * size)
    assert ref.dim == 2 and ref.measure() == pytest.approx(3.0 * (size / ell.scale) ** 2, rel=1e-12)
    ring_path = tmp_path / "ring.wkt"
    ring_path.write_text("POLYGON ((0 0, 4 0, 4 4, 0 4, 0 0), (1 1, 1 3, 3 3, 3 1, 1 1))")
    ring = read_polygon(ring_path)
    assert mesh_shape(ring, size=size, h=0.2 * size).measure() == pytest.approx(12.0 * (size / ring.scale) ** 2,
                                                                                   rel=1e-12)
    for shape, exact in [(read_surface(_mesh(tmp_path / "cube.stl", CUBE_POINTS, [("triangle", CUBE_TRIS)])), 8.0),
                         (read_surface(_cube_with_cavity(tmp_path)), 8.0 - 0.125)]:
        ref = mesh_shape(shape, size=size, h=0.3 * size)
        assert ref.dim == 3 and ref.measure() == pytest.approx(exact * (size / shape.scale) ** 3, rel=1e-12)
        assert ref.exact_measure == pytest.approx(ref.measure(), rel=1e-12)


def test_curved_surface_remeshing_converges_to_the_polyhedron(tmp_path):
    """A sphere pacman surface written to STL is remeshed at h (patches split at sharp edges):
    the tetrahedral volume converges to the polyhedron's at second order in h (chords of the
    curved patches)."""
    from perifem.accessibility.voxel import family_surface
    from perifem.mesh.grain import mesh_shape

    surf = family_surface("sphere_pacman", {"mouth": "60deg"}, mesh_size=0.15)
    shape = read_surface(_mesh(tmp_path / "sphere_pacman.stl", surf.points, [("triangle", surf.triangles)]))
    assert shape.measure * shape.scale**3 == pytest.approx(surf.volume, rel=1e-6)  # STL stores float32
    errors = [abs(mesh_shape(shape, size=1.0, h=h).measure_error()) for h in (0.2, 0.1)]
    assert errors[1] < 0.01 and errors[0] / errors[1] > 3.0


# --- scenes -------------------------------------------------------------------------------------
def _scene(shape_file: str, model: str, dim: int = 2, **grain) -> dict:
    return {
        "packing": {"dim": dim, "container": [-0.005] * dim + [0.005] * dim},
        "model": {"kind": model},
        "materials": {"stiff": {"rho": 1200.0, "K": 2.0e9}},
        "grains": [{"name": "grain", "shape_file": shape_file, "size": 1e-3, "mesh_size": 2.5e-4 * (dim - 1),
                    "material": "stiff", "placement": "one.csv", **grain}],
        "loads": {"gravity": [0.0] * (dim - 1) + [-9.81]},
        "time": {"steps": 10},
        "contact": {"zeta_from": "formula"},
        "output": {"xdmf": False, "png": False},
    }


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("model", ["peridynamic", "rigid"])
def test_shape_file_grain_falls_freely(tmp_path, model, dim):
    """One grain from a file (2D: an L-shape CSV; 3D: a cube STL), no contact: its momentum after t
    is its mass (rho times the polygon's area or the cube's volume at size) times g t, so the
    mesh carries exactly that area or volume."""
    from perifem.scene.load import validate
    from perifem.solver.run import run_scene

    if dim == 2:
        name, measure = _write(tmp_path, "ell", L_SHAPE, "csv_header").name, 3.0
        (tmp_path / "one.csv").write_text("x,y,theta\n0.0,0.0,0.3\n")
    else:
        name, measure = _mesh(tmp_path / "cube.stl", CUBE_POINTS, [("triangle", CUBE_TRIS)]).name, 8.0
        (tmp_path / "one.csv").write_text("x,y,z,qw,qx,qy,qz\n0,0,0,0.9,0.3,0.2,0.1\n")
    scene = validate(_scene(name, model, dim), base_dir=tmp_path)
    s = run_scene(scene, tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    mass = 1200.0 * measure * (1e-3 / read_shape(tmp_path / name).scale) ** dim
    assert s["steps"] == 10 and s["model"] == model
    expected = [0.0] * (dim - 1) + [-9.81 * mass * s["simulated_time"]]
    assert s["momentum_final"] == pytest.approx(expected, rel=1e-9, abs=1e-12 * abs(expected[-1]))


@pytest.mark.mpi
def test_shape_file_grains_on_two_ranks(tmp_path_factory):
    """Two L-shaped grains from a file, far apart, falling: the same analytic momentum on any
    number of ranks (the file is read on every rank, meshed on one)."""
    from perifem.scene.load import validate
    from perifem.solver.run import run_scene

    comm = MPI.COMM_WORLD
    base = Path(comm.bcast(str(tmp_path_factory.mktemp("user_mpi")) if comm.rank == 0 else None))
    if comm.rank == 0:
        _write(base, "ell", L_SHAPE, "wkt")
        (base / "one.csv").write_text("x,y,theta\n-0.003,0.0,0.3\n0.003,0.0,2.0\n")
    comm.barrier()
    s = run_scene(validate(_scene("ell.wkt", "peridynamic"), base_dir=base), base / "out", quiet=True, comm=comm)
    mass = 2 * 1200.0 * 3.0 * (1e-3 / read_polygon(base / "ell.wkt").scale) ** 2
    assert s["grains"] == 2
    assert s["momentum_final"] == pytest.approx([0.0, -9.81 * mass * s["simulated_time"]], rel=1e-9,
                                                abs=1e-12 * 9.81 * mass * s["simulated_time"])


def test_scene_validation_of_shape_files(tmp_path):
    from perifem.scene import SceneError
    from perifem.scene.load import validate

    _write(tmp_path, "ell", L_SHAPE, "csv")
    (tmp_path / "bow.csv").write_text("0,0\n2,0\n0,2\n2,2\n")
    (tmp_path / "one.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    _mesh(tmp_path / "cube.stl", CUBE_POINTS, [("triangle", CUBE_TRIS)])
    cases = [
        (_scene("ell.csv", "rigid", family="cross"),
         "grains[0].family and grains[0].shape_file are mutually exclusive"),
        (_scene("ell.csv", "rigid", params={"mouth": 1.0}), "grains[0].params applies to a family"),
        (_scene("bow.csv", "rigid"), "grains[0].shape_file = 'bow.csv': self-intersecting boundary at (1, 1)"),
        (_scene("cube.stl", "rigid"), "grains[0].shape_file = 'cube.stl' holds a 3D shape but packing.dim = 2"),
        (_scene("ell.csv", "rigid", 3), "grains[0].shape_file = 'ell.csv' holds a 2D shape but packing.dim = 3"),
        (_scene("missing.wkt", "rigid"), "grains[0].shape_file = 'missing.wkt': no such file"),
    ]
    for data, message in cases:
        with pytest.raises(SceneError) as err:
            validate(data, source="s.toml", base_dir=tmp_path)
        assert message in str(err.value) and err.value.key.startswith("grains[0].")
    neither = _scene("ell.csv", "rigid")
    del neither["grains"][0]["shape_file"]
    with pytest.raises(SceneError, match="give exactly one of grains\\[0\\].family or grains\\[0\\].shape_file"):
        validate(neither, base_dir=tmp_path)


def test_example_scene_validates_and_starts_in_free_fall(tmp_path):
    """The example scene builds, calibrates and steps (no grain touches anything in 50 steps: the
    momentum is that of free fall, -M g t with M = count rho |D| size^2)."""
    from perifem.scene import load_scene
    from perifem.solver.run import run_scene

    scene = load_scene(REPO / "experiments" / "scenes" / "user_shape.toml")
    g = scene.grains[0]
    assert g.family is None and g.shape_file.name == "hook.wkt" and g.count == 30
    s = run_scene(scene, tmp_path / "out", quiet=True, max_steps=50, comm=MPI.COMM_SELF)
    shape = read_polygon(g.shape_file)
    mass = g.count * scene.materials[g.material].rho * shape.polygon.area * g.size ** 2
    assert s["steps"] == 50 and s["contacts"] == 0
    assert s["momentum_final"][1] == pytest.approx(mass * scene.loads.gravity[1] * s["simulated_time"], rel=1e-9)
