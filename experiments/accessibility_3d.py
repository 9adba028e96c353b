# %% [markdown]
# # 3D accessibility of grains on voxel grids
#
# **Question.** How much of a 3D grain's convex hull can an identical copy reach, and how sure
# is each number? The paper's 3D study (Section 4) scanned translated and rotated copies of a
# sphere pacman with Gmsh booleans and reported only qualitative pictures. Here the same metric
# is computed with `perifem.accessibility.fft3d` (voxel FFT correlations): per rotation sampled
# uniformly on SO(3) (Hopf grid, Yershova et al. 2010), the colliding translations of the copy
# are one float64 FFT cross-correlation, the covered voxels one FFT convolution, and the union
# over rotations is the accessible region. Each value comes with a bracket: the upper end of I
# is certified for any rotation sample (outer/inner voxel sets); the lower end is certified only
# when the rotation covering radius is small, which in 3D needs far more rotations than are
# affordable (level 0 of the Hopf grid covers within ~55 degrees), so the lower end reported in
# sections 1-3 is the *sampled* one (translations certified, rotations as sampled). Section 4
# asks for the bracket that holds for every rotation (`perifem.accessibility.certified3d`).
#
#     .venv/bin/python experiments/accessibility_3d.py [--quick] [--certified SECONDS]
#
# writes everything to `experiments/results/accessibility_3d/`: `summary.json`, a markdown
# table `summary.md`, PNG slices and XDMF voxel fields (open the `.xdmf` in ParaView) of the
# pacman study, and `convergence.png` (error against cost in h and in rotation count).

# %%
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from perifem.accessibility import rotations as rot  # noqa: E402
from perifem.accessibility.certified3d import certified_3d  # noqa: E402
from perifem.accessibility.cli3d import summary, write_slices, write_xdmf  # noqa: E402
from perifem.accessibility.fft3d import accessibility_3d  # noqa: E402
from perifem.accessibility.result import AccessibilityResult  # noqa: E402
from perifem.accessibility.voxel import family_surface  # noqa: E402

OUT = Path(__file__).parent / "results" / "accessibility_3d"


def run(family: str, params: dict, h: float, rotations: Any, **kw: Any) -> tuple[dict, AccessibilityResult]:
    """One computation, its JSON summary (plus where the inaccessible volume sits).

    ``max_slack = 0``: the rotation-certified upper cover is skipped (at the affordable Hopf
    levels its slack e ~ 0.5 rho makes the certified lower end of I zero, and its wide bands
    cost 5x); the upper cover then certifies translations only (the sampled bracket).
    """
    kw.setdefault("max_slack", 0.0)
    res = accessibility_3d(family, h, rotations, params=params, **kw)
    d = summary(res)
    d.update(family=family, params={k: (v if isinstance(v, (int, float)) else str(v)) for k, v in params.items()})
    inacc = res.inaccessible
    if inacc.any():  # centroid and radial extent of the inaccessible voxels
        g = res.extra["grid"]
        idx = np.argwhere(inacc)
        xyz = g.coords[idx]
        w = res.extra["hull_weight"][inacc]
        d["inaccessible_centroid"] = ((xyz * w[:, None]).sum(0) / w.sum()).tolist()
        d["inaccessible_max_axis_distance"] = float(np.hypot(xyz[:, 0], xyz[:, 1]).max())
    return d, res


# %% [markdown]
# ## 1. The paper's sphere pacman at mouth 45, 60, 90 degrees
#
# The pacman is the unit ball minus a wedge of dihedral angle `mouth` about the z axis. Its
# sharpest convex edge is the 90-degree edge where a flat face of the mouth meets the sphere,
# so (as in 2D) a copy cannot reach into the apex of a mouth narrower than 90 degrees: the
# inaccessible volume sits in the mouth, along the z axis (the wedge's edge), tapering towards
# the poles. At 90 degrees the 2D argument gives I = 0; in 3D the copy's edge is curved (a
# half circle of radius 1) and cannot lie along the straight apex line, so a thin sliver stays.

