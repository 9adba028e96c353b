"""The 2D settling study: identical grains fall into a box, settle, then stand on the floor alone.

The pieces of ``experiments/settling_study.py`` (which tells the study):

* :class:`Shape` and :func:`study_shapes`: the grain shapes, a family with one swept parameter;
* :class:`Settings`: everything else a run needs (SI units);
* :func:`scene_toml`: the run's scene, a lattice start in a box of a floor and two side walls, a
  settle stop and the scene's free-standing-column test (``[column]``,
  :mod:`perifem.solver.column`: the settled packing keeps only its floor);
* :func:`run_cached`: run a scene in its folder, or reuse the summary of an identical scene there;
* :func:`settle_and_stand`: one (shape, seed) run and its measures;
* :func:`accessibility_table`: the exact inaccessibility of each shape, nominal and dilated by
  the contact's half radius (the contact-effective shape).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perifem.accessibility.exact import accessibility_family
from perifem.scene.load import load_scene
from perifem.shapes import get_family
from perifem.solver.run import run_scene

__all__ = ["DEG", "GRAIN", "Shape", "study_shapes", "Settings", "circumradius", "grain_area", "container_height",
           "scene_toml", "run_cached", "MEASURES", "outside_fraction", "settle_and_stand", "inaccessibility", "accessibility_table"]

DEG = math.pi / 180
GRAIN = "g"  #: the grain type's name in every scene


@dataclass(frozen=True)
class Shape:
    """One grain shape: a family, its swept parameter and the pinned others (nominal units, rad)."""

    family: str
    param: str
    value: float
    fixed: tuple[tuple[str, float], ...] = ()

    @property
    def params(self) -> dict[str, float]:
        return {self.param: self.value, **dict(self.fixed)}

    @property
    def label(self) -> str:
        v = f"{self.value / DEG:.0f}deg" if self.param == "mouth" else f"{self.value:g}"
        return f"{self.family} {self.param}={v}"

    @property
    def slug(self) -> str:
        return self.label.replace(" ", "_").replace("=", "")

    def toml_params(self) -> str:
        return "{ " + ", ".join(f"{k} = {v!r}" for k, v in self.params.items()) + " }"


def study_shapes(quick: bool) -> list[Shape]:
    """Crosses (arm 1, width 0.25) by hook, C-shapes (inner radius 0.75) and pacmen by mouth
    (quick: two crosses)."""
    cross = (("arm", 1.0), ("width", 0.25))
    hooks = (0.5, 1.25) if quick else (0.25, 0.5, 0.75, 1.0, 1.25)
    c_mouths = () if quick else (20, 30, 60)
    p_mouths = () if quick else (20, 60, 90)
    return ([Shape("cross", "hook", h, cross) for h in hooks]
            + [Shape("cshape", "mouth", m * DEG, (("inner", 0.75),)) for m in c_mouths]
            + [Shape("pacman", "mouth", m * DEG) for m in p_mouths])


@dataclass(frozen=True)
class Settings:
    """Everything a run needs besides the shape and the seed (SI units: m, kg/m^3, Pa, N/m^7, s)."""

    grains: int = 30
    seeds: int = 3
    model: str = "rigid"
    size: float = 1.0e-3
    mesh_size: float = 2.0e-4
    width: float = 16e-3
    rho: float = 1200.0
    K: float = 2.0e9
    Kn: float = 2.0e21
    friction: float = 0.5
    restitution: float = 0.5
    gravity: float = 9.81
    settle_speed: float = 1.0e-3
    settle_window: float = 0.01
    t_end: float = 0.3
    column_time: float = 0.1
    every: int = 1000

    @property
    def contact_radius(self) -> float:
        """Rc = 0.95 h (m)."""
        return 0.95 * self.mesh_size


def circumradius(shape: Shape) -> float:
    """Largest distance of the nominal grain from its reference origin (nominal units)."""
    fam = get_family(shape.family)
    poly = fam.make(fam.resolve(shape.params), resolution=64)
    return float(np.max(np.hypot(*np.asarray(poly.exterior.coords).T)))


def grain_area(shape: Shape) -> float:
    """Exact area of the nominal grain (nominal units^2)."""
    return float(get_family(shape.family).exact_measure(shape.params))


def container_height(shape: Shape, s: Settings) -> float:
    """A box tall enough for the lattice of ``s.grains`` grains (m; the top is open: planes only)."""
    cell = 2.2 * circumradius(shape) * s.size + s.contact_radius
    per_row = max(1, int((s.width - cell) / cell))
    return (math.ceil(s.grains / per_row) + 3) * cell


def scene_toml(shape: Shape, s: Settings, seed: int) -> str:
    """Scene text of one run: a lattice of ``s.grains`` grains (random orientations, ``seed``) in a
    box of width ``s.width`` bounded by a floor and two side walls (planes), gravity, a settle stop
    (every grain's kinetic energy below that of the grain moving at ``s.settle_speed`` for
    ``s.settle_window``, capped at ``s.t_end``), then the column test for ``s.column_time``."""
    tol = 0.5 * s.rho * grain_area(shape) * s.size**2 * s.settle_speed**2  # J per m of thickness
    walls = [("floor", [0.0, 0.0], [0.0, 1.0]), ("left", [0.0, 0.0], [1.0, 0.0]),
             ("right", [s.width, 0.0], [-1.0, 0.0])]
    planes = "".join(f'[[walls]]\nkind = "plane"\nname = "{name}"\npoint = {point}\nnormal = {normal}\n'
                     for name, point, normal in walls)
    return f"""description = "settling study: {shape.label}, seed {seed}"
