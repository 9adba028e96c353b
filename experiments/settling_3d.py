# %% [markdown]
# # Settling of non-convex 3D grains: height change, solid fraction, coordination, entanglement
#
# The 3D counterpart of `experiments/settling_study.py`: N identical rigid grains on a jittered
# face-centred cubic lattice (orientations uniform on SO(3)) in a box settle under gravity; then
# the free-standing column test keeps only the floor. Per run, from `summary.json`: height change
# (initial - settled maximum node height), solid fraction in the measurement region with its
# standard error, coordination number (with and without rattlers), entangled pairs per grain (the
# paper's Definition 3 with 3D convex hulls) and the column height kept (`column_height_ratio`).
#
# Run from the repository root:
#
#     .venv/bin/python experiments/settling_3d.py --quick      # 2 shapes, 6 grains, 2 seeds (minutes)
#     .venv/bin/python experiments/settling_3d.py              # all shapes, 200 grains, 3 seeds (hours)
#
# Outputs: `experiments/results/settling_3d/` (`runs.json`, `table.md`: mean +- sample standard
# deviation over the seeds); simulation folders under `results/settling_3d/` (ignored by git).
# The certified 3D inaccessibility of each shape is not computed here.


# %%
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from perifem.studies.statistics import mean_std

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results" / "settling_3d"
WORK = ROOT / "results" / "settling_3d"
DEG = math.pi / 180
CELL = 2.9e-3  # lattice cell of a 1 mm grain (outer radius <= 1.25 mm, with the gap), m
MEASURES = ("height_change", "solid_fraction", "solid_fraction_error", "coordination_number",
            "coordination_number_no_rattlers", "entangled_pairs_per_grain", "column_height_ratio")


# %% [markdown]
# ## Shapes
#
# Size 1 mm: sphere pacmen with mouth 30, 60, 90, 120 deg; branched cubes and branched spheres with
# branch length 0.8 and 1.0 (cap angle 25 deg); dumbbells with neck 0.6 and 1.0.


# %%
def shapes(quick: bool) -> list[tuple[str, dict]]:
    """(family, params) of the study (quick: one pacman, one branched cube)."""
    if quick:
        return [("sphere_pacman", {"mouth": 90 * DEG}), ("branched_cube", {"length": 1.0})]
    return ([("sphere_pacman", {"mouth": m * DEG}) for m in (30, 60, 90, 120)]
            + [(f, {"length": L}) for f in ("branched_cube", "branched_sphere") for L in (0.8, 1.0)]
            + [("dumbbell", {"neck": n}) for n in (0.6, 1.0)])


# %% [markdown]
# ## Scene
#
# A face-centred cubic lattice in a box (`[[walls]] kind = "box"`), rigid grains (E = 1e7 Pa,
# 1200 kg/m^3), restitution 0.5, friction 0.5, a settle stop, and the scene's column test
# (`[column]`) for a fifth of the run's time cap. Quick runs stop at t = 0.04 s (full: 0.3 s or
# settled). Each run's folder keeps its scene; a folder holding the same scene text and its
# summary is reused.


# %%
def scene_toml(family: str, params: dict, grains: int, seed: int, width: float, h: float, t_end: float) -> str:
    """A settling scene: lattice in a box of side ``width`` (m), rigid grains, settle stop, column test."""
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
duration = {t_end / 5!r}
[output]
every = 500
xdmf = false
"""


def run_one(folder: Path, text: str) -> dict:
    """Run (or reuse) one scene with its column test (``run_scene`` runs ``[column]``); the measures
    of its summary."""
    folder.mkdir(parents=True, exist_ok=True)
    summary_path = folder / "out" / "summary.json"
    scene_path = folder / "scene.toml"
    if not (summary_path.exists() and scene_path.exists() and scene_path.read_text() == text):
        scene_path.write_text(text)
        run_scene(load_scene(scene_path), folder / "out", quiet=True, comm=MPI.COMM_SELF)
    s = json.loads(summary_path.read_text())
    s["entangled_pairs_per_grain"] = s["hull_overlap_pairs"] / s["grains"]
    return {k: s.get(k) for k in MEASURES + ("settled", "simulated_time", "seconds", "grains")}


# %% [markdown]
# ## The study
#
# Shape by shape, seed by seed; then one table row per shape, mean +- sample standard deviation
# over the seeds.


# %%
def table(runs: list[dict], grains: int, seeds: int) -> str:
    """The Markdown table of the runs, one row per shape."""
    lines = ["| shape | " + " | ".join(MEASURES) + " |", "|---" * (len(MEASURES) + 1) + "|"]
    for label in dict.fromkeys(r["shape"] for r in runs):
        mine = [r for r in runs if r["shape"] == label]
        cells = []
        for key in MEASURES:
            values = [r[key] for r in mine if r[key] is not None]
            mean, std = mean_std(values)
            cells.append(f"{mean:.4g} +- {std:.2g}" if len(values) > 1 else (f"{mean:.4g}" if values else "-"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return (f"{grains} grains per run, {seeds} seeds, mean +- sample standard deviation over the seeds\n\n"
            + "\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description="3D settling study of non-convex rigid grains")
    ap.add_argument("--quick", action="store_true", help="2 shapes, 6 grains, 2 seeds")
    ap.add_argument("--grains", type=int, default=None, help="grains per run (default 200; quick 6)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per shape (default 3; quick 2)")
    ap.add_argument("--mesh-size", type=float, default=3.0e-4, help="mesh size h (m)")
    args = ap.parse_args()
    grains = args.grains or (6 if args.quick else 200)
    seeds = args.seeds or (2 if args.quick else 3)
    width = 6e-3 if args.quick else CELL * math.ceil((grains / 6) ** (1 / 3) * 1.6)
    t_end = 0.04 if args.quick else 0.3
    runs = []
    for family, params in shapes(args.quick):
        label = family + "_" + "_".join(f"{k}{v:.4g}" for k, v in params.items())
        for seed in range(1, seeds + 1):
            text = scene_toml(family, params, grains, seed, width, args.mesh_size, t_end)
            runs.append({"shape": label, "seed": seed, **run_one(WORK / f"{label}_n{grains}" / f"seed{seed}", text)})
            print(json.dumps(runs[-1]), flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / ("runs_quick.json" if args.quick else "runs.json")).write_text(json.dumps(runs, indent=2))
    text = table(runs, grains, seeds)
    (OUT / ("table_quick.md" if args.quick else "table.md")).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