# %%
def pacman_study(h: float, level: int) -> list[dict]:
    rows = []
    for mouth in (45, 60, 90):
        d, res = run("sphere_pacman", {"mouth": f"{mouth}deg"}, h, level)
        rows.append(d)
        write_slices(OUT / f"pacman_{mouth}.png", res,
                     title=f"sphere pacman, mouth {mouth} deg: I = {res.inaccessibility:.4f} "
                           f"(sampled bracket [{d['sampled_bracket'][0]:.4f}, {d['sampled_bracket'][1]:.4f}])")
        write_xdmf(OUT / f"pacman_{mouth}", res)
        print(f"pacman {mouth}: I = {d['inaccessibility']:.4f} {d['sampled_bracket']} {d['seconds']:.0f} s", flush=True)
    return rows


# %% [markdown]
# ## 2. Dumbbell and branched grains as parameter sweeps
#
# Polyhedral grains have exact face-to-face contacts at the cube rotations (the dumbbell's
# plates and neck and the branched cube's prisms are axis-aligned), which a uniform sample
# misses; as in 2D (critical angles) they are added as `extra_rotations`.

# %%
SWEEPS = {
    "dumbbell": ("neck", [0.6, 1.0, 1.4], {}),
    "branched_cube": ("length", [0.9, 1.0, 1.2], {"n_branches": 6}),
    "branched_sphere": ("cap_angle", ["15deg", "25deg", "40deg"], {"n_branches": 6}),
}


def sweeps(h: float, level: int, quick: bool) -> list[dict]:
    rows = []
    crit = rot.octahedral_group()
    for fam, (name, values, base) in SWEEPS.items():
        for v in values[:2] if quick else values:
            p = dict(base, **{name: v})
            d, _ = run(fam, p, h, level, extra_rotations=crit)
            rows.append(d)
            print(f"{fam} {name}={v}: I = {d['inaccessibility']:.4f} {d['sampled_bracket']} {d['seconds']:.0f} s",
                  flush=True)
    return rows


# %% [markdown]
# ## 3. Convergence: error against cost in h and in rotation count
#
# Reference: the finest run (smallest h, most rotations). In h the centre estimate and the
# sampled bracket are shown; in rotations the upper end of I decreases monotonically on the
# nested Hopf grids.

# %%
def convergence(hs: list[float], level_h: int, h_rot: float, rot_specs: list) -> dict:
    by_h = []
    for h in hs:
        d, _ = run("sphere_pacman", {"mouth": "60deg"}, h, level_h)
        by_h.append(d)
        print(f"h = {h}: I = {d['inaccessibility']:.4f} {d['sampled_bracket']} {d['seconds']:.0f} s", flush=True)
    by_r = []
    for spec in rot_specs:
        d, _ = run("sphere_pacman", {"mouth": "60deg"}, h_rot, spec)
        d["rotation_spec"] = str(spec)
        by_r.append(d)
        print(f"rotations {spec}: I = {d['inaccessibility']:.4f} {d['sampled_bracket']} {d['seconds']:.0f} s",
              flush=True)
    return {"by_h": by_h, "by_rotations": by_r}


def plot_convergence(conv: dict) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axes[0], "by_h", "voxel size"), (axes[1], "by_rotations", "rotations")):
        rows = conv[key]
        ref = rows[-1]["inaccessibility"]
        cost = [r["seconds"] for r in rows]
        err = [abs(r["inaccessibility"] - ref) for r in rows[:-1]]
        width = [r["sampled_bracket"][1] - r["sampled_bracket"][0] for r in rows]
        ax.loglog(cost[:-1], np.maximum(err, 1e-5), "o-", label="|I - I_ref| (centre)")
        ax.loglog(cost, width, "s--", label="sampled bracket width")
        for r, c in zip(rows, cost):
            tag = f"h={r['voxel_size']:g}" if key == "by_h" else f"{r['rotations']}"
            ax.annotate(tag, (c, r["sampled_bracket"][1] - r["sampled_bracket"][0]), fontsize=7)
        ax.set_xlabel("seconds (2 cores)")
        ax.set_ylabel("error in I")
        ax.set_title(f"sphere pacman 60 deg: convergence in {label}", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "convergence.png", dpi=110)
    plt.close(fig)


# %% [markdown]
# ## 4. The certified bracket
#
# Sections 1-3 bound I from above for the rotations sampled; nothing there bounds it from
# below. `certified_3d` bounds it for *every* rotation by branch and bound over cells of SO(3)
# (a cell of half-side sigma moves a point at radius r by at most 2 r sin(min(sqrt(3) sigma,
# pi)/2)), adds the face-to-face poses of the mouth's flat walls as exact samples, and refines
# the voxels of the undecided band. The width is split into a voxel part and a rotation part, so
# the next step is clear. With `--certified SECONDS` the sphere pacman at 60 degrees gets that
# many wall seconds of branch and bound (on the ranks of `mpirun`), then the band refined 3x.

