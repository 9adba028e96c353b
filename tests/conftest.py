"""Fixtures shared by the 3D accessibility tests."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def shell():
    """Closed spherical shell, radii 1 and 0.6, surface mesh size 0.1 (H minus D is the cavity)."""
    import gmsh

    from perifem.accessibility.voxel import mesh_solid

    def build():
        occ = gmsh.model.occ
        out, _ = occ.cut([(3, occ.addSphere(0, 0, 0, 1.0))], [(3, occ.addSphere(0, 0, 0, 0.6))])
        return out

    return mesh_solid(build, 0.1)
