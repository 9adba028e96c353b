"""perifem run with modal grains (rigid body + elastic modes): the same loop, outputs and checkpoints.

Zero modes leave the rigid grains of the rigid engine (the same mass, centroid, inertia, contact
nodes, laws and step), so a modal run with ``model.modes = 0`` must follow the rigid run to
rounding. With modes, an oblique undamped collision conserves momentum to round-off and energy to
the Verlet error, and the modes take energy out of the rebound (the restitution against full PD
and rigid grains is measured by ``experiments/validation/modal_run_collision.py``). Resumed runs
equal uninterrupted ones bit for bit (the checkpoint holds the amplitudes, rates and last modal
forces). Bad mode settings are refused naming the scene key, before any work.
"""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import VALIDATION, build_scene, scene_data
from mpi4py import MPI

from perifem.scene.load import SceneError
from perifem.solver.checkpoint import CHECKPOINT
from perifem.modal.body import MAX_PHASE
from perifem.solver.modal_run import build_modal, reference_modes
from perifem.solver.model_choice import choose_models
from perifem.solver.run import run_scene


@pytest.fixture(autouse=True)
def mode_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PERIFEM_MODES_CACHE", str(tmp_path_factory.getbasetemp() / "modes"))


def _scene(name: str, kind: str, **changes):
    """A validation scene with every grain type of model ``kind`` and ``changes`` (dotted keys)."""
    data = scene_data(VALIDATION / f"{name}.toml", {"model.kind": kind, "output.xdmf": False, "output.png": False})
    for g in data["grains"]:
        g["model"] = kind
    return build_scene(scene_data(data, changes))


def _oblique(kind: str, **changes):
    """The rigid validation collision made oblique, with friction (the friction history is loaded)."""
    return _scene("two_grain_collision", kind, **{"contact.friction": 0.5, "grains.0.velocity": [0.5, 0.3],
                                                  "grains.1.velocity": [-0.5, -0.3], "output.every": 10,
                                                  "time.steps": 300, **changes})


