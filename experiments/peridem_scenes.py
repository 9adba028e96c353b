# # PeriDEM's two example scenes, run by perifem
#
# Researchers who use PeriDEM bring their inputs unchanged: `perifem import-peridem` converts the
# deck (YAML, Gmsh MSH 2.2 meshes, placement CSV) into a scene file, and `perifem run` runs it with
# PeriDEM's physics: the state-based linear peridynamic solid with linear influence (PDState),
# PeriDEM's time step, its particle-level contact damping (`damping = "peridem"`, Beta_n_Factor
# as `damping_factor`), fixed particles and meshed walls (kinematic bodies: at rest, or the top
# plate moving at its prescribed velocity).
#
#     .venv/bin/python experiments/peridem_scenes.py [--quick]
#
# writes `experiments/results/peridem_scenes/`: `summary.json`, `summary.md`, and for each scene
# a PNG of the observables a reader can set beside PeriDEM's own output:
#
# * `twop_circ`: the upper particle's centre height and velocity against time, with the free
#   fall y0 + v0 t - g t^2/2 and the contact height; its bounce restitutions.
# * `compression_large_set`: the reaction on the top plate, the kinetic energy and the packing
#   height (highest grain node) against time.
#
# The full runs (XDMF for ParaView, energy/bulk/walls CSVs, checkpoints) go to
# `results/peridem_scenes/<scene>/` (not committed: large).
from __future__ import annotations

import argparse
import csv
import json
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpi4py import MPI  # noqa: E402

from perifem.peridem.convert import import_peridem  # noqa: E402
from perifem.peridem.yaml_input import IgnoredKeysWarning  # noqa: E402
from perifem.scene.load import load_scene  # noqa: E402
from perifem.solver.run import run_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PEER = ROOT.parent / "shared" / "peer-scenes" / "peridem"
RESULTS = ROOT / "experiments" / "results" / "peridem_scenes"
RUNS = ROOT / "results" / "peridem_scenes"


def imported(name: str, folder: Path) -> Path:
    """The scene file converted from PeriDEM's deck ``name`` (rank 0 writes, all ranks wait)."""
    out = folder / name / "scene.toml"
    if MPI.COMM_WORLD.rank == 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IgnoredKeysWarning)
            import_peridem(PEER / name / "input_0.yaml", out)
    MPI.COMM_WORLD.barrier()
    return out


def rows(path: Path) -> dict[str, np.ndarray]:
    """A CSV written by perifem run, as columns."""
    with open(path, newline="") as f:
        data = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in data]) for k in data[0]}


# ## The two-particle scene
#
# The upper disk (radius 1 mm) starts 3.6 mm high at -0.0894 m/s and falls under g = 10 m/s^2 onto
# the fixed lower disk. Before contact its centre follows the free fall exactly; the bounces give
# the restitution that PeriDEM's damping (Epsilon 0.9, Beta_n_Factor 100) really produces. Without
# friction, resting on top of the lower disk is an unstable equilibrium: after its bounces die
# out the upper disk slides off sideways (the end of the curve).

def bounces(t: np.ndarray, v: np.ndarray) -> list[dict]:
    """Rebounds: the vertical velocity turning from down to up at an approach speed above a
    tenth of the first one (the later wobbles while the disk slides off are not bounces)."""
    k = np.flatnonzero((v[:-1] < 0) & (v[1:] > 0)) + 1
    k = k[-v[k - 1] > 0.1 * -v[k[0] - 1]] if len(k) else k
    return [{"time": float(t[i]), "speed_in": float(-v[i - 1]), "speed_out": float(v[i]),
             "restitution": float(v[i] / -v[i - 1])} for i in k]


def run_imported(name: str, folder: Path, old: str, new: str, max_steps: int | None) -> tuple[Path, Path, dict]:
    """Import PeriDEM's scene ``name``, replace ``old`` by ``new`` in it (output settings only), run
    it into ``RUNS / name``; returns the scene file, the output folder and the summary."""
    path = imported(name, folder)
    if MPI.COMM_WORLD.rank == 0:
        path.write_text(path.read_text().replace(old, new))
    MPI.COMM_WORLD.barrier()
    out = RUNS / name
    return path, out, run_scene(load_scene(path), out, quiet=True, max_steps=max_steps)


