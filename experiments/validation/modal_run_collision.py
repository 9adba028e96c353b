# %% [markdown]
# # Undamped two-disk collision through `perifem run`: modal grains against full PD and rigid
#
# The validation scene `pd_two_disks.toml` (two PMB disks, R = 1 mm, h = 0.2 mm, horizon 4 h,
# K = 2 GPa, Kn from the materials, restitution 1: no dashpot, no friction, 1 m/s head on) run
# with `[model] kind = "peridynamic"`, `"rigid"` and `"modal"` with k = 0, 4, 8, 16, 32 modes of
# the linearized PD operator (`model.mode_method = "pd"`) and of P1 elasticity, each at its own
# step, all to the simulated time of the PD run. Reported: restitution
# e = v_after / v_before of the centres, the fraction of the initial kinetic energy left in
# vibration (modal and PD: total kinetic + elastic minus rigid-body kinetic energy), the
# momentum and energy errors, dt and steps. Wall times are not compared (loaded machine).
#
#     OMP_NUM_THREADS=1 .venv/bin/python experiments/validation/modal_run_collision.py
#
# writes `experiments/results/modal_run/collision.{json,md}`.

# %%
from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.scene.load import load_scene
from perifem.solver.run import run_scene

VALIDATION = Path(__file__).resolve().parent
OUT = VALIDATION.parent / "results" / "modal_run"
KS = (0, 4, 8, 16, 32)


def restitution(s: dict) -> float:
    """Of the symmetric head-on collision: relative centre speed after over before (1 m/s)."""
    v = np.array(s["grain_velocity_final"])
    return float(v[1, 0] - v[0, 0])


def row(name: str, k, s: dict) -> dict:
    e0 = s["kinetic_energy_initial"]
    rigid_ke = e0 * restitution(s) ** 2  # the two centres' kinetic energy after (equal masses, no spin)
    total = s["kinetic_energy_final"] + s["elastic_energy_final"]
    return {"model": name, "k": k, "e": restitution(s), "vibration_fraction": (total - rigid_ke) / e0,
            "energy_error": total / e0 - 1.0, "momentum_final": s["momentum_final"], "dt": s["dt"],
            "steps": s["steps"], "penetration_ok": s["penetration_ok"]}


# %%
def main() -> None:
    base = load_scene(VALIDATION / "pd_two_disks.toml")
    base = dataclasses.replace(base, output=dataclasses.replace(base.output, xdmf=False, png=False))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        pd = run_scene(base, Path(tmp) / "pd", quiet=True, comm=MPI.COMM_SELF)
        rows.append(row("pd", None, pd))
        t_end = pd["simulated_time"]
        timed = dataclasses.replace(base.time, steps=None, t_end=t_end)
        for kind, k, method in [("rigid", None, "pd")] + [("modal", k, m) for m in ("pd", "p1") for k in KS]:
            model = dataclasses.replace(base.model, kind=kind, modes=k, mode_method=method)
            grains = tuple(dataclasses.replace(g, model=kind) for g in base.grains)
            s = run_scene(dataclasses.replace(base, model=model, grains=grains, time=timed),
                          Path(tmp) / f"{kind}{k}{method}", quiet=True, comm=MPI.COMM_SELF)
            rows.append(row(kind if kind == "rigid" else f"modal-{method}", k, s))
            print(rows[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "collision.json").write_text(json.dumps({"scene": "pd_two_disks.toml", "t_end": t_end, "rows": rows},
                                                   indent=2))
    lines = [f"Undamped head-on collision of two PMB disks (pd_two_disks.toml), all runs to t = {t_end:.4g} s.", "",
             "| model | k | e | e - e_pd | vibration / E0 | energy error | dt (ns) | steps |", "|---|---|---|---|---|---|---|---|"]
    e_pd = rows[0]["e"]
    for r in rows:
        lines.append(f"| {r['model']} | {'' if r['k'] is None else r['k']} | {r['e']:.4f} | {r['e'] - e_pd:+.4f} | "
                     f"{r['vibration_fraction']:.4f} | {r['energy_error']:+.1e} | {r['dt'] * 1e9:.2f} | {r['steps']} |")
    (OUT / "collision.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
