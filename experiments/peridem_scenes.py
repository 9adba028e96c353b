# # PeriDEM's example scenes, run by perifem and compared with PeriDEM's own runs
#
# Researchers who use PeriDEM bring their inputs unchanged: `perifem import-peridem` converts the
# deck (YAML, Gmsh MSH 2.2 meshes, placement CSV) into a scene file, and perifem runs it with
# PeriDEM's physics (`docs/peridem.md`). This experiment runs both codes on the same decks and
# compares what they produce, output time by output time:
#
#     .venv/bin/python experiments/peridem_scenes.py [--peridem PATH] [--quick]
#
# With `--peridem PATH` (PeriDEM's executable or build folder, built by you from PeriDEM's source)
# PeriDEM runs the decks too, one thread, and its figures are written to
# `experiments/results/peridem_parity/peridem_<commit>_<scene>.csv` (`--commit`, default the
# recorded one). Without it the figures recorded there are used. Results:
# `experiments/results/peridem_parity/summary.json`, `summary.md`, and a PNG per scene.
#
# * `twop_circ`: the upper disk's centre (volume-weighted) height and sideways position, its
#   vertical velocity and bounces; targets: first-bounce restitution within 2 % of PeriDEM's,
#   resting height within 0.02 mm, sideways drift below 0.01 mm, centre height within 0.05 mm at
#   every output time.
# * `compression_large_set`: kinetic energy of the grains, packing height (highest grain node),
#   the largest bond stretch over the critical one (PeriDEM's Damage_Z) and the reaction on the
#   top plate (recomputed from the node positions with PeriDEM's contact law), within 2 % of
#   PeriDEM's at every output.
from __future__ import annotations

import argparse
import csv
import json
import tempfile
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpi4py import MPI  # noqa: E402

from perifem.peridem.convert import Conversion, import_peridem  # noqa: E402
from perifem.peridem.parity import (NodeState, bounces, bulk_observables, critical_stretch,  # noqa: E402
                                    particle_centres, peridem_states, prepare_deck, run_peridem)
from perifem.peridem.yaml_input import IgnoredKeysWarning  # noqa: E402
from perifem.scene.load import load_scene  # noqa: E402
from perifem.solver.bodies import with_mesh_bodies  # noqa: E402
from perifem.solver.run import build_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results" / "peridem_parity"
COMMIT = "0c16b1e"  # PeriDEM commit of the recorded figures
#: Output interval (steps) and full length of each scene's comparison.
PLAN = {"twop_circ": (100, 200000), "compression_large_set": (500, 10000)}
QUICK = {"twop_circ": 40000, "compression_large_set": 1000}


def decks_dir() -> Path:
    """PeriDEM's decks beside the repository, or ``$PERIFEM_PERIDEM_DECKS``."""
    import os

    env = os.environ.get("PERIFEM_PERIDEM_DECKS")
    return Path(env) if env else ROOT.parent / "shared" / "peer-scenes" / "peridem"


def convert(name: str, folder: Path) -> Conversion:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        return import_peridem(decks_dir() / name / "input_0.yaml", folder / name / "scene.toml")


