"""Coordination and entanglement in a run's summary, from the fitted rigid poses of the grains."""
import math

import numpy as np
import pytest
from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene

SCENE = """
[packing]
dim = 2
container = [-0.004, -0.004, 0.008, 0.004]

[materials.stiff]
rho = 1200.0
K = 2.0e9

[[grains]]
name = "cross"
family = "cross"
params = {{ hook = 0.5 }}
size = 1.0e-3
mesh_size = 1.25e-4
material = "stiff"
placement = "crosses.csv"
velocity = [{vx}, 0.0]

[loads]
gravity = [0.0, 0.0]

[time]
steps = 40

[contact]
Kn = 1.0e22
friction = 0.0

[output]
every = 40
xdmf = false
png = false
"""


@pytest.mark.parametrize("vx", [0.0, 2.0])
def test_interlocked_pair_is_entangled_a_distant_cross_is_not(tmp_path, vx):
    """Cross 1 sits turned 45 deg with its arm in cross 0's notch (1 entangled pair, hulls
    overlapping, grains not); cross 2 is far away. Translating everything (vx) changes nothing:
    the poses come from a rigid fit of the moved nodes."""
    d = 1.8e-3 / math.sqrt(2)
    (tmp_path / "crosses.csv").write_text(f"x,y,theta\n0.0,0.0,0.0\n{d},{d},{math.pi / 4}\n0.0045,-0.002,0.3\n")
    (tmp_path / "s.toml").write_text(SCENE.format(vx=vx))
    s = run_scene(load_scene(tmp_path / "s.toml"), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    for suffix in ("_initial", ""):
        assert s["hull_overlap_pairs" + suffix] == 1, suffix
        assert s["hull_overlap_fraction" + suffix] == pytest.approx(2 / 3)
        assert s["overlapping_pairs" + suffix] == 0
    assert s["contacts_initial"] == 1 and s["coordination_number_initial"] == pytest.approx(2 / 3)  # the pair touches
    assert s["simulated_time"] * vx < 0.002  # the grains moved, but stayed inside
    final = np.loadtxt(tmp_path / "out" / "final_cross.csv", delimiter=",", skiprows=1)
    start = np.loadtxt(tmp_path / "crosses.csv", delimiter=",", skiprows=1)
    # the distant cross 2 moved rigidly with vx: its fitted pose is the initial one shifted by vx t
    np.testing.assert_allclose(final[2, :3], start[2] + [vx * s["simulated_time"], 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(final[:, 3], 1e-3)
    assert np.isfinite(s["kinetic_energy_final"])


LATTICE = """
[packing]
container = [0.0, 0.0, 0.012, 0.03]
method = "{method}"
seed = 2
{extra}
[materials.stiff]
rho = 1200.0
K = 2.0e9
[[grains]]
name = "cross"
family = "cross"
size = 1.0e-3
mesh_size = 2.5e-4
material = "stiff"
count = 20
[time]
steps = 2
[contact]
Kn = 1.0e22
"""


@pytest.mark.parametrize("method", ["lattice", "compact"])
def test_lattice_packing_methods_place_every_grain_apart(tmp_path, method):
    from perifem.scene import SceneError
    from perifem.solver.build import _outline, place_grains, reference_mesh

    (tmp_path / "s.toml").write_text(LATTICE.format(method=method, extra=""))
    scene = load_scene(tmp_path / "s.toml")
    refs = [reference_mesh(g) for g in scene.grains]
    grain_ref, transforms, references, _ = place_grains(scene, refs)
    assert len(grain_ref) == 20
    import shapely

    polys = [shapely.affinity.affine_transform(_outline(references[k]), [*t.rotation.ravel(), *t.translation])
             for k, t in zip(grain_ref, transforms)]
    assert min(shapely.distance(a, b) for i, a in enumerate(polys) for b in polys[i + 1:]) > 0.0
    (tmp_path / "bad.toml").write_text(LATTICE.format(method=method, extra="packing_fraction = 0.3"))
    with pytest.raises(SceneError, match="packing.packing_fraction is not used by packing.method"):
        load_scene(tmp_path / "bad.toml")


def test_deposition_scenes_start_at_the_requested_bulk_fraction(tmp_path):
    """`packing.method = "deposition"` places the grains of a scene by :func:`deposition_packing`
    (same seed, same placements) apart from each other, and refuses a scene without its fraction."""
    from perifem.packing import deposition_packing
    from perifem.scene import SceneError
    from perifem.solver.build import _outline, place_grains, reference_mesh

    tall = LATTICE.replace("0.012, 0.03]", "0.012, 0.08]")
    (tmp_path / "s.toml").write_text(tall.format(method="deposition", extra="packing_fraction = 0.12"))
    scene = load_scene(tmp_path / "s.toml")
    refs = [reference_mesh(g) for g in scene.grains]
    grain_ref, transforms, references, _ = place_grains(scene, refs)
    gap = 0.95 * 2.5e-4  # the contact radius: Rc = 0.95 h by default
    direct = deposition_packing(_outline(refs[0]), 20, scene.packing.container, packing_fraction=0.12,
                                seed=scene.packing.seed, gap=gap)
    np.testing.assert_allclose([t.translation for t in transforms], direct.positions, rtol=0, atol=1e-15)
    import shapely

    polys = [shapely.affinity.affine_transform(_outline(references[k]), [*t.rotation.ravel(), *t.translation])
             for k, t in zip(grain_ref, transforms)]
    assert min(shapely.distance(a, b) for i, a in enumerate(polys) for b in polys[i + 1:]) >= gap * (1 - 1e-9)
    (tmp_path / "bad.toml").write_text(tall.format(method="deposition", extra=""))
    with pytest.raises(SceneError, match="packing.method = 'deposition' needs packing.packing_fraction"):
        load_scene(tmp_path / "bad.toml")


def test_rigid_runs_report_the_same_measures(tmp_path):
    """The rigid runner writes the same coordination/entanglement keys and final placements."""
    d = 1.8e-3 / math.sqrt(2)
    (tmp_path / "crosses.csv").write_text(f"x,y,theta\n0.0,0.0,0.0\n{d},{d},{math.pi / 4}\n0.0045,-0.002,0.3\n")
    (tmp_path / "s.toml").write_text(SCENE.format(vx=0.0).replace("[loads]", '[model]\nkind = "rigid"\n\n[loads]'))
    s = run_scene(load_scene(tmp_path / "s.toml"), tmp_path / "out", quiet=True, comm=MPI.COMM_SELF)
    assert s["model"] == "rigid"
    assert s["hull_overlap_pairs_initial"] == s["hull_overlap_pairs"] == 1 and s["contacts_initial"] == 1
    final = np.loadtxt(tmp_path / "out" / "final_cross.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(final[2, :3], [0.0045, -0.002, 0.3], atol=1e-12)  # untouched, at rest


def test_deposition_in_a_narrow_box_raises_the_corrected_height(tmp_path):
    """A narrow box of few grains (a column pile of the 400-grain study: 44 C-shapes, 14 diameters
    wide) whose corrected fill height cannot hold the grains: the height is raised until they fit,
    and every grain is placed apart from the others."""
    import shapely

    from perifem.solver.build import _outline, place_grains, reference_mesh

    text = "\n".join([
        "[packing]", "dim = 2", "container = [0.0, 0.0, 0.014, 0.03894494570652318]", 'method = "deposition"',
        "seed = 519214253", "packing_fraction = 0.15",
        "[materials.grain]", "rho = 1200.0", "K = 2.0e9",
        "[[grains]]", 'name = "g"', 'family = "cshape"', "params = { mouth = 1.0471975511965976, inner = 0.75 }",
        "size = 0.001", "mesh_size = 0.0002", 'material = "grain"', "count = 44",
        "[[walls]]", 'kind = "box"', 'name = "box"', "[time]", "t_end = 0.01", ""])
    (tmp_path / "s.toml").write_text(text)
    scene = load_scene(tmp_path / "s.toml")
    refs = [reference_mesh(g) for g in scene.grains]
    grain_ref, transforms, references, _ = place_grains(scene, refs)
    polys = [shapely.affinity.affine_transform(_outline(references[k]), [*t.rotation.ravel(), *t.translation])
             for k, t in zip(grain_ref, transforms)]
    assert len(polys) == 44
    assert min(shapely.distance(a, b) for i, a in enumerate(polys) for b in polys[i + 1:]) > 0.0
