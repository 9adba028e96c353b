"""Cost of one pull-out on a settled pile: every grain free against the neighbourhood only.

The settled 30-cross pile of ``experiments/results/interlock/cross_hook0.5_seed2`` (rigid model);
the grain pulled is the middle one of :func:`perifem.studies.pullout.choose_grains`. The two runs
are made back to back in one process, the whole pile free (``free_within=None``) and only the grains
within ``--free-within`` grain radii of the pulled grain's path free (held shell beyond, the rest
left out). Written: wall seconds, simulated steps, peak force and work of each, and their ratio.
``results/pullout_free_within_10.json``: with 10 radii every grain is free, so the two runs are
the same computation; their time ratio shows the timing noise of the machine.

Usage: ``python experiments/bench/bench_pullout.py [--distance-radii 1] [--free-within 6] [--out PATH]``
"""
from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from mpi4py import MPI

from perifem.io.provenance import code_version
from perifem.scene.load import load_scene
from perifem.studies.pullout import choose_grains, pull_out

PILE = Path(__file__).resolve().parents[1] / "results" / "interlock" / "cross_hook0.5_seed2"
OUT = Path(__file__).resolve().parent / "results" / "pullout.json"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--distance-radii", type=float, default=1.0, help="pull distance, in grain radii")
    parser.add_argument("--free-within", type=float, default=6.0, help="free neighbourhood, in grain radii")
    parser.add_argument("--speed", type=float, default=0.01, help="pull speed, m/s")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    scene = load_scene(PILE / "scene.toml")
    size = scene.grains[0].size
    placement = PILE / "final_g.csv"
    rows = choose_grains(placement, 3)
    row = rows[len(rows) // 2]
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, within in (("whole_pile", None), ("neighbourhood", args.free_within * size)):
            t0 = time.perf_counter()
            [res] = pull_out(scene, [placement], [("g", row)], Path(tmp) / label, speed=args.speed,
                             distance=args.distance_radii * size, free_within=within, comm=MPI.COMM_SELF)
            seconds = time.perf_counter() - t0
            summary = json.loads((Path(res["folder"]) / "summary.json").read_text())
            runs[label] = {"seconds": seconds, "steps": summary.get("steps"), "peak": res["peak"],
                           "work": res["work"], "free_within": within,
                           "grains": sum(1 for _ in open(Path(res["folder"]) / "rest_g.csv")) - 1}
            print(label, runs[label], flush=True)
    result = {"code": code_version(), "machine": platform.node(), "pile": str(PILE.name), "row": row,
              "speed": args.speed, "distance": args.distance_radii * size, "runs": runs,
              "time_ratio": runs["neighbourhood"]["seconds"] / runs["whole_pile"]["seconds"],
              "note": "loaded shared machine: compare the ratio, not the seconds"}
    args.out.write_text(json.dumps(result, indent=1))
    print("neighbourhood / whole pile time:", f"{result['time_ratio']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
