# %% [markdown]
# # Settling of non-convex 3D grains against their certified inaccessibility
#
# The 3D counterpart of `experiments/settling_study.py`: N identical rigid grains on a jittered
# face-centred cubic lattice (orientations uniform on SO(3)) in a box settle under gravity; then
# the free-standing column test keeps only the floor. Per run, from `summary.json`: height change
# (initial - settled maximum node height), solid fraction in the measurement region with its
# standard error, coordination number (with and without rattlers), entangled pairs per grain (the
# paper's Definition 3 with 3D convex hulls) and the column height kept (`column_height_ratio`).
# Each measure is set against the certified 3D inaccessibility bracket of the shape
# (`perifem accessibility --dim 3 --method certified`).
#
# Run from the repository root (one command regenerates everything; finished runs and brackets
# are reused):
#
#     .venv/bin/python experiments/settling_3d.py --quick      # 2 shapes, 6 grains, 2 seeds (minutes)
#     .venv/bin/python experiments/settling_3d.py              # all shapes, 200 grains, 3 seeds (hours)
#     .venv/bin/python experiments/settling_3d.py --part brackets   # only the brackets (or runs, report)
#
# Outputs: `experiments/results/settling_3d/` (`runs.json`: every run with its settled flag and the
# code it ran with; `summary.json` and `table.md`: per shape, the settled runs' mean, standard
# error and bootstrap interval, the unsettled runs apart; `brackets.json`; one PNG per measure);
# simulation folders under `results/settling_3d/` (ignored by git).

# %%
from __future__ import annotations

import argparse
import json
import math
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.io.provenance import code_version
from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from perifem.studies.statistics import bootstrap_ci, mean_std

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "settling_3d"
WORK = ROOT / "results" / "settling_3d"
DEG = math.pi / 180
CELL = 2.9e-3  # lattice cell of a 1 mm grain (outer radius <= 1.25 mm, with the gap), m
MEASURES = ("height_change", "solid_fraction", "solid_fraction_error", "coordination_number",
            "coordination_number_no_rattlers", "entangled_pairs_per_grain", "column_height_ratio")
#: The code this process runs, read once at start (a summary records git's state when it is written).
LOADED = code_version()


# %% [markdown]
# ## Shapes
#
# Size 1 mm: sphere pacmen with mouth 30, 60, 90, 120 deg; branched cubes and branched spheres with
# branch length 0.8 and 1.0 (cap angle 25 deg); dumbbells with neck 0.6 and 1.0; and a branched
# sphere of length 1.0 with wide caps (cap angle 40 deg), whose caps overhang the branches.


# %%
def shapes(quick: bool) -> list[tuple[str, dict]]:
    """(family, params) of the study (quick: one pacman, one branched cube)."""
    if quick:
        return [("sphere_pacman", {"mouth": 90 * DEG}), ("branched_cube", {"length": 1.0})]
    return ([("sphere_pacman", {"mouth": m * DEG}) for m in (30, 60, 90, 120)]
            + [(f, {"length": L}) for f in ("branched_cube", "branched_sphere") for L in (0.8, 1.0)]
            + [("dumbbell", {"neck": n}) for n in (0.6, 1.0)]
            + [("branched_sphere", {"length": 1.0, "cap_angle": 40 * DEG})])


def shape_label(family: str, params: dict) -> str:
    """``family_key<value>``: the shape's name in the tables and its work folder."""
    return family + "_" + "_".join(f"{k}{v:.4g}" for k, v in params.items())


# %% [markdown]
# ## Certified inaccessibility
#
# The x axis of every plot is the certified bracket [I_lo, I_hi] of the shape's 3D inaccessibility
# (`perifem accessibility --dim 3 FAMILY --method certified`: branch and bound over SO(3) cells on
# voxels of side 0.1 nominal units, the undecided band refined 3 times, 8 spins per pair of planar
# faces, target width 0.01, 120 s of branch and bound). One shape may cost at most
# `BRACKET_CPU` CPU seconds (a limit on the child process, so that it does not depend on the
# machine's load); past it the bracket is computed again without the band refinement (a wider
# bracket, recorded as such). The brackets are cached in `brackets.json` with the options
# that made them. The bracket is of the nominal shape; contact keeps surfaces about a contact radius
# apart, which the bracket does not account for.