[packing]
dim = 2
container = {[0.0, 0.0, s.width, container_height(shape, s)]}
method = "lattice"
seed = {seed}
[model]
kind = "{s.model}"
[materials.grain]
rho = {s.rho!r}
K = {s.K!r}
G = {0.665 * s.K!r}
model = "pmb"
[[grains]]
name = "{GRAIN}"
family = "{shape.family}"
params = {shape.toml_params()}
size = {s.size!r}
mesh_size = {s.mesh_size!r}
material = "grain"
count = {s.grains}
{planes}[loads]
gravity = [0.0, {-s.gravity!r}]
[time]
t_end = {s.t_end!r}
[contact]
Kn = {s.Kn!r}
restitution = {s.restitution!r}
friction = {s.friction!r}
[stop]
settle_tolerance = {tol!r}
settle_window = {s.settle_window!r}
[column]
duration = {s.column_time!r}
[output]
every = {s.every}
checkpoint_every = 0
xdmf = true
png = true
"""


def run_cached(text: str, folder: Path, rerun: bool = False, require: tuple[str, ...] = ()) -> dict:
    """Write the scene ``text`` to ``folder/scene.toml`` and run it there; the summary.

    A folder that already holds this very scene text and a ``summary.json`` with every key of
    ``require`` (e.g. the column test's, which a run interrupted during its column test lacks) is
    reused unless ``rerun``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    path, done = folder / "scene.toml", folder / "summary.json"
    if not rerun and done.exists() and path.exists() and path.read_text() == text:
        summary = json.loads(done.read_text())
        if all(k in summary for k in require):
            return summary
    done.unlink(missing_ok=True)
    path.write_text(text)
    return run_scene(load_scene(path), folder, quiet=True)


#: Measures of a run's summary kept per run (``column_*``: the column test's).
MEASURES = ("height_change", "height_max", "height_max_initial", "height_p95", "packing_fraction",
            "packing_fraction_initial", "coordination_number", "coordination_number_no_rattlers", "hull_overlap_pairs",
            "hull_overlap_fraction", "contacts", "settled", "steps", "seconds", "simulated_time",
            "deepest_penetration_ratio", "dt", "column_height_max", "column_height_p95", "column_height_ratio",
            "column_height_ratio_p95", "column_collapse", "column_spread", "column_steps", "column_seconds")


def outside_fraction(placement: Path, width: float) -> float:
    """Fraction of the grains of a placement CSV whose position left the box footprint [0, width]."""
    x = np.loadtxt(placement, delimiter=",", skiprows=1, ndmin=2)[:, 0]
    return float(np.mean((x < 0) | (x > width)))


def settle_and_stand(shape: Shape, s: Settings, seed: int, folder: Path, rerun: bool = False) -> dict:
    """One run in ``folder`` (settling, then the column test in ``folder/column``); its measures.

    Beside the summary's :data:`MEASURES`: ``entangled_pairs_per_grain`` (hull-overlap pairs per
    grain), ``relative_height_change`` (height change over the initial height),
    ``column_outside_fraction`` (grains whose position left the box footprint after the column
    run), ``column_penetration_ratio`` (the column run's closest node pair over Rc), the paths of
    the settled and the column's final placements, and ``wall_seconds`` (this call, s).
    """
    t0 = time.perf_counter()
    summary = run_cached(scene_toml(shape, s, seed), folder, rerun, require=("column_height_ratio",))
    column = json.loads((folder / "column" / "summary.json").read_text())
    row = {k: summary.get(k) for k in MEASURES}
    # the folder may have moved since the run: the placements are named from it
    row["final_placements"] = [str(folder / Path(f).name) for f in summary["final_placements"]]
    row["column_final_placements"] = [str(folder / "column" / Path(f).name) for f in column["final_placements"]]
    row["entangled_pairs_per_grain"] = row["hull_overlap_pairs"] / s.grains
    row["relative_height_change"] = row["height_change"] / row["height_max_initial"]
    row["column_outside_fraction"] = outside_fraction(Path(row["column_final_placements"][0]), s.width)
    row["column_penetration_ratio"] = column.get("deepest_penetration_ratio")
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def inaccessibility(shape: Shape, offset: float) -> dict:
    """Exact I with its rotation/arc bracket, A and the grain-over-hull area ratio of the shape
    dilated by ``offset`` (nominal units; 72 rotations per turn, 128 arc segments)."""
    r = accessibility_family(shape.family, shape.params, resolution=128, offset=offset, coverage=False)
    return {"I": r.inaccessibility, "I_bracket": list(r.inaccessibility_bracket), "A": r.accessibility,
            "grain_over_hull": r.grain_area / r.hull_area, "seconds": r.seconds}


def accessibility_table(shapes: list[Shape], s: Settings, cache: Path) -> dict[str, dict]:
    """Per shape label: ``nominal`` (I of the shape), ``effective`` (I_eff, the shape dilated by
    Rc / 2 in nominal units) and that ``offset``; computed once, kept in the JSON file ``cache``."""
    offset = s.contact_radius / 2 / s.size
    known = json.loads(cache.read_text()) if cache.exists() else {}
    out = {}
    for sh in shapes:
        key = f"{sh.label} offset={offset:.6g}"
        if key not in known:
            known[key] = {"nominal": inaccessibility(sh, 0.0), "effective": inaccessibility(sh, offset),
                          "offset": offset}
        out[sh.label] = known[key]
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(known, indent=1))
    return out
