"""``perifem accessibility``: one grain, or a parameter sweep (``perifem accessibility sweep``).

Examples
--------
``perifem accessibility pacman --set mouth=60deg --json`` (certified bracket to ``--width``)
``perifem accessibility pacman --set mouth=60deg --method sampled --step 2deg --json``
``perifem accessibility --polygon grain.wkt --json`` (the user's outline: WKT, GeoJSON or x,y CSV)
``perifem accessibility --dim 3 --mesh grain.stl --voxel-size 0.05`` (a closed surface: STL, OBJ, MSH)
``mpirun -n 2 perifem accessibility sweep --family pacman --param mouth --from 0deg --to 95deg --step 2deg --out results/sweep``
``mpirun -n 2 perifem accessibility sweep sphere_pacman --dim 3 --param mouth --values 45deg 60deg --voxel-size 0.07 --so3 nested:0``
(3D: values, or with more ranks than values the rotations, are split over the MPI ranks; the
family goes right after ``sweep``, or as ``--family``: argparse takes no positional after options)
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from perifem.accessibility.exact import DEFAULT_ROTATIONS
from perifem.shapes import parse_assignments, parse_value


def _rotations(args: argparse.Namespace) -> int:
    if args.step_rot is not None and args.rotations is not None:
        raise ValueError("give --rotations or --step, not both")
    if args.step_rot is not None:
        step = parse_value(args.step_rot)
        if not 0 < step <= 2 * math.pi:
            raise ValueError(f"--step = {args.step_rot} must be in (0, 360deg]")
        return max(1, int(round(2 * math.pi / step)))
    return DEFAULT_ROTATIONS if args.rotations is None else int(args.rotations)


def _one(args: argparse.Namespace) -> int:
    from perifem.accessibility.exact import accessibility_family
    from perifem.shapes import get_family

    fam = get_family(args.target)
    if fam.dim != 2:
        raise ValueError(f"family {args.target!r} is {fam.dim}D; `perifem accessibility` is 2D")
    params = parse_assignments(args.set)
    res = _resolution(args) if fam.curved else None
    if args.method == "certified":
        from perifem.accessibility.certified import accessibility_certified_family

        r = accessibility_certified_family(args.target, params, resolution=args.resolution, offset=args.offset,
                                           **_certified_options(args))
    elif args.method == "sampled":
        r = accessibility_family(args.target, params, resolution=_resolution(args), rotations=_rotations(args),
                                 offset=args.offset, tol=args.tol, coverage=not args.no_coverage,
                                 arc_check=not args.no_arc_check)
    else:
        r = _on_grid(args, fam.make(params, resolution=res), res, fam.symmetry(fam.resolve(params)) or 1)
    _report(args, r, f"{args.target} {fam.resolve(params)}")
    return 0


def _resolution(args: argparse.Namespace) -> int:
    """Arc segments of the methods without an automatic choice (default 128)."""
    return 128 if args.resolution is None else int(args.resolution)


def _on_grid(args: argparse.Namespace, poly, res: int | None, symmetry: int):
    """``--method baseline`` or ``fft`` on a polygon (arc segments ``res``, cyclic symmetry order)."""
    if args.offset > 0:
        poly = poly.buffer(args.offset, quad_segs=max(4, (res or 64) // 4))
    if args.method == "baseline":
        from perifem.accessibility.baseline import accessibility_baseline

        return accessibility_baseline(poly, arc_segments=res)
    from perifem.accessibility.fft import accessibility_fft

    return accessibility_fft(poly, pixel=args.pixel, rotations=_rotations(args), symmetry=symmetry).to_result()


def _one_polygon(args: argparse.Namespace) -> int:
    """``--polygon FILE``: the user's outline, normalized (:mod:`perifem.shapes.user`), by the chosen method."""
    from perifem.shapes.user import read_polygon

    shape = read_polygon(args.polygon)
    if args.method == "certified":
        from perifem.accessibility.certified import accessibility_certified

        r = accessibility_certified(shape.polygon, symmetry=shape.symmetry, offset=args.offset,
                                    **_certified_options(args))
    elif args.method == "sampled":
        from perifem.accessibility.exact import accessibility

        r = accessibility(shape.polygon, rotations=_rotations(args), symmetry=shape.symmetry, offset=args.offset,
                          tol=args.tol, coverage=not args.no_coverage)
    else:
        r = _on_grid(args, shape.polygon, None, shape.symmetry)
    r.extra.update(shape_file=str(shape.source), centroid=shape.centroid, scale=shape.scale)
    _report(args, r, f"{shape.source} (outer radius {shape.scale:.6g}, symmetry {shape.symmetry})")
    return 0


