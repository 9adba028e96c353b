"""Command line interface: ``perifem COMMAND --help``.

Each subpackage that offers commands has a ``cli`` module with ``add_commands(subparsers)``;
this module only collects them, so that the package data flow stays one-way.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

COMMAND_MODULES = (
    "perifem.shapes.cli",
    "perifem.mesh.cli",
    "perifem.scene.cli",
    "perifem.peridem.cli",
    "perifem.accessibility.cli",
    "perifem.solver.run",
    "perifem.demo",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="perifem",
        description="Granular entanglement: accessibility metrics of non-convex grains and "
        "PeriDEM bulk simulation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``perifem`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as err:
        print(f"perifem {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
