# %% [markdown]
# # Accessibility of non-convex grains in 2D
#
# **Question.** How much of a grain's convex hull can a copy of the same grain reach, and how
# does that change with the shape parameter: the mouth of a pacman or C-shape, the hook of a
# cross? The paper answers with a brute-force search (its Figures 2-5 and Table 2) whose error is
# unknown. Here every number carries a bracket, and the Figure 3 sweep is *certified*: each value
# of the inaccessibility I comes with I_lower <= I <= I_upper that holds for every rotation of the
# copy and for the true circular arcs, not only for sampled rotations of a polygon.
#
# The study also draws the angular-coverage field and locates the discontinuities of I as a
# parameter varies (the paper's empty Section 3).
#
# Run from the repository root (`--quick` for a smoke run, `--sweep-only` for Figure 3 alone,
# `--figure2-only` for Figure 2 alone, keeping the rest of `summary.json`):
#
#     .venv/bin/python experiments/accessibility_2d.py
#     mpirun -n 2 .venv/bin/python experiments/accessibility_2d.py   # the sweeps split over ranks
#
# Outputs go to `experiments/results/accessibility_2d/` (PNG figures, the sweep tables as CSV and
# JSON with the bracket of every value, `summary.json`, `summary.md`).
#
# ## Definitions
#
# For a grain D with convex hull H, a copy placed at rotation R and translation z is
# admissible when it does not overlap D (an intersection of positive area; touching is
# allowed). The accessible set Acc is the union of all admissible copies;
# A = |Acc ∩ H| / |H| and I = |H \ (D ∪ Acc)| / |H|, so that A + I + |D|/|H| = 1.
# Per rotation the admissible translations are exactly the complement of the Minkowski sum
# D ⊕ (−R D), and the covered set is the Minkowski sum of that free set with R D
# (`perifem.accessibility.exact`). The certified method (`perifem.accessibility.certified`)
# adds, per rotation interval, a superset of what every rotation inside it covers, and refines
# the intervals where the two still differ (branch and bound).

# %%
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import shapely  # noqa: E402

from perifem.accessibility.baseline import accessibility_baseline  # noqa: E402
from perifem.accessibility.certified import accessibility_certified_family  # noqa: E402
from perifem.accessibility.exact import Grain, accessibility, accessibility_family  # noqa: E402
from perifem.accessibility.minkowski import as_areal, polygon_parts  # noqa: E402
from perifem.accessibility.sweep import previous_costs, run_sweep, write_sweep  # noqa: E402
from perifem.shapes import get_family  # noqa: E402

OUT = ROOT / "experiments" / "results" / "accessibility_2d"
RES = 128  # arc segments per full turn
DEG = math.pi / 180


def draw(ax, geom: shapely.Geometry, **kw) -> None:
    """Fill every polygon part of a shapely geometry (holes drawn in white)."""
    for p in polygon_parts(geom):
        ax.fill(*p.exterior.xy, **kw)
        for ring in p.interiors:
            ax.fill(*ring.xy, color="white", lw=0)


# %% [markdown]
# ## Figure 2: the accessible area inside the hull
#
# Grey: Acc ∩ H; blue: the grain; white inside the hull outline: the inaccessible region.
# C-shapes (inner radius 0.75) at mouth 20, 30, 40, 60 degrees; pacmen at 20, 40, 60, 90;
# crosses (arm 1, width 0.25) at hook 1/3, 3/4, 1, 1.5. Every number carries its bracket: by
# default the certified one (the same branch and bound as Figure 3, to `--width`), where grey is
# what sampled rotations are shown to cover, white what no rotation covers, and orange the
# undecided band left between them; `--method sampled` draws the sampled-rotation result.

# %%
FIG2 = [("cshape", "mouth", [20 * DEG, 30 * DEG, 40 * DEG, 60 * DEG]),
        ("pacman", "mouth", [20 * DEG, 40 * DEG, 60 * DEG, 90 * DEG]),
        ("cross", "hook", [1 / 3, 3 / 4, 1.0, 1.5])]


