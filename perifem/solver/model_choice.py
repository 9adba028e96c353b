"""Which mechanics each grain type gets: ``[model] kind`` / ``grains.model``.

Placeholder contract for the rigid-grain work (issue 8): ``choose_models(scene)`` returns a
:class:`ModelChoice`; until ``auto`` is decided from the expected strains, every type keeps its
explicit kind and ``auto`` means peridynamic.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ModelChoice:
    """Per grain type: ``"peridynamic"`` or ``"rigid"``, and why (log lines)."""

    kinds: tuple[str, ...]
    reasons: tuple[str, ...]

    @property
    def all_rigid(self) -> bool:
        """Whether every grain type is rigid."""
        return all(k == "rigid" for k in self.kinds)


def choose_models(scene: Any) -> ModelChoice:
    """The model of each grain type of ``scene``."""
    kinds = tuple("peridynamic" if g.model == "auto" else g.model for g in scene.grains)
    return ModelChoice(kinds, ())
