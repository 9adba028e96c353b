# %% [markdown]
# # Settling of non-convex grains against their inaccessibility
#
# Does a larger inaccessibility mean a smaller height change? The paper (Section 5, Table 2,
# Figure 12) lets 400 identical hooked crosses fall into a rectangular box and settle under
# gravity, and reads the height change (initial - settled) against the shape's inaccessibility I:
# hook 1, 0.75, 0.5 give I = 0.0473, 0.0166, 0.0078 and height changes 0.014, 0.023, 0.019 ->
# 0.014, 0.019, 0.023, i.e. "larger inaccessibility, smaller height change" (the grains entangle
# and hold each other up). Its inaccessibilities come from a coarse brute-force scan that
# over-estimates I 2.5-10x (experiments/accessibility_2d.py), and its summary sentence says the
# opposite for the hook length, so its numbers are a sanity range, not targets. This script
# repeats the study on three families and tests the table's reading.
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
# scene text and summary are already there is reused, `--rerun` forces it. The pieces live in
# `perifem.studies.settling` (shapes, scenes, runs) and `perifem.studies.settling_report`
# (statistics, table, verdict, plots).

# %%
from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

from perifem.studies.settling import Settings, Shape, accessibility_table, settle_and_stand, study_shapes
from perifem.studies.settling_report import (FAMILIES, PLOTS, aggregate, draw_packings, hypothesis,
                                             initial_packing_check, plot_measure, report_md)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "settling_study"
WORK = ROOT / "results" / "settling_study"

# %% [markdown]
# ## Grains
#
# Identical grains of size 1 mm (the family's unit outer radius scaled to 1 mm):
#
# * crosses (`cross`, arm 1, width 0.25 pinned) with hook 0.25, 0.5, 0.75, 1.0, 1.25 (the family
#   needs width <= hook < 2 arm; hook = width is a plain plus with square ends);
# * C-shapes (`cshape`, inner radius 0.75) with mouth 20, 30, 60 degrees;
# * pacmen (`pacman`) with mouth 20, 60, 90 degrees.
#
# `--quick` keeps the crosses of hook 0.5 and 1.25. Mesh size h = size / 5 = 0.2 mm (the rigid
# model uses the boundary nodes only: h is the contact node spacing), contact radius Rc = 0.95 h.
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
# once every grain's rigid-body kinetic energy stays below that of the grain moving at 1 mm/s for
# 0.01 s (`[stop]`), capped at t_end = 0.3 s.


# %%
def settings(args: argparse.Namespace) -> Settings:
    """The study's settings from the command line (quick: 12 grains, 2 seeds, a 10 mm box)."""
    quick = args.quick
    return Settings(grains=args.grains or (12 if quick else 30), seeds=args.seeds or (2 if quick else 3),
                    model=args.model, K=args.pd_K if args.model == "peridynamic" else Settings.K,
                    width=(args.width_mm or (10.0 if quick else 16.0)) * 1e-3)


def run_folder(shape: Shape, s: Settings, seed: int) -> Path:
    """Work folder of one (shape, seed) run; grain counts and box widths other than the defaults get
    their own level, so that --quick or --grains runs do not overwrite the full study's."""
    default = Settings()
    tag = "" if (s.grains, s.width) == (default.grains, default.width) else f"n{s.grains}_w{s.width * 1e3:g}mm"
    return WORK / s.model / tag / f"{shape.slug}_seed{seed}"


# %% [markdown]
# ## Inaccessibility
#
# `perifem.accessibility.exact` (exact per rotation, 72 rotations per turn, 128 arc segments) gives
# I of the nominal shape, with its rotation/arc bracket, and I_eff of the contact-effective shape
# D + disk(Rc / 2) (node-to-node contact keeps surfaces about Rc apart), Rc / 2 = 0.095 nominal
# units here. The exact I of the crosses is 0 below hook 0.875 (a cap enters the pocket between
# two arms only above that), so three of the five crosses share I = 0; I_eff separates them. The
# values are cached in `results/settling_study/accessibility.json`.
#
# ## Measures
#
# Per run, from its `summary.json`: heights (maximum node height above the floor, initial and
# settled), height change, relative height change (over the initial height: the lattice's initial
# packing fraction differs between shapes, so the absolute change is not comparable across
# families), packing fraction (grain area over width x maximum height), coordination number (with
# and without rattlers), entangled pairs (the paper's Definition 3: hulls overlap, grains do not)
# per grain, contacts.
#
# "Hold together" is the scene's free-standing-column test (`[column] duration = 0.1`,
# `perifem.solver.column`): the settled packing restarts at rest (same grains and poses) on the
# floor alone, the side walls removed, for a fixed 0.1 s (a 15 mm pile falls in sqrt(2 H / g)
# ~ 0.055 s). Collapse: the column's height over the settled height (maximum node and 95th
# percentile; 1 = the column stands), the spread of the grain positions after over before (1 = it
# stays in its footprint) and the fraction of grains whose position left the box footprint (round
# pacmen and C-shapes roll away on a frictional floor).


