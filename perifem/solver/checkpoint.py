"""HDF5 checkpoints of a peridynamic run (``perifem run``): write every N steps and on a signal,
resume bit for bit.

What a checkpoint holds (everything the velocity-Verlet loop of :func:`perifem.solver.run.run_scene`
carries from one step to the next):

* nodes, keyed by global node id: positions ``x``, velocities ``v`` and accelerations ``a`` (the
  accelerations of the last force evaluation, so the first half kick after a resume uses the same
  numbers; recomputing them would also advance the friction history once more);
* time (s) and step count;
* the bond mask of every operator, keyed by the global bond key ``i * n_nodes + j``;
* the friction history (:class:`~perifem.contact.law.PairHistory`) of the grain-grain contact per
  rank (a pair across two ranks is evaluated, and stored, on both), and of the walls keyed by
  (node, plane);
* the rigid grains of a mixed scene, one row per grain (:meth:`~perifem.solver.rigid_nodes.RigidGrains.state`):
  centre, angle (2D) or unit quaternion (3D), centre velocity, angular velocity (2D) or body-frame
  angular momentum (3D), last force and torque;
* the walls' plane offsets, velocities and last reactions (force-driven lids), and the per-rank sums
  behind the time-averaged reactions of walls and kinematic bodies;
* the energy and wall-reaction history rows, the settling watch, the penetration monitor, the
  initial heights and momentum, and the wall-clock seconds of the earlier legs.

The Verlet list is not stored: a resume forces a rebuild at its first force evaluation. That
does not change the trajectory: every valid list (no node moved more than skin/2 since its
build) holds every pair within the contact radius, the active pairs are taken in the canonical
(global id) order whatever the list, and contact forces depend only on the active pairs and the
history. The test suite checks bit-for-bit equality of resumed and uninterrupted runs.

Debian's h5py is serial: every rank's state is gathered to rank 0, which writes the file under a
temporary name and renames it (``os.replace``), so a crash while writing leaves the previous
checkpoint intact. On resume every rank reads the file and takes its own rows by global ids;
grains are whole per rank and the partition is a function of the rank count, so a checkpoint
is refused unless the rank count, node count and time step match.
"""
from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.contact.law import PairHistory
from perifem.contact.timestep import PenetrationMonitor
from perifem.pd.history import EnergyHistory
from perifem.solver.report import BulkHistory, GrainHistory, SettleWatch, WallHistory
from perifem.solver.stepper import CoupledStepper, StepStats

__all__ = ["CHECKPOINT", "RunRecord", "StopSignal", "write_checkpoint", "read_checkpoint"]

CHECKPOINT = "checkpoint.h5"
FORMAT = 1


@dataclass
class RunRecord:
    """The run loop's bookkeeping besides the stepper (identical on every rank).

    Attributes
    ----------
    history : EnergyHistory
    walls : WallHistory
    watch : SettleWatch
    penetration : PenetrationMonitor
    grains : GrainHistory, optional
        Grain centre rows (small scenes).
    bulk : BulkHistory, optional
        Heights, rigid-body energy and contacts at each output.
    h0 : tuple of float
        Initial maximum and 95th-percentile heights (m).
    p0 : ndarray (dim,)
        Initial momentum.
    seconds : float
        Wall-clock seconds of the earlier legs of a resumed run.
    """

    history: EnergyHistory
    walls: WallHistory
    watch: SettleWatch
    penetration: PenetrationMonitor
    grains: GrainHistory | None = None
    bulk: BulkHistory | None = None
    h0: tuple = (float("nan"), float("nan"))
    p0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    seconds: float = 0.0


class StopSignal:
    """While active (``with StopSignal() as stop``), SIGTERM and SIGINT only set a flag.

    The run loop asks :meth:`requested` once a step (collective: a signal seen by one rank stops
    all of them at the same step), writes a checkpoint and ends cleanly. Handlers are installed
    only from the main thread (Python's rule); the previous ones are restored on exit.
    """

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self) -> None:
        self.signum = 0
        self._previous: dict = {}

    def handler(self, signum: int, frame=None) -> None:
        """The signal handler: remember the signal."""
        self.signum = int(signum)

    def __enter__(self) -> "StopSignal":
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self.handler)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()

    def requested(self, comm: MPI.Comm) -> int:
        """The signal number received by any rank, 0 if none (collective when several ranks)."""
        return comm.allreduce(self.signum, op=MPI.MAX) if comm.size > 1 else self.signum


def _bond_keys(op, n_nodes: int) -> np.ndarray:
    return op.bonds.i.astype(np.int64) * n_nodes + op.bonds.j.astype(np.int64)


