"""Benchmark of the 3D voxel FFT accessibility (not a test).

1. Seconds per rotation at grids of about 64^3, 128^3 and 256^3 voxels (sphere pacman, mouth 60
   degrees): rasterization of the rotated copy (all five voxel sets) and the FFTs (14 real 3D
   transforms of the padded ``N^3`` arrays with the bracket, 4 without), ``scipy.fft`` with 2
   workers, float64.
2. Bracket width and centre value of the sphere-pacman (60 degrees) I against total cost, for
   increasing (voxel size, nested Hopf level) pairs, with a power-law extrapolation to one hour
   (labelled as such; not measured).
3. Baseline: the paper's method, the Gmsh/OCC boolean scan (:mod:`perifem.accessibility.baseline3d`),
   on a deliberately tiny case (sphere pacman 90 degrees, 2 rotations, translation step 0.5)
   beside the FFT method at the same rotations; both errors against the best FFT estimate, and
   the time ratio.

    .venv/bin/python experiments/bench/bench_accessibility_3d.py [--skip-256] [--sections bracket,baseline]

writes ``experiments/bench/results/accessibility_3d.json`` (sections not run are kept from the
existing file), ``accessibility_3d.md`` (tables) and ``accessibility_3d_bracket.png``.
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
BASELINE_PARAMS = {"mouth": "90deg"}
BRACKET_PAIRS = [(0.14, 0), (0.1, 0), (0.07, 1), (0.05, 1), (0.035, 1)]
"""(voxel size, nested Hopf level) pairs of section 2, refined together."""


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


def baseline_vs_fft(step: float, n_rot: int, h_same: float, best: tuple[float, int]) -> dict:
    """Section 3: the Gmsh/OCC scan and the FFT method on the same tiny case, and a best FFT estimate.

    Case: sphere pacman 90 degrees, ``n_rot`` super-Fibonacci rotations (the same matrices for
    both methods), scan step ``step``; the FFT at voxel size ``h_same``. Reference ("best"):
    the FFT centre estimate at ``best = (h, nested Hopf level)``, sampled bracket beside it.
    """
    from perifem.accessibility.baseline3d import scan_family

    R = rot.super_fibonacci(n_rot)
    scan = scan_family("sphere_pacman", BASELINE_PARAMS, R, step)
    print(f"gmsh scan: I = {scan.inaccessibility:.4f}, {scan.seconds:.1f} s, {scan.extra}", flush=True)
    same = summary(accessibility_3d("sphere_pacman", h_same, rot.RotationSet(R, None, f"{n_rot} given"),
                                    params=BASELINE_PARAMS, symmetry=None, max_slack=0.0))
    ref = summary(accessibility_3d("sphere_pacman", best[0], best[1], params=BASELINE_PARAMS, max_slack=0.0))
    print(f"fft same rotations: I = {same['inaccessibility']:.4f} {same['seconds']:.1f} s; "
          f"best: I = {ref['inaccessibility']:.4f} {ref['sampled_bracket']} {ref['seconds']:.1f} s", flush=True)
    I_ref = ref["inaccessibility"]
    out = {"case": {"family": "sphere_pacman", "params": BASELINE_PARAMS, "rotations": n_rot,
                    "rotation_sampler": f"super_fibonacci({n_rot})", "scan_step": step},
           "gmsh_scan": {"inaccessibility": scan.inaccessibility, "seconds": scan.seconds,
                         "hull_volume": scan.hull_area, "grain_volume": scan.grain_area,
                         "error_vs_best": scan.inaccessibility - I_ref,
                         **{k: scan.extra[k] for k in ("placements", "tested", "free", "cutters", "failed",
                                                       "seconds_overlap", "seconds_cut")}},
           "fft_same_rotations": {"voxel_size": h_same, "inaccessibility": same["inaccessibility"],
                                  "sampled_bracket": same["sampled_bracket"], "seconds": same["seconds"],
                                  "error_vs_best": same["inaccessibility"] - I_ref,
                                  "lattice_translations_per_rotation": (2 * same["grid_size"] - 1) ** 3},
           "fft_best": {"voxel_size": best[0], "rotation_set": ref["rotation_set"], "rotations": ref["rotations"],
                        "inaccessibility": I_ref, "sampled_bracket": ref["sampled_bracket"], "seconds": ref["seconds"]}}
    out["time_ratio_scan_over_fft"] = scan.seconds / same["seconds"]
    out["seconds_per_placement_ratio"] = ((scan.seconds / max(scan.extra["placements"], 1))
                                          / (same["seconds"] / (n_rot * (2 * same["grid_size"] - 1) ** 3)))
    return out


def bracket_vs_cost(pairs: list[tuple[float, int]]) -> dict:
    """Section 2: sphere pacman 60 degrees at increasing (h, nested Hopf level) pairs.

    ``max_slack = 0``: the sampled bracket (translations certified, rotations as sampled); the
    certified bracket's lower end is 0 at these levels (the rotation slack ``2 rho sin(delta/2)``
    is a third of the grain or more), so its width is its upper end.
    """
    runs = []
    for h, level in pairs:
        r = summary(accessibility_3d("sphere_pacman", h, level, params=PARAMS, max_slack=0.0))
        lo, hi = r["sampled_bracket"]
        runs.append({"voxel_size": h, "level": level, "rotations": r["rotations"], "seconds": r["seconds"],
                     "inaccessibility": r["inaccessibility"], "sampled_bracket": [lo, hi], "sampled_width": hi - lo,
                     "certified_bracket": r["inaccessibility_bracket"],
                     "certified_width": r["inaccessibility_bracket"][1] - r["inaccessibility_bracket"][0],
                     "covering_radius_deg": math.degrees(r["covering_radius"]),
                     "rotation_slack_needed": 2 * math.sin(r["covering_radius"] / 2)})
        print(runs[-1], flush=True)
    # extrapolation (not measured): width ~ a * seconds^b fitted on the last three pairs
    t = np.log([r["seconds"] for r in runs[-3:]])
    fits = {}
    for key in ("sampled_width", "certified_width"):
        b, a = np.polyfit(t, np.log([r[key] for r in runs[-3:]]), 1)
        fits[key] = {"exponent": float(b), "extrapolated_width_at_3600s": float(np.exp(a + b * math.log(3600.0))),
                     "extrapolated_seconds_for_1e-3": float(np.exp((math.log(1e-3) - a) / b)) if b < 0 else None}
    return {"runs": runs, "extrapolation": fits,
            "note": "extrapolated, not measured: power law width = a * seconds^b through the last three pairs"}


def plot_bracket(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = data["runs"]
    sec = np.array([r["seconds"] for r in runs])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(sec, [r["sampled_width"] for r in runs], "o-", label="sampled bracket width")
    ax.loglog(sec, [r["certified_width"] for r in runs], "s-", label="certified bracket width")
    ax.loglog(sec, [r["inaccessibility"] for r in runs], "^-", label="centre I")
    for r in runs:
        ax.annotate(f"h={r['voxel_size']:g}, L{r['level']}", (r["seconds"], r["sampled_width"]), fontsize=7)
    tt = np.geomspace(sec[-3], 3600.0, 20)
    for key, style in (("sampled_width", "C0:"), ("certified_width", "C1:")):
        f = data["extrapolation"][key]
        w_last = runs[-1][key]
        ax.loglog(tt, w_last * (tt / sec[-1]) ** f["exponent"], style, label=f"{key} extrapolated")
    ax.axhline(1e-3, color="grey", lw=0.8, ls="--")
    ax.axvline(3600.0, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("total seconds (2 cores)")
    ax.set_ylabel("fraction of hull volume")
    ax.set_title("sphere pacman 60 deg: bracket width and centre I vs cost", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(res: dict) -> str:
    lines = ["# 3D accessibility benchmark (generated by experiments/bench/bench_accessibility_3d.py)\n"]
    if "bracket_vs_cost" in res:
        lines += ["## Bracket width vs cost (sphere pacman 60 deg, sampled bracket, max_slack = 0)\n",
                  "| h | Hopf levels | rotations | s | I (centre) | sampled bracket | width | certified width |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in res["bracket_vs_cost"]["runs"]:
            lo, hi = r["sampled_bracket"]
            lines.append(f"| {r['voxel_size']:g} | 0..{r['level']} | {r['rotations']} | {r['seconds']:.1f} | "
                         f"{r['inaccessibility']:.4f} | [{lo:.4f}, {hi:.4f}] | {r['sampled_width']:.4f} | "
                         f"{r['certified_width']:.4f} |")
        lines.append("\nExtrapolated (not measured; power law through the last three rows):\n")
        for k, f in res["bracket_vs_cost"]["extrapolation"].items():
            s1 = f["extrapolated_seconds_for_1e-3"]
            lines.append(f"- {k}: width ~ seconds^{f['exponent']:.2f}; at 3600 s ~ {f['extrapolated_width_at_3600s']:.4f}; "
                         f"1e-3 at ~ {'%.1e s' % s1 if s1 else 'never (not decreasing)'}")
    if "gmsh_scan_baseline" in res:
        b = res["gmsh_scan_baseline"]
        c, g, f, r = b["case"], b["gmsh_scan"], b["fft_same_rotations"], b["fft_best"]
        lines += [f"\n## Paper's Gmsh/OCC scan vs FFT (sphere pacman 90 deg, {c['rotations']} rotations)\n",
                  "| method | settings | I | error vs best | s |", "|---|---|---|---|---|",
                  f"| Gmsh/OCC scan | step {c['scan_step']}, {g['placements']} placements | {g['inaccessibility']:.4f} | "
                  f"{g['error_vs_best']:+.4f} | {g['seconds']:.1f} |",
                  f"| voxel FFT | h = {f['voxel_size']}, same rotations | {f['inaccessibility']:.4f} | "
                  f"{f['error_vs_best']:+.4f} | {f['seconds']:.1f} |",
                  f"| voxel FFT (best) | h = {r['voxel_size']}, {r['rotations']} rotations | {r['inaccessibility']:.4f} | "
                  f"ref. (sampled bracket [{r['sampled_bracket'][0]:.4f}, {r['sampled_bracket'][1]:.4f}]) | "
                  f"{r['seconds']:.1f} |",
                  f"\nTime ratio scan / FFT (same rotations): {b['time_ratio_scan_over_fft']:.1f}; per placement "
                  f"(the FFT tests {f['lattice_translations_per_rotation']} lattice translations per rotation): "
                  f"{b['seconds_per_placement_ratio']:.2e}."]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-256", action="store_true")
    ap.add_argument("--sections", default="grids,bracket,baseline",
                    help="comma list of grids, bracket, baseline; results of the others are kept from the JSON")
    a = ap.parse_args()
    todo = set(a.sections.split(","))
    res = json.loads(OUT.read_text()) if OUT.exists() else {}
    res.update({"machine": platform.processor() or platform.machine(), "cores_used": 2})
    if "grids" in todo:
        surf = family_surface("sphere_pacman", PARAMS)
        res["surface_triangles"] = len(surf.triangles)
        grids = []
        for n, br, k, fine in ((64, True, 4, 2), (64, False, 4, 2), (128, True, 2, 2), (128, False, 2, 2)):
            grids.append(per_rotation(surf, n, br, k, fine))
            print(grids[-1], flush=True)
        if not a.skip_256:
            grids.append(per_rotation(surf, 256, False, 1, 2))
            print(grids[-1], flush=True)
        res["per_rotation"] = grids
    if "bracket" in todo:
        res["bracket_vs_cost"] = bracket_vs_cost(BRACKET_PAIRS)
        plot_bracket(res["bracket_vs_cost"], OUT.with_name("accessibility_3d_bracket.png"))
    if "baseline" in todo:
        res["gmsh_scan_baseline"] = baseline_vs_fft(0.5, 2, 0.05, (0.05, 1))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=1, default=float))
    OUT.with_suffix(".md").write_text(markdown(res))


if __name__ == "__main__":
    main()
