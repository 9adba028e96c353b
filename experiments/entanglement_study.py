# %% [markdown]
# # Entanglement at 400 grains: does inaccessibility predict settling and holding together?
#
# The paper lets 400 hooked crosses settle in a box and reads the height change against the
# inaccessibility I of the grain. The 30-grain study of `settling_study.py` repeats that on three
# families but its design decides much of its answer (a lattice start whose packing fraction
# follows the outer radius, a box 6-8 grains wide, 3 seeds sharing orientations across shapes,
# the column test confounded with the pile's aspect ratio). This study asks the question at the
# paper's scale with a design that can answer it:
#
# * 400 rigid grains per pile, in a box 18 outer diameters wide (floor and two side planes);
# * every shape starts from the same bulk packing fraction phi0 = 0.15 (a dilute random
#   deposition, `packing.method = "deposition"`), so the height change carries information about
#   the settled state only: with the windowed heights it is exactly 1 - phi0 / phi;
# * 10 replicates per shape, each with its own positions and orientations (seeds drawn from the
#   shape's label and the replicate number);
# * crosses (arm 1, width 0.25) with hook 0.25-1.25, C-shapes (inner radius 0.75) with mouth
#   20-60 deg, pacmen with mouth 20-90 deg: `--per-family` evenly spaced values (default 3; 5 adds
#   the values between, and reuses the runs of the 3);
# * the free-standing column is a separate pile of height over width 1 at the shape's settled
#   windowed fraction (7 diameters wide, side walls removed for 0.1 s after it settles), so every
#   shape stands the same aspect ratio; those piles are small enough (at most ~100 grains) for the
#   kinematic interlocking measures (interlocked pairs, grains locked in by their neighbours);
# * the inaccessibility is the certified bracket (asked width 1e-3) of the nominal shape and of
#   the contact-effective shape D + disk(Rc/2);
# * statistics at the shape level: per-shape means with 95 % bootstrap intervals over the
#   replicates, Spearman's rank correlation of the shape means against I_eff with permutation
#   p-values, Holm's correction over every test made; unsettled runs are counted apart and left
#   out of the means.
#
# The grains: size 1 mm (the family's unit outer radius), contact node spacing h = 0.2 mm, contact
# radius Rc = 0.95 h, Kn = 2e21 N/m^7 (the deepest penetration of every run is reported), density
# 1200 kg/m^3, friction 0.5, restitution 0.5, g = 9.81 m/s^2; a run stops once every grain's
# kinetic energy stays below that of the grain moving at 1 mm/s for 0.01 s (at most 0.6 s).
# `--controls` adds the crosses again with the contact radius 0.75 and 1.25 times, and scaled to
# one area or one outer radius (5 replicates each); `--pd-check` adds 100-grain piles of the two
# extreme crosses, in the column piles' 7-diameter box, with peridynamic grains (K = 2e6 Pa,
# material damping 1e3 1/s) and with rigid grains from the same starts;
# `--kn-check` reruns the first 3 replicates of the two shapes with the deepest penetrations
# (r/Rc down to 0.19 in the fall's impacts) at 4 Kn from the same starts: whether the measures
# depend on the contact stiffness. A run measures its grains' locking at a coarse pixel, which
# leaves most grains of a settled pile undetermined; the column piles' locking (in their settled,
# walled state) is measured again from their final placements with the pixel halved
# `--lock-refine` times (default 2; `--lock-seeds N`: the first N replicates only), and the table
# reads only those finer measures: the locked share as a bracket, certainly locked to locked or
# undetermined. The mechanical measure of holding together is the pull-out force: from the column
# piles of the first `--pull-seeds` replicates (default 2), in their settled, walled state,
# `--pull-grains` grains (default 3) whose centres lie nearest two grain sizes below the highest
# one of the pile's middle third (the same overburden for every shape) are pulled up, one after
# the other, four sizes at 0.02 m/s; the peak resistance is read in units of the grain's weight
# and the work in units of its weight times its size, each pile's median over its grains (the
# pulls are heavy-tailed: a grain whose hooks catch can jam at a hundred times another's force)
# (`pullout.json`; a column pile whose folder is gone is run again for it, and its new run
# replaces its recorded row).
#
# Run from the repository root (each part skips what is finished, so an interrupted study
# continues where it stopped; a run whose folder is gone but whose scene is in the committed
# `runs.json`, by the digest of its scene text, counts as finished, so the study continues on
# another machine too; `--rerun-stale` runs such a row again when its recorded code is stale):
#
#     .venv/bin/python experiments/entanglement_study.py                  # everything
#     .venv/bin/python experiments/entanglement_study.py --part settle    # the 400-grain piles only
#     .venv/bin/python experiments/entanglement_study.py --part locking   # the column piles' locking, finer
#     .venv/bin/python experiments/entanglement_study.py --part pullout   # the pull-out forces
#     .venv/bin/python experiments/entanglement_study.py --part report    # tables and figures from what is done
#     .venv/bin/python experiments/entanglement_study.py --quick          # smoke run: 40 grains, 2 shapes, 2 replicates
#
# Outputs: `experiments/results/entanglement_study/` (`runs.json`, `summary.json`, `table.md`,
# `figure12.png`, `measures.png`); run folders (scene, summary, PNG snapshots, placements) go to
# `results/entanglement_study/` (ignored by git).