def _figure2_case(family: str, param: str, v: float, rotations: int, method: str, width: float,
                  max_seconds: float) -> tuple[dict, shapely.Geometry, shapely.Geometry, shapely.Geometry]:
    """One Figure 2 panel: its table row, the grain, the accessible set in the hull and the
    undecided band (empty for the sampled method)."""
    if method == "certified":
        c0 = time.process_time()
        r = accessibility_certified_family(family, {param: v}, width=width, max_seconds=max_seconds)
        grain = r.extra["polygon"]
        hull = grain.convex_hull
        upper, lower = r.inaccessible, r.extra["inaccessible_lower"]
        accessible = hull.difference(shapely.union_all([grain, upper]))
        band = upper.difference(lower)
        row = {"A_bracket": r.extra["bracket"]["accessibility"], "cpu_seconds": time.process_time() - c0,
               "arc_segments": r.arc_segments}
    else:
        r = accessibility_family(family, {param: v}, resolution=RES, rotations=rotations, coverage=False)
        grain, accessible, band = r.extra["polygon"], r.accessible, shapely.Polygon()
        row = {"rotations": r.rotations}
    row = {"family": family, param: v, "method": method, "A": r.accessibility, "I": r.inaccessibility,
           "bracket": list(r.inaccessibility_bracket), "seconds": r.seconds, **row}
    return row, grain, accessible, band


def figure2(rotations: int, method: str = "certified", width: float = 1e-3, max_seconds: float = 60.0) -> list[dict]:
    fig, axes = plt.subplots(3, 4, figsize=(11, 8.4))
    rows = []
    for i, (family, param, values) in enumerate(FIG2):
        for j, v in enumerate(values):
            row, grain, accessible, band = _figure2_case(family, param, v, rotations, method, width, max_seconds)
            ax = axes[i, j]
            ax.plot(*grain.convex_hull.exterior.xy, color="k", lw=0.8)
            draw(ax, accessible, color="0.7", lw=0)
            draw(ax, band, color="tab:orange", lw=0)
            draw(ax, grain, color="tab:blue", lw=0)
            lo, hi = row["bracket"]
            label = f"{v / DEG:.0f}°" if param == "mouth" else f"{v:.3g}"
            ax.set_title(f"{family} {param}={label}\nA={row['A']:.3f}  I={row['I']:.4f}\n"
                         f"I ∈ [{lo:.4f}, {hi:.4f}]", fontsize=8)
            ax.set_aspect("equal")
            ax.axis("off")
            rows.append(row)
    fig.tight_layout()
    fig.savefig(OUT / "figure2_accessible_area.png", dpi=130)
    plt.close(fig)
    return rows


# %% [markdown]
# ## Figure 3: accessibility against the shape parameter, certified
#
# Pacman and C-shape mouth in [0, pi]; cross hook in [0.4, 2.0) (arm 1, width 0.25; the caps of
# neighbouring arms touch at hook = 2 arm = 2, the end of the valid range). By default every
# value is certified (`method="certified"`): the branch and bound runs until the bracket on I is
# at most `width` wide (1e-3) or its time limit is hit, and the table keeps the bracket of every
# value. The arc resolution is chosen from the width (`auto_arc_segments`): 256 segments a turn
# for the C-shape (at 128 the polygonal arcs alone leave about 1.5e-3 of the width: a copy's
# polygonal rim cannot fill the corners of the polygonal cavity wall), 128 for the pacman, whose
# arcs lie on its hull. `--method sampled` gives the earlier sampled-rotation sweep.
#
# The values are split over MPI ranks under mpirun, balanced by expected cost: the row times of
# the previous sweep of the same method when its JSON is present (`perifem.accessibility.sweep`).