def _local_state(stepper: CoupledStepper) -> dict[str, np.ndarray]:
    """Per-rank arrays, to be concatenated over ranks (keys sorted on rank 0)."""
    cloud, comm = stepper.cloud, stepper.comm
    n_nodes = cloud.n_global
    dim = stepper.dim
    s = {"nodes/gid": cloud.global_index, "nodes/x": stepper.x, "nodes/v": stepper.v, "nodes/a": stepper.a}
    for k, op in enumerate(stepper.operators):
        s[f"bonds{k}/key"], s[f"bonds{k}/mu"] = _bond_keys(op, n_nodes), op.mu
    h = stepper.contact.history if stepper.contact is not None else None
    if h is not None:
        s.update({"contact/rank": np.full(len(h), comm.rank, np.int64), "contact/key": h.keys,
                  "contact/xi": h.xi.reshape(-1, dim), "contact/rel": h.rel.reshape(-1, dim)})
    if stepper.walls is not None:
        w = stepper.walls.history
        s.update({"walls/key": w.keys, "walls/xi": w.xi.reshape(-1, dim), "walls/rel": w.rel.reshape(-1, dim)})
    if stepper.rigid is not None:
        s["rigid/gid"], s["rigid/state"] = stepper.rigid.state()
    return s


def write_checkpoint(path: str | Path, stepper: CoupledStepper, record: RunRecord, comm: MPI.Comm) -> None:
    """Write the run state to ``path`` (collective; rank 0 writes, atomically).

    Parameters
    ----------
    path : path
        The ``.h5`` file (replaced if present).
    stepper : CoupledStepper
    record : RunRecord
    comm : MPI.Comm
    """
    import h5py

    parts = comm.gather(_local_state(stepper), root=0)
    reaction_sums = comm.gather(stepper.reaction_sum, root=0)  # per rank (bodies: this rank's part)
    if comm.rank == 0:
        path = Path(path)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        merged = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
        for group, key in [("nodes", "gid")] + [(f"bonds{k}", "key") for k in range(len(stepper.operators))] + \
                [("walls", "key"), ("rigid", "gid")]:
            if f"{group}/{key}" in merged:
                order = np.argsort(merged[f"{group}/{key}"], kind="stable")
                for name in [n for n in merged if n.startswith(group + "/")]:
                    merged[name] = merged[name][order]
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"format": FORMAT, "ranks": comm.size, "nodes": stepper.cloud.n_global,
                            "operators": len(stepper.operators), "dt": stepper.dt, "time": stepper.time,
                            "step": stepper.step_count})
            for name, arr in merged.items():
                f[name] = np.asarray(arr)
            run = f.create_group("run")
            run["energy_rows"] = np.array(record.history.rows, float).reshape(-1, 6)
            width = 2 + len(record.walls.names) * record.walls.dim
            run["wall_rows"] = np.array(record.walls.rows, float).reshape(-1, width)
            if record.grains is not None and record.grains.rows:
                run["grain_rows"] = np.vstack(record.grains.rows)
            if record.bulk is not None and record.bulk.rows:
                run["bulk_rows"] = np.array(record.bulk.rows, float)
            run["h0"], run["p0"] = np.asarray(record.h0, float), np.asarray(record.p0, float)
            run["reaction_sums"] = np.stack(reaction_sums)
            run.attrs["reaction_steps"] = stepper.reaction_steps
            pm = record.penetration
            run.attrs.update({"calm_since": np.nan if record.watch.calm_since is None else record.watch.calm_since,
                              "settled": record.watch.settled, "seconds": record.seconds,
                              "worst_ratio": pm.worst_ratio, "worst_overlap": pm.worst_overlap,
                              "worst_step": pm.worst_step, "violations": pm.violations})
            if stepper.walls is not None:
                w = stepper.walls
                f["walls/offset"], f["walls/velocity"], f["walls/reactions"] = w.offset, w.wall_velocity, w.reactions
        os.replace(tmp, path)
    comm.barrier()


def _check(path: Path, stepper: CoupledStepper, comm: MPI.Comm) -> str | None:
    import h5py

    if not path.exists():
        return f"--resume: no checkpoint {path} (run without --resume first)"
    with h5py.File(path, "r") as f:
        a = f.attrs
        if int(a["ranks"]) != comm.size:
            return (f"--resume: {path} was written by a run on {int(a['ranks'])} rank(s), this run has "
                    f"{comm.size}: grains are distributed by rank count, resume with mpirun -n {int(a['ranks'])}")
        if int(a["nodes"]) != stepper.cloud.n_global or int(a["operators"]) != len(stepper.operators):
            return (f"--resume: {path} holds {int(a['nodes'])} nodes and {int(a['operators'])} bond operators, "
                    f"the scene gives {stepper.cloud.n_global} and {len(stepper.operators)}: the scene changed")
        if float(a["dt"]) != stepper.dt:
            return f"--resume: {path} was written with dt = {float(a['dt']):.6g} s, this run has {stepper.dt:.6g} s"
    return None


