"""``perifem accessibility``: one grain, or a parameter sweep (``perifem accessibility sweep``).

Examples
--------
``perifem accessibility pacman --set mouth=60deg --step 2deg --json``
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
    res = args.resolution if fam.curved else None
    if args.method == "exact":
        r = accessibility_family(args.target, params, resolution=args.resolution, rotations=_rotations(args),
                                 offset=args.offset, tol=args.tol, coverage=not args.no_coverage,
                                 arc_check=not args.no_arc_check)
    else:
        poly = fam.make(params, resolution=res)
        if args.offset > 0:
            poly = poly.buffer(args.offset, quad_segs=max(4, (res or 64) // 4))
        if args.method == "baseline":
            from perifem.accessibility.baseline import accessibility_baseline

            r = accessibility_baseline(poly, arc_segments=res)
        else:
            from perifem.accessibility.fft import accessibility_fft

            r = accessibility_fft(poly, pixel=args.pixel, rotations=_rotations(args),
                                  symmetry=fam.symmetry(fam.resolve(params)) or 1).to_result()
    if args.json:
        print(r.to_json())
    else:
        lo, hi = r.inaccessibility_bracket
        print(f"{args.target} {fam.resolve(params)} ({r.method}, {r.rotations} rotations, {r.seconds:.2f} s)")
        print(f"  accessibility A     = {r.accessibility:.6f}")
        print(f"  inaccessibility I   = {r.inaccessibility:.6f}  bracket [{lo:.6f}, {hi:.6f}]")
        print(f"  angular coverage    = {r.angular_coverage:.6f}")
        print(f"  |D| / |H|           = {r.grain_area / r.hull_area:.6f}")
    return 0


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
        method, opts = "baseline", {"resolution": args.resolution}
    elif args.method in (None, "exact"):
        method = "exact"
        opts = {"resolution": args.resolution, "tol": args.tol, "coverage": not args.no_coverage,
                "offset": args.offset, "arc_check": not args.no_arc_check,
                "rotations": DEFAULT_ROTATIONS if args.rotations is None else int(args.rotations)}
    else:
        raise ValueError(f"--method {args.method}: 2D sweeps use exact or baseline")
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
    if args.dim == 3:
        from perifem.accessibility.cli3d import run_3d

        return run_3d(args)
    args.method = args.method or "exact"
    return _one(args)


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``perifem accessibility``."""
    p = subparsers.add_parser(
        "accessibility", help="accessibility A, inaccessibility I and angular coverage of a 2D grain",
        description="Exact per-rotation accessibility. "
        "TARGET is a 2D family name, or `sweep` for a parameter sweep (splits over MPI ranks).")
    p.add_argument("target", metavar="FAMILY|sweep")
    p.add_argument("family_pos", nargs="?", metavar="FAMILY", help="sweep: family (same as --family)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="shape parameter (angles: rad or 60deg)")
    p.add_argument("--rotations", type=int, default=None,
                   help="uniform rotations per full turn (default 72); exclusive with --step for one grain")
    p.add_argument("--step", dest="step_rot", default=None,
                   help="rotation step for one grain (e.g. 2deg), or the parameter step of a sweep")
    p.add_argument("--resolution", type=int, default=128, help="arc segments per full turn (default 128)")
    p.add_argument("--offset", type=float, default=0.0, help="contact-effective shape D + disk(R) (nominal units)")
    p.add_argument("--method", choices=("exact", "baseline", "fft", "certified"), default=None,
                   help="2D: exact (default), baseline or fft; 3D: fft (voxel FFT, default) or certified")
    p.add_argument("--pixel", type=float, default=0.01, help="pixel size for --method fft (nominal units)")
    p.add_argument("--tol", type=float, default=None, help="refine rotations until the I change is below TOL")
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
