"""Parametric grain-shape families: 2D shapely polygons (:mod:`.planar`) and 3D Gmsh OCC solids (:mod:`.solids`)."""
from perifem.shapes.registry import Family, Param, families, get_family, parse_assignments, parse_value, register

__all__ = ["Family", "Param", "families", "get_family", "parse_assignments", "parse_value", "register"]


def _load_all() -> None:
    """Import the family modules so that they register themselves."""
    from perifem.shapes import planar, solids  # noqa: F401
