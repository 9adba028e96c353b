"""Benchmark of the PMB bond operator: bond updates per second per core, serial and 2 ranks.

Runs 2D and 3D lattices with about 1e5 and 1e6 bonds (delta = 3 h, partial volumes), full
velocity-Verlet steps with breakage checks and damage kept current every step, then re-runs
itself under ``mpirun -n 2`` and writes everything to ``experiments/bench/results/pd.json``:
per case "dim", "bonds", "ranks", "bond_updates_per_second_per_core", "seconds_per_step" and
"split" (seconds per step in MatMult, elementwise, MatMultTranspose, damage, Verlet update; the
slowest rank), from the best of 5 timed batches (the machine is shared; the median is kept too), plus the fraction of the ~5e8 bonds/s bandwidth bound.
Serial cases run twice, side by side: the one-pass fused force evaluation ("path": "fused", every
bond local) and the three matrix products ("matrix"); on 2 ranks the lattice is split across
ranks, bonds reach off-rank nodes and only the matrix products apply. The "grains" cases are what
bulk scenes hold: many small grains (lattice blocks of 16^2 or 7^3 nodes), whole on a rank, so
both paths run on 1 and 2 ranks.

Usage: ``python experiments/bench/bench_pd.py [--out PATH] [--seconds S]``
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from mpi_child import machine, rerun

from perifem.mesh.nodes import NodeCloud, distribute_rows, lattice
from perifem.pd import PMB, BondOperator, VelocityVerlet, find_bonds

BANDWIDTH_BOUND = 5e8  # bonds/s: ~50 bytes per bond at ~28 GB/s
CASES = ((2, 1e5), (2, 1e6), (3, 1e5), (3, 1e6))
GRAIN_CASES = ((2, 16, 400), (3, 7, 200))  # dim, nodes per side of a grain, grains
BONDS_PER_NODE = {2: 19.0, 3: 88.0}  # interior, delta = 3h with partial volumes
SURFACE_LAYERS = {2: 3.5, 3: 1.2}  # extra nodes per side making up for the surface deficit
BATCHES = 5  # timed batches per case; the best is reported (the machine is shared)
OUT = Path(__file__).resolve().parent / "results" / "pd.json"


def side_for(dim: int, bonds: float) -> int:
    """Lattice nodes per side giving about ``bonds`` bonds (surface layers lose some)."""
    return int(round((bonds / BONDS_PER_NODE[dim]) ** (1.0 / dim) + SURFACE_LAYERS[dim]))


def grain_cloud(comm: MPI.Comm, dim: int, side: int, n_grains: int, h: float) -> NodeCloud:
    """``n_grains`` separate cubic lattice blocks of ``side^dim`` nodes, whole grains per rank."""
    block = lattice(MPI.COMM_SELF, (0.0,) * dim, (side * h,) * dim, h)
    first, stop = distribute_rows(comm, n_grains)
    gap = np.zeros(dim)
    gap[0] = (side + 4) * h  # farther apart than the horizon
    x = np.vstack([block.x + g * gap for g in range(first, stop)])
    return NodeCloud(comm, x, np.tile(block.volume, stop - first), np.repeat(np.arange(first, stop), block.n),
                     first * block.n, n_grains * block.n)


def run_case(comm: MPI.Comm, dim: int, bonds: float, seconds: float, fused: bool | None = None,
             grains: tuple[int, int] | None = None) -> dict:
    h = 1e-3
    if grains is None:
        side = side_for(dim, bonds)
        cloud = lattice(comm, (0.0,) * dim, (side * h,) * dim, h)
    else:
        cloud = grain_cloud(comm, dim, *grains, h)
        side = (grains[0] + 4) * grains[1]  # extent along x: the phase of the initial velocity
    mat = PMB(E=1e9, rho=1e3, delta=3 * h, dim=dim, Gc=100.0)  # s0 ~ 7e-3: checked, rarely met
    t0 = time.perf_counter()
    op = BondOperator(cloud, find_bonds(cloud, mat.delta), mat, fused=fused)
    setup = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    integ = VelocityVerlet(op, quiet=True)
    phase = cloud.x / (side * h) * 2 * np.pi
    integ.set_velocity(np.sin(phase + np.arange(dim)))  # smooth, 1 m/s: strains ~ v / c ~ 1e-3
    for _ in range(3):
        integ.step()
        op.damage()
    nb = op.bonds.n_global
    # batches of about seconds / BATCHES at a first guess of 2e7 bonds/s/core; best batch wins
    n_steps = comm.bcast(max(3, int(seconds / BATCHES * 2e7 * comm.size / nb)))
    batches = []
    for _ in range(BATCHES):
        for key in op.timings:
            op.timings[key] = 0.0
        comm.Barrier()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            integ.step()
            op.damage()
        comm.Barrier()
        wall = comm.bcast(time.perf_counter() - t0)
        own = dict(op.timings)
        own["verlet_update"] = wall - sum(op.timings.values())
        split = {k: comm.allreduce(v, op=MPI.MAX) / n_steps for k, v in own.items()}
        batches.append((wall / n_steps, split))
    per_step, split = min(batches, key=lambda b: b[0])
    median = float(np.median([b[0] for b in batches]))
    t0 = time.perf_counter()
    for _ in range(5):
        op.incident_sum(op.mu.astype(float))  # what a damage update costs when bonds broke
    damage_product = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX) / 5
    rate = nb / per_step / comm.size
    return {"dim": dim, "bonds": nb, "nodes": cloud.n_global, "ranks": comm.size,
            "steps_per_batch": n_steps, "batches": BATCHES, "seconds_per_step": per_step,
            "median_seconds_per_step": median,
            "bond_updates_per_second_per_core": rate,
            "fraction_of_bandwidth_bound": rate / BANDWIDTH_BOUND,
            "split_seconds_per_step": split, "broken_bonds": op.n_broken,
            "damage_product_seconds": damage_product,
            "kernel": op.kernel_name, "matrix": op.matrix_storage, "path": "fused" if op.fused else "matrix",
            "body": "lattice" if grains is None else f"{grains[1]} grains of {grains[0]}^{dim} nodes",
            "setup_seconds": setup, "load_average_1min": machine()["load_average"][0]}


def run_all(seconds: float) -> list[dict]:
    comm = MPI.COMM_WORLD
    results = []
    lattice_paths = (True, False) if comm.size == 1 else (None,)  # split lattice: products only
    cases = [(dim, bonds, None, lattice_paths) for dim, bonds in CASES]
    cases += [(dim, 0.0, (side, n_grains), (True, False)) for dim, side, n_grains in GRAIN_CASES]
    for dim, bonds, grains, paths in cases:
        for fused in paths:
            res = run_case(comm, dim, bonds, seconds, fused, grains)
            if comm.rank == 0:
                print(f"bench-pd: {dim}D {res['bonds']:>8d} bonds ({res['body']}) {res['ranks']} rank(s) "
                      f"{res['path']}: {res['bond_updates_per_second_per_core']:.3e} bond updates/s/core, "
                      f"{res['seconds_per_step'] * 1e3:.2f} ms/step", flush=True)
            results.append(res)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per case")
    parser.add_argument("--ranks", type=int, default=2, help="ranks of the parallel re-run (0: skip)")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    results = run_all(args.seconds)
    if args.child is not None:
        if MPI.COMM_WORLD.rank == 0:
            args.child.write_text(json.dumps(results))
        return 0
    if args.ranks > 1:
        results += rerun(__file__, args.ranks, ["--seconds", str(args.seconds)])
    report = {"benchmark": "pd", "bandwidth_bound_bonds_per_second": BANDWIDTH_BOUND,
              "machine": machine(),
              "notes": "velocity-Verlet steps, PMB with breakage check and damage kept current "
                       "(one allreduce per step; the W^T product only when bonds broke, its cost is "
                       "damage_product_seconds); bonds = unordered pairs; per core = per rank; "
                       "seconds_per_step and split (slowest rank) from the best of `batches` "
                       "batches, median_seconds_per_step over all",
              "cases": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"bench-pd: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
