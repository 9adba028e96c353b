"""``perifem demo``: the built-in default job, a small settling run.

Fifty hooked crosses (1 mm, peridynamic, h = 0.125 mm, horizon 3h) start on a jittered hexagonal
lattice with random orientations in a 20 mm x 30 mm box and fall under an accelerated gravity of
2000 m/s^2 (perigrain's trick to shorten settling) onto the floor, with friction 0.5. The contact
stiffness is set explicitly (Kn = 1e23 N/m^6, below PeriDEM's 18 K/(pi delta^5)) so that the
contact and peridynamic stable steps are alike. A few minutes on 2 cores (``make demo`` runs it
on 2 ranks): XDMF fields for ParaView, ``summary.json`` (heights, packing fraction, coordination,
entangled pairs, settled or not), ``energy.csv``, ``bulk.csv``, ``walls.csv`` and PNG snapshots
of the initial and final packing.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from mpi4py import MPI

DEMO_SCENE = {
    "description": "built-in demo: 50 hooked crosses settling in a box",
    "packing": {"dim": 2, "container": [0.0, 0.0, 0.02, 0.03], "seed": 1, "method": "lattice"},
    "model": {"kind": "peridynamic"},
    "materials": {"soft": {"rho": 1200.0, "E": 5.0e7}},
    "grains": [{"name": "cross", "family": "cross", "params": {"hook": 1.0}, "size": 1.0e-3,
                "mesh_size": 1.25e-4, "horizon_factor": 3.0, "material": "soft", "count": 50}],
    "walls": [{"kind": "box", "name": "box", "bounds": [0.0, 0.0, 0.02, 0.03]}],
    "loads": {"gravity": [0.0, -2000.0]},
    "time": {"steps": 50000},
    "contact": {"Kn": 1.0e23, "restitution": 0.5, "friction": 0.5},
    "stop": {"settle_tolerance": 1e-8, "settle_window": 1e-3},
    "output": {"every": 2000},
}


def run_demo(out: Path, steps: int | None = None, quiet: bool = False, comm: MPI.Comm = MPI.COMM_WORLD) -> dict:
    """Run the built-in scene (at most ``steps`` steps) and return its summary."""
    from perifem.scene.load import validate
    from perifem.solver.run import run_scene

    scene = validate(DEMO_SCENE, source="built-in demo scene")
    summary = run_scene(scene, out, quiet=quiet, max_steps=steps, comm=comm)
    if comm.rank == 0 and not quiet:
        print(f"demo: {summary['grains']} crosses, {summary['nodes']} nodes, {summary['steps']} steps in "
              f"{summary['seconds']:.0f} s on {comm.size} rank(s); height {summary['height_max_initial'] * 1e3:.2f} -> "
              f"{summary['height_max'] * 1e3:.2f} mm, settled: {summary['settled']}")
        print(f"demo: output in {out}/ (fields.xdmf for ParaView, summary.json, energy.csv, bulk.csv, walls.csv, "
              "initial.png, final.png)")
    return summary


def _main(args: argparse.Namespace) -> int:
    run_demo(Path(args.out), args.steps, args.quiet)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem demo``."""
    p = sub.add_parser("demo", help="run the built-in default job (50 crosses settling)",
                       description="Run the built-in settling scene of 50 peridynamic hooked crosses "
                       "and write XDMF, energy/wall histories, summary.json and PNG snapshots.")
    p.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    p.add_argument("--steps", type=int, help="stop after this many steps (default: the scene's 50000)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_main)
