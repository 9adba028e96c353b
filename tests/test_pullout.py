"""Pull-out force: a grain held only by friction between two walls against the Coulomb estimate."""
import numpy as np
import pytest
from mpi4py import MPI

from perifem.measures.pullout import pullout_resistance
from perifem.scene.load import load_scene
from perifem.studies.pullout import pull_out

MU, R, RC = 0.4, 1.0e-3, 1.9e-4

SCENE = f"""
[packing]
dim = 2
container = [-0.004, -0.004, 0.012, 0.006]

[materials.stiff]
rho = 1200.0
K = 2.0e9

[[grains]]
name = "disk"
family = "circle"
size = {R}
mesh_size = 2.0e-4
material = "stiff"
placement = "settled.csv"

[model]
kind = "rigid"

[[walls]]
kind = "plane"
name = "left"
point = [{-R - 0.5 * RC}, 0.0]
normal = [1.0, 0.0]

[[walls]]
kind = "plane"
name = "right"
point = [{R + 0.5 * RC}, 0.0]
normal = [-1.0, 0.0]

[loads]
gravity = [0.0, 0.0]

[time]
steps = 10

[contact]
Kn = 2.0e20
contact_radius = {RC}
friction = {MU}
restitution = 0.5

[output]
every = 2
xdmf = false
png = false
"""


@pytest.mark.parametrize("free_within", [None, 4e-3])
def test_pull_out_of_a_grain_held_by_friction_between_two_walls_is_the_coulomb_force(tmp_path, free_within):
    # disk 0 is squeezed between the walls (its outline Rc/2 inside each); disks 1 and 2, half as
    # large, float in the slot far above it, touching nothing (with free_within = 4 mm disk 1,
    # 3.3 mm from the pulled disk's path, stays free and disk 2, 5.1 mm away, is held at rest:
    # that changes nothing)
    (tmp_path / "final_disk.csv").write_text(f"x,y,theta,size\n0,0,0,{R}\n0,0.0035,0,{R / 2}\n0,0.0053,0,{R / 2}\n")
    (tmp_path / "settled.csv").write_text((tmp_path / "final_disk.csv").read_text())
    (tmp_path / "s.toml").write_text(SCENE)
    scene = load_scene(tmp_path / "s.toml")
    speed, distance = 0.05, 2e-4
    [res] = pull_out(scene, [tmp_path / "final_disk.csv"], [("disk", 0)], tmp_path / "pull", speed=speed,
                     distance=distance, free_within=free_within, comm=MPI.COMM_SELF)
    walls = np.genfromtxt(tmp_path / "pull" / "disk_0" / "walls.csv", delimiter=",", names=True)
    normal = np.abs(walls["left_fx"]) + np.abs(walls["right_fx"])  # the walls' normal reactions
    assert normal[-1] > 0 and np.allclose(normal[1:], normal[-1], rtol=1e-6)  # constant squeeze
    coulomb = MU * normal[-1]
    assert res["peak"] == pytest.approx(coulomb, rel=1e-3)
    resist = -walls["disk_pulled_fy"]
    assert resist[-1] == pytest.approx(coulomb, rel=1e-3)  # sliding: at the Coulomb limit
    # only the walls touch it: the force on it balances their reactions (x and y, every record)
    np.testing.assert_allclose(walls["disk_pulled_fx"], -(walls["left_fx"] + walls["right_fx"]), atol=1e-9 * coulomb)
    np.testing.assert_allclose(walls["disk_pulled_fy"], -(walls["left_fy"] + walls["right_fy"]), atol=1e-9 * coulomb)
    # the tangential springs load up over a distance delta, then slide: the work is the Coulomb
    # force times the distance, less at most its product with delta
    assert np.all(np.diff(resist) > -1e-6 * coulomb)
    s = speed * (walls["time"] - walls["time"][0])
    delta = s[np.argmax(resist > (1 - 1e-3) * coulomb)]
    assert 0 < delta < 0.75 * distance
    assert coulomb * (distance - delta) < res["work"] <= coulomb * distance * (1 + 1e-3)
    assert res["distance"] == pytest.approx(distance, rel=0.02)
    held = tmp_path / "pull" / "disk_0" / "disk_held.csv"
    assert held.exists() == (free_within is not None)


def test_only_the_neighbourhood_of_the_pulled_path_stays_free(tmp_path):
    from perifem.studies.pullout import pullout_scene

    # disk 0 is pulled up (+y) by 2e-4 m; the others lie at known distances from that segment
    xy = [(0, 0), (2e-3, 0), (4e-3, 0), (6e-3, 0), (0, 2e-4 + 2.9e-3), (-4.5e-3, 1e-4)]
    (tmp_path / "final_disk.csv").write_text("x,y,theta,size\n" + "".join(f"{x},{y},0,{R}\n" for x, y in xy))
    (tmp_path / "settled.csv").write_text((tmp_path / "final_disk.csv").read_text())
    (tmp_path / "s.toml").write_text(SCENE)
    scene = load_scene(tmp_path / "s.toml")
    sub = pullout_scene(scene, [tmp_path / "final_disk.csv"], ("disk", 0), 0.05, 2e-4, tmp_path / "p", free_within=3e-3)

    def centres(name):
        g = next(g for g in sub.grains if g.name == name)
        return np.loadtxt(g.placement, delimiter=",", skiprows=1, ndmin=2)[:, :2].tolist()

    # within 3 mm free; 3 to 3 + 2 R = 5 mm held at rest; farther left out
    assert centres("disk") == [[2e-3, 0], [0, 2e-4 + 2.9e-3]]
    assert centres("disk_held") == [[4e-3, 0], [-4.5e-3, 1e-4]]
    held = next(g for g in sub.grains if g.name == "disk_held")
    assert held.fixed and not any(held.velocity)
    assert centres("disk_pulled") == [[0, 0]]
    with pytest.raises(ValueError, match="free_within"):
        pullout_scene(scene, [tmp_path / "final_disk.csv"], ("disk", 0), 0.05, 2e-4, tmp_path / "q", free_within=0.0)


def test_pullout_resistance_of_a_known_record():
    t = np.linspace(0.0, 1.0, 101)
    f = np.column_stack([np.zeros_like(t), -np.minimum(t, 0.5)])  # grows, then holds
    r = pullout_resistance(t, f, (0.0, 2.0))
    assert r.peak == pytest.approx(0.5) and r.peak_distance == pytest.approx(1.0)  # s = 2 t
    assert r.work == pytest.approx(0.5 * 1.0 * 0.5 + 0.5 * 1.0)
    with pytest.raises(ValueError, match="non-zero"):
        pullout_resistance(t, f, (0.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        pullout_resistance(t, f[:, :1], (0.0, 1.0))


def test_grains_to_pull_come_from_the_middle_of_the_pile_at_spread_heights(tmp_path):
    from perifem.studies.pullout import choose_grains

    x, y = np.meshgrid(np.arange(6.0), np.arange(5.0))  # 6 columns, 5 rows; row-major rows of the CSV
    path = tmp_path / "final_g.csv"
    np.savetxt(path, np.column_stack([x.ravel(), y.ravel(), np.zeros(30)]), delimiter=",", header="x,y,theta",
               comments="")
    rows = choose_grains(path, 3)
    picked = np.column_stack([x.ravel(), y.ravel()])[rows]
    assert np.all((picked[:, 0] >= 5 / 3) & (picked[:, 0] <= 10 / 3))  # the middle columns 2 and 3
    assert picked[0, 1] == 0 and picked[-1, 1] == 4 and len(set(picked[:, 1])) == 3  # bottom to top
