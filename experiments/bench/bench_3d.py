"""Benchmark of 3D bulk runs: a 200-grain rigid settle, contact at 1000 grains, a peridynamic check.

Three parts (``--parts``, default all):

* ``settle``: 200 rigid branched cubes (size 1 mm: 2 mm tip to tip; mesh size 0.5 mm, 333 nodes
  each) on a jittered FCC lattice in a box 6 lattice cells (6 grains, 17.4 mm) wide, settling
  under g = 9.81 m/s^2 (E = 1e7 Pa, 1200 kg/m^3, restitution 0.3, friction 0.5) until every
  grain's rigid-body kinetic energy stays below that of a 1 mm ball at 1 mm/s for 10 ms (the
  scene's ``[stop]``), capped at 0.3 s; one run per seed under ``mpirun -n 2`` (``--ranks``).
  Reported: wall time, time in the steps, steps, dt, simulated time, whether it settled, the
  settled heights (maximum and 95th percentile) with their spread over the seeds. A
  ``--profile-steps`` serial run of the same scene under cProfile says where a step's time goes
  (contact search, contact force, node positions from the bodies, the rest of the integrator).
* ``contact``: 1000 sphere pacmen (mouth 90 deg, mesh size 0.5 mm, 81 boundary nodes each) on a
  jittered FCC lattice (jitter 0.2 R, gap 0, orientations uniformly random on SO(3); random
  sequential addition of 1000 grains costs minutes of exact overlap tests), moved rigidly grain
  by grain (the fastest 1% of the contact radius per step; Verlet rebuilds included).
  ``ContactModel.forces`` per step against an all-pairs evaluation of the same boundary nodes
  (scipy ``cdist`` in chunks of 256 rows, every pair within the contact radius, the same law);
  both give the same forces (checked on the last state from an empty friction history).
* ``pd``: 20 peridynamic branched cubes (the settle scene's grains and box, K = E / 3(1 - 2 nu))
  for ``--pd-steps`` steps: steps per second, dt, and the projected time of the rigid settle's
  simulated time at that rate.

The machine is shared: the JSON records the load averages, and a fixed single-threaded reference
workload (a k-d tree pair search) is timed before and after; ``slowdown`` = its wall time / its
CPU time, and each wall time is also given divided by the slowdown (``projected_quiet_s``).

Usage: ``python experiments/bench/bench_3d.py [--parts settle contact pd] [--seeds 1 2 3]
[--ranks 2] [--profile-steps N] [--pd-steps N] [--out PATH]``; writes ``results/bench_3d.json``.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from mpi_child import machine, rerun
from perifem.contact import ContactModel, ContactNodes, LawTable, PairLaw, kn_from_materials
from perifem.contact.law import evaluate_pairs
from perifem.mesh.grain import mesh_grain
from perifem.mesh.surface_3d import Solid
from perifem.packing.lattice_3d import lattice_packing_3d
from perifem.rigid import GrainTemplate
from perifem.scene.load import load_scene
from perifem.solver.rigid_run import RigidEngine
from perifem.solver.run import run_scene
from perifem.solver.stepper import CoupledStepper

OUT = Path(__file__).resolve().parent / "results" / "bench_3d.json"
CELL = 2.9e-3  # FCC lattice cell of a 1 mm grain with its gap (m)
RHO, E, NU = 1200.0, 1.0e7, 0.25
SETTLE_KEYS = ("dt", "steps", "seconds", "simulated_time", "settled", "height_max", "height_p95",
               "height_change", "contacts", "coordination_number", "solid_fraction")


def reference_workload() -> dict:
    """Wall and CPU seconds of a fixed single-threaded job (pairs within 0.01 of 200,000 points)."""
    x = np.random.default_rng(7).random((200_000, 3))
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(3):
        cKDTree(x).query_pairs(0.01, output_type="ndarray")
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"wall_s": wall, "cpu_s": cpu, "slowdown": wall / cpu,
            "load_average": [round(x, 2) for x in machine()["load_average"]]}


def settle_scene(family: str, grains: int, seed: int, model: str, h: float, t_end: float) -> str:
    """Scene text: ``grains`` grains on a jittered FCC lattice in a 6-cell-wide box, settle stop."""
    width = 6 * CELL
    height = CELL * math.ceil(grains / 36 / 0.7 + 2)
    return f"""[packing]
