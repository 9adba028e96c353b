"""Scene files: TOML schema, validation into frozen dataclasses, and its documentation.

>>> from perifem.scene import load_scene
>>> scene = load_scene("experiments/scenes/example.toml")  # doctest: +SKIP
>>> scene.grains[0].mesh_size, scene.contact.law("cross", "floor").restitution  # doctest: +SKIP
"""
from perifem.scene.load import (Contact, ContactLaw, FrozenMap, GrainType, Loads, Material, ModelSettings,
                                Output, Packing, Scene, SceneError, Stop, TimeSettings, Wall, load_scene,
                                validate)
from perifem.scene.schema import SCENE, schema_keys, schema_markdown

__all__ = ["Contact", "ContactLaw", "FrozenMap", "GrainType", "Loads", "Material", "ModelSettings", "Output",
           "Packing", "SCENE", "Scene", "SceneError", "Stop", "TimeSettings", "Wall", "load_scene",
           "schema_keys", "schema_markdown", "validate"]
