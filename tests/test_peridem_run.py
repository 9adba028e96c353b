"""PeriDEM's scenes run by perifem: twop_circ falls and comes to rest; compression_large_set steps."""
import csv
import warnings
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from perifem.peridem.convert import import_peridem
from perifem.peridem.yaml_input import IgnoredKeysWarning
from perifem.scene.load import load_scene
from perifem.solver.run import run_scene
from peer_decks import decks_dir, require_deck

PEER = decks_dir()


@pytest.fixture(autouse=True, scope="module")
def _decks():
    """The decks must exist (a failure under CI=true, else a skip)."""
    for name in ("twop_circ", "compression_large_set"):
        require_deck(name)


R, G = 1.0e-3, 10.0  # twop_circ: radius (m), gravity (m/s^2)


def _import(name: str, folder: Path) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeysWarning)
        return import_peridem(PEER / name / "input_0.yaml", folder / f"{name}.toml").out


@pytest.mark.slow
def test_twop_falls_freely_then_rests_on_the_fixed_particle(tmp_path):
    """The upper centre follows PeriDEM's central difference in free fall, y0 + v0 t - g t^2 / 2
    - g dt t / 2 (v += dt g before x += dt v), until contact, then comes to rest on the
    fixed lower particle, at PeriDEM's dt with PeriDEM's particle-level damping. The shipped
    Beta_n_Factor 100 gives e ~ 0.87 per bounce, as in PeriDEM (still bouncing at 45 ms, see
    tests/test_peridem_parity.py); here it is raised to 8000 (the only physics edit) so that the
    particle rests within 0.02 s. Each impact pushes the upper disk a little sideways (its
    rotated mesh is not mirror-symmetric; PeriDEM's disk drifts the same way), far below 1e-6 m
    by 0.0195 s, when the run ends."""
    path = _import("twop_circ", tmp_path)
    text = path.read_text().replace("damping_factor = 100.0", "damping_factor = 8000.0")
    path.write_text(text.replace("steps = 200000", "steps = 65000").replace("every = 5000", "every = 500"))
    s = run_scene(load_scene(path), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    rows = np.array([[float(r[k]) for k in ("time", "grain", "y", "vy")]
                     for r in csv.DictReader(open(tmp_path / "out" / "grains.csv"))])
    lower, upper = rows[rows[:, 1] == 0], rows[rows[:, 1] == 1]
    assert np.all(lower[:, 2] == lower[0, 2])  # the fixed particle never moves
    y0, v0 = upper[0, 2], upper[0, 3]
    assert v0 == pytest.approx(-0.08944272)
    t, y = upper[:, 0], upper[:, 2]
    rc = load_scene(path).contact.contact_radius
    flight = y > lower[0, 2] + 2 * R + rc + 1e-5  # surfaces farther apart than Rc: no contact yet
    assert flight.sum() >= 5 and not flight[-1]
    first = np.argmin(flight)  # the first sample in contact
    free = np.arange(len(t)) < first
    dt = load_scene(path).time.dt
    np.testing.assert_allclose(y[free], y0 + v0 * t[free] - 0.5 * G * t[free] * (t[free] + dt), rtol=0, atol=1e-9)
    assert s["grains"] == 1 and s["fixed_bodies"] == 1
    gap = y[-1] - lower[0, 2] - 2 * R  # at rest the surfaces sit about Rc apart (node springs)
    assert 0.5 * rc < gap < 1.05 * rc and abs(upper[-1, 3]) < 1e-3 and np.ptp(y[-6:]) < 1e-6
    # it rests on the particle, not beside it: the centres stay on one vertical line
    x = np.array([float(r["x"]) for r in csv.DictReader(open(tmp_path / "out" / "grains.csv"))])
    assert np.ptp(x) < 1e-6


@pytest.mark.slow
def test_compression_scene_runs_with_its_walls(tmp_path):
    """350 grains and two meshed walls: the walls move as PeriDEM prescribes (the top plate at
    -0.06 m/s), grains fall under gravity, nothing touches the plate yet."""
    path = _import("compression_large_set", tmp_path)
    s = run_scene(load_scene(path), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF, max_steps=60)
    assert s["grains"] == 350 and s["fixed_bodies"] == 2 and s["nodes"] == 32651
    assert s["wall_names"] == ["zone9_wall", "zone10_wall"] and s["dt"] == 2.5e-6
    # grains fell freely for 60 steps: total momentum -M g t (per unit thickness), none touching
    assert s["wall_reactions"][1] == [0.0, 0.0]
    t = s["simulated_time"]
    p = np.array(s["momentum_final"])
    ke = s["kinetic_energy_final"]
    # KE of a free fall from rest: p^2 / (2 M), with M = |p| / (g t)
    mass = abs(p[1]) / (10.0 * t)
    assert ke == pytest.approx(p[1] ** 2 / (2 * mass), rel=1e-6) and abs(p[0]) < 1e-12 * abs(p[1])
