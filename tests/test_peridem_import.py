"""PeriDEM scene import: the shared scenes convert with their documented counts and PeriDEM's dt,
geometry and contact constants follow PeriDEM's conventions, bad physics keys fail with their
path in the deck, and keys without physical meaning only warn."""
from __future__ import annotations

import argparse
import math
import shutil
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.distance import pdist

import perifem.peridem.convert as convert
from perifem.peridem import IgnoredKeysWarning, PeriDEMInputError, import_peridem, read_msh22, regenerate, to_toml
from perifem.peridem.yaml_input import zone_pair
from perifem.scene import load_scene
from perifem.shapes import get_family
from peer_decks import decks_dir, require_deck

PEER = decks_dir()
TWOP, COMPRESSION = PEER / "twop_circ", PEER / "compression_large_set"


@pytest.fixture(autouse=True, scope="module")
def _decks():
    """The decks must exist (a failure under CI=true, else a skip)."""
    for name in ("twop_circ", "compression_large_set"):
        require_deck(name)


def _import(deck: Path, out: Path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        return import_peridem(deck, out, **kw)


@pytest.fixture(scope="module")
def twop(tmp_path_factory):
    return _import(TWOP / "input_0.yaml", tmp_path_factory.mktemp("twop") / "twop.toml")


@pytest.fixture(scope="module")
def compression(tmp_path_factory):
    return _import(COMPRESSION / "input_0.yaml", tmp_path_factory.mktemp("comp") / "comp.toml")


def _kn(k1: float, k2: float, horizon: float) -> float:
    """PeriDEM's contact stiffness 18 K_eff / (pi delta^5), K_eff the harmonic mean."""
    return 18.0 * (2.0 * k1 * k2 / (k1 + k2)) / (math.pi * horizon**5)


def _grain_nodes(conv, name: str) -> list[np.ndarray]:
    """Node positions of every grain of a type: reference mesh scaled by size_i/size, rotated, moved."""
    scene = load_scene(conv.out)
    g = scene.grain_type(name)
    ref = conv.meshes[conv.zone_of[name]].points
    out = []
    for x, y, th, size in conv.placements[name]:
        c, s = math.cos(th), math.sin(th)
        out.append((ref * (size / g.size)) @ np.array([[c, -s], [s, c]]).T + (x, y))
    return out


def test_twop_counts_dt_and_states(twop):
    scene = load_scene(twop.out)
    assert len(twop.deck.zones) == 2 and twop.n_grains == 2
    assert all(m.n_nodes == 123 for m in twop.meshes.values()) and twop.grain_nodes() == 246
    assert scene.time.dt == 6e-2 / 200000 and scene.time.steps == 200000 and scene.time.force_dt
    fixed = [g for g in scene.grains if g.fixed]
    assert len(fixed) == 1 and twop.particle_ids[fixed[0].name].tolist() == [0]  # PeriDEM's Particle_List [0]
    (moving,) = [g for g in scene.grains if not g.fixed]
    assert twop.particle_ids[moving.name].tolist() == [1]
    assert moving.velocity == (0.0, -8.944272e-02) and scene.loads.gravity == (0.0, -10.0)
    lower, upper = (twop.placements[g.name][0] for g in (fixed[0], moving))
    assert upper[1] - lower[1] - lower[3] - upper[3] == pytest.approx(6e-4)  # 0.6 mm gap before contact
    mat = scene.materials[fixed[0].material]
    assert (mat.model, mat.influence, mat.K, mat.G) == ("lps", "conical", 2.16e7, 1.296e7)
    assert (mat.rho, mat.Gc) == (1200.0, 50.0)
    assert fixed[0].horizon == pytest.approx(6e-4, rel=1e-14)


def test_twop_contact_law_follows_peridem(twop):
    scene = load_scene(twop.out)
    a, b = (g.name for g in scene.grains)
    law = scene.contact.law(a, b)
    assert law.Kn == 1.591549e24 == pytest.approx(_kn(2.16e7, 2.16e7, 6e-4), rel=1e-6)
    # no Damping_On key: PeriDEM's default (on) with Epsilon; Friction_On false: frictionless
    assert (law.restitution, law.friction, law.damping, law.damping_factor) == (0.9, 0.0, "peridem", 100.0)
    h = twop.meshes[1].min_edge()
    assert law.contact_radius == pytest.approx(0.95 * h, rel=1e-14)
    assert scene.grains[0].mesh_size == pytest.approx(h, rel=1e-12)


def test_compression_counts_match_readme(compression):
    scene = load_scene(compression.out)
    deck = compression.deck
    assert len(deck.zones) == 10 and [z.index for z in deck.zones if z.is_wall] == [9, 10]
    assert compression.n_grains == 350 and sum(g.count for g in scene.grains) == 350
    assert compression.grain_nodes() == 29420 and compression.wall_nodes() == 1976 + 1255
    assert compression.grain_nodes() + compression.wall_nodes() == 32651  # the README's count includes walls
    assert scene.time.dt == 2.5e-2 / 10000 and scene.time.steps == 10000
    sizes = np.concatenate([p[:, 3] for p in compression.placements.values()])
    assert 0.9e-3 - 1e-12 <= sizes.min() and sizes.max() <= 1.1e-3  # radius 1 mm +- 10%
    fixed_wall, lid = scene.walls
    assert (fixed_wall.name, fixed_wall.fixed, fixed_wall.velocity) == ("zone9_wall", True, (0.0, 0.0))
    assert (lid.name, lid.fixed, lid.velocity) == ("zone10_wall", True, (0.0, -0.06))  # linear BC: u = -0.06 t
    assert compression.particle_ids["zone9_wall"].tolist() == [350]
    assert compression.particle_ids["zone10_wall"].tolist() == [351]
    assert not any(g.fixed or any(g.velocity) for g in scene.grains)


def test_compression_copies_resolved(compression):
    scene = load_scene(compression.out)
    # Zone_26 copies Zone_15 (grain-grain), Zone_410 copies Zone_110 (grain-wall), Material.Zone_6 copies 5
    assert scene.contact.law("zone2_triangle", "zone6_triangle").Kn == pytest.approx(_kn(5e3, 5e3, 4e-4), rel=1e-6)
    assert scene.contact.law("zone4_hexagon", "zone10_wall").Kn == pytest.approx(_kn(5e3, 1e4, 4e-4), rel=1e-6)
    law = scene.contact.law("zone3_drum2d", "zone9_wall")
    assert (law.restitution, law.friction) == (1.0, 0.0)  # Damping_On false, Friction_On false
    # PeriDEM's h_min: the smallest node spacing of any placed particle (its zone mesh scaled to its
    # radius; zone radius 1 mm) or wall, one value for every pair
    spacing = {z: pdist(m.points).min() for z, m in compression.meshes.items()}
    rows = convert.read_placement(compression.deck)
    h_min = min(min(spacing[int(z)] * r / 1e-3 for z, r in zip(rows[:, 0], rows[:, 3])), spacing[9], spacing[10])
    assert h_min < min(spacing.values())  # the smallest particles are scaled-down meshes
    assert law.contact_radius == pytest.approx(0.95 * h_min, rel=1e-14)
    assert scene.contact.law("zone1_circle", "zone1_circle").contact_radius == law.contact_radius
    assert scene.grain_type("zone6_triangle").material == "zone5"
    assert scene.materials["zone9"].K == 1e4 and scene.grain_type("zone3_drum2d").params["neck"] == pytest.approx(0.2)
    assert not any("zone9_wall" in p.between and "zone10_wall" in p.between for p in scene.contact.pairs)


def test_compression_grains_lie_inside_container(compression):
    """Positions, radius scale and orientation put every grain node inside the container's cavity."""
    nodes = np.vstack([n for name in compression.placements for n in _grain_nodes(compression, name)])
    assert len(nodes) == 29420
    x0, y0, _, x1, _, _ = compression.deck.zone(9).parameters[6:]  # cavity of rectangle_minus_rectangle
    walls = compression.meshes[9].points
    assert not np.any((walls[:, 0] > x0) & (walls[:, 0] < x1) & (walls[:, 1] > y0))  # the mesh is that body
    lid_bottom = compression.meshes[10].points[:, 1].min()
    assert lid_bottom == compression.deck.zone(10).parameters[1] == 0.0194
    assert nodes[:, 1].min() > y0 and nodes[:, 1].max() < lid_bottom
    assert x0 < nodes[:, 0].min() and nodes[:, 0].max() < x1


@pytest.mark.parametrize("file,family,params", [("mesh_hex_small_0.msh", "hexagon", {}),
                                                ("mesh_tri_small_0.msh", "triangle", {}),
                                                ("mesh_drum2d_small_0.msh", "drum", {"neck": 0.2}),
                                                ("mesh_cir_small_0.msh", "circle", {})])
def test_meshes_are_peridem_shapes(file, family, params):
    """Areas match our families with PeriDEM's conventions (polygons exactly, the circle to O(h^2))."""
    mesh = read_msh22(COMPRESSION / file)
    fam = get_family(family)
    exact = fam.exact_measure(fam.resolve(params)) * 1e-6
    h = np.median(mesh.edge_lengths())
    tol = 1e-10 if family != "circle" else (h / 1e-3) ** 2
    assert abs(mesh.measure() / exact - 1) < tol
    poly = fam.make(params)
    from shapely.geometry import MultiPoint
    assert poly.buffer(1e-6).contains(MultiPoint(mesh.points / 1e-3))  # same orientation convention


def test_regenerated_mesh_matches_shipped(tmp_path):
    shipped = read_msh22(TWOP / "mesh_cir_1_0.msh")
    mesh = read_msh22(regenerate(TWOP / "mesh_cir_1_0.geo", tmp_path / "c.msh"))
    assert mesh.n_nodes == shipped.n_nodes == 123
    assert mesh.measure() == pytest.approx(shipped.measure(), rel=1e-12)


def test_cli_with_regenerated_meshes(tmp_path, capsys):
    from perifem.peridem.cli import add_commands

    parser = argparse.ArgumentParser()
    parser.add_argument("--quiet", action="store_true")
    add_commands(parser.add_subparsers(dest="command"))
    out = tmp_path / "scene.toml"
    args = parser.parse_args(["import-peridem", str(TWOP / "input_0.yaml"), "--out", str(out), "--regenerate-meshes"])
    assert args.func(args) == 0
    std = capsys.readouterr()
    assert "2 grains (246 nodes)" in std.out and "Output.Tags" in std.err
    scene = load_scene(out)
    assert all(g.mesh_file.parent == tmp_path / "scene_meshes" for g in scene.grains)


def test_toml_writer_round_trips():
    doc = {"description": 'a "quoted" \\ name\n', "n": 3, "flag": False,
           "t": {"dt": 0.06 / 200000, "x": [1e-3, -2.5e21, 0.0], "inf": math.inf, "names": ["a", "b c"]},
           "named": {"m1": {"K": 5e3}, "m 2": {"K": 1.0}},
           "arr": [{"p": {}, "q": {"neck": 0.2}, "sub": [1, 2]}, {"p": {"a": 1}}]}
    assert tomllib.loads(to_toml(doc, "header\nline")) == doc


# --- errors and warnings on edited copies of twop_circ ------------------------------------------
def _edited(tmp_path: Path, edit) -> Path:
    for f in TWOP.iterdir():
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "input_0.yaml"
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))
    return path


