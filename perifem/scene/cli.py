"""``perifem check SCENE.toml``: validate a scene file and print a short summary."""
from __future__ import annotations

import argparse
from typing import Any

from perifem.scene.load import load_scene
from perifem.scene.schema import schema_markdown


def _params(params: dict[str, float]) -> str:
    return ", ".join(f"{k}={v:.4g}" for k, v in params.items())


def summary(scene: Any) -> str:
    """A few lines on a validated scene: grain types, counts, container, walls, time settings."""
    pk, t = scene.packing, scene.time
    lines = [f"{scene.source}: valid {pk.dim}D scene"]
    for g in scene.grains:
        how = f"{g.count} from {g.placement.name}" if g.placement else f"{g.count} packed at random"
        fam = f"shape file {g.shape_file.name}" if g.shape_file else f"{g.family}({_params(g.params)})"
        lines.append(f"  grains {g.name!r}: {how}; {fam}, size {g.size:g} m, h {g.mesh_size:g} m, "
                     f"horizon {g.horizon:g} m, material {g.material!r}, model {g.model}")
    fill = (f"{pk.method} packing" if pk.method != "random"
            else f"random packing, fraction {pk.packing_fraction:g}" if pk.packing_fraction is not None
            else f"random packing, height {pk.height:g} m" if pk.height is not None else "no random packing")
    lines.append(f"  container {list(pk.container)} m; {fill}; seed {pk.seed}")
    if scene.walls:
        lines.append("  walls: " + ", ".join(f"{w.name} ({w.kind})" for w in scene.walls))
    dt = f"dt {t.dt:g} s" if t.dt is not None else f"dt from stability x {t.safety_factor:g}"
    end = f"t_end {t.t_end:g} s" if t.t_end is not None else f"{t.steps} steps"
    stop = (f", stop when settled ({scene.stop.settle_tolerance:g} J for {scene.stop.settle_window:g} s)"
            if scene.stop.settle_tolerance is not None else "")
    lines.append(f"  time: {dt}, {end}{stop}; gravity {list(scene.loads.gravity)} m/s^2")
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    if args.schema:
        print(schema_markdown())
        return 0
    if args.scene is None:
        raise ValueError("give a SCENE.toml to check (or --schema)")
    print(summary(load_scene(args.scene, args.override or ())))
    return 0


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``perifem check``."""
    p = subparsers.add_parser(
        "check", help="validate a scene file (no work is done)",
        description="Validate a TOML scene file and print a summary of it; exit status 2 with one "
                    "message naming the key path on the first problem.")
    p.add_argument("scene", nargs="?", metavar="SCENE.toml", help="scene file")
    p.add_argument("-o", "--override", action="append", metavar="KEY.PATH=VALUE",
                   help="set a scene key before validation (as perifem run -o); repeatable")
    p.add_argument("--schema", action="store_true", help="print the reference of every key (Markdown) and exit")
    p.set_defaults(func=_check)
