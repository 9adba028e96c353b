"""Scene files: the example validates and documents every key; every kind of bad input fails with
one message naming the key path and the bound; ``perifem check`` exit codes."""
from __future__ import annotations

import math
import pickle
import re
import tomllib
from pathlib import Path

import pytest
from conftest import set_keys

import perifem.cli
from perifem.scene import SCENE, SceneError, load_scene, schema_keys, schema_markdown, validate

EXAMPLE = Path(__file__).resolve().parents[1] / "experiments" / "scenes" / "example.toml"


@pytest.fixture(scope="module")
def example() -> dict:
    with open(EXAMPLE, "rb") as fh:
        return tomllib.load(fh)


def test_example_validates_with_defaults_filled():
    scene = load_scene(EXAMPLE)
    cross, pacman = scene.grains
    assert (cross.name, cross.count, cross.model) == ("cross", 120, "peridynamic")
    assert cross.horizon == pytest.approx(cross.horizon_factor * cross.mesh_size)
    assert pacman.mesh_size == pytest.approx(4e-4 / 4.0)  # horizon given, h derived
    assert pacman.params["mouth"] == pytest.approx(math.pi / 3)  # "60deg" parsed by the family
    assert dict(cross.params) == {"hook": 1.0, "arm": 1.0, "width": 0.25}
    assert scene.materials["stiff"].K == 2e9 and scene.materials["soft"].K is None
    assert scene.walls[0].normal == (0.0, 1.0) and scene.walls[2].bounds == scene.packing.container
    # pair law: own Kn (so no kn_from), radius factor and friction from the pair, damping from it too
    law = scene.contact.law("pacman", "cross")
    assert (law.Kn, law.kn_from, law.contact_radius_factor, law.restitution) == (2e23, None, 0.9, 0.5)
    # partially given pair inherits the rest from [contact]
    floor = scene.contact.law("floor", "cross")
    assert (floor.friction, floor.kn_from, floor.restitution) == (0.3, "materials", 0.9)
    # no pair: the defaults
    default = scene.contact.law("pacman", "lid")
    assert default.between == ("pacman", "lid") and default.friction == 0.5
    assert pickle.loads(pickle.dumps(scene)) == scene
    with pytest.raises(Exception):
        scene.time.dt = 1.0  # frozen


def _minimal() -> dict:
    return {
        "packing": {"container": [0.0, 0.0, 0.02, 0.04], "packing_fraction": 0.3},
        "materials": {"m": {"rho": 1200.0, "K": 2e9}},
        "grains": [{"name": "c", "family": "cross", "size": 1e-3, "mesh_size": 1e-4, "material": "m",
                    "count": 10}],
        "time": {"steps": 100},
    }


def test_minimal_scene_gets_documented_defaults():
    scene = validate(_minimal())
    assert scene.loads.gravity == (0.0, -9.81)
    assert scene.grains[0].velocity == (0.0, 0.0) and scene.grains[0].horizon_factor == 4.0
    assert scene.contact.kn_from == "materials" and scene.contact.contact_radius_factor == 0.95
    assert scene.contact.Kn is None and scene.contact.contact_radius is None
    assert scene.materials["m"].Gc == math.inf and scene.materials["m"].model == "pmb"
    assert scene.model.kind == "peridynamic" and scene.grains[0].model == "peridynamic"
    assert scene.output.dir == "results/scene" and scene.stop.settle_tolerance is None
    assert SCENE.child("loads").key("gravity").default_for(3) == (0.0, 0.0, -9.81)
    assert SCENE.child("grains").key("velocity").default_for(3) == (0.0, 0.0, 0.0)


def _set(data: dict, path: str, value) -> dict:
    """Copy of ``data`` with the dotted ``path`` (``grains.0.size``) set; value ``...`` deletes it."""
    return set_keys(data, {path: value})


