# %% [markdown]
# # Is the rigid-grain time step stable, and how much margin does it keep?
#
# The rigid step (`perifem.contact.timestep.rigid_contact_time_step`) is an a priori bound: the
# most node springs one contact can have at once (`max_partners`: own boundary nodes within Rc,
# for two touching surfaces) all acting at the farthest boundary node, on the effective mass
# 1/m + (r x n)^2/I of both grains, lowered by the node dashpots (calibrated per restitution) to
# the damped central-difference limit; the run takes ``time.safety_factor`` (0.5) of it.
#
# The hard case here: 12 stiff crosses (the grains of `perifem.studies.stiff_crosses`, the
# rigid-against-PD benchmark's) fall into a box, pile up and rest, at dt = factor x the default
# step.
#
#     .venv/bin/python experiments/validation/rigid_dt_stability.py [--factors 1 2 4 8 12 16]
#
# writes `experiments/results/rigid_vs_pd/{dt_stability.json,dt_stability.md}` (a few minutes).


# %%
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.contact import LawTable
from perifem.scene.load import load_scene
from perifem.solver.rigid_nodes import rigid_body_energy
from perifem.solver.rigid_run import build_rigid
from perifem.solver.time_step import rigid_time_step
from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parents[1] / "results" / "rigid_vs_pd"


# %% [markdown]
# ## The largest contact frequency of a resting pile
#
# For the settled pile at the default step the actual largest contact frequency is computed from
# its contact springs (normal and tangential springs of the active node pairs and wall contacts,
# linearized about the resting state, grain masses and inertias): omega_max = sqrt(max eig
# M^-1 K), to compare with the bound's omega.


