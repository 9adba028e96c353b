"""3D shape families (Gmsh OCC): exact volumes, extents, symmetry orders, parameter checks."""
import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from perifem.shapes import families, get_family
from perifem.shapes.planar import occ_surface
from perifem.shapes.solids import BRANCH_MIN_ANGLE, branch_frames, extrude

CASES = [
    ("sphere_pacman", {}), ("sphere_pacman", {"mouth": 0.0}), ("sphere_pacman", {"mouth": "90deg"}),
    ("sphere_pacman", {"mouth": 5.0}),
    ("dumbbell", {}), ("dumbbell", {"neck": 0.5, "hand": 0.8, "width": 0.8, "thickness": 0.3}),
    ("dumbbell", {"width": 0.25, "thickness": 0.25}),
    *[("branched_cube", {"n_branches": n}) for n in (2, 4, 6, 8)],
    ("branched_cube", {"n_branches": 6, "length": 1.2, "thickness": 0.3, "body": 0.5, "cap_angle": "44deg"}),
    ("branched_cube", {"n_branches": 4, "thickness": 0.1, "body": 0.2, "cap_angle": "15deg"}),
    *[("branched_sphere", {"n_branches": n}) for n in (2, 4, 6, 8)],
    ("branched_sphere", {"n_branches": 4, "thickness": 0.3, "body": 0.4, "cap_angle": "45deg"}),
    ("branched_sphere", {"n_branches": 8, "length": 0.8, "thickness": 0.1, "body": 0.3, "cap_angle": "10deg"}),
    ("extruded_pacman", {}), ("extruded_pacman", {"mouth": 0.0, "depth": 2.0}),
    ("extruded_cshape", {}), ("extruded_cshape", {"mouth": "90deg", "inner": 0.5, "depth": 0.1}),
    ("extruded_cross", {}), ("extruded_cross", {"hook": 0.5, "arm": 0.8, "width": 0.2, "depth": 1.0}),
]


@pytest.fixture(scope="module")
def gmsh_session():
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("Geometry.OCCBoundsUseStl", 1)  # OCC's default boxes of curved faces are loose
    yield gmsh
    gmsh.finalize()


@pytest.fixture
def model(gmsh_session):
    gmsh_session.model.add("solid")
    yield gmsh_session
    gmsh_session.model.remove()


def _closure(gmsh, dimtags):
    """The entities of ``dimtags`` and everything on their boundaries."""
    keep, cur = set(dimtags), list(dimtags)
    for _ in range(3):
        cur = list({(d, abs(t)) for d, t in gmsh.model.getBoundary(cur, combined=False, oriented=False)})
        keep |= set(cur)
    return keep


def _outer_radius(name, p):
    """Documented outer radius (see perifem.shapes.solids)."""
    if name == "sphere_pacman":
        return 1.0
    if name == "dumbbell":
        return math.hypot(p["neck"] / 2 + p["thickness"], p["hand"] / 2, p["width"] / 2)
    if name == "branched_sphere":
        return p["length"]
    if name == "branched_cube":
        return max(p["length"] * math.sqrt(1 + 2 * math.tan(p["cap_angle"]) ** 2), math.sqrt(3) * p["body"])
    planar = {"pacman": 1.0, "cshape": 1.0}.get(name.removeprefix("extruded_"))
    if planar is None:  # cross: corner of a cap
        planar = math.hypot(p["arm"] + p["width"], p["hook"] / 2)
    return math.hypot(planar, p["depth"] / 2)


def test_registry_lists_3d_families():
    names = {f.name for f in families(3)}
    assert names == {"sphere_pacman", "dumbbell", "branched_cube", "branched_sphere",
                     "extruded_pacman", "extruded_cshape", "extruded_cross"}
    for fam in families(3):
        assert fam.dim == 3 and not fam.convex
        fam.resolve({})  # the defaults satisfy the joint constraints


@pytest.mark.parametrize("name,params", CASES)
def test_one_solid_with_exact_volume_and_radius(model, name, params):
    fam = get_family(name)
    out = fam.make(params)
    assert len(out) == 1 and out[0][0] == 3
    assert set(model.model.getEntities()) == _closure(model, out)  # nothing else was added
    exact = fam.exact_measure(params)
    assert model.model.occ.getMass(*out[0]) == pytest.approx(exact, rel=1e-6)
    radius = _outer_radius(name, fam.resolve(params))
    vertices = np.array([model.model.getValue(0, t, []) for _, t in model.model.getEntities(0)])
    assert np.linalg.norm(vertices, axis=1).max() == pytest.approx(radius, rel=1e-9)  # attained at vertices
    box = np.array(model.model.occ.getBoundingBox(*out[0]))
    assert np.all(np.abs(box) <= radius + 0.02)  # STL-based box: about 1e-2 accurate
    assert np.abs(box[:3] + box[3:]).max() < 0.03 or name.endswith(("pacman", "cshape"))  # centred