def _set(path: str, value):
    def edit(data):
        *head, last = path.split(".")
        node = data
        for k in head:
            node = node[k]
        node[last] = value
    return edit


@pytest.mark.parametrize("key,value", [
    ("Material.Zone_2.Unknown_Thing", 1.0),                     # unsupported physics key
    ("Contact.Zone_12.Kn", "stiff"),                            # malformed number
    ("Contact.Zone_11.Epsilon", 1.5),                           # restitution out of range
    ("Material.Zone_1.Influence_Function.Type", 2),             # unknown influence function
    ("Material.Zone_1.Type", "PDPlastic"),                      # unsupported material model
    ("Model.Dimension", 1),
    ("Force_BC.Magnetic", [0.0, 1.0, 0.0]),
    ("Displacement_BC.Set_1.Direction", [2]),                   # partial constraint of a grain
    ("IC.Constant_Velocity.Particle_List", [5]),                # no such particle
    ("Particle.Zone_2.Type", "pacman"),
    ("Contact.Zone_33", {"Copy_Contact_Data": [1, 1]}),         # zone 3 does not exist
    ("Material.Zone_1.Copy_Material_Data", 2),                  # with other keys present
])
def test_bad_physics_key_names_its_path(tmp_path, key, value):
    deck = _edited(tmp_path, _set(key, value))
    with pytest.raises(PeriDEMInputError) as err:
        _import(deck, tmp_path / "out" / "s.toml")
    assert err.value.key.startswith(key.rsplit(".", 1)[0]) and err.value.key in str(err.value)
    if key.endswith(("Unknown_Thing", "Magnetic", "Type", "Kn", "Epsilon", "Dimension")):
        assert err.value.key == key


