r"""perifem against PeriDEM on PeriDEM's decks, output time by output time.

Both codes run the same deck (PeriDEM's ``input_0.yaml`` folder): perifem on the scene written
by :func:`perifem.peridem.convert.import_peridem`, PeriDEM (a binary the user built) on a copy
prepared by :func:`perifem.peridem.parity.prepare_deck`, or PeriDEM's figures recorded in a CSV
(:func:`read_csv`, :func:`recorded_csv`). Both codes' node states go through the same reductions
(:mod:`perifem.peridem.parity`), so a difference is one of the physics:

* ``twop_circ`` and ``twop_circ_3D`` (:func:`twop_rows`, :func:`compare_twop`): the upper disk's
  or sphere's volume-weighted centre, its vertical velocity and bounces;
* ``sphere_wall_impact`` (:func:`impact_rows`, :func:`compare_impact`): the sphere's centre, its
  vertical velocity and bounce, as for ``twop_circ``, and the clamped beam's centre height and
  lowest node (its sag and dent);
* ``compression_large_set`` (:func:`compression_rows`, :func:`compare_compression`): kinetic
  energy of the grains, packing height, the largest bond stretch over the critical one
  (PeriDEM's ``Damage_Z``) and the reaction on the top plate.
"""
from __future__ import annotations

import csv
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import yaml
from mpi4py import MPI
from scipy.stats import t as student_t

from perifem.peridem.convert import Conversion, import_peridem
from perifem.peridem.parity import (NodeState, bounces, bulk_observables, critical_stretch, particle_centres,
                                    peridem_states, prepare_deck, run_peridem)
from perifem.peridem.yaml_input import IgnoredKeysWarning
from perifem.scene.load import load_scene
from perifem.solver.bodies import with_mesh_bodies
from perifem.solver.run import build_model

__all__ = ["COMPRESSION_KEYS", "PLAN", "Plan", "compare_compression", "compare_impact", "compare_twop", "compression_rows", "convert",
           "impact_rows", "impact_targets", "peridem_rows", "perifem_states", "read_csv", "recorded_csv", "twop_rows",
           "twop_targets", "write_csv"]

Rows = dict[str, np.ndarray]


@dataclass(frozen=True)
class Plan:
    """How a scene is compared: output interval and full length (steps), time step (s), and the
    deck it runs (its folder's name; default: the plan's own name)."""

    every: int
    steps: int
    dt: float
    deck: str = ""


#: PeriDEM's example decks compared here: the 2D ones as shipped; ``twop_circ_3D`` twice: its first
#: 20,000 steps output every 100 (the fall, the first bounce and the flight after it), and as
#: shipped (200,000 steps, about an hour of one core in PeriDEM) output every 1000 instead of the
#: deck's 5000 (``twop_circ_3D_full``: the later bounces and the rest); of ``sphere_wall_impact``
#: (100,000 steps) the first 20,000 (0.16 ms: the approach and the impact on the beam).
PLAN = {"twop_circ": Plan(100, 200000, 3e-7), "compression_large_set": Plan(500, 10000, 2.5e-6),
        "twop_circ_3D": Plan(100, 20000, 3e-7),
        "twop_circ_3D_full": Plan(1000, 200000, 3e-7, "twop_circ_3D"), "sphere_wall_impact": Plan(500, 20000, 8e-9)}


def _has_meshes(deck_dir: Path) -> bool:
    """Whether the deck folder holds its ``.msh`` files (else only the ``.geo`` to mesh them from)."""
    return any(deck_dir.glob("*.msh"))