def _rows(keys: np.ndarray, own: np.ndarray, what: str) -> np.ndarray:
    pos = np.minimum(np.searchsorted(keys, own), max(len(keys) - 1, 0))
    if len(own) and (len(keys) == 0 or not np.array_equal(keys[pos], own)):
        raise ValueError(f"--resume: the checkpoint lacks some {what} of this rank: the scene changed")
    return pos


def _history(dim: int, keys: np.ndarray, xi: np.ndarray, rel: np.ndarray) -> PairHistory:
    h = PairHistory(dim)
    h.store(np.ascontiguousarray(keys, np.int64), np.ascontiguousarray(xi, float).reshape(-1, dim),
            np.ascontiguousarray(rel, float).reshape(-1, dim))
    return h


def read_checkpoint(path: str | Path, stepper: CoupledStepper, record: RunRecord, comm: MPI.Comm) -> int:
    """Restore the stepper (its operators, contact and walls) and ``record`` from ``path``.

    Collective. Returns the step count of the checkpoint. Raises ValueError, on every rank, when
    the file is missing or was written by another rank count, node count or time step.
    """
    import h5py

    path = Path(path)
    error = comm.bcast(_check(path, stepper, comm) if comm.rank == 0 else None, root=0)
    if error:
        raise ValueError(error)
    dim, n_nodes = stepper.dim, stepper.cloud.n_global
    with h5py.File(path, "r") as f:
        pos = _rows(f["nodes/gid"][...], stepper.cloud.global_index, "nodes")
        for name in ("x", "v", "a"):
            getattr(stepper, name)[:] = f[f"nodes/{name}"][...][pos]
        stepper.time, stepper.step_count = float(f.attrs["time"]), int(f.attrs["step"])
        for k, op in enumerate(stepper.operators):
            op.set_mask(f[f"bonds{k}/mu"][...][_rows(f[f"bonds{k}/key"][...], _bond_keys(op, n_nodes), "bonds")])
        if stepper.contact is not None:
            mine = f["contact/rank"][...] == comm.rank
            stepper.contact.history = _history(dim, *(f[f"contact/{n}"][...][mine] for n in ("key", "xi", "rel")))
            stepper.contact.verlet.invalidate()
        if stepper.walls is not None:
            w = stepper.walls
            keys = f["walls/key"][...]
            mine = np.isin(keys // max(len(w.p0), 1), stepper.cloud.global_index)
            w.history = _history(dim, *(f[f"walls/{n}"][...][mine] for n in ("key", "xi", "rel")))
            w.offset[:], w.wall_velocity[:] = f["walls/offset"][...], f["walls/velocity"][...]
            w.reactions = f["walls/reactions"][...]
            stepper.stats = StepStats(wall_reactions=w.reactions.copy())
        if stepper.rigid is not None:
            stepper.rigid.set_state(f["rigid/state"][...][_rows(f["rigid/gid"][...], stepper.rigid.gid, "rigid grains")])
        run = f["run"]
        record.history.rows = [(int(r[0]), *map(float, r[1:5]), int(r[5])) for r in run["energy_rows"][...]]
        record.walls.rows = [[int(r[0]), *map(float, r[1:])] for r in run["wall_rows"][...]]
        if record.grains is not None and "grain_rows" in run:
            record.grains.rows = [run["grain_rows"][...]]
        if record.bulk is not None and "bulk_rows" in run:
            record.bulk.rows = run["bulk_rows"][...].tolist()
        record.h0, record.p0 = tuple(map(float, run["h0"][...])), run["p0"][...]
        stepper.reaction_sum[:] = run["reaction_sums"][comm.rank]
        stepper.reaction_steps = int(run.attrs["reaction_steps"])
        a = run.attrs
        record.watch.calm_since = None if np.isnan(a["calm_since"]) else float(a["calm_since"])
        record.watch.settled, record.seconds = bool(a["settled"]), float(a["seconds"])
        pm = record.penetration
        pm.worst_ratio, pm.worst_overlap = float(a["worst_ratio"]), float(a["worst_overlap"])
        pm.worst_step, pm.violations = int(a["worst_step"]), int(a["violations"])
    return stepper.step_count
