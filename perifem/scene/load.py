"""Read and validate scene files into one normalized, frozen structure.

:func:`validate` walks the declarative schema (:mod:`perifem.scene.schema`) with one generic
checker, so that every key gets the same treatment: unknown keys (with the closest valid name),
wrong types, out-of-range values, exclusive or joint key groups, and defaults. Cross-field checks
follow (names that refer to other tables, shape-family parameters, dimensions, container extent,
files). The first problem raises :class:`SceneError` with one message naming the key path and
the bound, before any work starts.

The result is a :class:`Scene` of frozen dataclasses generated from the schema: one field per
key, with every default filled in, so downstream code reads ``scene.grains[0].mesh_size`` and
``scene.contact.law("cross", "floor").Kn`` without re-checking anything.

Examples
--------
>>> scene = validate({
...     "packing": {"container": [0, 0, 0.02, 0.04], "packing_fraction": 0.3},
...     "materials": {"stiff": {"rho": 1200.0, "K": 2e9}},
...     "grains": [{"name": "c", "family": "cross", "size": 1e-3, "mesh_size": 1e-4,
...                 "material": "stiff", "count": 10}],
...     "time": {"t_end": 0.1},
... })
>>> scene.grains[0].horizon, scene.loads.gravity
(0.0004, (0.0, -9.81))
"""
from __future__ import annotations

import csv
import dataclasses
import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Iterator

from perifem.scene.overrides import OverrideError, apply_overrides
from perifem.scene.schema import (PLACEMENT_COLUMNS, PLACEMENT_OPTIONAL, REQUIRED, SCENE, TYPES, Key,
                                  Section, _walk)

__all__ = ["SceneError", "FrozenMap", "Scene", "grain_measure", "load_scene", "validate"]


class SceneError(ValueError):
    """An invalid scene: one message naming the key path and what is allowed.

    Attributes
    ----------
    message : str
        The problem, without the file name.
    key : str or None
        Dotted key path (``"grains[1].mesh_size"``) where one applies.
    source : str or None
        Scene file (or label) the data came from.
    """

    def __init__(self, message: str, key: str | None = None, source: str | None = None) -> None:
        self.message, self.key, self.source = message, key, source
        super().__init__(f"{source}: {message}" if source else message)


class FrozenMap(Mapping):
    """A read-only, picklable mapping (family parameters, materials by name)."""

    def __init__(self, data: Mapping | None = None) -> None:
        self._data = dict(data or {})

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"FrozenMap({self._data!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self) == dict(other)

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._data.items())))

    def __reduce__(self):
        return (FrozenMap, (self._data,))


# --- generated dataclasses ----------------------------------------------------------------------
_ANNOTATIONS = {"float": "float | None", "int": "int | None", "bool": "bool", "str": "str | None",
                "path": "Path | None", "vector": "tuple[float, ...] | None", "names": "tuple[str, ...]",
                "boxes": "tuple[tuple[float, ...], ...]",
                "table": "FrozenMap"}
_CHILD_ANNOTATIONS = {"table": "{}", "array": "tuple[{}, ...]", "named": "FrozenMap[str, {}]"}


def _contact_law(self, a: str, b: str):
    """The contact law between grain types or walls ``a`` and ``b`` (order does not matter)."""
    for pair in self.pairs:
        if set(pair.between) == {a, b}:
            return pair
    fields = {k: getattr(self, k) for k in _field_names(CONTACT_LAW_SECTION) if k != "between"}
    return ContactLaw(between=(a, b), **fields)


def _grain_type(self, name: str):
    """The ``[[grains]]`` entry called ``name``."""
    for g in self.grains:
        if g.name == name:
            return g
    raise KeyError(name)


_EXTRA_FIELDS = {
    "Scene": [("source", "str", "scene file path or label"),
              ("base_dir", "Path", "directory that relative paths were resolved against")],
    "Material": [("name", "str", "table name in [materials.NAME]")],
}
_METHODS = {"Contact": {"law": _contact_law}, "Scene": {"grain_type": _grain_type}}


def _field_names(section: Section) -> list[str]:
    return [k.name for k in section.keys] + [c.name for c in section.children]


