# %% [markdown]
# # Settled packings of stiff crosses: rigid grains against peridynamic grains
#
# The rigid model is meant to replace the peridynamic one for grains that hardly deform. Its bulk
# answer must then be the peridynamic one: here the height change of a settled packing (initial
# minus final maximum node height) of a few stiff hooked crosses dropped in a box (the scene of
# `perifem.studies.stiff_crosses`, the rigid-against-PD benchmark's: 1 mm crosses, K = 2 GPa,
# rho = 1200, g = 5000 m/s^2, restitution 0.5 and friction 0.5, each model with its damping
# calibrated to the restitution), over a few packing seeds, each run until the settle test of `perifem run` holds. A settled
# packing is chaotic in its initial state, so the two models are not compared seed by seed but by
# their mean over the seeds against the seed-to-seed spread (sample standard deviation).
#
#     .venv/bin/python experiments/validation/stiff_crosses_rigid_vs_pd.py [--seeds 1 2 3] [--h 2e-4]
#
# writes `experiments/results/rigid_vs_pd/{stiff_crosses.json,stiff_crosses.md,stiff_crosses.png}`
# (about 10 minutes on one core for three seeds: the peridynamic runs dominate).


# %%
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from perifem.studies.statistics import mean_std
from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parents[1] / "results" / "rigid_vs_pd"


# %% [markdown]
# ## The runs
#
# Why these grains count as stiff: the static strain at the bottom of the packing,
# rho g H / E, is ~1e-5, so the settled shapes differ from the rigid ones by ~1e-5 of their size
# (1e-8 m, 1e-4 of the mesh size); impacts strain them by v/c ~ 5e-3 while they last.
#
# The rigid model runs twice per seed: at its default step (0.5 of the contact stability limit)
# and at the limit itself (``time.safety_factor = 1``), which
# `experiments/results/rigid_vs_pd/dt_stability.json` shows to be stable too.


# %%
RUNS = (("rigid", "rigid", 0.5), ("rigid_dt_limit", "rigid", 1.0), ("peridynamic", "peridynamic", 0.5))


def settle(kind: str, safety: float, h: float, seed: int, args: argparse.Namespace, work: Path) -> dict:
    """One settling run; the bulk figures of its summary."""
    text = scene_text(kind, h, args.grains, seed, args.width, args.height, args.t_end, args.tol,
                      200 if kind == "rigid" else 2000)
    path = work / f"{kind}_{safety:g}_{seed}.toml"
    path.write_text(text.replace("[time]\n", f"[time]\nsafety_factor = {safety}\n"))
    s = run_scene(load_scene(path), work / path.stem, quiet=True, max_steps=args.max_steps, comm=MPI.COMM_SELF)
    keys = ("settled", "height_change", "height_change_p95", "packing_fraction", "simulated_time", "steps", "dt",
            "seconds")
    row = {k: s[k] for k in keys}
    print(f"seed {seed} {kind} (safety {safety:g}): settled {s['settled']} at t = {s['simulated_time']:.4g} s, "
          f"height change {s['height_change'] * 1e3:.4f} mm, {s['seconds']:.0f} s", flush=True)
    return row


# %% [markdown]
# ## The comparison
#
# Seed by seed (the outputs are rewritten after every seed), then per model the mean and sample
# standard deviation of the settled runs' height changes; the rigid means count as the
# peridynamic one when they differ from it by less than the larger seed spread.


# %%
def main() -> None:
    p = argparse.ArgumentParser(description="settled stiff crosses: rigid against peridynamic grains")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--h", type=float, default=2e-4, help="mesh size (m)")
    p.add_argument("--grains", type=int, default=6)
    p.add_argument("--width", type=float, default=8e-3)
    p.add_argument("--height", type=float, default=12e-3)
    p.add_argument("--t-end", type=float, default=0.02)
    p.add_argument("--tol", type=float, default=1e-7)
    p.add_argument("--max-steps", type=int, default=1000000)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    rows: dict[str, dict[int, dict]] = {name: {} for name, _, _ in RUNS}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for name, kind, safety in RUNS:
                rows[name][seed] = settle(kind, safety, args.h, seed, args, Path(tmp))
            write(rows, [s for s in args.seeds if s in rows["peridynamic"]], args)  # after every seed


def write(rows: dict, seeds: list[int], args: argparse.Namespace) -> None:
    """The JSON, MD table and PNG of the seeds done so far."""
    summary = {}
    for name in rows:
        ok = [r["height_change"] for r in rows[name].values() if r["settled"]]
        summary[name] = {**dict(zip(("mean", "std"), mean_std(ok))), "settled": len(ok), "runs": len(rows[name]),
                         "seconds": sum(r["seconds"] for r in rows[name].values())}
    spread = max(summary["rigid"]["std"], summary["peridynamic"]["std"])
    checks = {}
    for name in ("rigid", "rigid_dt_limit"):
        diff = summary[name]["mean"] - summary["peridynamic"]["mean"]
        checks[name] = {"mean_difference": diff, "difference_over_h": diff / args.h,
                        "seed_spread": spread, "within_spread": abs(diff) <= spread}
    result = {"scene": {"grains": args.grains, "h": args.h, "container": [args.width, args.height], "K": 2.0e9,
                        "seeds": seeds, "tol": args.tol},
              "runs": rows, "summary": summary, "rigid_vs_pd": checks}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stiff_crosses.json").write_text(json.dumps(result, indent=2))
    lines = ["| seed | " + " | ".join(f"{n} height change (mm)" for n in rows) + " |",
             "|---|" + "---|" * len(rows)]
    for seed in seeds:
        cells = [f"{rows[n][seed]['height_change'] * 1e3:.4f}" + ("" if rows[n][seed]["settled"] else " (not settled)")
                 for n in rows]
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    lines.append("| mean +- std | " + " | ".join(f"{summary[n]['mean'] * 1e3:.4f} +- {summary[n]['std'] * 1e3:.4f}"
                                             for n in rows) + " |")
    lines.append("| wall time (s, all seeds) | " + " | ".join(f"{summary[n]['seconds']:.0f}" for n in rows) + " |")
    lines.append("")
    for name, c in checks.items():
        lines.append(f"- {name} - peridynamic: {c['mean_difference'] * 1e3:+.4f} mm ({c['difference_over_h']:+.2f} h); "
                     f"seed spread {c['seed_spread'] * 1e3:.4f} mm: {'within' if c['within_spread'] else 'outside'}")
    (args.out / "stiff_crosses.md").write_text("\n".join(lines) + "\n")
    plot(rows, seeds, args.out / "stiff_crosses.png")
    print("\n".join(lines))


def plot(rows: dict, seeds: list[int], path: Path) -> None:
    """Height change per seed and model, with the means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for k, (name, by_seed) in enumerate(rows.items()):
        xs = [s + 0.15 * (k - 1) for s in seeds]
        ys = [by_seed[s]["height_change"] * 1e3 for s in seeds]
        ax.plot(xs, ys, "o", label=name)
        ax.axhline(statistics.fmean(ys), color=f"C{k}", lw=0.8, ls="--")
    ax.set_xlabel("packing seed")
    ax.set_ylabel("height change (mm)")
    ax.set_xticks(seeds)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