def _report(args: argparse.Namespace, r, title: str) -> None:
    """Print one result as JSON (``--json``) or as text headed by ``title``."""
    if args.json:
        if r.method == "certified":
            from perifem.accessibility.certified import certified_json

            print(json.dumps(certified_json(r), default=float))
        else:
            print(r.to_json())
        return
    lo, hi = r.inaccessibility_bracket
    print(f"{title} ({r.method}, {r.rotations} rotations, {r.seconds:.2f} s)")
    print(f"  accessibility A     = {r.accessibility:.6f}")
    print(f"  inaccessibility I   = {r.inaccessibility:.6f}  bracket [{lo:.6f}, {hi:.6f}]")
    cov = "not computed (--method sampled)" if math.isnan(r.angular_coverage) else f"{r.angular_coverage:.6f}"
    print(f"  angular coverage    = {cov}")
    print(f"  |D| / |H|           = {r.grain_area / r.hull_area:.6f}")
    if r.method == "certified":
        w = r.extra["work"]
        print(f"  certified width     = {hi - lo:.2e} ({w['intervals']} intervals, {w['exact_rotations']} "
              f"exact rotations, stopped by {w['stopped']})")


def _certified_options(args: argparse.Namespace) -> dict:
    """Starting rotations and the width and cost limits of the certified method."""
    from perifem.accessibility.certified import START_ROTATIONS

    given = args.step_rot is not None or args.rotations is not None
    return {"rotations": _rotations(args) if given else START_ROTATIONS, **_limits(args)}


def _limits(args: argparse.Namespace) -> dict:
    """Width and cost limits of the 2D certified method (defaults: width 1e-3, 120 s)."""
    from perifem.accessibility.certified import DEFAULT_SECONDS, DEFAULT_WIDTH

    return {"width": DEFAULT_WIDTH if args.width is None else args.width,
            "max_seconds": DEFAULT_SECONDS if args.max_seconds is None else args.max_seconds,
            "max_intervals": args.max_intervals}


def _sweep_values(args: argparse.Namespace):
    from perifem.accessibility.sweep import sweep_values

    ranged = (args.start, args.stop, args.step_rot)
    if args.values:
        if any(v is not None for v in ranged):
            raise ValueError("give --values or --from/--to/--step, not both")
        return [parse_value(v) for item in args.values for v in item.split(",") if v.strip()]
    if any(v is None for v in ranged):
        raise ValueError("sweep needs --values, or --from, --to and --step")
    return sweep_values(*(parse_value(v) for v in ranged))


