"""Checkpoint and restart of ``perifem run``.

The scene is the two-disk validation collision made oblique (tangential velocity 0.3 m/s each)
with friction 0.5, so that the contact pair's tangential spring (the friction history) is
loaded at the checkpoint step. Resumed runs must equal the uninterrupted run bit for bit:
every operation of a step is deterministic and the checkpoint holds every float the step reads
(positions, velocities, accelerations, time, bond masks, friction histories), so there is no
reason for even a last-bit difference; the Verlet list is rebuilt on resume from its saved build
positions, so later rebuilds come at the same steps (which the adaptive rigid step, re-estimated
at every rebuild, needs: a pile of crosses with ``time.adaptive`` is stopped by SIGTERM between
two outputs and resumed, serially and on 2 ranks).

Rigid runs (the same loop, :class:`RigidEngine`) are checked the same way, in 2D on the rigid
oblique collision (friction loaded at the checkpoint) and in 3D on a ball landing and sliding on a
floor with friction, stopped by SIGTERM between two outputs (so that the time-averaged wall
reaction of the resumed interval adds steps of both legs); the same ball as a peridynamic grain
is stopped at an output and resumed.
"""
from __future__ import annotations

import os
import signal
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from perifem.scene.load import load_scene, validate
from perifem.solver.checkpoint import CHECKPOINT, StopSignal
from perifem.solver.rigid_run import RigidEngine
from perifem.solver.run import run_scene
from perifem.solver.stepper import CoupledStepper

ROOT = Path(__file__).resolve().parents[1]
VALIDATION = ROOT / "experiments" / "validation"
N = 2000  # the disks touch from about step 680 to 1320; the checkpoint at N/2 is in contact


def _scene(**output):
    data = tomllib.loads((VALIDATION / "pd_two_disks.toml").read_text())
    data["contact"]["friction"] = 0.5
    data["grains"][0]["velocity"] = [0.5, 0.3]
    data["grains"][1]["velocity"] = [-0.5, -0.3]
    data["output"].update(xdmf=False, png=False, **output)
    return validate(data, source="oblique_two_disks.toml", base_dir=VALIDATION)


def _out(factory, comm, name):
    return Path(comm.bcast(str(factory.mktemp(name)) if comm.rank == 0 else None))


def _state(out: Path) -> dict:
    with h5py.File(out / CHECKPOINT, "r") as f:
        return {n: f[n][...] for n in ("nodes/x", "nodes/v", "nodes/a", "contact/key", "contact/xi",
                                       "bonds0/mu", "run/energy_rows")} | {"step": int(f.attrs["step"])}


def _same(a: dict, b: dict) -> None:
    for name in a:
        assert np.array_equal(a[name], b[name]), name  # bit for bit


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    s = run_scene(_scene(checkpoint_every=500), out, quiet=True, max_steps=N, comm=MPI.COMM_SELF)
    return out, s


