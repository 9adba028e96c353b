"""Benchmark of the 3D packings: CPU time and packing fraction of 200 branched cubes and sphere pacmen.

For each shape (size 1 mm, mesh size 0.3 mm, gap = the contact radius 0.285 mm) and method
(jittered FCC lattice, its compaction, random sequential addition to a fill height), the CPU
seconds of the packing alone (meshing excluded), the fill height and the packing fraction, for
seeds 1-3 (the spread over seeds is the run-to-run spread of the packing, not timing noise).
Also the cost of one exact mesh clearance against the bounding-sphere test it refines.

Usage: ``python experiments/bench/bench_packing_3d.py [--grains N] [--out PATH]``
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from perifem.mesh.grain import mesh_grain
from perifem.mesh.surface_3d import Placed, Solid, clearance, uniform_rotations
from perifem.packing.lattice_3d import lattice_packing_3d
from perifem.packing.random_3d import random_packing_3d

OUT = Path(__file__).resolve().parent / "results" / "packing_3d.json"
SHAPES = (("branched_cube", {}), ("sphere_pacman", {"mouth": 90 * math.pi / 180}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=200)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    h, gap = 3e-4, 0.95 * 3e-4
    side = 2.9e-3 * math.ceil((args.grains / 6) ** (1 / 3) * 1.6)
    box = (0.0, 0.0, 0.0, side, side, 4 * side)
    rows = []
    for family, params in SHAPES:
        ref = mesh_grain(family, params, size=1e-3, h=h)
        solid = Solid.from_mesh(ref.points, ref.cells)
        methods = {"lattice": lambda s: lattice_packing_3d(solid, args.grains, box, seed=s, gap=gap),
                   "compact": lambda s: lattice_packing_3d(solid, args.grains, box, seed=s, gap=gap, compact=True),
                   "random": lambda s: random_packing_3d(solid, args.grains, box, seed=s, gap=gap, height=3 * side)}
        for method, pack in methods.items():
            for seed in (1, 2, 3):
                t = time.process_time()
                p = pack(seed)
                rows.append({"shape": family, "method": method, "seed": seed, "grains": args.grains,
                             "cpu_s": time.process_time() - t, "fill_height_m": p.fill_height,
                             "packing_fraction": p.packing_fraction, "attempts": p.attempts})
                print(json.dumps(rows[-1]), flush=True)
        rng = np.random.default_rng(0)
        pairs = [(Placed(solid, np.eye(3), np.zeros(3)), Placed(solid, r, np.array([0.0, 0.0, 2.1e-3])))
                 for r in uniform_rotations(rng, 50)]
        t = time.process_time()
        for a, b in pairs:
            clearance(a, b, gap)
        rows.append({"shape": family, "method": "clearance", "boundary_nodes": len(solid.surface),
                     "cpu_s_per_pair": (time.process_time() - t) / len(pairs)})
        print(json.dumps(rows[-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": platform.platform(), "box_m": box, "mesh_size_m": h, "gap_m": gap,
                                    "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
