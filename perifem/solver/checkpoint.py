"""HDF5 checkpoints of a run (``perifem run``, every model): write every N steps and on a signal,
resume bit for bit.

What a checkpoint holds (everything the loop of :func:`perifem.solver.run.run_model` and its
engine carry from one step to the next):

* peridynamic and mixed runs (:class:`~perifem.solver.stepper.CoupledStepper`): nodes, keyed by
  global node id: positions ``x``, velocities ``v`` and accelerations ``a`` (the accelerations of
  the last force evaluation, so the first half kick after a resume uses the same numbers;
  recomputing them would also advance the friction history once more);
* rigid runs (:class:`~perifem.solver.rigid_run.RigidEngine`): the bodies, keyed by global grain
  id (:meth:`perifem.rigid.RigidSystem.state`: pose, velocities and the last loads, for the same
  reason);
* time (s) and step count;
* the bond mask of every operator, keyed by the global bond key ``i * n_nodes + j``;
* the friction history (:class:`~perifem.contact.law.PairHistory`) of the grain-grain contact per
  rank (a pair across two ranks is evaluated, and stored, on both), and of the walls keyed by
  (node, plane);
* modal runs (:class:`~perifem.solver.modal_run.ModalEngine`): the same rows per grain followed by the
  modal amplitudes, their rates and the last modal forces (:meth:`perifem.modal.ModalSystem.state`);
* the rigid grains of a mixed scene, one row per grain (:meth:`~perifem.solver.rigid_nodes.RigidNodes.state`,
  the rows of a rigid run's bodies): centre, angle (2D) or unit quaternion (3D), centre velocity,
  angular velocity (2D) or body-frame angular momentum (3D), last force and torque;
* the walls' plane offsets, velocities and last reactions (force-driven lids), and the per-rank sums
  behind the time-averaged reactions of walls and kinematic bodies;
* the energy and wall-reaction history rows, the settling watch, the penetration monitor of each
  rank, the initial heights and momentum, and the wall-clock seconds of the earlier legs.

The Verlet list is stored as its build positions and build count (per rank): a resume rebuilds
the same list from them at its first force evaluation, so that the later rebuilds come at the
same steps as in the uninterrupted run. The forces would not need it (every valid list holds
every pair within the contact radius, the active pairs are taken in the canonical global-id
order whatever the list), but the adaptive rigid step re-estimates at each rebuild
(:mod:`perifem.solver.adaptive_step`, whose controller state is stored too). The test suite
checks bit-for-bit equality of resumed and uninterrupted runs.

Debian's h5py is serial: every rank's state is gathered to rank 0, which writes the file under a
temporary name and renames it (``os.replace``), so a crash while writing leaves the previous
checkpoint intact. On resume every rank reads the file and takes its own rows by global ids;
grains are whole per rank and the partition is a function of the rank count, so a checkpoint
is refused unless the model, rank count, node count and time step match.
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
from perifem.pd.history import EnergyHistory
from perifem.solver.body_engine import BodyEngine
from perifem.solver.engine import Engine
from perifem.solver.report import BulkHistory, GrainHistory, SettleWatch, WallHistory
from perifem.solver.stepper import CoupledStepper, StepStats

__all__ = ["CHECKPOINT", "RunRecord", "StopSignal", "write_checkpoint", "read_checkpoint"]

CHECKPOINT = "checkpoint.h5"
FORMAT = 3
_MODELS = {"rigid": "rigid", "modal": "modal", "nodes": "peridynamic or mixed"}  # the engine attribute of a checkpoint


@dataclass
class RunRecord:
    """The run loop's bookkeeping besides the engine (identical on every rank).

    Attributes
    ----------
    history : EnergyHistory
    walls : WallHistory
    watch : SettleWatch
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


def _pair_state(contact, walls, rank: int, dim: int) -> dict[str, np.ndarray]:
    """The friction histories of the grain contact (per rank) and of the walls."""
    s = {}
    h = contact.history if contact is not None else None
    if h is not None:
        s.update({"contact/rank": np.full(len(h), rank, np.int64), "contact/key": h.keys,
                  "contact/xi": h.xi.reshape(-1, dim), "contact/rel": h.rel.reshape(-1, dim)})
    verlet = contact.verlet if contact is not None else None
    if verlet is not None and verlet.x_built is not None:  # the list's build positions and count
        s.update({"verlet/rank": np.full(len(verlet.x_built), rank, np.int64), "verlet/x": verlet.x_built,
                  "verlet/builds": np.full(len(verlet.x_built), verlet.builds, np.int64)})
    if walls is not None:
        w = walls.history
        s.update({"walls/key": w.keys, "walls/xi": w.xi.reshape(-1, dim), "walls/rel": w.rel.reshape(-1, dim)})
    return s


