# %% [markdown]
# # Mesh convergence of grain areas and volumes
#
# Peridynamic grains carry mass through their nodal volumes, the lumped P1 mass of the Gmsh mesh
# assembled in DOLFINx. For polygonal families the sum is exact; for curved ones (pacman,
# C-shape, disk, sphere pacman) the mesh inscribes the arcs and the error falls as h^2. This
# script measures that order and writes
# `experiments/results/mesh_convergence/{table.md,convergence.json,convergence.png}`.
#
#     .venv/bin/python experiments/mesh_convergence.py


# %%
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpi4py import MPI  # noqa: E402

from perifem.mesh.fem import global_measure, reference_to_dolfinx, scalar_space  # noqa: E402
from perifem.mesh.grain import mesh_grain  # noqa: E402

OUT = Path(__file__).parent / "results" / "mesh_convergence"
CASES = {
    "pacman mouth 60deg": ("pacman", {"mouth": "60deg"}, [0.2, 0.1, 0.05, 0.025, 0.0125]),
    "cshape mouth 30deg": ("cshape", {"mouth": "30deg"}, [0.1, 0.05, 0.025, 0.0125]),
    "cross hook 1": ("cross", {"hook": 1.0}, [0.1, 0.05, 0.025]),
    "sphere_pacman mouth 90deg": ("sphere_pacman", {"mouth": "90deg"}, [0.4, 0.2, 0.1, 0.05]),
}


# %% [markdown]
# ## One row per mesh size: nodes, lumped-mass measure, relative error


# %%
def measure_case(family: str, params: dict, sizes: list[float]) -> list[dict]:
    """Per mesh size h (nominal units): nodes, the lumped-mass measure, the exact one, the relative error."""
    rows = []
    for h in sizes:
        ref = mesh_grain(family, params, h=h)
        lumped = global_measure(scalar_space(reference_to_dolfinx(ref, MPI.COMM_SELF)))
        rows.append({"h": h, "nodes": len(ref.points), "measure": lumped, "exact": ref.exact_measure,
                     "relative_error": abs(lumped - ref.exact_measure) / ref.exact_measure})
    return rows


def observed_orders(rows: list[dict]) -> list[float]:
    """log(e_k / e_k+1) / log(h_k / h_k+1) between successive sizes (NaN or inf where an error is 0)."""
    e = np.array([r["relative_error"] for r in rows])
    h = np.array([r["h"] for r in rows])
    with np.errstate(divide="ignore", invalid="ignore"):
        return list(np.log(e[:-1] / e[1:]) / np.log(h[:-1] / h[1:]))


# %% [markdown]
# ## The table and the plot


# %%
def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    results, lines = {}, ["| case | h | nodes | relative error | order |", "|---|---|---|---|---|"]
    fig, ax = plt.subplots(figsize=(5, 4))
    for name, (family, params, sizes) in CASES.items():
        rows = measure_case(family, params, sizes)
        orders = observed_orders(rows)
        results[name] = {"rows": rows, "orders": orders}
        for k, r in enumerate(rows):
            order = f"{orders[k - 1]:.2f}" if k else ""
            lines.append(f"| {name} | {r['h']:g} | {r['nodes']} | {r['relative_error']:.2e} | {order} |")
        errors = [max(r["relative_error"], 1e-17) for r in rows]
        ax.loglog([r["h"] for r in rows], errors, "o-", label=name)
    ax.set_xlabel("mesh size h (nominal units)")
    ax.set_ylabel("relative error of the lumped-mass measure")
    ax.legend(fontsize=7)
    fig.savefig(OUT / "convergence.png", dpi=120, bbox_inches="tight")
    (OUT / "convergence.json").write_text(json.dumps(results, indent=2))
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
