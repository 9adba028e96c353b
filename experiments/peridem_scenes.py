# %% [markdown]
# # PeriDEM's example scenes in perifem and in PeriDEM
#
# **Question.** Researchers who use PeriDEM bring their decks unchanged: `perifem import-peridem`
# converts a deck (YAML, Gmsh MSH 2.2 meshes, placement CSV) into a scene file and perifem runs it
# with PeriDEM's physics (`docs/peridem.md`). Does perifem then produce PeriDEM's results, output
# time by output time?
#
#     .venv/bin/python experiments/peridem_scenes.py [--peridem PATH] [--quick]
#
# With `--peridem PATH` (PeriDEM's executable or build folder, built by you from PeriDEM's
# source) PeriDEM runs the decks too, one thread, and its figures of a full run are written to
# `experiments/results/peridem_parity/peridem_<commit>_<scene>.csv` (`--commit` names the build).
# Without it the figures recorded there are used. Results: `summary.json`, `summary.md` and one
# PNG per scene in the same folder. The comparison itself is `perifem.studies.peridem_parity`.

# %%
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from perifem.studies import peridem_parity as pp  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "peridem_parity"
COMMIT = "0c16b1e"  # PeriDEM commit of the recorded figures
QUICK = {"twop_circ": 40000, "compression_large_set": 1000, "twop_circ_3D": 16000, "twop_circ_3D_full": 16000,
         "sphere_wall_impact": 10000}
#: PeriDEM's 3D deck stored with perifem (its meshes are made again from the .geo files).
STORED = ROOT / "experiments" / "scenes" / "peridem"


def decks_dir() -> Path:
    """PeriDEM's decks beside the repository, or ``$PERIFEM_PERIDEM_DECKS``."""
    env = os.environ.get("PERIFEM_PERIDEM_DECKS")
    return Path(env) if env else ROOT.parent / "shared" / "peer-scenes" / "peridem"


def deck_folder(name: str) -> Path:
    """The folder of deck ``name``: stored with perifem, else among PeriDEM's decks."""
    return STORED / name if (STORED / name).is_dir() else decks_dir() / name


# %% [markdown]
# ## The scenes and their targets
#
# * `twop_circ`: a disk falls on a fixed disk, bounces and comes to rest on it (200,000 steps).
#   Observed: the upper disk's volume-weighted centre, its vertical velocity and bounces. Targets:
#   first-bounce restitution within 2 % of PeriDEM's, resting height within 0.02 mm, sideways
#   position within 0.01 mm of PeriDEM's, centre height within 0.05 mm at every output.
# * `compression_large_set`: 350 grains of four shapes fall into a container, a plate comes down
#   on them (10,000 steps). Observed: kinetic energy of the grains, packing height (highest grain
#   node), the largest bond stretch over the critical one (PeriDEM's `Damage_Z`) and the force on
#   the top plate (recomputed from the node positions with PeriDEM's contact law: PeriDEM computes
#   no force on a wall whose dofs are all fixed). Target: each within 2 % of PeriDEM's at every
#   output.
# * `sphere_wall_impact`: a stiff sphere falls at 2 m/s onto a soft beam whose nodes in two boxes
#   are held (PeriDEM's `Displacement_BC` regions); its first 20,000 of 100,000 steps (0.16 ms, the
#   approach and the impact). Observed: the sphere as in `twop_circ` and the beam's centre height
#   and lowest node; targets: centre height within 0.05 mm, sideways position within 0.01 mm, the
#   beam's lowest node within 0.01 mm at every output (the restitution once both spheres bounce).
# * `twop_circ_3D`: the same in 3D, a sphere falls on a fixed sphere, without contact damping
#   (`Damping_On: false`); its first 20,000 of 200,000 steps (6 ms: the fall, the first bounce and
#   the flight after it; PeriDEM needs one to two hours of one core for the whole deck). Observed
#   and targets as for `twop_circ`, the sideways drift in the horizontal plane (x, z); there is
#   no resting height to compare (without contact damping the sphere bounces on).
# * `twop_circ_3D_full`: the same deck as shipped, 200,000 steps (60 ms), output every 1000 steps:
#   the later bounces, where a difference in the contact or the integration would put the two
#   codes out of phase. Targets: as `twop_circ_3D` at every output (the restitution of the first
#   bounce from the coarser output). PeriDEM's run for it (about an hour of one core) can be made
#   beforehand and read with `--peridem-output` (its output folders, e.g. a run and its restart).

