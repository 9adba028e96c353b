"""Shared by the benchmarks: re-run a benchmark script under ``mpirun -n P`` and take its child branch
there (:func:`rerun`, :func:`parse_or_child`), profile an engine's steps (:func:`profiled_steps`),
describe the machine."""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable


def rerun(script: str, ranks: int, args: list[str] | None = None) -> Any:
    """Run ``script`` again on ``ranks`` ranks with ``--child PATH`` and return the JSON it wrote there."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        child = Path(tmp) / "child.json"
        subprocess.run(["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), sys.executable,
                        script, *(args or []), "--child", str(child)], env=env, check=True)
        return json.loads(child.read_text())


def parse_or_child(parser: argparse.ArgumentParser, out: Path,
                   child: Callable[[argparse.Namespace], None]) -> argparse.Namespace | None:
    """Add ``--out PATH`` (the JSON report, default ``out``) and the hidden ``--child PATH`` (set by
    :func:`rerun`) to ``parser`` and parse the command line. In a re-run (``--child`` given) run
    ``child(args)``, which writes its JSON to ``args.child`` on rank 0, and return None; else the
    arguments."""
    parser.add_argument("--out", type=Path, default=out)
    parser.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return None
    return args


def profiled_steps(engine: Any, steps: int, comm: Any, timer: Callable[[], float] | None = None
                   ) -> tuple[dict, float, float]:
    """``steps`` steps of ``engine`` under cProfile between two barriers of ``comm``: the pstats table
    (``pstats.Stats(...).stats``), the wall seconds and the CPU seconds (``time.process_time``) of
    this rank. ``timer``: cProfile's clock (default its wall clock)."""
    import cProfile
    import pstats
    import time

    comm.Barrier()
    prof = cProfile.Profile(timer) if timer is not None else cProfile.Profile()
    wall, cpu = time.perf_counter(), time.process_time()
    prof.enable()
    for _ in range(steps):
        engine.step()
    prof.disable()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    comm.Barrier()
    return pstats.Stats(prof).stats, wall, cpu


def machine() -> dict:
    """Host name, CPU count and load averages, for the JSON of a benchmark."""
    return {"node": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg()}