# (path set, value, pieces the message must contain)
BAD = [
    ("pakcing_x", 1, ["unknown key 'pakcing_x'", "valid: column, contact, description, grains"]),
    ("packing.sede", 3, ["unknown key 'packing.sede'", "did you mean 'seed'?", "valid: container, dim"]),
    ("contact.pairs.0.frction", 0.1, ["unknown key 'contact.pairs[0].frction'", "did you mean 'friction'?"]),
    ("materials.stiff.rho", "dense", ["materials.stiff.rho = 'dense' has the wrong type",
                                      "expected a number (kg/m^3)"]),
    ("packing.seed", 1.5, ["packing.seed = 1.5 has the wrong type", "expected an integer"]),
    ("output.xdmf", 1, ["output.xdmf = 1 has the wrong type", "true or false"]),
    ("grains.0.size", -0.1, ["grains[0].size = -0.1 is outside its valid range (0, inf) m"]),
    ("grains.1.horizon", -0.1, ["grains[1].horizon = -0.1 is outside its valid range (0, inf) m"]),
    ("contact.restitution", 1.5, ["contact.restitution = 1.5 is outside its valid range (0, 1]"]),
    ("contact.pairs.0.restitution", 0.0, ["contact.pairs[0].restitution = 0.0 is outside its valid range (0, 1]"]),
    ("materials.soft.nu", 0.5, ["materials.soft.nu = 0.5 is outside its valid range (0, 0.5)"]),
    ("materials.stiff.Gc", -1.0, ["materials.stiff.Gc = -1.0 is outside its valid range [0, inf] J/m^2"]),
    ("time.safety_factor", 0.0, ["time.safety_factor = 0.0 is outside its valid range (0, 1]"]),
    ("model.kind", "rigd", ["model.kind = 'rigd' is not one of", "did you mean 'rigid'?"]),
    ("packing.dim", 4, ["packing.dim = 4 is not one of 2 | 3"]),
    ("grains.0.family", "crosss", ["grains[0].family = 'crosss' is not a registered shape family",
                                   "did you mean 'cross'?"]),
    ("grains.0.params.hook", 2.0, ["grains[0].params.hook = 2 must be < 2*arm = 2"]),
    ("grains.0.params.hooks", 1.0, ["grains[0].params.", "no parameter 'hooks'"]),
    ("grains.1.params.mouth", 7.0, ["grains[1].params.mouth = 7", "is outside its valid range [0, 6.28319) rad"]),
    ("grains.0.placement", "cross.csv", ["grains[0].count and grains[0].placement are mutually exclusive"]),
    ("grains.0.count", ..., ["give exactly one of grains[0].count or grains[0].placement"]),
    ("grains.0.horizon", 4e-4, ["grains[0].mesh_size and grains[0].horizon are mutually exclusive"]),
    ("grains.0.mesh_size", 2e-3, ["grains[0].mesh_size = 0.002 m must be below grains[0].size = 0.001 m"]),
    ("grains.0.material", "stif", ["grains[0].material = 'stif' is not a [materials.NAME] table",
                                   "did you mean 'stiff'?"]),
    ("grains.1.name", "cross", ["grains[1].name = 'cross' is already used by grains[0]"]),
    ("walls.0.name", "pacman", ["walls[0].name = 'pacman' is already used by grains[1]"]),
    ("grains.0.size", ..., ["missing required key 'grains[0].size'"]),
    ("loads.gravity", [0.0, 0.0, -9.81], ["loads.gravity has 3 components; expected 2 (packing.dim = 2)"]),
    ("packing.dim", 3, ["packing.container has 4 components; expected 6 (2 x packing.dim = 3)"]),
    ("packing.container", [0.0, 0.0, -0.02, 0.08], ["packing.container", "positive extent",
                                                   "xmax = -0.02 is not above xmin = 0"]),
    ("packing.height", 0.06, ["packing.packing_fraction and packing.height are mutually exclusive"]),
    ("packing.packing_fraction", 0.1, ["packing.packing_fraction = 0.1 needs a filled height of",
                                       "above the container height 0.08 m"]),
    ("packing.method", "deposition", ["packing.method = 'deposition' places one 2D grain type by count; this "
                                      "scene has 2 such types"]),
    ("walls.0.bounds", [0, 0, 1, 1], ["walls[0].bounds does not apply to walls[0].kind = 'plane' (only to: box)"]),
    ("walls.0.normal", [0.0, 0.0], ["walls[0].normal = [0.0, 0.0] must be non-zero"]),
    ("walls.1.force", [0.0, -1.0], ["walls[1].velocity and walls[1].force are mutually exclusive"]),
    ("contact.pairs.0.between", ["cross", "pacmn"], ["contact.pairs[0].between = 'pacmn' is not a grain type or wall",
                                                    "did you mean 'pacman'?"]),
    ("contact.pairs.1.between", ["pacman", "cross"], ["contact.pairs[1].between = ['pacman', 'cross'] repeats "
                                                     "contact.pairs[0]"]),
    ("contact.pairs.0.Kn", ..., []),  # valid: the pair then inherits kn_from
    ("contact.Kn", 1e20, ["contact.Kn and contact.kn_from are mutually exclusive"]),
    ("stop.settle_window", ..., ["stop.settle_window is required with stop.settle_tolerance"]),
    ("time.steps", 10, ["time.t_end and time.steps are mutually exclusive"]),
    ("time.force_dt", True, ["time.force_dt = true needs time.dt"]),
    ("contact.surface", "all_nodes", ['contact.surface = "all_nodes" is for peridynamic grains']),  # one type is auto
    ("materials.soft.G", 1e7, ["materials.soft.nu and materials.soft.G are mutually exclusive"]),
    ("materials.soft.nu", ..., ["materials.soft.model = 'lps' needs a second elastic constant"]),
    ("grains", {"name": "x"}, ["grains must be an array of tables: write [[grains]]"]),
]


