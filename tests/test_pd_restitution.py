"""Restitution of peridynamic grains: calibrated grain-centre damping honours the input e."""
import dataclasses
import math
from pathlib import Path

import pytest
from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.pd_calibration import calibrated_zeta, collision_restitution
from perifem.solver.run import run_scene

SCENE = Path(__file__).parents[1] / "experiments" / "validation" / "pd_two_disks_damped.toml"


def _measured(summary: dict) -> float:
    """Rebound speed over approach speed, from one disk's rigid-body energy after / before."""
    return math.sqrt(summary["max_grain_rigid_energy_final"] / (0.5 * summary["kinetic_energy_initial"]))


@pytest.mark.slow
@pytest.mark.parametrize("target", [0.3, 0.6, 0.9])
def test_run_honours_the_restitution_after_calibration(tmp_path, target):
    base = load_scene(SCENE)
    scene = dataclasses.replace(base, contact=dataclasses.replace(base.contact, restitution=target))
    s = run_scene(scene, tmp_path, quiet=True, comm=MPI.COMM_SELF)
    assert _measured(s) == pytest.approx(target, rel=0.05)
    assert s["deepest_penetration_ratio"] > 0.5  # no pass-through


@pytest.mark.slow
def test_calibration_holds_at_another_speed():
    scene = load_scene(SCENE)
    zeta = calibrated_zeta(scene, 0, 0.5, 1.0)
    assert collision_restitution(scene, 0, zeta, 2.0) == pytest.approx(0.5, rel=0.05)


@pytest.mark.slow
def test_too_stiff_contact_is_refused_with_the_reason():
    base = load_scene(SCENE)
    stiff = dataclasses.replace(base, contact=dataclasses.replace(base.contact, Kn=None, kn_from="materials",
                                                                  restitution=0.3))
    with pytest.raises(ValueError, match=r"contact.restitution = 0.3 for grains 'left' cannot be reached"):
        calibrated_zeta(stiff, 0, 0.3, 1.0)


CROSSES = """
[packing]
dim = 2
container = [0.0, 0.0, 8e-3, 12e-3]
seed = 3
height = 12e-3
[materials.stiff]
rho = 1200.0
K = 2.0e9
[[grains]]
name = "cross"
family = "cross"
params = { hook = 1.0, arm = 1.0, width = 0.25 }
size = 1.0e-3
mesh_size = 2.0e-4
material = "stiff"
count = 2
[[walls]]
kind = "box"
name = "box"
[time]
t_end = 1e-3
[contact]
restitution = 0.5
damping = "centre"
"""


@pytest.mark.slow
def test_restitution_lost_in_the_collision_itself_is_refused_with_the_reason(tmp_path):
    """Two peridynamic hooked crosses meeting head on rebound at e < 0.5 even undamped (the energy
    goes into vibration and spin): no damping ratio can give 0.5, and the calibration says so."""
    (tmp_path / "crosses.toml").write_text(CROSSES)
    scene = load_scene(tmp_path / "crosses.toml")
    assert collision_restitution(scene, 0, 1e-3, 1.0) < 0.5
    with pytest.raises(ValueError, match=r"contact.restitution = 0.5 for grains 'cross' cannot be reached: even "
                                         r"zeta = 0.001 gives e = 0\.\d+ \(Kn from materials\): the head-on "
                                         r"collision itself loses that much energy"):
        calibrated_zeta(scene, 0, 0.5, 1.0)
