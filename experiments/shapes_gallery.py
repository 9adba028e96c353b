# %% [markdown]
# # Shape families of perifem
#
# One picture per registered grain family at its default parameters: the 2D families as their
# shapely polygon (grey) with the Gmsh triangle mesh used for peridynamics on top, the 3D
# families as the boundary of their Gmsh tetrahedral mesh. The figures shown in the documentation are
# produced by
#
#     make shapes-figure        # = .venv/bin/python experiments/shapes_gallery.py
#
# and land in `experiments/results/shapes/`.


# %%
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from perifem.mesh.grain import mesh_grain  # noqa: E402
from perifem.shapes import families  # noqa: E402

OUT = Path(__file__).parent / "results" / "shapes"


# %% [markdown]
# ## 2D: polygon and mesh


# %%
def draw_planar(ax, family) -> None:
    """The polygon (filled) and its mesh (h = 0.08) on a matplotlib axis."""
    poly = family.make(resolution=128)
    for ring in [poly.exterior, *poly.interiors]:
        x, y = np.asarray(ring.coords).T
        ax.fill(x, y, color="0.85" if ring is poly.exterior else "white", zorder=1)
    ref = mesh_grain(family.name, h=0.08)
    ax.triplot(ref.points[:, 0], ref.points[:, 1], ref.cells, lw=0.3, color="tab:blue", zorder=2)
    ax.set_aspect("equal")
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.3)
    ax.axis("off")


# %% [markdown]
# ## 3D: boundary triangles of the tetrahedral mesh


# %%
def boundary_triangles(cells: np.ndarray) -> np.ndarray:
    """Faces of a tetrahedral mesh that belong to exactly one cell."""
    faces = np.sort(cells[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), axis=1)
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    return uniq[counts == 1]


def draw_solid(ax, family) -> None:
    """Shaded boundary of the family's tetrahedral mesh (h = 0.1)."""
    ref = mesh_grain(family.name, h=0.1)
    tri = ref.points[boundary_triangles(ref.cells)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    shade = 0.35 + 0.6 * np.abs(normal @ np.array([0.4, -0.5, 0.75]) / np.linalg.norm([0.4, -0.5, 0.75]))
    ax.add_collection3d(Poly3DCollection(tri, facecolors=plt.cm.Greys(shade), edgecolor="none"))
    lim = np.abs(ref.points).max()
    for setter in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setter(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    ax.axis("off")


# %% [markdown]
# ## One picture per family


# %%
def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for fam in families():
        fig = plt.figure(figsize=(3, 3))
        if fam.dim == 2:
            draw_planar(fig.add_subplot(), fam)
        else:
            draw_solid(fig.add_subplot(projection="3d"), fam)
        fig.suptitle(fam.name, fontsize=10)
        fig.savefig(OUT / f"{fam.name}.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        print(f"wrote {OUT / (fam.name + '.png')}")


if __name__ == "__main__":
    main()
