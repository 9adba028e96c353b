"""Registry of parametric grain-shape families.

A :class:`Family` couples a constructor with typed, documented and range-checked parameters.
All shapes are built at their nominal size (unit outer radius for round families), centred at
the origin; simulations scale them with a separate ``size`` (m). Angles are radians; the string
parser :func:`parse_value` also accepts a ``deg`` suffix (``"60deg"``).

Examples
--------
>>> from perifem.shapes import get_family
>>> fam = get_family("pacman")
>>> fam.resolve({"mouth": "60deg"})["mouth"]  # doctest: +ELLIPSIS
1.047197...
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping


@dataclass(frozen=True)
class Param:
    """One shape parameter.

    Attributes
    ----------
    name : str
        Parameter name as used on the command line (``--set name=value``) and in scenes.
    default : float or int
        Documented default value.
    lower, upper : float
        Bounds of the valid range.
    lower_open, upper_open : bool
        Whether the bound itself is excluded.
    kind : {"length", "angle", "int", "ratio"}
        ``angle`` values are radians (strings may carry a ``deg`` suffix); ``length`` values are
        in units of the nominal grain size (dimensionless); ``int`` must be integral.
    doc : str
        One-line description with units.
    """

    name: str
    default: float
    lower: float
    upper: float
    kind: str = "length"
    lower_open: bool = False
    upper_open: bool = False
    doc: str = ""

    def bounds_text(self) -> str:
        """Human-readable interval, e.g. ``[0, 6.283185) rad``."""
        lo = "(" if self.lower_open else "["
        hi = ")" if (self.upper_open or math.isinf(self.upper)) else "]"
        unit = " rad" if self.kind == "angle" else ""
        return f"{lo}{self.lower:g}, {self.upper:g}{hi}{unit}"

    def check(self, value: float, where: str = "") -> float:
        """Return ``value`` (as float or int) or raise ``ValueError`` naming the bound."""
        label = f"{where}{self.name}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{label}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{label}: must be finite, got {value!r}")
        if self.kind == "int":
            if float(value) != int(value):
                raise ValueError(f"{label}: must be an integer, got {value!r}")
            value = int(value)
        low_bad = value <= self.lower if self.lower_open else value < self.lower
        high_bad = value >= self.upper if self.upper_open else value > self.upper
        if low_bad or high_bad:
            raise ValueError(f"{label} = {value:g} is outside its valid range {self.bounds_text()}")
        return value if self.kind == "int" else float(value)


def parse_value(text: str | float | int) -> float:
    """Parse a parameter value: a number, or a string with an optional ``deg`` suffix.

    Parameters
    ----------
    text : str or number
        ``"0.5"``, ``"60deg"``, ``"1e-3"`` or a number.

    Returns
    -------
    float
        The value, degrees converted to radians.
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return float(text)
    s = str(text).strip()
    scale = 1.0
    if s.lower().endswith("deg"):
        s, scale = s[:-3].strip(), math.pi / 180.0
    try:
        return float(s) * scale
    except ValueError:
        raise ValueError(f"cannot read {text!r} as a number (use e.g. 0.5, 1e-3 or 60deg)") from None


