"""``perifem demo``: the built-in default job.

Meshes the default hooked cross once (Gmsh), places ``--grains`` rigid copies of it with seeded
random orientations on a lattice, distributes them grain-aware over the MPI ranks (DOLFINx),
and writes what a user inspects: the many-grain mesh with its grain tags and nodal volumes as
XDMF (ParaView), a PNG of the assembly, and ``summary.json`` with the counts and the area check
(sum of lumped nodal volumes against the exact grain area).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI


def _lattice_placements(n: int, spacing: float, seed: int):
    from perifem.mesh.assembly import RigidTransform

    rng = np.random.default_rng(seed)
    cols = int(np.ceil(np.sqrt(n)))
    return [RigidTransform.planar(rng.uniform(0, 2 * np.pi), (spacing * (g % cols), spacing * (g // cols)))
            for g in range(n)]


def _plot(path: Path, points: np.ndarray, cells: np.ndarray, cell_grain: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.tripcolor(points[:, 0] * 1e3, points[:, 1] * 1e3, cells, facecolors=cell_grain % 10,
                 cmap="tab10", edgecolors="k", linewidth=0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{cell_grain.max() + 1} crosses, grain-tagged mesh")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def run_demo(out: Path, grains: int = 12, seed: int = 1, quiet: bool = False) -> dict:
    """Run the default job and return its summary (written to ``out/summary.json`` on rank 0)."""
    from dolfinx import fem

    from perifem.mesh.assembly import distribute, stack_grains
    from perifem.mesh.fem import node_cloud, scalar_space, write_xdmf
    from perifem.mesh.grain import mesh_grain

    comm = MPI.COMM_WORLD
    start = time.perf_counter()
    size, h = 1e-3, 1e-4
    ref = comm.bcast(mesh_grain("cross", {"hook": 1.0}, size=size, h=h) if comm.rank == 0 else None)
    placements = _lattice_placements(grains, 3.2 * size, seed)
    asm = stack_grains([ref], [0] * grains, placements) if comm.rank == 0 else None
    msh, tags = distribute(asm, comm)
    space = scalar_space(msh)
    cloud = node_cloud(space, tags)
    volume = fem.Function(space, name="nodal_volume")
    volume.x.array[: cloud.n] = cloud.volume
    volume.x.scatter_forward()
    out.mkdir(parents=True, exist_ok=True)
    xdmf = write_xdmf(out / "grains.xdmf", msh, tags, [volume])
    total = comm.allreduce(cloud.volume.sum(), op=MPI.SUM)
    summary = {
        "grains": grains, "family": "cross", "params": ref.params, "size_m": size, "h_m": h,
        "nodes": cloud.n_global, "ranks": comm.size,
        "grains_per_rank": comm.allgather(int(np.unique(cloud.grain).size)),
        "area_total_m2": total, "area_exact_m2": grains * ref.exact_measure,
        "area_relative_error": total / (grains * ref.exact_measure) - 1.0,
        "seconds": time.perf_counter() - start, "xdmf": str(xdmf), "png": str(out / "grains.png"),
    }
    if comm.rank == 0:
        _plot(out / "grains.png", asm.points, asm.cells, asm.cell_grain)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        if not quiet:
            print(f"demo: {grains} crosses, {summary['nodes']} nodes on {comm.size} rank(s), "
                  f"area error {summary['area_relative_error']:.2e}, {summary['seconds']:.1f} s")
            print(f"demo: wrote {xdmf} (open in ParaView), {out / 'grains.png'}, {out / 'summary.json'}")
    return summary


def _main(args: argparse.Namespace) -> int:
    run_demo(Path(args.out), args.grains, args.seed, args.quiet)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem demo``."""
    p = sub.add_parser("demo", help="run the built-in default job",
                       description="Mesh a hooked cross, assemble seeded copies into one "
                       "distributed DOLFINx mesh, write XDMF, PNG and summary.json.")
    p.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    p.add_argument("--grains", type=int, default=12, help="number of grains (default 12)")
    p.add_argument("--seed", type=int, default=1, help="seed of the orientations")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_main)
