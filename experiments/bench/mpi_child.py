"""Shared by the benchmarks: re-run a benchmark script under ``mpirun -n P``, describe the machine."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any


def rerun(script: str, ranks: int, args: list[str] | None = None) -> Any:
    """Run ``script`` again on ``ranks`` ranks with ``--child PATH`` and return the JSON it wrote there."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        child = Path(tmp) / "child.json"
        subprocess.run(["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), sys.executable,
                        script, *(args or []), "--child", str(child)], env=env, check=True)
        return json.loads(child.read_text())


def machine() -> dict:
    """Host name, CPU count and load averages, for the JSON of a benchmark."""
    return {"node": platform.node(), "cpus": os.cpu_count(), "load_average": os.getloadavg()}
