"""Material damping of peridynamic grains (perifem.solver.internal_damping): the grains' internal
motion decays at the material's rate, their momentum and angular momentum are kept, and modal
grains of the same material get the matching damping ratio of every mode."""
import math

import numpy as np
import pytest
from mpi4py import MPI

from perifem.compiled import configure
from perifem.scene.load import load_scene
from perifem.solver.build import build_grains
from perifem.solver.internal_damping import InternalDamping
from perifem.solver.modal_run import modal_damping_ratios, reference_modes
from perifem.solver.model import build_model
from perifem.solver.rigid_fit import rigid_fit

SCENE = """
[packing]
dim = 2
container = [-0.002, -0.002, 0.002, 0.002]
[model]
kind = "{kind}"
{modal}[materials.soft]
rho = 1200.0
K = 2.0e7
internal_damping = {gamma}
[[grains]]
name = "disk"
family = "circle"
size = 1.0e-3
mesh_size = 2.5e-4
material = "soft"
placement = "at.csv"
[loads]
gravity = [0.0, 0.0]
[time]
steps = 10
{scheme}"""


def _scene(tmp_path, gamma, kind="peridynamic", modal="", scheme=""):
    (tmp_path / "at.csv").write_text("x,y,theta\n0.0,0.0,0.0\n")
    (tmp_path / "scene.toml").write_text(SCENE.format(gamma=gamma, kind=kind, modal=modal, scheme=scheme))
    return load_scene(tmp_path / "scene.toml")


def _invariants(st):
    m = st.mass
    c = (m[:, None] * st.x).sum(0) / m.sum()
    r = st.x - c
    return (m[:, None] * st.v).sum(0), float((m * (r[:, 0] * st.v[:, 1] - r[:, 1] * st.v[:, 0])).sum())


def _internal_energy(st, damping):
    u = st.v - damping.rigid_velocity(st.x, st.v)
    return 0.5 * float((st.mass[:, None] * u * u).sum()) + sum(op.elastic_energy(st.x.reshape(-1)) for op in st.operators)


@pytest.mark.parametrize("gamma", [0.0, 2.0e4])
def test_free_grain_vibration_decays_at_the_rate_and_keeps_its_motion(tmp_path, gamma):
    """A free disk moving, spinning and vibrating (a breathing start): over t with gamma t = 2 the
    internal energy (deformation rate and strain) falls to about exp(-2) of its start (each mode's
    amplitude decays at gamma/2; the kinetic-strain exchange makes it e^-2 only on average) and
    stays without damping, while momentum and angular momentum are kept to round-off."""
    st = build_model(_scene(tmp_path, gamma), MPI.COMM_SELF).stepper
    c = st.x.mean(0)
    r = st.x - c
    v = np.array([0.3, -0.2]) + 50.0 * np.column_stack([-r[:, 1], r[:, 0]]) + 2.0e3 * r  # spin 50 rad/s, breathing
    st.set_velocity(v)
    probe = InternalDamping(st.cloud.grain, st.mass, np.ones(st.cloud.n))
    p0, l0 = _invariants(st)
    e0 = _internal_energy(st, probe)
    steps = int(round(2.0 / 2.0e4 / st.dt))
    for _ in range(steps):
        st.step()
    p1, l1 = _invariants(st)
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * np.abs(p0).max())
    assert l1 == pytest.approx(l0, rel=1e-9)
    ratio = _internal_energy(st, probe) / e0
    if gamma:
        assert ratio == pytest.approx(math.exp(-2.0), rel=0.1)  # measured: 0.1361 against 0.1353
    else:
        assert ratio == pytest.approx(1.0, abs=0.02)


