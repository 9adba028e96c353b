"""Contact graph, entanglement and solid fraction of a 3D run's grains.

The grains' tetrahedral reference meshes are placed at the rigid poses fitted to their nodes
(see :mod:`perifem.solver.packing_measures`) and measured by :mod:`perifem.measures`:

* contacts: grain pairs whose meshes are within the largest contact radius of the scene, and the
  coordination number Z with and without rattlers (:func:`~perifem.measures.contacts3d.coordination_3d`;
  wall contacts with the container's floor and side faces);
* hull-overlap pairs (the paper's Definition 3, 3D convex hulls; grains overlapping by more than
  the tolerance, 1% of the smaller grain, are excluded);
* the solid fraction in the measurement region: the container's horizontal extent, from its
  floor up (along the scene's vertical, :mod:`perifem.solver.vertical`) to the 95th-percentile
  height of the grains' boundary nodes (the loose top layer left out), with its standard error
  (``solid_fraction``, ``solid_fraction_error``, ``solid_fraction_region``).

Fixed grains and meshed bodies are left out.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from perifem.measures.contacts3d import coordination_3d
from perifem.measures.fraction3d import solid_fraction
from perifem.measures.hull3d import entangled_pairs_3d
from perifem.mesh.surface_3d import Placed, Solid
from perifem.solver.bodies import fixed_grains
from perifem.solver.vertical import Vertical

__all__ = ["measures_3d"]


def measures_3d(scene: Any, system: Any, ids: np.ndarray, rot: np.ndarray, shift: np.ndarray, gap: float,
                tolerance: float) -> dict:
    """The 3D packing measures of grains ``ids`` at poses (rot (n, 3, 3), shift (n, 3)) (serial).

    ``gap`` is the contact distance (m), ``tolerance`` the entanglement overlap tolerance.
    """
    free = ~fixed_grains(scene, system.grain_type[ids])
    solids = [Solid.from_mesh(r.points, r.cells) for r in system.references]
    grains = [Placed(solids[k], r, t) for k, r, t in zip(system.grain_ref[ids[free]], rot[free], shift[free])]
    box = tuple(float(b) for b in scene.packing.container)
    graph = coordination_3d(grains, gap, container=box)
    tangle = entangled_pairs_3d(grains, tolerance=tolerance)
    out = {"contacts": graph.n_contacts, "coordination_number": graph.z,
           "coordination_number_no_rattlers": graph.z_no_rattlers, "rattler_fraction": graph.rattler_fraction,
           "hull_overlap_pairs": tangle.n_pairs, "hull_overlap_pairs_per_grain": tangle.pairs_per_grain,
           "hull_overlap_fraction": tangle.fraction,
           "overlapping_pairs": int(len(tangle.overlapping))}
    if grains:
        vertical = Vertical.of(scene.loads.gravity, box)
        top = float(np.percentile(np.concatenate([vertical.height(g.surface) for g in grains]), 95))
        region = vertical.region(box, top)
        if top > 0.0:
            phi, err = solid_fraction(grains, region, seed=scene.packing.seed)
            out.update(solid_fraction=phi, solid_fraction_error=err, solid_fraction_region=list(region))
    return {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in out.items()}  # JSON null