@pytest.mark.parametrize("path, value, pieces", BAD, ids=[f"{p}={v!r}" for p, v, _ in BAD])
def test_bad_input_names_key_and_bound(example, path, value, pieces):
    data = _set(example, path, value)
    if not pieces:
        validate(data, source="example.toml", base_dir=EXAMPLE.parent)
        return
    with pytest.raises(SceneError) as info:
        validate(data, source="example.toml", base_dir=EXAMPLE.parent)
    message = str(info.value)
    assert message.startswith("example.toml: ")
    assert "\n" not in message
    for piece in pieces:
        assert piece in message
    # the parts a caller reads: the file, the message without it, and the key path the message names
    err = info.value
    assert err.source == "example.toml" and message == f"example.toml: {err.message}"
    assert err.key is None or err.key in err.message


def test_mixed_dimensions(example):
    data = _set(example, "packing.dim", 3)
    data = _set(data, "packing.container", [0, 0, 0, 0.02, 0.02, 0.08])
    for key in ("walls", "contact", "loads"):
        data.pop(key)
    data = _set(data, "grains.0.velocity", [0.0, 0.0, 0.0])
    with pytest.raises(SceneError, match=re.escape("grains[0].family = 'cross' is 2D but packing.dim = 3")) as info:
        validate(data, base_dir=EXAMPLE.parent)
    assert info.value.key == "grains[0].family"


def test_placement_file(tmp_path, example):
    csv = tmp_path / "crosses.csv"
    csv.write_text("x, y, theta\n0.005, 0.005, 0.0\n0.01, 0.005, 1.0\n0.015, 0.005, 2.0\n")
    data = _set(_set(example, "grains.0.count", ...), "grains.0.placement", "crosses.csv")
    scene = validate(data, base_dir=tmp_path)
    assert scene.grains[0].placement == csv and scene.grains[0].count == 3
    csv.write_text("x, y\n0.005, 0.005\n")
    with pytest.raises(SceneError, match=r"grains\[0\]\.placement = 'crosses.csv': needs a header x, y, theta"):
        validate(data, base_dir=tmp_path)
    with pytest.raises(SceneError, match=r"grains\[0\]\.placement = 'crosses.csv': no such file"):
        validate(data, base_dir=tmp_path / "elsewhere")


