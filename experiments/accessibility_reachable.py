# %% [markdown]
# # Reachable accessibility and the contact-effective shape
#
# Two refinements of the paper's accessibility (Definition 5), both reported beside it:
#
# 1. **Reachable accessibility.** Definition 5 counts every non-overlapping placement of a copy,
#    including pockets that a copy could never reach by a continuous rigid motion from far away.
#    `perifem.accessibility.reachable` keeps only the free configurations (x, y, theta) connected
#    to infinity, with certified lower and upper bounds from inner/outer rasterizations per
#    angular slab. Where the two differ, interlocked placements exist that cannot be assembled.
# 2. **Contact-effective shape.** Node-to-node contact of radius Rc keeps grain surfaces about
#    Rc apart, so a bulk simulation sees roughly D ⊕ disk(Rc/2). With h = 0.1 (nominal units:
#    1e-4 m on 1 mm grains) and Rc = 0.95 h, the offset is 0.0475.
#
#     .venv/bin/python experiments/accessibility_reachable.py
#
# writes `experiments/results/accessibility_reachable/{summary.json,summary.md,unreachable.png}`.


# %%
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from perifem.accessibility.exact import accessibility_family  # noqa: E402
from perifem.accessibility.reachable import reachable_accessibility  # noqa: E402
from perifem.shapes import get_family  # noqa: E402

OUT = Path(__file__).parent / "results" / "accessibility_reachable"
PIXEL = 0.02
CASES = [("cshape", {"mouth": "30deg"}), ("cshape", {"mouth": "40deg"}), ("pacman", {"mouth": "60deg"}),
         ("cross", {"hook": 1.0})]
OFFSET = 0.95 * 0.1 / 2


# %% [markdown]
# ## Reachable accessibility beside the paper's A (certified brackets, pixel 0.02)


# %%
def reachable_rows() -> tuple[list[dict], dict]:
    """Per case: A exact, the certified brackets of A and of the reachable A; and each case's result."""
    rows, masks = [], {}
    for family, params in CASES:
        fam = get_family(family)
        checked = fam.resolve(params)
        r = reachable_accessibility(fam.make(checked, resolution=128), pixel=PIXEL, symmetry=fam.symmetry(checked) or 1)
        exact = accessibility_family(family, params, coverage=False)
        label = f"{family} " + ", ".join(f"{k}={v}" for k, v in params.items())
        rows.append({"case": label, "A_exact": exact.accessibility, "A_bracket": r.accessibility_bracket,
                     "A_reach_bracket": r.reachable_bracket, "certified_difference": r.certified_difference,
                     "seconds": r.seconds})
        masks[label] = r
    return rows, masks


# %% [markdown]
# ## Inaccessibility of the grain and of its contact-effective shape


# %%
def offset_rows() -> list[dict]:
    """I of crosses by hook, of the grain and of the grain dilated by OFFSET, with their brackets."""
    rows = []
    for hook in (0.5, 0.75, 1.0, 1.25, 1.5):
        plain = accessibility_family("cross", {"hook": hook}, coverage=False)
        grown = accessibility_family("cross", {"hook": hook}, coverage=False, offset=OFFSET)
        rows.append({"hook": hook, "I": plain.inaccessibility, "I_bracket": plain.inaccessibility_bracket,
                     "I_offset": grown.inaccessibility, "I_offset_bracket": grown.inaccessibility_bracket})
    return rows


# %% [markdown]
# ## Tables and the picture of the unreachable placements


# %%
def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    reach, masks = reachable_rows()
    offsets = offset_rows()
    (OUT / "summary.json").write_text(json.dumps({"pixel": PIXEL, "offset": OFFSET, "reachable": reach,
                                                  "offset_shape": offsets}, indent=2))
    lines = ["| case | A exact | A certified (FFT) | A_reach certified | certainly accessible but unreachable |",
             "|---|---|---|---|---|"]
    for r in reach:
        lo, hi = r["A_bracket"]
        rlo, rhi = r["A_reach_bracket"]
        lines.append(f"| {r['case']} | {r['A_exact']:.4f} | [{lo:.4f}, {hi:.4f}] | [{rlo:.4f}, {rhi:.4f}] | "
                     f"{r['certified_difference']:.4f} |")
    lines += ["", f"| cross hook | I of D [bracket] | I of D ⊕ disk({OFFSET:.4g}) [bracket] |", "|---|---|---|"]
    for r in offsets:
        lines.append(f"| {r['hook']:g} | {r['I']:.4f} [{r['I_bracket'][0]:.4f}, {r['I_bracket'][1]:.4f}] | "
                     f"{r['I_offset']:.4f} [{r['I_offset_bracket'][0]:.4f}, {r['I_offset_bracket'][1]:.4f}] |")
    (OUT / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    fig, axes = plt.subplots(1, len(masks), figsize=(3.2 * len(masks), 3.4))
    for ax, (label, r) in zip(axes, masks.items()):
        c = r.grid.coords
        extent = [c[0], c[-1], c[0], c[-1]]
        ax.imshow(r.accessible_lower, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=2.5)
        ax.imshow(np.ma.masked_where(~r.unreachable, r.unreachable), origin="lower", extent=extent,
                  cmap="autumn", alpha=0.9)
        ax.set_title(label, fontsize=8)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.suptitle("grey: certainly accessible (paper's A); red: certainly unreachable from outside", fontsize=8)
    fig.savefig(OUT / "unreachable.png", dpi=120, bbox_inches="tight")


if __name__ == "__main__":
    main()
