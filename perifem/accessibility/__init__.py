"""Accessibility of non-convex grains.

- :mod:`.exact`: exact per-rotation polygon geometry (Minkowski sums, :mod:`.minkowski`),
  symmetry reduction, critical angles, rotation/arc error bracket, angular coverage.
- :mod:`.certified`: guaranteed 2D bracket on I (branch and bound over rotation intervals,
  curved grains bounded by inner and outer polygons); the default of the CLI.
- :mod:`.baseline`: the paper's Algorithm 1 (speed/error baseline only).
- :mod:`.sweep`: parameter sweeps over MPI ranks; :mod:`.cli`: ``perifem accessibility``.
- :mod:`.result`: :class:`AccessibilityResult`, shared with the pixel/FFT methods.
"""
from perifem.accessibility.result import JSON_KEYS, AccessibilityResult

__all__ = ["AccessibilityResult", "JSON_KEYS", "accessibility", "accessibility_family", "accessibility_baseline"]


def __getattr__(name: str):
    if name in ("accessibility", "accessibility_family"):
        from perifem.accessibility import exact

        return getattr(exact, name)
    if name == "accessibility_baseline":
        from perifem.accessibility.baseline import accessibility_baseline

        return accessibility_baseline
    raise AttributeError(name)
