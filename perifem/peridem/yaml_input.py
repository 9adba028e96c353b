"""Read a PeriDEM 2D or 3D input deck (``input_0.yaml``) into checked, resolved records.

Every key of the deck is either mapped (read into :class:`PeriDEMInput`), or known to carry no
physics here (output, policy, neighbour-search settings, labels: collected and reported in one
:class:`IgnoredKeysWarning`), or an error: an unknown or malformed key raises
:class:`PeriDEMInputError` naming its path in the deck, e.g. ``Material.Zone_3.Unknown_Thing``.
``Copy_Material_Data`` and ``Copy_Contact_Data`` are resolved here, so each zone has its own
material and each zone pair its own contact law.

PeriDEM's conventions: zones are numbered from 1;
``Contact.Zone_ij`` is the law between zones i and j; ``Kn`` is already multiplied out; the
contact radius is ``Contact_Radius_Factor`` times the smallest mesh size; ``Epsilon`` is the
normal restitution; ``Influence_Function.Type`` 0 is J = 1 and 1 is J = 1 - r/delta; particles
are numbered in placement-file order, then one particle per wall zone in zone order. Units SI.
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["BODY_SHAPES", "PeriDEMInputError", "IgnoredKeysWarning", "MaterialSpec", "ContactSpec", "ZoneSpec",
           "DisplacementSet", "VelocitySet", "PeriDEMInput", "read_input", "zone_pair",
           "DEFAULT_DAMPING_ON", "DEFAULT_FRICTION_ON"]

#: PeriDEM's value of a contact zone's ``Damping_On`` / ``Friction_On`` when the key is absent: on
#: (``inp::ContactPairDeck``'s constructor in PeriDEM's ``src/inp/pdecks/contactDeck.h``).
DEFAULT_DAMPING_ON = True
DEFAULT_FRICTION_ON = True

#: Whole sections without physical meaning here.
IGNORED_SECTIONS = ("Output", "Policy", "Neighbor")
#: PeriDEM particle-zone shapes of grains -> (perifem family, names of the parameters after the
#: radius, fixed family parameters, dimension). PeriDEM's ``sphere`` is the ball: perifem's
#: ``sphere_pacman`` without a mouth.
GRAIN_SHAPES = {"circle": ("circle", (), {}, 2), "triangle": ("triangle", (), {}, 2), "hexagon": ("hexagon", (), {}, 2),
                "drum2d": ("drum", ("neck",), {}, 2), "sphere": ("sphere_pacman", (), {"mouth": 0.0}, 3)}
#: PeriDEM particle-zone shapes (not walls) imported as deformable meshed bodies -> dimension:
#: a ``cuboid`` particle (``sphere_wall_impact``'s beam) is its mesh, placed as PeriDEM places it.
BODY_SHAPES = {"cuboid": 3}
#: Container geometry of each dimension (``Container.Geometry.Type``).
CONTAINERS = {2: "rectangle", 3: "cuboid"}
MATERIAL_MODELS = {"PDState": "lps", "PDBond": "pmb"}
INFLUENCE = {0: "constant", 1: "conical"}
TIME_SCHEMES = ("central_difference", "velocity_verlet")
PLACEMENT_FORMATS = ("loc_rad_orient", "loc_rad")


class PeriDEMInputError(ValueError):
    """A PeriDEM key that cannot be mapped; ``key`` is its path in the deck."""

    def __init__(self, message: str, key: str) -> None:
        self.key = key
        super().__init__(message)


class IgnoredKeysWarning(UserWarning):
    """Keys of the deck that have no physical meaning in perifem (listed in one warning)."""


@dataclass(frozen=True)
class MaterialSpec:
    """A zone's material (``Material.Zone_k``, copies resolved).

    Attributes
    ----------
    model : {"lps", "pmb"}
        PeriDEM ``PDState`` or ``PDBond``.
    horizon : float
        Peridynamic horizon (m).
    rho : float
        Density (kg/m^3).
    K, G : float
        Bulk and shear moduli (Pa).
    Gc : float
        Critical energy release rate (J/m^2).
    influence : {"constant", "conical"}
        Influence function J.
    source : int
        Zone whose ``Material`` entry holds the data (itself unless copied).
    """

    model: str
    horizon: float
    rho: float
    K: float
    G: float
    Gc: float
    influence: str
    source: int


@dataclass(frozen=True)
class ContactSpec:
    """The contact law of a zone pair (``Contact.Zone_ij``, copies resolved).

    Attributes
    ----------
    Kn : float
        Normal penalty stiffness (N/m^7) with ``Kn_Factor`` applied.
    radius_factor : float
        Contact radius over the smallest mesh size of the pair.
    damping_on, friction_on : bool
    restitution : float
        ``Epsilon``.
    friction : float
        ``Friction_Coeff`` (used only when ``friction_on``).
    beta_n_factor : float
        Multiplier of PeriDEM's normal damping coefficient.
    source : tuple of int
        Zone pair whose entry holds the data.
    """

    Kn: float
    radius_factor: float
    damping_on: bool
    friction_on: bool
    restitution: float
    friction: float
    beta_n_factor: float
    source: tuple[int, int]


@dataclass(frozen=True)
class ZoneSpec:
    """One zone: a particle type or a wall body.

    Attributes
    ----------
    index : int
        PeriDEM zone number (from 1).
    is_wall : bool
    shape : str
        PeriDEM geometry type (``circle``, ``drum2d``, ``rectangle``, ...).
    parameters : tuple of float
        PeriDEM geometry parameters (m); for grains the first is the reference radius.
    all_dofs_constrained : bool
    mesh_file : Path
    material : MaterialSpec
    """

    index: int
    is_wall: bool
    shape: str
    parameters: tuple[float, ...]
    all_dofs_constrained: bool
    mesh_file: Path
    material: MaterialSpec

    @property
    def radius(self) -> float:
        """Reference radius of a grain zone (m)."""
        return self.parameters[0]

    @property
    def is_body(self) -> bool:
        """Whether the zone's particles are deformable meshed bodies (:data:`BODY_SHAPES`)."""
        return not self.is_wall and self.shape in BODY_SHAPES

    def family(self) -> tuple[str, dict[str, float]]:
        """perifem shape family and parameters of a grain zone."""
        name, extra, fixed, _ = GRAIN_SHAPES[self.shape]
        return name, {p: v / self.radius for p, v in zip(extra, self.parameters[1:])} | fixed


