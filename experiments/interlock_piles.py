# %% [markdown]
# # Kinematic interlocking on settled piles: how many grains get a verdict, and at what cost
#
# Settles small piles of the settling study's grains with the rigid model (30 grains, the study's
# box and contact settings), keeps their scenes and final placements under
# `experiments/results/interlock/<case>/`, and runs the escape tests of
# `perifem.measures.interlock` on them: every grain against its neighbours within the contact
# radius and the walls (`locked_grains`), and every hull-overlap pair (`interlocked_pairs`).
# Counts of each verdict and the seconds they took go to `experiments/results/interlock/verdicts.json`.
#
#     .venv/bin/python experiments/interlock_piles.py            # settle (if not there) and measure
#     .venv/bin/python experiments/interlock_piles.py --resettle # settle again
#
# `verdicts_before_78b2ee0.json` is the same measure with the package of commit 78b2ee0 (free only
# by a straight translation), run back to back with `verdicts.json` on the same loaded machine:
#
#     git archive 78b2ee0 perifem | tar -x -C /tmp/before
#     PYTHONPATH=/tmp/before .venv/bin/python experiments/interlock_piles.py --out /tmp/before.json

# %%
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import perifem.studies.settling as ss
from perifem.contact.law import laws_from_scene
from perifem.io.provenance import code_version
from perifem.measures import grain_polygons
from perifem.measures.contacts import scene_planes
from perifem.measures.interlock import VERDICTS, interlocked_pairs, locked_grains
from perifem.scene.load import load_scene
from perifem.solver.build import _outline, read_placement, reference_mesh
from perifem.solver.run import run_scene

ROOT = Path(__file__).resolve().parents[1]

OUT = ROOT / "experiments" / "results" / "interlock"
WORK = ROOT / "results" / "interlock"
CROSS = (("arm", 1.0), ("width", 0.25))
CASES = ((ss.Shape("cross", "hook", 0.5, CROSS), 2),
         (ss.Shape("cshape", "mouth", 30 * ss.DEG, (("inner", 0.75),)), 1),
         (ss.Shape("pacman", "mouth", 60 * ss.DEG), 1))


# %% [markdown]
# ## The piles
#
# Each case is one settled pile of the settling study's scene (rigid grains), settled once and
# kept: its scene and final placement are committed beside the verdicts.

# %%


def case_name(shape: ss.Shape, seed: int) -> str:
    return f"{shape.slug}_seed{seed}"


def settle(shape: ss.Shape, seed: int) -> Path:
    """Settle one pile (rigid model, no pictures); copy its scene and final placement under OUT."""
    folder = WORK / case_name(shape, seed)
    folder.mkdir(parents=True, exist_ok=True)
    text = ss.scene_toml(shape, ss.Settings(), seed).replace("png = true", "png = false")
    (folder / "scene.toml").write_text(text.replace("xdmf = true", "xdmf = false"))
    summary = run_scene(load_scene(folder / "scene.toml"), folder, quiet=True)
    if not summary.get("settled"):
        raise RuntimeError(f"{folder}: the pile did not settle")
    keep = OUT / case_name(shape, seed)
    keep.mkdir(parents=True, exist_ok=True)
    for name in ("scene.toml", "final_g.csv"):
        shutil.copy(folder / name, keep / name)
    return keep


def pile(folder: Path):
    """Grain outlines (the meshed outline placed at the final poses), contact radius and walls."""
    scene = load_scene(folder / "scene.toml")
    [grain] = scene.grains
    pos, rot, _ = read_placement(folder / "final_g.csv", 2)
    polygons = grain_polygons(_outline(reference_mesh(grain)), rot, pos)
    return polygons, laws_from_scene(scene)[0].max_rc, scene_planes(scene.walls, scene.packing.container)


# %% [markdown]
# ## The verdicts
#
# Every grain is tested against its neighbours within the contact radius and the walls, every
# hull-overlap pair against each other: free, locked (interlocked) or undetermined, with the
# seconds each test took.

# %%
def measure(folder: Path, refine: int) -> dict:
    polygons, rc, walls = pile(folder)
    t0 = time.perf_counter()
    grains = locked_grains(polygons, rc, walls=walls, refine=refine)
    t1 = time.perf_counter()
    pairs = interlocked_pairs(polygons, refine=refine)
    t2 = time.perf_counter()
    return {"grains": len(polygons), "contact_radius": rc, "refine": refine,
            "grain_verdicts": {v: int(np.count_nonzero(grains.verdict == v)) for v in VERDICTS},
            "grain_seconds": t1 - t0,
            "pairs": len(pairs.pairs),
            "pair_verdicts": {v: int(np.count_nonzero(pairs.verdict == v)) for v in VERDICTS},
            "pair_seconds": t2 - t1,
            "verdict_per_grain": grains.verdict.tolist()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resettle", action="store_true", help="settle the piles again")
    parser.add_argument("--refine", type=int, default=2, help="pixel halvings of the escape tests")
    parser.add_argument("--out", type=Path, default=OUT / "verdicts.json")
    args = parser.parse_args()
    results = {}
    for shape, seed in CASES:
        folder = OUT / case_name(shape, seed)
        if args.resettle or not (folder / "final_g.csv").exists():
            settle(shape, seed)
        results[case_name(shape, seed)] = r = measure(folder, args.refine)
        print(case_name(shape, seed), r["grain_verdicts"], f"{r['grain_seconds']:.1f} s",
              r["pair_verdicts"], f"{r['pair_seconds']:.1f} s", flush=True)
    args.out.write_text(json.dumps({"code": code_version(), "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