def perifem_states(conv: Conversion, every: int, steps: int) -> tuple[list[NodeState], float, int]:
    """perifem's run of a converted deck (serial), sampled every ``every`` steps from step 0, with
    PeriDEM's particle numbering; also the seconds of stepping and the node count."""
    import time

    scene = with_mesh_bodies(load_scene(conv.out))
    model = build_model(scene, MPI.COMM_SELF)
    st, system = model.stepper, model.system
    peridem_id = np.concatenate([conv.particle_ids[g.name] for g in scene.grains]).astype(np.int64)
    if len(peridem_id) != system.n_grains:
        raise RuntimeError("grain numbering of the converted scene does not match the deck's")
    particle = peridem_id[st.cloud.grain]
    x_ref, volume = st.cloud.x.copy(), st.cloud.volume.copy()
    states = [NodeState(st.time, x_ref, st.x.copy(), st.v.copy(), volume, particle)]
    seconds = 0.0
    for _ in range(steps // every):
        t = time.perf_counter()
        for _ in range(every):
            st.step()
        seconds += time.perf_counter() - t
        states.append(NodeState(st.time, x_ref, st.x.copy(), st.v.copy(), volume, particle))
    return states, seconds, st.cloud.n_global


def twop_rows(states: list[NodeState]) -> dict[str, np.ndarray]:
    """Per output: time, the upper disk's centre x, y and vertical velocity, highest node."""
    rows = []
    for s in states:
        xc, vc = particle_centres(s)
        rows.append([s.time, xc[1, 0], xc[1, 1], vc[1, 1], s.x[s.particle == 1, 1].max()])
    a = np.array(rows)
    return dict(zip(("time", "x", "y", "vy", "y_max"), a.T))


def compression_rows(conv: Conversion, states: list[NodeState]) -> dict[str, np.ndarray]:
    """Per output: time, kinetic energy, packing height, damage ratio, top-plate reaction."""
    deck = conv.deck
    walls = np.array([ids[0] for name, ids in conv.particle_ids.items() if name.endswith("_wall")])
    plate = int(conv.particle_ids["zone10_wall"][0])
    n = int(states[0].particle.max()) + 1
    zone = np.zeros(n, int)
    for name, ids in conv.particle_ids.items():
        zone[ids] = conv.zone_of[name]
    rho = np.array([deck.zone(z).material.rho for z in zone])
    kn = np.array([deck.contact[(min(z, 10), max(z, 10))].Kn if z != 10 else 0.0 for z in zone])
    mats = {(m.K, m.G, m.Gc, m.horizon) for m in (deck.zone(z).material for z in zone[~np.isin(np.arange(n), walls)])}
    if len(mats) != 1:
        raise RuntimeError("the grains of this deck have more than one material")
    K, G, Gc, horizon = mats.pop()
    s0 = critical_stretch(K, G, Gc, horizon)
    scene = load_scene(conv.out)
    rc = scene.contact.law("zone1_circle", "zone10_wall").contact_radius
    obs = [bulk_observables(s, rho, walls, plate, kn, rc, horizon, s0) for s in states]
    return {k: np.array([o[k] for o in obs]) for k in obs[0]}


def write_csv(path: Path, rows: dict[str, np.ndarray], comment: str) -> None:
    keys = list(rows)
    lines = [f"# {comment}", ",".join(keys)]
    lines += [",".join(repr(float(rows[k][i])) for k in keys) for i in range(len(rows[keys[0]]))]
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        lines = [line for line in f if not line.startswith("#")]
    data = list(csv.DictReader(lines))
    return {k: np.array([float(r[k]) for r in data]) for k in data[0]}


def recorded(name: str, commit: str) -> Path:
    return RESULTS / f"peridem_{commit}_{name}.csv"


def peridem_rows(name: str, binary: Path | None, commit: str, steps: int, folder: Path,
                 reduce) -> tuple[dict[str, np.ndarray], float | None]:
    """PeriDEM's figures of a scene: from a run of ``binary`` (recorded when it is the full run),
    else from the recorded CSV, cut to ``steps``."""
    every, full = PLAN[name]
    if binary is None:
        rows = read_csv(recorded(name, commit))
        keep = rows["time"] <= rows["time"][0] + 1e-12 + steps * _dt(name)
        return {k: v[keep] for k, v in rows.items()}, None
    deck = prepare_deck(decks_dir() / name, folder / f"peridem_{name}", steps=steps, every=every)
    seconds = run_peridem(binary, deck, threads=1)
    rows = reduce(peridem_states(deck.parent / "out", 2))
    if steps == full:
        write_csv(recorded(name, commit), rows,
                  f"PeriDEM {commit}, deck {name}, one thread, output every {every} steps")
    return rows, seconds


def _dt(name: str) -> float:
    return {"twop_circ": 3e-7, "compression_large_set": 2.5e-6}[name]


def compare_twop(p: dict, q: dict) -> dict:
    """perifem ``p`` against PeriDEM ``q`` on twop_circ (same output times)."""
    n = min(len(p["time"]), len(q["time"]))
    bp, bq = bounces(p["time"][:n], p["vy"][:n]), bounces(q["time"][:n], q["vy"][:n])
    e_p, e_q = (bp[0]["restitution"] if bp else float("nan")), (bq[0]["restitution"] if bq else float("nan"))
    return {"outputs": n, "time_end": float(p["time"][n - 1]),
            "restitution_first": {"perifem": e_p, "peridem": e_q, "relative_difference": abs(e_p / e_q - 1)},
            "bounces": {"perifem": bp, "peridem": bq},
            "final_height_mm": {"perifem": 1e3 * p["y"][n - 1], "peridem": 1e3 * q["y"][n - 1],
                                "difference": 1e3 * abs(p["y"][n - 1] - q["y"][n - 1])},
            "highest_node_final_mm": {"perifem": 1e3 * p["y_max"][n - 1], "peridem": 1e3 * q["y_max"][n - 1]},
            "drift_mm": {"perifem": 1e3 * float(np.abs(p["x"][:n] - p["x"][0]).max()),
                         "peridem": 1e3 * float(np.abs(q["x"][:n] - q["x"][0]).max())},
            "drift_max_difference_mm": 1e3 * float(np.abs(p["x"][:n] - q["x"][:n]).max()),
            "height_max_difference_mm": 1e3 * float(np.abs(p["y"][:n] - q["y"][:n]).max())}


def twop_targets(c: dict, full: bool) -> dict:
    """The targets; the sideways drift as the largest difference from PeriDEM's sideways position
    (PeriDEM's own disk drifts about 0.07 mm over the 60 ms: the rotated mesh of the upper disk
    is not mirror-symmetric, so each impact pushes it a little sideways)."""
    t = {"restitution_within_2_percent": c["restitution_first"]["relative_difference"] < 0.02,
         "drift_matches_peridem_within_0.01_mm": c["drift_max_difference_mm"] < 0.01,
         "height_within_0.05_mm_every_output": c["height_max_difference_mm"] < 0.05}
    if full:
        t["rest_height_within_0.02_mm"] = c["final_height_mm"]["difference"] < 0.02
    return {k: bool(v) for k, v in t.items()}


def compare_compression(p: dict, q: dict) -> dict:
    """perifem ``p`` against PeriDEM ``q`` on compression_large_set, output by output (from the
    first output after the start: PeriDEM writes its step 0 before applying its initial
    conditions). A difference is relative to PeriDEM's value, or to a thousandth of its largest
    value over the run where it is smaller (a quantity that is zero, as the damage before the
    first impact, has no relative error)."""
    n = min(len(p["time"]), len(q["time"]))
    out = {"outputs": n, "time_end": float(p["time"][n - 1])}
    for k in ("kinetic", "height", "damage_z", "plate_fy"):
        a, b = p[k][1:n], q[k][1:n]
        scale = np.maximum(np.abs(b), 1e-3 * np.abs(b).max()) if len(b) else b
        rel = np.divide(np.abs(a - b), scale, out=np.zeros_like(b), where=scale > 0)
        worst = int(np.argmax(rel)) if len(rel) else 0
        out[k] = {"max_relative_difference": float(rel.max()) if len(rel) else 0.0,
                  "at_time": float(p["time"][1 + worst]) if len(rel) else 0.0,
                  "perifem_final": float(p[k][n - 1]), "peridem_final": float(q[k][n - 1])}
    return out


def plot_twop(p: dict, q: dict, path: Path) -> None:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for rows, label, style in ((q, "PeriDEM", "k-"), (p, "perifem", "C1--")):
        a1.plot(rows["time"] * 1e3, rows["y"] * 1e3, style, label=label)
        a2.plot(rows["time"] * 1e3, rows["vy"], style, label=label)
    a1.set_ylabel("upper centre height (mm)")
    a2.set_ylabel("v_y (m/s)")
    a2.set_xlabel("time (ms)")
    a1.legend(fontsize=8)
    fig.suptitle("twop_circ: the same deck in PeriDEM and perifem", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_compression(p: dict, q: dict, path: Path) -> None:
    fig, axes = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    labels = {"kinetic": "kinetic energy (J/m)", "height": "packing height (m)", "damage_z": "max |s| / s0",
              "plate_fy": "top-plate reaction (N/m)"}
    for ax, (k, label) in zip(axes, labels.items()):
        for rows, name, style in ((q, "PeriDEM", "k-"), (p, "perifem", "C1--")):
            ax.plot(rows["time"] * 1e3, rows[k], style, label=name)
        ax.set_ylabel(label, fontsize=8)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (ms)")
    fig.suptitle("compression_large_set: the same deck in PeriDEM and perifem", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def scene(name: str, binary: Path | None, commit: str, steps: int, folder: Path) -> dict:
    every, full = PLAN[name]
    conv = convert(name, folder)
    reduce = twop_rows if name == "twop_circ" else (lambda s: compression_rows(conv, s))
    q, peridem_seconds = peridem_rows(name, binary, commit, steps, folder, reduce)
    states, seconds, nodes = perifem_states(conv, every, steps)
    p = reduce(states)
    if name == "twop_circ":
        c = compare_twop(p, q)
        c["targets"] = twop_targets(c, steps == full)
        plot_twop(p, q, RESULTS / f"{name}.png")
    else:
        c = compare_compression(p, q)
        c["targets"] = {f"{k}_within_2_percent": bool(c[k]["max_relative_difference"] < 0.02)
                        for k in ("kinetic", "height", "damage_z", "plate_fy")}
        plot_compression(p, q, RESULTS / f"{name}.png")
    c.update({"steps": steps, "nodes": nodes, "perifem_step_seconds": seconds,
              "peridem": "run here" if binary is not None else f"recorded ({recorded(name, commit).name})"})
    if peridem_seconds is not None:
        c["peridem_seconds_whole_run"] = peridem_seconds
    return c


def markdown(summary: dict) -> str:
    """The comparison as a short Markdown report."""
    lines = ["# perifem against PeriDEM on PeriDEM's decks (experiments/peridem_scenes.py)", ""]
    if "twop_circ" in summary:
        c = summary["twop_circ"]
        e = c["restitution_first"]
        lines += [f"## twop_circ ({c['steps']} steps, {c['outputs']} outputs; PeriDEM {c['peridem']})", "",
                  "| measure | perifem | PeriDEM | target | met |", "|---|---|---|---|---|",
                  f"| first-bounce restitution | {e['perifem']:.4f} | {e['peridem']:.4f} | within 2 % "
                  f"({100 * e['relative_difference']:.2f} %) | {c['targets']['restitution_within_2_percent']} |",
                  f"| final centre height (mm) | {c['final_height_mm']['perifem']:.4f} | "
                  f"{c['final_height_mm']['peridem']:.4f} | within 0.02 mm | "
                  f"{c['targets'].get('rest_height_within_0.02_mm', 'n/a (prefix)')} |",
                  f"| sideways drift (mm) | {c['drift_mm']['perifem']:.4f} | {c['drift_mm']['peridem']:.4f} | "
                  f"differs by < 0.01 mm ({c['drift_max_difference_mm']:.4f}) | "
                  f"{c['targets']['drift_matches_peridem_within_0.01_mm']} |",
                  f"| centre height, largest difference (mm) | {c['height_max_difference_mm']:.4f} | | < 0.05 mm | "
                  f"{c['targets']['height_within_0.05_mm_every_output']} |", ""]
    if "compression_large_set" in summary:
        c = summary["compression_large_set"]
        lines += [f"## compression_large_set ({c['outputs']} outputs to t = {c['time_end']:.4g} s; PeriDEM "
                  f"{c['peridem']})", "", "| measure | perifem (end) | PeriDEM (end) | largest relative difference |",
                  "|---|---|---|---|"]
        for k in ("kinetic", "height", "damage_z", "plate_fy"):
            lines.append(f"| {k} | {c[k]['perifem_final']:.6g} | {c[k]['peridem_final']:.6g} | "
                         f"{c[k]['max_relative_difference']:.3g} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="perifem and PeriDEM on PeriDEM's decks")
    parser.add_argument("--peridem", type=Path, help="PeriDEM executable or build folder (runs PeriDEM too)")
    parser.add_argument("--commit", default=COMMIT, help="PeriDEM commit of that build (names the CSVs)")
    parser.add_argument("--quick", action="store_true", help="the first 40,000 and 1,000 steps only")
    parser.add_argument("--scenes", nargs="+", default=list(PLAN), choices=list(PLAN))
    args = parser.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if args.quick else ""
    previous = RESULTS / f"summary{suffix}.json"
    summary = json.loads(previous.read_text()) if previous.exists() else {}  # scenes not run now are kept
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            steps = QUICK[name] if args.quick else PLAN[name][1]
            summary[name] = scene(name, args.peridem, args.commit, steps, Path(tmp))
            print(name, json.dumps(summary[name]["targets"]), flush=True)
    (RESULTS / f"summary{suffix}.json").write_text(json.dumps(summary, indent=2) + "\n")
    (RESULTS / f"summary{suffix}.md").write_text(markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