@dataclass(frozen=True)
class Family:
    """A parametric family of grain shapes.

    Attributes
    ----------
    name : str
        Registry key (``"pacman"``, ``"cross"``, ...).
    dim : int
        2 (shapely polygon) or 3 (Gmsh OCC solid).
    params : tuple of Param
        The family's parameters.
    build : callable
        ``build(**params, **options)``; 2D returns a ``shapely.Polygon``, 3D adds a solid to the
        current Gmsh OCC model and returns its ``(dim, tag)`` list.
    measure : callable
        Exact area (2D) or volume (3D) of the ideal shape, ``measure(**params) -> float``.
    doc : str
        What the shape is.
    constraint : callable, optional
        ``constraint(params) -> str | None``: a message when parameters are jointly invalid.
    symmetry : callable, optional
        ``symmetry(params) -> int``: order of the rotational symmetry group (2D: cyclic order,
        3D: number of rotations mapping the shape onto itself), used to cut rotation samples.
    convex : bool
        Whether every member of the family is convex.
    curved : bool
        Whether the boundary has circular arcs (2D polygons then take a ``resolution``, segments
        per full turn, and their areas converge to :attr:`measure` instead of matching it).
    """

    name: str
    dim: int
    params: tuple[Param, ...]
    build: Callable[..., Any]
    measure: Callable[..., float]
    doc: str
    constraint: Callable[[Mapping[str, float]], str | None] | None = None
    symmetry: Callable[[Mapping[str, float]], int] = field(default=lambda p: 1)
    convex: bool = False
    curved: bool = False

    def param(self, name: str) -> Param:
        """Return the parameter called ``name`` or raise ``KeyError`` listing the valid names."""
        for p in self.params:
            if p.name == name:
                return p
        valid = ", ".join(p.name for p in self.params) or "(none)"
        raise KeyError(f"family {self.name!r} has no parameter {name!r}; valid: {valid}")

    def defaults(self) -> dict[str, float]:
        """Default parameter values."""
        return {p.name: p.default for p in self.params}

    def resolve(self, given: Mapping[str, Any] | None = None, where: str = "") -> dict[str, float]:
        """Merge ``given`` into the defaults, parse strings, check every range and the joint constraint.

        Parameters
        ----------
        given : mapping, optional
            Parameter values (numbers or strings such as ``"60deg"``).
        where : str
            Prefix for error messages (e.g. a scene key path ``"grains[0].params."``).

        Raises
        ------
        ValueError
            An unknown name, a value out of range or jointly invalid values, with the bound.
        """
        values = self.defaults()
        for key, raw in (given or {}).items():
            try:
                p = self.param(key)
            except KeyError as err:
                raise ValueError(f"{where}{err.args[0]}") from None
            value = parse_value(raw) if isinstance(raw, str) else raw
            values[key] = p.check(value, where)
        for p in self.params:
            values[p.name] = p.check(values[p.name], where)
        if self.constraint is not None:
            msg = self.constraint(values)
            if msg:
                raise ValueError(f"{where}{msg}" if where else f"{self.name}: {msg}")
        return values

    def make(self, params: Mapping[str, Any] | None = None, resolution: int | None = None) -> Any:
        """Build the shape from checked parameters (see :meth:`resolve`).

        ``resolution`` (segments per full turn) applies to curved 2D families only.
        """
        options = {"resolution": int(resolution)} if (resolution and self.curved) else {}
        return self.build(**self.resolve(params), **options)

    def exact_measure(self, params: Mapping[str, Any] | None = None) -> float:
        """Exact area (2D) or volume (3D) of the ideal shape at nominal size."""
        return self.measure(**self.resolve(params))


_REGISTRY: dict[str, Family] = {}


def register(family: Family) -> Family:
    """Add ``family`` to the registry (names are unique)."""
    if family.name in _REGISTRY:
        raise ValueError(f"shape family {family.name!r} registered twice")
    _REGISTRY[family.name] = family
    return family


def get_family(name: str) -> Family:
    """Look up a family by name; ``ValueError`` lists the known names."""
    from perifem.shapes import _load_all

    _load_all()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown shape family {name!r}; known: {', '.join(sorted(_REGISTRY))}") from None


def families(dim: int | None = None) -> list[Family]:
    """All registered families, optionally only those of dimension ``dim``."""
    from perifem.shapes import _load_all

    _load_all()
    return [f for f in _REGISTRY.values() if dim is None or f.dim == dim]


def parse_assignments(items: list[str] | None) -> dict[str, str]:
    """Parse ``["k=v", ...]`` (the ``--set`` options) into a dict of raw strings.

    Raises
    ------
    ValueError
        An item without ``=`` or a key given twice.
    """
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key in out:
            raise ValueError(f"--set {key} given twice")
        out[key] = value.strip()
    return out