def test_toml_syntax_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[packing\n")
    with pytest.raises(SceneError, match="bad.toml: invalid TOML"):
        load_scene(bad)


def test_example_documents_every_key():
    """Every schema key appears (set or commented out) under its section header in the example."""
    section, found = "", set()
    for line in EXAMPLE.read_text().splitlines():
        text = line.lstrip("# ").rstrip()
        header = re.fullmatch(r"\[\[?([\w.]+)\]\]?", text.split("#")[0].strip())
        if header:
            name = header.group(1)
            section = "materials" if name.startswith("materials.") else name
            continue
        key = re.match(r"(\w+)\s*=", text)
        if key:
            found.add(f"{section}.{key.group(1)}" if section else key.group(1))
    assert set(schema_keys()) - found == set()


def test_schema_markdown_has_every_section_and_key():
    md = schema_markdown()
    for key in schema_keys():
        assert f"| `{key.rsplit('.', 1)[-1]}` |" in md
    assert "#### `[[contact.pairs]]`" in md and "#### `[materials.NAME]` (required)" in md
    assert "| `restitution` | number | 0.9 | (0, 1] |" in md
    assert len(SCENE.children) == md.count("#### ") - 2  # top level and contact.pairs besides


@pytest.fixture()
def cli(monkeypatch):
    modules = perifem.cli.COMMAND_MODULES
    if "perifem.scene.cli" not in modules:
        monkeypatch.setattr(perifem.cli, "COMMAND_MODULES", modules + ("perifem.scene.cli",))
    return perifem.cli.main


def test_check_command(cli, tmp_path, capsys):
    assert cli(["check", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "valid 2D scene" in out and "grains 'cross': 120 packed at random" in out
    assert "container [0.0, 0.0, 0.02, 0.08] m; random packing, fraction 0.3" in out and "t_end 0.5 s" in out
    broken = tmp_path / "broken.toml"
    broken.write_text(EXAMPLE.read_text().replace("seed = 1 ", "sede = 1 "))
    assert cli(["check", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'packing.sede' (did you mean 'seed'?" in err and "broken.toml" in err
    assert cli(["check", "--schema"]) == 0
    assert "#### `[[grains]]` (required)" in capsys.readouterr().out


def test_three_dimensional_scene_and_walls(tmp_path):
    data = {
        "packing": {"dim": 3, "container": [0, 0, 0, 0.02, 0.02, 0.04], "height": 0.03},
        "materials": {"m": {"rho": 1000.0, "E": 1e9, "nu": 0.25}},
        "grains": [{"name": "s", "family": "sphere_pacman", "size": 1e-3, "horizon": 8e-4,
                    "horizon_factor": 4, "material": "m", "count": 10}],
        "walls": [{"kind": "box"}, {"kind": "plane", "point": [0, 0, 0.04], "normal": [0, 0, -2],
                                    "force": [0, 0, -1.0], "mass": 0.01}],
        "time": {"t_end": 0.1},
    }
    scene = validate(data)
    assert scene.loads.gravity == (0.0, 0.0, -9.81) and scene.grains[0].mesh_size == pytest.approx(2e-4)
    box, lid = scene.walls
    assert (box.name, box.bounds, box.velocity) == ("wall0", scene.packing.container, (0.0, 0.0, 0.0))
    assert lid.normal == (0.0, 0.0, -1.0) and lid.velocity is None and lid.force == (0.0, 0.0, -1.0)
    with pytest.raises(SceneError, match=re.escape("walls[1].mass is required with walls[1].force")):
        validate(_set(data, "walls.1.mass", ...))
    with pytest.raises(SceneError, match=re.escape("grains[0].family = 'cross' is 2D but packing.dim = 3")):
        validate(_set(data, "grains.0.family", "cross"))
    with pytest.raises(SceneError, match=re.escape("packing.height = 1e-05 m is too low")):
        validate(_set(data, "packing.height", 1e-5))
    (tmp_path / "body.msh").write_text("$MeshFormat\n")
    data["walls"].append({"kind": "mesh", "mesh_file": "body.msh", "fixed": False})
    with pytest.raises(SceneError, match=re.escape("walls[2].material is required when walls[2].fixed = false")):
        validate(data, base_dir=tmp_path)
    data["walls"][2]["material"] = "m"
    assert validate(data, base_dir=tmp_path).walls[2].mesh_file == tmp_path / "body.msh"
