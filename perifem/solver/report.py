"""What every run reports: bulk heights, PNG snapshots, provenance."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from perifem.io.pictures3d import picture_3d
from perifem.solver.vertical import Vertical


def heights(x: np.ndarray, volume: np.ndarray, vertical: Vertical, comm: MPI.Comm) -> tuple[float, float]:
    """Maximum node height and the volume-weighted 95th percentile height (m) above the floor (both
    NaN without nodes, e.g. a scene whose only grains are kinematic).

    Parameters
    ----------
    x : ndarray (n, dim)
        Node positions of this rank (m).
    volume : ndarray (n,)
        Nodal volumes (weights).
    vertical : Vertical
        The scene's vertical axis and floor (:mod:`perifem.solver.vertical`).
    """
    zs = comm.gather(vertical.height(x), root=0)
    ws = comm.gather(volume, root=0)
    out = None
    if comm.rank == 0:
        z_all, w_all = np.concatenate(zs), np.concatenate(ws)
        out = (math.nan, math.nan)
        if len(z_all):
            order = np.argsort(z_all)
            cw = np.cumsum(w_all[order])
            out = (float(z_all.max()), float(z_all[order][np.searchsorted(cw, 0.95 * cw[-1])]))
    return comm.bcast(out, root=0)


def snapshot(path: Path, x: np.ndarray, grain: np.ndarray, title: str, comm: MPI.Comm) -> None:
    """PNG of the nodes coloured by grain (gathered to rank 0; 3D: :func:`perifem.io.pictures3d.picture_3d`)."""
    xs = comm.gather(x, root=0)
    gs = comm.gather(grain, root=0)
    if comm.rank != 0:
        return
    if x.shape[1] == 3:
        picture_3d(path, np.vstack(xs), np.concatenate(gs), title)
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


def provenance(scene: Any, comm: MPI.Comm, code: dict) -> dict:
    """Versions, code commit (``code``: :func:`perifem.io.provenance.code_version` as recorded when
    the run started, before any result was written), scene file
    (its text and digest, and the digests of the placement files it names), seed and rank count for
    summary.json (:mod:`perifem.io.provenance`)."""
    import dolfinx
    import petsc4py

    import perifem
    from perifem.io.provenance import file_digest

    source = Path(str(scene.source))
    inputs = {str(g.placement): file_digest(g.placement) for g in scene.grains
              if g.placement is not None and Path(g.placement).is_file()}
    return {"perifem": perifem.__version__, "dolfinx": dolfinx.__version__, "petsc4py": petsc4py.__version__,
            "numpy": np.__version__, "code": code, "scene": str(scene.source),
            "scene_sha256": file_digest(source) if source.is_file() else None,
            "scene_text": source.read_text() if source.is_file() else None, "placement_sha256": inputs,
            "overrides": list(scene.overrides), "seed": scene.packing.seed, "ranks": comm.size}


class SettleWatch:
    """Settling: every grain's rigid-body kinetic energy below ``tolerance`` (J) for ``window`` (s).

    ``tolerance = None`` never settles (the run goes to its end time).
    """

    def __init__(self, tolerance: float | None, window: float) -> None:
        self.tolerance, self.window = tolerance, window
        self.calm_since: float | None = None
        self.settled = False

    def update(self, t: float, max_grain_energy) -> bool:
        """Record the state at time ``t`` (s); ``max_grain_energy()`` is called (collective) only
        when a tolerance is set. Returns whether the packing has settled."""
        if self.tolerance is None:
            return False
        if max_grain_energy() < self.tolerance:
            self.calm_since = t if self.calm_since is None else self.calm_since
        else:
            self.calm_since = None
        self.settled = self.calm_since is not None and t - self.calm_since >= self.window
        return self.settled

    def message(self, t: float) -> str:
        """The log line of a settled run."""
        return (f"settled at t = {t:.6g} s (every grain's rigid-body KE < {self.tolerance:g} J "
                f"for {self.window:g} s)")


def progress(step: int, n_steps: int, t: float, kinetic: float, contacts: float, elapsed: float,
             leg: tuple[int, float] = (0, 0.0), t_end: float = math.inf) -> str:
    """One progress line: step, simulated time (s), kinetic energy (J), contacts, ETA (s).

    ``elapsed`` (s) is the wall time since the step and simulated time ``leg`` this leg of the run
    started from (a resumed run's checkpoint). The ETA is the sooner of the end by steps (at the
    leg's mean cost per step) and by ``t_end`` (at its mean simulated time per wall second: an
    adaptive step's run reaches ``t_end`` long before its step budget).
    """
    steps, simulated = step - leg[0], t - leg[1]
    eta = elapsed / steps * (n_steps - step) if steps > 0 else math.inf
    if simulated > 0 and math.isfinite(t_end):
        eta = min(eta, elapsed / simulated * max(t_end - t, 0.0))
    return f"step {step}/{n_steps} t = {t:.6g} s KE = {kinetic:.4g} J contacts = {contacts:g} ETA {eta:.0f} s"


class WallHistory:
    """Reaction force (N; N per unit thickness in 2D) on each wall at every output step."""

    def __init__(self, names: list[str], dim: int) -> None:
        self.names, self.dim = list(names), dim
        self.rows: list[list[float]] = []

    def record(self, step: int, t: float, reactions: np.ndarray) -> None:
        """One row: step, time (s) and the reactions (n_walls, dim), already reduced over ranks."""
        self.rows.append([step, t, *np.asarray(reactions, float).reshape(-1).tolist()])

    def write_csv(self, path: Path, comm: MPI.Comm) -> None:
        """``walls.csv`` with columns step, time, NAME_fx, NAME_fy[, NAME_fz] (rank 0)."""
        if comm.rank != 0 or not self.names:
            return
        axes = "xyz"[: self.dim]
        header = ["step", "time"] + [f"{n}_f{a}" for n in self.names for a in axes]
        lines = [",".join(header)] + [",".join(f"{v:.10g}" for v in row) for row in self.rows]
        Path(path).write_text("\n".join(lines) + "\n")


def run_length(time_settings: Any, dt: float, max_steps: int | None) -> int:
    """Steps of a run: ``time.steps`` or ``t_end / dt`` (rounded up), capped by ``max_steps``."""
    n = time_settings.steps or math.ceil(time_settings.t_end / dt - 1e-9)
    return n if max_steps is None else min(n, max_steps)


def bulk_summary(scene: Any, x: np.ndarray, volume: np.ndarray, initial: tuple[float, float],
                 comm: MPI.Comm) -> dict:
    """Heights, height changes (initial - final) and packing fractions for summary.json.

    The packing fraction is the grain volume over the container's horizontal extent times the
    maximum node height above the floor (one grain on top changes it; the bulk-window fraction and
    the height it gives are ``packing_fraction_window`` and ``height_window`` of
    :func:`perifem.measures.summary.pile_measures`). Heights are along the scene's vertical
    (:class:`~perifem.solver.vertical.Vertical`: against gravity).
    """
    vertical = Vertical.of_scene(scene)
    final = heights(x, volume, vertical, comm)
    width = vertical.horizontal_extent(scene.packing.container)
    total = comm.allreduce(float(volume.sum()), op=MPI.SUM)
    return {"height_max": final[0], "height_p95": final[1], "height_max_initial": initial[0],
            "height_p95_initial": initial[1], "height_change": initial[0] - final[0],
            "height_change_p95": initial[1] - final[1], "packing_fraction": total / (width * final[0]),
            "packing_fraction_initial": total / (width * initial[0])}


def run_logger(comm: MPI.Comm, quiet: bool):
    """``log(message)``: a ``perifem run:`` line on stderr from rank 0, nothing when quiet."""
    import sys

    if comm.rank != 0 or quiet:
        return lambda message: None
    return lambda message: print(f"perifem run: {message}", file=sys.stderr, flush=True)


class GrainHistory:
    """Centre position and velocity of every grain at each output step (small scenes).

    Written as ``grains.csv`` with columns step, time, grain, x, y[, z], vx, vy[, vz]; kept only
    for scenes of at most ``limit`` grains.
    """

    def __init__(self, n_grains: int, dim: int, limit: int = 100) -> None:
        self.active, self.dim = n_grains <= limit, dim
        self.rows: list[np.ndarray] = []

    def record(self, step: int, t: float, centres: np.ndarray, velocities: np.ndarray) -> None:
        """One block of rows (one per grain)."""
        if self.active:
            n = len(centres)
            self.rows.append(np.column_stack([np.full(n, step), np.full(n, t), np.arange(n), centres, velocities]))

    def write_csv(self, path: Path, comm: MPI.Comm) -> None:
        """``grains.csv`` (rank 0)."""
        if comm.rank != 0 or not self.active or not self.rows:
            return
        axes = "xyz"[: self.dim]
        header = ",".join(["step", "time", "grain", *axes, *(f"v{a}" for a in axes)])
        np.savetxt(path, np.vstack(self.rows), delimiter=",", header=header, comments="",
                   fmt=["%d", "%.12g", "%d"] + ["%.12g"] * (2 * self.dim))


class BulkHistory:
    """Bulk measures at each output step: ``bulk.csv`` with columns :attr:`COLUMNS`.

    Heights (m) above the container floor of the free grains' nodes (maximum and volume-weighted
    95th percentile), the largest per-grain rigid-body kinetic energy (J) and the number of
    active contact pairs: the settling curve of a run.
    """

    COLUMNS = ("step", "time", "height_max", "height_p95", "max_grain_rigid_energy", "contacts")

    def __init__(self) -> None:
        self.rows: list[list[float]] = []

    def record(self, step: int, t: float, height: tuple[float, float], rigid_energy: float, contacts: float) -> None:
        """One row (values already global)."""
        self.rows.append([step, t, *height, rigid_energy, contacts])

    def write_csv(self, path: Path, comm: MPI.Comm) -> None:
        """``bulk.csv`` (rank 0)."""
        if comm.rank != 0 or not self.rows:
            return
        np.savetxt(path, np.array(self.rows, float), delimiter=",", header=",".join(self.COLUMNS), comments="",
                   fmt=["%d"] + ["%.12g"] * (len(self.COLUMNS) - 1))


def non_finite_error(what: str, step: int, t: float, fields: Path, t_good: float) -> FloatingPointError:
    """The error of a run whose state became NaN/Inf, pointing at the last good output."""
    return FloatingPointError(f"non-finite {what} at step {step} (t = {t:.6g} s); the last good fields are in "
                              f"{fields} at t = {t_good:.6g} s; lower time.dt or check the contact stiffness")
