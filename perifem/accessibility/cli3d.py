"""Command-line pieces and voxel-field writers for 3D accessibility.

:func:`add_3d_options` / :func:`run_3d` implement
``perifem accessibility FAMILY --dim 3 --voxel-size H [--set k=v ...] [--json]`` (or ``--mesh FILE``
instead of FAMILY: the user's closed surface, :func:`perifem.shapes.user.read_surface`);
with ``--method certified --width W [--max-cells N] [--max-seconds S] [--aligned-spins N]
[--refine M] [--exact-test auto|none]``, the certified bracket;
:func:`options_3d` is shared with ``perifem accessibility sweep --dim 3`` (:mod:`.sweep`).

XDMF output (:func:`write_xdmf`)
--------------------------------
A hand-written XDMF 3 file plus an HDF5 file (h5py), readable by ParaView's XDMF readers:
``3DCoRectMesh`` topology with ``(nz+1, ny+1, nx+1)`` nodes and ``ORIGIN_DXDYDZ`` geometry
(both in z, y, x order, the slowest index first, as XDMF requires), and cell-centred
attributes of shape ``(nz, ny, nx)``: ``grain`` and ``hull`` (voxel volume fractions),
``inaccessible`` (centre estimate, 0/1), ``coverage`` (angular coverage in H minus D, NaN
elsewhere) and, with the bracket, ``possibly_inaccessible`` / ``certainly_inaccessible``.
The arrays of :mod:`.fft3d` are indexed ``[x, y, z]`` and are transposed on writing.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from perifem.accessibility.result import AccessibilityResult


def add_3d_options(parser: argparse.ArgumentParser) -> None:
    """Options of ``perifem accessibility FAMILY --dim 3`` (the caller adds FAMILY, --set, --json)."""
    g = parser.add_argument_group("3D (voxel FFT) options")
    g.add_argument("--voxel-size", type=float, default=0.05, help="voxel side h (nominal units)")
    g.add_argument("--so3", default="nested:0",
                   help="rotation samples on SO(3): nested:R (Hopf levels 0..R), hopf:R, fibonacci:N, z:N")
    g.add_argument("--no-bracket", action="store_true", help="centre estimate only (no certified covers)")
    g.add_argument("--symmetry3d", choices=("auto", "none", "full"), default="auto",
                   help="symmetry reduction: detected/family (auto), none, or full SO(3) invariance")
    g.add_argument("--mesh-size", type=float, default=None, help="Gmsh surface mesh size")
    g.add_argument("--fine", type=int, default=2, help="fine points per voxel axis (inside tests, volumes)")
    g.add_argument("--xdmf", default=None, help="write the voxel fields to PATH.xdmf + PATH.h5")
    g.add_argument("--png", default=None, help="write orthogonal mid-plane slices to this PNG")
    c = parser.add_argument_group("3D certified bracket (--method certified)")
    if "--width" not in parser._option_string_actions:  # the 2D certified method may define it
        c.add_argument("--width", type=float, default=None, help="target bracket width in I (3D default 0.01)")
    c.add_argument("--max-cells", type=int, default=None, help="cost limit: rotation cells evaluated")
    if "--max-seconds" not in parser._option_string_actions:  # likewise
        c.add_argument("--max-seconds", type=float, default=None, help="cost limit: wall seconds")
    c.add_argument("--aligned-spins", type=int, default=8,
                   help="spins of the face-to-face critical rotations per pair of planar faces (0: none)")
    c.add_argument("--refine", type=int, default=1,
                   help="odd voxel refinement factor of the undecided band (1: none)")
    c.add_argument("--exact-test", choices=("auto", "none"), default="auto",
                   help="exact free test near contact on the family's convex pieces (auto: where known)")
    c.add_argument("--flush-spins", type=int, default=24,
                   help="with the exact test: spins of the copies resting face to face on the grain's flat "
                        "faces, which decide the voxels along them (0: none)")


def options_3d(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`.fft3d.accessibility_3d` from the 3D options (single runs and sweeps)."""
    from perifem.accessibility.voxel import DEFAULT_MESH_SIZE

    if not args.voxel_size > 0:
        raise ValueError(f"--voxel-size = {args.voxel_size!r} must be > 0")
    return {"voxel_size": args.voxel_size, "rotations": args.so3, "bracket": not args.no_bracket,
            "symmetry": {"auto": "auto", "none": None, "full": "full"}[args.symmetry3d],
            "mesh_size": args.mesh_size or DEFAULT_MESH_SIZE, "fine": args.fine}


DEFAULT_TREE_SECONDS = 20.0
"""Wall seconds of branch and bound of ``--method certified`` in 3D without a cost limit given: the
coarse bracket stays wide until the voxel refinement and the flush cover that follow it."""


