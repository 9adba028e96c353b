"""``perifem demo``: the built-in default job, both halves of perifem on one grain shape.

1. **Accessibility** of the demo's grain, a hooked cross (hook 1, arm 1, width 0.25): a certified
   bracket on the inaccessibility I (branch and bound over rotation intervals, exact polygon
   geometry, width 1e-3), beside the per-rotation value at 72 sampled rotations (an upper
   estimate of I) with its angular coverage, computed on rank 0.
2. **A settling pile** of those grains: 30 rigid 1 mm crosses start on a jittered hexagonal
   lattice with random orientations in a 16 mm x 20 mm box and fall under an accelerated gravity
   of 1000 m/s^2 onto the floor (friction 0.5, restitution 0.5) until every grain's rigid-body
   kinetic energy stays below 1e-9 J/m for 1 ms (``settled: true``), at most 0.15 s.

``make demo`` runs it in one process (``mpirun -n 2 perifem demo`` works too) and writes
``results/demo/``: ``accessibility.json``, ``fields.xdmf`` for ParaView, ``summary.json``
(heights, packing fraction, coordination, hull-overlap pairs, settled or not), ``energy.csv``,
``walls.csv``, ``final_cross.csv`` and PNG snapshots of the initial and final packing.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from mpi4py import MPI

#: The demo grain: family and parameters (nominal units, unit arm).
DEMO_GRAIN = {"family": "cross", "params": {"hook": 1.0}}
#: Requested width of the certified bracket on I (absolute).
DEMO_WIDTH = 1e-3

DEMO_SCENE = {
    "description": "built-in demo: 30 rigid hooked crosses settling in a box",
    "packing": {"dim": 2, "container": [0.0, 0.0, 0.016, 0.02], "seed": 1, "method": "lattice"},
    "model": {"kind": "rigid"},
    "materials": {"stiff": {"rho": 1200.0, "K": 2.0e9}},
    "grains": [{"name": "cross", "family": DEMO_GRAIN["family"], "params": DEMO_GRAIN["params"], "size": 1.0e-3,
                "mesh_size": 2.0e-4, "material": "stiff", "count": 30}],
    "walls": [{"kind": "box", "name": "box", "bounds": [0.0, 0.0, 0.016, 0.02]}],
    "loads": {"gravity": [0.0, -1000.0]},
    "time": {"t_end": 0.15},
    "contact": {"Kn": 1.0e22, "restitution": 0.5, "friction": 0.5},
    "stop": {"settle_tolerance": 1e-9, "settle_window": 1e-3},
    "output": {"every": 2000},
}


def demo_accessibility(width: float = DEMO_WIDTH) -> dict:
    """Certified bracket on the inaccessibility of the demo grain, and its sampled value.

    Parameters
    ----------
    width : float
        Requested width of the certified bracket on I (absolute).

    Returns
    -------
    dict
        ``certified`` (the JSON record of the certified method: ``bracket``, ``estimate``, ``work``,
        ``inaccessibility_bracket``, ...) and ``sampled`` (the per-rotation method at 72 rotations
        with the critical angles: an upper estimate of I, and the angular coverage).
    """
    from perifem.accessibility.certified import accessibility_certified_family, certified_json
    from perifem.accessibility.exact import accessibility_family
    from perifem.shapes import get_family

    params = get_family(DEMO_GRAIN["family"]).resolve(DEMO_GRAIN["params"])
    certified = accessibility_certified_family(DEMO_GRAIN["family"], params, width=width)
    sampled = accessibility_family(DEMO_GRAIN["family"], params)
    return {"grain": {"family": DEMO_GRAIN["family"], "params": params}, "width": width,
            "certified": certified_json(certified), "sampled": json.loads(sampled.to_json())}


def run_demo(out: Path, steps: int | None = None, quiet: bool = False, accessibility: bool = True,
             comm: MPI.Comm = MPI.COMM_WORLD) -> dict:
    """Run the demo: the grain's accessibility (rank 0), then the settling scene.

    Parameters
    ----------
    out : Path
        Output folder.
    steps : int, optional
        Stop the settling run after this many steps.
    quiet : bool
        No progress output.
    accessibility : bool
        Compute the accessibility half (``accessibility.json``) before the settling run.
    comm : MPI.Comm
        Communicator of the settling run.

    Returns
    -------
    dict
        The settling run's summary, with the accessibility record under ``"accessibility"``
        when it was computed.
    """
    from perifem.scene.load import validate
    from perifem.solver.run import run_scene

    out = Path(out)
    acc = None
    if accessibility:
        if comm.rank == 0:
            acc = demo_accessibility()
            out.mkdir(parents=True, exist_ok=True)
            (out / "accessibility.json").write_text(json.dumps(acc, indent=2) + "\n")
            if not quiet:
                ce, sa = acc["certified"], acc["sampled"]
                lo, hi = ce["inaccessibility_bracket"]
                print(f"demo: accessibility of the cross (hook 1): I in [{lo:.4f}, {hi:.4f}] certified "
                      f"(width {hi - lo:.1e}, {ce['seconds']:.1f} s); A = {sa['accessibility']:.4f}, angular "
                      f"coverage {sa['angular_coverage']:.4f} at {sa['rotations']} sampled rotations", flush=True)
        acc = comm.bcast(acc, root=0)
    scene = validate(DEMO_SCENE, source="built-in demo scene")
    summary = run_scene(scene, out, quiet=quiet, max_steps=steps, comm=comm)
    if acc is not None:
        summary["accessibility"] = acc
    if comm.rank == 0 and not quiet:
        print(f"demo: {summary['grains']} crosses, {summary['nodes']} nodes, {summary['steps']} steps in "
              f"{summary['seconds']:.0f} s on {comm.size} rank(s); height {summary['height_max_initial'] * 1e3:.2f} -> "
              f"{summary['height_max'] * 1e3:.2f} mm, packing fraction {summary['packing_fraction_initial']:.2f} -> "
              f"{summary['packing_fraction']:.2f}, {summary['hull_overlap_pairs']} hull-overlap pairs")
        print(f"demo: open {out}/fields.xdmf in ParaView (colour by 'grain', filter 'Warp By Vector' on "
              f"'displacement'), {out}/final.png, {out}/summary.json, {out}/accessibility.json")
        print(f"settled: {str(summary['settled']).lower()}")
    return summary


def _main(args: argparse.Namespace) -> int:
    run_demo(Path(args.out), args.steps, args.quiet)
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``perifem demo``."""
    p = sub.add_parser("demo", help="run the built-in default job (a grain's accessibility, then 30 crosses settling)",
                       description="Compute the accessibility of a hooked cross (exact, and a certified bracket), "
                       "then settle 30 rigid crosses in a box and write XDMF, energy/wall histories, summary.json "
                       "and PNG snapshots.")
    p.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    p.add_argument("--steps", type=int, help="stop the settling run after this many steps (default: until settled)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_main)
