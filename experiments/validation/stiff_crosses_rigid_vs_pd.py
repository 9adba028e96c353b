# %% [markdown]
# # Settled packings of crosses: rigid and modal grains against peridynamic grains
#
# The rigid model is meant to replace the peridynamic one for grains that hardly deform, the modal
# one (rigid body + k elastic modes) for grains that deform elastically. Their bulk answer must then
# be the peridynamic one: here the height change of a settled packing (initial minus final maximum
# node height) of hooked crosses dropped in a box (the scene of `perifem.studies.stiff_crosses`, the
# rigid-against-PD benchmark's: 1 mm crosses, rho = 1200, g = 5000 m/s^2, restitution 0.5 and
# friction 0.5, each model with its damping calibrated to the restitution), over a few packing
# seeds, each run until the settle test of `perifem run` holds. A settled packing is chaotic in its
# initial state, so the models are not compared seed by seed but by their mean over the seeds
# against the seed-to-seed spread (sample standard deviation).
#
# The default is the stiff pile (6 crosses, K = 2 GPa; rigid, rigid at its step limit and PD):
#
#     .venv/bin/python experiments/validation/stiff_crosses_rigid_vs_pd.py [--seeds 1 2 3] [--h 2e-4]
#
# writes `experiments/results/rigid_vs_pd/{stiff_crosses.json,stiff_crosses.md,stiff_crosses.png}`
# (about 10 minutes on one core for three seeds: the peridynamic runs dominate). The softer,
# larger pile with modal grains of `experiments/results/modal_run/pile50.*`:
#
#     .venv/bin/python experiments/validation/stiff_crosses_rigid_vs_pd.py --grains 50 --K 2e7 \
#         --width 16e-3 --height 40e-3 --t-end 0.1 --models peridynamic rigid modal_k4 modal_k8 \
#         modal_k16 modal_k4_mu30 modal_k8_mu30 modal_k16_mu30 --out experiments/results/modal_run --name pile50
#
# Its impacts strain the grains far beyond the modes' linear range (`auto` takes peridynamics for
# it). The shallow pile of `shallow50.*` is within it (`auto` takes modal grains): 50 crosses at
# K = 1e9 Pa in an 80 x 9 mm box, undamped grains as above; `--internal-damping 1e4` gives every
# model's grains the material damping 1e4 1/s (`--name shallow50_damped`):
#
#     .venv/bin/python experiments/validation/stiff_crosses_rigid_vs_pd.py --grains 50 --K 1e9 \
#         --width 80e-3 --height 9e-3 --t-end 0.012 [--internal-damping 1e4] --models peridynamic rigid \
#         modal_k4 modal_k8 modal_k16 --out experiments/results/modal_run --name shallow50[_damped]


# %%
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from mpi4py import MPI

from perifem.io.provenance import code_version
from perifem.scene.load import load_scene
from perifem.solver.model_choice import choose_models
from perifem.solver.run import run_scene
from perifem.studies.statistics import mean_std
from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parents[1] / "results" / "rigid_vs_pd"


# %% [markdown]
# ## The runs
#
# Why the default grains count as stiff: the static strain at the bottom of the packing,
# rho g H / E, is ~1e-5, so the settled shapes differ from the rigid ones by ~1e-5 of their size
# (1e-8 m, 1e-4 of the mesh size); impacts strain them by v/c ~ 5e-3 while they last.
#
# The rigid model runs twice per seed: at its default step (0.5 of the contact stability limit)
# and at the limit itself (``time.safety_factor = 1``), which
# `experiments/results/rigid_vs_pd/dt_stability.json` shows to be stable too. Modal grains
# (`modal_k{k}`, `_mu{m}`: model.modes = k, model.mode_mass_scale = m, undamped modes like the
# undamped peridynamic bonds) get the rigid grains' contact damping.


# %%
#: name -> (kind, time.safety_factor, model.modes, model.mode_mass_scale)
RUNS = {"rigid": ("rigid", 0.5, 0, 1.0), "rigid_dt_limit": ("rigid", 1.0, 0, 1.0),
        "peridynamic": ("peridynamic", 0.5, 0, 1.0),
        **{f"modal_k{k}{'' if mu == 1 else f'_mu{mu}'}": ("modal", 0.5, k, float(mu)) for k in (4, 8, 16) for mu in (1, 30)}}