# %%
from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable

import numpy as np

from perifem.io.provenance import code_version
from perifem.studies.bulk import (CONTROLS, BulkSettings, Job, column_scene_text, control_settings,
                                  finished_summary, kn_check_settings, pd_check_settings, phi_of, recorded_rows,
                                  recorded_runs, row_of, run_all, scene_digest, settle_scene, study_shapes)
from perifem.studies.bulk_report import certified_table, report, write_figures
from perifem.studies.locking import locking_table, with_locking
from perifem.studies.pile_pullout import DEFAULTS as PULL_DEFAULTS
from perifem.studies.pile_pullout import pullout_table, with_pullout

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "entanglement_study"
WORK = ROOT / "results" / "entanglement_study"

# %% [markdown]
# ## Runs
#
# Replicate-major order: every shape's replicate 0, then every shape's replicate 1, ..., so that
# a study stopped early still has the same number of replicates for every shape. Two runs at a
# time, one core each (`--workers`).


# %%
def settle_jobs(entries: list[tuple], work: Path) -> list[tuple]:
    """(shape, settings, replicate, Job) of every settle pile of the (shape, settings) entries."""
    seeds = max(st.seeds for _, st in entries)
    return [(sh, st, k, Job(settle_scene(sh, st, k), _folder(work, "settle", sh, st, k)))
            for k in range(seeds) for sh, st in entries if k < st.seeds]


def column_jobs(entries: list[tuple], work: Path, rows: list[dict]) -> list[tuple]:
    """(shape, settings, replicate, Job) of every column pile, sized at the settled windowed fraction
    of the entry's first two 400-grain replicates (entries without them yet get none)."""
    phi = {sh.label + st.label_suffix: phi_of(rows, sh.label + st.label_suffix) for sh, st in entries}
    seeds = max(st.seeds for _, st in entries)
    return [(sh, st, k, Job(column_scene_text(sh, st, k, round(phi[sh.label + st.label_suffix], 3)),
                            _folder(work, "column", sh, st, k), ("settled", "column_height_ratio")))
            for k in range(seeds) for sh, st in entries if k < st.seeds and phi[sh.label + st.label_suffix] is not None]


def _folder(work: Path, kind: str, shape, st: BulkSettings, k: int) -> Path:
    return work / (f"control_{st.variant.replace(' ', '_')}" if st.variant else ".") / kind / f"{shape.slug}_r{k}"


def run_part(jobs: list[tuple], kind: str, workers: int, quiet: bool, run: bool = True,
             rerun_stale: bool = False, finer: Callable[[Job, dict], dict] | None = None,
             record: dict | None = None) -> list[dict]:
    """Run the jobs (``run=False``: only collect the finished ones; ``rerun_stale``: run again the
    finished ones whose recorded code no longer matches); one row per job done. A job whose folder
    holds no finished run and whose scene is in ``record`` (rows by scene digest, the committed
    ``runs.json``) is done: its recorded row stands for it (run again with ``rerun_stale`` when its
    code is stale). ``finer(job, summary)``: the summary of a run in its folder with the measures
    taken again after it (locking, pull-out)."""

    def summarized(job: Job, summary: dict) -> dict:
        return summary if finer is None else finer(job, summary)

    rows = recorded_runs([j for *_, j in jobs], record or {}, rerun_stale)
    t0 = time.perf_counter()

    def done(job: Job, summary: dict) -> None:
        shape, st, k = next((sh, st, k) for sh, st, k, j in jobs if j is job)
        rows[job.folder] = row_of(shape, k, summarized(job, summary), kind, st.variant, scene_digest(job.text))
        if not quiet:
            r = rows[job.folder]
            shown = ", ".join(f"{name} {_num(r.get(key))}" for name, key in
                              (("phi_w", "packing_fraction_window"), ("dh_w", "window_height_change"),
                               ("Z", "coordination_number"), ("column", "column_height_ratio")))
            print(f"{kind} {r['shape']:22s} r{k}: {shown}, settled {r['settled']}, {r['steps']} steps, "
                  f"{_num(r['wall_seconds'])} s ({len(rows)}/{len(jobs)}, {time.perf_counter() - t0:.0f} s)", flush=True)

    todo = [(sh, st, k, j) for sh, st, k, j in jobs if j.folder not in rows]
    if run:
        run_all([j for *_, j in todo], workers=workers, done=done, rerun_stale=rerun_stale)
    else:
        for shape, st, k, job in todo:
            summary = finished_summary(job)
            if summary is not None:
                rows[job.folder] = row_of(shape, k, summarized(job, {**summary, "wall_seconds": None}), kind,
                                          st.variant, scene_digest(job.text))
    return [rows[j.folder] for *_, j in jobs if j.folder in rows]