@dataclass(frozen=True)
class DisplacementSet:
    """``Displacement_BC.Set_k``: prescribed displacement of some dofs of some particles.

    Attributes
    ----------
    key : str
        Path in the deck.
    particles : tuple of int
        PeriDEM particle ids (from 0).
    directions : tuple of int
        Axes (0-based).
    velocity : float
        Prescribed displacement rate (m/s) along each direction; 0 = held fixed.
    region : tuple of float, optional
        ``Region.Geometry``: only the particles' nodes in this box ``[xmin, ymin, zmin, xmax, ymax,
        zmax]`` (m; at their reference positions); None: all their nodes.
    """

    key: str
    particles: tuple[int, ...]
    directions: tuple[int, ...]
    velocity: float
    region: tuple[float, ...] | None = None


@dataclass(frozen=True)
class VelocitySet:
    """``IC.Constant_Velocity``: initial velocity (m/s, ``dim`` components) of some particles."""

    key: str
    velocity: tuple[float, ...]
    particles: tuple[int, ...]


@dataclass(frozen=True)
class PeriDEMInput:
    """A checked PeriDEM 2D or 3D deck.

    Attributes
    ----------
    path : Path
        The YAML file; relative file names are resolved against its folder.
    dim : {2, 3}
        ``Model.Dimension``.
    final_time : float
        ``Model.Final_Time`` (s).
    time_steps : int
        ``Model.Time_Steps``.
    time_scheme : str
        ``Model.Discretization_Type.Time``.
    container : tuple of float
        ``[xmin, ymin, xmax, ymax]`` (2D) or ``[xmin, ymin, zmin, xmax, ymax, zmax]`` (3D), m.
    zones : tuple of ZoneSpec
        In zone order (zone k at position k - 1).
    contact : dict
        ``(i, j) -> ContactSpec`` for i <= j.
    placement_file : Path
    placement_format : str
    gravity : tuple of float
        (m/s^2), ``dim`` components.
    velocities : tuple of VelocitySet
    displacements : tuple of DisplacementSet
    output_interval : int or None
        ``Output.Output_Interval`` (steps).
    ignored : tuple of str
        Key paths without physical meaning here.
    """

    path: Path
    dim: int
    final_time: float
    time_steps: int
    time_scheme: str
    container: tuple[float, ...]
    zones: tuple[ZoneSpec, ...]
    contact: dict
    placement_file: Path
    placement_format: str
    gravity: tuple[float, ...]
    velocities: tuple[VelocitySet, ...]
    displacements: tuple[DisplacementSet, ...]
    output_interval: int | None
    ignored: tuple[str, ...]

    @property
    def dt(self) -> float:
        """PeriDEM's time step, ``Final_Time / Time_Steps`` (s)."""
        return self.final_time / self.time_steps

    def zone(self, k: int) -> ZoneSpec:
        """Zone number ``k`` (from 1)."""
        return self.zones[k - 1]