def _rows(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


# --- zero modes: the rigid engine ----------------------------------------------------------------
def test_zero_modes_follow_the_rigid_engine(tmp_path):
    rigid = run_scene(_oblique("rigid"), tmp_path / "rigid", quiet=True, comm=MPI.COMM_SELF)
    modal = run_scene(_oblique("modal", **{"model.modes": 0}), tmp_path / "modal", quiet=True, comm=MPI.COMM_SELF)
    assert modal["model"] == "modal" and rigid["model"] == "rigid"
    assert modal.keys() == rigid.keys()
    assert modal["dt"] == rigid["dt"] and modal["steps"] == rigid["steps"] == 300
    assert modal["contact_zeta"] == rigid["contact_zeta"]
    v_rigid, v_modal = np.array(rigid["grain_velocity_final"]), np.array(modal["grain_velocity_final"])
    assert np.abs(v_rigid).min() > 0.05  # they collided with friction: both components changed
    np.testing.assert_allclose(v_modal, v_rigid, rtol=1e-11, atol=1e-14)
    for name in ("grains.csv", "energy.csv"):
        np.testing.assert_allclose(_rows(tmp_path / "modal" / name), _rows(tmp_path / "rigid" / name), rtol=1e-9,
                                   atol=1e-15, err_msg=name)


def test_zero_modes_rest_on_the_floor_like_a_rigid_grain(tmp_path):
    """A grain under gravity on a floor with friction: walls.csv holds the time-averaged reaction."""
    changes = {"time.steps": 4000, "output.every": 500}
    rigid = run_scene(_scene("resting_grain", "rigid", **changes), tmp_path / "rigid", quiet=True,
                      comm=MPI.COMM_SELF)
    modal = run_scene(_scene("resting_grain", "modal", **changes, **{"model.modes": 0}), tmp_path / "modal",
                      quiet=True, comm=MPI.COMM_SELF)
    weight = -rigid["wall_reactions"][0][1]
    assert weight > 0
    np.testing.assert_allclose(_rows(tmp_path / "modal" / "walls.csv"), _rows(tmp_path / "rigid" / "walls.csv"),
                               rtol=1e-9, atol=1e-12 * weight)
    np.testing.assert_allclose(modal["wall_reactions"], rigid["wall_reactions"], rtol=1e-9, atol=1e-12 * weight)


# --- modes: conservation and deformed outputs ----------------------------------------------------
def test_undamped_oblique_modal_collision_conserves_momentum_and_energy(tmp_path):
    scene = _oblique("modal", **{"model.modes": 8, "contact.restitution": 1.0, "contact.friction": 0.0,
                                 "time.steps": 1500})
    s = run_scene(scene, tmp_path / "modal", quiet=True, comm=MPI.COMM_SELF)
    rigid = run_scene(_oblique("rigid", **{"contact.restitution": 1.0, "contact.friction": 0.0}),
                      tmp_path / "rigid", quiet=True, comm=MPI.COMM_SELF)
    e0 = s["kinetic_energy_initial"]
    mass_speed = 2.0 * e0 / np.hypot(0.5, 0.3)  # |p| of one grain
    assert np.abs(s["momentum_final"]).max() < 1e-13 * mass_speed
    energy = _rows(tmp_path / "modal" / "energy.csv")  # step, time, kinetic, elastic, ...
    total = energy[:, 2] + energy[:, 3]
    assert np.abs(total / e0 - 1.0).max() < 1e-2  # Verlet at the contact frequency
    assert energy[-1, 3] > 1e-3 * e0  # the modes ring after the impact
    v = np.array(s["grain_velocity_final"])
    v_rigid = np.array(rigid["grain_velocity_final"])
    assert v[1, 0] - v[0, 0] < v_rigid[1, 0] - v_rigid[0, 0]  # energy left in vibration: a lower rebound
    assert s["dt"] < rigid["dt"]  # the contact node is lighter on a compliant grain


@pytest.mark.slow
def test_mass_scaled_modes_keep_the_static_deformation_at_a_larger_step(tmp_path):
    """A grain resting on the floor (gravity, friction, damped modes): with the modal masses times
    25 the contact step is larger and the grain settles to the same deformation (the modes'
    static compliance is kept); the undamped oblique collision still conserves momentum and the
    (scaled) energy."""
    settled = {}
    for mu in (1.0, 25.0):
        scene = _scene("resting_grain", "modal", **{"model.modes": 4, "model.modal_damping": 0.5,
                                                    "model.mode_mass_scale": mu, "time.dt": ..., "time.steps": 6000})
        model = build_modal(scene, MPI.COMM_SELF)
        engine = model.engine
        t_end = 6000 * 1.0e-7
        while engine.time < t_end:
            engine.step()
        settled[mu] = (model.ts.dt, engine.bodies.q.copy(), engine.bodies.qdot.copy())
    (dt1, q1, v1), (dt25, q25, v25) = settled[1.0], settled[25.0]
    assert dt25 > 1.5 * dt1
    assert np.abs(q1).max() > 0
    np.testing.assert_allclose(q25, q1, rtol=0, atol=1e-3 * np.abs(q1).max())  # the same static deformation
    s = run_scene(_oblique("modal", **{"model.modes": 8, "model.mode_mass_scale": 25.0, "contact.restitution": 1.0,
                                       "contact.friction": 0.0, "time.steps": 800}), tmp_path / "mu", quiet=True,
                  comm=MPI.COMM_SELF)
    energy = _rows(tmp_path / "mu" / "energy.csv")
    total = energy[:, 2] + energy[:, 3]
    assert np.abs(total / s["kinetic_energy_initial"] - 1.0).max() < 1e-2
    assert np.abs(s["momentum_final"]).max() < 1e-13 * 2.0 * s["kinetic_energy_initial"] / np.hypot(0.5, 0.3)


def _settled_modal(scene, t_end: float):
    """A modal model of ``scene`` stepped to ``t_end`` (s)."""
    model = build_modal(scene, MPI.COMM_SELF)
    while model.engine.time < t_end:
        model.engine.step()
    return model


def _all_modes(scene, model):
    """Every elastic mode of the grain's mesh but the highest, as ``reference_modes`` gives them."""
    most = len(model.system.references[0].points) * 2 - 3 - 1
    return reference_modes(scene_with(scene, modes=most), model.system)


def scene_with(scene, **model):
    return dataclasses.replace(scene, model=dataclasses.replace(scene.model, **model))


def test_a_resting_modal_grain_holds_the_static_energy_of_its_modes_and_misses_the_rest(tmp_path):
    """A grain resting on the floor with damped modes settles to the static solution of its 8
    modes under its contact forces, sum (phi^T f)^2 / (2 w^2), to 1e-3; the same forces on more modes
    of the same mesh give more energy, and on all of them several times more: a point contact
    loads the fast local modes that a truncated set leaves out (its residual flexibility)."""
    scene = _scene("resting_grain", "modal", **{"model.modes": 8, "model.modal_damping": 0.5, "time.dt": ...,
                                                "time.steps": 6000})
    model = _settled_modal(scene, 6.0e-4)
    modal, f = model.engine.bodies, model.engine.forces.nodal
    kinetic, strain = modal.modal_energy()
    assert strain > 0 and kinetic < 1e-6 * strain
    weight = 5000.0 * modal.rigid.mass[0]  # N/m
    assert f[:, 1].sum() == pytest.approx(weight, rel=1e-3)  # the floor carries the weight
    assert strain == pytest.approx(modal.static_energy(f).sum(), rel=1e-3)
    more = modal.static_energy(f, reference_modes(scene_with(scene, modes=32), model.system)).sum()
    full = modal.static_energy(f, _all_modes(scene, model)).sum()
    assert strain < more < full and full > 3.0 * strain


@pytest.mark.slow
def test_a_resting_pd_disk_holds_the_static_energy_of_all_its_modes(tmp_path):
    """A soft disk (E = 1e7 Pa, g = 1000 m/s^2, strains ~1e-4) resting on the floor: the full PD
    run, still ringing, holds on average (mean sqrt(U))^2 over its second half the static strain
    energy of the complete linearized operator under the contact load of the modal grain, within
    10%; 8 modes hold less than a fifth of it. Each model has its contact damping (PD: grain centres)."""
    soft = {"materials.stiff.K": 7.5e6, "loads.gravity": [0.0, -1000.0], "time.steps": ..., "time.t_end": 1.0e-2}
    pd = _scene("resting_grain", "peridynamic", **soft, **{"contact.damping": "centre", "contact.zeta_from": "formula",
                                                           "output.every": 50})
    run_scene(pd, tmp_path / "pd", quiet=True, comm=MPI.COMM_SELF)
    energy = _rows(tmp_path / "pd" / "energy.csv")  # step, time, kinetic, elastic (the bonds), ...
    tail = energy[energy[:, 1] >= 0.5 * energy[-1, 1], 3]
    u_pd = np.sqrt(tail).mean() ** 2
    scene = _scene("resting_grain", "modal", **soft, **{"model.modes": 8, "model.modal_damping": 0.5})
    model = _settled_modal(scene, 2.0e-3)
    modal, f = model.engine.bodies, model.engine.forces.nodal
    full = modal.static_energy(f, _all_modes(scene, model)).sum()
    assert full == pytest.approx(u_pd, rel=0.1)
    assert modal.modal_energy()[1] < 0.2 * u_pd


def test_outputs_place_every_node_on_the_deformed_grain(tmp_path):
    scene = _oblique("modal", **{"model.modes": 8})
    engine = build_modal(scene, MPI.COMM_SELF).engine
    while engine.contact_count() == 0 and engine.step_count < 2000:
        engine.step()
    for _ in range(20):
        engine.step()
    x, v = engine.node_state()
    xc, vc = engine.bodies.node_state()
    idx = np.searchsorted(engine.cloud.global_index, engine.nodes.gid)
    np.testing.assert_allclose(x[idx], xc, rtol=0, atol=1e-15)
    np.testing.assert_allclose(v[idx], vc, rtol=0, atol=1e-12)
    q = engine.bodies.q.copy()
    assert np.abs(q).max() > 0  # in contact: deformed
    engine.bodies.q[:] = 0.0
    x_rigid, _ = engine.node_state()  # the same frame, undeformed
    engine.bodies.q[:] = q
    u = np.linalg.norm(x - x_rigid, axis=1)
    interior = ~engine.cloud.boundary
    assert u[interior].max() > 0.1 * u.max() > 0  # every node, interior ones too, moves with the modes


# --- checkpoints ---------------------------------------------------------------------------------
def _state(out: Path) -> dict:
    with h5py.File(out / CHECKPOINT, "r") as f:
        names = ("bodies/gid", "bodies/state", "contact/key", "contact/xi", "run/energy_rows", "run/reaction_sums")
        return {n: f[n][...] for n in names} | {"step": int(f.attrs["step"]), "engine": str(f.attrs["engine"])}


def test_modal_resume_equals_uninterrupted_run_bit_for_bit(tmp_path):
    scene = _oblique("modal", **{"model.modes": 6, "model.modal_damping": 0.05, "time.steps": 700})
    whole = run_scene(scene, tmp_path / "whole", quiet=True, comm=MPI.COMM_SELF)
    bulk = _rows(tmp_path / "whole" / "bulk.csv")  # step, time, heights, rigid energy, contacts
    touching = bulk[bulk[:, -1] > 0, 0].astype(int)
    stop = int(touching[len(touching) // 2])  # an output step amid the contact
    run_scene(scene, tmp_path / "part", quiet=True, max_steps=stop, comm=MPI.COMM_SELF)
    half = _state(tmp_path / "part")
    assert half["step"] == stop and half["engine"] == "modal"
    assert len(half["contact/key"]) > 0 and np.abs(half["contact/xi"]).max() > 0  # friction loaded
    assert np.abs(half["bodies/state"][:, -18:]).max() > 0  # amplitudes, rates, modal forces set
    s = run_scene(scene, tmp_path / "part", quiet=True, comm=MPI.COMM_SELF, resume=True)
    assert s["resumed_from_step"] == stop and s["steps"] == 700
    a, b = _state(tmp_path / "whole"), _state(tmp_path / "part")
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    for name in ("energy.csv", "grains.csv", "bulk.csv"):
        assert (tmp_path / "whole" / name).read_text() == (tmp_path / "part" / name).read_text(), name
    assert s["grain_velocity_final"] == whole["grain_velocity_final"]
    with pytest.raises(ValueError, match="written by a modal run, the scene gives a rigid run"):
        run_scene(_oblique("rigid"), tmp_path / "part", quiet=True, comm=MPI.COMM_SELF, resume=True)


# --- auto ----------------------------------------------------------------------------------------
def _auto_pair(**changes):
    """The head-on collision (1 m/s) with both types ``auto`` and softer grains (K = 2e8 Pa: strain
    v/c = 2.1e-3, between the small-strain and linear bounds of a material without Gc)."""
    return _scene("two_grain_collision", "auto", **{"materials.stiff.K": 2.0e8, **changes})


def test_auto_chooses_modal_grains_for_elastic_strains_and_keeps_the_scene_runnable(tmp_path):
    both = choose_models(_auto_pair())
    assert both.kinds == ("modal", "modal") and both.all_modal
    assert all("auto -> modal" in r and "between" in r for r in both.reasons)
    # a stiffer second type alone would be rigid: it becomes modal beside the modal one
    hard = choose_models(_auto_pair(**{"materials.hard.rho": 1200.0, "materials.hard.K": 2.0e10,
                                       "grains.1.material": "hard"}))
    assert hard.kinds == ("modal", "modal") and "auto -> rigid" in hard.reasons[1]
    assert "as another type's grains are modal" in hard.reasons[1]
    # beside a type given rigid, the scene cannot run modal grains: peridynamic
    given = choose_models(_auto_pair(**{"grains.1.model": "rigid"}))
    assert given.kinds == ("peridynamic", "rigid") and "cannot run modal grains" in given.reasons[0]
    s = run_scene(_auto_pair(**{"time.steps": 20}), tmp_path / "auto", quiet=True, comm=MPI.COMM_SELF)
    assert s["model"] == "modal" and "auto -> modal" in s["model_reason"]


def test_the_run_keeps_the_modes_its_contact_step_resolves():
    """Soft contact (Kn = 2e23, the materials' 3.5e25): even the slowest mode turns more than
    MAX_PHASE per contact step, so the grains are left rigid (the rigid engine's step), and the log
    says so; at the materials' stiffness every one of the 32 modes is resolved."""
    lines = []
    soft = build_modal(_oblique("modal", **{"model.modes": 32, "contact.kn_from": ..., "contact.Kn": 2e23}),
                       MPI.COMM_SELF, log=lines.append)
    rigid = build_modal(_oblique("modal", **{"model.modes": 0, "contact.kn_from": ..., "contact.Kn": 2e23}),
                        MPI.COMM_SELF)
    assert [m.k for m in soft.modes] == [0, 0] and soft.ts.dt == rigid.ts.dt
    assert any("0 of 32, 0 of 32 per reference mesh; the faster ones are left out" in line for line in lines)
    stiff = build_modal(_oblique("modal", **{"model.modes": 32}), MPI.COMM_SELF)
    assert [m.k for m in stiff.modes] == [32, 32]
    assert stiff.ts.limit * max(m.omega.max() for m in stiff.modes) <= MAX_PHASE


# --- refusals ------------------------------------------------------------------------------------
def test_bad_mode_settings_are_refused_naming_the_key(tmp_path):
    with pytest.raises(SceneError, match=r"model\.modes"):
        _oblique("modal", **{"model.modes": -1})
    with pytest.raises(SceneError, match="model.modes and model.mode_cutoff are mutually exclusive"):
        _oblique("modal", **{"model.modes": 4, "model.mode_cutoff": 1e6})
    with pytest.raises(ValueError, match=r"model\.modes = 100000 exceeds the \d+ elastic modes"):
        run_scene(_oblique("modal", **{"model.modes": 100000}), tmp_path / "big", quiet=True, comm=MPI.COMM_SELF)
    with pytest.raises(ValueError, match=r"model\.mode_cutoff: .*below the lowest elastic frequency"):
        run_scene(_oblique("modal", **{"model.mode_cutoff": 1.0}), tmp_path / "low", quiet=True, comm=MPI.COMM_SELF)
    mixed = _oblique("modal", **{"grains.1.model": "rigid"})
    with pytest.raises(ValueError, match="every grain type is modal"):
        run_scene(mixed, tmp_path / "mixed", quiet=True, comm=MPI.COMM_SELF)
    assert not any((tmp_path / d).exists() for d in ("big", "low", "mixed"))


# --- MPI -----------------------------------------------------------------------------------------
@pytest.mark.mpi
def test_modal_run_serial_equals_two_ranks(tmp_path_factory):
    """The oblique modal collision with one grain per rank: the modes are computed on rank 0 and
    broadcast, contact crosses the ranks; velocities agree with the serial run to 1e-12 m/s."""
    comm = MPI.COMM_WORLD
    out = Path(comm.bcast(str(tmp_path_factory.mktemp("modal_mpi")) if comm.rank == 0 else None))
    scene = _oblique("modal", **{"model.modes": 6, "time.steps": 700})
    par = run_scene(scene, out / "par", quiet=True, comm=comm)
    ser = run_scene(scene, out / f"serial{comm.rank}", quiet=True, comm=MPI.COMM_SELF)
    assert par["provenance"]["ranks"] == comm.size
    assert ser["grain_velocity_final"][0][0] < 0  # the collision is over
    np.testing.assert_allclose(par["grain_velocity_final"], ser["grain_velocity_final"], rtol=0, atol=1e-12)
    assert par["kinetic_energy_final"] == pytest.approx(ser["kinetic_energy_final"], rel=1e-12)
    assert par["elastic_energy_final"] == pytest.approx(ser["elastic_energy_final"], rel=1e-9)