dim = 3
container = [0.0, 0.0, 0.0, {width!r}, {width!r}, {height!r}]
method = "lattice"
seed = {seed}
[model]
kind = "{model}"
[materials.m]
rho = {RHO}
E = {E}
nu = {NU}
[[grains]]
name = "g"
family = "{family}"
size = 1.0e-3
mesh_size = {h!r}
material = "m"
count = {grains}
[[walls]]
kind = "box"
[loads]
gravity = [0.0, 0.0, -9.81]
[contact]
restitution = 0.3
friction = 0.5
[stop]
settle_tolerance = {0.5 * RHO * 4.19e-9 * 1e-6!r}
settle_window = 0.01
[time]
t_end = {t_end!r}
[output]
every = 200
xdmf = false
png = false
"""


def run_settle(seed: int, comm: MPI.Comm, grains: int = 200, model: str = "rigid", max_steps: int | None = None,
               h: float = 5e-4, t_end: float = 0.3) -> dict:
    """One settle (collective on ``comm``): the summary's keys of :data:`SETTLE_KEYS`, wall and CPU time."""
    with tempfile.TemporaryDirectory(prefix="bench3d_") as local:
        tmp = Path(comm.bcast(local if comm.rank == 0 else None))
        if comm.rank == 0:
            (tmp / "scene.toml").write_text(settle_scene("branched_cube", grains, seed, model, h, t_end))
        comm.Barrier()
        wall, cpu = time.perf_counter(), time.process_time()
        with step_clock() as clock:
            s = run_scene(load_scene(tmp / "scene.toml"), tmp / "out", quiet=True, comm=comm, max_steps=max_steps)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        comm.Barrier()
    cpus = comm.gather(cpu, root=0)
    return {"seed": seed, "grains": grains, "model": model, "ranks": comm.size, "mesh_size_m": h,
            "wall_s": wall, "cpu_s_per_rank": cpus, "stepping_s": clock["seconds"],
            "steps_per_s": clock["calls"] / clock["seconds"], **{k: s.get(k) for k in SETTLE_KEYS}}


@contextmanager
def step_clock():
    """Wall seconds spent in the run loop's ``step`` (rigid and coupled engines) and its calls."""
    clock = {"seconds": 0.0, "calls": 0}
    originals = {cls: cls.step for cls in (RigidEngine, CoupledStepper)}

    def timed_step(step):
        def step_and_time(self) -> None:
            t = time.perf_counter()
            step(self)
            clock["seconds"] += time.perf_counter() - t
            clock["calls"] += 1
        return step_and_time

    for cls, step in originals.items():
        cls.step = timed_step(step)
    try:
        yield clock
    finally:
        for cls, step in originals.items():
            cls.step = step


def profile_settle(steps: int) -> dict:
    """cProfile of ``steps`` serial steps of the settle scene: cumulative seconds by part."""
    prof = cProfile.Profile()
    prof.enable()
    run = run_settle(1, MPI.COMM_SELF, max_steps=steps)
    prof.disable()
    stats = pstats.Stats(prof).stats
    def cum(file_end: str, name: str) -> float:
        return sum(v[3] for (f, _, n), v in stats.items() if f.endswith(file_end) and n == name)
    step = cum("solver/rigid_run.py", "step")
    force = cum("contact/__init__.py", "forces")
    search = cum("contact/search.py", "build")
    walls = cum("contact/walls.py", "forces")
    node_state = cum("rigid/integrator.py", "node_state")
    return {"steps": steps, "total_s": run["wall_s"], "steps_s": step,
            "contact_search_s": search, "contact_force_s": force - search, "wall_contact_s": walls,
            "node_positions_s": node_state,
            "integrator_rest_s": step - force - walls - node_state,
            "setup_and_output_s": run["wall_s"] - step,
            "note": "cumulative cProfile seconds over the run (calibration collisions excluded from steps_s)",
            "top": [{"function": f"{f.split('perifem/')[-1]}:{n}", "cumulative_s": v[3]}
                    for (f, _, n), v in sorted(stats.items(), key=lambda kv: -kv[1][3])[:25]]}


