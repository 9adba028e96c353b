"""Study design helpers: independent seeds per shape, box widths in grains, column aspect ratios.

* :func:`replicate_seed`: the seed of replicate k of one shape, drawn from a hash of the shape's
  label and k, so that no two shapes share orientations or positions (the same integer seed would
  give every shape the same random draws).
* :func:`box_width`: a container width of ``grains`` grain diameters.
* :func:`grains_for_aspect`: how many grains fill a pile of a given height-over-width ratio at a
  given packing fraction, so that a column test can hold H / W fixed across shapes.
"""
from __future__ import annotations

import hashlib
import math


def replicate_seed(label: str, replicate: int) -> int:
    """A seed in [0, 2^31) for replicate ``replicate`` (>= 0) of the shape called ``label``."""
    if replicate < 0:
        raise ValueError(f"replicate = {replicate} must be >= 0")
    digest = hashlib.sha256(f"{label}\x00{replicate}".encode()).digest()
    return int.from_bytes(digest[:4], "little") >> 1


def box_width(diameter: float, grains: float = 18.0) -> float:
    """Width (m) of ``grains`` grain diameters (the grain's outer diameter, m)."""
    if not diameter > 0 or not grains > 0:
        raise ValueError(f"diameter = {diameter!r} m and grains = {grains!r} must be > 0")
    return grains * diameter


def grains_for_aspect(area: float, width: float, aspect: float, packing_fraction: float) -> int:
    """Grains (rounded) whose area fills width x (aspect x width) at ``packing_fraction``.

    Parameters
    ----------
    area : float
        One grain's area (m^2).
    width : float
        Pile width (m).
    aspect : float
        Wanted height over width.
    packing_fraction : float
        The settled fraction expected (e.g. a pilot run's ``packing_fraction_window``), in (0, 1).
    """
    if not (area > 0 and width > 0 and aspect > 0 and 0 < packing_fraction < 1):
        raise ValueError("area, width and aspect must be > 0 and packing_fraction in (0, 1)")
    return max(1, round(packing_fraction * aspect * width**2 / area))