def _local_state(stepper: CoupledStepper) -> dict[str, np.ndarray]:
    """Per-rank arrays of a node stepper, to be concatenated over ranks (keys sorted on rank 0)."""
    cloud, comm = stepper.cloud, stepper.comm
    n_nodes = cloud.n_global
    s = {"nodes/gid": cloud.global_index, "nodes/x": stepper.x, "nodes/v": stepper.v, "nodes/a": stepper.a}
    for k, op in enumerate(stepper.operators):
        s[f"bonds{k}/key"], s[f"bonds{k}/mu"] = _bond_keys(op, n_nodes), op.mu
    s.update(_pair_state(stepper.contact, stepper.walls, comm.rank, stepper.dim))
    if stepper.rigid is not None:
        s["rigid/gid"], s["rigid/state"] = stepper.rigid.state()
    return s


def _body_state(engine: BodyEngine) -> dict[str, np.ndarray]:
    """Per-rank arrays of a rigid or modal engine: bodies by global grain id, friction histories."""
    s = {"bodies/gid": engine.grain, "bodies/state": engine.bodies.state()}
    if engine.adaptive is not None:  # one row per rank (the same on every rank)
        s["adaptive/state"] = engine.adaptive.state()[None, :]
    s.update(_pair_state(engine.forces.contact, engine.walls, engine.comm.rank, engine.dim))
    return s


def _engine_state(engine: Engine) -> dict[str, np.ndarray]:
    """Per-rank arrays of any engine."""
    return _body_state(engine) if isinstance(engine, BodyEngine) else _local_state(engine)


def _shape(engine: Engine) -> dict:
    """What a checkpoint must match: the engine kind, node and bond-operator counts."""
    if isinstance(engine, BodyEngine):
        return {"engine": engine.kind, "nodes": engine.cloud.n_global, "operators": 0,
                "adaptive": int(engine.adaptive is not None)}
    return {"engine": "nodes", "nodes": engine.cloud.n_global, "operators": len(engine.operators), "adaptive": 0}


def write_checkpoint(path: str | Path, engine: Engine, record: RunRecord, comm: MPI.Comm) -> None:
    """Write the run state to ``path`` (collective; rank 0 writes, atomically).

    Parameters
    ----------
    path : path
        The ``.h5`` file (replaced if present).
    engine : CoupledStepper or BodyEngine (rigid, modal)
    record : RunRecord
    comm : MPI.Comm
    """
    import h5py

    parts = comm.gather(_engine_state(engine), root=0)
    reaction_sums = comm.gather(engine.reactions.total, root=0)  # per rank (bodies: this rank's part)
    pm = engine.penetration
    monitors = comm.gather([pm.worst_ratio, pm.worst_overlap, pm.worst_step, pm.violations], root=0)
    if comm.rank == 0:
        path = Path(path)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        merged = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
        n_ops = _shape(engine)["operators"]
        for group, key in [("nodes", "gid")] + [(f"bonds{k}", "key") for k in range(n_ops)] + \
                [("walls", "key"), ("rigid", "gid"), ("bodies", "gid")]:
            if f"{group}/{key}" in merged:
                order = np.argsort(merged[f"{group}/{key}"], kind="stable")
                for name in [n for n in merged if n.startswith(group + "/")]:
                    merged[name] = merged[name][order]
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"format": FORMAT, "ranks": comm.size, **_shape(engine), "dt": engine.dt,
                            "time": engine.time, "step": engine.step_count})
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
            run["penetration"] = np.array(monitors, float)  # per rank: ratio, overlap, step, violations
            run.attrs["reaction_steps"] = engine.reactions.steps
            run.attrs.update({"calm_since": np.nan if record.watch.calm_since is None else record.watch.calm_since,
                              "settled": record.watch.settled, "seconds": record.seconds})
            if engine.walls is not None:
                w = engine.walls
                f["walls/offset"], f["walls/velocity"], f["walls/reactions"] = w.offset, w.wall_velocity, w.reactions
        os.replace(tmp, path)
    comm.barrier()


def _check(path: Path, engine: Engine, comm: MPI.Comm) -> str | None:
    import h5py

    if not path.exists():
        return f"--resume: no checkpoint {path} (run without --resume first)"
    shape = _shape(engine)
    with h5py.File(path, "r") as f:
        a = f.attrs
        if int(a["format"]) != FORMAT:
            return f"--resume: {path} has checkpoint format {int(a['format'])}, this perifem reads {FORMAT}"
        if int(a["ranks"]) != comm.size:
            return (f"--resume: {path} was written by a run on {int(a['ranks'])} rank(s), this run has "
                    f"{comm.size}: grains are distributed by rank count, resume with mpirun -n {int(a['ranks'])}")
        if str(a["engine"]) != shape["engine"]:
            return (f"--resume: {path} was written by a {_MODELS[str(a['engine'])]} run, the scene gives a "
                    f"{_MODELS[shape['engine']]} run: the scene changed")
        if int(a["nodes"]) != shape["nodes"] or int(a["operators"]) != shape["operators"]:
            return (f"--resume: {path} holds {int(a['nodes'])} nodes and {int(a['operators'])} bond operators, "
                    f"the scene gives {shape['nodes']} and {shape['operators']}: the scene changed")
        if int(a["adaptive"]) != shape["adaptive"]:
            return (f"--resume: {path} was written by a run with time.adaptive = {bool(a['adaptive'])}, the "
                    f"scene has {bool(shape['adaptive'])}: the scene changed")
        if float(a["dt"]) != engine.dt:
            return f"--resume: {path} was written with dt = {float(a['dt']):.6g} s, this run has {engine.dt:.6g} s"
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


