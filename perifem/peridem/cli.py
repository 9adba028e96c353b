"""``perifem import-peridem INPUT.yaml --out SCENE.toml``: convert a PeriDEM 2D or 3D scene."""
from __future__ import annotations

import argparse
import sys
import warnings

from perifem.peridem.convert import import_peridem
from perifem.peridem.yaml_input import IgnoredKeysWarning


def _import(args: argparse.Namespace) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IgnoredKeysWarning)
        conv = import_peridem(args.input, args.out, regenerate_meshes=args.regenerate_meshes)
    for w in caught:
        if issubclass(w.category, IgnoredKeysWarning):
            print(f"warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if not args.quiet:
        print(f"{conv.out}: {conv.summary()}; dt = {conv.deck.dt!r} s (PeriDEM's), {conv.deck.time_steps} steps")
    return 0


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``perifem import-peridem``."""
    p = subparsers.add_parser(
        "import-peridem", help="convert a PeriDEM 2D or 3D scene (YAML, .msh, CSV) into a scene file",
        description="Convert PeriDEM's input_0.yaml with its meshes and particle placement into a perifem "
                    "TOML scene (placement CSVs are written next to it) and validate it. A physics key "
                    "that cannot be mapped is an error naming its path; keys without physical meaning "
                    "here are listed in one warning.")
    p.add_argument("input", metavar="INPUT.yaml", help="PeriDEM input deck")
    p.add_argument("--out", required=True, metavar="SCENE.toml", help="scene file to write")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.add_argument("--regenerate-meshes", action="store_true",
                   help="mesh each zone's .geo again with Gmsh instead of reading its .msh")
    p.set_defaults(func=_import)