# %%
BRACKET_OPTIONS = ("--method", "certified", "--voxel-size", "0.1", "--refine", "3", "--aligned-spins", "8",
                   "--width", "0.01", "--max-seconds", "120")
BRACKET_FALLBACK = ("--method", "certified", "--voxel-size", "0.1", "--refine", "1", "--aligned-spins", "8",
                    "--width", "0.01", "--max-seconds", "120")
BRACKET_CPU = 240  # CPU seconds per shape and option set


def _cpu_cap() -> None:
    """In the bracket's child process: SIGXCPU past ``BRACKET_CPU`` CPU seconds."""
    resource.setrlimit(resource.RLIMIT_CPU, (BRACKET_CPU, BRACKET_CPU + 10))


def certified_bracket(family: str, params: dict) -> dict:
    """The certified 3D inaccessibility bracket of one shape (the CLI's JSON, in a child process so
    that the cost cap holds), with the options used and whether the fallback was needed."""
    sets = [a for k, v in params.items() for a in ("--set", f"{k}={v!r}")]
    for options in (BRACKET_OPTIONS, BRACKET_FALLBACK):
        cmd = [sys.executable, "-c", "import sys; from perifem.cli import main; sys.exit(main())",
               "accessibility", "--dim", "3", family, *sets, *options, "--json"]
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=_cpu_cap)
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
        if done.returncode == -signal.SIGXCPU:
            print(f"{family} {params}: certified bracket past {BRACKET_CPU} CPU s with {' '.join(options)}",
                  flush=True)
            continue
        if done.returncode:
            raise RuntimeError(f"{family} {params}: certified bracket failed ({done.returncode}): {done.stderr[-2000:]}")
        res = json.loads(done.stdout.strip().splitlines()[-1])
        return {"bracket": res["inaccessibility_bracket"], "estimate": res["inaccessibility"], "width": res["width"],
                "options": list(options), "fallback": options is BRACKET_FALLBACK, "seconds": res["seconds"],
                "cpu_seconds": cpu, "work": res["work"], "code": LOADED}
    raise RuntimeError(f"{family} {params}: no certified bracket within {BRACKET_CPU} CPU s, even unrefined")


def brackets(shape_list: list[tuple[str, dict]], path: Path) -> dict:
    """Bracket of every shape, from ``path`` when made with the current options, else computed."""
    cache = json.loads(path.read_text()) if path.exists() else {}
    for family, params in shape_list:
        label = shape_label(family, params)
        if cache.get(label, {}).get("options") not in (list(BRACKET_OPTIONS), list(BRACKET_FALLBACK)):
            cache[label] = {"family": family, "params": params, **certified_bracket(family, params)}
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(cache, indent=2))
            print(f"{label}: I in {cache[label]['bracket']} ({cache[label]['seconds']:.0f} s wall, "
                  f"{cache[label]['cpu_seconds']:.0f} s CPU)", flush=True)
    return cache


# %% [markdown]
# ## Scene
#
# A face-centred cubic lattice in a box (`[[walls]] kind = "box"`), rigid grains (E = 1e7 Pa,
# 1200 kg/m^3), restitution 0.5, friction 0.5, a settle stop (every grain's rigid-body kinetic
# energy below half that of the grain at 1 mm/s for 0.01 s), and the scene's column test
# (`[column]`, 0.06 s). A run stops when settled or at t_end = 0.3 s; one not settled by then
# resumes from its checkpoint to t_end = 0.6 s (`T_END`: the same trajectory as one run to 0.6 s,
# its folder's scene then says 0.6 s; the column test runs again from the new end). A run not
# settled at the last t_end is reported apart, never pooled with the settled ones. Quick runs:
# t_end 0.04 then 0.08 s. Each run's folder keeps its scene; a folder whose summary holds one of
# the legs' scene texts is reused (and continued if it stopped unsettled before the last leg).
# `study.json` in the folder records the code each leg ran with (`LOADED`).


# %%
T_END = (0.3, 0.6)
T_END_QUICK = (0.04, 0.08)


