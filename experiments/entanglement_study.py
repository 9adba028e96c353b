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
#   deposition), so the height change carries information about the settled state only;
# * 10 replicates per shape, each with its own positions and orientations (seeds drawn from the
#   shape's label and the replicate number);
# * crosses (arm 1, width 0.25) with hook 0.25-1.25, C-shapes (inner radius 0.75) with mouth
#   20-60 deg, pacmen with mouth 20-90 deg: `--per-family` evenly spaced values (default 5);
# * the free-standing column is a separate pile of height over width 1 at the shape's settled
#   windowed fraction (8 diameters wide), so every shape stands the same aspect ratio; those piles
#   are small enough for the kinematic interlocking measures;
# * the inaccessibility is the certified bracket (width 1e-3) of the nominal shape and of the
#   contact-effective shape D + disk(Rc/2);
# * statistics at the shape level: per-shape means with 95 % bootstrap intervals over the
#   replicates, Spearman's rank correlation of the shape means against I_eff with permutation
#   p-values, Holm's correction over every test made; unsettled runs are counted apart and left
#   out of the means.
#
# Run from the repository root (each part skips what is finished, so an interrupted study
# continues where it stopped):
#
#     .venv/bin/python experiments/entanglement_study.py                  # everything
#     .venv/bin/python experiments/entanglement_study.py --part settle    # the 400-grain piles only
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

import numpy as np

from perifem.io.provenance import code_version
from perifem.studies.bulk import (BulkSettings, Job, column_scene_text, phi_of, row_of, run_all, settle_scene,
                                  study_shapes)
from perifem.studies.bulk_report import certified_table, report, write_figures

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
def settle_jobs(shapes, s: BulkSettings, work: Path) -> list[tuple]:
    """(shape, replicate, Job) of every settle pile."""
    return [(sh, k, Job(settle_scene(sh, s, k), work / "settle" / f"{sh.slug}_r{k}"))
            for k in range(s.seeds) for sh in shapes]


def column_jobs(shapes, s: BulkSettings, work: Path, rows: list[dict]) -> list[tuple]:
    """(shape, replicate, Job) of every column pile, sized at the settled windowed fraction of the
    shape's first two 400-grain replicates (shapes without them yet get none)."""
    phi = {sh.label: phi_of(rows, sh.label) for sh in shapes}
    return [(sh, k, Job(column_scene_text(sh, s, k, round(phi[sh.label], 3)),
                        work / "column" / f"{sh.slug}_r{k}", ("settled", "column_height_ratio")))
            for k in range(s.seeds) for sh in shapes if phi[sh.label] is not None]


def run_part(jobs: list[tuple], kind: str, workers: int, quiet: bool) -> list[dict]:
    """Run the jobs; one row per job (finished ones reused)."""
    rows: dict[Path, dict] = {}
    t0 = time.perf_counter()

    def done(job: Job, summary: dict) -> None:
        shape, k = next((sh, k) for sh, k, j in jobs if j is job)
        rows[job.folder] = row_of(shape, k, summary, kind)
        if not quiet:
            r = rows[job.folder]
            shown = ", ".join(f"{name} {_num(r.get(key))}" for name, key in
                              (("phi_w", "packing_fraction_window"), ("dh_w", "window_height_change"),
                               ("Z", "coordination_number"), ("column", "column_height_ratio")))
            print(f"{kind} {shape.label:22s} r{k}: {shown}, settled {r['settled']}, {r['steps']} steps, "
                  f"{r['wall_seconds']:.0f} s ({len(rows)}/{len(jobs)}, {time.perf_counter() - t0:.0f} s)", flush=True)

    run_all([j for _, _, j in jobs], workers=workers, done=done)
    return [rows[j.folder] for _, _, j in jobs]


def _num(value) -> str:
    return "-" if value is None else f"{value:.3g}"


# %% [markdown]
# ## The study


# %%
def main() -> int:
    ap = argparse.ArgumentParser(description="The 400-grain entanglement study")
    ap.add_argument("--part", choices=("all", "accessibility", "settle", "column", "report"), default="all")
    ap.add_argument("--per-family", type=int, default=5, help="shapes per family (default 5)")
    ap.add_argument("--seeds", type=int, default=None, help="replicates per shape (default 10)")
    ap.add_argument("--grains", type=int, default=None, help="grains per settle pile (default 400)")
    ap.add_argument("--workers", type=int, default=2, help="runs at a time, one core each")
    ap.add_argument("--quick", action="store_true", help="40 grains, two crosses, 2 replicates")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    s = BulkSettings()
    shapes = study_shapes(args.per_family)
    if args.quick:
        s = replace(s, grains=40, seeds=2, t_end=0.2, column_width_grains=5.0)
        shapes = [shapes[0], shapes[args.per_family - 1]]
    s = replace(s, seeds=args.seeds or s.seeds, grains=args.grains or s.grains)
    out = args.out or (OUT / "quick" if args.quick else OUT)
    work = WORK / ("quick" if args.quick else f"n{s.grains}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    acc = certified_table(shapes, s, out / "accessibility.json") if args.part in ("all", "accessibility", "report") \
        else None
    rows: list[dict] = []
    if args.part in ("all", "settle", "column", "report"):
        rows = run_part(settle_jobs(shapes, s, work), "settle", args.workers, args.quiet or args.part == "report") \
            if args.part != "report" else _finished_rows(settle_jobs(shapes, s, work), "settle")
    if args.part in ("all", "column"):
        rows += run_part(column_jobs(shapes, s, work, rows), "column", args.workers, args.quiet)
    elif args.part == "report":
        rows += _finished_rows(column_jobs(shapes, s, work, rows), "column")
    if acc is not None and args.part in ("all", "report"):
        meta = asdict(s) | {"contact_radius": s.contact_radius, "per_family": args.per_family,
                            "code": code_version(), "seconds": time.perf_counter() - t0}
        text = report(rows, shapes, acc, s, meta, out, ROOT / "experiments" / "results" / "settling_study" / "summary.json")
        write_figures(rows, shapes, acc, out)
        print(text)
    return 0


def _finished_rows(jobs: list[tuple], kind: str) -> list[dict]:
    """Rows of the finished jobs only (``--part report`` runs nothing)."""
    from perifem.studies.bulk import _finished

    out = []
    for sh, k, job in jobs:
        summary = _finished(job)
        if summary is not None:
            out.append(row_of(sh, k, {**summary, "wall_seconds": None}, kind))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