_REQUIRED: Any = object()


def _leaves(value: Any, path: str) -> list[str]:
    if isinstance(value, dict) and value:
        return [p for k, v in value.items() for p in _leaves(v, f"{path}.{k}")]
    return [path]


class _Table:
    """One mapping of the deck: typed reads that remember which keys were used."""

    def __init__(self, data: Any, path: str, ignored: list[str]) -> None:
        if not isinstance(data, dict):
            raise PeriDEMInputError(f"{path} must be a mapping of keys, got {data!r}", path)
        self.data, self.path, self.ignored, self.used = data, path, ignored, set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, kind: str, default: Any = _REQUIRED) -> Any:
        """The value of ``name`` as ``kind`` (float, int, bool, str, floats, ints, table)."""
        path = self.key(name)
        if name not in self.data:
            if default is _REQUIRED:
                raise PeriDEMInputError(f"missing key {path}", path)
            return default
        self.used.add(name)
        return _convert(self.data[name], kind, path, self.ignored)

    def ignore(self, *names: str) -> None:
        """Mark keys (if present) as without physical meaning here."""
        for name in names:
            if name in self.data:
                self.used.add(name)
                self.ignored.extend(_leaves(self.data[name], self.key(name)))

    def matching(self, pattern: str) -> list[str]:
        """Names of the keys matching a regular expression (whole name)."""
        return [k for k in self.data if re.fullmatch(pattern, str(k))]

    def done(self) -> None:
        """Raise for the first key that was neither read nor ignored."""
        for name in self.data:
            if name not in self.used:
                path = self.key(name)
                raise PeriDEMInputError(f"unsupported PeriDEM key {path} (perifem cannot map it)", path)


def _number(raw: Any, path: str) -> float:
    if isinstance(raw, bool):
        raise PeriDEMInputError(f"{path} = {raw!r} is not a number", path)
    if isinstance(raw, (int, float)):
        return float(raw)
    if isinstance(raw, str):  # YAML 1.1 reads 1e+01 (no dot) as a string
        try:
            return float(raw)
        except ValueError:
            pass
    raise PeriDEMInputError(f"{path} = {raw!r} is not a number", path)


def _integer(raw: Any, path: str) -> int:
    value = _number(raw, path)
    if not value.is_integer():
        raise PeriDEMInputError(f"{path} = {raw!r} is not an integer", path)
    return int(value)


