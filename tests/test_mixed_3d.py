"""Mixed 3D scenes: rigid grains beside peridynamic ones in one run (the all-rigid runs' bodies over
their nodes: quaternion orientation, body-frame angular momentum, the mesh's exact inertia tensor)."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from conftest import build_scene, scene_data, write_placement, write_scene
from perifem.cli import main
from perifem.mesh.rotations import quaternion_to_matrix
from perifem.rigid import RigidBody, RigidSystem
from perifem.rigid.body import body_from_mesh
from perifem.solver.checkpoint import CHECKPOINT
from perifem.solver.model import build_model
from perifem.solver.model_choice import choose_models
from perifem.solver.run import run_scene

HEADER = "x,y,z,qw,qx,qy,qz"
RHO = 1000.0

#: A rigid pacman (mouth 90 deg: three distinct principal moments) and a peridynamic ball, 1 mm
#: radius, coarse meshes (h = 0.5 mm), 1 m/s relative speed along x with a 0.1 mm offset in y
#: so that the rigid grain is set spinning; no gravity, no walls.
SCENE = {
    "packing": {"dim": 3, "container": [-0.003, -0.002, -0.002, 0.003, 0.002, 0.002]},
    "model": {"kind": "peridynamic"},
    "materials": {"m": {"rho": RHO, "K": 1.0e7}},
    "grains": [
        {"name": "rig", "family": "sphere_pacman", "params": {"mouth": "90deg"}, "size": 1.0e-3,
         "mesh_size": 5.0e-4, "material": "m", "model": "rigid", "placement": "rig.csv", "velocity": [0.5, 0.0, 0.0]},
        {"name": "pd", "family": "sphere_pacman", "params": {"mouth": 0}, "size": 1.0e-3,
         "mesh_size": 5.0e-4, "material": "m", "placement": "pd.csv", "velocity": [-0.5, 0.0, 0.0]},
    ],
    "loads": {"gravity": [0.0, 0.0, 0.0]},
    "contact": {"Kn": 2.5e22, "restitution": 0.5, "friction": 0.0},
    "time": {"steps": 300},
    "output": {"every": 50, "xdmf": False, "png": False},
}


def _scene(folder: Path, changes: dict | None = None, comm: MPI.Comm = MPI.COMM_SELF, half_gap: float = 0.98e-3):
    """:data:`SCENE` in ``folder``, the centres at -+``half_gap`` (m) along x (contact radius 0.475
    mm: the default touches from the start)."""
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
        write_placement(folder / "rig.csv", [[-half_gap, 1.0e-4, 0.0, 1, 0, 0, 0]], HEADER)
        write_placement(folder / "pd.csv", [[half_gap, 0.0, 0.0, 1, 0, 0, 0]], HEADER)
    comm.Barrier()
    return build_scene(scene_data(SCENE, changes), base_dir=folder)


def _angular_momentum(st) -> np.ndarray:
    """Total angular momentum about the origin (kg m^2/s): the free peridynamic nodes' and the rigid
    bodies' (exact inertia)."""
    nodal = np.einsum("n,nd->d", st._node_ke_mass, np.cross(st.x, st.v))
    return nodal + st.rigid.bodies.angular_momentum()


def test_a_3d_scene_mixing_rigid_and_peridynamic_types_is_chosen(tmp_path):
    assert choose_models(_scene(tmp_path)).kinds == ("rigid", "peridynamic")


