"""Seeded initial placements of grains: random sequential addition (:mod:`.random_2d`) and
jittered lattices, optionally compacted (:mod:`.lattice_2d`)."""
from perifem.packing.lattice_2d import lattice_packing
from perifem.packing.random_2d import Packing2D, random_packing

__all__ = ["Packing2D", "lattice_packing", "random_packing"]