def _convert(raw: Any, kind: str, path: str, ignored: list[str]) -> Any:
    if kind == "float":
        value = _number(raw, path)
        if not math.isfinite(value):
            raise PeriDEMInputError(f"{path} = {raw!r} is not finite", path)
        return value
    if kind == "int":
        return _integer(raw, path)
    if kind == "bool":
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.strip().lower() in ("true", "false"):
            return raw.strip().lower() == "true"
        raise PeriDEMInputError(f"{path} = {raw!r} is not true or false", path)
    if kind == "str":
        if not isinstance(raw, str) or not raw.strip():
            raise PeriDEMInputError(f"{path} = {raw!r} is not a non-empty string", path)
        return raw.strip()
    if kind in ("floats", "ints"):
        if not isinstance(raw, list) or not raw:
            raise PeriDEMInputError(f"{path} = {raw!r} is not a list of numbers", path)
        item = _integer if kind == "ints" else _number
        return tuple(item(v, f"{path}[{i}]") for i, v in enumerate(raw))
    if kind == "table":
        return _Table(raw, path, ignored)
    raise AssertionError(kind)


def _positive(table: _Table, name: str, allow_zero: bool = False, default: Any = _REQUIRED) -> float:
    value = table.get(name, "float", default)
    if not (value >= 0 if allow_zero else value > 0):
        bound = ">= 0" if allow_zero else "> 0"
        raise PeriDEMInputError(f"{table.key(name)} = {value!r} must be {bound}", table.key(name))
    return value


def zone_pair(name: str, n_zones: int, path: str) -> tuple[int, int]:
    """Zones (i, j), i <= j, of a contact entry ``Zone_ij`` (``Zone_110`` is zones 1 and 10).

    Raises
    ------
    PeriDEMInputError
        No split of the digits into two zone numbers in 1..n_zones, or more than one.
    """
    digits = name[len("Zone_"):]
    splits = [(int(digits[:k]), int(digits[k:])) for k in range(1, len(digits))
              if digits[k] != "0" and digits[0] != "0"]
    splits = [(i, j) for i, j in splits if 1 <= i <= j <= n_zones]
    if len(splits) != 1:
        what = "no" if not splits else "more than one"
        raise PeriDEMInputError(f"{path}: {what} reading of {name!r} as Zone_ij with 1 <= i <= j <= "
                                f"{n_zones} (Zone.Zones)", path)
    return splits[0]


def _vector(table: _Table, name: str, dim: int) -> tuple[float, ...]:
    v = table.get(name, "floats")
    path = table.key(name)
    if dim == 3 and len(v) != 3:
        raise PeriDEMInputError(f"{path} = {list(v)} must have 3 components (3D scene)", path)
    if dim == 2 and (len(v) not in (2, 3) or (len(v) == 3 and v[2] != 0.0)):
        raise PeriDEMInputError(f"{path} = {list(v)} must have 2 components, or 3 with z = 0 (2D scene)", path)
    return tuple(v[:dim])


def _model(deck: _Table) -> tuple[int, float, int, str]:
    model = deck.get("Model", "table")
    dim = model.get("Dimension", "int")
    if dim not in (2, 3):
        raise PeriDEMInputError(f"Model.Dimension = {dim}: PeriDEM scenes are 2D or 3D", "Model.Dimension")
    disc = model.get("Discretization_Type", "table")
    spatial = disc.get("Spatial", "str")
    if spatial != "finite_difference":
        raise PeriDEMInputError(f"Model.Discretization_Type.Spatial = {spatial!r}: only "
                                "'finite_difference' (meshfree peridynamics) is supported",
                                "Model.Discretization_Type.Spatial")
    scheme = disc.get("Time", "str")
    if scheme not in TIME_SCHEMES:
        raise PeriDEMInputError(f"Model.Discretization_Type.Time = {scheme!r}: supported are "
                                f"{', '.join(TIME_SCHEMES)}", "Model.Discretization_Type.Time")
    disc.done()
    final_time = _positive(model, "Final_Time")
    steps = model.get("Time_Steps", "int")
    if steps < 1:
        raise PeriDEMInputError(f"Model.Time_Steps = {steps} must be >= 1", "Model.Time_Steps")
    model.done()
    return dim, final_time, steps, scheme