def settle_text(name: str, h: float, seed: int, args: argparse.Namespace) -> str:
    """Scene text of one settling run of model ``name`` (a key of RUNS)."""
    kind, safety, modes, mu = RUNS[name]
    # output (and the settle test) every 200 steps for rigid and modal grains; PD every 2000 steps
    # at K = 2 GPa, at the same simulated interval on softer grains (the PD step goes as 1/sqrt(K))
    every = 200 if kind != "peridynamic" else max(200, round(2000 * math.sqrt(args.K / 2.0e9)))
    text = scene_text(kind, h, args.grains, seed, args.width, args.height, args.t_end, args.tol, every, K=args.K,
                      modes=modes, mode_mass_scale=mu, internal_damping=args.internal_damping)
    return text.replace("[time]\n", f"[time]\nsafety_factor = {safety}\n")


def auto_choice(args: argparse.Namespace, work: Path) -> dict:
    """What ``[model] kind = "auto"`` takes for this pile, and why (its log line)."""
    path = work / "auto.toml"
    path.write_text(settle_text("rigid", args.h, args.seeds[0], args).replace('kind = "rigid"', 'kind = "auto"'))
    choice = choose_models(load_scene(path))
    return {"kind": choice.kinds[0], "reason": choice.reasons[0]}


def settle(name: str, h: float, seed: int, args: argparse.Namespace, work: Path) -> dict:
    """One settling run of model ``name`` (a key of RUNS); the bulk figures of its summary and its
    CPU time (s, this process)."""
    path = work / f"{name}_{seed}.toml"
    path.write_text(settle_text(name, h, seed, args))
    cpu = time.process_time()
    s = run_scene(load_scene(path), work / path.stem, quiet=True, max_steps=args.max_steps, comm=MPI.COMM_SELF)
    if s.get("interrupted"):  # stopped by a signal: no row (the next start runs it again)
        raise SystemExit(f"seed {seed} {name}: interrupted by {s['interrupted']}")
    keys = ("settled", "height_change", "height_change_p95", "packing_fraction", "simulated_time", "steps", "dt",
            "seconds")
    row = {k: s[k] for k in keys} | {"cpu_seconds": time.process_time() - cpu,
                                     "height_spread_end": height_spread(work / path.stem / "bulk.csv"),
                                     **energy_end(work / path.stem / "energy.csv")}
    print(f"seed {seed} {name}: settled {s['settled']} at t = {s['simulated_time']:.4g} s, "
          f"height change {s['height_change'] * 1e3:.4f} mm, {s['seconds']:.0f} s wall, "
          f"{row['cpu_seconds']:.0f} s CPU", flush=True)
    return row


def energy_end(energy_csv: Path) -> dict:
    """The pile's kinetic and elastic energy (J per m of thickness) at the end of a run
    (``energy.csv``): rigid grains', their translation and rotation; modal grains' with their
    modes'; peridynamic grains' with every node's motion and the bonds' (the vibration an
    impact leaves in undamped bonds stays there)."""
    data = np.genfromtxt(energy_csv, delimiter=",", names=True)
    return {"kinetic_end": float(np.atleast_1d(data["kinetic"])[-1]),
            "elastic_end": float(np.atleast_1d(data["elastic"])[-1])}


def height_spread(bulk_csv: Path, fraction: float = 0.25) -> float:
    """Range (m) of the pile's height (95th percentile of the node heights, which one grain rattling
    on top does not move) over the last ``fraction`` of a run's simulated time (``bulk.csv``): how
    still the pile's surface is at the end."""
    data = np.genfromtxt(bulk_csv, delimiter=",", names=True)
    t, top = np.atleast_1d(data["time"]), np.atleast_1d(data["height_p95"])
    last = top[t >= t[-1] * (1 - fraction)]
    return float(last.max() - last.min())


