"""``contact.surface = "sampled"``: the contact nodes of rigid grains from their sampled contact surface.

Each reference mesh of the run gets one :class:`perifem.mesh.contact_surface.ContactSurface` for
the contact radius of its type against itself and ``contact.surface_tolerance``; every grain
carries the samples of its reference, in the reference frame (the frame of the body's centroid).
Global ids of the samples follow the mesh nodes' (``n_nodes + grain * most samples + k``), so they
are unique over ranks and the same on any number of ranks.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from perifem.mesh.contact_surface import ContactSurface, contact_surface
from perifem.solver.build import GrainSystem

__all__ = ["SampledSurfaces"]


class SampledSurfaces:
    """The contact surfaces of a run's reference meshes.

    Parameters
    ----------
    scene : Scene
        ``contact.surface_tolerance``.
    system : GrainSystem
    laws : LawTable
        The contact radius of each type against itself.
    """

    def __init__(self, scene: Any, system: GrainSystem, laws: Any) -> None:
        tol = scene.contact.surface_tolerance
        self.system = system
        self.surfaces: list[ContactSurface] = [
            contact_surface(ref.points, ref.cells, float(laws.table["Rc"][t, t]), tol)
            for ref, t in zip(system.references, system.reference_type)]
        self.most = max(len(s.points) for s in self.surfaces)

    def nodes(self, grain: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the local grains ``grain`` (global ids, sorted): body index of each sample, its
        position in the reference frame (m), contact volume (m^dim) and global id (``n_nodes``:
        the mesh nodes of the run)."""
        surf = [self.surfaces[self.system.grain_ref[g]] for g in grain]
        sizes = np.array([len(s.points) for s in surf], dtype=np.int64)
        body = np.repeat(np.arange(len(grain)), sizes)
        k = np.arange(len(body)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        gid = n_nodes + np.asarray(grain, np.int64)[body] * self.most + k
        return (body, np.vstack([s.points for s in surf]), np.concatenate([s.volume for s in surf]), gid)
