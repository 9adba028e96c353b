"""Seeded initial placements of grains: random sequential addition and dilute deposition starts
(:mod:`.random_2d`) and
jittered lattices, optionally compacted (:mod:`.lattice_2d`)."""
from perifem.packing.lattice_2d import lattice_packing
from perifem.packing.random_2d import Packing2D, deposition_packing, random_packing

__all__ = ["Packing2D", "deposition_packing", "lattice_packing", "random_packing"]
