"""What every run reports: bulk heights, PNG snapshots, provenance."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI


def heights(x: np.ndarray, volume: np.ndarray, floor: float, comm: MPI.Comm) -> tuple[float, float]:
    """Maximum node height and the volume-weighted 95th percentile height (m) above ``floor``.

    Parameters
    ----------
    x : ndarray (n, dim)
        Node positions of this rank (m); the height is the last coordinate.
    volume : ndarray (n,)
        Nodal volumes (weights).
    """
    zs = comm.gather(x[:, -1] - floor, root=0)
    ws = comm.gather(volume, root=0)
    out = None
    if comm.rank == 0:
        z_all, w_all = np.concatenate(zs), np.concatenate(ws)
        order = np.argsort(z_all)
        cw = np.cumsum(w_all[order])
        p95 = float(z_all[order][np.searchsorted(cw, 0.95 * cw[-1])])
        out = (float(z_all.max()), p95)
    return comm.bcast(out, root=0)


def snapshot(path: Path, x: np.ndarray, grain: np.ndarray, title: str, comm: MPI.Comm) -> None:
    """PNG of the nodes coloured by grain (2D; gathered to rank 0)."""
    xs = comm.gather(x, root=0)
    gs = comm.gather(grain, root=0)
    if comm.rank != 0 or x.shape[1] != 2:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, g = np.vstack(xs), np.concatenate(gs)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.scatter(x[:, 0] * 1e3, x[:, 1] * 1e3, s=1.0, c=g % 10, cmap="tab10", linewidths=0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def provenance(scene: Any, comm: MPI.Comm) -> dict:
    """Versions, scene file, seed and rank count for summary.json."""
    import dolfinx
    import petsc4py

    import perifem

    return {"perifem": perifem.__version__, "dolfinx": dolfinx.__version__, "petsc4py": petsc4py.__version__,
            "numpy": np.__version__, "scene": str(scene.source), "seed": scene.packing.seed, "ranks": comm.size}