def options_certified(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`.certified3d.certified_3d` from the 3D options."""
    from perifem.accessibility.voxel import DEFAULT_MESH_SIZE

    width = 0.01 if args.width is None else args.width
    for name, v, ok in (("--voxel-size", args.voxel_size, args.voxel_size > 0), ("--width", width, width >= 0),
                        ("--max-cells", args.max_cells, args.max_cells is None or args.max_cells >= 1),
                        ("--max-seconds", args.max_seconds, args.max_seconds is None or args.max_seconds > 0),
                        ("--aligned-spins", args.aligned_spins, args.aligned_spins >= 0),
                        ("--flush-spins", args.flush_spins, args.flush_spins >= 0),
                        ("--refine", args.refine, args.refine >= 1 and args.refine % 2 == 1)):
        if not ok:
            raise ValueError(f"{name} = {v!r} is out of range (voxel size, seconds > 0; width, spins >= 0; "
                             f"cells >= 1; refine odd >= 1)")
    seconds = args.max_seconds if args.max_seconds is not None or args.max_cells is not None else DEFAULT_TREE_SECONDS
    return {"voxel_size": args.voxel_size, "width": width, "max_cells": args.max_cells,
            "max_seconds": seconds, "symmetry": {"auto": "auto", "none": None, "full": "full"}[args.symmetry3d],
            "mesh_size": args.mesh_size or DEFAULT_MESH_SIZE, "fine": args.fine,
            "aligned_spins": args.aligned_spins, "refine": args.refine, "flush_spins": args.flush_spins,
            "pieces": "auto" if getattr(args, "exact_test", "auto") == "auto" else None}


def run_3d(args: argparse.Namespace) -> int:
    """Run :func:`.fft3d.accessibility_3d` (or, with ``--method certified``,
    :func:`.certified3d.certified_3d`) for ``args.target`` and print text or JSON (rank 0)."""
    from perifem.accessibility.fft3d import accessibility_3d
    from perifem.shapes.registry import parse_assignments

    comm = None
    try:
        from mpi4py import MPI

        if MPI.COMM_WORLD.Get_size() > 1:
            comm = MPI.COMM_WORLD
    except ImportError:  # serial without mpi4py
        pass
    params = parse_assignments(getattr(args, "set", None))
    label, grain = args.target, args.target
    if getattr(args, "mesh", None):
        from perifem.accessibility.voxel import SurfaceMesh
        from perifem.shapes.user import read_surface

        shape = read_surface(args.mesh)
        label, grain = str(shape.source), SurfaceMesh(shape.points, shape.triangles)
    certified = getattr(args, "method", None) == "certified"
    if certified and (args.xdmf or args.png):
        raise ValueError("--xdmf and --png write the voxel FFT fields: use them with --method fft")
    if certified:
        from perifem.accessibility.certified3d import certified_3d

        res = certified_3d(grain, comm=comm, params=params, **options_certified(args))
    elif getattr(args, "method", None) not in (None, "fft"):
        raise ValueError(f"--method {args.method}: 3D uses fft or certified")
    else:
        res = accessibility_3d(grain, comm=comm, params=params, **options_3d(args))
    if comm is not None and comm.Get_rank() != 0:
        return 0
    if certified:
        ex = res.extra
        lo, hi = res.inaccessibility_bracket
        print(json.dumps(summary(res)) if getattr(args, "json", False) else
              f"{label}: certified I in [{lo:.4f}, {hi:.4f}] (width {hi - lo:.4f}: voxel "
              f"{ex['width_voxel']:.4f}, rotation {ex['width_rotation']:.4f}), estimate {res.inaccessibility:.4f}, "
              f"{ex['work']['cells_evaluated']} cells, h = {res.voxel_size:g}, {res.seconds:.1f} s")
        return 0
    if args.xdmf:
        write_xdmf(args.xdmf, res)
    if args.png:
        write_slices(args.png, res)
    if getattr(args, "json", False):
        print(res.to_json())
    else:
        lo, hi = res.inaccessibility_bracket
        print(f"{label}: I = {res.inaccessibility:.4f} (centre), bracket [{lo:.4f}, {hi:.4f}], "
              f"A = {res.accessibility:.4f}, c = {res.angular_coverage:.3f}, {res.rotations} rotations, "
              f"h = {res.voxel_size:g}, {res.seconds:.1f} s")
    return 0


def _fields(res: AccessibilityResult) -> dict[str, np.ndarray]:
    ex = res.extra
    out = {"grain": ex["grain_weight"], "hull": ex["hull_weight"],
           "inaccessible": res.inaccessible.astype(np.uint8), "coverage": ex["coverage"]}
    for k in ("possibly_inaccessible", "certainly_inaccessible"):
        if k in ex:
            out[k] = ex[k].astype(np.uint8)
    return out


def write_xdmf(path: str | Path, res: AccessibilityResult) -> tuple[Path, Path]:
    """Write the voxel fields of a 3D result as ``PATH.xdmf`` + ``PATH.h5`` (module docstring)."""
    import h5py

    base = Path(path).with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    h5, xd = base.with_suffix(".h5"), base.with_suffix(".xdmf")
    grid = res.extra["grid"]
    n, h = grid.n, grid.h
    fields = _fields(res)
    with h5py.File(h5, "w") as f:
        for k, v in fields.items():
            f.create_dataset(k, data=np.ascontiguousarray(np.transpose(v, (2, 1, 0))), compression="gzip")
        f.attrs["voxel_size"] = h
        f.attrs["summary"] = res.to_json()
    o = -grid.M * h - h / 2
    types = {np.dtype(np.uint8): ('UChar', 1), np.dtype(np.float64): ('Float', 8)}
    attrs = "".join(
        f'      <Attribute Name="{k}" AttributeType="Scalar" Center="Cell">\n'
        f'        <DataItem Dimensions="{n} {n} {n}" NumberType="{types[v.dtype][0]}" '
        f'Precision="{types[v.dtype][1]}" Format="HDF">{h5.name}:/{k}</DataItem>\n'
        f'      </Attribute>\n' for k, v in fields.items())
    xd.write_text(
        '<?xml version="1.0" ?>\n<Xdmf Version="3.0">\n  <Domain>\n'
        '    <Grid Name="accessibility" GridType="Uniform">\n'
        f'      <Topology TopologyType="3DCoRectMesh" Dimensions="{n + 1} {n + 1} {n + 1}"/>\n'
        '      <Geometry GeometryType="ORIGIN_DXDYDZ">\n'
        f'        <DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">{o!r} {o!r} {o!r}</DataItem>\n'
        f'        <DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">{h!r} {h!r} {h!r}</DataItem>\n'
        '      </Geometry>\n' + attrs + '    </Grid>\n  </Domain>\n</Xdmf>\n')
    return xd, h5


def write_slices(path: str | Path, res: AccessibilityResult, title: str | None = None) -> Path:
    """PNG of the mid-planes x = 0, y = 0, z = 0: grain (grey), inaccessible (red), coverage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    grid = res.extra["grid"]
    M, h = grid.M, grid.h
    ext = [-(M + 0.5) * h, (M + 0.5) * h] * 2
    fig, axes = plt.subplots(2, 3, figsize=(11, 7.2))
    cov = res.extra["coverage"]
    grain = res.extra["grain_weight"]
    inacc = res.inaccessible
    names = [("x = 0", "y", "z", lambda a: a[M, :, :]), ("y = 0", "x", "z", lambda a: a[:, M, :]),
             ("z = 0", "x", "y", lambda a: a[:, :, M])]
    for col, (name, u, v, cut) in enumerate(names):
        ax = axes[0, col]
        ax.imshow(cut(grain).T, origin="lower", extent=ext, cmap="Greys", vmin=0, vmax=1.6)
        red = np.ma.masked_where(~cut(inacc).T, np.ones_like(cut(grain).T))
        ax.imshow(red, origin="lower", extent=ext, cmap=ListedColormap(["red"]), vmin=0, vmax=1, alpha=0.9)
        ax.set_title(f"{name}: grain (grey), inaccessible (red)", fontsize=8)
        ax.set_xlabel(u)
        ax.set_ylabel(v)
        ax = axes[1, col]
        im = ax.imshow(cut(cov).T, origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=1)
        ax.set_title(f"{name}: angular coverage c(p)", fontsize=8)
        ax.set_xlabel(u)
        ax.set_ylabel(v)
    fig.colorbar(im, ax=axes[1, :].tolist(), shrink=0.8)
    lo, hi = res.inaccessibility_bracket
    fig.suptitle(title or f"I = {res.inaccessibility:.4f}, bracket [{lo:.4f}, {hi:.4f}], h = {res.voxel_size:g}, "
                 f"{res.rotations} rotations", fontsize=10)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def summary(res: AccessibilityResult) -> dict[str, Any]:
    """JSON fields plus the 3D diagnostics (rotation slack, sampled bracket, timings)."""
    d = res.to_dict()
    keys = ("sampled_bracket", "accessibility_bracket", "covering_radius", "rotation_slack",
            "rotations_certified", "rotation_set", "symmetry_order", "grid_size", "fft_size",
            "seconds_rasterize", "seconds_fft", "correlation_dtype", "correlation_roundoff")
    if res.method == "certified3d":
        keys = ("accessibility_bracket", "width", "width_voxel", "width_rotation", "target_width", "work",
                "symmetry_order", "correlation_roundoff")
    for k in keys:
        v = res.extra.get(k)
        d[k] = list(v) if isinstance(v, tuple) else v
    return json.loads(json.dumps(d, default=float))