# %% [markdown]
# A peridynamic pile whose bonds are undamped keeps ringing: its grains' kinetic energy stays
# above the settle test's bound long after the pile stops moving (the 50 soft crosses: the
# pile's height stays within 0.04 mm from 0.02 s to the end, 0.079 s, while the largest grain
# energy swings between 2e-6 and 1e-4 J). So a run also counts as at rest when its height (95th
# percentile of the node heights) moved by less than half the mesh size over the last quarter of
# its simulated time (`height_spread_end`), and the models are compared over the runs settled or
# at rest.
#
# Each finished run is kept as a row file (`--rows`, default `OUT/NAME_rows/`) with its scene
# text, and reused while the text is the same; a run being made holds a claim file with its
# process id, so several processes started on the same command share the runs (one core each),
# and an interrupted comparison goes on where it stopped.


# %%
def cached_row(rows_dir: Path, name: str, seed: int, text: str) -> dict | None:
    """The finished row of ``(name, seed)`` made from ``text``, or None."""
    path = rows_dir / f"{name}_{seed}.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    return data["row"] if data.get("text") == text else None


def claim(rows_dir: Path, name: str, seed: int) -> bool:
    """Claim ``(name, seed)`` for this process; False while a live process holds it."""
    path = rows_dir / f"{name}_{seed}.claim"
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            os.kill(int(path.read_text() or 0), 0)
            return False
        except (ValueError, ProcessLookupError):  # the holder is gone: take it over
            path.write_text(str(os.getpid()))
            return True
    with os.fdopen(fd, "w") as f:
        f.write(str(os.getpid()))
    return True


# %% [markdown]
# ## The comparison
#
# Seed by seed (the outputs are rewritten after every run), then per model the mean and sample
# standard deviation of the settled runs' height changes; a model's mean counts as the
# peridynamic one when it differs from it by less than the larger of the two seed spreads.


# %%
def main() -> None:
    p = argparse.ArgumentParser(description="settled crosses: rigid and modal against peridynamic grains")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--h", type=float, default=2e-4, help="mesh size (m)")
    p.add_argument("--grains", type=int, default=6)
    p.add_argument("--K", type=float, default=2.0e9, help="bulk modulus (Pa)")
    p.add_argument("--width", type=float, default=8e-3)
    p.add_argument("--height", type=float, default=12e-3)
    p.add_argument("--t-end", type=float, default=0.02)
    p.add_argument("--tol", type=float, default=1e-7)
    p.add_argument("--internal-damping", type=float, default=0.0,
                   help="the grains' material damping rate (1/s; 0: undamped bonds and modes)")
    p.add_argument("--max-steps", type=int, default=1000000)
    p.add_argument("--models", nargs="+", choices=list(RUNS), default=["rigid", "rigid_dt_limit", "peridynamic"])
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--name", default="stiff_crosses", help="stem of the output files")
    p.add_argument("--rows", type=Path, default=None, help="folder of the finished runs (default OUT/NAME_rows)")
    args = p.parse_args()
    if "peridynamic" not in args.models:
        raise ValueError("--models must include peridynamic: the other models are compared with it")
    rows_dir = args.rows or args.out / f"{args.name}_rows"
    rows_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[int, dict]] = {name: {} for name in args.models}
    args.code = code_version()  # the code the runs use, recorded before the first one
    with tempfile.TemporaryDirectory() as tmp:
        args.auto = auto_choice(args, Path(tmp))
        print(f"auto: {args.auto['reason']}", flush=True)
        for name in args.models:  # model by model, in the given order (the spread of the first first)
            for seed in args.seeds:
                text = settle_text(name, args.h, seed, args)
                if cached_row(rows_dir, name, seed, text) is not None or not claim(rows_dir, name, seed):
                    continue
                row = settle(name, args.h, seed, args, Path(tmp)) | {"code": args.code}
                (rows_dir / f"{name}_{seed}.json").write_text(json.dumps({"text": text, "row": row}, indent=1))
                (rows_dir / f"{name}_{seed}.claim").unlink(missing_ok=True)
                collect(rows, rows_dir, args)
                write(rows, args)  # after every run
    collect(rows, rows_dir, args)
    write(rows, args)


