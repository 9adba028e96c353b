"""Benchmark: the stepping code of two source trees side by side (e.g. a commit before and after a
change of the engine), on the peridynamic paper scene and on the rigid settling scene.

For each repeat and each tree, in turn (so that both see the same load on a shared machine):

* peridynamic: the tree's ``experiments/bench/bench_peridem.py`` on
  ``experiments/scenes/paper_crosses_400.toml`` (serial, ``--legs``), with
  ``contact.zeta_from = "formula"`` so that neither tree spends minutes calibrating (the step does
  not depend on how zeta was found); the figure is the steps per second of the last leg (the
  first includes the first steps' warm-up);
* rigid: the stiff-crosses scene of ``perifem.studies.stiff_crosses`` (6 hooked crosses, h = 2e-4 m)
  run by the tree's ``run_scene`` once for one step (calibration, compilation) and then for
  ``--rigid-steps`` N1 and N2 steps; the figure is the process CPU seconds per step of the
  difference, (cpu(N2) - cpu(N1)) / (N2 - N1), set-up and output cancelling;
* damped peridynamic pile (``--damped``): the same measure on the shallow pile of the grain-models
  comparison (50 peridynamic crosses, K = 1e9 Pa, h = 2e-4 m, 80 x 9 mm box, seed 1) with
  ``internal_damping`` = 1e4 1/s, and on the same pile undamped, so that the damping's share of
  the step is read off both trees.

Each child runs with ``PYTHONPATH`` set to its tree. Prints one line per measurement and writes
``results/engine_before_after.json`` with the per-repeat values and the after/before ratios of
the best (fastest) repeat of each.

Usage: ``python experiments/bench/bench_engine.py --before /tmp/before [--after .] [--repeats 2]``
(make one tree with ``git worktree add /tmp/before COMMIT``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parent / "results" / "engine_before_after.json"

STEP_CHILD = r"""
import json, sys, time
from pathlib import Path
from mpi4py import MPI
from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
work = Path(sys.argv[1])
scene = load_scene(work / sys.argv[2])
cpu = {}
for n in [1] + [int(a) for a in sys.argv[3:]]:
    t = time.process_time()
    s = run_scene(scene, work / f"run_{n}", quiet=True, max_steps=n, comm=MPI.COMM_SELF)
    cpu[n] = time.process_time() - t
n1, n2 = (int(a) for a in sys.argv[3:])
print(json.dumps({"dt": s["dt"], "steps": [n1, n2], "cpu_seconds_per_step": (cpu[n2] - cpu[n1]) / (n2 - n1),
                  "kinetic_energy_final": s["kinetic_energy_final"]}))
"""


def _env(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}


def pd_rate(tree: Path, work: Path, legs: list[int]) -> dict:
    """Steps per second of the last leg of the tree's bench_peridem on the paper scene."""
    text = (tree / "experiments" / "scenes" / "paper_crosses_400.toml").read_text()
    scene = tree / "experiments" / "scenes" / "bench_engine_paper.toml"  # bench_peridem wants it in the tree
    scene.write_text(text.replace("[contact]\n", '[contact]\nzeta_from = "formula"\n', 1))
    out = work / "pd.json"
    try:
        subprocess.run([sys.executable, str(tree / "experiments" / "bench" / "bench_peridem.py"), "--scene",
                        str(scene), "--ranks", "0", "--legs", *map(str, legs), "--out", str(out)], cwd=tree,
                       env=_env(tree), check=True, stdout=subprocess.DEVNULL)
    finally:
        scene.unlink()
    case = json.loads(out.read_text())["cases"][0]
    return {"nodes": case["nodes"], "dt": case["dt"], "steps_per_second": case["legs"][-1]["steps_per_second"],
            "setup_seconds": case["setup_seconds"], "kinetic_energy_final": case["kinetic_energy_final"]}


def step_cost(tree: Path, work: Path, text: str, steps: list[int]) -> dict:
    """CPU seconds per step of the scene ``text`` run by the tree's run_scene (the same scene file for
    every tree, written from this tree's :func:`perifem.studies.stiff_crosses.scene_text`)."""
    (work / "scene.toml").write_text(text)
    done = subprocess.run([sys.executable, "-c", STEP_CHILD, str(work), "scene.toml", *map(str, steps)], cwd=tree,
                          env=_env(tree), check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def cases(args: argparse.Namespace) -> dict[str, tuple[str, list[int]]]:
    """Step-cost cases: name -> (scene text, the two run lengths)."""
    out = {"rigid": (scene_text("rigid", 2e-4, 6, 3, 8e-3, 12e-3, 0.02, 1e-30, 10**9), args.rigid_steps)}
    if args.damped:
        for name, gamma in (("pd_pile_undamped", 0.0), ("pd_pile_damped", 1.0e4)):
            out[name] = (scene_text("peridynamic", 2e-4, 50, 1, 80e-3, 9e-3, 0.02, 1e-30, 10**9, K=1.0e9,
                                    internal_damping=gamma), args.damped_steps)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", type=Path, required=True, help="source tree of the reference (e.g. a worktree)")
    p.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[2], help="source tree measured")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--pd-legs", type=int, nargs=2, default=[100, 300], help="bench_peridem leg ends")
    p.add_argument("--rigid-steps", type=int, nargs=2, default=[2000, 6000], help="the two rigid run lengths")
    p.add_argument("--skip-pd", action="store_true", help="no paper scene")
    p.add_argument("--damped", action="store_true", help="also the damped and undamped peridynamic pile")
    p.add_argument("--damped-steps", type=int, nargs=2, default=[300, 900], help="the two pile run lengths")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    steps = cases(args)
    rows: dict[str, dict[str, list]] = {name: {"pd": [], **{c: [] for c in steps}} for name in trees}
    for r in range(args.repeats):
        for name, tree in trees.items():
            with tempfile.TemporaryDirectory() as tmp:
                for case, (text, lengths) in steps.items():
                    cost = step_cost(tree, Path(tmp), text, lengths)
                    rows[name][case].append(cost)
                    print(f"repeat {r} {name}: {case} {1e3 * cost['cpu_seconds_per_step']:.4f} ms/step (cpu)",
                          flush=True)
                if not args.skip_pd:
                    pd = pd_rate(tree, Path(tmp), args.pd_legs)
                    rows[name]["pd"].append(pd)
                    print(f"repeat {r} {name}: paper scene {pd['steps_per_second']:.2f} steps/s", flush=True)
    result = {"trees": {n: str(t) for n, t in trees.items()}, "runs": rows, "load_average": os.getloadavg()}
    for case in steps:
        best = {n: min(x["cpu_seconds_per_step"] for x in rows[n][case]) for n in trees}
        result[f"{case}_step_cost_after_over_before"] = best["after"] / best["before"]
    if not args.skip_pd:
        best_pd = {n: max(x["steps_per_second"] for x in rows[n]["pd"]) for n in trees}
        result["paper_scene_steps_per_second_after_over_before"] = best_pd["after"] / best_pd["before"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k.endswith("before")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