# %%
def certified_study(seconds: float, h: float, refine: int) -> dict:
    """Certified bracket of the sphere pacman at 60 degrees within ``seconds`` of branch and bound."""
    comm = None
    try:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None
    except ImportError:
        pass
    res = certified_3d("sphere_pacman", h, width=0.01, max_seconds=seconds, params={"mouth": "60deg"},
                       refine=refine, comm=comm)
    d = summary(res)
    d.update(family="sphere_pacman", params={"mouth": "60deg"}, refine=refine)
    lo, hi = d["inaccessibility_bracket"]
    print(f"certified: I in [{lo:.4f}, {hi:.4f}], width {hi - lo:.4f} (voxel {d['width_voxel']:.4f}, "
          f"rotation {d['width_rotation']:.4f}), {d['seconds']:.0f} s", flush=True)
    return d


def certified_table(d: dict) -> str:
    lo, hi = d["inaccessibility_bracket"]
    w = d["work"]
    return ("| h | fine h | cells | supersets | bracket | width (voxel + rotation) | s |\n|---|---|---|---|---|---|---|\n"
            f"| {d['voxel_size']:g} | {w.get('fine_voxel_size') or d['voxel_size']:g} | {w['cells_evaluated']} | "
            f"{w['supersets']} | [{lo:.4f}, {hi:.4f}] | {hi - lo:.4f} ({d['width_voxel']:.4f} + "
            f"{d['width_rotation']:.4f}) | {d['seconds']:.0f} |\n")


# %% [markdown]
# ## Tables and the run

# %%
def table(rows: list[dict]) -> str:
    lines = ["| family | params | h | rotations | I (centre) | sampled bracket | A | c mean | s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lo, hi = r["sampled_bracket"]
        lines.append(f"| {r['family']} | {r['params']} | {r['voxel_size']:g} | {r['rotations']} | "
                     f"{r['inaccessibility']:.4f} | [{lo:.4f}, {hi:.4f}] | {r['accessibility']:.4f} | "
                     f"{r['angular_coverage']:.3f} | {r['seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description="3D accessibility study (sphere pacman, sweeps, convergence)")
    ap.add_argument("--quick", action="store_true", help="coarse settings (a few minutes)")
    ap.add_argument("--certified", type=float, default=None, metavar="SECONDS",
                    help="also the certified bracket of the sphere pacman 60 deg, this many seconds of branch and bound")
    ap.add_argument("--certified-voxel-size", type=float, default=0.1, help="coarse voxel of the certified run")
    ap.add_argument("--certified-refine", type=int, default=3, help="odd voxel refinement of its undecided band")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    family_surface("sphere_pacman")  # warm up gmsh
    if a.quick:
        pac = pacman_study(0.08, 0)
        sw = sweeps(0.08, 0, True)
        conv = convergence([0.12, 0.09, 0.07], 0, 0.1, [0, 1])
    else:
        pac = pacman_study(0.05, 1)
        sw = sweeps(0.035, 0, False)
        conv = convergence([0.1, 0.07, 0.05, 0.035], 0, 0.08, [0, 1, "fibonacci:1200"])
    plot_convergence(conv)
    out = {"pacman": pac, "sweeps": sw, "convergence": conv}
    if a.certified is not None:
        out["certified"] = certified_study(a.certified, a.certified_voxel_size, a.certified_refine)
    out["seconds"] = time.perf_counter() - t0
    (OUT / "summary.json").write_text(json.dumps(out, indent=1, default=float))
    md = ["# 3D accessibility (generated by experiments/accessibility_3d.py)\n",
          "## Sphere pacman\n", table(pac), "\n## Sweeps\n", table(sw),
          "\n## Convergence in h (nested Hopf level 0)\n", table(conv["by_h"]),
          "\n## Convergence in rotations\n", table(conv["by_rotations"])]
    if "certified" in out:
        md += ["\n## Certified bracket, sphere pacman 60 deg\n", certified_table(out["certified"])]
    (OUT / "summary.md").write_text("".join(md))
    print(f"done in {out['seconds']:.0f} s")


# %%
if __name__ == "__main__":
    main()