# %%
SWEEPS = [("pacman", "mouth", 0.0, math.pi), ("cshape", "mouth", 0.0, math.pi), ("cross", "hook", 0.4, 1.99)]


def sweep_options(family: str, method: str, width: float, max_seconds: float) -> dict:
    """Keyword arguments of :func:`perifem.accessibility.sweep.run_sweep` for one family."""
    if method == "certified":
        return {"width": width, "max_seconds": max_seconds}  # arc resolution: chosen from the width
    return {"resolution": RES, "rotations": 36, "tol": 1e-3, "coverage": False}


def sweep_family(family: str, param: str, values: list[float], comm, method: str, width: float,
                 max_seconds: float) -> dict | None:
    """One Figure 3 sweep (rank 0: the result, written under OUT; other ranks: None)."""
    costs = previous_costs(OUT / f"{family}_{param}.json", values, method)
    res = run_sweep(family, param, values, comm=comm, method=method, costs=costs,
                    **sweep_options(family, method, width, max_seconds))
    if res is not None:
        write_sweep(res, OUT)
    return res


def plot_figure3(results: dict[str, dict]) -> None:
    """A and I against the parameter, I with its bracket as error bars."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, (family, param, _, _) in zip(axes, SWEEPS):
        rows = results[family]["rows"]
        x = np.array([r["value"] for r in rows])
        x = x / DEG if param == "mouth" else x
        i = np.array([r["inaccessibility"] for r in rows])
        err = np.array([i - [r["i_lower"] for r in rows], [r["i_upper"] for r in rows] - i])
        ax.plot(x, [r["accessibility"] for r in rows], "o-", ms=3, label="A")
        ax.errorbar(x, i, yerr=np.maximum(err, 0.0), fmt="s-", ms=3, capsize=2, label="I [bracket]")
        ax.set_xlabel(f"{param} ({'deg' if param == 'mouth' else 'nominal units'})")
        ax.set_title(family)
        ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(OUT / "figure3_accessibility_vs_parameter.png", dpi=130)
    plt.close(fig)


def sweep_summary(res: dict, width: float) -> dict:
    """Wall time, ranks and the widest bracket of one sweep."""
    widths = [r["i_upper"] - r["i_lower"] for r in res["rows"]]
    out = {"seconds": res["seconds"], "ranks": res["ranks"], "values": len(widths), "max_width": max(widths),
           "within_width": sum(w <= width for w in widths), "row_seconds_max": max(res["row_seconds"])}
    if "row_work" in res:  # certified: process CPU time summed over the values (a guide on a loaded machine)
        out["cpu_seconds"] = sum(w["cpu_seconds"] for w in res["row_work"])
        out["wider"] = [r["value"] for r, w in zip(res["rows"], widths) if w > width]
    return out


def figure3(n_values: int, comm, method: str = "certified", width: float = 1e-3,
            max_seconds: float = 60.0) -> dict | None:
    """The three sweeps, their figure, and a summary (rank 0; None elsewhere)."""
    results = {}
    for family, param, lo, hi in SWEEPS:
        res = sweep_family(family, param, list(np.linspace(lo, hi, n_values)), comm, method, width, max_seconds)
        if res is not None:
            results[family] = res
            print(f"  {family}: {json.dumps(sweep_summary(res, width))}", flush=True)
    if not results:
        return None
    plot_figure3(results)
    return {f: sweep_summary(r, width) for f, r in results.items()}


# %% [markdown]
# ## Figures 4-5: the accessible region around a fixed grain
#
# The same construction with the target region enlarged from the hull to a window around the
# grain: green is every point that some admissible copy covers. Away from the grain everything
# is accessible; what is left white are the pockets that no copy can reach.

# %%
def figure45(rotations: int) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    for ax, (family, params) in zip(axes, [("cshape", {"mouth": 30 * DEG}), ("pacman", {"mouth": 60 * DEG})]):
        poly = get_family(family).make(params, resolution=RES)
        grain = Grain.build(poly)
        window = shapely.difference(shapely.box(-2.2, -2.2, 2.2, 2.2), grain.polygon)
        angles = 2 * math.pi * np.arange(rotations) / rotations
        covered = [grain.covered(float(t), window) for t in angles]
        acc = as_areal(shapely.union_all(np.array(covered, dtype=object)))
        draw(ax, acc, color="tab:green", alpha=0.6, lw=0)
        draw(ax, grain.polygon, color="tab:blue", lw=0)
        ax.set_title(f"Accessible region (green) around a fixed {family}\n({rotations} rotations, exact)", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-2.2, 2.2)
        ax.set_ylim(-2.2, 2.2)
    fig.tight_layout()
    fig.savefig(OUT / "figure45_accessible_region.png", dpi=130)
    plt.close(fig)


# %% [markdown]
# ## The angular-coverage field
#
# c(p) is the fraction of rotations for which some admissible copy covers p (uniform rotation
# samples only: the critical angles have measure zero). c > 0 implies accessible, but not the
# converse: a point reached only by an exact fit has c = 0. The field shows *how easily* the
# pockets are entered, which the binary A/I does not.

# %%
def coverage_figure(rotations: int) -> list[dict]:
    cases = [("pacman", {"mouth": 60 * DEG}), ("cshape", {"mouth": 30 * DEG}), ("cross", {"hook": 1.0})]
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    rows = []
    for ax, (family, params) in zip(axes, cases):
        r = accessibility_family(family, params, resolution=RES, rotations=rotations, coverage=True,
                                 arc_check=False)
        draw(ax, r.extra["polygon"], color="tab:blue", lw=0)
        ax.plot(*r.extra["polygon"].convex_hull.exterior.xy, color="k", lw=0.8)
        pts, c = r.coverage_points, r.coverage_values
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=c, s=4, cmap="viridis", vmin=0, vmax=1)
        ax.set_title(f"{family}: mean coverage {r.angular_coverage:.3f}", fontsize=9)
        ax.set_aspect("equal")
        ax.axis("off")
        rows.append({"family": family, "params": params, "angular_coverage": r.angular_coverage})
    fig.colorbar(sc, ax=list(axes), shrink=0.8, label="c(p)")
    fig.savefig(OUT / "angular_coverage.png", dpi=130)
    plt.close(fig)
    return rows


# %% [markdown]
# ## Comparison with the paper's brute-force values (its Table 2)
#
# The paper reports I = 0.0473, 0.0166, 0.0078 for crosses with hook 1, 0.75, 0.5, and says its
# brute-force numbers over-estimate I by 2.5-10x. Its Algorithm 1 is replicated in
# `perifem.accessibility.baseline` (translation grid 0.2, rotation step 5 degrees, touching
# counted as overlap); we list the certified bracket (the branch and bound of Figure 3, to
# `--width`), the replica, and the paper.

# %%
PAPER_TABLE2 = {1.0: 0.0473, 0.75: 0.0166, 0.5: 0.0078}


def table2(width: float = 1e-3, max_seconds: float = 60.0) -> list[dict]:
    rows = []
    for hook, paper in PAPER_TABLE2.items():
        r = accessibility_certified_family("cross", {"hook": hook}, width=width, max_seconds=max_seconds)
        b = accessibility_baseline(get_family("cross").make({"hook": hook}))
        rows.append({"hook": hook, "I_certified": r.inaccessibility, "bracket": list(r.inaccessibility_bracket),
                     "I_baseline_replica": b.inaccessibility, "I_paper": paper})
    return rows


# %% [markdown]
# ## Discontinuities (the paper's Section 3)
#
# A and I jump where a fit appears or disappears as a parameter varies. Each jump is located by
# bisection to 1e-4 (rad or length): `x` is "above" when I(x) is closer to I at the upper end of
# the bracketing interval than to I at the lower end (pacman: when I < `I_FLOOR` = 1e-8).
#
# * **cross, hook = arm − width/2 = 0.875**: below it a copy's cap lies inside the pocket
#   between two arms, its own arm leaving through the column between a cap end and the next
#   arm's cap (c − w/2 >= hook/2 and c + hook/2 <= arm); above it the pocket corners empty.
# * **cross, hook = 2 (arm − width) = 1.5**: below it a copy's arm (width w) slides straight
#   into the pocket between the end of one cap (at hook/2) and the face of the other (at arm).
#   At equality the fit is exact and counts as inaccessible (zero-width free channel).
# * **cross, hook = 2 arm**: the caps of neighbouring arms touch; the family ends there.
# * **pacman, mouth = 90 degrees**: the copy's sharpest convex corner (between the mouth edge and
#   the arc) is a right angle; it fills the mouth apex only if the mouth is at least that wide.
#   With polygonal arcs the corner is sharper by about half an arc segment, pi/res, so the
#   threshold moves to about 90° − 180°/res: an arc-resolution effect of first order in 1/res,
#   not a sampling one. Just below it I is tiny (it grows from zero, and residuals of 1e-10 come
#   and go with the polygon's corner rounding), so "I > 0" is tested as I > `I_FLOOR` = 1e-8,
#   which places the located value a further 0.1-0.4 degrees lower (measured: 87.1°, 88.4°,
#   88.9° at 64, 128, 256 segments per turn; with a 1e-12 floor: 87.2°, 88.6°, 89.1-89.3°).
# * **C-shape, first entry into the cavity**: I drops when a copy's end (radial width 1 − r)
#   first passes between the inner mouth corners, 2 r sin(mouth/2) apart: mouth =
#   2 asin((1 − r) / (2 r)) = 19.19 degrees for r = 0.75. Polygonal arcs make the band slightly
#   thinner (by the sagitta of a segment), which moves the located value a little lower (19.18°
#   at 96 segments). Near this threshold the admissible rotations shrink to a point, which a
#   uniform rotation sample would find late; the critical angles (mouth edge anti-parallel to
#   mouth edge) contain that point, so the located value is the same with 36 and 144 rotations.

# %%
I_FLOOR = 1e-8
"""I below this counts as zero when locating a threshold: the 1e-9-wide channels dropped by
design (`perifem.accessibility.exact.CHANNEL`) and the polygon's corner rounding leave residuals
of 1e-10 to 1e-9 near an exact fit, which are not monotone in the parameter."""


def locate(f: Callable[[float], float], lo: float, hi: float, tol: float = 1e-4,
           above: Callable[[float], bool] | None = None) -> tuple[float, float, int]:
    """Bisection for the jump of ``f`` in ``[lo, hi]``; returns (lower, upper, evaluations)."""
    f_lo, f_hi = f(lo), f(hi)
    is_above = above or (lambda v: abs(v - f_hi) < abs(v - f_lo))
    n = 2
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if is_above(f(mid)):
            hi = mid
        else:
            lo = mid
        n += 1
    return lo, hi, n


def discontinuities(quick: bool) -> list[dict]:
    out = []

    def cross_i(rotations: int) -> Callable[[float], float]:
        return lambda h: accessibility(get_family("cross").make({"hook": h}), symmetry=4, rotations=rotations,
                                       coverage=False).inaccessibility

    for name, lo, hi, exact in [("cross cap in pocket", 0.8, 0.95, 0.875),
                                ("cross arm between caps", 1.45, 1.55, 1.5)]:
        a, b, n = locate(cross_i(36), lo, hi)
        out.append({"jump": name, "analytic": exact, "located": [a, b], "rotations": 36, "evaluations": n})

    def pacman_i(res: int) -> Callable[[float], float]:
        return lambda m: accessibility_family("pacman", {"mouth": m}, resolution=res, rotations=36,
                                              coverage=False, arc_check=False).inaccessibility

    for res in ([64, 128] if quick else [64, 128, 256]):
        a, b, n = locate(pacman_i(res), 80 * DEG, 100 * DEG, above=lambda v: v < I_FLOOR)
        out.append({"jump": "pacman I > 0", "analytic": math.pi / 2, "analytic_polygon": math.pi / 2 - math.pi / res,
                    "located": [a, b], "arc_segments": res, "evaluations": n})

    def cshape_i(rotations: int, res: int = 96) -> Callable[[float], float]:
        return lambda m: accessibility_family("cshape", {"mouth": m}, resolution=res, rotations=rotations,
                                              coverage=False, arc_check=False).inaccessibility

    for rotations in ([36] if quick else [36, 144]):
        a, b, n = locate(cshape_i(rotations), 14 * DEG, 23 * DEG)
        out.append({"jump": "cshape first entry", "analytic": 2 * math.asin(0.25 / 1.5), "located": [a, b],
                    "rotations": rotations, "arc_segments": 96, "evaluations": n})
    for row in out:
        print(f"  {row['jump']}: located in [{row['located'][0]:.5f}, {row['located'][1]:.5f}] "
              f"(analytic {row['analytic']})", flush=True)
    return out


def discontinuity_figure() -> None:
    """I on both sides of each jump, drawn: the geometry that appears or disappears."""
    cases = [("cross", {"hook": 0.86}), ("cross", {"hook": 0.89}), ("cross", {"hook": 1.49}),
             ("cross", {"hook": 1.51}), ("cshape", {"mouth": 17 * DEG}), ("cshape", {"mouth": 21 * DEG})]
    fig, axes = plt.subplots(1, 6, figsize=(15, 3))
    for ax, (family, params) in zip(axes, cases):
        r = accessibility_family(family, params, resolution=96, rotations=72, coverage=False, arc_check=False)
        ax.plot(*r.extra["polygon"].convex_hull.exterior.xy, color="k", lw=0.8)
        draw(ax, r.accessible, color="0.7", lw=0)
        draw(ax, r.extra["polygon"], color="tab:blue", lw=0)
        (k, v), = params.items()
        ax.set_title(f"{family} {k}={v / DEG:.0f}°\nI={r.inaccessibility:.4f}" if k == "mouth"
                     else f"{family} {k}={v:g}\nI={r.inaccessibility:.4f}", fontsize=8)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(OUT / "discontinuities.png", dpi=130)
    plt.close(fig)


# %% [markdown]
# ## Running the study
#
# Under mpirun only the Figure 3 sweeps are split over the ranks; rank 0 then draws the other
# figures and writes the summaries.

# %%
def main() -> None:
    global OUT
    ap = argparse.ArgumentParser(description="2D accessibility study (paper Figures 2-5, Table 2, Section 3)")
    ap.add_argument("--quick", action="store_true", help="fewer rotations and sweep values")
    ap.add_argument("--sweep-only", action="store_true", help="only the Figure 3 sweeps")
    ap.add_argument("--values", type=int, default=None, help="values per sweep (default 46, quick 12)")
    ap.add_argument("--method", choices=("certified", "sampled"), default="certified",
                    help="Figure 2 and 3 method (default: certified brackets)")
    ap.add_argument("--width", type=float, default=1e-3, help="certified bracket width per value (absolute in I; Figures 2 and 3)")
    ap.add_argument("--max-seconds", type=float, default=60.0, help="certified time limit per value (s)")
    ap.add_argument("--figure2-only", action="store_true",
                    help="only Figure 2; the other entries of summary.json (and summary.md) are kept")
    ap.add_argument("--table2-only", action="store_true",
                    help="only Table 2; the other entries of summary.json (and summary.md) are kept")
    ap.add_argument("--out", default=str(OUT), help="output folder")
    args = ap.parse_args()
    OUT = Path(args.out)
    try:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None
    except ImportError:
        comm = None
    rank = 0 if comm is None else comm.Get_rank()
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n_values = args.values or (12 if args.quick else 46)
    if args.table2_only:
        if rank == 0:
            summary = json.loads((OUT / "summary.json").read_text())
            summary["table2"] = table2(args.width, args.max_seconds)
            (OUT / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
            write_summary_md(summary)
        return
    if args.figure2_only:
        if rank == 0:
            summary = json.loads((OUT / "summary.json").read_text())
            summary["figure3_sweeps"] = {f: sweep_summary(json.loads((OUT / f"{f}_{p}.json").read_text()), args.width)
                                         for f, p, _, _ in SWEEPS}  # the sweeps written last
            (OUT / "figure3_summary.json").write_text(json.dumps(summary["figure3_sweeps"], indent=1, default=float))
            summary["figure2"] = figure2(36 if args.quick else 72, "certified" if args.method == "certified"
                                         else "sampled", args.width, args.max_seconds)
            (OUT / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
            write_summary_md(summary)
        return
    sweep_info = figure3(n_values, comm, "certified" if args.method == "certified" else "exact", args.width,
                         args.max_seconds)
    if rank != 0:
        return
    summary = {"figure3_sweeps": sweep_info}
    if args.sweep_only:
        (OUT / "figure3_summary.json").write_text(json.dumps(sweep_info, indent=1, default=float))
        return
    summary["figure2"] = figure2(36 if args.quick else 72, "certified" if args.method == "certified" else "sampled",
                                 args.width, args.max_seconds)
    figure45(12 if args.quick else 36)
    summary["coverage"] = coverage_figure(24 if args.quick else 72)
    summary["table2"] = table2(args.width, args.max_seconds)
    summary["discontinuities"] = discontinuities(args.quick)
    discontinuity_figure()
    summary["seconds"] = time.perf_counter() - t0
    (OUT / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    (OUT / "figure3_summary.json").write_text(json.dumps(sweep_info, indent=1, default=float))
    write_summary_md(summary)


def write_summary_md(summary: dict) -> None:
    """``summary.md``: Table 2, the Figure 2 cases and the located jumps, from ``summary.json``."""
    lines = ["| hook | I certified [bracket] | I Algorithm 1 replica | I paper (Table 2) |", "|---|---|---|---|"]
    for r in summary["table2"]:
        lines.append(f"| {r['hook']} | {r['I_certified']:.4f} [{r['bracket'][0]:.5f}, {r['bracket'][1]:.5f}] | "
                     f"{r['I_baseline_replica']:.4f} | {r['I_paper']} |")
    lines += ["", "| figure 2 case | method | A [bracket] | I [bracket] |", "|---|---|---|---|"]
    for r in summary["figure2"]:
        key = "mouth" if "mouth" in r else "hook"
        val = f"{r[key] / DEG:.0f}°" if key == "mouth" else f"{r[key]:.3g}"
        a_br = f" [{r['A_bracket'][0]:.4f}, {r['A_bracket'][1]:.4f}]" if "A_bracket" in r else ""
        lines.append(f"| {r['family']} {key}={val} | {r['method']} | {r['A']:.4f}{a_br} | {r['I']:.4f} "
                     f"[{r['bracket'][0]:.4f}, {r['bracket'][1]:.4f}] |")
    lines += ["", "| jump | analytic | located (bisection) | sampling |", "|---|---|---|---|"]
    for r in summary["discontinuities"]:
        samp = ", ".join(f"{k}={r[k]}" for k in ("rotations", "critical_angles", "arc_segments") if k in r)
        ana = "-" if r["analytic"] is None else f"{r['analytic']:.5f}"
        if "analytic_polygon" in r:
            ana += f" (polygon {r['analytic_polygon']:.5f})"
        lines.append(f"| {r['jump']} | {ana} | [{r['located'][0]:.5f}, {r['located'][1]:.5f}] | {samp} |")
    (OUT / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