def _sweep(args: argparse.Namespace) -> int:
    from perifem.accessibility.sweep import run_sweep, write_sweep

    if args.family and args.family_pos and args.family != args.family_pos:
        raise ValueError(f"sweep family given twice: {args.family_pos!r} and --family {args.family!r}")
    family = args.family or args.family_pos
    if not (family and args.param):
        raise ValueError("sweep needs a family (FAMILY or --family) and --param")
    values = _sweep_values(args)
    comm = None
    try:
        from mpi4py import MPI

        if MPI.COMM_WORLD.Get_size() > 1:
            comm = MPI.COMM_WORLD
    except ImportError:
        pass
    if args.dim == 3:
        from perifem.accessibility.cli3d import options_3d

        if args.method not in (None, "fft"):
            raise ValueError(f"--method {args.method}: 3D sweeps use the voxel FFT method (--method fft)")
        method, opts = "fft3d", options_3d(args)
    elif args.method == "baseline":
        method, opts = "baseline", {"resolution": _resolution(args)}
    elif args.method in (None, "certified"):
        method = "certified"
        opts = {"resolution": args.resolution, "offset": args.offset, **_limits(args)}
        if args.rotations is not None:
            opts["rotations"] = int(args.rotations)
    elif args.method == "sampled":
        method = "exact"
        opts = {"resolution": _resolution(args), "tol": args.tol, "coverage": not args.no_coverage,
                "offset": args.offset, "arc_check": not args.no_arc_check,
                "rotations": DEFAULT_ROTATIONS if args.rotations is None else int(args.rotations)}
    else:
        raise ValueError(f"--method {args.method}: 2D sweeps use certified, sampled or baseline")
    result = run_sweep(family, args.param, values, parse_assignments(args.set), comm=comm,
                       method=method, **opts)
    if result is None:
        return 0
    paths = write_sweep(result, args.out)
    if args.json:
        print(json.dumps({"rows": result["rows"], "seconds": result["seconds"]}, default=float))
    elif not getattr(args, "quiet", False):
        print(f"sweep of {len(values)} values on {result['ranks']} rank(s) in {result['seconds']:.1f} s; "
              f"wrote {', '.join(str(p) for p in paths.values())}", file=sys.stderr)
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.target == "sweep":
        return _sweep(args)
    if args.family_pos is not None:
        raise ValueError(f"unexpected argument {args.family_pos!r} (a second name is only for `sweep FAMILY`)")
    given = [name for name, v in (("FAMILY", args.target), ("--polygon", args.polygon), ("--mesh", args.mesh)) if v]
    if len(given) != 1:
        raise ValueError(f"give one grain: a FAMILY, --polygon FILE (2D) or --mesh FILE (3D); got {given or 'none'}")
    if (args.polygon and args.dim == 3) or (args.mesh and args.dim == 2):
        raise ValueError("--polygon is a 2D outline (--dim 2), --mesh a 3D surface (--dim 3)")
    if (args.polygon or args.mesh) and args.set:
        raise ValueError("--set sets family parameters; a shape file has none")
    if args.dim == 3:
        from perifem.accessibility.cli3d import run_3d

        return run_3d(args)
    args.method = args.method or "certified"
    return _one_polygon(args) if args.polygon else _one(args)


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``perifem accessibility``."""
    p = subparsers.add_parser(
        "accessibility", help="accessibility A, inaccessibility I and angular coverage of a 2D grain",
        description="Certified accessibility bracket (default), or exact per-sampled-rotation values. "
        "TARGET is a 2D family name, or `sweep` for a parameter sweep (splits over MPI ranks); "
        "--polygon FILE / --mesh FILE take the grain from a file instead.")
    p.add_argument("target", nargs="?", metavar="FAMILY|sweep", help="a family, or `sweep`; omit with --polygon/--mesh")
    p.add_argument("--polygon", metavar="FILE",
                   help="2D: the grain's outline from a .wkt, .geojson or .csv (x, y) file instead of a family; "
                        "recentred at its centroid and scaled to outer radius 1")
    p.add_argument("--mesh", metavar="FILE",
                   help="3D (--dim 3): the grain's closed surface from a .stl, .obj or .msh file instead of a "
                        "family; recentred at its volume centroid and scaled to outer radius 1")
    p.add_argument("family_pos", nargs="?", metavar="FAMILY", help="sweep: family (same as --family)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="shape parameter (angles: rad or 60deg)")
    p.add_argument("--rotations", type=int, default=None,
                   help="uniform rotations per full turn (sampled: default 72; certified: starting intervals, "
                   "default 12); exclusive with --step for one grain")
    p.add_argument("--step", dest="step_rot", default=None,
                   help="rotation step for one grain (e.g. 2deg), or the parameter step of a sweep")
    p.add_argument("--resolution", type=int, default=None,
                   help="arc segments per full turn (certified: default chosen so that the arcs leave room "
                   "for --width, 128 to 1024; other methods: default 128)")
    p.add_argument("--offset", type=float, default=0.0, help="contact-effective shape D + disk(R) (nominal units)")
    p.add_argument("--method", choices=("certified", "sampled", "baseline", "fft"), default=None,
                   help="2D: certified (default: guaranteed bracket on I), sampled (exact at sampled "
                   "rotations, an upper estimate of I; with the angular coverage), baseline or fft; "
                   "3D: fft (voxel FFT, default) or certified")
    p.add_argument("--width", type=float, default=None,
                   help="certified: requested bracket width on I (absolute; default 1e-3 in 2D, 0.01 in 3D)")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="certified: cost limit, wall time per grain (s; default 120 in 2D; in 3D 20 s of "
                        "branch and bound before the voxel refinement, unless --max-cells is given)")
    p.add_argument("--max-intervals", type=int, default=100_000,
                   help="certified: cost limit, rotation intervals per grain (default 100000)")
    p.add_argument("--pixel", type=float, default=0.01, help="pixel size for --method fft (nominal units)")
    p.add_argument("--tol", type=float, default=None, help="sampled: refine rotations until the I change is below TOL")
    p.add_argument("--no-coverage", action="store_true", help="skip the angular-coverage field (faster)")
    p.add_argument("--no-arc-check", action="store_true", help="skip the half-resolution arc error estimate")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--family", help="sweep: family")
    p.add_argument("--param", help="sweep: swept parameter")
    p.add_argument("--from", dest="start", help="sweep: first value (rad or deg suffix)")
    p.add_argument("--to", dest="stop", help="sweep: last value")
    p.add_argument("--values", nargs="+", metavar="V", help="sweep: explicit values (instead of --from/--to/--step)")
    p.add_argument("--out", default="results/accessibility_sweep", help="sweep: output folder")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2,
                   help="3: voxel-FFT accessibility of a 3D family (options below)")
    from perifem.accessibility.cli3d import add_3d_options

    add_3d_options(p)
    p.set_defaults(func=_run)