def test_extents_of_simple_families(model):
    occ = model.model.occ
    expected = {
        ("sphere_pacman", ()): [-1, -1, -1, math.cos(math.pi / 6), 1, 1],  # mouth towards +x
        ("dumbbell", ()): [-0.7, -0.6, -0.6, 0.7, 0.6, 0.6],
        ("branched_cube", ()): [-1, -1, -1, 1, 1, 1],  # caps cut from the cube of half-side length
        ("branched_sphere", ()): [-1, -1, -1, 1, 1, 1],
        ("branched_cube", (("n_branches", 2),)): [-math.tan(math.radians(25))] * 2 + [-1]
                                                 + [math.tan(math.radians(25))] * 2 + [1],
        ("extruded_cross", ()): [-1.25, -1.25, -0.25, 1.25, 1.25, 0.25],
    }
    for (name, params), box in expected.items():
        out = get_family(name).make(dict(params))
        assert occ.getBoundingBox(*out[0]) == pytest.approx(box, abs=0.02), name
        occ.remove(out, recursive=True)


def test_closed_forms_by_hand():
    assert get_family("sphere_pacman").exact_measure({"mouth": math.pi / 2}) == pytest.approx(
        (2 * math.pi - math.pi / 2) / (2 * math.pi) * 4 / 3 * math.pi)
    assert get_family("dumbbell").exact_measure({}) == pytest.approx(1.0 * 0.2**2 + 2 * 1.2 * 0.4 * 0.2)
    # two branches along z: a prism t x t x (length - t - body) outside the cube, two frustum caps
    t, c, top, tan = 0.2, 0.35, 0.8, math.tan(math.radians(25))
    frustum = 4 * tan**2 * (1 - top**3) / 3
    assert get_family("branched_cube").exact_measure({"n_branches": 2}) == pytest.approx(
        8 * c**3 + 2 * (t * t * (top - c) + frustum))


@pytest.mark.parametrize("name2d,params2d", [("pacman", {"mouth": 1.0}), ("cshape", {"mouth": 0.0}),
                                             ("cross", {"hook": 0.75}), ("hexagon", {}), ("drum", {})])
def test_extrusion_volume_is_area_times_depth(model, name2d, params2d):
    occ = model.model.occ
    area = occ.getMass(*occ_surface(name2d, get_family(name2d).resolve(params2d))[0])
    assert area == pytest.approx(get_family(name2d).exact_measure(params2d), rel=1e-9)
    out = extrude(name2d, params2d, 0.3)
    assert occ.getMass(*out[0]) == pytest.approx(area * 0.3, rel=1e-9)
    z = [model.model.getValue(0, t, [])[2] for _, t in model.model.getBoundary(out, recursive=True)]
    assert (min(z), max(z)) == pytest.approx((-0.15, 0.15), abs=1e-12)
    if name2d in ("pacman", "cshape", "cross"):
        fam = get_family(f"extruded_{name2d}")
        assert fam.exact_measure({**params2d, "depth": 0.3}) == pytest.approx(area * 0.3, rel=1e-9)


def test_extrude_rejects_bad_input(model):
    with pytest.raises(ValueError, match=re.escape("depth = 0 is outside its valid range (0, inf")):
        extrude("pacman", {}, 0)
    with pytest.raises(ValueError, match="not a 2D family"):
        extrude("sphere_pacman", {}, 1.0)
    with pytest.raises(ValueError, match="mouth = 7 is outside"):
        extrude("pacman", {"mouth": 7}, 1.0)


