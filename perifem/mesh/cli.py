"""``perifem mesh FAMILY``: mesh one grain, report its size and area/volume error, write XDMF."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from mpi4py import MPI

from perifem.shapes import get_family, parse_assignments, parse_value


def _mesh(args: argparse.Namespace) -> int:
    from perifem.mesh.fem import global_measure, reference_to_dolfinx, scalar_space, write_xdmf
    from perifem.mesh.grain import mesh_grain

    comm = MPI.COMM_WORLD
    fam = get_family(args.family)
    params = fam.resolve(parse_assignments(args.set))
    size = parse_value(args.size)
    out = Path(args.out)
    h = parse_value(args.h) if args.h is not None else None
    horizon = parse_value(args.horizon) if args.horizon is not None else None
    factor = parse_value(args.factor) if args.factor is not None else None
    if h is None and horizon is None:
        h = 0.05 * size
    if args.msh == "":
        args.msh = Path("meshes") / f"{args.family}.msh"
    ref = None
    if comm.rank == 0:
        ref = mesh_grain(args.family, params, size=size, h=h, horizon=horizon, factor=factor,
                         msh_path=args.msh)
    ref = comm.bcast(ref, root=0)
    msh = reference_to_dolfinx(ref, comm)
    space = scalar_space(msh)
    lumped = global_measure(space)
    xdmf = write_xdmf(out / f"{args.family}.xdmf", msh)
    report = {
        "family": args.family, "params": params, "size": size, "h": ref.h, "dim": ref.dim,
        "nodes": len(ref.points), "elements": len(ref.cells), "ranks": comm.size,
        "measure_exact": ref.exact_measure, "measure_mesh": lumped,
        "relative_error": (lumped - ref.exact_measure) / ref.exact_measure, "xdmf": str(xdmf),
    }
    if comm.rank == 0:
        if args.json:
            print(json.dumps(report, indent=2))
        else:
            word = "area" if ref.dim == 2 else "volume"
            print(f"{args.family} {params} size {size:g} m, h = {ref.h:g} m: "
                  f"{report['nodes']} nodes, {report['elements']} elements on {comm.size} rank(s)")
            print(f"{word}: mesh {lumped:.10g}, exact {ref.exact_measure:.10g}, "
                  f"relative error {report['relative_error']:.3e}")
            print(f"wrote {xdmf}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem mesh``."""
    p = sub.add_parser("mesh", help="mesh one grain with Gmsh and read it into DOLFINx",
                       description="Mesh one grain (Gmsh), distribute it (DOLFINx, any number of "
                       "ranks), report nodes, elements and the area/volume of the lumped P1 mass "
                       "against the exact value, and write XDMF.")
    p.add_argument("family", help="shape family (see `perifem shapes`)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="shape parameter, e.g. --set hook=1.0 or --set mouth=60deg (repeatable)")
    p.add_argument("--size", default="1.0", help="physical scale of the unit grain (m), default 1")
    p.add_argument("--h", help="mesh size (m); default 0.05 x size")
    p.add_argument("--horizon", help="peridynamic horizon (m): with --factor, h = horizon/factor")
    p.add_argument("--factor", help="horizon-to-mesh-size ratio")
    p.add_argument("--out", default="results/mesh", help="output folder (default results/mesh)")
    p.add_argument("--msh", nargs="?", const="", default=None, metavar="PATH",
                   help="also write the Gmsh .msh file (default path meshes/FAMILY.msh)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_mesh)