def measure_locking(jobs: list[tuple], work: Path, out: Path, args: argparse.Namespace,
                    remade: list[Path] = ()) -> dict:
    """The finer locking measures of the finished column piles (`locking.json` in ``out``): with
    ``--part all`` or ``locking`` those of the first ``--lock-seeds`` replicates not measured yet
    are measured, with ``--part pullout`` those of the piles it ran again (``remade``), else only
    those already measured are read."""
    t0 = time.perf_counter()
    picked = [j.folder for _, _, k, j in jobs if args.lock_seeds is None or k < args.lock_seeds]
    picked = picked if args.part in ("all", "locking") else list(remade)

    def done(folder: Path, entry: dict) -> None:
        if not args.quiet:
            print(f"locking {folder.relative_to(work)}: {entry['locked_grains']} locked, {entry['locked_undetermined']} "
                  f"undetermined of {entry['grains']}, {entry['interlocked_pairs']} interlocked pairs "
                  f"({entry['cpu_seconds']:.0f} s CPU, {time.perf_counter() - t0:.0f} s)", flush=True)

    return locking_table([j.folder for *_, j in jobs], out / "locking.json", refine=args.lock_refine,
                         workers=args.workers, root=work,
                         measure=picked, done=done)


def measure_pullout(jobs: list[tuple], work: Path, out: Path, args: argparse.Namespace) -> dict:
    """The pull-out measures of the finished column piles (`pullout.json` in ``out``): with
    ``--part all`` or ``pullout`` those of the first ``--pull-seeds`` replicates not measured yet
    are measured, else only those already measured are read."""
    t0 = time.perf_counter()
    picked = [j.folder for _, _, k, j in jobs if k < args.pull_seeds] if args.part in ("all", "pullout") else ()

    def done(folder: Path, entry: dict) -> None:
        if not args.quiet:
            print(f"pull-out {folder.relative_to(work)}: peak {_num(entry['pullout_peak_weight'])} grain weights, "
                  f"work {_num(entry['pullout_work_weight'])} weight x size, {entry['pulled_grains']} grains "
                  f"({entry['cpu_seconds']:.0f} s CPU, {time.perf_counter() - t0:.0f} s)", flush=True)

    return pullout_table([j.folder for *_, j in jobs], out / "pullout.json", workers=args.workers, root=work,
                         measure=picked, done=done, grains=args.pull_grains)


def remake_piles(jobs: list[tuple], args: argparse.Namespace) -> list[Path]:
    """With ``--part all`` or ``pullout``: run again the column piles of the first ``--pull-seeds``
    replicates whose folders are gone (the pull-out needs their placements; their recorded rows
    give way to the new runs); the folders run."""
    if args.part not in ("all", "pullout"):
        return []
    gone = [(sh, st, k, j) for sh, st, k, j in jobs if k < args.pull_seeds and finished_summary(j) is None]
    run_part(gone, "column", args.workers, args.quiet)
    return [j.folder for *_, j in gone]


def _num(value) -> str:
    return "-" if value is None else f"{value:.3g}"


# %% [markdown]
# ## The study