def scene_toml(family: str, params: dict, grains: int, seed: int, width: float, h: float, t_end: float,
               column: float) -> str:
    """A settling scene: lattice in a box of side ``width`` (m), rigid grains, settle stop, and the
    column test of ``column`` seconds."""
    size, rho = 1e-3, 1200.0
    height = CELL * math.ceil(grains / max(1, int(width / CELL) ** 2) / 0.7 + 2)
    p = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    return f"""[packing]
dim = 3
container = [0.0, 0.0, 0.0, {width!r}, {width!r}, {height!r}]
method = "lattice"
seed = {seed}
[model]
kind = "rigid"
[materials.m]
rho = {rho}
E = 1.0e7
nu = 0.25
[[grains]]
name = "g"
family = "{family}"
params = {{ {p} }}
size = {size}
mesh_size = {h}
material = "m"
count = {grains}
[[walls]]
kind = "box"
[contact]
restitution = 0.5
friction = 0.5
damping_factor = 5.0
[stop]
settle_tolerance = {0.5 * rho * 4.19e-9 * 1e-6!r}
settle_window = 0.01
[time]
t_end = {t_end!r}
[column]
duration = {column!r}
[output]
every = 500
xdmf = false
"""


def _leg_done(summary_path: Path, texts: list[str]) -> int | None:
    """Index of the leg whose scene text the folder's summary holds (None: no usable summary)."""
    if not summary_path.exists():
        return None
    text = json.loads(summary_path.read_text()).get("provenance", {}).get("scene_text")
    return texts.index(text) if text in texts else None


def run_one(folder: Path, texts: list[str], run: bool = True) -> dict:
    """Run, continue or reuse one run through its legs (scene texts by t_end); its record (``run``
    False: the record of the folder as it is, nothing run; the folder must hold a finished leg)."""
    folder.mkdir(parents=True, exist_ok=True)
    out, scene_path, log_path = folder / "out", folder / "scene.toml", folder / "study.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else []
    leg = _leg_done(out / "summary.json", texts)

    def go(i: int, resume: bool) -> dict:
        scene_path.write_text(texts[i])
        s = run_scene(load_scene(scene_path), out, quiet=True, comm=MPI.COMM_SELF, resume=resume)
        log.append({"leg": i, "resumed": resume, "code_loaded": LOADED})
        log_path.write_text(json.dumps(log, indent=2))
        return s

    if leg is None and not run:
        raise ValueError(f"{folder}: no finished run of this scene (run the study without --part report)")
    if leg is None:
        leg, s = 0, go(0, False)
    else:
        s = json.loads((out / "summary.json").read_text())
    while run and (s.get("interrupted") or (not s["settled"] and leg + 1 < len(texts))):
        leg += 0 if s.get("interrupted") else 1
        s = go(leg, True)
    ran = [e for e in log if e["leg"] <= leg]
    return {**{k: s.get(k) for k in MEASURES if k != "entangled_pairs_per_grain"},
            "entangled_pairs_per_grain": s["hull_overlap_pairs"] / s["grains"],
            **{k: s.get(k) for k in ("settled", "simulated_time", "seconds", "grains", "resumed_from_step")},
            "t_end": scene_t_end(texts[leg]), "legs": leg + 1,
            "code_recorded": s["provenance"]["code"], "code_loaded": [e["code_loaded"] for e in ran] or None,
            "folder": str(folder.relative_to(ROOT))}


def scene_t_end(text: str) -> float:
    """The ``[time] t_end`` of a scene text written by :func:`scene_toml`."""
    return float(text.split("[time]\nt_end = ")[1].split("\n")[0])


# %% [markdown]
# ## Statistics, table and plots
#
# Per shape, over its settled runs only: mean, standard error of the mean (sample standard deviation
# over sqrt(n)) and a 95 % percentile bootstrap interval of the mean (with 3 seeds the bootstrap
# interval is coarse: it can only take 10 distinct resample means). The unsettled runs of a shape
# get their own row (`unsettled`), and their own hollow markers in the plots. The plots show each
# measure against the certified bracket's midpoint, the bracket as the horizontal error bar and the
# standard error as the vertical one.


