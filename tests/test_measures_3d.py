"""3D measures: Definition 3 on constructed pairs, hull intersection volumes, the solid fraction of
a lattice of spheres, contacts and coordination with and without rattlers."""
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from perifem.measures.contacts3d import coordination_3d
from perifem.measures.fraction3d import solid_fraction
from perifem.measures.hull3d import entangled_pairs_3d, hull_intersection
from perifem.mesh.grain import mesh_grain
from perifem.mesh.surface_3d import Placed, Solid

I3 = np.eye(3)


def _solid(mouth: float, h: float = 4e-4) -> Solid:
    ref = mesh_grain("sphere_pacman", {"mouth": mouth}, size=1e-3, h=h)
    return Solid.from_mesh(ref.points, ref.cells)


@pytest.fixture(scope="module")
def ball() -> Solid:
    return _solid(0.0)


@pytest.fixture(scope="module")
def open_pacman() -> Solid:
    return _solid(2 * np.pi / 3)  # mouth 120 deg opening to +x


def test_hull_intersection_of_cubes_is_exact():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    eq = ConvexHull(cube).equations
    for shift, volume in (((0.5, 0.0, 0.0), 0.5), ((0.25, 0.5, 0.75), 0.75 * 0.5 * 0.25), ((1.5, 0.0, 0.0), 0.0),
                          ((1.0, 0.0, 0.0), 0.0)):
        got, _ = hull_intersection(eq, ConvexHull(cube + shift).equations)
        assert got == pytest.approx(volume, abs=1e-12)


def test_definition_3_on_constructed_pairs(ball, open_pacman):
    """A small ball in the pacman's mouth is entangled with it (hulls overlap, grains do not); two
    balls apart (no hull overlap), two overlapping balls (grains overlap) and a ball beside the
    pacman's back (hulls apart) are not."""
    small = Solid.from_mesh(ball.points * 0.3, ball.tets)
    pac = Placed(open_pacman, I3, np.zeros(3))
    in_mouth = Placed(small, I3, np.array([0.6e-3, 0.0, 0.0]))
    behind = Placed(small, I3, np.array([-1.4e-3, 0.0, 0.0]))
    t = entangled_pairs_3d([pac, in_mouth, behind])
    assert t.pairs.tolist() == [[0, 1]] and t.overlapping.size == 0
    assert t.degree.tolist() == [1, 1, 0] and t.fraction == pytest.approx(2 / 3)
    assert 0 < t.hull_overlap[0] <= 1.0 + 1e-9  # the small ball's hull is inside the pacman's
    apart = [Placed(ball, I3, np.zeros(3)), Placed(ball, I3, np.array([2.2e-3, 0, 0]))]
    assert entangled_pairs_3d(apart).n_pairs == 0
    overlapping = [Placed(ball, I3, np.zeros(3)), Placed(ball, I3, np.array([1.2e-3, 0, 0]))]
    t = entangled_pairs_3d(overlapping)
    assert t.n_pairs == 0 and t.overlapping.tolist() == [[0, 1]]
    # turned mouth away: the same small ball now overlaps the pacman's body
    turned = Placed(open_pacman, np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    t = entangled_pairs_3d([turned, in_mouth])
    assert t.n_pairs == 0 and t.overlapping.tolist() == [[0, 1]]


def test_solid_fraction_of_a_lattice_of_spheres(ball):
    """Simple cubic lattice of meshed balls, period a: any box of 3 x 3 x 3 periods holds exactly
    27 ball volumes whatever its offset, so phi = V / a^3; the estimate is within 4 of its errors."""
    a = 2.5e-3
    idx = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    grains = [Placed(ball, I3, a * k) for k in idx]  # the region [1.4 a, 4.8 a]^3 sees balls 1 to 5
    exact = ball.volume / a**3
    assert exact == pytest.approx(np.pi / 6 * (2e-3 / a) ** 3, rel=0.06)  # the mesh's sphere, within its error
    offset = np.array([0.37, 0.81, 0.55]) * a
    region = (*(a + offset), *(4 * a + offset))
    phi, err = solid_fraction(grains, region, samples=100_000, seed=3)
    assert err == pytest.approx(np.sqrt(exact * (1 - exact) / 100_000), rel=0.02)
    assert abs(phi - exact) < 4 * err
    phi_empty, _ = solid_fraction(grains, (0.0011, 0.0011, 0.0011, 0.0014, 0.0014, 0.0014), samples=1000)
    assert phi_empty == 0.0  # between the balls
    with pytest.raises(ValueError, match="positive extent"):
        solid_fraction(grains, (0, 0, 0, 1, -1, 1))


def test_coordination_of_a_cubic_lattice_and_a_rattler(ball):
    """3 x 3 x 3 balls a little more than a diameter apart: 54 nearest-neighbour contacts (Z = 4),
    none diagonal; a lone ball far away is a rattler and drops out of Z without rattlers."""
    gap = 2e-4
    a = 2e-3 + 0.5 * gap
    idx = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    grains = [Placed(ball, I3, a * k + 1e-3 + gap / 2) for k in idx]
    lone = Placed(ball, I3, np.array([20e-3, 20e-3, 20e-3]))
    graph = coordination_3d(grains + [lone], gap)
    assert graph.n_contacts == 54 and graph.contacts[-1] == 0
    assert graph.z == pytest.approx(108 / 28)
    assert graph.rattler.tolist() == [False] * 27 + [True]
    assert graph.z_no_rattlers == pytest.approx(4.0)
    assert coordination_3d(grains, 0.2 * gap).n_contacts == 0  # farther than the gap
    box = (0.0, 0.0, 0.0, 3 * a + 1e-3, 3 * a + 1e-3, 0.1)
    walls = coordination_3d(grains, gap, container=box).wall_contacts.reshape(3, 3, 3)
    assert walls[0, 0, 0] == 3 and walls[1, 1, 1] == 0 and walls[1, 1, 0] == 1 and walls[2, 1, 2] == 0
