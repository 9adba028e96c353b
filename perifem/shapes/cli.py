"""``perifem shapes``: list the shape families and their parameters."""
from __future__ import annotations

import argparse
import json
import math

from perifem.shapes.registry import families


def _show(args: argparse.Namespace) -> int:
    fams = families(args.dim)
    if args.json:
        print(json.dumps([{
            "family": f.name, "dim": f.dim, "doc": f.doc,
            "params": [{"name": p.name, "default": p.default, "range": p.bounds_text(), "doc": p.doc}
                       for p in f.params]} for f in fams], indent=2))
        return 0
    for f in fams:
        print(f"{f.name} ({f.dim}D): {f.doc}")
        for p in f.params:
            default = f"{p.default:g}" + (f" ({math.degrees(p.default):g} deg)" if p.kind == "angle" else "")
            print(f"    {p.name:<12} default {default:<22} range {p.bounds_text():<22} {p.doc}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem shapes``."""
    p = sub.add_parser("shapes", help="list shape families and their parameters",
                       description="List the registered grain-shape families with parameter "
                       "defaults, valid ranges and units (angles in rad; --set accepts a deg suffix).")
    p.add_argument("--dim", type=int, choices=(2, 3), help="only families of this dimension")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_show)