# %%
def study_runs(shapes: list[Shape], s: Settings, acc: dict, rerun: bool) -> list[dict]:
    """Every (shape, seed) run, seed by seed (an interrupted study still has whole seeds)."""
    runs = []
    for seed in range(1, s.seeds + 1):
        for sh in shapes:
            row = {"shape": sh.label, "family": sh.family, "param": sh.param, "value": sh.value, "seed": seed,
                   "I": acc[sh.label]["nominal"]["I"], "I_eff": acc[sh.label]["effective"]["I"]}
            row.update(settle_and_stand(sh, s, seed, run_folder(sh, s, seed), rerun))
            runs.append(row)
            print(f"{sh.label:22s} seed {seed}: dh/h0 {row['relative_height_change']:.3f}, "
                  f"phi {row['packing_fraction']:.3f}, ent/grain {row['entangled_pairs_per_grain']:.2f}, "
                  f"column H/H {row['column_height_ratio']:.2f}, spread {row['column_spread']:.2f}, "
                  f"settled {row['settled']} ({row['wall_seconds']:.0f} s)", flush=True)
    return runs


# %% [markdown]
# ## Statistics and outputs
#
# Statistics are over the seeds: mean +- sample standard deviation (ddof = 1), the spread of the
# packings, not the standard error of the mean. The hypothesis test takes every run as a point
# (n = seeds x shapes): Spearman's rank correlation of each measure with I and I_eff, pooled and
# per family, and for Δh/h0 the least-squares slope with its standard error. Because both heights
# are maximum node heights over the same width and grain area, Δh/h0 = 1 - φ0/φ exactly: the
# report also tests Δh/h0 against the initial packing fraction φ0, which the lattice sets.


# %%
def write_outputs(out: Path, s: Settings, shapes: list[Shape], runs: list[dict], acc: dict, seconds: float,
                  seconds_accessibility: float) -> str:
    """``runs.json``, ``summary.json``, ``table.md`` and the PNGs in ``out``; returns the table text."""
    rows = aggregate(runs, shapes, acc)
    hyp = hypothesis(runs, rows)
    phi0 = initial_packing_check(runs)
    meta = asdict(s) | {"contact_radius": s.contact_radius,
                        "accessibility_offset_nominal": s.contact_radius / 2 / s.size,
                        "statistics": "mean ± sample standard deviation (ddof=1) over seeds"}
    (out / "runs.json").write_text(json.dumps({"settings": meta, "runs": runs}, indent=1, default=float))
    (out / "summary.json").write_text(json.dumps({"settings": meta, "shapes": rows, "accessibility": acc,
                                                  "hypothesis": hyp, "initial_packing_check": phi0,
                                                  "seconds_total": seconds,
                                                  "seconds_accessibility": seconds_accessibility},
                                                 indent=1, default=float))
    for key, ylabel, name, title in PLOTS:
        plot_measure(rows, key, ylabel, out / name, title)
    for fam in FAMILIES:
        mine = [sh for sh in shapes if sh.family == fam]
        if mine:
            draw_packings(mine, s, [run_folder(sh, s, 1) for sh in mine], out / f"packings_{fam}.png")
    text = report_md(rows, runs, s, hyp, phi0, seconds, seconds_accessibility)
    (out / "table.md").write_text(text)
    return text


# %% [markdown]
# ## The study


# %%
def main() -> int:
    ap = argparse.ArgumentParser(description="Settling of non-convex grains against their inaccessibility")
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
    s = settings(args)
    out = args.out or (OUT if not args.quick and s.model == "rigid"
                       else OUT / f"{'quick_' if args.quick else ''}{s.model}")
    out.mkdir(parents=True, exist_ok=True)
    shapes = study_shapes(args.quick)
    t_start = time.perf_counter()
    acc = accessibility_table(shapes, s, WORK / "accessibility.json")
    t_acc = time.perf_counter() - t_start
    runs = study_runs(shapes, s, acc, args.rerun)
    text = write_outputs(out, s, shapes, runs, acc, time.perf_counter() - t_start, t_acc)
    print(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# %% [markdown]
# ## What the data say
#
# Full run (30 rigid grains, 3 seeds, 11 shapes, 16 mm box; experiments/results/settling_study/
# table.md; mean ± std over seeds; made before the column measures came from the scene's
# `[column]` test, when the spread was the pile's node extent over the box width):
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
# criterion (a grain still rocking, total KE ~1e-8 J/m); the outside fraction and the height ratio
# are the robust column measures.