def test_constrained_particle_zone_is_fixed(tmp_path):
    """All_Dofs_Constrained on a particle zone fixes its particles, like a Displacement_BC set would."""
    def edit(data):
        data["Particle"]["Zone_1"]["All_Dofs_Constrained"] = True
        del data["Displacement_BC"]
    scene = load_scene(_import(_edited(tmp_path, edit), tmp_path / "s.toml").out)
    assert [(g.name, g.fixed) for g in scene.grains] == [("zone1_circle_fixed", True), ("zone2_circle_v1", False)]


def test_copy_cycle_is_an_error(tmp_path):
    def edit(data):
        data["Material"]["Zone_1"] = {"Copy_Material_Data": 2}
        data["Material"]["Zone_2"] = {"Copy_Material_Data": 1}
    with pytest.raises(PeriDEMInputError, match="cycle"):
        _import(_edited(tmp_path, edit), tmp_path / "s.toml")


def test_output_and_policy_keys_only_warn_once(tmp_path):
    def edit(data):
        data["Output"]["Brand_New_Output_Key"] = 7
        data["Policy"]["Some_Policy"] = True
    deck = _edited(tmp_path, edit)
    with pytest.warns(IgnoredKeysWarning) as record:
        conv = import_peridem(deck, tmp_path / "s.toml")
    ours = [w for w in record if issubclass(w.category, IgnoredKeysWarning)]
    assert len(ours) == 1
    text = str(ours[0].message)
    for k in ("Output.Brand_New_Output_Key", "Policy.Some_Policy", "Neighbor.Search_Interval", "Particle.Test_Name"):
        assert k in text
    assert "Output.Output_Interval" not in text and conv.scene["output"]["every"] == 5000


def test_zone_pair_names():
    assert zone_pair("Zone_110", 10, "p") == (1, 10)
    assert zone_pair("Zone_1010", 10, "p") == (10, 10)
    assert zone_pair("Zone_12", 2, "p") == (1, 2)
    with pytest.raises(PeriDEMInputError):
        zone_pair("Zone_99", 2, "Contact.Zone_99")


@pytest.mark.parametrize("peridem,perifem", [("central_difference", "central_difference"),
                                               ("velocity_verlet", "verlet")])
def test_time_scheme_is_kept(tmp_path, peridem, perifem):
    """PeriDEM's Discretization_Type.Time becomes time.scheme (the same steps)."""
    deck = tmp_path / "deck"
    shutil.copytree(TWOP, deck)
    text = (deck / "input_0.yaml").read_text()
    assert "Time: central_difference" in text
    (deck / "input_0.yaml").write_text(text.replace("Time: central_difference", f"Time: {peridem}"))
    conv = _import(deck / "input_0.yaml", tmp_path / "s.toml")
    assert load_scene(conv.out).time.scheme == perifem