def test_rigid_motion_is_left_alone_and_the_sums_are_kept_in_3d():
    """In 3D a rigid motion is its own best fit (no decay), and the decay of any velocity field keeps
    each grain's momentum and angular momentum (two grains, random nodes and masses)."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(60, 3))
    grain = np.repeat([4, 9], 30)
    mass = rng.uniform(0.5, 2.0, 60)
    x[grain == 9] += 5.0
    rigid = np.where(grain[:, None] == 4, [1.0, 2.0, 3.0] + np.cross([0.3, -0.2, 0.5], x),
                     [-1.0, 0.0, 0.5] + np.cross([0.0, 1.0, -2.0], x - 5.0))
    d = InternalDamping(grain, mass, np.full(60, 10.0))
    v = rigid.copy()
    d.decay(x, v, 0.1)
    np.testing.assert_allclose(v, rigid, rtol=0, atol=1e-12)
    v = rigid + rng.normal(size=(60, 3))
    before = v.copy()
    d.decay(x, v, 0.1)
    assert np.abs(v - before).max() > 0.1
    for g in (4, 9):
        on = grain == g
        c = (mass[on, None] * x[on]).sum(0) / mass[on].sum()
        np.testing.assert_allclose((mass[on, None] * v[on]).sum(0), (mass[on, None] * before[on]).sum(0), atol=1e-12)
        np.testing.assert_allclose((mass[on, None] * np.cross(x[on] - c, v[on])).sum(0),
                                   (mass[on, None] * np.cross(x[on] - c, before[on])).sum(0), atol=1e-11)


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_and_numpy_decay_give_the_same_bits(dim):
    """The numba loops of the decay and of the rigid fit (about the mass centre and about a given
    centre) do numpy's operations in numpy's order: the same velocities to the last bit."""
    pytest.importorskip("numba")
    rng = np.random.default_rng(dim)
    n = 500
    x, v = rng.normal(size=(n, dim)), rng.normal(size=(n, dim))
    grain, mass = rng.integers(0, 7, n) * 3, rng.uniform(0.5, 2.0, n)
    rate = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(1.0, 50.0, n))
    group = np.unique(grain, return_inverse=True)[1]
    centre = rng.normal(size=(7, dim))
    out = {}
    try:
        for kernel in ("numpy", "numba"):
            configure(kernel=kernel)
            w = v.copy()
            InternalDamping(grain, mass, rate).decay(x, w, 0.01)
            out[kernel] = w, rigid_fit(group[::2], 7, mass[::2], x, v, nodes=np.arange(0, n, 2), centre=centre)
    finally:
        configure()
    assert np.abs(out["numpy"][0] - v).max() > 0.01
    assert np.array_equal(out["numpy"][0], out["numba"][0])
    for a, b in zip(out["numpy"][1], out["numba"][1]):
        assert np.array_equal(a, b)


def test_modal_grains_of_the_material_get_its_ratio(tmp_path):
    """A modal grain of a material with internal damping gamma: every retained mode's damping ratio
    is model.modal_damping + gamma sqrt(mu) / (2 omega_k)."""
    scene = _scene(tmp_path, 3.0e4, kind="modal", modal="modes = 4\nmodal_damping = 0.01\nmode_mass_scale = 4.0\n")
    system = build_grains(scene, MPI.COMM_SELF)
    modes = reference_modes(scene, system)
    (zeta,) = modal_damping_ratios(scene, system, modes)
    np.testing.assert_allclose(zeta, 0.01 + 3.0e4 * 2.0 / (2.0 * modes[0].omega), rtol=1e-12)


def test_bad_internal_damping_is_refused(tmp_path):
    with pytest.raises(ValueError, match="internal_damping"):
        _scene(tmp_path, -1.0)
    with pytest.raises(ValueError, match="internal_damping needs time.scheme = 'verlet'"):
        build_model(_scene(tmp_path, 1.0e3, scheme='scheme = "central_difference"\n'), MPI.COMM_SELF)


@pytest.mark.mpi
def test_damped_collision_keeps_momentum_loses_energy_and_is_the_serial_run(tmp_path_factory):
    """The two-disk head-on collision with damped grains: momentum kept (the damping forces sum to
    zero on every grain); energy lost in the impact (the undamped disks keep all but 0.1 % of it,
    kinetic plus elastic: the damping takes the deformation rates of the contact); on the ranks
    the same run as serially."""
    from pathlib import Path

    from perifem.solver.run import run_scene

    comm = MPI.COMM_WORLD
    deck = Path(__file__).resolve().parents[1] / "experiments" / "validation" / "pd_two_disks.toml"
    out = Path(comm.bcast(str(tmp_path_factory.mktemp("damped")) if comm.rank == 0 else None))
    damped = ["materials.stiff.internal_damping=2e5"]
    s = run_scene(load_scene(deck, damped), out / "ranks", quiet=True, comm=comm)
    p0, p1 = np.array(s["momentum_initial"]), np.array(s["momentum_final"])
    grain_momentum = s["kinetic_energy_initial"] / 0.5  # |m v| of one disk at 0.5 m/s (the total is zero)
    assert np.abs(p1 - p0).max() < 1e-12 * grain_momentum
    energy = s["kinetic_energy_final"] + s["elastic_energy_final"]
    assert energy < 0.99 * s["kinetic_energy_initial"]
    if comm.rank == 0 and comm.size > 1:
        serial = run_scene(load_scene(deck, damped), out / "serial", quiet=True, comm=MPI.COMM_SELF)
        assert serial["kinetic_energy_final"] == pytest.approx(s["kinetic_energy_final"], rel=1e-9)
