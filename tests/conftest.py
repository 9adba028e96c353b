"""Shared scene builders for the tests.

A test scene is a dict (as parsed from TOML), changed by dotted key paths rather than by patching
TOML text, so that a renamed or missing key fails loudly instead of silently not matching:

* :func:`scene_data` reads a scene file or copies a dict and applies ``{"grains.0.count": 60}``
  style changes (:func:`set_keys`; the value ``...`` deletes a key);
* :func:`write_placement` writes a placement CSV;
* :func:`build_scene` validates a dict into a scene (paths relative to ``base_dir``);
* :func:`write_scene` writes a dict as a TOML scene file, for tests of the file-level commands;
* the ``shell`` fixture: a closed spherical shell mesh for the 3D accessibility tests.
"""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any, Mapping

import pytest

from perifem.peridem.convert import to_toml
from perifem.scene.load import validate

REPO = Path(__file__).resolve().parents[1]
VALIDATION = REPO / "experiments" / "validation"
SCENES = REPO / "experiments" / "scenes"


def set_keys(data: Mapping[str, Any], changes: Mapping[str, Any] | None = None) -> dict:
    """Deep copy of ``data`` with each dotted path (``"grains.0.size"``) set; value ``...`` deletes it.

    A path through a missing table creates it; a missing list index or a deleted missing key is an
    error (``KeyError``/``IndexError``), so a test cannot change a key that is not there by accident.
    """
    data = copy.deepcopy(dict(data))
    for path, value in (changes or {}).items():
        *parents, leaf = [int(p) if p.isdigit() else p for p in path.split(".")]
        node = data
        for p in parents:
            node = node.setdefault(p, {}) if isinstance(node, dict) else node[p]
        if value is ...:
            del node[leaf]
        else:
            node[leaf] = value
    return data


def scene_data(source: str | Path | Mapping[str, Any], changes: Mapping[str, Any] | None = None) -> dict:
    """A scene dict from a TOML file or a dict, with ``changes`` applied (see :func:`set_keys`)."""
    if isinstance(source, Mapping):
        return set_keys(source, changes)
    with open(source, "rb") as fh:
        return set_keys(tomllib.load(fh), changes)


def build_scene(data: Mapping[str, Any], base_dir: str | Path = VALIDATION, source: str = "test scene") -> Any:
    """Validate a scene dict; placement and mesh paths are relative to ``base_dir``."""
    return validate(data, source=source, base_dir=base_dir)


def write_placement(path: Path, rows: list[list[float]], header: str = "x,y,theta") -> Path:
    """A placement CSV (one grain a row) at ``path``."""
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def write_scene(path: Path, data: Mapping[str, Any]) -> Path:
    """Write a scene dict as TOML at ``path`` (its placement files must be next to it)."""
    path.write_text(to_toml(dict(data)))
    return path


@pytest.fixture(scope="session")
def shell():
    """Closed spherical shell, radii 1 and 0.6, surface mesh size 0.1 (H minus D is the cavity)."""
    import gmsh

    from perifem.accessibility.voxel import mesh_solid

    def build():
        occ = gmsh.model.occ
        out, _ = occ.cut([(3, occ.addSphere(0, 0, 0, 1.0))], [(3, occ.addSphere(0, 0, 0, 0.6))])
        return out

    return mesh_solid(build, 0.1)
