"""The vertical of a scene: the axis along which heights, the floor and the packing region are measured.

Heights are measured against gravity. When gravity points along one coordinate axis (either
sign), that axis is the vertical and "up" is opposite to gravity: a 3D scene whose gravity is
``(0, -g, 0)`` (as in imported PeriDEM decks) measures heights along y from the container's lower
y face. With no gravity, or gravity along no single axis (an inclined load), the last axis is the
vertical, pointing up.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["Vertical"]


@dataclass(frozen=True)
class Vertical:
    """Vertical axis, its upward sign and the floor of the container.

    Attributes
    ----------
    axis : int
        Index of the vertical coordinate.
    up : float
        +1 when up is the positive axis direction, -1 when gravity points along +axis.
    floor : float
        The container face heights start from (m): its lower face along ``axis`` when ``up = +1``,
        its upper face otherwise.
    """

    axis: int
    up: float
    floor: float

    @classmethod
    def of(cls, gravity: Sequence[float], container: Sequence[float]) -> "Vertical":
        """The vertical of a scene with ``gravity`` (m/s^2) and ``container`` (lower corner, upper corner; m)."""
        g = np.asarray(gravity, float)
        dim = len(container) // 2
        along = np.flatnonzero(g)
        if len(along) == 1:
            axis, up = int(along[0]), -float(np.sign(g[along[0]]))
        else:
            axis, up = dim - 1, 1.0
        floor = float(container[axis] if up > 0 else container[dim + axis])
        return cls(axis, up, floor)

    @classmethod
    def of_scene(cls, scene: Any) -> "Vertical":
        """The vertical of a loaded scene (its ``loads.gravity`` and ``packing.container``)."""
        return cls.of(scene.loads.gravity, scene.packing.container)

    def height(self, x: np.ndarray) -> np.ndarray:
        """Heights (m) above the floor of points ``x`` (n, dim)."""
        return self.up * (np.asarray(x)[:, self.axis] - self.floor)

    def horizontal_extent(self, container: Sequence[float]) -> float:
        """The container's extent across the vertical (m in 2D, m^2 in 3D)."""
        dim = len(container) // 2
        return float(np.prod([container[dim + d] - container[d] for d in range(dim) if d != self.axis]))

    def region(self, container: Sequence[float], top: float) -> tuple[float, ...]:
        """The box of ``container`` from the floor up to height ``top`` (m) above it (lower, upper corner)."""
        dim = len(container) // 2
        box = [float(c) for c in container]
        level = self.floor + self.up * top
        if self.up > 0:
            box[dim + self.axis] = min(level, box[dim + self.axis])
        else:
            box[self.axis] = max(level, box[self.axis])
        return tuple(box)