def _make_record(section: Section) -> type:
    """A frozen dataclass with one field per key and nested section, documented from the schema."""
    extras = _EXTRA_FIELDS.get(section.record, [])
    fields = [(name, ann) for name, ann, _ in extras]
    fields += [(k.name, _ANNOTATIONS[k.type]) for k in section.keys]
    fields += [(c.name, _CHILD_ANNOTATIONS[c.form].format(c.record)) for c in section.children]
    if section.record == "Scene":
        fields.append(("overrides", "tuple[str, ...]", dataclasses.field(default=())))
    cls = dataclasses.make_dataclass(section.record, fields, frozen=True,
                                     namespace=dict(_METHODS.get(section.record, {})))
    cls.__module__ = __name__
    doc = [section.doc, "", "Attributes", "----------"]
    for name, ann, text in extras:
        doc += [f"{name} : {ann}", f"    {text}"]
    for k in section.keys:
        unit = f" ({k.unit})" if k.unit else ""
        doc += [f"{k.name} : {_ANNOTATIONS[k.type]}", f"    {k.doc}{unit}; default {k.describe_default()}."]
    for c in section.children:
        doc += [f"{c.name} : {_CHILD_ANNOTATIONS[c.form].format(c.record)}", f"    {c.doc}"]
    if section.record == "Scene":
        doc += ["overrides : tuple of str", "    The ``key.path=value`` assignments applied before validation."]
    cls.__doc__ = "\n".join(doc)
    return cls


_RECORDS = {section.record: _make_record(section) for section, _ in _walk(SCENE)}
PACKING, MATERIALS, GRAINS, WALLS, CONTACT = (SCENE.child(n) for n in ("packing", "materials", "grains",
                                                                       "walls", "contact"))
CONTACT_LAW_SECTION = CONTACT.child("pairs")
Scene = _RECORDS["Scene"]
ModelSettings = _RECORDS["ModelSettings"]
Packing = _RECORDS["Packing"]
Material = _RECORDS["Material"]
GrainType = _RECORDS["GrainType"]
Wall = _RECORDS["Wall"]
Loads = _RECORDS["Loads"]
TimeSettings = _RECORDS["TimeSettings"]
Contact = _RECORDS["Contact"]
ContactLaw = _RECORDS["ContactLaw"]
Stop = _RECORDS["Stop"]
Column = _RECORDS["Column"]
Output = _RECORDS["Output"]
Solver = _RECORDS["Solver"]


# --- generic checks -----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Context:
    dim: int
    base_dir: Path