def pacman_pile(grains: int, h: float, seed: int) -> tuple[GrainTemplate, np.ndarray, np.ndarray]:
    """Boundary nodes of ``grains`` sphere pacmen packed at random (gap 0): template, positions, grain ids."""
    ref = mesh_grain("sphere_pacman", {"mouth": math.pi / 2}, size=1e-3, h=h)
    template = GrainTemplate.from_mesh(ref.points, ref.cells, RHO)
    side = 2.0e-3 * math.ceil((grains / 4) ** (1 / 3) * 1.2)
    pack = lattice_packing_3d(Solid.from_mesh(ref.points, ref.cells), grains, (0, 0, 0, side, side, 4 * side),
                              seed=seed, gap=0.0, jitter=0.2)
    x = np.einsum("gij,nj->gni", pack.rotations, template.points) + pack.positions[:, None, :]
    return template, x.reshape(-1, 3), np.repeat(np.arange(grains), len(template.points))


def all_pairs_forces(x: np.ndarray, v: np.ndarray, grain: np.ndarray, vol: np.ndarray, mass: np.ndarray,
                     law: PairLaw, chunk: int = 256) -> tuple[np.ndarray, int]:
    """Contact forces (N) of every node pair of different grains within Rc, found by all-pairs distances."""
    a, b = [], []
    for s in range(0, len(x), chunk):
        ia, ib = np.nonzero(cdist(x[s:s + chunk], x, "sqeuclidean") < law.Rc ** 2)
        ia += s
        keep = (ia < ib) & (grain[ia] != grain[ib])
        a.append(ia[keep])
        b.append(ib[keep])
    a, b = np.concatenate(a), np.concatenate(b)
    d = x[b] - x[a]
    r = np.linalg.norm(d, axis=1)
    m = len(a)
    per_pair = {k: np.full(m, getattr(law, k)) for k in ("Rc", "zeta", "mu", "kt_ratio")}
    res = evaluate_pairs(d / r[:, None], r, v[a] - v[b], -d, -d, np.zeros((m, 3)), law.Kn * vol[a] * vol[b],
                         1.0 / (1.0 / mass[a] + 1.0 / mass[b]), per_pair)
    f = np.zeros_like(x)
    for k in range(3):
        f[:, k] = np.bincount(np.concatenate([a, b]), np.concatenate([res.force[:, k], -res.force[:, k]]), len(x))
    return f, m


def contact_case(grains: int, steps: int, h: float = 5e-4) -> dict:
    """ContactModel against all pairs on a random 3D pile of ``grains`` pacmen."""
    rng = np.random.default_rng(1)
    t_pack = time.perf_counter()
    template, x, grain = pacman_pile(grains, h, seed=1)
    t_pack = time.perf_counter() - t_pack
    n = len(x)
    rc = 0.95 * h
    law = PairLaw(kn_from_materials(E / (3 * (1 - 2 * NU)), E / (3 * (1 - 2 * NU)), 4 * h), rc, zeta=0.5, mu=0.5)
    vol = np.tile(template.volume, grains)
    mass = RHO * vol
    nodes = ContactNodes(MPI.COMM_SELF, vol, mass, grain, np.zeros(n, int), np.arange(n), np.ones(n, bool))
    v = rng.normal(0.0, 1.0, (grains, 3))[grain]  # each grain moves rigidly
    dt = 0.01 * rc / np.abs(v).max()
    model = ContactModel(nodes, LawTable.uniform(law), reduce_stats=False)
    f = np.zeros_like(x)
    model.forces(x, v, f)
    y = x.copy()
    t0 = time.perf_counter()
    for _ in range(steps):
        y += dt * v
        f[:] = 0.0
        st = model.forces(y, v, f)
    per_step = (time.perf_counter() - t0) / steps
    t0 = time.perf_counter()
    f_all, n_pairs = all_pairs_forces(y, v, grain, vol, mass, law)
    all_pairs = time.perf_counter() - t0
    fresh = np.zeros_like(y)  # the same state from an empty friction history, as the all-pairs evaluation
    ContactModel(nodes, LawTable.uniform(law), reduce_stats=False).forces(y, v, fresh)
    scale = np.abs(f_all).max()
    return {"grains": grains, "nodes": n, "nodes_per_grain": len(template.points), "contact_radius_m": rc,
            "packing_s": t_pack, "steps": steps, "verlet_builds": model.builds, "active_pairs": int(st.n_active),
            "seconds_per_step": per_step, "all_pairs_seconds_per_step": all_pairs,
            "speedup_vs_all_pairs": all_pairs / per_step, "all_pairs_active": n_pairs,
            "max_force_difference_over_max_force": float(np.abs(fresh - f_all).max() / scale),
            "largest_node_force_N": float(scale)}