def convert(deck_dir: Path, folder: Path) -> Conversion:
    """Import PeriDEM's deck folder ``deck_dir`` into ``folder/<deck name>/scene.toml`` (meshing
    the ``.geo`` files when the folder has no ``.msh``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        return import_peridem(deck_dir / "input_0.yaml", folder / deck_dir.name / "scene.toml",
                              regenerate_meshes=not _has_meshes(deck_dir))


def perifem_states(conv: Conversion, every: int, steps: int, noise: float = 0.0,
                   seed: int = 1) -> tuple[list[NodeState], float, int]:
    """perifem's serial run of a converted deck, sampled every ``every`` steps from step 0, with
    PeriDEM's particle numbering; also the seconds of stepping (s) and the node count.

    ``noise`` (m) displaces every free node at the start by a normal random vector of that
    standard deviation (``seed``): the run then measures how far the observables of the same
    code drift apart from a perturbation far below any physical length (the noise floor of a
    comparison output by output)."""
    scene = with_mesh_bodies(load_scene(conv.out))
    model = build_model(scene, MPI.COMM_SELF)
    st, system = model.stepper, model.system
    if noise > 0:
        free = ~st.fixed
        st.x[free] += noise * np.random.default_rng(seed).standard_normal(st.x[free].shape)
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


def twop_rows(states: list[NodeState], particle: int = 1) -> Rows:
    """Per output: time (s), the falling particle's (twop_circ's upper one, ``particle``) centre
    ``x``, ``y`` (and ``z`` in 3D) (m), vertical (y) velocity ``vy`` (m/s) and highest node
    ``y_max`` (m)."""
    rows = []
    dim = states[0].x.shape[1]
    for s in states:
        xc, vc = particle_centres(s)
        rows.append([s.time, *xc[particle], vc[particle, 1], s.x[s.particle == particle, 1].max()])
    return dict(zip(("time", "x", "y", "z")[:dim + 1] + ("vy", "y_max"), np.array(rows).T))


def impact_rows(states: list[NodeState]) -> Rows:
    """Per output of sphere_wall_impact: the sphere's (particle 0) :func:`twop_rows` and the beam's
    (particle 1) centre height ``beam_y`` and lowest node ``beam_y_min`` (m)."""
    rows = twop_rows(states, particle=0)
    rows["beam_y"] = np.array([particle_centres(s)[0][1, 1] for s in states])
    rows["beam_y_min"] = np.array([s.x[s.particle == 1, 1].min() for s in states])
    return rows


def compression_rows(conv: Conversion, states: list[NodeState]) -> Rows:
    """Per output: time (s), kinetic energy (J/m), packing height (m), damage ratio, top-plate
    reaction (N/m) (:func:`perifem.peridem.parity.bulk_observables`)."""
    deck = conv.deck
    walls = np.array([ids[0] for name, ids in conv.particle_ids.items() if name.endswith("_wall")])
    plate = int(conv.particle_ids["zone10_wall"][0])
    n = int(states[0].particle.max()) + 1
    zone = np.zeros(n, int)
    for name, ids in conv.particle_ids.items():
        zone[ids] = conv.zone_of[name]
    rho = np.array([deck.zone(z).material.rho for z in zone])
    kn = np.array([deck.contact[(min(z, 10), max(z, 10))].Kn if z != 10 else 0.0 for z in zone])
    grains = ~np.isin(np.arange(n), walls)
    mats = {(m.K, m.G, m.Gc, m.horizon) for m in (deck.zone(z).material for z in zone[grains])}
    if len(mats) != 1:
        raise RuntimeError("the grains of this deck have more than one material")
    K, G, Gc, horizon = mats.pop()
    s0 = critical_stretch(K, G, Gc, horizon)
    rc = load_scene(conv.out).contact.law("zone1_circle", "zone10_wall").contact_radius
    obs = [bulk_observables(s, rho, walls, plate, kn, rc, horizon, s0) for s in states]
    return {k: np.array([o[k] for o in obs]) for k in obs[0]}


def write_csv(path: Path, rows: Rows, comment: str) -> None:
    """Write ``rows`` (equal-length columns) as CSV with a ``# comment`` first line."""
    keys = list(rows)
    lines = [f"# {comment}", ",".join(keys)]
    lines += [",".join(repr(float(rows[k][i])) for k in keys) for i in range(len(rows[keys[0]]))]
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> Rows:
    """Columns of a CSV written by :func:`write_csv`."""
    with open(path) as f:
        lines = [line for line in f if not line.startswith("#")]
    data = list(csv.DictReader(lines))
    return {k: np.array([float(r[k]) for r in data]) for k in data[0]}


def recorded_csv(results: Path, name: str, commit: str) -> Path:
    """The CSV of PeriDEM's figures of scene ``name`` at ``commit`` in ``results``."""
    return results / f"peridem_{commit}_{name}.csv"


