# # Settling of non-convex grains against their inaccessibility (paper Section 5)
#
# The paper (Section 5, Table 2, Figure 12) lets 400 identical hooked crosses fall into a
# rectangular box and settle under gravity, and reads the height change (initial - settled)
# against the shape's inaccessibility I: hook 1, 0.75, 0.5 give I = 0.0473, 0.0166, 0.0078 and
# height changes 0.014, 0.023, 0.019 -> 0.014, 0.019, 0.023, i.e. "larger inaccessibility, smaller
# height change" (the grains entangle and hold each other up). Its inaccessibilities come from a
# coarse brute-force scan that over-estimates I 2.5-10x (experiments/accessibility_2d.py), and its
# summary sentence says the opposite for the hook length, so its numbers are a sanity range, not
# targets. This script repeats the study on three families and tests the table's reading.
#
# Run from the repository root:
#
#     .venv/bin/python experiments/settling_study.py            # full study (about 35 min, 2 cores)
#     .venv/bin/python experiments/settling_study.py --quick    # smoke run, a couple of minutes
#     .venv/bin/python experiments/settling_study.py --quick --model peridynamic   # PD check
#
# Outputs: `experiments/results/settling_study/` (`runs.json`: every run; `summary.json`: the
# per-shape statistics; `table.md`; PNG plots and packing pictures). The simulation folders (scene
# files, fields.h5, PNG snapshots) go to `results/settling_study/` (ignored by git); a run whose
# scene text and summary are already there is reused, `--rerun` forces it.
#
# ## Grains
#
# Identical grains of size 1 mm (the family's unit outer radius scaled to 1 mm):
#
# * crosses (`cross`, arm 1, width 0.25 pinned) with hook 0.25, 0.5, 0.75, 1.0, 1.25 (the family
#   needs width <= hook < 2 arm; hook = width is a plain plus with square ends);
# * C-shapes (`cshape`, inner radius 0.75) with mouth 20, 30, 60 degrees;
# * pacmen (`pacman`) with mouth 20, 60, 90 degrees.
#
# Mesh size h = size / 5 = 0.2 mm (the rigid model uses the boundary nodes only: h is the contact
# node spacing), contact radius Rc = 0.95 h.
#
# ## Inaccessibility
#
# `perifem.accessibility.exact` (exact per rotation, 72 rotations per turn, 128 arc segments) gives
# I of the nominal shape, with its rotation/arc bracket, and I_eff of the contact-effective shape
# D + disk(Rc / 2) (node-to-node contact keeps surfaces about Rc apart), Rc / 2 = 0.095 nominal
# units here. The exact I of the crosses is 0 below hook 0.875 (a cap enters the pocket between
# two arms only above that), so three of the five crosses share I = 0; I_eff separates them.
#
# ## Scene and model
#
# N identical grains (default 30, `--grains`: 40 did not fit the time budget on the shared 2 cores)
# on a hexagonal lattice from the floor up (`packing.method = "lattice"`: node spacing from the
# circumscribed radius, random orientations, 5 % jitter; "compact" would pre-entangle the grains)
# in a box of width 16 mm (6.4 cross diameters; `--width-mm`) bounded by three analytic planes
# (floor and two sides). Seeds 1..S (default 3, `--seeds`) draw the orientations and the jitter.
# Rigid grains (`[model] kind = "rigid"`, density 1200 kg/m^3) by default; `--model peridynamic`
# runs deformable PMB grains of bulk modulus `--pd-K` (default 2e6 Pa: still stiff, contact strains
# below ~1e-3 under this gravity, and a PD time step near 1.5e-6 s instead of 1.5e-7 s) as a check.
# Gravity 9.81 m/s^2 (impacts below 1 m/s); Coulomb friction mu = 0.5 and normal restitution
# e = 0.5 for every pair (grain-grain and grain-wall; the rigid runner calibrates the node dashpot
# to e: damping ratios 1.8-5, larger for heavier grains). Contact stiffness Kn = 2e21 N/m^7,
# given: the stiffness the materials would give (18 K / (pi delta^5) = 3.5e25 for K = 2e9 Pa,
# delta = 4 h) limits the rigid time step to 4e-8 s, against 1.7e-6 to 7e-6 s here (the limit
# falls with the damping ratio), and grains this light need no more: the deepest penetration
# (closest node pair over Rc, >= 0.66 in the full run) of every run is in runs.json. Settling stops
# once every grain's rigid-body kinetic energy stays below that of the
# grain moving at 1 mm/s for 0.01 s (`[stop]`), capped at t_end = 0.3 s.
#
# ## Measures
#
# Per run: heights (maximum node height above the floor, initial and settled), height change,
# relative height change (over the initial height: the lattice's initial packing fraction differs
# between shapes, so the absolute change is not comparable across families), packing fraction
# (grain area over width x maximum height), coordination number (with and without rattlers),
# entangled pairs (the paper's Definition 3: hulls overlap, grains do not) per grain, contacts.
# The rigid runner's summary has the heights but not the contact/entanglement measures, nor the
# settled poses: they are computed here from the last frame of its fields.h5 (per-grain rigid fit
# of the node positions, `perifem.measures.rigid_fit`, then the library's
# `perifem.solver.packing_measures`), which also writes the settled placement CSV.
#
# "Hold together": the settled packing restarts at rest (same grains and poses) on the floor
# alone, the side walls removed, for a fixed 0.1 s (a 15 mm pile falls in sqrt(2 H / g) ~ 0.055 s).
# Collapse: the final height over the settled height (1 = the column stands), the spread (the
# pile's final width, extreme nodes, over the box width: 1 = it stays in its footprint) and the
# fraction of grains whose centre left the footprint (the spread is set by the one grain that rolled
# farthest; round pacmen and C-shapes roll away on a frictional floor).
#
# Statistics are over the seeds: mean +- sample standard deviation (ddof = 1), the spread of the
# packings, not the standard error of the mean. The hypothesis test is at the end of the script.
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

