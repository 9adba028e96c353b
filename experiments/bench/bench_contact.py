"""Benchmark of the contact search + force evaluation, and the contact calibration data.

Cases: 10, 100, 1000 grains of 30 boundary nodes (rings of radius 1 mm on a jittered square
grid, neighbours within the contact radius), nodes moving with random velocities so that the
Verlet list is rebuilt now and then (rebuilds included in the time); plus a PeriDEM-like scene
(350 meshed disks, ~33,000 nodes, contact on the boundary nodes only) to compare with PeriDEM's
~45 ms per step for 350 grains / 32,651 nodes. The baseline re-finds all pairs by brute force
(all node pairs, chunked numpy) every step and evaluates the same law.

Also written: the restitution calibration e(zeta) of two head-on rigid disks (beside Tsuji's
linear-oscillator value), the calibrated zeta for targets 0.3..0.9 with the spread over grain
orientations, and the static force-overlap curve of two disks with its power-law exponent
(Hertz: 3/2 for spheres; ~1 with a log correction for 2D cylinders).

Usage: ``python experiments/bench/bench_contact.py [--out PATH] [--steps N]``
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.contact import ContactModel, ContactNodes, LawTable, PairLaw, kn_from_materials
from perifem.contact.calibrate import calibrate_zeta, restitution_table, two_grain_collision
from perifem.contact.law import evaluate_pairs
from perifem.contact.search import brute_force_pairs
from perifem.rigid import GrainTemplate

R, H, RHO, K = 1e-3, 2e-4, 1200.0, 2e9
RC = 0.95 * H
KN = kn_from_materials(K, K, 4 * H)
OUT = Path(__file__).resolve().parent / "results" / "contact.json"


def ring_scene(n_grains: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rings of 30 nodes on a jittered grid; returns positions, grain ids, boundary mask."""
    side = int(math.ceil(math.sqrt(n_grains)))
    phi = np.linspace(0, 2 * np.pi, 30, endpoint=False)
    ring = R * np.column_stack([np.cos(phi), np.sin(phi)])
    ij = np.array([[i % side, i // side] for i in range(n_grains)], float)
    centres = ij * (2 * R + 0.5 * RC) + rng.normal(0, 0.05 * RC, (n_grains, 2))
    turn = rng.uniform(0, 2 * np.pi, n_grains)
    c, s = np.cos(turn), np.sin(turn)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    x = centres[:, None, :] + np.einsum("gij,nj->gni", rot, ring)
    return x.reshape(-1, 2), np.repeat(np.arange(n_grains), 30), np.ones(30 * n_grains, bool)


def disk_scene(n_grains: int, rng, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Meshed disks (all nodes, boundary flagged) on a jittered grid."""
    from perifem.mesh.grain import mesh_grain
    from perifem.mesh.cells import boundary_mask

    ref = mesh_grain("circle", size=R, h=h)
    bnd = boundary_mask(ref.cells, len(ref.points))
    side = int(math.ceil(math.sqrt(n_grains)))
    ij = np.array([[i % side, i // side] for i in range(n_grains)], float)
    centres = ij * (2 * R + 0.5 * RC) + rng.normal(0, 0.05 * RC, (n_grains, 2))
    x = (centres[:, None, :] + ref.points[None]).reshape(-1, 2)
    return x, np.repeat(np.arange(n_grains), len(ref.points)), np.tile(bnd, n_grains)


def time_case(x, grain, boundary, steps: int, brute_steps: int, rng) -> dict:
    n = len(x)
    law = PairLaw(KN, RC, zeta=0.5, mu=0.5)
    vol = np.full(n, 1.2e-8)
    nodes = ContactNodes(MPI.COMM_SELF, vol, RHO * vol, grain, np.zeros(n, int), np.arange(n), boundary)
    model = ContactModel(nodes, LawTable.uniform(law), reduce_stats=False)
    v = rng.normal(0, 1.0, (n, 2))
    dt = 0.01 * RC / np.abs(v).max()  # the fastest node moves 1% of Rc per step
    f = np.zeros_like(x)
    model.forces(x, v, f)
    y = x.copy()
    t0 = time.perf_counter()
    for _ in range(steps):
        y += dt * v
        f[:] = 0.0
        st = model.forces(y, v, f)
    per_step = (time.perf_counter() - t0) / steps
    # brute force: all pairs every step, same law
    bidx = np.flatnonzero(boundary)
    xb, gb = y[bidx], grain[bidx]
    t0 = time.perf_counter()
    for _ in range(brute_steps):
        pairs = brute_force_pairs(xb, gb, bidx, RC)
        a, b = pairs[:, 0], pairs[:, 1]
        d = xb[b] - xb[a]
        r = np.linalg.norm(d, axis=1)
        e = d / r[:, None]
        m = len(a)
        lawa = {k: np.full(m, getattr(law, k)) for k in ("Kn", "Rc", "zeta", "mu", "kt_ratio")}
        res = evaluate_pairs(e, r, v[bidx][a] - v[bidx][b], -d, -d, np.zeros((m, 2)), KN * vol[a] * vol[b],
                             np.full(m, 0.5 * RHO * 1.2e-8), lawa)
        fb = np.zeros_like(xb)
        np.add.at(fb, a, res.force)
        np.add.at(fb, b, -res.force)
    brute = (time.perf_counter() - t0) / brute_steps
    return {"grains": int(grain.max()) + 1, "nodes": n, "boundary_nodes": int(boundary.sum()),
            "steps": steps, "seconds_per_step": per_step, "brute_force_seconds_per_step": brute,
            "speedup_vs_brute_force": brute / per_step, "verlet_builds": model.builds,
            "active_pairs": int(st.n_active)}


def calibration(disk: GrainTemplate) -> dict:
    law = PairLaw(KN, RC, zeta=0.0, mu=0.0)
    zetas = [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0]
    table = restitution_table(disk, law, 1.0, zetas)
    spacing = 2 * math.pi / len(disk.points)
    targets = []
    for e in (0.3, 0.5, 0.7, 0.9):
        z, e_cal = calibrate_zeta(e, disk, law, 1.0)
        spread = [two_grain_collision(disk, replace(law, zeta=z), 1.0, angle=f * spacing).restitution
                  for f in (0.125, 0.25, 0.375, 0.5)]
        faster = two_grain_collision(disk, replace(law, zeta=z), 2.0).restitution
        targets.append({"target": e, "zeta": z, "tsuji_zeta": -math.log(e) / math.sqrt(math.pi**2 + math.log(e)**2),
                        "measured": e_cal, "measured_at_2_m_per_s": faster,
                        "measured_turned_by_1/8..1/2_node_spacing": spread})
    return {"speed_m_per_s": 1.0, "mu": 0.0, "table": table, "targets": targets,
            "note": "restitution of the centre velocities along the line of centres, facing nodes aligned; "
                    "turning one grain by a fraction of the node spacing moves energy into spin "
                    "(node-scale roughness), see the spread"}


def force_overlap(disk: GrainTemplate) -> dict:
    """Static total force between two disks pressed together by delta (facing nodes aligned)."""
    law = PairLaw(KN, RC)
    reach = float((disk.points[:, 0] - disk.body.centroid[0]).max())
    pts = disk.points - disk.body.centroid
    x2 = -pts
    n = len(pts)
    nodes = ContactNodes(MPI.COMM_SELF, np.concatenate([disk.volume] * 2), np.concatenate([disk.volume] * 2) * RHO,
                         np.repeat([0, 1], n), np.zeros(2 * n, int), np.arange(2 * n), np.ones(2 * n, bool))
    deltas = RC * np.array([0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5])
    forces = []
    for dl in deltas:  # one static evaluation per overlap
        model = ContactModel(nodes, LawTable.uniform(law))
        x = np.vstack([pts, x2 + [2 * reach + RC - dl, 0.0]])
        f = np.zeros_like(x)
        model.forces(x, np.zeros_like(x), f)
        forces.append(float(-f[:n, 0].sum()))
    slope = float(np.polyfit(np.log(deltas), np.log(forces), 1)[0])
    return {"overlap_m": deltas.tolist(), "force_N": forces, "power_law_exponent": slope,
            "hertz_exponent_3d": 1.5, "note": "2D cylinders (Hertz-Johnson): F ~ delta with a log factor"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    cases = []
    for n in (10, 100, 1000):
        x, g, b = ring_scene(n, rng)
        cases.append(time_case(x, g, b, args.steps, 2 if n == 1000 else 5, rng))
        print(cases[-1], flush=True)
    x, g, b = disk_scene(350, rng, 0.23 * R)
    peridem = time_case(x, g, b, args.steps, 2, rng)
    peridem["peridem_seconds_per_step"] = 0.045
    peridem["speedup_vs_peridem"] = 0.045 / peridem["seconds_per_step"]
    print(peridem, flush=True)
    from perifem.mesh.grain import mesh_grain

    ref = mesh_grain("circle", size=R, h=H)
    disk = GrainTemplate.from_mesh(ref.points, ref.cells, RHO)
    result = {"benchmark": "contact",
              "machine": {"node": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg()},
              "notes": "serial; seconds per step of ContactModel.forces (search incl. Verlet rebuilds + law) "
                       "with every node moving 1% of Rc per step; brute force: all boundary-node pairs every step",
              "cases": cases, "peridem_like": peridem,
              "calibration": calibration(disk), "force_overlap": force_overlap(disk)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
