"""``-o key.path=value``: change a parsed scene before validation.

A path names one key through the schema's sections: ``time.dt``, ``contact.Kn``,
``grains[0].velocity``, ``materials.stiff.K``, ``contact.pairs[1].friction``,
``solver.kernel``. The value is read as a TOML value (``1e-7``, ``true``, ``[0.0, -9.81]``,
``"text"``); a string key also takes bare text (``output.dir=results/a``). Numbers are typed by
the key: an integer given for a number key becomes a float, an integral float (``1e8``) for an
integer key an integer. An empty value (``time.t_end=``) removes the key, so that another of its
group can be given (``-o time.t_end= -o time.steps=100``). The validation that follows checks the
values and names the key path in its messages; a path that names no key fails here, with the
closest valid name.
"""
from __future__ import annotations

import copy
import difflib
import re
import tomllib
from collections.abc import Sequence
from typing import Any

from perifem.scene.schema import SCENE, Key, Section

__all__ = ["OverrideError", "apply_overrides", "parse_override"]

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


class OverrideError(ValueError):
    """A ``-o`` assignment that names no key of the scene schema, or is not ``path=value``."""


def _suggestion(name: str, valid: list[str], prefix: str) -> str:
    close = difflib.get_close_matches(name, valid, n=1)
    return f"did you mean '{prefix}{close[0]}'? " if close else ""


def parse_override(text: str) -> tuple[list[tuple[str, int | None]], str]:
    """Split ``path=value`` into path segments (name, index or None) and the value text."""
    if "=" not in text:
        raise OverrideError(f"-o {text!r}: expected key.path=value (e.g. time.dt=1e-7)")
    path, value = text.split("=", 1)
    segments = []
    for part in path.strip().split("."):
        m = _SEGMENT.match(part)
        if not m:
            raise OverrideError(f"-o {text!r}: {part!r} is not a key name or name[index]")
        segments.append((m.group(1), int(m.group(2)) if m.group(2) is not None else None))
    return segments, value.strip()


def _typed(text: str, key: Key) -> Any:
    """The TOML value of ``text``, typed by ``key``."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # bare text: the validator says what the key needs
    if key.type in ("str", "path") and not isinstance(value, str):
        value = text
    if key.type == "float" and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if key.type == "int" and isinstance(value, float) and value.is_integer():
        value = int(value)
    if key.type == "vector" and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def _descend(data: dict, section: Section, name: str, index: int | None, segments: list, done: str, text: str
             ) -> tuple[Any, Section, str]:
    """The container of child section ``name`` (its entry ``index``, or its named table next)."""
    child = section.child(name)
    where = f"{done}{name}"
    if child.form == "table":
        if index is not None:
            raise OverrideError(f"-o {text!r}: [{name}] is one table, not an array: write {where}.KEY")
        return data.setdefault(name, {}), child, where + "."
    if child.form == "array":
        entries = data.get(name, [])
        if index is None or index >= len(entries):
            have = f"the scene has {len(entries)} {child.toml_header(done.rstrip('.'))} entries"
            raise OverrideError(f"-o {text!r}: give an index {where}[i] below {len(entries)} ({have})")
        return entries[index], child, f"{where}[{index}]."
    if not segments:
        raise OverrideError(f"-o {text!r}: {where} holds named tables: write {where}.NAME.KEY")
    entry, entry_index = segments.pop(0)
    if entry_index is not None:
        raise OverrideError(f"-o {text!r}: {where}.{entry} is a named table, not an array")
    return data.setdefault(name, {}).setdefault(entry, {}), child, f"{where}.{entry}."


def apply_overrides(data: dict, assignments: Sequence[str]) -> dict:
    """A copy of the parsed scene ``data`` with every ``path=value`` of ``assignments`` set.

    Raises
    ------
    OverrideError
        For a malformed assignment or a path that names no key (with the closest valid name).
    """
    data = copy.deepcopy(dict(data))
    for text in assignments:
        segments, value = parse_override(text)
        container, section, done = data, SCENE, ""
        while True:
            name, index = segments.pop(0)
            if name in [c.name for c in section.children]:
                if not segments and section.child(name).form != "array":
                    raise OverrideError(f"-o {text!r}: {done}{name} is a section: give one of its keys "
                                        f"({', '.join(section.child(name).names())})")
                container, section, done = _descend(container, section, name, index, segments, done, text)
                if not segments:
                    raise OverrideError(f"-o {text!r}: {done.rstrip('.')} is a table: give one of its keys "
                                        f"({', '.join(section.names())})")
                continue
            if name not in [k.name for k in section.keys] or index is not None or segments:
                valid = section.names()
                raise OverrideError(f"-o {text!r}: unknown key '{done}{name}' ({_suggestion(name, valid, done)}"
                                    f"valid: {', '.join(valid)})")
            if value == "":
                container.pop(name, None)
            else:
                container[name] = _typed(value, section.key(name))
            break
    return data