OUT = ROOT / "experiments" / "results" / "settling_study"
WORK = ROOT / "results" / "settling_study"
DEG = math.pi / 180
GRAIN = "g"  # grain type name in every scene
MARKERS = {"cross": ("o", "tab:blue"), "cshape": ("s", "tab:orange"), "pacman": ("^", "tab:green")}
PAPER_TABLE2 = {0.5: (0.0078, 0.023), 0.75: (0.0166, 0.019), 1.0: (0.0473, 0.014)}  # hook: (I, height change)


# ## Shapes and settings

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


def shapes(quick: bool) -> list[Shape]:
    """The shapes of the study (quick: two crosses)."""
    cross = (("arm", 1.0), ("width", 0.25))
    hooks = (0.5, 1.25) if quick else (0.25, 0.5, 0.75, 1.0, 1.25)
    c_mouths = () if quick else (20, 30, 60)
    p_mouths = () if quick else (20, 60, 90)
    return ([Shape("cross", "hook", h, cross) for h in hooks]
            + [Shape("cshape", "mouth", m * DEG, (("inner", 0.75),)) for m in c_mouths]
            + [Shape("pacman", "mouth", m * DEG) for m in p_mouths])


@dataclass(frozen=True)
class Settings:
    """Everything a scene needs besides the shape and the seed (SI units)."""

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
        return 0.95 * self.mesh_size


# ## Scenes

def circumradius(shape: Shape) -> float:
    """Largest distance of the nominal grain from its reference origin (nominal units)."""
    from perifem.shapes import get_family

    fam = get_family(shape.family)
    poly = fam.make(fam.resolve(shape.params), resolution=64)
    return float(np.max(np.hypot(*np.asarray(poly.exterior.coords).T)))


def grain_area(shape: Shape) -> float:
    """Exact area of the nominal grain (nominal units^2)."""
    from perifem.shapes import get_family

    return float(get_family(shape.family).exact_measure(shape.params))


def container_height(shape: Shape, s: Settings) -> float:
    """A container tall enough for the lattice of N grains (m; the top is open: planes only)."""
    cell = 2.2 * circumradius(shape) * s.size + s.contact_radius
    per_row = max(1, int((s.width - cell) / cell))
    return (math.ceil(s.grains / per_row) + 3) * cell


def scene_toml(shape: Shape, s: Settings, seed: int, placement: str | None = None) -> str:
    """Scene text: the settling run (lattice, floor and side walls, settle stop), or with
    ``placement`` (a CSV beside the scene) the column run (floor only, fixed time)."""
    height = container_height(shape, s)
    tol = 0.5 * s.rho * grain_area(shape) * s.size**2 * s.settle_speed**2  # J per m of thickness
    if placement is None:
        box = [0.0, 0.0, s.width, height]
        packing = f'method = "lattice"\nseed = {seed}'
        count = f"count = {s.grains}"
        walls = ["floor", ("left", [0.0, 0.0], [1.0, 0.0]), ("right", [s.width, 0.0], [-1.0, 0.0])]
        stop = f"[stop]\nsettle_tolerance = {tol!r}\nsettle_window = {s.settle_window!r}\n"
        t_end = s.t_end
    else:
        box = [-s.width, 0.0, 2 * s.width, height]
        packing, count, walls = f"seed = {seed}", f'placement = "{placement}"', ["floor"]
        stop, t_end = "", s.column_time
    planes = []
    for w in walls:
        name, point, normal = ("floor", [0.0, 0.0], [0.0, 1.0]) if w == "floor" else w
        planes.append(f'[[walls]]\nkind = "plane"\nname = "{name}"\npoint = {point}\nnormal = {normal}\n')
    return f"""description = "settling study: {shape.label}, seed {seed}{', column' if placement else ''}"
[packing]
dim = 2
container = {box}
{packing}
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
{count}
{''.join(planes)}[loads]
gravity = [0.0, {-s.gravity!r}]
[time]
t_end = {t_end!r}
[contact]
Kn = {s.Kn!r}
restitution = {s.restitution!r}
friction = {s.friction!r}
{stop}[output]
every = {s.every}
checkpoint_every = 0
xdmf = true
png = true
"""