def twop(folder: Path, max_steps: int | None) -> dict:
    path, out, s = run_imported("twop_circ", folder, "every = 5000", "every = 250", max_steps)
    if MPI.COMM_WORLD.rank:
        return s
    g = rows(out / "grains.csv")
    up, low = g["grain"] == 1, g["grain"] == 0
    t, y, v = g["time"][up], g["y"][up], g["vy"][up]
    y0, v0, grav = y[0], v[0], 10.0
    rc = load_scene(path).contact.contact_radius
    contact_height = g["y"][low][0] + 2e-3 + rc
    flight = y > contact_height + 1e-5
    first = np.argmin(flight)
    fall_error = float(np.abs(y[:first] - (y0 + v0 * t[:first] - 0.5 * grav * t[:first] ** 2)).max())
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(t * 1e3, y * 1e3, label="upper centre (perifem)")
    tt = np.linspace(0, t[first], 50)
    a1.plot(tt * 1e3, (y0 + v0 * tt - 0.5 * grav * tt**2) * 1e3, "k--", label="free fall y0 + v0 t - g t²/2")
    a1.axhline(contact_height * 1e3, color="grey", lw=0.8, label="first contact (2R + Rc above the lower centre)")
    a1.set_ylabel("height (mm)")
    a1.legend(fontsize=8)
    a2.plot(t * 1e3, v, label="vertical velocity")
    a2.set_xlabel("time (ms)")
    a2.set_ylabel("v_y (m/s)")
    fig.suptitle("PeriDEM twop_circ in perifem (PeriDEM's dt 3e-7 s, damping = peridem, Beta_n_Factor 100)",
                 fontsize=9)
    fig.savefig(RESULTS / "twop_circ.png", dpi=110)
    plt.close(fig)
    return {**{k: s[k] for k in ("grains", "fixed_bodies", "nodes", "bonds", "steps", "dt", "seconds",
                                 "simulated_time", "dt_limit")},
            "free_fall_max_error_m": fall_error, "bounces": bounces(t, v),
            "final_height_m": float(y[-1]), "final_velocity_m_per_s": float(v[-1])}


# ## The compression scene
#
# 350 grains (circles, triangles, hexagons, drums) settle in a fixed container while the top
# plate comes down at 0.06 m/s: the plate's reaction rises once it reaches the packing.

def compression(folder: Path, max_steps: int | None) -> dict:
    _, out, s = run_imported("compression_large_set", folder, "[output]\n", "[output]\ncheckpoint_every = 2000\n",
                             max_steps)
    if MPI.COMM_WORLD.rank:
        return s
    w, e, b = rows(out / "walls.csv"), rows(out / "energy.csv"), rows(out / "bulk.csv")
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(w["time"] * 1e3, -w["zone10_wall_fy"], label="top plate")
    axes[0].plot(w["time"] * 1e3, -w["zone9_wall_fy"], label="container")
    axes[0].set_ylabel("reaction -F_y (N/m)")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(e["time"] * 1e3, e["kinetic"])
    axes[1].set_ylabel("kinetic energy (J/m)")
    axes[2].plot(b["time"] * 1e3, b["height_max"] * 1e3)
    axes[2].set_ylabel("packing height (mm)")
    axes[2].set_xlabel("time (ms)")
    fig.suptitle("PeriDEM compression_large_set in perifem (dt 2.5e-6 s)", fontsize=9)
    fig.savefig(RESULTS / "compression_large_set.png", dpi=110)
    plt.close(fig)
    return {**{k: s[k] for k in ("grains", "fixed_bodies", "nodes", "bonds", "steps", "dt", "seconds",
                                 "simulated_time", "dt_limit", "height_max_initial", "height_max",
                                 "kinetic_energy_final", "broken_bonds", "coordination_number")},
            "top_plate_reaction_final_N_per_m": float(-w["zone10_wall_fy"][-1]),
            "node_steps_per_second": s["nodes"] * s["steps"] / s["seconds"]}


def markdown(summary: dict) -> str:
    tp, cp = summary["twop_circ"], summary["compression_large_set"]
    lines = ["# PeriDEM's scenes in perifem (generated by experiments/peridem_scenes.py)", "",
             "| scene | grains | walls/fixed | nodes | steps | dt (s) | simulated (s) | wall-clock (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['grains']} | {s['fixed_bodies']} | {s['nodes']} | {s['steps']} | {s['dt']:.3g} "
                     f"| {s['simulated_time']:.4g} | {s['seconds']:.0f} |")
    lines += ["", f"twop_circ: free fall matches y0 + v0 t - g t^2/2 to {tp['free_fall_max_error_m']:.2e} m before "
              "contact; bounces (speed in -> out, e): " + "; ".join(
                  f"{b['speed_in']:.4f} -> {b['speed_out']:.4f} m/s, e = {b['restitution']:.3f}" for b in tp["bounces"]),
              "", f"compression_large_set: packing height {cp['height_max_initial'] * 1e3:.2f} -> "
              f"{cp['height_max'] * 1e3:.2f} mm, top-plate reaction at the end {cp['top_plate_reaction_final_N_per_m'] + 0.0:.4g} "
              f"N/m, {cp['node_steps_per_second']:.3g} node-steps/s (whole run incl. output)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run PeriDEM's two shared scenes with perifem")
    parser.add_argument("--quick", action="store_true", help="20,000 and 1,000 steps only")
    args = parser.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    folder = RUNS / "scenes"
    summary = {"twop_circ": twop(folder, 20000 if args.quick else None),
               "compression_large_set": compression(folder, 1000 if args.quick else None)}
    if MPI.COMM_WORLD.rank == 0:
        (RESULTS / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (RESULTS / "summary.md").write_text(markdown(summary))
        print(markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
