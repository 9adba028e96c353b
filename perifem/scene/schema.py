"""The scene-file schema as data: sections, keys, types, defaults, bounds, units and docs.

This module is the single place where scene keys are declared. The generic validator
(:mod:`perifem.scene.load`) walks these tables, the normalized dataclasses are generated from
them, and :func:`schema_markdown` renders the reference tables (``perifem check --schema`` and
the documentation's scene reference). Adding a key means adding one :class:`Key` line here (and
documenting it in ``experiments/scenes/example.toml``, which a test keeps complete).

SI units throughout. Vectors have ``dim`` components (``packing.dim``, 2 or 3); boxes are
``[xmin, ymin, xmax, ymax]`` in 2D and ``[xmin, ymin, zmin, xmax, ymax, zmax]`` in 3D.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["REQUIRED", "Interval", "Key", "Group", "Section", "SCENE", "PLACEMENT_COLUMNS",
           "PLACEMENT_OPTIONAL", "schema_keys", "schema_markdown"]


class _Required:
    """Sentinel default of keys that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Interval:
    """A closed, open or half-open range of numbers."""

    lower: float = -math.inf
    upper: float = math.inf
    lower_open: bool = False
    upper_open: bool = False

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in the range."""
        low_ok = value > self.lower if self.lower_open else value >= self.lower
        high_ok = value < self.upper if self.upper_open else value <= self.upper
        return low_ok and high_ok

    def text(self) -> str:
        """Interval notation, e.g. ``(0, inf)`` or ``(0, 1]``."""
        lo = "(" if self.lower_open else "["
        hi = ")" if self.upper_open else "]"
        return f"{lo}{self.lower:g}, {self.upper:g}{hi}"


POSITIVE = Interval(0.0, math.inf, True, True)
NONNEGATIVE = Interval(0.0, math.inf, False, True)
NONNEGATIVE_OR_INF = Interval(0.0, math.inf)
UNIT_OPEN = Interval(0.0, 1.0, True, True)
UNIT_HALF_OPEN = Interval(0.0, 1.0, True, False)
AT_LEAST_ONE = Interval(1, math.inf, False, True)

#: Types a key can have; see :func:`perifem.scene.load` for how each is checked.
TYPES = {
    "float": "number",
    "int": "integer",
    "bool": "boolean",
    "str": "string",
    "path": "path (string, relative to the scene file)",
    "vector": "list of numbers",
    "names": "list of names",
    "boxes": "list of boxes, each [xmin, ymin, (zmin,) xmax, ymax, (zmax)]",
    "table": "table",
}


@dataclass(frozen=True)
class Key:
    """One scene key.

    Attributes
    ----------
    name : str
        Key name in the TOML file (and field name of the normalized dataclass).
    type : str
        One of :data:`TYPES`.
    default : object
        :data:`REQUIRED`, ``None`` (optional, absent means "not set"), a value, or a callable
        ``default(dim)`` for dimension-dependent defaults.
    bounds : Interval, optional
        Valid range of a number.
    unit : str
        SI unit, shown in messages and docs (empty for dimensionless).
    doc : str
        One-line description.
    choices : tuple
        Allowed values of a ``str`` or ``int`` key.
    length : int or {"dim", "2dim"}, optional
        Number of components of a ``vector`` or ``names`` key.
    kinds : tuple of str
        For sections with a discriminator (``walls.kind``): the kinds this key applies to
        (empty: all).
    default_text : str
        How the default reads in docs when it is computed (a callable or filled in later).
    """

    name: str
    type: str
    default: Any = None
    bounds: Interval | None = None
    unit: str = ""
    doc: str = ""
    choices: tuple = ()
    length: int | str | None = None
    kinds: tuple[str, ...] = ()
    default_text: str = ""

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"key {self.name!r}: unknown type {self.type!r}")

    def default_for(self, dim: int) -> Any:
        """The default value for a scene of dimension ``dim`` (``REQUIRED`` stays as is)."""
        return self.default(dim) if callable(self.default) else self.default

    def describe_type(self) -> str:
        """The type as it reads in docs, e.g. ``list of dim numbers``."""
        if self.length is None:
            return TYPES[self.type]
        n = {"dim": "dim", "2dim": "2*dim"}.get(str(self.length), str(self.length))
        return f"list of {n} {'numbers' if self.type == 'vector' else 'names'}"

    def describe_default(self) -> str:
        """The default as it reads in docs."""
        if self.default_text:
            return self.default_text
        if self.default is REQUIRED:
            return "required"
        if self.default is None:
            return "unset"
        if isinstance(self.default, bool):
            return str(self.default).lower()
        if isinstance(self.default, str):
            return f'"{self.default}"'
        if isinstance(self.default, float):
            return f"{self.default:g}"
        return str(self.default)

    def describe_range(self) -> str:
        """Bounds or choices as they read in docs and messages."""
        if self.choices:
            return " | ".join(f'"{c}"' if isinstance(c, str) else str(c) for c in self.choices)
        return self.bounds.text() if self.bounds else ""


@dataclass(frozen=True)
class Group:
    """A rule over several keys of one table, checked on the keys actually given.

    ``rule`` is ``"exactly one"``, ``"at most one"`` or ``"all or none"``. A default of a group
    member is filled in only when no member of its group was given.
    """

    names: tuple[str, ...]
    rule: str

    def __post_init__(self) -> None:
        if self.rule not in ("exactly one", "at most one", "all or none"):
            raise ValueError(f"unknown group rule {self.rule!r}")


@dataclass(frozen=True)
class Section:
    """A TOML table of the scene.

    Attributes
    ----------
    name : str
        Table name (``""`` for the top level).
    doc : str
        What the section describes.
    keys : tuple of Key
    form : {"table", "array", "named"}
        ``[name]``, ``[[name]]`` (one table per entry) or ``[name.NAME]`` (tables keyed by name).
    required : bool
        Whether the section must be present (an array or named section then needs one entry).
    groups : tuple of Group
    children : tuple of Section
        Nested sections (``[[contact.pairs]]``, and at the top level every section).
    discriminator : str, optional
        Name of the key selecting which other keys apply (see :attr:`Key.kinds`).
    record : str
        Name of the generated dataclass holding one normalized entry.
    """

    name: str
    doc: str
    keys: tuple[Key, ...]
    record: str
    form: str = "table"
    required: bool = False
    groups: tuple[Group, ...] = ()
    children: tuple["Section", ...] = field(default=())
    discriminator: str | None = None

    def key(self, name: str) -> Key:
        """The key called ``name``."""
        for k in self.keys:
            if k.name == name:
                return k
        raise KeyError(name)

    def child(self, name: str) -> "Section":
        """The nested section called ``name``."""
        for c in self.children:
            if c.name == name:
                return c
        raise KeyError(name)

    def names(self) -> list[str]:
        """Every valid key and nested-section name, sorted."""
        return sorted([k.name for k in self.keys] + [c.name for c in self.children])

    def toml_header(self, parent: str = "") -> str:
        """How the section is written in TOML, e.g. ``[[contact.pairs]]``."""
        full = f"{parent}.{self.name}" if parent else self.name
        return {"table": f"[{full}]", "array": f"[[{full}]]", "named": f"[{full}.NAME]"}[self.form]


def _zeros(dim: int) -> tuple[float, ...]:
    return (0.0,) * dim


def _standard_gravity(dim: int) -> tuple[float, ...]:
    return (0.0,) * (dim - 1) + (-9.81,)


#: Columns of a placement CSV (header row required; ``size`` optional, overriding the grain
#: type's ``size`` per grain). 2D orientation is an angle (rad), 3D a unit quaternion.
PLACEMENT_COLUMNS: dict[int, tuple[str, ...]] = {2: ("x", "y", "theta"), 3: ("x", "y", "z", "qw", "qx", "qy", "qz")}
PLACEMENT_OPTIONAL = ("size",)

MODEL_KINDS = ("peridynamic", "rigid", "modal", "auto")

MODEL = Section(
    "model", "Which mechanics the grains get.", record="ModelSettings",
    keys=(Key("kind", "str", "peridynamic", choices=MODEL_KINDS,
              doc="default grain model: peridynamic interior, rigid body, `modal` (rigid body plus the lowest "
                  "elastic modes of the grain type; every free type modal, no fixed types), or `auto` (rigid "
                  "when the expected strain is far below the critical stretch; the log says why)"),
          Key("modes", "int", None, NONNEGATIVE, default_text="8 unless mode_cutoff",
              doc="modal grains: number of elastic modes kept per grain type (0: a rigid body)"),
          Key("mode_cutoff", "float", None, POSITIVE, "rad/s",
              doc="modal grains: keep every elastic mode of angular frequency up to this instead"),
          Key("mode_method", "str", "pd", choices=("pd", "p1"),
              doc="modal grains: modes of the peridynamic operator linearized about the reference (pmb "
                  "materials) or of P1 elasticity on the grain mesh"),
          Key("modal_damping", "float", 0.0, Interval(0.0, 1.0, False, True),
              doc="modal grains: damping ratio of every elastic mode"),
          Key("mode_mass_scale", "float", 1.0, Interval(1.0, math.inf, False, True),
              doc="modal grains: the modal masses times this: the modes ring slower by its square root, "
                  "their static compliance kept, and lighten the contact nodes less (a larger step for "
                  "settling; 1: the grain's own dynamics)"),),
    groups=(Group(("modes", "mode_cutoff"), "at most one"),),
)

PACKING = Section(
    "packing", "Container, dimension and the random initial packing of grains given by `count`.",
    record="Packing", required=True,
    keys=(
        Key("dim", "int", 2, choices=(2, 3), doc="spatial dimension of the scene"),
        Key("container", "vector", REQUIRED, unit="m", length="2dim",
            doc="rectangle [xmin, ymin, xmax, ymax] (2D) or box [xmin, ymin, zmin, xmax, ymax, zmax] "
                "(3D); must have positive extent"),
        Key("seed", "int", 0, NONNEGATIVE, doc="random seed of positions and orientations"),
        Key("packing_fraction", "float", None, UNIT_OPEN,
            doc="initial packing fraction of the `count` grains in the filled part of the container "
                "(full width, from the bottom up; that part must fit in the container)"),
        Key("height", "float", None, POSITIVE, unit="m",
            doc="height of the filled part instead (at most the container's; the grains must fit in it)"),
        Key("method", "str", "random", choices=("random", "lattice", "compact", "deposition"),
            doc="random sequential addition (needs packing_fraction or height), a jittered hexagonal "
                "(3D: face-centred cubic) lattice from the floor up, that lattice compacted (each grain "
                "dropped and pushed sideways to first contact; denser, but some grains start entangled), "
                "or a dilute deposition start (2D, one grain type placed by count; needs packing_fraction: "
                "the same bulk fraction, away from the walls, for any shape, where the lattice's follows "
                "the grain's outer radius)"),
    ),
    groups=(Group(("packing_fraction", "height"), "at most one"),),
)

MATERIALS = Section(
    "materials", "Named materials, referred to by `grains.material` and `walls.material`. "
                 "Elastic constants: K or E, optionally with nu or G (a second constant, required by lps).",
    record="Material", form="named", required=True,
    keys=(
        Key("rho", "float", REQUIRED, POSITIVE, "kg/m^3", "density"),
        Key("K", "float", None, POSITIVE, "Pa", "bulk modulus"),
        Key("E", "float", None, POSITIVE, "Pa", "Young's modulus"),
        Key("nu", "float", None, Interval(0.0, 0.5, True, True), doc="Poisson's ratio"),
        Key("G", "float", None, POSITIVE, "Pa", "shear modulus"),
        Key("Gc", "float", math.inf, NONNEGATIVE_OR_INF, "J/m^2",
            "critical energy release rate (inf = bonds never break)"),
        Key("model", "str", "pmb", choices=("pmb", "lps"),
            doc="peridynamic constitutive model: bond-based PMB or state-based linear peridynamic solid"),
        Key("influence", "str", "constant", choices=("constant", "conical"),
            doc="influence function J(r): 1, or 1 - r/horizon (PeriDEM's type 1)"),
        Key("convention", "str", "continuum", choices=("continuum", "peridem"),
            doc="lps in 2D: plane stress from the 3D K and G (continuum), or PeriDEM's PDState, which "
                "applies the 3D formulas in 2D (imported scenes)"),
        Key("internal_damping", "float", 0.0, NONNEGATIVE, "1/s",
            doc="material damping rate gamma: a grain's node velocities relative to its rigid motion decay as "
                "exp(-gamma t) (peridynamic grains; modal grains: damping ratio gamma / (2 omega) per mode; "
                "0: vibrations never die out)"),
    ),
    groups=(Group(("K", "E"), "exactly one"), Group(("nu", "G"), "at most one")),
)

GRAINS = Section(
    "grains", "One entry per grain type. The horizon is `horizon_factor` times the mesh size; give "
              "either `mesh_size` or `horizon`. Give either `count` (random packing) or `placement`, "
              "and either `family` (with `params`) or `shape_file`.",
    record="GrainType", form="array", required=True,
    keys=(
        Key("name", "str", REQUIRED, doc="unique name of the grain type (used by contact pairs)"),
        Key("family", "str", None, doc="shape family (`perifem shapes` lists them)"),
        Key("shape_file", "path", None,
            doc="the grain's own shape instead of a family: a 2D outline (.wkt, .geojson, .csv of x, y) or a "
                "3D closed surface (.stl, .obj, .msh), recentred at its centroid and scaled to unit outer "
                "radius (any units in the file), then meshed with Gmsh"),
        Key("params", "table", {}, default_text="family defaults",
            doc="family parameters (range-checked by the family; angles in rad or \"60deg\"); not with shape_file"),
        Key("size", "float", REQUIRED, POSITIVE, "m",
            "scale of the nominal shape (its unit outer radius), i.e. the grain radius"),
        Key("mesh_size", "float", None, POSITIVE, "m", "mesh size h of the grain (below `size`)"),
        Key("horizon", "float", None, POSITIVE, "m", "peridynamic horizon; then h = horizon / horizon_factor"),
        Key("horizon_factor", "float", 4.0, Interval(1.0, math.inf, True, True),
            doc="horizon over mesh size (PeriDEM's examples use 3, perigrain 5 to 10)"),
        Key("mesh_file", "path", None,
            doc="Gmsh mesh of one reference grain in metres, centred at its centroid, used instead of "
                "meshing the family (imported scenes)"),
        Key("material", "str", REQUIRED, doc="name of a [materials.NAME] table"),
        Key("model", "str", None, choices=MODEL_KINDS, default_text="[model] kind",
            doc="mechanics of this grain type"),
        Key("count", "int", None, AT_LEAST_ONE,
            doc="number of grains, placed at random by [packing] (with `placement`: filled in from its rows)"),
        Key("placement", "path", None,
            doc="CSV of grain positions with header x, y, theta (2D) or x, y, z, qw, qx, qy, qz (3D), "
                "optional column size (m)"),
        Key("velocity", "vector", _zeros, unit="m/s", length="dim", default_text="zero",
            doc="initial velocity of every grain of this type"),
        Key("fixed", "bool", False,
            doc="kinematic grains: every node keeps the type's `velocity` (zero: held at rest) whatever the "
                "forces; no bonds, left out of the bulk measures, reaction in walls.csv (PeriDEM's fixed particles)"),
        Key("held", "boxes", (), unit="m", default_text="none",
            doc="boxes (scene frame, at the start) whose nodes of these grains keep the type's `velocity` while "
                "the rest deforms (PeriDEM's `Displacement_BC` on a `Region`)"),
    ),
    groups=(Group(("family", "shape_file"), "exactly one"), Group(("shape_file", "mesh_file"), "at most one"),
            Group(("mesh_size", "horizon"), "exactly one"), Group(("count", "placement"), "exactly one")),
)

WALLS = Section(
    "walls", "Walls: analytic half-planes/half-spaces (`plane`), the inside of a box (`box`), or "
             "meshed bodies (`mesh`). A wall name can appear in contact pairs.",
    record="Wall", form="array", discriminator="kind",
    keys=(
        Key("kind", "str", REQUIRED, choices=("plane", "box", "mesh"), doc="wall type"),
        Key("name", "str", None, default_text='"wall<i>"', doc="unique name (not shared with a grain type)"),
        Key("point", "vector", REQUIRED, unit="m", length="dim", kinds=("plane",), doc="a point on the plane"),
        Key("normal", "vector", REQUIRED, length="dim", kinds=("plane",),
            doc="normal pointing into the grains' side (normalized on load; non-zero)"),
        Key("bounds", "vector", None, unit="m", length="2dim", kinds=("box",), default_text="packing.container",
            doc="box holding the grains inside, like packing.container"),
        Key("mesh_file", "path", REQUIRED, kinds=("mesh",),
            doc="Gmsh mesh (MSH 2.2: triangles in 2D, tetrahedra in 3D) of the body in metres, where it lies "
                "(no placement)"),
        Key("fixed", "bool", True, kinds=("mesh",),
            doc="all dofs prescribed (at rest, or moving with `velocity`); false = a free body that needs `material`"),
        Key("material", "str", None, kinds=("mesh",), doc="material of a free meshed body"),
        Key("horizon", "float", None, POSITIVE, "m", kinds=("mesh",),
            default_text="mean edge length x the first grain type's horizon_factor",
            doc="peridynamic horizon of a free meshed body"),
        Key("held", "boxes", (), unit="m", kinds=("mesh",), default_text="none",
            doc="boxes whose nodes of a free meshed body are held at rest (PeriDEM's `Displacement_BC` on a "
                "`Region`)"),
        Key("velocity", "vector", None, unit="m/s", length="dim", default_text="zero unless `force` is given",
            doc="prescribed velocity (a moving lid)"),
        Key("force", "vector", None, unit="N", length="dim", kinds=("plane",),
            doc="prescribed total force on the wall (a force-controlled lid; needs `mass`)"),
        Key("mass", "float", None, POSITIVE, "kg", kinds=("plane",), doc="mass of a force-controlled wall"),
        Key("stiffness", "float", None, POSITIVE, "N/m^7", default_text="contact law Kn",
            doc="Kn of this wall against every grain type; default: the contact law of (grain type, wall)"),
    ),
    groups=(Group(("velocity", "force"), "at most one"),),
)

LOADS = Section(
    "loads", "Body forces.", record="Loads",
    keys=(Key("gravity", "vector", _standard_gravity, unit="m/s^2", length="dim",
              default_text="9.81 down the last axis", doc="gravitational acceleration"),),
)

TIME = Section(
    "time", "Time integration and run length.", record="TimeSettings", required=True,
    keys=(
        Key("scheme", "str", "verlet", choices=("verlet", "central_difference"),
            doc="velocity Verlet, or PeriDEM's central_difference (symplectic Euler: v += dt a, then "
                "x += dt v; the velocities are those of the half steps; imported PeriDEM scenes)"),
        Key("dt", "float", None, POSITIVE, "s", default_text="from stability",
            doc="time step; default: safety_factor times the smallest stability limit (PD and contact)"),
        Key("t_end", "float", None, POSITIVE, "s", "simulated time to run (the run may stop earlier, [stop])"),
        Key("steps", "int", None, AT_LEAST_ONE, doc="number of steps to run"),
        Key("safety_factor", "float", 0.5, UNIT_HALF_OPEN, doc="fraction of the stability limit used as dt"),
        Key("force_dt", "bool", False,
            doc="accept a given dt above the stability limit or the travel bound, and a contact too soft "
                "to hold the weight (warned; needs dt)"),
        Key("max_steps", "int", 10_000_000, AT_LEAST_ONE,
            doc="refuse a run of more steps (t_end / dt) before any work; raise it knowingly"),
        Key("adaptive", "bool", False,
            doc="rigid runs: re-estimate dt at every contact-list rebuild from the springs the grains have "
                "(mass, inertia, contact stiffness and count per grain); not with dt"),
        Key("adaptive_safety", "float", 0.35, UNIT_HALF_OPEN,
            doc="with adaptive: fraction of the estimated critical step used as dt"),
    ),
    groups=(Group(("t_end", "steps"), "exactly one"),),
)

_LAW_KEYS = (
    Key("Kn", "float", None, POSITIVE, "N/m^7",
        doc="normal penalty stiffness: force density Kn (Rc - r) V_j on a node at distance r < Rc"),
    Key("kn_from", "str", "materials", choices=("materials",),
        doc="derive Kn = 18 K_eff / (pi horizon^5) from the two materials (K_eff harmonic mean)"),
    Key("contact_radius", "float", None, POSITIVE, "m", "contact radius Rc"),
    Key("contact_radius_factor", "float", 0.95, POSITIVE,
        doc="Rc as a multiple of the smaller mesh size of the two grain types"),
    Key("restitution", "float", 0.9, UNIT_HALF_OPEN, doc="normal restitution coefficient (1 = no damping)"),
    Key("friction", "float", 0.5, NONNEGATIVE, doc="Coulomb friction coefficient mu (0 = frictionless)"),
    Key("damping", "str", "node", choices=("node", "centre", "peridem"),
        doc="normal damping on node pairs, on grain-centre velocities shared by the touching node pairs, or "
            "PeriDEM's particle-level law (perifem.contact.peridem_damping; imported scenes)"),
    Key("damping_factor", "float", 1.0, NONNEGATIVE,
        doc="multiplies the damping ratio obtained from the restitution (PeriDEM's Beta_n_Factor)"),
)
_LAW_GROUPS = (Group(("Kn", "kn_from"), "at most one"),
               Group(("contact_radius", "contact_radius_factor"), "at most one"))

CONTACT_PAIRS = Section(
    "pairs", "Contact law for one unordered pair of grain types or walls; keys not given are taken "
             "from [contact] (Kn/kn_from and contact_radius/contact_radius_factor as a whole).",
    record="ContactLaw", form="array",
    keys=(Key("between", "names", REQUIRED, length=2, doc='the two grain-type or wall names, e.g. ["cross", "floor"]'),)
    + tuple(Key(k.name, k.type, None, k.bounds, k.unit, k.doc, k.choices, default_text="from [contact]")
            for k in _LAW_KEYS),
    groups=_LAW_GROUPS,
)

CONTACT = Section(
    "contact", "Default contact law between grains and with walls.",
    record="Contact", groups=_LAW_GROUPS, children=(CONTACT_PAIRS,),
    keys=_LAW_KEYS + (
        Key("zeta_from", "str", "calibrated", choices=("calibrated", "formula"),
            doc="restitution -> damping ratio: a numerical two-grain collision (rigid pairs with node "
                "damping, 2D and 3D; 2D peridynamic pairs with centre damping), or the linear "
                "spring-dashpot formula -ln e / sqrt(pi^2 + ln^2 e) (PeriDEM's)"),
        Key("surface", "str", "mesh", choices=("mesh", "sampled", "all_nodes"),
            doc="contact nodes: the mesh's boundary nodes; for rigid grains the boundary resampled at a "
                "spacing set by the contact radius and surface_tolerance (needs time.adaptive); for "
                "peridynamic grains every mesh node, interior ones too, as PeriDEM's contact search "
                "(imported PeriDEM scenes)"),
        Key("surface_tolerance", "float", 0.1, UNIT_OPEN,
            doc="with surface = \"sampled\": largest relative error of the force of a flat contact at a gap of "
                "half the contact radius, which sets the sample spacing"),
        Key("skin", "float", 0.5, POSITIVE,
            doc="Verlet skin of the contact search (grain pairs and walls), in units of the largest contact "
                "radius: candidates are kept within radius + skin and rebuilt once a node has moved half "
                "the skin. Larger: fewer rebuilds of more candidates (fast, dilute flows); the forces do "
                "not depend on it"),),
)

STOP = Section(
    "stop", "Early stop once settled: every grain's rigid-body kinetic energy (centre velocity and "
            "spin) stays below `settle_tolerance` for `settle_window`. Without them the run ends at "
            "[time] t_end or steps.",
    record="Stop",
    keys=(
        Key("settle_tolerance", "float", None, POSITIVE, "J", "rigid-body kinetic energy bound per grain"),
        Key("settle_window", "float", None, POSITIVE, "s", "how long the bound must hold"),
    ),
    groups=(Group(("settle_tolerance", "settle_window"), "all or none"),),
)

COLUMN = Section(
    "column", "Free-standing-column test after the run: the final packing, at rest, keeps only the "
              "walls that hold it up (planes facing against gravity, a box's floor face, meshed "
              "bodies: side walls and lids go) for `duration`, in `<out>/column/`; the collapse "
              "goes into summary.json (`column_*`). 2D and 3D, free grain types only.",
    record="Column",
    keys=(Key("duration", "float", None, POSITIVE, "s", "simulated time of the column run (none: no test)"),),
)

OUTPUT = Section(
    "output", "What is written, and where.", record="Output",
    keys=(
        Key("dir", "str", None, default_text='"results/<scene file stem>"',
            doc="output directory, relative to the working directory (`perifem run --out` overrides)"),
        Key("every", "int", 1000, AT_LEAST_ONE, doc="steps between XDMF frames and log lines"),
        Key("checkpoint_every", "int", 0, NONNEGATIVE,
            doc="steps between HDF5 checkpoints (0 = only at the end and on SIGTERM/SIGINT)"),
        Key("xdmf", "bool", True, doc="write the XDMF time series"),
        Key("png", "bool", True, doc="write PNG snapshots of the initial and final packing"),
    ),
)

SOLVER = Section(
    "solver", "Numerical choices that do not change the physics. The `PERIFEM_*` environment variables give the "
              "defaults of unset keys (`PERIFEM_PD_KERNEL`, `PERIFEM_CONTACT_KERNEL`, `PERIFEM_STEP_KERNEL`, "
              "`PERIFEM_RIGID_KERNEL`: auto | numba | numpy; `PERIFEM_PD_FUSED`: true | false).",
    record="Solver",
    keys=(
        Key("kernel", "str", None, choices=("auto", "numba", "numpy"), default_text="$PERIFEM_*_KERNEL, else auto",
            doc="compiled (numba) or numpy loops for bonds, contact, node and rigid-body updates (the same "
                "trajectory); auto: numba when importable"),
        Key("pd_fused", "bool", None, default_text="$PERIFEM_PD_FUSED, else true",
            doc="one fused pass over the bonds for peridynamic forces (numba, bonds local to the rank)"),
        Key("runaway_factor", "float", 1e6, POSITIVE,
            doc="a node farther from its start than this times the extent of the grains stops the run"),
        Key("grain_history_limit", "int", 100, NONNEGATIVE,
            doc="grains.csv (grain centre trajectories) and the final grain velocities only for scenes of at "
                "most this many grains"),
    ),
)

SCENE = Section(
    "", "A perifem scene file (TOML).", record="Scene",
    keys=(Key("description", "str", "", doc="free text about the scene"),),
    children=(PACKING, MODEL, MATERIALS, GRAINS, WALLS, LOADS, TIME, CONTACT, STOP, COLUMN, OUTPUT, SOLVER),
)


def _walk(section: Section, parent: str = "") -> list[tuple[Section, str]]:
    """Sections in document order with the TOML path of their parent."""
    out = [(section, parent)]
    path = f"{parent}.{section.name}" if parent else section.name
    for child in section.children:
        out.extend(_walk(child, path))
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def schema_markdown(root: Section = SCENE) -> str:
    """Reference documentation of every section and key, as Markdown tables.

    Returns
    -------
    str
        One heading, description, rules and table (key, type, default, range, unit,
        description) per section.
    """
    lines: list[str] = []
    for section, parent in _walk(root):
        title = section.toml_header(parent) if section.name else "top level"
        lines += [f"#### `{title}`" + (" (required)" if section.required else ""), "", section.doc, ""]
        for g in section.groups:
            lines.append(f"- {g.rule} of " + ", ".join(f"`{n}`" for n in g.names))
        if section.discriminator:
            lines.append(f"- `{section.discriminator}` selects which keys apply (column 'kinds')")
        if section.groups or section.discriminator:
            lines.append("")
        head = ["key", "type", "default", "range", "unit", "description"]
        if section.discriminator:
            head.insert(-1, "kinds")
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for k in section.keys:
            row = [f"`{k.name}`", k.describe_type(), k.describe_default(), k.describe_range(), k.unit, k.doc]
            if section.discriminator:
                row.insert(-1, ", ".join(k.kinds) or "all")
            lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
        lines.append("")
    return "\n".join(lines)


def schema_keys(root: Section = SCENE) -> list[str]:
    """Dotted path of every key (``grains.size``, ``contact.pairs.between``, ...)."""
    out = []
    for section, parent in _walk(root):
        prefix = ".".join(p for p in (parent, section.name) if p)
        out += [f"{prefix}.{k.name}" if prefix else k.name for k in section.keys]
    return out

