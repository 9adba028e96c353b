"""Measures of a granular configuration: rigid poses, contacts, entanglement, packing fraction.

Pure functions on arrays (no knowledge of the runners): :mod:`.pose` fits the rigid pose of
deformed grains and places their outlines, :mod:`.contacts` builds the contact graph and the
coordination number, :mod:`.entanglement` counts the paper's entangled pairs (Definition 3),
:mod:`.fraction` measures the area fraction in a window, :mod:`.interlock` tests whether grains can
escape (kinematic interlocking of pairs, grains locked into a pile).
"""
from perifem.measures.contacts import Coordination, coordination
from perifem.measures.entanglement import Entanglement, entangled_pairs
from perifem.measures.fraction import area_fraction
from perifem.measures.interlock import Interlocking, PileLocking, escape, interlocked_pairs, locked_grains
from perifem.measures.pairs import query_pairs
from perifem.measures.pose import grain_polygons, rigid_fit, rotation_angle

__all__ = ["Coordination", "Entanglement", "Interlocking", "PileLocking", "area_fraction", "coordination",
           "entangled_pairs", "escape", "grain_polygons", "interlocked_pairs", "locked_grains", "query_pairs",
           "rigid_fit", "rotation_angle"]
