"""PNG pictures of a 3D packing: a perspective view and a vertical slice, nodes coloured by grain.

The left panel is a perspective view of every node; the right one the vertical slice through the
middle of the packing at y = (ymin + ymax) / 2: the nodes within a slab of half-thickness
``slab`` (default: 1.5 median nearest-node distances) of that plane, seen along y. Colours cycle
through matplotlib's ``tab10`` by grain index, in both panels alike.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def slice_slab(x: np.ndarray) -> float:
    """Default half-thickness (m) of the slice: 1.5 median nearest-node distances."""
    if len(x) < 2:
        return float("inf")
    d, _ = cKDTree(x).query(x, k=2)
    return 1.5 * float(np.median(d[:, 1]))


def picture_3d(path: Path, x: np.ndarray, grain: np.ndarray, title: str, slab: float | None = None) -> Path:
    """Write the two-panel PNG of nodes ``x`` (n, 3) m with grain ids ``grain`` (n,); returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, grain = np.asarray(x, float), np.asarray(grain)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"node positions have shape {x.shape}; expected (n, 3)")
    colour = grain % 10
    mm = x * 1e3
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d", proj_type="persp")
    ax.scatter(mm[:, 0], mm[:, 1], mm[:, 2], s=3.0, c=colour, cmap="tab10", vmin=0, vmax=9, linewidths=0)
    lo, hi = mm.min(0), mm.max(0)
    ax.set_box_aspect(np.maximum(hi - lo, 1e-9 * (hi - lo).max()))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("perspective")
    y0 = 0.5 * (x[:, 1].min() + x[:, 1].max())
    half = slice_slab(x) if slab is None else slab
    cut = np.abs(x[:, 1] - y0) <= half
    side = fig.add_subplot(1, 2, 2)
    side.scatter(mm[cut, 0], mm[cut, 2], s=8.0, c=colour[cut], cmap="tab10", vmin=0, vmax=9, linewidths=0)
    side.set_aspect("equal")
    side.set_xlabel("x (mm)")
    side.set_ylabel("z (mm)")
    side.set_title(f"slice y = {y0 * 1e3:.3g} mm (+-{half * 1e3:.2g} mm)")
    fig.suptitle(title)
    fig.subplots_adjust(wspace=0.45)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return Path(path)