def _suggest(name: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(name, valid, n=1)
    return f"did you mean '{close[0]}'? " if close else ""


def _length(key: Key, ctx: _Context) -> tuple[int, str]:
    if key.length == "dim":
        return ctx.dim, f"packing.dim = {ctx.dim}"
    if key.length == "2dim":
        return 2 * ctx.dim, f"2 x packing.dim = {ctx.dim}"
    return int(key.length), ""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _wrong_type(path: str, raw: Any, expected: str, unit: str = "") -> SceneError:
    unit = f" ({unit})" if unit else ""
    return SceneError(f"{path} = {raw!r} has the wrong type: expected {expected}{unit}", path)


def _check_number(value: float, key: Key, path: str) -> None:
    if isinstance(value, float) and math.isnan(value):
        raise SceneError(f"{path} = nan is not a number", path)
    if key.bounds is not None and not key.bounds.contains(value):
        unit = f" {key.unit}" if key.unit else ""
        raise SceneError(f"{path} = {value!r} is outside its valid range {key.bounds.text()}{unit}", path)
    if key.choices and value not in key.choices:
        raise SceneError(f"{path} = {value!r} is not one of {key.describe_range()}", path)


def _check_value(raw: Any, key: Key, path: str, ctx: _Context) -> Any:
    """Check one given value against its key; return it normalized (tuples, floats, Paths)."""
    t = key.type
    if t == "float":
        if not _is_number(raw):
            raise _wrong_type(path, raw, "a number", key.unit)
        _check_number(float(raw), key, path)
        return float(raw)
    if t == "int":
        if not isinstance(raw, int) or isinstance(raw, bool):
            raise _wrong_type(path, raw, "an integer", key.unit)
        _check_number(raw, key, path)
        return raw
    if t == "bool":
        if not isinstance(raw, bool):
            raise _wrong_type(path, raw, "true or false")
        return raw
    if t in ("str", "path"):
        if not isinstance(raw, str) or not raw.strip():
            raise _wrong_type(path, raw, "a non-empty string")
        if key.choices and raw not in key.choices:
            hint = _suggest(raw, list(key.choices)).rstrip()
            hint = f" ({hint})" if hint else ""
            raise SceneError(f"{path} = {raw!r} is not one of {key.describe_range()}{hint}", path)
        if t == "str":
            return raw
        file = ctx.base_dir / raw
        if not file.is_file():
            raise SceneError(f"{path} = {raw!r}: no such file (looked for {file})", path)
        return file
    if t in ("vector", "names"):
        n, why = _length(key, ctx)
        item_ok = _is_number if t == "vector" else (lambda v: isinstance(v, str))
        what = f"a list of {n} {'numbers' if t == 'vector' else 'names'}"
        if not isinstance(raw, list) or not all(item_ok(v) for v in raw):
            raise _wrong_type(path, raw, what, key.unit)
        if len(raw) != n:
            because = f" ({why})" if why else ""
            raise SceneError(f"{path} has {len(raw)} components; expected {n}{because}", path)
        if t == "vector":
            if not all(math.isfinite(v) for v in raw):
                raise SceneError(f"{path} = {raw!r} must be finite", path)
            return tuple(float(v) for v in raw)
        return tuple(raw)
    if t == "boxes":
        n = 2 * ctx.dim
        if not isinstance(raw, list) or not all(isinstance(b, list) and all(_is_number(v) for v in b) for b in raw):
            raise _wrong_type(path, raw, f"a list of boxes of {n} numbers", key.unit)
        for i, box in enumerate(raw):
            if len(box) != n or not all(math.isfinite(v) for v in box):
                raise SceneError(f"{path}[{i}] = {box!r} must be {n} finite numbers (2 x packing.dim = {ctx.dim})",
                                 f"{path}[{i}]")
            _check_box(tuple(box), f"{path}[{i}]")
        return tuple(tuple(float(v) for v in box) for box in raw)
    if t == "table":
        if not isinstance(raw, dict):
            raise _wrong_type(path, raw, "a table")
        return FrozenMap(raw)
    raise AssertionError(f"unhandled type {t!r} (known: {', '.join(TYPES)})")


def _check_table(raw: Any, section: Section, prefix: str, ctx: _Context) -> dict[str, Any]:
    """Check one table against ``section``; return every key (defaults filled) and nested section."""
    label = prefix.rstrip(".") or "the scene"
    if not isinstance(raw, dict):
        raise SceneError(f"{label} must be a table, got {raw!r}", label)
    valid = section.names()
    for name in raw:
        if name not in valid:
            path = f"{prefix}{name}"
            raise SceneError(f"unknown key '{path}' ({_suggest(name, valid)}valid: {', '.join(valid)})", path)
    kind = None
    if section.discriminator:
        dkey = section.key(section.discriminator)
        if dkey.name not in raw:
            raise SceneError(f"missing required key '{prefix}{dkey.name}' ({dkey.describe_range()})",
                             prefix + dkey.name)
        kind = _check_value(raw[dkey.name], dkey, prefix + dkey.name, ctx)
    for key in section.keys:
        if key.name in raw and key.kinds and kind not in key.kinds:
            raise SceneError(f"{prefix}{key.name} does not apply to {prefix}{section.discriminator} = "
                             f"'{kind}' (only to: {', '.join(key.kinds)})", prefix + key.name)
    settled = set()
    for group in section.groups:
        present = [n for n in group.names if n in raw]
        paths = [f"{prefix}{n}" for n in group.names]
        if group.rule == "exactly one" and not present:
            raise SceneError(f"{label}: give exactly one of {' or '.join(paths)} (none is set)", paths[0])
        if group.rule in ("exactly one", "at most one") and len(present) > 1:
            raise SceneError(f"{' and '.join(prefix + n for n in present)} are mutually exclusive: "
                             f"give {group.rule} of them", prefix + present[1])
        if group.rule == "all or none" and 0 < len(present) < len(group.names):
            missing = next(n for n in group.names if n not in raw)
            raise SceneError(f"{prefix}{missing} is required with {prefix}{present[0]}", prefix + missing)
        if present:
            settled.update(group.names)
    given = {key.name: _check_value(raw[key.name], key, prefix + key.name, ctx)
             for key in section.keys if key.name in raw}
    values: dict[str, Any] = {}
    for key in section.keys:
        if key.name in given:
            values[key.name] = given[key.name]
        elif (key.kinds and kind not in key.kinds) or key.name in settled:
            values[key.name] = None
        else:
            default = key.default_for(ctx.dim)
            if default is REQUIRED:
                raise SceneError(f"missing required key '{prefix}{key.name}' ({key.doc})", prefix + key.name)
            values[key.name] = FrozenMap(default) if isinstance(default, dict) else default
    for child in section.children:
        values[child.name] = _check_section(raw.get(child.name), child, prefix, ctx)
    return values


def _check_section(raw: Any, section: Section, parent: str, ctx: _Context) -> Any:
    """Check a (possibly absent) section in its form: one table, an array or named tables."""
    path = f"{parent}{section.name}"
    header = section.toml_header(parent.rstrip("."))
    if raw is None:
        if section.required:
            raise SceneError(f"missing section {header} ({section.doc.split('.')[0].lower()})", path)
        raw = {} if section.form != "array" else []
    if section.form == "table":
        return _check_table(raw, section, path + ".", ctx)
    if section.form == "array":
        if not isinstance(raw, list):
            raise SceneError(f"{path} must be an array of tables: write {header} before each entry", path)
        if section.required and not raw:
            raise SceneError(f"{path} needs at least one {header} entry", path)
        return [_check_table(item, section, f"{path}[{i}].", ctx) for i, item in enumerate(raw)]
    if not isinstance(raw, dict) or not all(isinstance(v, dict) for v in raw.values()):
        raise SceneError(f"{path} must hold named tables: write {header}", path)
    if section.required and not raw:
        raise SceneError(f"{path} needs at least one {header} table", path)
    return {name: _check_table(item, section, f"{path}.{name}.", ctx) for name, item in raw.items()}


def _record(section: Section, values: Mapping[str, Any], **extra: Any) -> Any:
    return _RECORDS[section.record](**{**values, **extra})


# --- cross-field checks -------------------------------------------------------------------------
def _check_box(box: tuple[float, ...], path: str) -> None:
    dim = len(box) // 2
    for axis in range(dim):
        lo, hi = box[axis], box[axis + dim]
        if not hi > lo:
            ax = "xyz"[axis]
            raise SceneError(f"{path} = {list(box)} must have positive extent: "
                             f"{ax}max = {hi:g} is not above {ax}min = {lo:g}", path)


def _refer(name: str, defined: list[str], path: str, what: str) -> None:
    if name not in defined:
        raise SceneError(f"{path} = {name!r} is not {what} ({_suggest(name, defined)}defined: "
                         f"{', '.join(defined) or '(none)'})", path)


def _placement_rows(file: Path, dim: int, path: str) -> int:
    """Check the header of a placement CSV and return its number of data rows."""
    with open(file, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    header = [c.strip() for c in rows[0]] if rows else []
    need, allowed = PLACEMENT_COLUMNS[dim], PLACEMENT_COLUMNS[dim] + PLACEMENT_OPTIONAL
    bad = [c for c in need if c not in header] + [c for c in header if c not in allowed]
    if bad or len(rows) < 2:
        raise SceneError(f"{path} = {file.name!r}: needs a header {', '.join(need)} "
                         f"(optional: {', '.join(PLACEMENT_OPTIONAL)}) and at least one row; "
                         f"got header {header}", path)
    return len(rows) - 1


def _shape_params(g: dict[str, Any], ctx: _Context, where: str) -> FrozenMap:
    """Checked family parameters; for a shape file, the file read and checked (no parameters)."""
    from perifem.shapes import families, get_family

    if g["shape_file"] is not None:
        from perifem.shapes.user import ShapeFileError, read_shape, shape_dim

        path = where + "shape_file"
        if g["params"]:
            raise SceneError(f"{where}params applies to a family, not to {path} (a shape file has no parameters)",
                             where + "params")
        try:
            if shape_dim(g["shape_file"]) != ctx.dim:
                raise SceneError(f"{path} = {g['shape_file'].name!r} holds a {shape_dim(g['shape_file'])}D shape "
                                 f"but packing.dim = {ctx.dim}", path)
            read_shape(g["shape_file"])
        except ShapeFileError as err:
            raise SceneError(f"{path} = {g['shape_file'].name!r}: {err.defect}", path) from None
        return FrozenMap()
    known = sorted(f.name for f in families())
    _refer(g["family"], known, where + "family", "a registered shape family")
    fam = get_family(g["family"])
    if fam.dim != ctx.dim:
        raise SceneError(f"{where}family = {fam.name!r} is {fam.dim}D but packing.dim = {ctx.dim}", where + "family")
    try:
        return FrozenMap(fam.resolve(dict(g["params"]), where=f"{where}params."))
    except ValueError as err:
        raise SceneError(str(err), where + "params") from None


def grain_measure(grain: Any) -> float:
    """Nominal area (2D) or volume (3D) of a validated grain type's shape (unit outer radius)."""
    if grain.shape_file is not None:
        from perifem.shapes.user import read_shape

        return read_shape(grain.shape_file).measure
    from perifem.shapes import get_family

    return get_family(grain.family).exact_measure(grain.params)


def _grain(i: int, g: dict[str, Any], ctx: _Context, materials: list[str], model_kind: str) -> Any:
    where = f"grains[{i}]."
    params = _shape_params(g, ctx, where)
    _refer(g["material"], materials, where + "material", "a [materials.NAME] table")
    m = g["horizon_factor"]
    mesh_size = g["mesh_size"] if g["mesh_size"] is not None else g["horizon"] / m
    if not mesh_size < g["size"]:
        src = "mesh_size" if g["mesh_size"] is not None else "horizon / horizon_factor"
        raise SceneError(f"{where}{src} = {mesh_size:g} m must be below {where}size = {g['size']:g} m",
                         where + "mesh_size")
    count = g["count"]
    if g["placement"] is not None:
        count = _placement_rows(g["placement"], ctx.dim, where + "placement")
    return _record(GRAINS, {**g, "params": params, "mesh_size": mesh_size, "horizon": mesh_size * m,
                            "model": g["model"] or model_kind, "count": count})


def _wall(i: int, w: dict[str, Any], container: tuple[float, ...], materials: list[str]) -> Any:
    where = f"walls[{i}]."
    w = {**w, "name": w["name"] or f"wall{i}"}
    if w["kind"] == "plane":
        norm = math.sqrt(sum(c * c for c in w["normal"]))
        if norm == 0.0:
            raise SceneError(f"{where}normal = {list(w['normal'])} must be non-zero", where + "normal")
        w["normal"] = tuple(c / norm for c in w["normal"])
        if w["force"] is not None and w["mass"] is None:
            raise SceneError(f"{where}mass is required with {where}force (a force-controlled wall)", where + "mass")
    if w["kind"] == "box":
        w["bounds"] = w["bounds"] or container
        _check_box(w["bounds"], where + "bounds")
    if w["kind"] == "mesh" and not w["fixed"] and w["material"] is None:
        raise SceneError(f"{where}material is required when {where}fixed = false (a free body)", where + "material")
    if w["material"] is not None:
        _refer(w["material"], materials, where + "material", "a [materials.NAME] table")
    if w["velocity"] is None and w["force"] is None:
        w["velocity"] = (0.0,) * (len(container) // 2)
    return _record(WALLS, w)


def _contact(c: dict[str, Any], grains: list[str], walls: list[str]) -> Any:
    """Fill each pair's missing keys from the defaults (exclusive groups as a whole)."""
    pairs, seen = [], {}
    for i, p in enumerate(c["pairs"]):
        where = f"contact.pairs[{i}].between"
        for name in p["between"]:
            _refer(name, grains + walls, where, "a grain type or wall")
        key = frozenset(p["between"])
        if key in seen:
            raise SceneError(f"{where} = {list(p['between'])} repeats contact.pairs[{seen[key]}]", where)
        if all(n in walls for n in p["between"]):
            raise SceneError(f"{where} = {list(p['between'])}: walls do not touch each other; "
                             "a pair needs a grain type", where)
        seen[key] = i
        merged = dict(p)
        for group in CONTACT_LAW_SECTION.groups:
            if all(p[n] is None for n in group.names):
                merged.update({n: c[n] for n in group.names})
        for k in CONTACT_LAW_SECTION.keys:
            if merged[k.name] is None and not any(k.name in g.names for g in CONTACT_LAW_SECTION.groups):
                merged[k.name] = c[k.name]
        pairs.append(_record(CONTACT_LAW_SECTION, merged))
    return _record(CONTACT, {**c, "pairs": tuple(pairs)})


def _check_fill(pk: dict[str, Any], packed: list[Any]) -> None:
    """The grains placed by count must fit in the filled part of the container."""
    dim, box = pk["dim"], pk["container"]
    extent = [box[a + dim] - box[a] for a in range(dim)]
    if pk["height"] is not None and pk["height"] > extent[-1]:
        raise SceneError(f"packing.height = {pk['height']:g} m exceeds the container height {extent[-1]:g} m",
                         "packing.height")
    if not packed:
        return
    if pk["method"] == "deposition":
        if dim != 2 or len(packed) != 1:
            raise SceneError(f"packing.method = 'deposition' places one 2D grain type by count; this scene has "
                             f"{len(packed)} such types in {dim}D", "packing.method")
        if pk["packing_fraction"] is None or pk["height"] is not None:
            raise SceneError("packing.method = 'deposition' needs packing.packing_fraction (the bulk fraction of "
                             "the start) and no packing.height", "packing.packing_fraction")
    elif pk["method"] != "random":  # the lattice fills from the floor; whether the grains fit is checked there
        for key in ("packing_fraction", "height"):
            if pk[key] is not None:
                raise SceneError(f"packing.{key} is not used by packing.method = {pk['method']!r} (the lattice "
                                 "fills the container from the floor up); remove it", f"packing.{key}")
        return
    if pk["packing_fraction"] is None and pk["height"] is None:
        raise SceneError("packing: give packing.packing_fraction or packing.height for the grains placed "
                         "by count", "packing.packing_fraction")
    measure = sum(g.count * grain_measure(g) * g.size**dim for g in packed)
    cross_section = math.prod(extent[:-1])
    if pk["packing_fraction"] is not None:
        need = measure / (pk["packing_fraction"] * cross_section)
        if need > extent[-1]:
            raise SceneError(f"packing.packing_fraction = {pk['packing_fraction']:g} needs a filled height of "
                             f"{need:.3g} m for the grains placed by count, above the container height "
                             f"{extent[-1]:g} m", "packing.packing_fraction")
    else:
        fraction = measure / (pk["height"] * cross_section)
        if fraction >= 1.0:
            raise SceneError(f"packing.height = {pk['height']:g} m is too low: the grains placed by count "
                             f"would fill {fraction:.3g} times it (must be below 1)", "packing.height")


def _material(name: str, m: dict[str, Any]) -> Any:
    if m["model"] == "lps" and m["nu"] is None and m["G"] is None:
        path = f"materials.{name}"
        raise SceneError(f"{path}.model = 'lps' needs a second elastic constant: give {path}.nu or {path}.G",
                         path + ".model")
    return _record(MATERIALS, m, name=name)


def _dimension(data: Mapping[str, Any]) -> int:
    """``packing.dim`` checked on its own first: vector lengths depend on it."""
    key = PACKING.key("dim")
    packing = data.get("packing")
    if isinstance(packing, dict) and "dim" in packing:
        return _check_value(packing["dim"], key, "packing.dim", _Context(key.default, Path()))
    return key.default


def _build(data: Mapping[str, Any], source: str, base_dir: Path) -> Any:
    if not isinstance(data, Mapping):
        raise SceneError(f"a scene must be a table of sections, got {type(data).__name__}")
    ctx = _Context(_dimension(data), base_dir)
    v = _check_table(dict(data), SCENE, "", ctx)
    pk = v["packing"]
    _check_box(pk["container"], "packing.container")
    materials = {name: _material(name, m) for name, m in v["materials"].items()}
    names = list(materials)
    model = _record(SCENE.child("model"), v["model"])
    grains = [_grain(i, g, ctx, names, model.kind) for i, g in enumerate(v["grains"])]
    _check_fill(pk, [g for g, raw in zip(grains, v["grains"]) if raw["count"] is not None])
    walls = [_wall(i, w, pk["container"], names) for i, w in enumerate(v["walls"])]
    seen: dict[str, str] = {}
    labelled = [(f"grains[{i}]", g) for i, g in enumerate(grains)] + [(f"walls[{i}]", w) for i, w in enumerate(walls)]
    for label, obj in labelled:
        if obj.name in seen:
            raise SceneError(f"{label}.name = {obj.name!r} is already used by {seen[obj.name]}", f"{label}.name")
        seen[obj.name] = label
    time = v["time"]
    if time["force_dt"] and time["dt"] is None:
        raise SceneError("time.force_dt = true needs time.dt", "time.force_dt")
    if time["adaptive"] and time["dt"] is not None:
        raise SceneError("time.adaptive = true chooses the step itself: remove time.dt", "time.adaptive")
    if v["contact"]["surface"] == "sampled" and not time["adaptive"]:
        raise SceneError('contact.surface = "sampled" needs time.adaptive = true (the static rigid step counts '
                         "the mesh's boundary nodes)", "contact.surface")
    if v["contact"]["surface"] == "all_nodes" and any(g.model != "peridynamic" for g in grains):
        raise SceneError('contact.surface = "all_nodes" is for peridynamic grains: set [model] kind = '
                         '"peridynamic" for every grain type', "contact.surface")
    if time["adaptive"] and any(g.model == "peridynamic" for g in grains):
        raise SceneError("time.adaptive = true is for rigid runs: every grain type must be rigid", "time.adaptive")
    output = dict(v["output"])
    stem = Path(source).stem if source.endswith(".toml") else "scene"
    output["dir"] = output["dir"] or f"results/{stem}"
    return _record(SCENE, {
        **v, "packing": _record(PACKING, pk), "model": model, "materials": FrozenMap(materials),
        "grains": tuple(grains), "walls": tuple(walls),
        "loads": _record(SCENE.child("loads"), v["loads"]), "time": _record(SCENE.child("time"), time),
        "contact": _contact(v["contact"], [g.name for g in grains], [w.name for w in walls]),
        "stop": _record(SCENE.child("stop"), v["stop"]), "column": _record(SCENE.child("column"), v["column"]),
        "output": _record(SCENE.child("output"), output), "solver": _record(SCENE.child("solver"), v["solver"]),
    }, source=source, base_dir=base_dir)


def validate(data: Mapping[str, Any], source: str = "<scene>", base_dir: str | Path | None = None) -> Any:
    """Check a parsed scene and return it normalized.

    Parameters
    ----------
    data : mapping
        The scene as parsed from TOML.
    source : str
        File name or label put in front of error messages and stored in ``Scene.source``.
    base_dir : path, optional
        Directory that relative file paths (placement, meshes) are resolved against; default:
        the working directory.

    Returns
    -------
    Scene
        Frozen dataclasses with every default filled in.

    Raises
    ------
    SceneError
        The first problem found, naming the key path and the bound.
    """
    base = Path(base_dir if base_dir is not None else ".").absolute()
    try:
        return _build(data, source, base)
    except SceneError as err:
        raise SceneError(err.message, err.key, source) from None


def load_scene(path: str | Path, overrides: Sequence[str] = ()) -> Any:
    """Read a TOML scene file and :func:`validate` it (paths relative to the file's directory).

    ``overrides`` are ``key.path=value`` assignments applied before the validation
    (:mod:`perifem.scene.overrides`), kept in the scene's ``overrides``.

    Raises
    ------
    SceneError
        Unreadable file, TOML syntax error, an override naming no key, or an invalid scene.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as err:
        raise SceneError(f"cannot read scene file: {err.strerror}", source=str(path)) from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"invalid TOML: {err}", source=str(path)) from None
    try:
        data = apply_overrides(data, overrides)
    except OverrideError as err:
        raise SceneError(str(err), source=str(path)) from None
    scene = validate(data, source=str(path), base_dir=path.parent)
    return dataclasses.replace(scene, overrides=tuple(overrides)) if overrides else scene