def _container(deck: _Table, dim: int) -> tuple[float, ...]:
    """``Container.Geometry``: a rectangle (2D) or cuboid (3D) of 6 parameters, the corners
    ``[xmin, ymin, zmin, xmax, ymax, zmax]`` (z ignored in 2D). PeriDEM keeps it but no force
    uses it (``ParticleDeck::d_contGeomData``)."""
    container = deck.get("Container", "table")
    geom = container.get("Geometry", "table")
    kind = geom.get("Type", "str")
    p = geom.get("Parameters", "floats")
    if kind != CONTAINERS[dim] or len(p) != 6:
        raise PeriDEMInputError(f"{geom.path}: a {dim}D scene supports only Type {CONTAINERS[dim]} with 6 Parameters "
                                f"[xmin, ymin, zmin, xmax, ymax, zmax] (got {kind!r} with {len(p)})", geom.path)
    geom.done()
    container.done()
    return tuple(p[:dim]) + tuple(p[3:3 + dim])


def _material(table: _Table, k: int) -> MaterialSpec | int:
    """A zone's material, or the zone number it copies."""
    if table.has("Copy_Material_Data"):
        src = table.get("Copy_Material_Data", "int")
        table.done()
        return src
    kind = table.get("Type", "str")
    if kind not in MATERIAL_MODELS:
        raise PeriDEMInputError(f"{table.key('Type')} = {kind!r}: supported are {', '.join(MATERIAL_MODELS)}",
                                table.key("Type"))
    if not table.get("Compute_From_Classical", "bool", True):
        raise PeriDEMInputError(f"{table.key('Compute_From_Classical')} = false: only peridynamic constants "
                                "computed from K and G are supported", table.key("Compute_From_Classical"))
    infl = table.get("Influence_Function", "table", None)
    influence = 0
    if infl is not None:
        influence = infl.get("Type", "int")
        if influence not in INFLUENCE:
            raise PeriDEMInputError(f"{infl.key('Type')} = {influence}: supported are 0 (J = 1) and 1 "
                                    "(J = 1 - r/delta)", infl.key("Type"))
        infl.done()
    spec = MaterialSpec(MATERIAL_MODELS[kind], _positive(table, "Horizon"), _positive(table, "Density"),
                        _positive(table, "K"), _positive(table, "G"), _positive(table, "Gc", allow_zero=True),
                        INFLUENCE[influence], k)
    table.done()
    return spec


def _resolve_copies(raw: dict, what: str, key_of) -> dict:
    """Follow ``Copy_*`` references (zone -> zone) until a defined entry; cycles are errors."""
    out = {}
    for start in raw:
        seen, cur = [start], raw[start]
        while not isinstance(cur, (MaterialSpec, ContactSpec)):
            if cur not in raw:
                raise PeriDEMInputError(f"{key_of(seen[-1])}: copies {what} of {cur}, which is not defined",
                                        key_of(seen[-1]))
            if cur in seen:
                raise PeriDEMInputError(f"{key_of(start)}: {what} copies form a cycle", key_of(start))
            seen.append(cur)
            cur = raw[cur]
        out[start] = cur
    return out


