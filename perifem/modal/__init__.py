"""Reduced-order elastic grains: a rigid body plus the lowest elastic modes of the grain type."""
from perifem.modal.body import ModalSystem
from perifem.modal.modes import ModeSet, grain_modes

__all__ = ["ModalSystem", "ModeSet", "grain_modes"]
