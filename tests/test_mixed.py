"""Mixed scenes: rigid grains beside peridynamic ones in one run (rigid bodies over their nodes)."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.rigid.body import body_from_mesh
from perifem.scene.load import FrozenMap, load_scene
from perifem.solver.model_choice import choose_models
from perifem.solver.model import build_model
from perifem.solver.run import run_scene

VALIDATION = Path(__file__).parents[1] / "experiments" / "validation"


@pytest.fixture()
def mixed():
    """pd_two_disks with its left disk rigid: a rigid disk hits a peridynamic one head on."""
    scene = load_scene(VALIDATION / "pd_two_disks.toml")
    grains = (dataclasses.replace(scene.grains[0], model="rigid"), scene.grains[1])
    return dataclasses.replace(scene, grains=grains)


def test_mixed_scene_is_chosen(mixed):
    assert choose_models(mixed).kinds == ("rigid", "peridynamic")  # 3D: tests/test_mixed_3d.py


@pytest.mark.slow
def test_rigid_disk_stays_rigid_and_momentum_is_kept(mixed):
    """Through the collision: total momentum is conserved to round-off, the rigid disk's nodes keep
    every pairwise distance, the peridynamic disk deforms, energy (kinetic + elastic) is kept to 1%."""
    model = build_model(mixed, MPI.COMM_SELF)
    st = model.stepper
    left = model.system.node_type == 0
    assert not any(np.isin(op.bonds.i, np.flatnonzero(left)).any() for op in model.ops)  # rigid: no bonds
    x0 = st.x[left].copy()
    p0, e0 = st.momentum(), st.kinetic_energy()
    strain = 0.0
    for _ in range(3000):
        st.step()
        strain = max(strain, st.elastic_energy())
    d0 = np.linalg.norm(x0[:, None] - x0[None], axis=2)
    d1 = np.linalg.norm(st.x[left][:, None] - st.x[left][None], axis=2)
    np.testing.assert_allclose(d1, d0, atol=1e-15)
    scale = 0.5 * 1200.0 * np.pi * 1e-6  # |m v| of one disk (kg m/s per m)
    np.testing.assert_allclose(st.momentum(), p0, atol=1e-12 * scale)
    assert strain > 0.0  # the peridynamic disk deformed on impact
    assert st.kinetic_energy() + st.elastic_energy() == pytest.approx(e0, rel=1e-2)
    c, v = st.grain_centres()
    assert v[0, 0] < 0 < v[1, 0]  # they bounced apart


def test_spinning_rigid_grain_keeps_its_angular_momentum(mixed):
    """A rigid disk spinning in free flight (no contact): rigid-body energy and angular momentum
    exactly as set, with the exact inertia of its mesh (the all-rigid runs' body); its nodes on
    their circle, moving rigidly (their kinetic energy that of the lumped nodal inertia, 1.8% above
    the mesh's at this h)."""
    model = build_model(mixed, MPI.COMM_SELF)
    st = model.stepper
    left = model.system.node_type == 0
    body = st.rigid.bodies
    ref = model.system.references[model.system.grain_ref[0]]
    exact = body_from_mesh(ref.points, ref.cells, mixed.materials[mixed.grains[0].material].rho)
    assert body.inertia[0] == pytest.approx(exact.inertia, rel=1e-14) and body.mass[0] == pytest.approx(exact.mass)
    c0 = body.x[0].copy()  # its centre of mass
    w = 2000.0  # rad/s
    v = st.v.copy()
    r = st.x[left] - c0
    v[left] = [0.1, 0.0] + w * np.column_stack([-r[:, 1], r[:, 0]])
    v[~left] = [1.0, 0.0]  # the peridynamic disk flies away: no contact
    st.set_velocity(v)
    assert body.omega[0] == pytest.approx(w, rel=1e-12)  # the rigid motion of the nodes, fitted
    e0 = st.grain_rigid_energy()[0]
    assert e0 == pytest.approx(0.5 * exact.mass * 0.1**2 + 0.5 * exact.inertia * w**2, rel=1e-12)
    radius0 = np.linalg.norm(st.x[left] - c0, axis=1)
    for _ in range(500):
        st.step()
    assert st.grain_rigid_energy()[0] == pytest.approx(e0, rel=1e-12)
    assert body.omega[0] == pytest.approx(w, rel=1e-12)
    nodal = 0.5 * np.einsum("n,nd,nd->", st.mass[left], st.v[left], st.v[left])
    m, rr = st.mass[left], np.einsum("nd,nd->n", st.x[left] - body.x[0], st.x[left] - body.x[0])
    assert nodal == pytest.approx(0.5 * m.sum() * 0.1**2 + 0.5 * (m * rr).sum() * w**2, rel=1e-12)
    assert 1e-3 < abs((m * rr).sum() / exact.inertia - 1.0) < 0.05  # lumped nodal inertia: 1.8% above
    assert np.linalg.norm(body.x[0] - c0 - [0.1 * st.time, 0.0]) < 1e-15
    np.testing.assert_allclose(np.linalg.norm(st.x[left] - body.x[0], axis=1), radius0, atol=1e-15)


@pytest.mark.slow
def test_mixed_run_resumes_exactly(mixed, tmp_path):
    full = run_scene(mixed, tmp_path / "full", quiet=True, max_steps=400, comm=MPI.COMM_SELF)
    part = dataclasses.replace(mixed, output=dataclasses.replace(mixed.output, xdmf=False, png=False))
    run_scene(part, tmp_path / "leg", quiet=True, max_steps=200, comm=MPI.COMM_SELF)
    resumed = run_scene(part, tmp_path / "leg", quiet=True, max_steps=400, comm=MPI.COMM_SELF, resume=True)
    assert full["model"] == "mixed"
    for key in ("kinetic_energy_final", "elastic_energy_final", "momentum_final", "height_max"):
        assert resumed[key] == full[key], key


def test_rigid_pair_keeps_its_restitution_beside_a_peridynamic_grain(tmp_path):
    """The calibrated rigid collision (restitution 0.5) with a peridynamic disk at rest far away in
    the scene (the mixed runner, rigid disks moving as bodies over their nodes): the same damping
    ratio as in the all-rigid run, and at the same dt the same measured restitution (to the 12
    digits of grains.csv; with Tsuji's ratio, as mixed scenes had before, e was ~0.9)."""
    scene = load_scene(VALIDATION / "two_grain_collision.toml")
    (tmp_path / "far.csv").write_text("x,y,theta\n0.0045,0.0015,0.0\n")
    far = dataclasses.replace(scene.grains[1], name="far", model="peridynamic", velocity=(0.0, 0.0),
                              placement=tmp_path / "far.csv", material="soft")  # soft: a longer PD step
    soft = dataclasses.replace(scene.materials["stiff"], name="soft", K=2e7)
    span = dataclasses.replace(scene.time, steps=None, t_end=1.92e-4)
    mixed = dataclasses.replace(scene, grains=scene.grains + (far,), materials=FrozenMap({**scene.materials, "soft": soft}),
                                time=span)
    s = run_scene(mixed, tmp_path / "mixed", quiet=True, comm=MPI.COMM_SELF)
    rigid = run_scene(dataclasses.replace(scene, time=dataclasses.replace(span, dt=s["dt"])), tmp_path / "rigid",
                      quiet=True, comm=MPI.COMM_SELF)
    assert s["model"] == "mixed" and rigid["model"] == "rigid" and s["steps"] == rigid["steps"]
    assert s["contact_zeta"]["left-right"] == rigid["contact_zeta"]["left-right"] > 1.0
    rows = np.loadtxt(tmp_path / "mixed" / "grains.csv", delimiter=",", skiprows=1)
    last = rows[rows[:, 0] == rows[-1, 0]]
    e_mixed = last[1, 5] - last[0, 5]  # grains 0 and 1: separation speed over the approach speed 1 m/s
    v = np.array(rigid["grain_velocity_final"])
    e_rigid = v[1, 0] - v[0, 0]
    assert e_rigid == pytest.approx(0.5, rel=0.05)
    assert e_mixed == pytest.approx(e_rigid, rel=1e-10, abs=1e-11)
    assert np.abs(last[2, 5:]).max() < 1e-12  # the far disk was never touched


@pytest.mark.slow
@pytest.mark.mpi
def test_mixed_collision_on_two_ranks_equals_serial(mixed):
    """The two disks on one rank each (grains are whole per rank): the same collision as serial."""
    comm = MPI.COMM_WORLD
    results = []
    for c in (comm, MPI.COMM_SELF):
        st = build_model(mixed, c).stepper
        for _ in range(1500):
            st.step()
        results.append((st.kinetic_energy(), st.elastic_energy(), st.grain_centres()[1]))
    (k1, e1, v1), (k0, e0, v0) = results
    assert k1 == pytest.approx(k0, rel=1e-9) and e1 == pytest.approx(e0, rel=1e-9, abs=1e-12 * k0)
    np.testing.assert_allclose(v1, v0, rtol=1e-9, atol=1e-12)