def _contact_law(table: _Table, pair: tuple[int, int]) -> ContactSpec | tuple[int, int]:
    if table.has("Copy_Contact_Data"):
        src = table.get("Copy_Contact_Data", "ints")
        if len(src) != 2:
            raise PeriDEMInputError(f"{table.key('Copy_Contact_Data')} = {list(src)} must name two zones",
                                    table.key("Copy_Contact_Data"))
        table.done()
        return tuple(sorted(src))
    restitution = table.get("Epsilon", "float")
    if not 0.0 < restitution <= 1.0:
        raise PeriDEMInputError(f"{table.key('Epsilon')} = {restitution!r} must lie in (0, 1]", table.key("Epsilon"))
    spec = ContactSpec(
        Kn=_positive(table, "Kn", allow_zero=True) * _positive(table, "Kn_Factor", default=1.0),
        radius_factor=_positive(table, "Contact_Radius_Factor"),
        damping_on=table.get("Damping_On", "bool", DEFAULT_DAMPING_ON),
        friction_on=table.get("Friction_On", "bool", DEFAULT_FRICTION_ON),
        restitution=restitution, friction=_positive(table, "Friction_Coeff", allow_zero=True, default=0.0),
        beta_n_factor=_positive(table, "Beta_n_Factor", allow_zero=True, default=1.0), source=pair)
    table.done()
    return spec


def _zones(deck: _Table, base: Path, dim: int) -> tuple[ZoneSpec, ...]:
    zone_t, part_t, mesh_t, mat_t = (deck.get(s, "table") for s in ("Zone", "Particle", "Mesh", "Material"))
    n = zone_t.get("Zones", "int")
    if n < 1:
        raise PeriDEMInputError(f"Zone.Zones = {n} must be >= 1", "Zone.Zones")
    part_t.ignore("Test_Name")
    names = [f"Zone_{k}" for k in range(1, n + 1)]
    materials_raw, rows = {}, []
    for k, name in enumerate(names, start=1):
        z = zone_t.get(name, "table")
        is_wall = z.get("Is_Wall", "bool", False)
        z.done()
        p = part_t.get(name, "table")
        if p.get("Is_Wall", "bool", is_wall) != is_wall:
            raise PeriDEMInputError(f"{p.key('Is_Wall')} disagrees with Zone.{name}.Is_Wall", p.key("Is_Wall"))
        shape = p.get("Type", "str")
        params = p.get("Parameters", "floats")
        fixed = p.get("All_Dofs_Constrained", "bool", False)
        p.ignore("Create_Particle_Using_ParticleZone_GeomObject")
        if not is_wall:
            shapes = [k for k, v in GRAIN_SHAPES.items() if v[3] == dim]
            shapes += [k for k, d in BODY_SHAPES.items() if d == dim]
            if shape in BODY_SHAPES and BODY_SHAPES[shape] == dim:
                if len(params) != 6 or not all(params[i + 3] > params[i] for i in range(3)):
                    raise PeriDEMInputError(f"{p.key('Parameters')} = {list(params)}: a {shape} needs 6 parameters "
                                            "[xmin, ymin, zmin, xmax, ymax, zmax] of positive extent",
                                            p.key("Parameters"))
            elif shape not in shapes:
                raise PeriDEMInputError(f"{p.key('Type')} = {shape!r}: {dim}D grain shapes supported are "
                                        f"{', '.join(shapes)}", p.key("Type"))
            need = 1 + len(GRAIN_SHAPES[shape][1]) if shape in GRAIN_SHAPES else 0
            if need and (len(params) < need or params[0] <= 0):
                raise PeriDEMInputError(f"{p.key('Parameters')} = {list(params)}: {shape} needs a positive radius "
                                        f"first and {need} leading parameters", p.key("Parameters"))
        p.done()
        m = mesh_t.get(name, "table")
        mesh_file = base / m.get("File", "str")
        m.done()
        if not (mesh_file.is_file() or mesh_file.with_suffix(".geo").is_file()):
            raise PeriDEMInputError(f"Mesh.{name}.File: no such file {mesh_file} (nor its .geo to mesh it from)",
                                    f"Mesh.{name}.File")
        materials_raw[k] = _material(mat_t.get(name, "table"), k)
        rows.append((k, is_wall, shape, params, fixed, mesh_file))
    for t in (zone_t, part_t, mesh_t, mat_t):
        t.done()
    materials = _resolve_copies(materials_raw, "material data", lambda k: f"Material.Zone_{k}.Copy_Material_Data")
    return tuple(ZoneSpec(k, w, s, p, f, mf, materials[k]) for k, w, s, p, f, mf in rows)