# %%
def stats(values: list[float]) -> dict:
    """n, mean, sample standard deviation, standard error and 95 % bootstrap interval of the mean."""
    mean, std = mean_std(values)
    n = len(values)
    ci = bootstrap_ci(values) if n > 1 else None
    return {"n": n, "mean": mean, "std": std if n > 1 else None, "se": std / math.sqrt(n) if n > 1 else None,
            "ci95": [ci.low, ci.high] if ci else None}


def summarize(runs: list[dict], acc: dict) -> list[dict]:
    """One entry per shape: its bracket, and the statistics of the settled and of the unsettled runs."""
    out = []
    for label in dict.fromkeys(r["shape"] for r in runs):
        mine = [r for r in runs if r["shape"] == label]
        b = acc.get(label)  # None: no bracket computed yet
        entry = {"shape": label, "I_bracket": b and b["bracket"], "I_estimate": b and b["estimate"],
                 "bracket_fallback": bool(b and b["fallback"]), "runs": len(mine),
                 "settled_runs": sum(r["settled"] for r in mine)}
        for group, keep in (("settled", True), ("unsettled", False)):
            sel = [r for r in mine if bool(r["settled"]) is keep]
            entry[group] = {k: stats([r[k] for r in sel if r[k] is not None]) for k in MEASURES} if sel else None
        out.append(entry)
    return out


def _cell(st: dict, key: str) -> str:
    s = st[key]
    if not s["n"]:
        return "-"
    if s["n"] == 1:
        return f"{s['mean']:.4g} (n=1)"
    return f"{s['mean']:.4g} ± {s['se']:.2g} [{s['ci95'][0]:.4g}, {s['ci95'][1]:.4g}]"


def table(summary: list[dict], grains: int, seeds: int, missing: list[str]) -> str:
    """The Markdown table, one row per shape and group (settled, unsettled), and the runs missing."""
    head = ["shape", "I bracket", "runs", *MEASURES]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for e in summary:
        br = ("-" if e["I_bracket"] is None else "[{:.4f}, {:.4f}]".format(*e["I_bracket"])
              + (" (unrefined)" if e["bracket_fallback"] else ""))
        for group in ("settled", "unsettled"):
            if e[group] is None:
                continue
            n = e[group][MEASURES[0]]["n"]
            lines.append(f"| {e['shape']} | {br} "
                         f"| {n}/{e['runs']} {group} | " + " | ".join(_cell(e[group], k) for k in MEASURES) + " |")
    return (f"{grains} grains per run, {seeds} seeds; per shape the settled runs' mean ± standard error "
            f"[95 % bootstrap interval of the mean], the unsettled runs in their own row (not pooled); "
            f"I bracket: certified 3D inaccessibility\n\n" + "\n".join(lines) + "\n"
            + (f"\nNot run yet: {', '.join(missing)}\n" if missing else ""))


