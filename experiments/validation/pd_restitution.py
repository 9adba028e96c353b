# %% [markdown]
# # Restitution of colliding peridynamic disks against the contact damping ratio
#
# The contact input is a restitution e; the dashpots need a damping ratio zeta. For rigid grains
# `perifem.contact.calibrate` inverts e(zeta) numerically (tests/test_rigid_run.py: e = 0.5005 for
# a 0.5 target). For peridynamic grains the measured e(zeta) of the two-disk collision of
# `pd_two_disks.toml` (1 m/s, no friction) is scanned here for both damping modes: dashpots on
# node velocities ("node") and on grain-centre velocities ("centre", PeriDEM's choice), with the
# normal pair force clipped at zero, at the materials-derived contact stiffness
# (Kn = 18 K/(pi delta^5) = 3.5e25) and at a softer Kn = 1e22. e is sqrt(rigid-body kinetic energy
# of one disk after / before), so that the vibration left in the disks does not count as rebound.
#
#     .venv/bin/python experiments/validation/pd_restitution.py
#
# writes `experiments/results/pd_restitution/{scan.json,scan.md}`.


# %%
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene

HERE = Path(__file__).parent
OUT = HERE.parent / "results" / "pd_restitution"
ZETAS = (0.1, 0.2, 0.36, 0.6, 1.0, 2.0)
SOFT_KN = 1e22


# %% [markdown]
# ## One collision per damping ratio
#
# A linear spring-dashpot's restitution (Tsuji's) is the reference; each run forces the damping
# ratio (`zeta_of`) instead of calibrating it.


# %%
def tsuji(zeta: float) -> float:
    """Restitution of a linear spring-dashpot (0 when overdamped)."""
    return math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta)) if zeta < 1 else 0.0


def restitution(mode: str, zeta: float, work: Path, kn: float | None = None) -> float:
    """e of the two-disk collision with dashpots ``mode`` at damping ratio ``zeta``; the contact
    stiffness is the scene's (from the materials) or ``kn`` (N/m^7)."""
    base = load_scene(HERE / "pd_two_disks.toml")
    contact = dataclasses.replace(base.contact, damping=mode, restitution=0.5)
    if kn is not None:
        contact = dataclasses.replace(contact, Kn=kn, kn_from=None)
    scene = dataclasses.replace(base, contact=contact, time=dataclasses.replace(base.time, steps=6000))
    s = run_scene(scene, work / f"{mode}_{zeta:g}_{kn}", quiet=True, comm=MPI.COMM_SELF, zeta_of=lambda e: zeta)
    return math.sqrt(s["max_grain_rigid_energy_final"] / (0.5 * s["kinetic_energy_initial"]))


# %% [markdown]
# ## The scan


# %%
def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    work = OUT / "runs"
    rows = [{"zeta": z, "tsuji": tsuji(z), **{m: restitution(m, z, work) for m in ("node", "centre")},
             **{f"{m}_soft": restitution(m, z, work, SOFT_KN) for m in ("node", "centre")}} for z in ZETAS]
    (OUT / "scan.json").write_text(json.dumps(rows, indent=2))
    lines = ["| zeta | e Tsuji | node, Kn stiff | centre, Kn stiff | node, Kn 1e22 | centre, Kn 1e22 |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['zeta']:g} | {r['tsuji']:.3f} | {r['node']:.3f} | {r['centre']:.3f} | {r['node_soft']:.3f} | "
              f"{r['centre_soft']:.3f} |" for r in rows]
    (OUT / "scan.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()


# %% [markdown]
# ## What the data say
#
# At the stiff Kn the node contact chatters (the one touching node pair bounces on and off
# some 30 times during the impact), so no dashpot acting on contacting nodes dissipates much; at
# Kn = 1e22 the contact is sustained and the centre dashpots give a monotone e(zeta) close to a
# linear oscillator's, which a calibration can invert.