def test_resume_equals_uninterrupted_run_bit_for_bit(reference, tmp_path):
    whole, s_whole = reference
    first = run_scene(_scene(), tmp_path, quiet=True, max_steps=N // 2, comm=MPI.COMM_SELF)
    half = _state(tmp_path)
    assert half["step"] == first["steps"] == N // 2
    assert len(half["contact/key"]) > 0 and np.abs(half["contact/xi"]).max() > 0  # friction is loaded
    s = run_scene(_scene(), tmp_path, quiet=True, max_steps=N, comm=MPI.COMM_SELF, resume=True)
    assert s["resumed_from_step"] == N // 2 and s["steps"] == N
    _same(_state(whole), _state(tmp_path))
    assert (whole / "energy.csv").read_text() == (tmp_path / "energy.csv").read_text()
    assert s["momentum_final"] == s_whole["momentum_final"]
    assert s["height_change"] == s_whole["height_change"]
    assert s["kinetic_energy_initial"] == s_whole["kinetic_energy_initial"]


def test_the_friction_history_matters(reference, tmp_path):
    """Control: the same resume with the friction history dropped leaves the trajectory."""
    run_scene(_scene(), tmp_path, quiet=True, max_steps=N // 2, comm=MPI.COMM_SELF)
    with h5py.File(tmp_path / CHECKPOINT, "a") as f:
        f["contact/xi"][...] = 0.0
    run_scene(_scene(), tmp_path, quiet=True, max_steps=N, comm=MPI.COMM_SELF, resume=True)
    a, b = _state(reference[0]), _state(tmp_path)
    assert not np.array_equal(a["nodes/v"], b["nodes/v"])


def test_sigterm_writes_a_checkpoint_and_stops_then_resume_finishes(reference, tmp_path, monkeypatch):
    step = CoupledStepper.step

    def step_then_signal(self):
        step(self)
        if self.step_count == 1234:  # mid-interval, in contact
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(CoupledStepper, "step", step_then_signal)
    before = signal.getsignal(signal.SIGTERM)
    s = run_scene(_scene(checkpoint_every=500), tmp_path, quiet=True, max_steps=N, comm=MPI.COMM_SELF)
    assert s["interrupted"] == "SIGTERM" and s["steps"] == 1234
    assert _state(tmp_path)["step"] == 1234
    assert signal.getsignal(signal.SIGTERM) is before  # handler restored
    monkeypatch.setattr(CoupledStepper, "step", step)
    s = run_scene(_scene(checkpoint_every=500), tmp_path, quiet=True, max_steps=N, comm=MPI.COMM_SELF,
                  resume=True)
    assert s["interrupted"] is None and s["steps"] == N
    _same(_state(reference[0]), _state(tmp_path))


def test_stop_signal_handler_sets_the_flag():
    with StopSignal() as stop:
        assert stop.requested(MPI.COMM_SELF) == 0
        stop.handler(signal.SIGINT)
        assert stop.requested(MPI.COMM_SELF) == signal.SIGINT


def test_other_rank_count_and_missing_checkpoint_are_refused(reference, tmp_path):
    with pytest.raises(ValueError, match="no checkpoint"):
        run_scene(_scene(), tmp_path, quiet=True, comm=MPI.COMM_SELF, resume=True)
    (tmp_path / CHECKPOINT).write_bytes((reference[0] / CHECKPOINT).read_bytes())
    with h5py.File(tmp_path / CHECKPOINT, "a") as f:
        f.attrs["ranks"] = 3
    with pytest.raises(ValueError, match=r"3 rank\(s\), this run has 1.*mpirun -n 3"):
        run_scene(_scene(), tmp_path, quiet=True, comm=MPI.COMM_SELF, resume=True)


@pytest.mark.slow
@pytest.mark.mpi
def test_resume_on_two_ranks_equals_uninterrupted(tmp_path_factory, monkeypatch):
    """Also: a SIGTERM seen by the last rank only stops every rank at the same step."""
    comm = MPI.COMM_WORLD
    whole, part, killed = (_out(tmp_path_factory, comm, name) for name in ("whole", "part", "killed"))
    run_scene(_scene(), whole, quiet=True, max_steps=N, comm=comm)
    run_scene(_scene(), part, quiet=True, max_steps=N // 2, comm=comm)
    if comm.rank == 0 and comm.size == 2:  # one disk per rank: the loaded pair is held on both
        assert set(_state_rank(part)) == {0, 1}
    run_scene(_scene(), part, quiet=True, max_steps=N, comm=comm, resume=True)
    step = CoupledStepper.step

    def step_then_signal(self):
        step(self)
        if self.step_count == 1234 and comm.rank == comm.size - 1:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(CoupledStepper, "step", step_then_signal)
    s = run_scene(_scene(), killed, quiet=True, max_steps=N, comm=comm)
    assert s["interrupted"] == "SIGTERM" and s["steps"] == 1234
    monkeypatch.setattr(CoupledStepper, "step", step)
    run_scene(_scene(), killed, quiet=True, max_steps=N, comm=comm, resume=True)
    if comm.rank == 0:
        a = _state(whole)
        for other in (part, killed):
            _same(a, _state(other))
            assert (whole / "energy.csv").read_text() == (other / "energy.csv").read_text()
    comm.barrier()
    if comm.size > 1:  # a checkpoint of this rank count is refused by a serial run
        with pytest.raises(ValueError, match=f"{comm.size} rank"):
            run_scene(_scene(), part, quiet=True, comm=MPI.COMM_SELF, resume=True)


def _state_rank(out: Path) -> np.ndarray:
    with h5py.File(out / CHECKPOINT, "r") as f:
        return f["contact/rank"][...]


@pytest.mark.slow
def test_grain_history_survives_resume(tmp_path):
    """grains.csv of a resumed run holds every output row of the uninterrupted one."""
    import numpy as np

    from perifem.scene.load import load_scene
    from perifem.solver.run import run_scene

    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    run_scene(scene, tmp_path / "a", quiet=True, comm=MPI.COMM_SELF, max_steps=1000)
    run_scene(scene, tmp_path / "b", quiet=True, comm=MPI.COMM_SELF, max_steps=500)
    run_scene(scene, tmp_path / "b", quiet=True, comm=MPI.COMM_SELF, max_steps=1000, resume=True)
    a = np.loadtxt(tmp_path / "a" / "grains.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "b" / "grains.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(a, b)
    # grain 1 (right disk) starts at x = 2.1995 mm moving at -0.5 m/s
    first = a[a[:, 2] == 1][0]
    assert first[3] == pytest.approx(0.0021995, rel=1e-9) and first[5] == pytest.approx(-0.5, rel=1e-12)


# --- rigid runs ----------------------------------------------------------------------------------
RIGID_N = 300  # the rigid disks touch from step 100 to 118; the first leg stops at 110


def _rigid_scene(model: dict | None = None, **output):
    data = tomllib.loads((VALIDATION / "two_grain_collision.toml").read_text())
    data["model"].update(model or {})
    data["contact"]["friction"] = 0.5
    data["grains"][0]["velocity"] = [0.5, 0.3]
    data["grains"][1]["velocity"] = [-0.5, -0.3]
    data["output"].update(xdmf=False, png=False, every=10, **output)
    return validate(data, source="oblique_rigid_disks.toml", base_dir=VALIDATION)


def _sliding_ball(folder: Path, kind: str = "rigid"):
    """A meshed 3D ball thrown down and sideways onto a floor with friction (``[model] kind``)."""
    (folder / "ball.csv").write_text("x,y,z,qw,qx,qy,qz\n0,0,0.0014,1,0,0,0\n")
    data = {"packing": {"dim": 3, "container": [-0.002, -0.002, 0.0, 0.002, 0.002, 0.004]},
            "model": {"kind": kind}, "materials": {"m": {"rho": 1000.0, "E": 1.0e7, "nu": 0.25}},
            "grains": [{"name": "ball", "family": "sphere_pacman", "params": {"mouth": 0}, "size": 1.0e-3,
                        "mesh_size": 4.0e-4, "material": "m", "placement": "ball.csv",
                        "velocity": [0.05, 0.0, -0.2]}],
            "walls": [{"kind": "plane", "name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}],
            "contact": {"restitution": 0.1, "damping_factor": 10.0, "friction": 0.5},
            "time": {"steps": RIGID_N}, "output": {"every": 20, "xdmf": False, "png": False}}
    return validate(data, source="sliding_ball.toml", base_dir=folder)


def _rigid_state(out: Path) -> dict:
    """The checkpoint's state of a rigid or (3D) peridynamic run: what it holds of bodies, nodes,
    bonds, contact and wall histories, and the run's rows."""
    with h5py.File(out / CHECKPOINT, "r") as f:
        names = [n for n in ("bodies/gid", "bodies/state", "nodes/x", "nodes/v", "nodes/a", "bonds0/mu",
                             "contact/key", "contact/xi", "walls/key", "walls/xi", "walls/rel",
                             "run/energy_rows", "run/wall_rows", "run/reaction_sums") if n in f]
        return {n: f[n][...] for n in names} | {"step": int(f.attrs["step"])}


def _signal_at(monkeypatch, step: int, rank: int = 0, comm: MPI.Comm = MPI.COMM_SELF) -> None:
    original = RigidEngine.step

    def step_then_signal(self):
        original(self)
        if self.step_count == step and comm.rank == rank:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(RigidEngine, "step", step_then_signal)


def test_rigid_resume_equals_uninterrupted_run_bit_for_bit(tmp_path):
    whole = run_scene(_rigid_scene(), tmp_path / "whole", quiet=True, max_steps=RIGID_N, comm=MPI.COMM_SELF)
    run_scene(_rigid_scene(), tmp_path / "part", quiet=True, max_steps=110, comm=MPI.COMM_SELF)
    half = _rigid_state(tmp_path / "part")
    assert half["step"] == 110 and len(half["contact/key"]) > 0 and np.abs(half["contact/xi"]).max() > 0
    s = run_scene(_rigid_scene(), tmp_path / "part", quiet=True, max_steps=RIGID_N, comm=MPI.COMM_SELF, resume=True)
    assert s["model"] == "rigid" and s["resumed_from_step"] == 110 and s["steps"] == RIGID_N
    _same(_rigid_state(tmp_path / "whole"), _rigid_state(tmp_path / "part"))
    for name in ("energy.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    assert s["grain_velocity_final"] == whole["grain_velocity_final"]
    assert s["momentum_final"] == whole["momentum_final"] and s["height_change"] == whole["height_change"]


def test_max_steps_between_outputs_then_resume_writes_the_rows_of_the_uninterrupted_run(tmp_path):
    """A ``--max-steps`` stop between the outputs of steps 110 and 120 (the disks in contact) writes
    no output row there, as a signal: the resumed run's CSVs are the uninterrupted run's."""
    run_scene(_rigid_scene(), tmp_path / "whole", quiet=True, max_steps=RIGID_N, comm=MPI.COMM_SELF)
    s = run_scene(_rigid_scene(), tmp_path / "part", quiet=True, max_steps=115, comm=MPI.COMM_SELF)
    assert s["steps"] == 115 and s["interrupted"] is None
    steps = np.loadtxt(tmp_path / "part" / "energy.csv", delimiter=",", skiprows=1)[:, 0]
    assert steps[-1] == 110
    s = run_scene(_rigid_scene(), tmp_path / "part", quiet=True, max_steps=RIGID_N, comm=MPI.COMM_SELF, resume=True)
    assert s["resumed_from_step"] == 115 and s["steps"] == RIGID_N
    _same(_rigid_state(tmp_path / "whole"), _rigid_state(tmp_path / "part"))
    for name in ("energy.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name


@pytest.mark.slow
def test_rigid_3d_sigterm_between_outputs_then_resume_is_bit_for_bit(tmp_path, monkeypatch):
    scene = _sliding_ball(tmp_path)
    whole = run_scene(scene, tmp_path / "whole", quiet=True, comm=MPI.COMM_SELF)
    _signal_at(monkeypatch, 137)  # between the outputs at 120 and 140, the ball on the floor
    s = run_scene(scene, tmp_path / "part", quiet=True, comm=MPI.COMM_SELF)
    assert s["interrupted"] == "SIGTERM" and s["steps"] == 137
    half = _rigid_state(tmp_path / "part")
    assert len(half["walls/key"]) > 0 and np.abs(half["walls/xi"]).max() > 0  # the floor's friction is loaded
    monkeypatch.undo()
    s = run_scene(scene, tmp_path / "part", quiet=True, comm=MPI.COMM_SELF, resume=True)
    assert s["steps"] == RIGID_N and s["interrupted"] is None
    _same(_rigid_state(tmp_path / "whole"), _rigid_state(tmp_path / "part"))
    for name in ("energy.csv", "walls.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    assert s["wall_reactions"] == whole["wall_reactions"] and s["penetration_ok"] == whole["penetration_ok"]
    assert s["deepest_penetration_ratio"] == whole["deepest_penetration_ratio"]


@pytest.mark.slow
def test_peridynamic_3d_resume_equals_uninterrupted_run_bit_for_bit(tmp_path):
    """The sliding ball as a peridynamic grain (dt 0.7 us: it is on the floor from the first
    steps), stopped at the output of step 240 (``max_steps``) with the floor's friction loaded."""
    scene = _sliding_ball(tmp_path, "peridynamic")
    whole = run_scene(scene, tmp_path / "whole", quiet=True, comm=MPI.COMM_SELF)
    run_scene(scene, tmp_path / "part", quiet=True, max_steps=240, comm=MPI.COMM_SELF)
    half = _rigid_state(tmp_path / "part")
    assert half["step"] == 240 and "bodies/state" not in half and len(half["bonds0/mu"]) > 0
    assert len(half["walls/key"]) > 0 and np.abs(half["walls/xi"]).max() > 0
    s = run_scene(scene, tmp_path / "part", quiet=True, comm=MPI.COMM_SELF, resume=True)
    assert s["model"] == "peridynamic" and s["resumed_from_step"] == 240 and s["steps"] == RIGID_N
    _same(_rigid_state(tmp_path / "whole"), _rigid_state(tmp_path / "part"))
    for name in ("energy.csv", "walls.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    assert s["wall_reactions"] == whole["wall_reactions"] and s["momentum_final"] == whole["momentum_final"]


def test_a_checkpoint_of_another_model_is_refused(reference, tmp_path):
    (tmp_path / CHECKPOINT).write_bytes((reference[0] / CHECKPOINT).read_bytes())  # peridynamic disks
    with pytest.raises(ValueError, match="written by a peridynamic or mixed run, the scene gives a rigid run"):
        run_scene(_rigid_scene(), tmp_path, quiet=True, comm=MPI.COMM_SELF, resume=True)


@pytest.mark.mpi
def test_rigid_resume_on_two_ranks_equals_uninterrupted(tmp_path_factory, monkeypatch):
    """One disk per rank (the pair in contact at the checkpoint is held on both); a SIGTERM seen by
    the last rank only stops both at the same step."""
    comm = MPI.COMM_WORLD
    whole, part, killed = (_out(tmp_path_factory, comm, name) for name in ("rigid_whole", "rigid_part", "rigid_killed"))
    run_scene(_rigid_scene(), whole, quiet=True, max_steps=RIGID_N, comm=comm)
    run_scene(_rigid_scene(), part, quiet=True, max_steps=110, comm=comm)
    if comm.rank == 0 and comm.size == 2:
        assert set(_state_rank(part)) == {0, 1}
    run_scene(_rigid_scene(), part, quiet=True, max_steps=RIGID_N, comm=comm, resume=True)
    _signal_at(monkeypatch, 113, comm.size - 1, comm)
    s = run_scene(_rigid_scene(), killed, quiet=True, max_steps=RIGID_N, comm=comm)
    assert s["interrupted"] == "SIGTERM" and s["steps"] == 113
    monkeypatch.undo()
    run_scene(_rigid_scene(), killed, quiet=True, max_steps=RIGID_N, comm=comm, resume=True)
    if comm.rank == 0:
        a = _rigid_state(whole)
        for other in (part, killed):
            _same(a, _rigid_state(other))
            assert (whole / "energy.csv").read_text() == (other / "energy.csv").read_text()
    comm.barrier()


ADAPTIVE_N = 1500  # 8 crosses falling onto each other and the box: a few contact-list rebuilds per 100 steps


def _adaptive_pile():
    """Eight rigid crosses settling in a box with ``time.adaptive``: the step follows the contacts,
    re-estimated at every contact-list rebuild, so a resume must rebuild at the same steps."""
    return load_scene(ROOT / "experiments" / "scenes" / "settle_small.toml",
                      ["grains[0].count=8", "time.adaptive=true", "output.every=100", "output.png=false",
                       "output.xdmf=false"])


def _adaptive_state(out: Path) -> dict:
    with h5py.File(out / CHECKPOINT, "r") as f:
        return {n: f[n][...] for n in ("bodies/state", "contact/key", "contact/xi", "verlet/x", "verlet/builds",
                                       "adaptive/state", "run/energy_rows")} | {"step": int(f.attrs["step"])}


def test_adaptive_rigid_sigterm_then_resume_is_bit_for_bit(tmp_path, monkeypatch):
    scene = _adaptive_pile()
    whole = run_scene(scene, tmp_path / "whole", quiet=True, max_steps=ADAPTIVE_N, comm=MPI.COMM_SELF)
    assert whole["dt_adaptive"] and whole["dt_min"] < whole["dt_max"] and whole["dt_estimates"] > 10
    _signal_at(monkeypatch, 777)  # between outputs, mid-way between two estimates
    s = run_scene(scene, tmp_path / "part", quiet=True, max_steps=ADAPTIVE_N, comm=MPI.COMM_SELF)
    assert s["interrupted"] == "SIGTERM" and s["steps"] == 777
    half = _adaptive_state(tmp_path / "part")
    assert half["verlet/builds"].max() > 1 and np.abs(half["contact/xi"]).max() > 0
    monkeypatch.undo()
    s = run_scene(scene, tmp_path / "part", quiet=True, max_steps=ADAPTIVE_N, comm=MPI.COMM_SELF, resume=True)
    assert s["resumed_from_step"] == 777 and s["steps"] == ADAPTIVE_N
    _same(_adaptive_state(tmp_path / "whole"), _adaptive_state(tmp_path / "part"))
    for name in ("energy.csv", "walls.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    for key in ("dt_min", "dt_max", "dt_mean", "dt_estimates", "simulated_time", "momentum_final"):
        assert s[key] == whole[key], key


def test_an_adaptive_checkpoint_is_refused_by_a_fixed_step_run(tmp_path):
    run_scene(_adaptive_pile(), tmp_path, quiet=True, max_steps=50, comm=MPI.COMM_SELF)
    fixed = load_scene(ROOT / "experiments" / "scenes" / "settle_small.toml",
                       ["grains[0].count=8", "output.png=false", "output.xdmf=false"])
    with pytest.raises(ValueError, match="written by a run with time.adaptive = True, the scene has False"):
        run_scene(fixed, tmp_path, quiet=True, comm=MPI.COMM_SELF, resume=True)


@pytest.mark.mpi
def test_adaptive_rigid_resume_on_two_ranks_equals_uninterrupted(tmp_path_factory):
    comm = MPI.COMM_WORLD
    whole, part = (_out(tmp_path_factory, comm, name) for name in ("adaptive_whole", "adaptive_part"))
    run_scene(_adaptive_pile(), whole, quiet=True, max_steps=ADAPTIVE_N, comm=comm)
    run_scene(_adaptive_pile(), part, quiet=True, max_steps=600, comm=comm)
    run_scene(_adaptive_pile(), part, quiet=True, max_steps=ADAPTIVE_N, comm=comm, resume=True)
    if comm.rank == 0:
        _same(_adaptive_state(whole), _adaptive_state(part))
        assert (whole / "energy.csv").read_text() == (part / "energy.csv").read_text()
    comm.barrier()


@pytest.mark.mpi
def test_modal_resume_on_two_ranks_equals_uninterrupted(tmp_path_factory):
    """The oblique collision of the rigid disks as modal grains (4 modes each, one disk per rank;
    the modes make the step shorter, so the checkpoint is taken at an output in the middle of the
    contact of the uninterrupted run), friction and modes loaded: bodies and amplitudes bit for bit."""
    comm = MPI.COMM_WORLD
    modal, n = {"kind": "modal", "modes": 4}, 3000
    whole, part = (_out(tmp_path_factory, comm, name) for name in ("modal_whole", "modal_part"))
    run_scene(_rigid_scene(modal), whole, quiet=True, max_steps=n, comm=comm)
    rows = np.loadtxt(whole / "bulk.csv", delimiter=",", skiprows=1)
    header = (whole / "bulk.csv").read_text().splitlines()[0].split(",")
    touching = rows[rows[:, header.index("contacts")] > 0, 0].astype(int)
    assert len(touching) > 2 and touching[-1] < n
    stop = int(touching[len(touching) // 2])
    run_scene(_rigid_scene(modal), part, quiet=True, max_steps=stop, comm=comm)
    if comm.rank == 0:
        half = _rigid_state(part)
        assert half["bodies/state"].shape[1] == 9 + 3 * 4 and np.abs(half["bodies/state"][:, 9:13]).max() > 0
        assert np.abs(half["contact/xi"]).max() > 0
    s = run_scene(_rigid_scene(modal), part, quiet=True, max_steps=n, comm=comm, resume=True)
    assert s["model"] == "modal" and s["resumed_from_step"] == stop
    if comm.rank == 0:
        _same(_rigid_state(whole), _rigid_state(part))
        assert (whole / "energy.csv").read_text() == (part / "energy.csv").read_text()
    comm.barrier()


def _two_balls(folder: Path, kinds: tuple[str, str], comm: MPI.Comm):
    """Two meshed 3D balls sliding on a floor with friction (their lowest nodes just within the
    contact radius, 0.475 mm) towards each other, one grain type each (``kinds``: their models), so
    that each of 2 ranks holds one."""
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "a.csv").write_text("x,y,z,qw,qx,qy,qz\n-0.0011,0,0.00147,1,0,0,0\n")
        (folder / "b.csv").write_text("x,y,z,qw,qx,qy,qz\n0.0011,0.0002,0.00147,1,0,0,0\n")
    comm.barrier()
    ball = {"family": "sphere_pacman", "params": {"mouth": 0}, "size": 1.0e-3, "mesh_size": 5.0e-4, "material": "m"}
    data = {"packing": {"dim": 3, "container": [-0.004, -0.003, 0.0, 0.004, 0.003, 0.004]},
            "model": {"kind": "peridynamic", "modes": 4},
            "materials": {"m": {"rho": 1000.0, "E": 1.0e7, "nu": 0.25}},
            "grains": [dict(ball, name="a", placement="a.csv", velocity=[0.2, 0.0, 0.0], model=kinds[0]),
                       dict(ball, name="b", placement="b.csv", velocity=[-0.2, 0.0, 0.0], model=kinds[1])],
            "walls": [{"kind": "plane", "name": "floor", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}],
            "contact": {"restitution": 0.5, "friction": 0.5},
            "time": {"steps": 240}, "output": {"every": 20, "xdmf": False, "png": False}}
    return validate(data, source="two_balls.toml", base_dir=folder)


@pytest.mark.slow
@pytest.mark.mpi
@pytest.mark.parametrize("kinds", [("rigid", "rigid"), ("peridynamic", "peridynamic"), ("modal", "modal"),
                                   ("rigid", "peridynamic")], ids=["rigid", "peridynamic", "modal", "mixed"])
def test_every_3d_model_resumes_bit_for_bit_on_two_ranks(tmp_path_factory, kinds):
    """Each model in 3D, one ball per rank, stopped at an output with the balls sliding on the floor
    (its friction history loaded) and resumed: the checkpointed state of the uninterrupted run, bit
    for bit."""
    comm = MPI.COMM_WORLD
    folder = _out(tmp_path_factory, comm, "balls_" + "_".join(kinds))
    scene = _two_balls(folder, kinds, comm)
    whole = run_scene(scene, folder / "whole", quiet=True, comm=comm)
    run_scene(scene, folder / "part", quiet=True, max_steps=120, comm=comm)
    s = run_scene(scene, folder / "part", quiet=True, comm=comm, resume=True)
    assert s["model"] == whole["model"] == {"rigid": "rigid", "peridynamic": "peridynamic", "modal": "modal"}.get(
        kinds[1] if kinds[0] == kinds[1] else "", "mixed")
    assert s["resumed_from_step"] == 120 and s["steps"] == whole["steps"] == 240
    if comm.rank == 0:
        half = _rigid_state(folder / "part")
        assert len(half["walls/key"]) > 0 and np.abs(half["walls/xi"]).max() > 0
        _same(_rigid_state(folder / "whole"), _rigid_state(folder / "part"))
        for name in ("energy.csv", "walls.csv", "grains.csv", "bulk.csv"):
            assert (folder / "whole" / name).read_text() == (folder / "part" / name).read_text(), name
    comm.barrier()