def plot(summary: list[dict], runs: list[dict], out: Path) -> list[Path]:
    """One PNG per measure: measure against I (bracket midpoint, bracket as x error bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = list(dict.fromkeys(r["family"] for r in runs))
    colours = dict(zip(families, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    paths = []
    for key in MEASURES:
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for e in (e for e in summary if e["I_bracket"] is not None):
            lo, hi = e["I_bracket"]
            x, fam = (lo + hi) / 2, next(r["family"] for r in runs if r["shape"] == e["shape"])
            for group, face in (("settled", colours[fam]), ("unsettled", "none")):
                s = e[group] and e[group][key]
                if not s or not s["n"]:
                    continue
                ax.errorbar([x], [s["mean"]], xerr=[[x - lo], [hi - x]], yerr=[[s["se"] or 0]] * 2, fmt="o",
                            color=colours[fam], mfc=face, capsize=3, ms=6)
                r0 = next(r for r in runs if r["shape"] == e["shape"])
                tag = ", ".join(f"{k} {math.degrees(v):.0f} deg" if k == "mouth" else f"{k} {v:g}"
                                for k, v in r0["params"].items())
                ax.annotate(tag, (x, s["mean"]), fontsize=6, xytext=(4, 3), textcoords="offset points")
            for r in (r for r in runs if r["shape"] == e["shape"] and r[key] is not None):
                ax.plot([x], [r[key]], ".", color=colours[fam], alpha=0.35, ms=3)
        for fam in families:
            ax.plot([], [], "o", color=colours[fam], label=fam)
        ax.plot([], [], "o", color="k", mfc="none", label="unsettled runs (apart)")
        ax.set_xlabel("certified 3D inaccessibility I (bracket midpoint; bar: bracket)")
        ax.set_ylabel(key.replace("_", " ") + (" (m)" if key == "height_change" else ""))
        ax.set_title(f"{key.replace('_', ' ')}: mean ± standard error over seeds, dots: runs", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / f"{key}.png")
        fig.savefig(paths[-1], dpi=130)
        plt.close(fig)
    return paths


# %% [markdown]
# ## The study
#
# Brackets, then shape by shape and seed by seed the runs, then the table, summary and plots.


# %%
def main() -> int:
    ap = argparse.ArgumentParser(description="3D settling study of non-convex rigid grains")
    ap.add_argument("--quick", action="store_true", help="2 shapes, 6 grains, 2 seeds")
    ap.add_argument("--grains", type=int, default=None, help="grains per run (default 200; quick 6)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per shape (default 3; quick 2)")
    ap.add_argument("--mesh-size", type=float, default=3.0e-4, help="mesh size h (m)")
    ap.add_argument("--part", choices=("all", "brackets", "runs", "report"), default="all",
                    help="brackets only, runs only, or the report from finished runs (default: all)")
    ap.add_argument("--shape", action="append", default=None,
                    help="only this shape (its label, e.g. dumbbell_neck0.6; repeatable; default: all)")
    args = ap.parse_args()
    grains = args.grains or (6 if args.quick else 200)
    seeds = args.seeds or (2 if args.quick else 3)
    if grains < 1 or seeds < 1 or not args.mesh_size > 0:
        raise ValueError(f"--grains = {grains}, --seeds = {seeds} must be >= 1 and --mesh-size = "
                         f"{args.mesh_size} > 0")
    width = 6e-3 if args.quick else CELL * math.ceil((grains / 6) ** (1 / 3) * 1.6)
    legs = T_END_QUICK if args.quick else T_END
    suffix = "_quick" if args.quick else ""
    shape_list = shapes(args.quick)
    if args.shape:
        unknown = set(args.shape) - {shape_label(f, p) for f, p in shape_list}
        if unknown:
            raise ValueError(f"--shape {sorted(unknown)}: not a shape of the study "
                             f"({', '.join(shape_label(f, p) for f, p in shape_list)})")
        shape_list = [(f, p) for f, p in shape_list if shape_label(f, p) in args.shape]
    OUT.mkdir(parents=True, exist_ok=True)
    if args.part in ("all", "brackets"):
        acc = brackets(shape_list, OUT / "brackets.json")
    if args.part == "brackets":
        return 0
    if args.part != "all":
        acc = json.loads((OUT / "brackets.json").read_text()) if (OUT / "brackets.json").exists() else {}
    runs, missing = [], []
    for family, params in shape_list:
        label = shape_label(family, params)
        for seed in range(1, seeds + 1):
            texts = [scene_toml(family, params, grains, seed, width, args.mesh_size, t, legs[0] / 5) for t in legs]
            folder = WORK / f"{label}_n{grains}" / f"seed{seed}"
            if args.part == "report" and _leg_done(folder / "out" / "summary.json", texts) is None:
                missing.append(f"{label} seed {seed}")
                continue
            runs.append({"shape": label, "family": family, "params": params, "seed": seed,
                         **run_one(folder, texts, run=args.part != "report")})
            print(json.dumps({k: runs[-1][k] for k in ("shape", "seed", "settled", "simulated_time", "seconds")}),
                  flush=True)
    (OUT / f"runs{suffix}.json").write_text(json.dumps(runs, indent=2))
    if args.part == "runs":
        return 0
    summary = summarize(runs, acc)
    (OUT / f"summary{suffix}.json").write_text(json.dumps(
        {"grains": grains, "seeds": seeds, "t_end": list(legs), "shapes": summary, "missing": missing}, indent=2))
    text = table(summary, grains, seeds, missing)
    (OUT / f"table{suffix}.md").write_text(text)
    if not args.quick:
        plot(summary, runs, OUT)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