def run_folder(shape: Shape, s: Settings, seed: int) -> Path:
    """Work folder of one (shape, seed) run; grain count and box width other than the defaults get
    their own level, so that --quick or --grains runs do not overwrite the full study's."""
    default = Settings()
    tag = "" if (s.grains, s.width) == (default.grains, default.width) else f"n{s.grains}_w{s.width * 1e3:g}mm"
    return WORK / s.model / tag / f"{shape.slug}_seed{seed}"


def run_case(text: str, folder: Path, rerun: bool) -> dict:
    """Write the scene to ``folder``, run it (or reuse the summary of an identical scene)."""
    from perifem.scene.load import load_scene
    from perifem.solver.run import run_scene

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scene.toml"
    done = folder / "summary.json"
    if not rerun and done.exists() and path.exists() and path.read_text() == text:
        return json.loads(done.read_text())
    done.unlink(missing_ok=True)
    path.write_text(text)
    return run_scene(load_scene(path), folder, quiet=True)


# ## Settled poses and measures

def final_nodes(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Initial and last node positions (n, 2) (m) and the grain id of each node, from fields.h5."""
    import h5py

    with h5py.File(folder / "fields.h5", "r") as f:
        x0 = f["Mesh/mesh/geometry"][:, :2]
        disp = f["Function/displacement"]
        last = max(disp, key=lambda k: float(k.replace("_", ".")))
        x1 = x0 + disp[last][:, :2]
        grain = np.rint(f["Function/grain"][last][:, 0]).astype(int)
    return x0, x1, grain


def rigid_measures(scene, folder: Path) -> dict:
    """Coordination and entanglement (initial and settled) of a rigid run, and its settled
    placement CSV, from the last frame of its fields.h5 (the rigid summary lacks them)."""
    from mpi4py import MPI

    from perifem.contact.law import laws_from_scene
    from perifem.measures import rigid_fit
    from perifem.solver.build import build_grains
    from perifem.solver.packing_measures import packing_measures, write_final_placements

    comm = MPI.COMM_WORLD
    system = build_grains(scene, comm)
    cloud = system.cloud
    x0, x1, grain = final_nodes(folder)
    rot, shift, rms = rigid_fit(x0, x1, grain=grain, n_grains=system.n_grains)
    x = np.einsum("nij,nj->ni", rot[cloud.grain], cloud.x) + shift[cloud.grain]
    gap = laws_from_scene(scene)[0].max_rc
    out = {f"{k}_initial": v for k, v in packing_measures(scene, system, cloud.x, gap, comm).items()}
    out.update(packing_measures(scene, system, x, gap, comm))
    out["final_placements"] = [str(p) for p in write_final_placements(scene, system, x, folder, comm)]
    out["pose_fit_rms_max"] = float(rms.max())
    out["height_max_check"] = float(x[:, 1].max() - scene.packing.container[1])
    return out


MEASURES = ("height_change", "height_max", "height_max_initial", "height_p95", "packing_fraction",
            "packing_fraction_initial", "coordination_number", "coordination_number_no_rattlers", "hull_overlap_pairs",
            "hull_overlap_fraction", "contacts", "settled", "steps", "seconds", "simulated_time",
            "deepest_penetration_ratio", "dt")


def settle(shape: Shape, s: Settings, seed: int, rerun: bool) -> dict:
    """One settling run: the summary's measures plus the computed ones (rigid)."""
    from perifem.scene.load import load_scene

    folder = run_folder(shape, s, seed) / "settle"
    t0 = time.perf_counter()
    summary = run_case(scene_toml(shape, s, seed), folder, rerun)
    extra = {}
    if "coordination_number" not in summary or not summary.get("final_placements"):
        extra = rigid_measures(load_scene(folder / "scene.toml"), folder)
    row = {k: summary.get(k) for k in MEASURES}
    row.update({k: v for k, v in extra.items() if row.get(k) is None})
    row["final_placements"] = [str(folder / Path(f).name)  # the folder may have moved since the run
                               for f in summary.get("final_placements") or extra["final_placements"]]
    row.update(pose_fit_rms_max=extra.get("pose_fit_rms_max"), height_max_check=extra.get("height_max_check"))
    row["entangled_pairs_per_grain"] = row["hull_overlap_pairs"] / s.grains
    row["relative_height_change"] = row["height_change"] / row["height_max_initial"]
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def column(shape: Shape, s: Settings, seed: int, settled: dict, rerun: bool) -> dict:
    """The free-standing column: the settled packing on the floor alone for ``column_time``."""
    folder = run_folder(shape, s, seed) / "column"
    folder.mkdir(parents=True, exist_ok=True)
    src = Path(settled["final_placements"][0])
    (folder / "settled.csv").write_text(src.read_text())
    t0 = time.perf_counter()
    summary = run_case(scene_toml(shape, s, seed, placement="settled.csv"), folder, rerun)
    _, x, grain = final_nodes(folder)
    centre = np.bincount(grain, weights=x[:, 0]) / np.bincount(grain)
    height = float(x[:, 1].max())
    return {"column_height": height, "column_height_ratio": height / settled["height_max"],
            "column_height_ratio_p95": summary["height_p95"] / settled["height_p95"],
            "column_spread": float(x[:, 0].max() - x[:, 0].min()) / s.width,
            "column_outside_fraction": float(np.mean((centre < 0) | (centre > s.width))),
            "column_seconds": summary["seconds"], "column_steps": summary["steps"],
            "column_penetration_ratio": summary.get("deepest_penetration_ratio"),
            "column_wall_seconds": time.perf_counter() - t0}


# ## Inaccessibility

def inaccessibility(shape: Shape, offset: float) -> dict:
    """Exact I, its bracket and A of the shape dilated by ``offset`` (nominal units)."""
    from perifem.accessibility.exact import accessibility_family

    r = accessibility_family(shape.family, shape.params, resolution=128, offset=offset, coverage=False)
    return {"I": r.inaccessibility, "I_bracket": list(r.inaccessibility_bracket), "A": r.accessibility,
            "grain_over_hull": r.grain_area / r.hull_area, "seconds": r.seconds}


def accessibility_table(shape_list: list[Shape], s: Settings) -> dict[str, dict]:
    """I (nominal) and I_eff (dilated by Rc / 2) of every shape, cached in the work folder."""
    offset = s.contact_radius / 2 / s.size
    cache_path = WORK / "accessibility.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    out = {}
    for sh in shape_list:
        key = f"{sh.label} offset={offset:.6g}"
        if key not in cache:
            cache[key] = {"nominal": inaccessibility(sh, 0.0), "effective": inaccessibility(sh, offset),
                          "offset": offset}
        out[sh.label] = cache[key]
    cache_path.parent.mkdir(parents=True, exist_ok=True)
    cache_path.write_text(json.dumps(cache, indent=1))
    return out


# ## Statistics

STATS = ("height_change", "relative_height_change", "packing_fraction_initial", "packing_fraction",
         "coordination_number", "coordination_number_no_rattlers", "entangled_pairs_per_grain",
         "hull_overlap_fraction", "column_height_ratio", "column_height_ratio_p95", "column_spread",
         "column_outside_fraction", "seconds", "column_seconds", "steps", "deepest_penetration_ratio")


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value); None entries are skipped."""
    v = np.array([x for x in values if x is not None], float)
    if not len(v):
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def aggregate(runs: list[dict], shape_list: list[Shape], acc: dict) -> list[dict]:
    """Per shape: the inaccessibilities and mean, std of every measure over the seeds."""
    rows = []
    for sh in shape_list:
        mine = [r for r in runs if r["shape"] == sh.label]
        row = {"shape": sh.label, "family": sh.family, "param": sh.param, "value": sh.value, "runs": len(mine),
               "settled_runs": sum(bool(r["settled"]) for r in mine),
               "I": acc[sh.label]["nominal"]["I"], "I_bracket": acc[sh.label]["nominal"]["I_bracket"],
               "I_eff": acc[sh.label]["effective"]["I"], "A": acc[sh.label]["nominal"]["A"]}
        for k in STATS:
            row[k], row[k + "_std"] = mean_std([r.get(k) for r in mine])
        rows.append(row)
    return rows


def correlation(x: list[float], y: list[float]) -> dict:
    """Spearman rank correlation and least-squares slope (with its standard error) of y on x."""
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.ptp(x) == 0:
        return {"n": int(len(x)), "spearman": math.nan, "spearman_p": math.nan, "slope": math.nan, "slope_se": math.nan}
    rho, p = stats.spearmanr(x, y)
    fit = stats.linregress(x, y)
    return {"n": int(len(x)), "spearman": float(rho), "spearman_p": float(p), "slope": float(fit.slope),
            "slope_se": float(fit.stderr), "slope_p": float(fit.pvalue)}


HYPOTHESIS_MEASURES = ("relative_height_change", "height_change", "packing_fraction_initial", "packing_fraction",
                       "entangled_pairs_per_grain", "column_height_ratio", "column_height_ratio_p95",
                       "column_outside_fraction")


def hypothesis(runs: list[dict], rows: list[dict]) -> dict:
    """Correlations of each measure in :data:`HYPOTHESIS_MEASURES` with I and I_eff over the runs
    (every seed a point, so the seeds' spread enters the slope's error), pooled and per family."""
    out: dict = {}
    for xkey in ("I", "I_eff"):
        by_shape = {r["shape"]: r[xkey] for r in rows}
        groups = {"all": runs} | {f: [r for r in runs if r["family"] == f] for f in MARKERS}
        out[xkey] = {y: {f: correlation([by_shape[r["shape"]] for r in rs], [r.get(y) for r in rs])
                         for f, rs in groups.items() if rs} for y in HYPOTHESIS_MEASURES}
    return out


# ## Plots and table

def fmt(mean: float, std: float, digits: int = 3) -> str:
    return "n/a" if not np.isfinite(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def plot_measure(rows: list[dict], key: str, ylabel: str, path: Path, title: str) -> None:
    """``key`` (mean ± std over seeds) against I and I_eff, one marker per family."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, xkey, xlabel in zip(axes, ("I", "I_eff"), ("inaccessibility I (nominal shape)",
                                                         "I_eff (shape dilated by Rc/2)")):
        for fam, (marker, color) in MARKERS.items():
            mine = [r for r in rows if r["family"] == fam]
            if mine:
                ax.errorbar([r[xkey] for r in mine], [r[key] for r in mine], yerr=[r[key + "_std"] for r in mine],
                            fmt=marker, color=color, capsize=3, label=fam, ls="none")
                for r in mine:
                    tag = f"{r['value'] / DEG:.0f}°" if r["param"] == "mouth" else f"h{r['value']:g}"
                    ax.annotate(tag, (r[xkey], r[key]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(ylabel)
    axes[0].legend()
    fig.suptitle(title + " (mean ± std over seeds)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def draw_packings(shape_list: list[Shape], s: Settings, path: Path, seed: int = 1) -> None:
    """Settled packing (top) and the column after the side walls went (bottom), one seed."""
    import shapely
    from shapely import affinity

    from perifem.shapes import get_family

    fig, axes = plt.subplots(2, len(shape_list), figsize=(3.0 * len(shape_list), 3.4), squeeze=False, sharey=True)
    for j, sh in enumerate(shape_list):
        fam = get_family(sh.family)
        grain = affinity.scale(fam.make(fam.resolve(sh.params), resolution=64), s.size, s.size, origin=(0, 0))
        base = run_folder(sh, s, seed)
        for i, csv in enumerate((base / "settle" / f"final_{GRAIN}.csv", base / "column" / "final_pose.csv")):
            ax = axes[i, j]
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if csv.exists():
                rows = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
                for x, y, theta, _ in rows:
                    p = affinity.translate(affinity.rotate(grain, theta, origin=(0, 0), use_radians=True), x, y)
                    ax.fill(*np.asarray(shapely.get_exterior_ring(p).coords).T * 1e3, lw=0.3, ec="k",
                            fc=MARKERS[sh.family][1], alpha=0.7)
            ax.axhline(0, color="k", lw=0.8)
            if i == 0:
                ax.axvline(0, color="k", lw=0.8)
                ax.axvline(s.width * 1e3, color="k", lw=0.8)
                ax.set_title(sh.label.replace(" ", "\n"), fontsize=8)
            ax.set_xlim(-0.75 * s.width * 1e3, 1.75 * s.width * 1e3)
    axes[0, 0].set_ylabel("settled")
    axes[1, 0].set_ylabel(f"column, t = {s.column_time:g} s")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def column_poses(shape: Shape, s: Settings, seed: int) -> None:
    """``column/final_pose.csv``: the fitted pose of every grain at the end of the column run
    (for the pictures), from its fields.h5 and the settled placement."""
    from perifem.measures import rigid_fit

    folder = run_folder(shape, s, seed) / "column"
    x0, x1, grain = final_nodes(folder)
    rot, shift, _ = rigid_fit(x0, x1, grain=grain)
    start = np.loadtxt(folder / "settled.csv", delimiter=",", skiprows=1, ndmin=2)
    theta = start[:, 2] + np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    pos = np.einsum("gij,gj->gi", rot, start[:, :2]) + shift
    np.savetxt(folder / "final_pose.csv", np.column_stack([pos, theta, start[:, 3]]), delimiter=",",
               header="x,y,theta,size", comments="", fmt="%.12g")


def table_md(rows: list[dict], s: Settings) -> str:
    """The paper's Table 2, extended: every shape, every measure as mean ± std over the seeds."""
    head = ("| shape | I [bracket] | I_eff | Δh (mm) | Δh / h0 | φ0 | φ | Z (no rattlers) "
            "| entangled pairs / grain "
            "| column H / H_settled | column H95 / H95_settled | column spread | settled | paper I | paper Δh |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        paper = PAPER_TABLE2.get(r["value"]) if r["family"] == "cross" else None
        lo, hi = r["I_bracket"]
        lines.append(
            f"| {r['shape']} | {r['I']:.4f} [{lo:.4f}, {hi:.4f}] | {r['I_eff']:.4f} "
            f"| {fmt(r['height_change'] * 1e3, r['height_change_std'] * 1e3, 2)} "
            f"| {fmt(r['relative_height_change'], r['relative_height_change_std'])} "
            f"| {fmt(r['packing_fraction_initial'], r['packing_fraction_initial_std'])} "
            f"| {fmt(r['packing_fraction'], r['packing_fraction_std'])} "
            f"| {fmt(r['coordination_number_no_rattlers'], r['coordination_number_no_rattlers_std'], 2)} "
            f"| {fmt(r['entangled_pairs_per_grain'], r['entangled_pairs_per_grain_std'])} "
            f"| {fmt(r['column_height_ratio'], r['column_height_ratio_std'])} "
            f"| {fmt(r['column_height_ratio_p95'], r['column_height_ratio_p95_std'])} "
            f"| {fmt(r['column_spread'], r['column_spread_std'], 2)} | {r['settled_runs']}/{r['runs']} "
            f"| {paper[0] if paper else ''} | {paper[1] if paper else ''} |")
    return "\n".join(lines) + "\n"


def initial_packing_check(runs: list[dict]) -> dict:
    """Correlation of Δh/h0 with the initial packing fraction φ0, pooled and per family."""
    groups = {"all": runs} | {f: [r for r in runs if r["family"] == f] for f in MARKERS}
    return {f: correlation([r["packing_fraction_initial"] for r in rs], [r["relative_height_change"] for r in rs])
            for f, rs in groups.items() if rs}


def verdict_text(hyp: dict, rows: list[dict], phi0: dict) -> str:
    """The correlation tables of the results, from the numbers."""
    lines = ["Hypothesis (the paper's Table 2): larger inaccessibility, smaller height change. Every run is a "
             "point (n = seeds x shapes); Spearman rank correlation ρ (p) of each measure with I and I_eff, and "
             "for Δh/h0 the least-squares slope ± its standard error (p). A negative ρ/slope of the height change "
             "supports the hypothesis. n/a: x constant within the group (crosses below hook 0.875 all have I = 0).",
             ""]
    for xkey, by_y in hyp.items():
        fams = list(next(iter(by_y.values())))
        lines += [f"x = {xkey}:", "", "| measure | " + " | ".join(fams) + " |", "|---|" + "---|" * len(fams)]
        for y, cs in by_y.items():
            cells = []
            for f in fams:
                c = cs[f]
                cell = "n/a" if not np.isfinite(c["spearman"]) else f"{c['spearman']:+.2f} ({c['spearman_p']:.2g})"
                if y == "relative_height_change" and np.isfinite(c["slope"]):
                    cell += f"; slope {c['slope']:+.3f} ± {c['slope_se']:.3f} ({c['slope_p']:.2g})"
                cells.append(cell)
            lines.append(f"| {y} | " + " | ".join(cells) + " |")
        lines.append("")
    rel = [r["relative_height_change"] for r in rows]
    spread = np.nanmean([r["relative_height_change_std"] for r in rows])
    lines.append(f"Seed spread of Δh/h0 (mean std over shapes): {spread:.3f}; range of the shape means: "
                 f"{np.nanmax(rel) - np.nanmin(rel):.3f}.")
    cells = [f"{f} {c['spearman']:+.2f} ({c['spearman_p']:.2g})" for f, c in phi0.items() if np.isfinite(c["spearman"])]
    lines.append("Δh/h0 against the initial packing fraction φ0 (Spearman ρ, p): " + ", ".join(cells) + ".")
    return "\n".join(lines) + "\n\n" + reading(hyp) + "\n\n" + verdict(hyp, phi0) + "\n"


def verdict(hyp: dict, phi0: dict) -> str:
    """One paragraph: does the table's reading hold, and is it the settling or the initial packing."""
    h = hyp["I"]
    face = significant(h["relative_height_change"]["all"], -1)
    carried = [f for f, c in phi0.items() if significant(c, -1)]
    phi_down = [f for f in MARKERS if f in h["packing_fraction"] and significant(h["packing_fraction"][f], -1)]
    tangle_down = significant(h["entangled_pairs_per_grain"]["all"], -1)
    column_down = significant(h["column_height_ratio_p95"]["all"], -1)
    text = ["Verdict: " + ("at face value the data follow the paper's Table 2 (Δh/h0 falls with I over all runs)."
                           if face else "Δh/h0 does not fall significantly with I over all runs.")]
    if carried:
        text.append(f"Δh/h0 follows the initial packing fraction φ0 of the lattice ({', '.join(carried)}), "
                    "which the shape sets through its circumscribed radius, not the settling.")
    text.append("The settled packing fraction " + (f"falls with I within {', '.join(phi_down)}." if phi_down else
                                                   "does not fall with I within any family."))
    if tangle_down or column_down:
        text.append("Entangled pairs per grain" + (" and the free-standing column height" if column_down else "")
                    + " fall with I: larger inaccessibility goes with less entanglement, not more.")
    supported = face and not carried and (phi_down or not tangle_down)
    text.append("The hypothesis 'larger inaccessibility, smaller height change' as an effect of entanglement is "
                + ("supported." if supported else "not supported by these data."))
    return " ".join(text)


def significant(c: dict, sign: int, p: float = 0.05) -> bool:
    """Whether a correlation has the given sign with Spearman p below ``p``."""
    return bool(np.isfinite(c["spearman"]) and np.sign(c["spearman"]) == sign and c["spearman_p"] < p)


def reading(hyp: dict) -> str:
    """The verdict, worded from the correlations with I_eff and I (pooled and crosses).

    Both heights are maximum node heights over the same width and grain area, so
    Δh/h0 = 1 - φ0/φ exactly: the relative height change is fixed by the initial packing
    fraction φ0 (set by the lattice, i.e. by the grain's circumscribed radius) and the settled
    one φ. Only φ carries the settling; the verdict looks at both.
    """
    out = []
    for xkey in ("I", "I_eff"):
        h = hyp[xkey]
        for fam in ("all", "cross"):
            dh, f0 = h["relative_height_change"][fam], h["packing_fraction_initial"][fam]
            f1 = h["packing_fraction"][fam]
            ent, col = h["entangled_pairs_per_grain"][fam], h["column_height_ratio_p95"][fam]
            face = "falls" if significant(dh, -1) else "rises" if significant(dh, +1) else "shows no significant trend"
            out.append(
                f"- {xkey}, {fam}: Δh/h0 {face} with {xkey} (ρ {dh['spearman']:+.2f}); the initial packing fraction "
                f"φ0 {'rises' if significant(f0, +1) else 'falls' if significant(f0, -1) else 'has no trend'} with it "
                f"(ρ {f0['spearman']:+.2f}), the settled φ "
                f"{'falls' if significant(f1, -1) else 'rises' if significant(f1, +1) else 'has no significant trend'} "
                f"(ρ {f1['spearman']:+.2f}); entangled pairs per grain "
                f"{'fall' if significant(ent, -1) else 'rise' if significant(ent, +1) else 'show no trend'} "
                f"(ρ {ent['spearman']:+.2f}); the free-standing column keeps "
                f"{'less' if significant(col, -1) else 'more' if significant(col, +1) else 'about the same'} of its "
                f"height (ρ {col['spearman']:+.2f}).")
    return ("Reading (Δh/h0 = 1 - φ0/φ exactly, both heights being maximum node heights: the settling itself is "
            "in φ; ρ with p < 0.05 called a trend):\n\n" + "\n".join(out))


# ## The study

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="2 crosses, 12 grains, 2 seeds")
    ap.add_argument("--grains", type=int, default=None, help="grains per run (default 30; quick 12)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per shape (default 3; quick 2)")
    ap.add_argument("--model", choices=("rigid", "peridynamic"), default="rigid")
    ap.add_argument("--pd-K", type=float, default=2.0e6, help="bulk modulus (Pa) of --model peridynamic grains")
    ap.add_argument("--width-mm", type=float, default=None, help="box width (mm; default 16, quick 10)")
    ap.add_argument("--rerun", action="store_true", help="rerun simulations whose results exist")
    ap.add_argument("--out", type=Path, default=None, help="results folder (default experiments/results/settling_study"
                                                           ", quick/peridynamic: a subfolder)")
    args = ap.parse_args()
    quick = args.quick
    s = Settings(grains=args.grains or (12 if quick else 30), seeds=args.seeds or (2 if quick else 3),
                 model=args.model, K=args.pd_K if args.model == "peridynamic" else Settings.K,
                 width=(args.width_mm or (10.0 if quick else 16.0)) * 1e-3)
    out = args.out or (OUT if not quick and s.model == "rigid" else OUT / f"{'quick_' if quick else ''}{s.model}")
    out.mkdir(parents=True, exist_ok=True)
    shape_list = shapes(quick)
    t_start = time.perf_counter()
    acc = accessibility_table(shape_list, s)
    t_acc = time.perf_counter() - t_start
    runs = []
    for seed in range(1, s.seeds + 1):  # seed by seed: an interrupted study still has whole seeds
        for sh in shape_list:
            row = {"shape": sh.label, "family": sh.family, "param": sh.param, "value": sh.value, "seed": seed,
                   "I": acc[sh.label]["nominal"]["I"], "I_eff": acc[sh.label]["effective"]["I"]}
            row.update(settle(sh, s, seed, args.rerun))
            row.update(column(sh, s, seed, row, args.rerun))
            column_poses(sh, s, seed)
            runs.append(row)
            print(f"{sh.label:22s} seed {seed}: dh/h0 {row['relative_height_change']:.3f}, "
                  f"phi {row['packing_fraction']:.3f}"
                  f", ent/grain {row['entangled_pairs_per_grain']:.2f}, column H/H {row['column_height_ratio']:.2f}, "
                  f"spread {row['column_spread']:.2f}, settled {row['settled']} ({row['wall_seconds']:.0f} s + "
                  f"{row['column_wall_seconds']:.0f} s)", flush=True)
    rows = aggregate(runs, shape_list, acc)
    hyp = hypothesis(runs, rows)
    phi0 = initial_packing_check(runs)
    total = time.perf_counter() - t_start
    settings = asdict(s) | {"contact_radius": s.contact_radius,
                            "accessibility_offset_nominal": s.contact_radius / 2 / s.size,
                            "statistics": "mean ± sample standard deviation (ddof=1) over seeds"}
    (out / "runs.json").write_text(json.dumps({"settings": settings, "runs": runs}, indent=1, default=float))
    (out / "summary.json").write_text(json.dumps({"settings": settings, "shapes": rows, "accessibility": acc,
                                                  "hypothesis": hyp, "initial_packing_check": phi0,
                                                  "seconds_total": total,
                                                  "seconds_accessibility": t_acc}, indent=1, default=float))
    for key, ylabel, name, title in (
            ("relative_height_change", "height change / initial height", "height_change.png", "Settling"),
            ("packing_fraction", "settled packing fraction", "packing_fraction.png", "Packing fraction"),
            ("entangled_pairs_per_grain", "entangled pairs per grain", "entangled_pairs.png", "Entanglement"),
            ("column_height_ratio", "column height / settled height (max node)", "column_collapse.png",
             "Free-standing column"),
            ("column_height_ratio_p95", "column height / settled height (95th percentile)", "column_collapse_p95.png",
             "Free-standing column"),
            ("column_spread", "column width / box width", "column_spread.png", "Free-standing column"),
            ("column_outside_fraction", "fraction of grains outside the box footprint", "column_outside.png",
             "Free-standing column")):
        plot_measure(rows, key, ylabel, out / name, title)
    for fam in MARKERS:
        mine = [sh for sh in shape_list if sh.family == fam]
        if mine:
            draw_packings(mine, s, out / f"packings_{fam}.png")
    md = [f"# Settling study ({s.model} grains, {s.grains} per run, {s.seeds} seeds)", "",
          f"Box width {s.width * 1e3:g} mm, grain size {s.size * 1e3:g} mm, mesh size {s.mesh_size * 1e3:g} mm, "
          f"Rc {s.contact_radius * 1e3:.3g} mm, Kn {s.Kn:g} N/m^7, mu {s.friction}, e {s.restitution}, "
          f"g {s.gravity} m/s^2, settled: every grain slower than {s.settle_speed * 1e3:g} mm/s (KE) for "
          f"{s.settle_window} s (cap {s.t_end} s); column: floor only for {s.column_time} s. "
          f"Values: mean ± sample std over seeds. I: exact, nominal shape [rotation/arc bracket]; I_eff: shape "
          f"dilated by Rc/2. Paper columns: its Table 2 (coarse brute force; height change units unstated).", "",
          table_md(rows, s), verdict_text(hyp, rows, phi0),
          f"Simulation time summed over the {len(runs)} settling + {len(runs)} column runs: "
          f"{sum(r['seconds'] + r['column_seconds'] for r in runs) / 60:.1f} min (per settling run "
          f"{np.mean([r['seconds'] for r in runs]):.1f} s, per column run "
          f"{np.mean([r['column_seconds'] for r in runs]):.1f} s, from each run's summary.json, also when a run "
          f"was reused); this invocation: {total / 60:.1f} min wall, accessibility {t_acc:.0f} s."]
    (out / "table.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# ## What the data say
#
# Full run (30 rigid grains, 3 seeds, 11 shapes, 16 mm box; experiments/results/settling_study/
# table.md; mean ± std over seeds):
#
# * At face value the table's reading holds: the relative height change Δh/h0 falls with I over
#   all 33 runs (Spearman ρ = -0.48, p = 0.005; slope -0.37 ± 0.18 per unit I) and with I_eff
#   (ρ = -0.52, p = 0.002); crosses go from 0.47 ± 0.02 (hook 0.25) to 0.23 ± 0.01 (hook 1.0),
#   then back up to 0.31 ± 0.02 at hook 1.25; the seed spread (std ~0.02) is small against the
#   range of the shape means (0.31). The absolute height change of the crosses has no trend
#   (ρ = -0.07: 8.4, 7.2, 5.4, 4.3, 7.9 mm).
# * But Δh/h0 = 1 - φ0/φ exactly, and it is carried by the initial packing fraction φ0 of the
#   lattice (spacing from the circumscribed radius: the shapes that fill their circumscribed disk
#   better start denser): ρ(Δh/h0, φ0) = -0.96 over the crosses, -0.88 over the pacmen. The
#   settled packing fraction φ, where the settling physics is, does not fall with I within any
#   family (crosses ρ = -0.12, n.s., φ = 0.237-0.249; C-shapes +0.84 and pacmen +0.69: it rises).
#   The pooled φ-I_eff correlation (-0.48) is the family difference (pacmen ~0.5, the others ~0.24).
# * The entanglement measures go the other way from "larger I, more entangled": entangled pairs per
#   grain (Definition 3) fall with I (crosses 1.38 ± 0.14 at hook 0.25 to 0.27 ± 0.06 at hook 1.25,
#   ρ = -0.83; C-shapes and pacmen near 0) and the free-standing column keeps less of its height
#   (crosses H/H_settled 0.98 ± 0.02 to 0.61 ± 0.05, ρ = -0.81). A large I means pockets no other
#   grain can enter, so hooks cannot interlock; short-hooked crosses let arms into each other's
#   corners.
#
# So the data do not support "larger inaccessibility, smaller height change" as a statement about
# settling: the correlation is there, but it comes from the initial packing, and the measures of
# entanglement and holding together decrease with I. The paper's summary sentence (shorter hooks
# entangle more) agrees with our entanglement and column trends, not with its own Table 2.
#
# Doubts: 30 grains in a box 6-8 grains wide (walls carry part of the weight; the settled heights
# are maximum node heights, set by the top grain); 3 seeds; rigid grains with a soft given contact
# stiffness (penetration up to 1 - 0.76 of Rc) and overdamped node dashpots (damping ratios 1.8-5,
# calibrated to e = 0.5); a few C-shape and pacman runs reached the 0.3 s cap before the settle
# criterion (a grain still rocking, total KE ~1e-8 J/m); the column spread is set by the grain that
# rolled farthest, the outside fraction and the height ratio are the robust column measures.