# %%
def main() -> int:
    ap = argparse.ArgumentParser(description="The 400-grain entanglement study")
    ap.add_argument("--part", choices=("all", "accessibility", "settle", "column", "locking", "pullout", "report"),
                    default="all")
    ap.add_argument("--per-family", type=int, default=3, help="shapes per family (default 3)")
    ap.add_argument("--seeds", type=int, default=None, help="replicates per shape (default 10)")
    ap.add_argument("--grains", type=int, default=None, help="grains per settle pile (default 400)")
    ap.add_argument("--workers", type=int, default=2, help="runs at a time, one core each")
    ap.add_argument("--quick", action="store_true", help="40 grains, two crosses, 2 replicates")
    ap.add_argument("--controls", action="store_true", help="also the controls of the crosses: contact radius "
                    "0.75 and 1.25 times, grains scaled to one area or one outer radius")
    ap.add_argument("--control-seeds", type=int, default=5, help="replicates per control (default 5)")
    ap.add_argument("--kn-check", action="store_true", help="also two shapes at 4 Kn, 3 replicates, from the main "
                    "study's starts: do the measures depend on the contact stiffness?")
    ap.add_argument("--pd-check", action="store_true", help="also 100-grain piles of two crosses, 2 replicates, "
                    "with peridynamic and with rigid grains from the same starts")
    ap.add_argument("--lock-refine", type=int, default=2, help="pixel halvings of the column piles' locking "
                    "tests, measured again from their final placements (default 2; a run itself uses 0)")
    ap.add_argument("--lock-seeds", type=int, default=None, help="measure the locking of the first N replicates "
                    "only (default all)")
    ap.add_argument("--pull-seeds", type=int, default=2, help="pull grains out of the column piles of the first N "
                    "replicates (default 2)")
    ap.add_argument("--pull-grains", type=int, default=3, help="grains pulled per column pile (default 3)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--rerun-stale", action="store_true", help="run again the finished runs whose recorded code "
                    "no longer matches (made from changed code, or before a later commit touched the solver)")
    args = ap.parse_args()
    s = BulkSettings()
    shapes = study_shapes(args.per_family)
    if args.quick:
        s = replace(s, grains=40, seeds=2, t_end=0.2, column_width_grains=5.0)
        shapes = [shapes[0], shapes[args.per_family - 1]]
    s = replace(s, seeds=args.seeds or s.seeds, grains=args.grains or s.grains)
    entries = [(sh, s) for sh in shapes]
    if args.controls:  # the crosses again, each control with its own draws
        crosses = [sh for sh in shapes if sh.family == "cross"]
        reference = crosses[len(crosses) // 2]
        entries += [(sh, replace(control_settings(sh, s, c, reference), seeds=args.control_seeds))
                    for c in CONTROLS for sh in crosses]
    checks = []
    if args.pd_check:  # two crosses, 100 grains, 2 replicates: peridynamic and rigid grains from the same starts
        crosses = [sh for sh in shapes if sh.family == "cross"]
        rigid, pd = pd_check_settings(replace(s, seeds=2))
        checks = [(sh, st) for sh in (crosses[0], crosses[-1]) for st in (rigid, pd)]
    if args.kn_check:  # the shapes of deepest penetration at 4 Kn, from the main study's starts
        picks = [sh for sh in shapes if sh.label in ("cross hook=0.75", "pacman mouth=55deg")] or shapes[:1]
        checks += [(sh, replace(kn_check_settings(s), seeds=3)) for sh in picks]
    out = args.out or (OUT / "quick" if args.quick else OUT)
    work = WORK / ("quick" if args.quick else f"n{s.grains}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    acc = certified_table(entries + checks, out / "accessibility.json") \
        if args.part in ("all", "accessibility", "report") else None
    rows: list[dict] = []
    if args.part != "accessibility":
        record = recorded_rows(out / "runs.json")
        rows = run_part(settle_jobs(entries + checks, work), "settle", args.workers, args.quiet,
                        run=args.part in ("all", "settle"), rerun_stale=args.rerun_stale, record=record)
        columns = column_jobs(entries, work, rows)
        if args.part in ("all", "column"):
            run_part(columns, "column", args.workers, args.quiet, rerun_stale=args.rerun_stale, record=record)
        remade = remake_piles(columns, args)
        locking = measure_locking(columns, work, out, args, remade)
        pullout = measure_pullout(columns, work, out, args)

        def finer(job: Job, summary: dict) -> dict:
            return with_pullout(with_locking(summary, locking.get(job.folder)), pullout.get(job.folder))

        rows += run_part(columns, "column", args.workers, args.quiet, run=False, finer=finer, record=record)
    if acc is not None and args.part in ("all", "report"):
        column_rows = [r for r in rows if r["kind"] == "column"]
        meta = asdict(s) | {"contact_radius": s.contact_radius, "per_family": args.per_family,
                            "controls": list(CONTROLS) if args.controls else [], "pd_check": args.pd_check,
                            "kn_check": args.kn_check, "code": code_version(), "lock_refine": args.lock_refine,
                            "locked_measured": sum(r.get("lock_refine") is not None for r in column_rows),
                            "pulled_piles": sum(bool(r.get("pulled_grains")) for r in column_rows),
                            "seconds": time.perf_counter() - t0}
        meta |= {f"pull_{k}": v for k, v in PULL_DEFAULTS.items()} | {"pull_grains": args.pull_grains}
        text = report(rows, entries + checks, acc, meta, out,
                      ROOT / "experiments" / "results" / "settling_study" / "summary.json")
        write_figures(rows, entries, acc, out)
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