@pytest.mark.parametrize("name,params,message", [
    ("sphere_pacman", {"mouth": 7}, "mouth = 7 is outside its valid range [0, 6.28319) rad"),
    ("dumbbell", {"thickness": -0.1}, "thickness = -0.1 is outside its valid range (0, inf"),
    ("dumbbell", {"width": 1.5}, "width = 1.5 must be <= hand = 1.2"),
    ("dumbbell", {"thickness": 0.5}, "thickness = 0.5 must be <= width = 0.4"),
    ("branched_cube", {"n_branches": 5}, "n_branches = 5 must be one of 2, 4, 6, 8"),
    ("branched_sphere", {"n_branches": 2.5}, "n_branches: must be an integer"),
    ("branched_sphere", {"n_branches": 9}, "n_branches = 9 is outside its valid range [2, 8]"),
    ("branched_sphere", {"thickness": -0.2}, "thickness = -0.2 is outside its valid range (0, inf"),
    ("branched_sphere", {"cap_angle": "50deg"}, "cap_angle = 0.872665 must be < 0.785398 rad for n_branches = 6"),
    ("branched_cube", {"n_branches": 8, "cap_angle": "30deg"}, "cap_angle = 0.523599 must be < 0.463648 rad"),
    ("branched_sphere", {"body": 0.9}, "body = 0.9 must be < length - thickness = 0.8"),
    ("branched_cube", {"n_branches": 4, "body": 0.5}, "body = 0.5 must be < (length - thickness)/sqrt(3) = 0.46188"),
    ("branched_sphere", {"body": 0.1}, "body = 0.1 must be > 0.141421"),
    ("branched_cube", {"body": 0.09}, "body = 0.09 must be > 0.1"),
    ("branched_sphere", {"cap_angle": "5deg"}, "cap_angle = 0.0872665 must be > 0.125328 rad"),
    ("extruded_cross", {"hook": 2.5}, "hook = 2.5 must be < 2*arm = 2"),
    ("extruded_pacman", {"depth": -1}, "depth = -1 is outside its valid range (0, inf"),
    ("extruded_cshape", {"inner": 1.5}, "inner = 1.5 is outside its valid range (0, 1)"),
    ("dumbbell", {"palm": 1.0}, "no parameter 'palm'"),
])
def test_invalid_parameters_name_the_bound(name, params, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        get_family(name).resolve(params)


@pytest.mark.parametrize("n", [2, 4, 6, 8])
def test_branch_frames_are_rotations_with_spread_axes(n):
    frames = branch_frames(n)
    assert len(frames) == n
    for f in frames:
        np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-14)
        assert np.linalg.det(f) == pytest.approx(1.0)
    axes = np.array([f[:, 2] for f in frames])
    cos = axes @ axes.T
    assert np.arccos(np.clip(cos[~np.eye(n, dtype=bool)], -1, 1)).min() == pytest.approx(BRANCH_MIN_ANGLE[n])
    np.testing.assert_allclose(axes.sum(axis=0), 0.0, atol=1e-14)  # balanced
    with pytest.raises(ValueError, match="n_branches = 3"):
        branch_frames(3)


def _rot(axis, angle):
    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()


def _group_order(generators):
    """Size of the finite rotation group generated by ``generators`` (closure under products)."""
    key = lambda m: tuple(np.round(m, 9).ravel())
    seen = {key(np.eye(3)): np.eye(3)}
    frontier = [np.eye(3)]
    while frontier:
        new = []
        for a in frontier:
            for g in generators:
                m = g @ a
                if key(m) not in seen:
                    seen[key(m)] = m
                    new.append(m)
        frontier = new
        assert len(seen) <= 60, "not a finite rotation group"
    return len(seen)


def _face_mismatch(gmsh, out, rot):
    """Largest distance between the (area, centroid) fingerprints of the faces and of their images."""
    occ = gmsh.model.occ
    faces = np.array([[occ.getMass(2, abs(t)), *occ.getCenterOfMass(2, abs(t))]
                      for _, t in gmsh.model.getBoundary(out, combined=False, oriented=False)])
    moved = np.column_stack([faces[:, 0], faces[:, 1:] @ rot.T])
    return np.abs(faces[:, None, :] - moved[None, :, :]).max(axis=2).min(axis=0).max()


HALF_X, QUARTER_Z = _rot([1, 0, 0], math.pi), _rot([0, 0, 1], math.pi / 2)
THIRD_DIAG = _rot([1, 1, 1], 2 * math.pi / 3)
SWAP_ENDS = _rot([0, 1, 1], math.pi)  # (x, y, z) -> (-x, z, y)