# %%
def spring_rows(model, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian rows (springs, 3 N) of the active normal and tangential springs and their stiffness (N/m)."""
    r, c, w = model.engine.bodies, model.engine.forces.contact, model.engine.forces.walls
    nb = len(r.mass)
    arm = x - r.x[r.node_body]
    d = x[c.pb] - x[c.pa]
    dist = np.linalg.norm(d, axis=1)
    act = dist < c.plaw["Rc"]
    n = d[act] / dist[act, None]
    a, b = c.pa[act], c.pb[act]
    kn, kt = c.pk[act], c.pk[act] * c.plaw["kt_ratio"][act]
    # walls: the node against the plane (no second body)
    s = np.einsum("npd,pd->np", x[:, None, :] - w.plane_points(r.t)[None], w.normal)
    node, plane = np.nonzero(s < w.table["Rc"][w.plane_wall[None, :], c.nodes.gtype[:, None]])
    k_wall = w.table["Kn"][w.plane_wall[plane], c.nodes.gtype[node]] * c.nodes.volume[node] ** 2
    kt_wall = k_wall * w.table["kt_ratio"][w.plane_wall[plane], c.nodes.gtype[node]]
    rows, stiff = [], []
    for vec_n, ia, ib, k_n, k_t in ((n, a, b, kn, kt), (-w.normal[plane], node, None, k_wall, kt_wall)):
        for vec, k in ((vec_n, k_n), (np.column_stack([-vec_n[:, 1], vec_n[:, 0]]), k_t)):
            J = np.zeros((len(vec), 3 * nb))
            for sign, idx in ((1.0, ia), (-1.0, ib)):
                if idx is None:
                    continue
                body = r.node_body[idx]
                lever = arm[idx, 0] * vec[:, 1] - arm[idx, 1] * vec[:, 0]
                for col, val in ((0, vec[:, 0]), (1, vec[:, 1]), (2, lever)):
                    np.add.at(J, (np.arange(len(vec)), 3 * body + col), sign * val)
            rows.append(J)
            stiff.append(k)
    return np.vstack(rows), np.concatenate(stiff)


def omega_max(model) -> float:
    """Largest contact frequency (rad/s) of the current configuration, linearized, undamped."""
    r = model.engine.bodies
    x, _ = r.node_state()
    J, k = spring_rows(model, x)
    m = np.column_stack([r.mass, r.mass, r.inertia]).ravel()
    K = (J * k[:, None]).T @ J
    scale = 1.0 / np.sqrt(m)
    return float(math.sqrt(max(np.linalg.eigvalsh(scale[:, None] * K * scale[None, :]).max(), 0.0)))


# %% [markdown]
# ## Settle, then hold
#
# Each run goes on for 1 ms after the settle test holds. Outcomes: "quiet" (settled, the kinetic
# energy of the resting pile decays over the hold), "energy growth" (settled, but the held energy
# ends above where it started), "jitter" (never settles by t = 20 ms: energy fed in by the
# integrator balances the damping), "blow-up" (non-finite or runaway energy).


# %%
def hold(scene, factor: float, base_dt: float, hold_time: float, t_max: float, tol: float) -> dict:
    """Settle at dt = factor x base_dt, then keep the pile for ``hold_time``; the outcome."""
    dt = factor * base_dt
    model = build_rigid(dataclasses.replace(scene, time=dataclasses.replace(scene.time, dt=dt, force_dt=True)),
                        MPI.COMM_SELF)
    r = model.engine.bodies
    calm = settled = None
    held: list[float] = []
    status = "jitter"
    while r.t < t_max:
        r.step(100)
        e = rigid_body_energy(r)
        if not np.all(np.isfinite(e)) or e.sum() > 1.0:
            status = "blow-up"
            break
        if settled is None:
            calm = (calm if calm is not None else r.t) if e.max() < tol else None
            settled = r.t if calm is not None and r.t - calm >= 2e-4 else None
        else:
            held.append(float(e.sum()))
            if r.t - settled >= hold_time:
                status = "quiet" if held[-1] <= held[0] else "energy growth"
                break
    row = {"factor": factor, "dt": dt, "dt_over_limit": dt / model.ts.limit, "status": status, "t": r.t,
           "settled_at": settled, "ke_hold_first": held[0] if held else None,
           "ke_hold_max": max(held) if held else None, "ke_hold_last": held[-1] if held else None,
           "min_r_over_rc": model.engine.forces.monitor.worst_ratio}
    if factor == 1.0 and status == "quiet":
        row["omega_max_settled"] = omega_max(model)
    print(json.dumps(row), flush=True)
    return row


# %% [markdown]
# ## The scan
#
# Every factor on the same pile; then the bound without the dashpots (2 / omega_bound), which the
# damping lowers to the limit the runner takes, and the table.


# %%
def main() -> None:
    p = argparse.ArgumentParser(description="rigid time step: stability and margin of a resting pile")
    p.add_argument("--factors", type=float, nargs="+", default=[1, 2, 4, 8, 12, 16])
    p.add_argument("--grains", type=int, default=12)
    p.add_argument("--h", type=float, default=2e-4)
    p.add_argument("--width", type=float, default=8e-3)
    p.add_argument("--height", type=float, default=24e-3)
    p.add_argument("--tol", type=float, default=1e-7)
    p.add_argument("--hold", type=float, default=1e-3, help="time kept after settling (s)")
    p.add_argument("--t-max", type=float, default=0.02)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pile.toml"
        path.write_text(scene_text("rigid", args.h, args.grains, 3, args.width, args.height, args.t_max, args.tol, 200))
        scene = load_scene(path)
    base = build_rigid(scene, MPI.COMM_SELF)
    rows = [hold(scene, f, base.ts.dt, args.hold, args.t_max, args.tol) for f in args.factors]
    # the bound without the dashpots: 2 / omega_bound; the damping lowers it to dt_limit
    laws = base.laws
    undamped = LawTable(laws.n_types, {key: dataclasses.replace(law, zeta=0.0) for key, law in laws.laws.items()})
    walls = {key: dataclasses.replace(law, zeta=0.0) for key, law in base.wall_laws.items()}
    limit0, _ = rigid_time_step(scene, base.system, undamped, walls)
    result = {"scene": {"grains": args.grains, "h": args.h, "container": [args.width, args.height]},
              "dt_default": base.ts.dt, "dt_limit": base.ts.limit, "dt_limit_undamped": limit0,
              "omega_bound": 2.0 / limit0, "damping_factor_of_limit": base.ts.limit / limit0,
              "zeta_node": laws.laws[(0, 0)].zeta, "runs": rows}
    settled = [r for r in rows if "omega_max_settled" in r]
    if settled:
        result["omega_bound_over_settled"] = result["omega_bound"] / settled[0]["omega_max_settled"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "dt_stability.json").write_text(json.dumps(result, indent=2))
    lines = ["| dt / default | dt / limit | outcome | settled at (ms) | KE held: first -> last (J/m) | min r/Rc |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        held = f"{r['ke_hold_first']:.2g} -> {r['ke_hold_last']:.2g}" if r["ke_hold_first"] is not None else "-"
        settled = f"{r['settled_at'] * 1e3:.2f}" if r["settled_at"] is not None else "-"
        lines.append(f"| {r['factor']:g} | {r['dt_over_limit']:.2g} | {r['status']} | {settled} | {held} | "
                     f"{r['min_r_over_rc']:.3f} |")
    (args.out / "dt_stability.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
