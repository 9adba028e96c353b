"""Benchmark of the 3D voxel FFT accessibility (not a test).

1. Seconds per rotation at grids of about 64^3, 128^3 and 256^3 voxels (sphere pacman, mouth 60
   degrees): rasterization of the rotated copy (all five voxel sets) and the FFTs (14 real 3D
   transforms of the padded ``N^3`` arrays with the bracket, 4 without), ``scipy.fft`` with 2
   workers, float64.
2. Bracket width of the sphere-pacman I against total cost, over voxel size and rotation count.
3. Baseline: the paper's method, a Gmsh boolean scan (one OCC intersection per rotated and
   translated copy), on a deliberately tiny case; compared per placement with the FFT.

    .venv/bin/python experiments/bench/bench_accessibility_3d.py [--skip-256]

writes ``experiments/bench/results/accessibility_3d.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from perifem.accessibility import rotations as rot
from perifem.accessibility.cli3d import summary
from perifem.accessibility.fft3d import accessibility_3d
from perifem.accessibility.voxel import family_surface

OUT = Path(__file__).parent / "results" / "accessibility_3d.json"
PARAMS = {"mouth": "60deg"}


def h_for_grid(n: int, rho: float = 1.0) -> float:
    """Voxel size giving a grid of about ``n`` voxels per side (fft3d: M = (rho + 2.7 h)/h + 1)."""
    return rho / ((n - 1) / 2 - 3.8)


def per_rotation(surf, n: int, bracket: bool, k: int, fine: int) -> dict:
    rs = rot.RotationSet(rot.super_fibonacci(k), None, f"{k}")
    t = time.perf_counter()
    r = accessibility_3d(surf, h_for_grid(n), rs, bracket=bracket, symmetry=None, fine=fine)
    total = time.perf_counter() - t
    ex = r.extra
    per = (ex["seconds_rasterize"] + ex["seconds_fft"]) / k
    return {"grid": ex["grid_size"], "fft_size": ex["fft_size"], "voxel_size": r.voxel_size, "bracket": bracket,
            "rotations": k, "seconds_per_rotation": per, "rasterize_per_rotation": ex["seconds_rasterize"] / k,
            "fft_per_rotation": ex["seconds_fft"] / k, "setup_seconds": total - per * k,
            "inaccessibility": r.inaccessibility, "roundoff": ex["correlation_roundoff"]}


def gmsh_scan(rotations: int, step: float) -> dict:
    """The paper's scan: copies at a translation grid of ``step`` in [-2, 2]^3 and a few rotations,
    overlap tested by an OCC boolean intersection volume; seconds per placement."""
    import gmsh

    from perifem.mesh.grain import gmsh_session
    from perifem.shapes import get_family

    fam = get_family("sphere_pacman")
    p = fam.resolve(PARAMS)
    Rs = rot.super_fibonacci(rotations)
    zs = np.arange(-2.0, 2.0 + 1e-9, step)
    n = 0
    free = 0
    t = time.perf_counter()
    with gmsh_session():
        gmsh.model.add("scan")
        occ = gmsh.model.occ
        base = fam.build(**p)
        for R in Rs:
            for z in np.array(np.meshgrid(zs, zs, zs, indexing="ij")).reshape(3, -1).T:
                if np.linalg.norm(z) >= 2.0:  # cannot overlap
                    continue
                copy = fam.build(**p)
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = R, z
                occ.affineTransform(copy, M[:3, :].ravel().tolist())
                out, _ = occ.intersect(base, copy, removeObject=False, removeTool=True)
                occ.synchronize()
                vol = sum(occ.getMass(d, tg) for d, tg in out if d == 3)
                if out:
                    occ.remove(out, recursive=True)
                free += vol < 1e-9
                n += 1
        gmsh.model.remove()
    dt = time.perf_counter() - t
    return {"rotations": rotations, "step": step, "placements": n, "free": int(free), "seconds": dt,
            "seconds_per_placement": dt / max(n, 1)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-256", action="store_true")
    a = ap.parse_args()
    surf = family_surface("sphere_pacman", PARAMS)
    res = {"machine": platform.processor() or platform.machine(), "cores_used": 2,
           "surface_triangles": len(surf.triangles)}
    grids = []
    for n, br, k, fine in ((64, True, 4, 2), (64, False, 4, 2), (128, True, 2, 2), (128, False, 2, 2)):
        grids.append(per_rotation(surf, n, br, k, fine))
        print(grids[-1], flush=True)
    if not a.skip_256:
        grids.append(per_rotation(surf, 256, False, 1, 2))
        print(grids[-1], flush=True)
    res["per_rotation"] = grids
    runs = []
    for h, spec in ((0.1, 0), (0.07, 0), (0.05, 0), (0.035, 0), (0.1, 1), (0.07, 1)):
        r = summary(accessibility_3d(surf, h, spec, symmetry=np.array([np.eye(3), np.diag([1.0, -1, -1])])))
        lo, hi = r["sampled_bracket"]
        runs.append({"voxel_size": h, "rotations": r["rotations"], "inaccessibility": r["inaccessibility"],
                     "sampled_bracket": [lo, hi], "sampled_width": hi - lo,
                     "certified_bracket": r["inaccessibility_bracket"], "seconds": r["seconds"],
                     "covering_radius_deg": math.degrees(r["covering_radius"] or float("nan")),
                     "rotation_slack_needed": 2 * math.sin((r["covering_radius"] or 0) / 2)})
        print(runs[-1], flush=True)
    res["bracket_vs_cost"] = runs
    scan = gmsh_scan(2, 0.8)
    fft = grids[0]
    scan["fft_seconds_per_placement"] = fft["seconds_per_rotation"] / (2 * fft["grid"] - 1) ** 3
    scan["speedup_per_placement"] = scan["seconds_per_placement"] / scan["fft_seconds_per_placement"]
    res["gmsh_scan_baseline"] = scan
    print(scan, flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
