"""The ring-disk test mesh: its node count, its area (the inscribed polygon's) and its bad input."""
import math

import numpy as np
import pytest

from perifem.mesh.cells import lumped_volumes
from perifem.mesh.ring_disk import ring_disk_mesh


@pytest.mark.parametrize("rings", [1, 3, 6])
def test_ring_disk_covers_the_inscribed_polygon(rings):
    radius = 2e-3
    points, cells = ring_disk_mesh(radius, rings)
    assert len(points) == 1 + 3 * rings * (rings + 1)
    np.testing.assert_allclose(np.linalg.norm(points[-6 * rings:], axis=1), radius, rtol=1e-14)
    sides = 6 * rings  # the outer ring: a regular polygon of 6 rings sides
    polygon = 0.5 * sides * radius**2 * math.sin(2 * math.pi / sides)
    assert lumped_volumes(points, cells).sum() == pytest.approx(polygon, rel=1e-12)


@pytest.mark.parametrize("radius,rings,field", [(0.0, 3, "radius"), (1e-3, 0, "rings")])
def test_ring_disk_refuses_bad_input(radius, rings, field):
    with pytest.raises(ValueError, match=field):
        ring_disk_mesh(radius, rings)