def _contacts(deck: _Table, n: int) -> dict:
    table = deck.get("Contact", "table")
    raw, keys = {}, {}
    for name in table.data:
        path = table.key(str(name))
        if not re.fullmatch(r"Zone_\d+", str(name)):
            raise PeriDEMInputError(f"unsupported PeriDEM key {path} (perifem cannot map it)", path)
        pair = zone_pair(str(name), n, path)
        if pair in raw:
            raise PeriDEMInputError(f"{path} repeats {keys[pair]}", path)
        raw[pair], keys[pair] = _contact_law(table.get(name, "table"), pair), path
    table.done()
    return _resolve_copies(raw, "contact data", lambda p: f"{keys[p]}.Copy_Contact_Data")


def _particle_list(table: _Table) -> tuple[int, ...]:
    ids = table.get("Particle_List", "ints")
    if min(ids) < 0:
        raise PeriDEMInputError(f"{table.key('Particle_List')} = {list(ids)}: ids start at 0",
                                table.key("Particle_List"))
    return ids


def _region(s: _Table, dim: int) -> tuple[float, ...]:
    """``Set_k.Region.Geometry``: a cuboid (3D) of 6 parameters, the box ``[xmin, ..., zmax]`` (m).
    With ``Particle_List``, PeriDEM holds the listed particles' nodes whose reference positions lie
    in it (``loading::ParticleULoading::setFixity``, selection ``region_with_include_list`` of
    ``inp::Input::setParticleDeck``)."""
    region = s.get("Region", "table")
    geom = region.get("Geometry", "table")
    kind, p = geom.get("Type", "str"), geom.get("Parameters", "floats")
    if dim != 3 or kind != "cuboid" or len(p) != 6 or not all(p[i + 3] > p[i] for i in range(3)):
        raise PeriDEMInputError(f"{geom.path}: a region must be a cuboid of 6 parameters [xmin, ymin, zmin, xmax, "
                                f"ymax, zmax] of positive extent in a 3D scene (got {kind!r} with {list(p)})", geom.path)
    geom.done()
    region.done()
    if not s.has("Particle_List"):
        raise PeriDEMInputError(f"{s.key('Region')}: a region without Particle_List (every particle's nodes in it) "
                                "is not supported", s.key("Region"))
    return p


def _displacements(deck: _Table, dim: int) -> tuple[DisplacementSet, ...]:
    table = deck.get("Displacement_BC", "table", None)
    if table is None:
        return ()
    n = table.get("Sets", "int")
    out = []
    for k in range(1, n + 1):
        s = table.get(f"Set_{k}", "table")
        region = _region(s, dim) if s.has("Region") else None
        directions = s.get("Direction", "ints")
        if not set(directions) <= set(range(1, dim + 1)):
            raise PeriDEMInputError(f"{s.key('Direction')} = {list(directions)}: {dim}D directions are 1 to {dim}",
                                    s.key("Direction"))
        zero = s.get("Zero_Displacement", "bool", False)
        velocity = 0.0
        tf = s.get("Time_Function", "table", None)
        if tf is not None:
            kind = tf.get("Type", "str")
            par = tf.get("Parameters", "floats", (0.0,))
            if kind == "linear":  # u(t) = a t along each direction
                velocity = 0.0 if zero else par[0]
            elif kind != "constant" or (par[0] != 0.0 and not zero):
                raise PeriDEMInputError(f"{tf.key('Type')} = {kind!r} with Parameters {list(par)}: only a zero "
                                        "constant or a linear (constant-velocity) displacement is supported",
                                        tf.key("Type"))
            tf.done()
        elif not zero:
            raise PeriDEMInputError(f"{s.key('Time_Function')}: missing (and Zero_Displacement is not true)",
                                    s.key("Time_Function"))
        sf = s.get("Spatial_Function", "table", None)
        if sf is not None:
            if sf.get("Type", "str") != "constant":
                raise PeriDEMInputError(f"{sf.key('Type')}: only a constant spatial function is supported",
                                        sf.key("Type"))
            sf.ignore("Parameters")
            sf.done()
        out.append(DisplacementSet(s.path, _particle_list(s), tuple(sorted(d - 1 for d in set(directions))),
                                   velocity, region))
        s.done()
    table.used.update(f"Set_{k}" for k in range(1, n + 1))
    table.done()
    return tuple(out)