# %%
def plot_twop(p: pp.Rows, q: pp.Rows, path: Path, name: str = "twop_circ") -> None:
    """Centre height and vertical velocity of the upper disk (sphere) in both codes."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for rows, label, style in ((q, "PeriDEM", "k-"), (p, "perifem", "C1--")):
        a1.plot(rows["time"] * 1e3, rows["y"] * 1e3, style, label=label)
        a2.plot(rows["time"] * 1e3, rows["vy"], style, label=label)
    a1.set_ylabel("upper centre height (mm)")
    a2.set_ylabel("v_y (m/s)")
    a2.set_xlabel("time (ms)")
    a1.legend(fontsize=8)
    fig.suptitle(f"{name}: the same deck in PeriDEM and perifem", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_impact(p: pp.Rows, q: pp.Rows, path: Path) -> None:
    """Sphere centre height, its vertical velocity and the beam's lowest node in both codes."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    labels = {"y": "sphere centre height (mm)", "vy": "sphere v_y (m/s)", "beam_y_min": "beam's lowest node (mm)"}
    for ax, (k, label) in zip(axes, labels.items()):
        for rows, name, style in ((q, "PeriDEM", "k-"), (p, "perifem", "C1--")):
            ax.plot(rows["time"] * 1e6, rows[k] * (1.0 if k == "vy" else 1e3), style, label=name)
        ax.set_ylabel(label, fontsize=8)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (us)")
    fig.suptitle("sphere_wall_impact: the same deck in PeriDEM and perifem", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_compression(p: pp.Rows, q: pp.Rows, ensemble: list[pp.Rows], path: Path) -> None:
    """The five observables of compression_large_set in both codes, with perifem's perturbed runs
    (thin grey lines)."""
    fig, axes = plt.subplots(5, 1, figsize=(7, 11), sharex=True)
    labels = {"kinetic": "kinetic energy (J/m)", "height": "packing height (m)", "damage_z": "max |s| / s0",
              "damage_mean": "mean |s| / s0 (nodes)", "plate_fy": "top-plate reaction (N/m)"}
    for ax, (k, label) in zip(axes, labels.items()):
        for e in ensemble:
            ax.plot(e["time"] * 1e3, e[k], "-", color="0.7", lw=0.7)
        for rows, name, style in ((q, "PeriDEM", "k-"), (p, "perifem", "C1--")):
            ax.plot(rows["time"] * 1e3, rows[k], style, label=name)
        ax.set_ylabel(label, fontsize=8)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (ms)")
    fig.suptitle("compression_large_set: the same deck in PeriDEM and perifem", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# %% [markdown]
# ## One scene
#
# The deck is imported, PeriDEM's figures are read (or PeriDEM runs), perifem runs the scene
# serially and both are reduced by the same functions, then compared output by output.

# %%
def scene(name: str, binary: Path | None, commit: str, steps: int, folder: Path, noise: float,
          noise_runs: int, outputs: list[Path] = ()) -> dict:
    """Run and compare one scene for ``steps`` steps; the comparison as a dict. With ``noise``
    (m), compression_large_set runs ``noise_runs`` more times from positions perturbed by that
    much (seeds 1, 2, ...): the spread of perifem's own runs (``pp.compare_compression``).
    ``outputs``: PeriDEM's output folders of its full run made beforehand (recorded, then compared)."""
    plan = pp.PLAN[name]
    deck = deck_folder(plan.deck or name)
    twop, impact = name.startswith("twop_circ"), name == "sphere_wall_impact"
    conv = pp.convert(deck, folder)
    reduce = pp.twop_rows if twop else pp.impact_rows if impact else (lambda s: pp.compression_rows(conv, s))
    states, seconds, nodes = pp.perifem_states(conv, plan.every, steps)
    p = reduce(states)
    ensemble = [reduce(pp.perifem_states(conv, plan.every, steps, noise, seed)[0])
                for seed in range(1, noise_runs + 1)] if noise > 0 and name == "compression_large_set" else []
    q, peridem_seconds = pp.peridem_rows(name, deck, binary, commit, steps, folder, reduce, RESULTS, outputs)
    if twop:
        c = pp.compare_twop(p, q)
        c["targets"] = pp.twop_targets(c, steps == plan.steps and name == "twop_circ")
        plot_twop(p, q, RESULTS / f"{name}.png", name)
    elif impact:
        c = pp.compare_impact(p, q)
        c["targets"] = pp.impact_targets(c)
        plot_impact(p, q, RESULTS / f"{name}.png")
    else:
        c = pp.compare_compression(p, q, ensemble)
        c["noise_m"] = noise
        plot_compression(p, q, ensemble, RESULTS / f"{name}.png")
    c.update({"steps": steps, "nodes": nodes, "perifem_step_seconds": seconds,
              "peridem": "run here" if binary is not None else
              f"recorded ({pp.recorded_csv(RESULTS, name, commit).name})" + (" from its outputs" if outputs else "")})
    if peridem_seconds is not None:
        c["peridem_seconds_whole_run"] = peridem_seconds
    return c


# %% [markdown]
# ## Report
#
# The summary as Markdown: per scene, each target with both codes' values.

# %%
def markdown(summary: dict) -> str:
    """The comparison as a short Markdown report."""
    lines = ["# perifem against PeriDEM on PeriDEM's decks (experiments/peridem_scenes.py)", ""]
    for name in ("twop_circ", "twop_circ_3D", "twop_circ_3D_full"):
        if name not in summary:
            continue
        c = summary[name]
        e = c["restitution_first"]
        lines += [f"## {name} ({c['steps']} steps, {c['outputs']} outputs; PeriDEM {c['peridem']})", "",
                  "| measure | perifem | PeriDEM | target | met |", "|---|---|---|---|---|",
                  f"| first-bounce restitution | {e['perifem']:.4f} | {e['peridem']:.4f} | within 2 % "
                  f"({100 * e['relative_difference']:.2g} %) | {c['targets']['restitution_within_2_percent']} |",
                  f"| final centre height (mm) | {c['final_height_mm']['perifem']:.4f} | "
                  f"{c['final_height_mm']['peridem']:.4f} | within 0.02 mm | "
                  f"{c['targets'].get('rest_height_within_0.02_mm', 'n/a (prefix)')} |",
                  f"| sideways drift (mm) | {c['drift_mm']['perifem']:.4f} | {c['drift_mm']['peridem']:.4f} | "
                  f"differs by < 0.01 mm ({c['drift_max_difference_mm']:.2g}) | "
                  f"{c['targets']['drift_matches_peridem_within_0.01_mm']} |",
                  f"| centre height, largest difference (mm) | {c['height_max_difference_mm']:.2g} | | < 0.05 mm | "
                  f"{c['targets']['height_within_0.05_mm_every_output']} |", ""]
    if "sphere_wall_impact" in summary:
        c = summary["sphere_wall_impact"]
        t = c["targets"]
        e = c["restitution_first"]
        lines += [f"## sphere_wall_impact ({c['steps']} steps, {c['outputs']} outputs to t = {c['time_end']:.4g} s; "
                  f"PeriDEM {c['peridem']})", "",
                  "| measure | perifem | PeriDEM | target | met |", "|---|---|---|---|---|",
                  f"| first-bounce restitution | {e['perifem']:.4f} | {e['peridem']:.4f} | within 2 % | "
                  f"{t.get('restitution_within_2_percent', 'n/a (no bounce)')} |",
                  f"| sphere centre height at the end (mm) | {c['final_height_mm']['perifem']:.4f} | "
                  f"{c['final_height_mm']['peridem']:.4f} | | |",
                  f"| sphere centre height, largest difference (mm) | {c['height_max_difference_mm']:.2g} | | < 0.05 mm | "
                  f"{t['height_within_0.05_mm_every_output']} |",
                  f"| sideways drift (mm) | {c['drift_mm']['perifem']:.4f} | {c['drift_mm']['peridem']:.4f} | "
                  f"differs by < 0.01 mm ({c['drift_max_difference_mm']:.2g}) | "
                  f"{t['drift_matches_peridem_within_0.01_mm']} |",
                  f"| beam's lowest node at the end (mm) | {c['beam_y_min_final_mm']['perifem']:.4f} | "
                  f"{c['beam_y_min_final_mm']['peridem']:.4f} | within 0.01 mm "
                  f"({c['beam_y_min_max_difference_mm']:.2g}) | {t['beam_lowest_node_within_0.01_mm_every_output']} |",
                  ""]
    if "compression_large_set" in summary:
        c = summary["compression_large_set"]
        lines += [f"## compression_large_set ({c['steps']} steps, {c['outputs']} outputs to t = {c['time_end']:.4g} s; "
                  f"PeriDEM {c['peridem']})", "",
                  "| measure | perifem (end) | PeriDEM (end) | largest relative difference | within 2 % |",
                  "|---|---|---|---|---|"]
        runs = c.get("ensemble_runs", 0)
        if runs:
            lines[-2] += (f" perifem against itself, {runs} runs from positions moved by {c['noise_m']:.3g} m "
                          "(largest relative difference) | PeriDEM within 2 % or the 99 % prediction interval of "
                          "perifem's runs at every output (outputs outside) |")
            lines[-1] += "---|---|"
        for k in pp.COMPRESSION_KEYS:
            lines.append(f"| {k} | {c[k]['perifem_final']:.6g} | {c[k]['peridem_final']:.6g} | "
                         f"{c[k]['max_relative_difference']:.3g} | {c['targets'][f'{k}_within_2_percent']} |"
                         + (f" {c[k]['spread_max_relative_difference']:.3g} | "
                            f"{c['targets'][f'{k}_within_2_percent_or_spread']} ({c[k]['outputs_outside']}) |"
                            if runs else ""))
    return "\n".join(lines) + "\n"


# %% [markdown]
# ## What it finds (PeriDEM 0c16b1e, one thread; `summary.md`)
#
# * `twop_circ` meets all four targets: restitution 0.8746 against 0.8759, resting centre
#   3.118 mm against 3.109 mm, centre heights within 0.0097 mm, sideways positions within
#   0.0059 mm of PeriDEM's.
# * `compression_large_set`: the node positions are PeriDEM's (to its single-precision output)
#   until the first impacts on the floor; kinetic energy within 0.36 % and packing height within
#   5e-8 at every output of the 10,000 steps; the top plate reaches no grain in either code. The
#   largest bond stretch (`damage_z`) differs by up to 33 % and its mean over the nodes
#   (`damage_mean`) by up to 5.5 %, but five perifem runs started from positions moved by 1e-12 m
#   differ from the unperturbed one by up to 45 % and 5.9 %: once grains hit each other the pile is
#   chaotic, and a 2 % bound at every output is out of reach of a code that is not PeriDEM bit for
#   bit. PeriDEM's values lie inside the 99 % prediction interval of perifem's six runs at every
#   output, for every observable.
# * `twop_circ_3D` (its first 20,000 steps, recorded) meets the three targets of a prefix with
#   PeriDEM's own numbers: first-bounce restitution 0.99759 in both (relative difference 3.4e-9),
#   centre heights within 1.1e-11 m and sideways (x, z) positions within 2.8e-12 m of PeriDEM's at
#   every output (PeriDEM writes positions in single precision); both spheres drift 0.0040 mm
#   sideways in the bounce. Without contact damping the sphere loses only 0.24 % of its speed.
# * `sphere_wall_impact` (its first 20,000 of 100,000 steps, 0.16 ms, recorded) meets its targets:
#   the sphere's centre is PeriDEM's within 3.6e-12 m over the whole prefix and the beam's lowest
#   node within 1.5e-9 m. From 148 us nodes inside the beam come within the contact radius of the
#   pressing sphere: with contact among surface nodes only (perifem's default) the codes part
#   there by 2e-8 m; the imported scene's `contact.surface = "all_nodes"` is PeriDEM's all-node
#   contact search.
# * The velocity Verlet that perifem used before (positions half a kick behind PeriDEM's
#   symplectic Euler) put the largest stretch 13.5 % off within 5,000 steps; with PeriDEM's
#   scheme (`time.scheme = "central_difference"`) it is 4.1 % there.

# %% [markdown]
# ## Run
#
# Scenes not run now keep their entry of the previous summary.

# %%
def main(argv: list[str] | None = None) -> int:
    """Command line: run the chosen scenes and write the summary."""
    parser = argparse.ArgumentParser(description="perifem and PeriDEM on PeriDEM's decks")
    parser.add_argument("--peridem", type=Path, help="PeriDEM executable or build folder (runs PeriDEM too)")
    parser.add_argument("--commit", default=COMMIT, help="PeriDEM commit of that build (names the CSVs)")
    parser.add_argument("--quick", action="store_true", help="the first 40,000 and 1,000 steps only")
    parser.add_argument("--scenes", nargs="+", default=list(pp.PLAN), choices=list(pp.PLAN))
    parser.add_argument("--noise", type=float, default=1e-12,
                        help="start displacement (m) of compression_large_set's perturbed runs (0: none)")
    parser.add_argument("--noise-runs", type=int, default=5,
                        help="number of compression_large_set's perturbed runs (seeds 1, 2, ...)")
    parser.add_argument("--peridem-output", type=Path, nargs="+", default=[],
                        help="PeriDEM's output folders of the one scene's full run made beforehand (a run, then "
                             "its restarts): its figures are recorded from them")
    args = parser.parse_args(argv)
    if args.peridem_output and (len(args.scenes) != 1 or args.quick or args.peridem):
        parser.error("--peridem-output reads the full run of one scene: give one --scenes, without --quick or --peridem")
    RESULTS.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    previous = RESULTS / f"summary{suffix}.json"
    summary = json.loads(previous.read_text()) if previous.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            steps = QUICK[name] if args.quick else pp.PLAN[name].steps
            summary[name] = scene(name, args.peridem, args.commit, steps, Path(tmp), args.noise, args.noise_runs,
                                  args.peridem_output)
            print(name, json.dumps(summary[name]["targets"]), flush=True)
    (RESULTS / f"summary{suffix}.json").write_text(json.dumps(summary, indent=2) + "\n")
    (RESULTS / f"summary{suffix}.md").write_text(markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