def collect(rows: dict, rows_dir: Path, args: argparse.Namespace) -> None:
    """Fill ``rows`` with every finished run of the asked models and seeds (this process's or another's)."""
    for name in args.models:
        for seed in args.seeds:
            row = cached_row(rows_dir, name, seed, settle_text(name, args.h, seed, args))
            if row is not None:
                rows[name][seed] = row


def at_rest(row: dict, h: float) -> bool:
    """Settled, or its height still to half the mesh size ``h`` at the end (:func:`height_spread`)."""
    return bool(row["settled"]) or row.get("height_spread_end", math.inf) < 0.5 * h


def write(rows: dict, args: argparse.Namespace) -> None:
    """The JSON, MD table and PNG of the runs done so far (each model over the seeds it has run)."""
    done = {name: by_seed for name, by_seed in rows.items() if by_seed}
    if "peridynamic" not in done:
        return
    seeds = [s for s in args.seeds if any(s in r for r in done.values())]
    summary = {}
    for name, by_seed in done.items():
        ok = [r["height_change"] for r in by_seed.values() if at_rest(r, args.h)]
        summary[name] = {**dict(zip(("mean", "std"), mean_std(ok))), "at_rest": len(ok),
                         "settled": sum(bool(r["settled"]) for r in by_seed.values()), "runs": len(by_seed),
                         "seeds": list(by_seed), "seconds": sum(r["seconds"] for r in by_seed.values()),
                         "cpu_seconds": sum(r["cpu_seconds"] for r in by_seed.values())}
    pd = summary["peridynamic"]
    checks = {}
    for name in done:
        if name == "peridynamic":
            continue
        diff = summary[name]["mean"] - pd["mean"]
        spread = max(summary[name]["std"], pd["std"])
        checks[name] = {"mean_difference": diff, "difference_over_h": diff / args.h,
                        "seed_spread": spread, "within_spread": abs(diff) <= spread}
    result = {"code": args.code, "scene": {"grains": args.grains, "h": args.h, "container": [args.width, args.height], "K": args.K,
                        "seeds": seeds, "tol": args.tol, "t_end": args.t_end, "auto": args.auto,
                        "internal_damping": args.internal_damping},
              "runs": {n: {sd: r | {"at_rest": at_rest(r, args.h)} for sd, r in by.items()} for n, by in done.items()}, "summary": summary, "vs_pd": checks}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=2))
    lines = ["| seed | " + " | ".join(f"{n} height change (mm)" for n in done) + " |",
             "|---|" + "---|" * len(done)]
    for seed in seeds:
        cells = [("-" if seed not in done[n] else f"{done[n][seed]['height_change'] * 1e3:.4f}"
                  + ("" if done[n][seed]["settled"] else " (not settled" + (", at rest)" if at_rest(done[n][seed], args.h)
                                                                         else ")"))) for n in done]
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    lines.append("| mean +- std | " + " | ".join(f"{summary[n]['mean'] * 1e3:.4f} +- {summary[n]['std'] * 1e3:.4f}"
                                             for n in done) + " |")
    lines.append("| wall time (s, all seeds) | " + " | ".join(f"{summary[n]['seconds']:.0f}" for n in done) + " |")
    lines.append("| CPU time (s, all seeds) | " + " | ".join(f"{summary[n]['cpu_seconds']:.0f}" for n in done) + " |")
    lines.append("")
    for name, c in checks.items():
        lines.append(f"- {name} - peridynamic: {c['mean_difference'] * 1e3:+.4f} mm ({c['difference_over_h']:+.2f} h); "
                     f"seed spread {c['seed_spread'] * 1e3:.4f} mm: {'within' if c['within_spread'] else 'outside'}")
    (args.out / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    plot(done, seeds, args.out / f"{args.name}.png")
    print("\n".join(lines))


def plot(rows: dict, seeds: list[int], path: Path) -> None:
    """Height change per seed and model, with the means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for k, (name, by_seed) in enumerate(rows.items()):
        xs = [s + 0.6 * (k / max(len(rows) - 1, 1) - 0.5) for s in seeds]
        xs = [x for x, s in zip(xs, seeds) if s in by_seed]
        ys = [by_seed[s]["height_change"] * 1e3 for s in seeds if s in by_seed]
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