def _velocities(deck: _Table, dim: int) -> tuple[VelocitySet, ...]:
    ic = deck.get("IC", "table", None)
    if ic is None:
        return ()
    out = []
    cv = ic.get("Constant_Velocity", "table", None)
    if cv is not None:
        out.append(VelocitySet(cv.path, _vector(cv, "Velocity_Vector", dim), _particle_list(cv)))
        cv.done()
    ic.done()
    return tuple(out)


def _placement(deck: _Table, base: Path) -> tuple[Path, str]:
    pg = deck.get("Particle_Generation", "table")
    file = base / pg.get("From_File", "str")
    fmt = pg.get("File_Data_Type", "str")
    if fmt not in PLACEMENT_FORMATS:
        raise PeriDEMInputError(f"Particle_Generation.File_Data_Type = {fmt!r}: supported are "
                                f"{', '.join(PLACEMENT_FORMATS)}", "Particle_Generation.File_Data_Type")
    if not file.is_file():
        raise PeriDEMInputError(f"Particle_Generation.From_File: no such file {file}", "Particle_Generation.From_File")
    pg.done()
    return file, fmt


def read_input(path: str | Path) -> PeriDEMInput:
    """Read and check a PeriDEM 2D or 3D YAML deck.

    Parameters
    ----------
    path : path
        ``input_0.yaml``; mesh and placement files are looked up relative to its folder.

    Returns
    -------
    PeriDEMInput

    Raises
    ------
    PeriDEMInputError
        An unknown, malformed or unsupported physics key (the message and ``key`` name its path).

    Warns
    -----
    IgnoredKeysWarning
        Once, listing every key without physical meaning here.
    """
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: invalid YAML: {err}") from None
    ignored: list[str] = []
    deck = _Table(data, "", ignored)
    deck.ignore(*IGNORED_SECTIONS)
    output_interval = None
    if isinstance(data.get("Output"), dict) and "Output_Interval" in data["Output"]:
        output_interval = _integer(data["Output"]["Output_Interval"], "Output.Output_Interval")
        ignored.remove("Output.Output_Interval")
    dim, final_time, steps, scheme = _model(deck)
    container = _container(deck, dim)
    zones = _zones(deck, path.parent, dim)
    contact = _contacts(deck, len(zones))
    placement_file, placement_format = _placement(deck, path.parent)
    force = deck.get("Force_BC", "table", None)
    gravity = (0.0,) * dim
    if force is not None:
        gravity = _vector(force, "Gravity", dim) if force.has("Gravity") else gravity
        force.done()
    velocities, displacements = _velocities(deck, dim), _displacements(deck, dim)
    deck.done()
    if ignored:
        warnings.warn(f"{path}: PeriDEM keys without physical meaning in perifem, not imported: "
                      + ", ".join(ignored), IgnoredKeysWarning, stacklevel=2)
    return PeriDEMInput(path, dim, final_time, steps, scheme, container, zones, contact, placement_file,
                        placement_format, gravity, velocities, displacements, output_interval, tuple(ignored))