@pytest.mark.parametrize("name,params,generators,breakers", [
    ("sphere_pacman", {"mouth": 1.0}, [HALF_X], [_rot([0, 0, 1], 0.3), _rot([0, 1, 0], math.pi)]),
    ("dumbbell", {}, [HALF_X, SWAP_ENDS], [_rot([1, 0, 0], math.pi / 2)]),
    ("dumbbell", {"width": 1.2}, [_rot([1, 0, 0], math.pi / 2), SWAP_ENDS], [_rot([0, 1, 0], math.pi / 2)]),
    ("branched_cube", {"n_branches": 2}, [QUARTER_Z, HALF_X], [_rot([0, 0, 1], math.pi / 4)]),
    ("branched_cube", {"n_branches": 4}, [HALF_X, _rot([0, 1, 0], math.pi)], [THIRD_DIAG]),
    ("branched_cube", {"n_branches": 6}, [QUARTER_Z, THIRD_DIAG], [_rot([0, 0, 1], math.pi / 4)]),
    ("branched_cube", {"n_branches": 8}, [QUARTER_Z, HALF_X], [THIRD_DIAG]),
    ("branched_sphere", {"n_branches": 4}, [THIRD_DIAG, _rot([0, 0, 1], math.pi)], [QUARTER_Z]),
    ("branched_sphere", {"n_branches": 6}, [QUARTER_Z, THIRD_DIAG], [_rot([0, 0, 1], math.pi / 4)]),
    ("branched_sphere", {"n_branches": 8}, [QUARTER_Z, THIRD_DIAG], [_rot([0, 0, 1], math.pi / 4)]),
    ("extruded_cross", {}, [QUARTER_Z, HALF_X], [_rot([0, 0, 1], math.pi / 4), _rot([1, 1, 0], math.pi / 2)]),
    ("extruded_pacman", {}, [HALF_X], [QUARTER_Z]),
    ("extruded_cshape", {"mouth": 2.0}, [HALF_X], [_rot([0, 1, 0], math.pi)]),
])
def test_symmetry_order_matches_a_group_of_symmetries(model, name, params, generators, breakers):
    fam = get_family(name)
    out = fam.make(params)
    assert _group_order(generators) == fam.symmetry(fam.resolve(params))
    for g in generators:
        assert _face_mismatch(model, out, g) < 1e-6
    for b in breakers:
        assert _face_mismatch(model, out, b) > 1e-3


@pytest.mark.parametrize("name,params,axis", [("sphere_pacman", {"mouth": 0.0}, [0.3, -0.5, 0.8]),
                                              ("branched_sphere", {"n_branches": 2}, [0, 0, 1]),
                                              ("extruded_pacman", {"mouth": 0.0}, [0, 0, 1]),
                                              ("extruded_cshape", {"mouth": 0.0}, [0, 0, 1])])
def test_continuous_symmetry_is_zero(model, name, params, axis):
    fam = get_family(name)
    out = fam.make(params)
    assert fam.symmetry(fam.resolve(params)) == 0
    for angle in (0.37, 2.1):
        assert _face_mismatch(model, out, _rot(axis, angle)) < 1e-9
    assert fam.symmetry(fam.resolve({**params, **({"mouth": 1.0} if "mouth" in params else {"n_branches": 4})})) > 0
    assert get_family("sphere_pacman").symmetry({"mouth": math.pi}) == 0  # the half ball


@pytest.mark.parametrize("name,params", [(f, {}) for f in ("sphere_pacman", "dumbbell", "branched_cube",
                                                            "branched_sphere", "extruded_pacman", "extruded_cshape")]
                         + [("sphere_pacman", {"mouth": m}) for m in (0.0, 0.5, 1.5, 5.0)])
def test_coarse_surface_mesh_covers_every_face(model, name, params):
    # Gmsh 4.8's default mesher once meshed the complementary lune of a spherical face spanning
    # more than pi in azimuth (sphere pacman from addSphere(angle3=...)): 6x too little area.
    out = get_family(name).make(params)
    faces = [abs(t) for _, t in model.model.getBoundary(out, combined=False, oriented=False)]
    model.option.setNumber("Mesh.MeshSizeMin", 0.1)
    model.option.setNumber("Mesh.MeshSizeMax", 0.1)
    model.model.mesh.generate(2)
    for face in faces:
        tags, coords, _ = model.model.mesh.getNodes(2, face, includeBoundary=True)
        where = {t: i for i, t in enumerate(tags)}
        _, _, nodes = model.model.mesh.getElements(2, face)
        p = coords.reshape(-1, 3)[[where[t] for t in nodes[0]]].reshape(-1, 3, 3)
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        # inscribed facets: a few % low on the thin (radius 0.1) cylinders, far less elsewhere
        assert area == pytest.approx(model.model.occ.getMass(2, face), rel=0.1), face
