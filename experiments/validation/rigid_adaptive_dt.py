# %% [markdown]
# # Adaptive rigid time step (`time.adaptive`): speed, settled height and the safety factor
#
# The pile of `rigid_dt_stability.py` (12 stiff hooked crosses, 1 mm, g = 5000 m/s^2, e = 0.5,
# friction 0.5, box 8 x 24 mm) settles with the fixed default step and with the adaptive step at
# several safety factors, over several packing seeds. Per run: steps, wall seconds (the machine
# may be loaded: compare the runs of one invocation only), simulated settle time, the settled
# height (largest node height) and the deepest penetration r/Rc. A factor is acceptable when
# every run settles, penetration stays above 0.5 Rc and the adaptive heights fall within the
# spread of the fixed-step heights over the seeds.
#
#     .venv/bin/python experiments/validation/rigid_adaptive_dt.py [--seeds 1 2 3] [--factors 0.35 0.5]
#     .venv/bin/python experiments/validation/rigid_adaptive_dt.py --factors 0.35 --surfaces 0.05 0.2
#
# writes `experiments/results/rigid_vs_pd/adaptive_dt.json`; the second form compares the mesh's
# boundary nodes with sampled contact surfaces (`contact.surface = "sampled"`) at the adaptive
# step and writes `adaptive_surface.json`.

# %%
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from perifem.studies.stiff_crosses import scene_text  # the rigid-vs-PD benchmark's grains

OUT = Path(__file__).resolve().parents[1] / "results" / "rigid_vs_pd" / "adaptive_dt.json"
KEYS = ("steps", "settled", "simulated_time", "height_max", "height_change", "packing_fraction",
        "deepest_penetration_ratio", "dt", "dt_min", "dt_mean", "dt_max")


def one(scene, factor: float | None, work: Path, tolerance: float | None = None) -> dict:
    """Run the pile with the fixed step (``factor`` None) or adaptive at ``factor``, on the mesh's
    boundary nodes or (``tolerance``) the sampled contact surface."""
    t = dataclasses.replace(scene.time, adaptive=factor is not None, adaptive_safety=factor or 0.5)
    c = dataclasses.replace(scene.contact, surface="mesh" if tolerance is None else "sampled",
                            surface_tolerance=tolerance or 0.1)
    start = time.perf_counter()
    try:
        s = run_scene(dataclasses.replace(scene, time=t, contact=c), work, quiet=True, comm=MPI.COMM_SELF)
    except ValueError as err:  # the non-finite guard
        return {"factor": factor, "surface_tolerance": tolerance, "status": f"blow-up: {err}"[:200]}
    row = {"factor": factor, "surface_tolerance": tolerance,
           "status": "settled" if s["settled"] else "not settled",
           "wall_seconds": time.perf_counter() - start, **{k: s.get(k) for k in KEYS}}
    print(json.dumps(row), flush=True)
    return row


# %% [markdown]
# ## Fixed step against the adaptive step at each safety factor, over the seeds

# %%
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--factors", type=float, nargs="+", default=[0.5, 0.7, 0.9])
    p.add_argument("--grains", type=int, default=12)
    p.add_argument("--surfaces", type=float, nargs="*", default=[],
                   help="instead: adaptive at the first factor on the mesh nodes and on sampled surfaces of these "
                        "tolerances (no fixed-step runs); writes adaptive_surface.json")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    if args.surfaces:
        surfaces(args)
        return
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            path = Path(tmp) / f"pile{seed}.toml"
            path.write_text(scene_text("rigid", 2e-4, args.grains, seed, 8e-3, 24e-3, 0.02, 1e-7, 200))
            scene = load_scene(path)
            for factor in [None, *args.factors]:
                runs.append({"seed": seed, **one(scene, factor, Path(tmp) / f"s{seed}_{factor}")})
    fixed = [r["height_max"] for r in runs if r["factor"] is None and "height_max" in r]
    result = {"scene": {"grains": args.grains, "h": 2e-4, "container": [8e-3, 24e-3]}, "runs": runs,
              "fixed_height_mean": statistics.mean(fixed), "fixed_height_range": [min(fixed), max(fixed)],
              "machine_note": "wall seconds from one invocation on a shared, loaded machine: compare ratios"}
    per = {}
    for f in args.factors:
        rows = [r for r in runs if r["factor"] == f]
        ok = [r for r in rows if r["status"] == "settled"]
        base = {r["seed"]: r for r in runs if r["factor"] is None}
        per[str(f)] = {
            "all_settled": len(ok) == len(rows),
            "height_mean": statistics.mean(r["height_max"] for r in ok) if ok else None,
            "min_penetration_ratio": min((r["deepest_penetration_ratio"] for r in ok), default=None),
            "steps_ratio_fixed_over_adaptive": [base[r["seed"]]["steps"] / r["steps"] for r in ok],
            "wall_ratio_fixed_over_adaptive": [base[r["seed"]]["wall_seconds"] / r["wall_seconds"] for r in ok]}
    result["factors"] = per
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(per, indent=1))


# %% [markdown]
# ## The mesh's boundary nodes against sampled contact surfaces, at the adaptive step

# %%
def surfaces(args: argparse.Namespace) -> None:
    """Settled heights on the mesh's boundary nodes and on sampled contact surfaces, over the seeds."""
    runs = []
    if args.out.exists():  # the mesh's boundary nodes at this factor: the runs of adaptive_dt.json
        runs = [{**r, "surface_tolerance": None} for r in json.loads(args.out.read_text())["runs"]
                if r["factor"] == args.factors[0] and r["seed"] in args.seeds]
    done = {r["seed"] for r in runs}
    out = args.out.with_name("adaptive_surface.json")
    if out.exists():  # earlier sampled runs of other tolerances
        runs += [r for r in json.loads(out.read_text())["runs"]
                 if r["surface_tolerance"] is not None and r["surface_tolerance"] not in args.surfaces]
    tolerances = sorted({r["surface_tolerance"] for r in runs if r["surface_tolerance"] is not None}
                        | set(args.surfaces))
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            path = Path(tmp) / f"pile{seed}.toml"
            path.write_text(scene_text("rigid", 2e-4, args.grains, seed, 8e-3, 24e-3, 0.02, 1e-7, 200))
            scene = load_scene(path)
            for tol in ([] if seed in done else [None]) + list(args.surfaces):
                runs.append({"seed": seed, **one(scene, args.factors[0], Path(tmp) / f"s{seed}_{tol}", tol)})
    per = {}
    for tol in [None, *tolerances]:
        rows = [r for r in runs if r["surface_tolerance"] == tol and r["status"] == "settled"]
        per["mesh" if tol is None else f"sampled {tol:g}"] = {
            "settled": len(rows), "height_mean": statistics.mean(r["height_max"] for r in rows) if rows else None,
            "height_range": [min(r["height_max"] for r in rows), max(r["height_max"] for r in rows)] if rows else None,
            "steps_mean": statistics.mean(r["steps"] for r in rows) if rows else None}
    out.write_text(json.dumps({"safety": args.factors[0], "runs": runs, "surfaces": per,
                               "note": "mesh rows from adaptive_dt.json (same code and factor)"}, indent=2))
    print(json.dumps(per, indent=1))


# %%
if __name__ == "__main__":
    main()