@pytest.mark.slow
def test_perifem_run_of_a_mixed_3d_scene_writes_every_output(tmp_path):
    """``perifem run`` end to end: XDMF fields, summary.json with the 3D measures, the 3D
    pictures, final placements with unit quaternions."""
    _scene(tmp_path)
    write_scene(tmp_path / "mixed.toml", scene_data(SCENE))
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "mixed.toml"), "--out", str(out), "--quiet", "-o", "time.steps=100",
                 "-o", "output.xdmf=true", "-o", "output.png=true"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "mixed" and summary["steps"] == 100 and summary["grains"] == 2
    assert summary["contacts"] > 0 and summary["coordination_number"] == pytest.approx(1.0)
    assert (out / "fields.xdmf").exists() and (out / "fields.h5").stat().st_size > 0
    for png in ("initial.png", "final.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG" and (out / png).stat().st_size > 10_000
    rows = np.loadtxt(out / "final_rig.csv", delimiter=",", skiprows=1, ndmin=2)
    assert (out / "final_rig.csv").read_text().splitlines()[0] == "x,y,z,qw,qx,qy,qz,size"
    np.testing.assert_allclose(np.linalg.norm(rows[:, 3:7], axis=1), 1.0, atol=1e-12)

def test_mixed_3d_collision_keeps_momentum_and_the_rigid_grain_whole(tmp_path):
    """Through the collision (contact from the first step to about step 480 of 500): total
    linear and angular momentum (about the origin; the normal contact forces are central, no
    friction) stay at their initial values to round-off: measured 1e-20 kg m/s and 3e-24 kg m^2/s
    against the scales |M V| ~ 3e-6 and |M V| R ~ 2e-9, i.e. ~4e-15 and ~2e-15 relative; the bound
    is 1e-13 relative. The rigid grain keeps every node distance (to 1e-17 m); the stepper reports
    its body's energy; it is set spinning about all three axes."""
    st = build_model(_scene(tmp_path), MPI.COMM_SELF).stepper
    rig = np.isin(st.cloud.grain, st.rigid.gid)
    x0 = st.x[rig].copy()
    p0, L0 = st.momentum(), _angular_momentum(st)
    p_scale = float(np.abs(st._free_mass[:, None] * st.v).sum())
    L_scale = p_scale * 1e-3
    dp = dL = 0.0
    contacts = 0
    for _ in range(500):
        st.step()
        dp = max(dp, float(np.abs(st.momentum() - p0).max()))
        dL = max(dL, float(np.abs(_angular_momentum(st) - L0).max()))
        contacts = max(contacts, st.stats.contacts)
    assert contacts > 0
    assert dp < 1e-13 * p_scale and dL < 1e-13 * L_scale
    d0 = np.linalg.norm(x0[:, None] - x0[None], axis=2)
    d1 = np.linalg.norm(st.x[rig][:, None] - st.x[rig][None], axis=2)
    assert np.abs(d1 - d0).max() < 1e-14 * 1e-3
    body = st.rigid.bodies
    assert st.grain_rigid_energy()[st.rigid.gid[0]] == st.rigid.energy()[0] == body.kinetic_energy()
    assert np.all(np.abs(body.angular_velocity()[0]) > 1.0)  # rad/s: the offset impact turned it
    assert body.v[0, 0] < 0 < st.grain_centres()[1][1, 0]  # they bounce apart


def test_free_rigid_grain_in_a_pd_run_follows_the_all_rigid_integrator(tmp_path):
    """A rigid pacman (three distinct moments) spinning about a general axis in free flight, the
    peridynamic ball flying away: its nodes follow the all-rigid 3D integrator (a RigidSystem of
    the same nodes with the exact mass properties of the mesh, :func:`body_from_mesh`) to rounding
    over 600 steps and 6 rad of rotation, with the same energy; the space angular momentum stays
    as set."""
    scene = _scene(tmp_path, {"grains.0.velocity": [-0.1, 0.05, 0.0], "grains.1.velocity": [1.0, 0.0, 0.0]},
                   half_gap=1.5e-3)
    model = build_model(scene, MPI.COMM_SELF)
    st = model.stepper
    rig = np.isin(st.cloud.grain, st.rigid.gid)
    ref = model.system.references[model.system.grain_ref[0]]
    exact = body_from_mesh(ref.points, ref.cells, RHO)
    body = RigidBody(exact.mass, st.rigid.bodies.x[0].copy(), exact.inertia)  # placed unturned
    np.testing.assert_allclose(body.centroid, exact.centroid + model.system.transforms[0].translation, atol=1e-18)
    w = np.array([3000.0, -4000.0, 6000.0])  # rad/s
    V = np.array([-0.1, 0.05, 0.0])
    v = st.v.copy()
    v[rig] = V + np.cross(w, st.x[rig] - body.centroid)
    st.set_velocity(v)
    moments = np.sort(st.rigid.bodies.inertia[0])
    assert np.diff(moments).min() > 0.05 * moments.max()  # asymmetric: no near-degenerate axes
    reference = RigidSystem([body], np.zeros(int(rig.sum()), int), st.x[rig], body.centroid[None],
                            np.array([[1.0, 0, 0, 0]]), velocity=V[None], omega=w[None], dt=st.dt)
    e0 = st.rigid.energy()[0]
    spin0 = _spin(st.rigid.bodies)
    steps = 600
    for _ in range(steps):
        st.step()
    reference.step(steps)
    assert np.linalg.norm(w) * st.time > 6.0
    x_ref, v_ref = reference.node_state()
    np.testing.assert_allclose(st.x[rig], x_ref, rtol=0, atol=1e-12 * 1e-3)
    np.testing.assert_allclose(st.v[rig], v_ref, rtol=0, atol=1e-12 * np.linalg.norm(w) * 1e-3)
    assert st.rigid.energy()[0] == pytest.approx(reference.kinetic_energy(), rel=1e-12)
    assert st.rigid.energy()[0] == pytest.approx(e0, rel=1e-4)  # the splitting: O(dt^2), no drift (4e-6 here)
    np.testing.assert_allclose(_spin(st.rigid.bodies), spin0, rtol=1e-13)


def _spin(rigid) -> np.ndarray:
    """Space-frame spin angular momenta Q pi (kg m^2/s) of 3D rigid grains."""
    return np.einsum("nij,nj->ni", quaternion_to_matrix(rigid.q), rigid.pi)


RESUME_STEPS = 300  # the grains touch from the first step to about step 480: the checkpoint at 150 is in contact


def _checkpoint(out: Path) -> dict:
    with h5py.File(out / CHECKPOINT, "r") as f:
        return {n: f[n][...] for n in ("nodes/x", "nodes/v", "nodes/a", "rigid/gid", "rigid/state", "contact/key",
                                       "contact/xi", "contact/rel", "bonds0/mu", "run/energy_rows")} \
            | {"step": int(f.attrs["step"])}


def _resumes_bit_for_bit(folder: Path, comm: MPI.Comm) -> None:
    """A mixed 3D run (friction 0.3: the friction history is loaded too) stopped at step 150 and
    resumed ends in the state of the uninterrupted run, bit for bit: nodes, rigid grains
    (centre, quaternion, velocity, body-frame angular momentum, last force and torque), contact
    history, bonds, energy rows."""
    scene = _scene(folder, {"contact.friction": 0.3}, comm)
    whole, part = folder / "whole", folder / "part"
    run_scene(scene, whole, quiet=True, max_steps=RESUME_STEPS, comm=comm)
    run_scene(scene, part, quiet=True, max_steps=RESUME_STEPS // 2, comm=comm)
    if comm.rank == 0:
        half = _checkpoint(part)
        assert half["rigid/state"].shape == (1, 19)  # c (3), q (4), V (3), pi (3), F (3), T (3)
        assert np.abs(half["rigid/state"][0, 13:]).min() > 0  # loaded: force and torque on every axis
        assert len(half["contact/key"]) > 0
    s = run_scene(scene, part, quiet=True, max_steps=RESUME_STEPS, comm=comm, resume=True)
    assert s["model"] == "mixed" and s["resumed_from_step"] == RESUME_STEPS // 2
    if comm.rank == 0:
        a, b = _checkpoint(whole), _checkpoint(part)
        assert a["step"] == RESUME_STEPS
        for name in a:
            assert np.array_equal(a[name], b[name]), name  # bit for bit
    comm.Barrier()


@pytest.mark.slow
def test_mixed_3d_run_resumes_bit_for_bit(tmp_path):
    _resumes_bit_for_bit(tmp_path, MPI.COMM_SELF)


@pytest.mark.slow
@pytest.mark.mpi
def test_mixed_3d_run_resumes_bit_for_bit_on_two_ranks(tmp_path_factory):
    """One grain per rank (grains are whole per rank: the rank of the peridynamic ball holds no
    rigid grain)."""
    comm = MPI.COMM_WORLD
    folder = Path(comm.bcast(str(tmp_path_factory.mktemp("mixed3d")) if comm.rank == 0 else None))
    _resumes_bit_for_bit(folder, comm)


BALL = {"family": "sphere_pacman", "params": {"mouth": 0}, "size": 1.0e-3, "mesh_size": 5.0e-4, "material": "m"}

#: Two rigid balls (R = 1 mm, h = R/2) head on at 1 m/s relative speed, restitution 0.5, no
#: friction, no gravity; surfaces 0.6 mm apart (contact radius 0.475 mm).
PAIR = {
    "packing": {"dim": 3, "container": [-0.004, -0.003, -0.003, 0.004, 0.003, 0.006]},
    "model": {"kind": "rigid"},
    "materials": {"m": {"rho": RHO, "K": 1.0e7}, "soft": {"rho": RHO, "K": 1.0e6}},
    "grains": [dict(BALL, name="left", placement="left.csv", velocity=[0.5, 0.0, 0.0]),
               dict(BALL, name="right", placement="right.csv", velocity=[-0.5, 0.0, 0.0])],
    "loads": {"gravity": [0.0, 0.0, 0.0]},
    "contact": {"Kn": 2.5e22, "restitution": 0.5, "friction": 0.0},
    "time": {"t_end": 1.0e-3},
    "output": {"every": 50, "xdmf": False, "png": False},
}


@pytest.mark.slow
def test_rigid_pair_keeps_its_restitution_beside_a_peridynamic_grain_in_3d(tmp_path):
    """The rigid pair alone (the all-rigid runner) and with a soft peridynamic ball at rest far
    away (the mixed runner, rigid balls moving as bodies over their nodes), at the same dt: the same
    calibrated damping ratio of the pair, the calibration's target restitution 0.5 in the all-rigid
    run (the balls meet in the calibration's relative orientation, the right one turned by pi about
    z: on this coarse mesh, h = R/2, identity orientations give e = 0.42 with the same law) and the
    same restitution in the mixed run to 1e-9: both runners step the same bodies (the mesh's exact
    mass, centroid and inertia) with the same splitting."""
    write_placement(tmp_path / "left.csv", [[-1.3e-3, 0, 0, 1, 0, 0, 0]], HEADER)
    write_placement(tmp_path / "right.csv", [[1.3e-3, 0, 0, 0, 0, 0, 1]], HEADER)
    write_placement(tmp_path / "far.csv", [[0.0, 0.0, 4.0e-3, 1, 0, 0, 0]], HEADER)
    data = scene_data(PAIR)
    data["grains"].append(dict(BALL, name="far", material="soft", model="peridynamic", placement="far.csv"))
    mixed = run_scene(build_scene(data, base_dir=tmp_path), tmp_path / "mixed", quiet=True, comm=MPI.COMM_SELF)
    alone = run_scene(build_scene(scene_data(PAIR, {"time.dt": mixed["dt"]}), base_dir=tmp_path), tmp_path / "alone",
                      quiet=True, comm=MPI.COMM_SELF)
    assert mixed["model"] == "mixed" and alone["model"] == "rigid" and mixed["steps"] == alone["steps"]
    assert mixed["contact_zeta"]["left-right"] == alone["contact_zeta"]["left-right"]
    v_mixed, v_alone = np.array(mixed["grain_velocity_final"]), np.array(alone["grain_velocity_final"])
    e_mixed, e_alone = (v[1, 0] - v[0, 0] for v in (v_mixed, v_alone))  # over the approach speed 1 m/s
    assert e_alone == pytest.approx(0.5, abs=0.01)  # the calibration target
    assert e_mixed == pytest.approx(e_alone, rel=1e-9), (e_mixed, e_alone)
    assert np.abs(v_mixed[2]).max() < 1e-20  # the far ball was never touched