def timed(case, key: str | None) -> dict:
    """Run ``case()`` between two reference workloads; add the slowdown and the projected quiet
    time of ``result[key]`` (settle: of each run's wall time)."""
    before = reference_workload()
    result = case()
    after = reference_workload()
    slowdown = 0.5 * (before["slowdown"] + after["slowdown"])
    result["reference"] = {"before": before, "after": after, "slowdown": slowdown}
    for row in result["runs"] if key is None else [result]:
        row["projected_quiet_s"] = row[key or "wall_s"] / slowdown
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}), flush=True)
    return result


def pd_case(grains: int, steps: int) -> dict:
    """``steps`` steps of the settle scene with ``grains`` peridynamic grains: cost per step."""
    return run_settle(1, MPI.COMM_SELF, grains=grains, model="peridynamic", max_steps=steps)


def settle_case(seeds: list[int], ranks: int) -> dict:
    """One rigid settle per seed under ``mpirun -n ranks``; the spread of the settled heights."""
    runs = []
    for seed in seeds:
        runs.append(rerun(__file__, ranks, ["--seeds", str(seed)]))
        print(json.dumps(runs[-1]), flush=True)
    heights = {k: [r[k] for r in runs] for k in ("height_max", "height_p95", "height_change")}
    return {"runs": runs, "spread": {k: {"mean": float(np.mean(v)), "min": min(v), "max": max(v),
                                         "std": float(np.std(v, ddof=1)) if len(v) > 1 else None}
                                     for k, v in heights.items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["settle", "contact", "pd"], choices=["settle", "contact", "pd"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--profile-steps", type=int, default=300, help="serial profiled steps (0: none)")
    ap.add_argument("--contact-grains", type=int, default=1000)
    ap.add_argument("--contact-steps", type=int, default=50)
    ap.add_argument("--pd-grains", type=int, default=20)
    ap.add_argument("--pd-steps", type=int, default=200)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)  # a settle run under mpirun (mpi_child.rerun)
    args = ap.parse_args()
    if args.child is not None:
        out = run_settle(args.seeds[0], MPI.COMM_WORLD)
        if MPI.COMM_WORLD.rank == 0:
            args.child.write_text(json.dumps(out))
        return 0
    old = json.loads(args.out.read_text()) if args.out.exists() else {}
    result = {"benchmark": "bench_3d", "machine": machine()}
    if "contact" in args.parts:
        result["contact"] = timed(lambda: contact_case(args.contact_grains, args.contact_steps), "seconds_per_step")
    if "pd" in args.parts:
        result["pd"] = timed(lambda: pd_case(args.pd_grains, args.pd_steps), "wall_s")
    if "settle" in args.parts:
        result["settle"] = timed(lambda: settle_case(args.seeds, args.ranks), None)
        if args.profile_steps:
            result["settle"]["profile"] = profile_settle(args.profile_steps)
            print(json.dumps({k: v for k, v in result["settle"]["profile"].items() if k != "top"}), flush=True)
    settle = result.get("settle", old.get("settle"))
    if "pd" in result and settle:  # the rigid settle's simulated time at the PD step rate
        t_settle = float(np.mean([r["simulated_time"] for r in settle["runs"]]))
        result["pd"]["projected_settle_s"] = t_settle / result["pd"]["dt"] / result["pd"]["steps_per_s"]
    merged = {**old, **result}  # parts not run this time keep their last result
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(merged, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
