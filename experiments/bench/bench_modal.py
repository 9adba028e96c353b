"""Benchmark: step cost and time step of modal grains against rigid and peridynamic grains, one pile.

The stiff-crosses scene (:mod:`perifem.studies.stiff_crosses`: 1 mm hooked crosses, K = 2 GPa,
g = 5000 m/s^2, restitution 0.5, friction 0.5, in a box) with ``--grains`` crosses, run with
``[model] kind = "rigid"``, ``"modal"`` (``--modes`` k values, the linearized PD modes) and
``"peridynamic"``, side by side in one process, from the same packing: each model is built as
``perifem run`` builds it (calibration and modes included, reported as ``setup_seconds``), then
its engine takes 20 steps and ``--steps`` timed steps (PD: ``--pd-steps``) of the start of the
fall (few contacts). Reported per model: dt, steps per second,
simulated seconds per wall second (the figure of merit: rate x dt) and each ratio to PD. The
machine may be shared: only ratios within one run mean something.

Usage: ``python experiments/bench/bench_modal.py [--grains 24] [--modes 4 8 16] [--steps N]
[--pd-steps N] [--out PATH]``; writes ``results/modal.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import tomllib
from pathlib import Path

from mpi4py import MPI

from perifem.compiled import configure
from perifem.contact.law import damping_mode
from perifem.scene.load import validate
from perifem.solver.calibration import contact_laws
from perifem.solver.modal_run import build_modal
from perifem.solver.model import build_model
from perifem.solver.model_choice import choose_models
from perifem.solver.rigid_run import build_rigid
from perifem.studies.stiff_crosses import scene_text

OUT = Path(__file__).resolve().parent / "results" / "modal.json"
WARM = 20  # steps before the timing (first calls, compilation)


def build(kind: str, scene) -> object:
    """The model of ``scene`` as ``perifem run`` builds it (serial)."""
    comm = MPI.COMM_SELF
    configure(scene.solver.kernel, scene.solver.pd_fused)
    if kind == "rigid":
        return build_rigid(scene, comm)
    if kind == "modal":
        return build_modal(scene, comm)
    kinds = choose_models(scene).kinds
    return build_model(scene, comm, lambda sc, system: contact_laws(sc, system, comm, kinds, damping_mode(sc),
                                                                      lambda line: None), lambda line: None, None)


def run(kind: str, steps: int, args: argparse.Namespace, work: Path, modes: int = 0) -> dict:
    """Build the model, take ``WARM`` steps, then time ``steps`` steps of its engine."""
    text = scene_text(kind, args.h, args.grains, args.seed, args.width, args.height, 0.02, 1e-30, steps, modes=modes)
    scene = validate(tomllib.loads(text), source=f"{kind}{modes}.toml", base_dir=work)
    start = time.perf_counter()
    model = build(kind, scene)
    engine = model.engine
    setup = time.perf_counter() - start
    for _ in range(WARM):
        engine.step()
    start = time.perf_counter()
    for _ in range(steps):
        engine.step()
    rate = steps / (time.perf_counter() - start)
    dt = model.ts.dt
    out = {"model": kind, "modes": modes if kind == "modal" else None, "dt": dt, "dt_limit_source": model.ts.source,
           "steps_per_second": rate, "simulated_seconds_per_second": rate * dt, "nodes": model.system.cloud.n_global,
           "grains": model.system.n_grains, "setup_seconds": setup, "steps": steps,
           "contacts_final": engine.contact_count()}
    print(f"  {kind}{'' if kind != 'modal' else f' k={modes}'}: dt = {dt:.3g} s, {rate:.1f} steps/s, "
          f"{rate * dt:.3g} simulated s per s ({out['contacts_final']} contacts)", flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=24)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--h", type=float, default=2e-4, help="mesh size (m)")
    p.add_argument("--width", type=float, default=16e-3)
    p.add_argument("--height", type=float, default=24e-3)
    p.add_argument("--modes", type=int, nargs="*", default=[4, 8, 16])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--pd-steps", type=int, default=300)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        os.environ.setdefault("PERIFEM_MODES_CACHE", str(work / "modes"))
        rows = [run("rigid", args.steps, args, work)]
        rows += [run("modal", args.steps, args, work, k) for k in args.modes]
        rows.append(run("peridynamic", args.pd_steps, args, work))
    pd = rows[-1]
    for r in rows:
        r["dt_over_pd"] = r["dt"] / pd["dt"]
        r["steps_per_second_over_pd"] = r["steps_per_second"] / pd["steps_per_second"]
        r["speed_over_pd"] = r["simulated_seconds_per_second"] / pd["simulated_seconds_per_second"]
    result = {"bench": "modal vs rigid vs peridynamic, stiff-crosses pile", "args": {k: (str(v) if isinstance(v, Path)
              else v) for k, v in vars(args).items()}, "rows": rows,
              "machine": {"node": platform.node(), "cpus": os.cpu_count(), "loaded": True,
                          "note": "shared machine (about 7 jobs on 2 cores): compare ratios within this run only"},
              "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