def _outside_states(outputs: Sequence[Path], dim: int, plan: Plan, steps: int) -> list[NodeState]:
    """PeriDEM's outputs in the folders ``outputs`` (a run and its restarts, in order) as one run:
    each output time once (a restart that rewrites its first output keeps the earlier one), checked
    to be every ``plan.every`` steps from 0 to ``steps``."""
    states: list[NodeState] = []
    for folder in outputs:
        states += [s for s in peridem_states(folder, dim) if not states or s.time > states[-1].time + 1e-12]
    times = np.array([s.time for s in states])
    expected = plan.every * plan.dt * np.arange(steps // plan.every + 1)
    if len(times) != len(expected) or not np.allclose(times, times[0] + expected, rtol=0, atol=1e-3 * plan.dt):
        raise ValueError(f"PeriDEM outputs in {', '.join(map(str, outputs))}: {len(times)} outputs to "
                         f"t = {times[-1]:.6g} s; expected {len(expected)}, every {plan.every} steps of "
                         f"{plan.dt:g} s to step {steps}")
    return states


def peridem_rows(name: str, deck_dir: Path, binary: Path | None, commit: str, steps: int, folder: Path,
                 reduce: Callable[[list[NodeState]], Rows], results: Path,
                 outputs: Sequence[Path] = ()) -> tuple[Rows, float | None]:
    """PeriDEM's figures of the first ``steps`` steps of the plan ``name`` (a key of :data:`PLAN`)
    on its deck ``deck_dir``, and its wall-clock seconds.

    With ``binary`` PeriDEM runs a copy of the deck in ``folder`` (one thread) and, for the
    full run, its figures are recorded in ``results``; with ``outputs`` (folders of a full run made
    beforehand with the plan's output interval, e.g. a run and its restart from one of its outputs)
    they are read from those and recorded (no seconds); otherwise they are read from ``results``
    (:func:`recorded_csv`, cut to ``steps``).
    """
    plan = PLAN[name]
    model = yaml.safe_load((deck_dir / "input_0.yaml").read_text())["Model"]
    dim, shipped = int(model["Dimension"]), int(model["Time_Steps"])
    length = "as shipped" if steps == shipped else f"its first {steps} of {shipped} steps"
    comment = f"PeriDEM {commit}, deck {deck_dir.name} {length}, one thread, output every {plan.every} steps"
    if outputs:
        if steps != plan.steps:
            raise ValueError(f"PeriDEM outputs of a run made beforehand are the full {plan.steps} steps of {name}")
        rows = reduce(_outside_states(outputs, dim, plan, steps))
        restarts = f", restarted {len(outputs) - 1} time(s) from its own output" if len(outputs) > 1 else ""
        write_csv(recorded_csv(results, name, commit), rows, comment + restarts)
        return rows, None
    if binary is None:
        rows = read_csv(recorded_csv(results, name, commit))
        keep = rows["time"] <= rows["time"][0] + 1e-12 + steps * plan.dt
        return {k: v[keep] for k, v in rows.items()}, None
    deck = prepare_deck(deck_dir, folder / f"peridem_{name}", steps=steps, every=plan.every)
    seconds = run_peridem(binary, deck, threads=1)
    rows = reduce(peridem_states(deck.parent / "out", dim))
    if steps == plan.steps:
        write_csv(recorded_csv(results, name, commit), rows, comment)
    return rows, seconds


def _sideways(rows: Rows, n: int) -> np.ndarray:
    """The first ``n`` horizontal positions (x, and z in 3D) of the upper particle, (n, 1 or 2) m."""
    return np.column_stack([rows[k][:n] for k in ("x", "z") if k in rows])


def compare_twop(p: Rows, q: Rows) -> dict:
    """perifem ``p`` against PeriDEM ``q`` on twop_circ or twop_circ_3D (same output times):
    first-bounce restitution, final and largest height difference (mm), sideways drift (mm: the
    largest horizontal distance from the start, x in 2D, (x, z) in 3D)."""
    n = min(len(p["time"]), len(q["time"]))
    sp, sq = _sideways(p, n), _sideways(q, n)
    bp, bq = bounces(p["time"][:n], p["vy"][:n]), bounces(q["time"][:n], q["vy"][:n])
    e_p, e_q = (bp[0]["restitution"] if bp else float("nan")), (bq[0]["restitution"] if bq else float("nan"))
    return {"outputs": n, "time_end": float(p["time"][n - 1]),
            "restitution_first": {"perifem": e_p, "peridem": e_q, "relative_difference": abs(e_p / e_q - 1)},
            "bounces": {"perifem": bp, "peridem": bq},
            "final_height_mm": {"perifem": 1e3 * p["y"][n - 1], "peridem": 1e3 * q["y"][n - 1],
                                "difference": 1e3 * abs(p["y"][n - 1] - q["y"][n - 1])},
            "highest_node_final_mm": {"perifem": 1e3 * p["y_max"][n - 1], "peridem": 1e3 * q["y_max"][n - 1]},
            "drift_mm": {"perifem": 1e3 * float(np.linalg.norm(sp - sp[0], axis=1).max()),
                         "peridem": 1e3 * float(np.linalg.norm(sq - sq[0], axis=1).max())},
            "drift_max_difference_mm": 1e3 * float(np.linalg.norm(sp - sq, axis=1).max()),
            "height_max_difference_mm": 1e3 * float(np.abs(p["y"][:n] - q["y"][:n]).max())}


def twop_targets(c: dict, full: bool) -> dict[str, bool]:
    """The twop_circ targets met by comparison ``c``; the resting height only for the full run.
    The sideways drift is the largest difference from PeriDEM's sideways position (PeriDEM's own
    disk drifts: its rotated mesh is not mirror-symmetric, so each impact pushes it sideways)."""
    t = {"restitution_within_2_percent": c["restitution_first"]["relative_difference"] < 0.02,
         "drift_matches_peridem_within_0.01_mm": c["drift_max_difference_mm"] < 0.01,
         "height_within_0.05_mm_every_output": c["height_max_difference_mm"] < 0.05}
    if full:
        t["rest_height_within_0.02_mm"] = c["final_height_mm"]["difference"] < 0.02
    return {k: bool(v) for k, v in t.items()}


def compare_impact(p: Rows, q: Rows) -> dict:
    """perifem ``p`` against PeriDEM ``q`` on sphere_wall_impact: :func:`compare_twop` of the sphere,
    and the largest differences (mm) of the beam's centre height and lowest node over the outputs
    from the first after the start (PeriDEM writes step 0 before its initial conditions)."""
    c = compare_twop(p, q)
    n = c["outputs"]
    for k in ("beam_y", "beam_y_min"):
        c[f"{k}_max_difference_mm"] = 1e3 * float(np.abs(p[k][1:n] - q[k][1:n]).max())
        c[f"{k}_final_mm"] = {"perifem": 1e3 * float(p[k][n - 1]), "peridem": 1e3 * float(q[k][n - 1])}
    return c


def impact_targets(c: dict) -> dict[str, bool]:
    """The sphere_wall_impact targets met by comparison ``c``: twop_circ's for the sphere (its
    restitution only when both spheres bounce), and the beam's lowest node within 0.01 mm of
    PeriDEM's at every output."""
    t = twop_targets(c, full=False)
    if not (c["bounces"]["perifem"] and c["bounces"]["peridem"]):
        t.pop("restitution_within_2_percent")
    t["beam_lowest_node_within_0.01_mm_every_output"] = bool(c["beam_y_min_max_difference_mm"] < 0.01)
    return t


COMPRESSION_KEYS = ("kinetic", "height", "damage_z", "damage_mean", "plate_fy")


def compare_compression(p: Rows, q: Rows, ensemble: list[Rows] = ()) -> dict:
    """perifem ``p`` against PeriDEM ``q`` on compression_large_set, output by output from the
    first output after the start (PeriDEM writes its step 0 before applying its initial
    conditions). A difference is relative to PeriDEM's value, or to a thousandth of its largest
    value over the run where that is larger (a quantity that is zero, as the damage before the
    first impact, has no relative error).

    ``ensemble``: perifem runs of the same deck from positions moved by a rounding-level amount
    (:func:`perifem_states` ``noise``). The impacts make the pile chaotic: from the first impacts on,
    such runs part from ``p`` by as much as a different code may. At each output the ensemble
    (``p`` and these runs, n in all) gives a 99 % prediction interval for one more run of the same
    physics, mean +- t_{0.995, n-1} s sqrt(1 + 1/n) (s the sample standard deviation); PeriDEM
    meets the target of a quantity at an output when it is within 2 % of ``p`` or inside that
    interval (``{key}_within_2_percent_or_spread``). Also reported: the largest relative difference
    of an ensemble run from ``p`` (``spread_max_relative_difference``).
    """
    n = min([len(p["time"]), len(q["time"])] + [len(e["time"]) for e in ensemble])
    out: dict = {"outputs": n, "time_end": float(p["time"][n - 1]), "ensemble_runs": len(ensemble)}
    targets = {}
    for k in COMPRESSION_KEYS:
        a, b = p[k][1:n], q[k][1:n]
        scale = np.maximum(np.abs(b), 1e-3 * np.abs(b).max()) if len(b) else b
        rel = np.divide(np.abs(a - b), scale, out=np.zeros_like(b), where=scale > 0)
        worst = int(np.argmax(rel)) if len(rel) else 0
        out[k] = {"max_relative_difference": float(rel.max()) if len(rel) else 0.0,
                  "at_time": float(p["time"][1 + worst]) if len(rel) else 0.0,
                  "perifem_final": float(p[k][n - 1]), "peridem_final": float(q[k][n - 1])}
        targets[f"{k}_within_2_percent"] = bool(out[k]["max_relative_difference"] < 0.02)
        if ensemble:
            runs = np.array([a] + [e[k][1:n] for e in ensemble])
            spread = np.abs(runs[1:] - a).max(axis=0)
            half = student_t.ppf(0.995, len(runs) - 1) * runs.std(axis=0, ddof=1) * np.sqrt(1 + 1 / len(runs))
            inside = (rel < 0.02) | (np.abs(b - runs.mean(axis=0)) <= half)
            out[k].update(spread_max_relative_difference=float(np.max(np.divide(
                              spread, scale, out=np.zeros_like(b), where=scale > 0))) if len(b) else 0.0,
                          outputs_outside=int(np.count_nonzero(~inside)))
            targets[f"{k}_within_2_percent_or_spread"] = bool(inside.all())
    out["targets"] = targets
    return out