def _restore_pairs(f, contact, walls, node_gid: np.ndarray, comm: MPI.Comm, dim: int) -> None:
    """Friction histories (the contact's Verlet list is rebuilt) and the walls' state."""
    if contact is not None:
        mine = f["contact/rank"][...] == comm.rank
        contact.history = _history(dim, *(f[f"contact/{n}"][...][mine] for n in ("key", "xi", "rel")))
        mine = f["verlet/rank"][...] == comm.rank
        contact.verlet.restore(f["verlet/x"][...][mine], int(f["verlet/builds"][...].max(initial=0)))
    if walls is not None:
        keys = f["walls/key"][...]
        mine = np.isin(keys // max(len(walls.p0), 1), node_gid)
        walls.history = _history(dim, *(f[f"walls/{n}"][...][mine] for n in ("key", "xi", "rel")))
        walls.offset[:], walls.wall_velocity[:] = f["walls/offset"][...], f["walls/velocity"][...]
        walls.reactions = f["walls/reactions"][...]


def _restore_nodes(f, stepper: CoupledStepper, comm: MPI.Comm) -> None:
    """A node stepper's state: nodes, bond masks, friction, walls, rigid grains of a mixed scene."""
    n_nodes = stepper.cloud.n_global
    pos = _rows(f["nodes/gid"][...], stepper.cloud.global_index, "nodes")
    for name in ("x", "v", "a"):
        getattr(stepper, name)[:] = f[f"nodes/{name}"][...][pos]
    stepper.time, stepper.step_count = float(f.attrs["time"]), int(f.attrs["step"])
    for k, op in enumerate(stepper.operators):
        op.set_mask(f[f"bonds{k}/mu"][...][_rows(f[f"bonds{k}/key"][...], _bond_keys(op, n_nodes), "bonds")])
    _restore_pairs(f, stepper.contact, stepper.walls, stepper.cloud.global_index, comm, stepper.dim)
    if stepper.walls is not None:
        stepper.stats = StepStats(wall_reactions=stepper.walls.reactions.copy())
    if stepper.rigid is not None:
        stepper.rigid.set_state(f["rigid/state"][...][_rows(f["rigid/gid"][...], stepper.rigid.gid, "rigid grains")])


def _restore_bodies(f, engine: BodyEngine, comm: MPI.Comm) -> None:
    """A rigid or modal engine's state: bodies (their last loads included), friction, walls."""
    rows = f["bodies/state"][...][_rows(f["bodies/gid"][...], engine.grain, "grains")]
    engine.restore_bodies(rows, float(f.attrs["time"]), int(f.attrs["step"]))
    if engine.adaptive is not None:
        engine.adaptive.restore(f["adaptive/state"][comm.rank])
    _restore_pairs(f, engine.forces.contact, engine.walls, engine.nodes.gid, comm, engine.dim)
    if engine.walls is not None:
        engine.forces.reactions = engine.walls.reactions.copy()


def read_checkpoint(path: str | Path, engine: Engine, record: RunRecord, comm: MPI.Comm) -> int:
    """Restore the engine (its bodies or nodes, operators, contact and walls) and ``record`` from
    ``path``.

    Collective. Returns the step count of the checkpoint. Raises ValueError, on every rank, when
    the file is missing or was written by another model, rank count, node count or time step.
    """
    import h5py

    path = Path(path)
    error = comm.bcast(_check(path, engine, comm) if comm.rank == 0 else None, root=0)
    if error:
        raise ValueError(error)
    with h5py.File(path, "r") as f:
        if isinstance(engine, BodyEngine):
            _restore_bodies(f, engine, comm)
        else:
            _restore_nodes(f, engine, comm)
        run = f["run"]
        record.history.rows = [(int(r[0]), *map(float, r[1:5]), int(r[5])) for r in run["energy_rows"][...]]
        record.walls.rows = [[int(r[0]), *map(float, r[1:])] for r in run["wall_rows"][...]]
        if record.grains is not None and "grain_rows" in run:
            record.grains.rows = [run["grain_rows"][...]]
        if record.bulk is not None and "bulk_rows" in run:
            record.bulk.rows = run["bulk_rows"][...].tolist()
        record.h0, record.p0 = tuple(map(float, run["h0"][...])), run["p0"][...]
        engine.reactions.total[:] = run["reaction_sums"][comm.rank]
        engine.reactions.steps = int(run.attrs["reaction_steps"])
        a = run.attrs
        record.watch.calm_since = None if np.isnan(a["calm_since"]) else float(a["calm_since"])
        record.watch.settled, record.seconds = bool(a["settled"]), float(a["seconds"])
        pm, row = engine.penetration, run["penetration"][comm.rank]
        pm.worst_ratio, pm.worst_overlap, pm.worst_step, pm.violations = float(row[0]), float(row[1]), int(row[2]), \
            int(row[3])
    return engine.step_count
