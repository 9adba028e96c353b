# %% [markdown]
# # Is the modal time step stable, and how much margin does it keep?
#
# The modal step (`perifem.solver.modal_run.modal_time_step`) is the stable step of the contact
# springs on the effective mass of a contact node, with the modes' compliance weighted by
# 2 tan(h omega / 2) / (h omega) (the exact modal flow between the contact kicks). Two checks:
#
# * the bound's own model, a grain held by one node spring (the linearized step map of
#   `perifem.modal.ModalSystem`, 8 PD modes of a 1 mm disk): its spectral radius at the bound
#   and at 1.05 and 1.5 times it, for springs far softer than the modes to stiffer ones;
# * runs through `perifem run`'s engine with 8 modes at multiples of the bound (`time.force_dt`):
#   a grain resting on a floor under gravity (`resting_grain.toml`) and the undamped oblique
#   collision of two disks (`two_grain_collision.toml`), 4000 steps each: whether the energy stays
#   at its level (kinetic plus elastic, peak over the run against the run at the bound).
#
# The run's bound counts every node spring one contact can hold at once (as the rigid step), a
# worst case: the runs keep a margin above it.
#
#     OMP_NUM_THREADS=1 .venv/bin/python experiments/validation/modal_dt_stability.py
#
# writes `experiments/results/modal_run/dt_stability.{json,md}`.

# %%
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.mesh.ring_disk import ring_disk_mesh
from perifem.modal import ModalSystem, grain_modes
from perifem.modal.body import contact_inverse_mass, contact_step, spring_step_map
from perifem.pd.material import PMB
from perifem.scene.load import validate
from perifem.solver.modal_run import build_modal

VALIDATION = Path(__file__).resolve().parent
OUT = VALIDATION.parent / "results" / "modal_run"
FACTORS = (1.0, 2.0, 4.0, 8.0, 12.0, 16.0)
STEPS = 4000


def spring_rows() -> list[dict]:
    points, cells = ring_disk_mesh(1e-3, 4)
    modes = grain_modes(points, cells, PMB(E=1e9, rho=1e3, delta=3e-3 / 4, dim=2), "pd", k=8, use_cache=False)
    s = ModalSystem([modes], [0], np.zeros((1, 2)), np.zeros(1), dt=1e-9)
    rows = []
    for k_pair in (1e8, 1e9, 1e10):
        bound = contact_step(k_pair, lambda h: contact_inverse_mass(modes, s._bodies[0], h))
        radius = {f: max(np.abs(np.linalg.eigvals(spring_step_map(s, i, k_pair, f * bound))).max()
                         for i in range(s.n))
                  for f in (1.0, 1.05, 1.5)}
        rows.append({"k_pair": k_pair, "bound": bound, "h_omega_max": bound * modes.omega.max(),
                     "radius": {str(f): r for f, r in radius.items()}})
        print(rows[-1], flush=True)
    return rows


def scene(name: str, changes: dict, velocities: list | None = None):
    """A validation scene with 8-mode modal grains, dotted ``changes`` and the grains' velocities."""
    data = tomllib.loads((VALIDATION / f"{name}.toml").read_text())
    data["model"] = {"kind": "modal", "modes": 8}
    for i, g in enumerate(data["grains"]):
        g["model"] = "modal"
        if velocities is not None:
            g["velocity"] = velocities[i]
    data["output"] = {**data.get("output", {}), "xdmf": False, "png": False}
    data["time"].pop("dt", None)
    for key, value in changes.items():
        table, leaf = key.split(".")
        data.setdefault(table, {})[leaf] = value
    return validate(data, source=f"{name}.toml", base_dir=VALIDATION)


CASES = {"resting grain": ("resting_grain", {}, None),
         "undamped oblique collision": ("two_grain_collision", {"contact.restitution": 1.0, "contact.friction": 0.0},
                                        [[0.5, 0.3], [-0.5, -0.3]])}


def run_rows() -> list[dict]:
    rows = []
    for label, (name, changes, velocities) in CASES.items():
        bound = build_modal(scene(name, {**changes, "time.safety_factor": 1.0}, velocities), MPI.COMM_SELF).ts.limit
        reference = None
        for f in FACTORS:
            engine = build_modal(scene(name, {**changes, "time.dt": f * bound, "time.force_dt": True}, velocities),
                                 MPI.COMM_SELF).engine
            peak, finite = 0.0, True
            for step in range(STEPS):
                engine.step()
                if step % 50 == 0:
                    finite = engine.finite()
                    if not finite:
                        break
                    peak = max(peak, engine.kinetic_energy() + engine.elastic_energy())
            reference = peak if reference is None else reference
            rows.append({"case": label, "dt_over_bound": f, "bound": bound, "finite": finite, "peak_energy": peak,
                         "peak_over_bound_run": peak / reference})
            print(rows[-1], flush=True)
    return rows


# %%
def main() -> None:
    springs = spring_rows()
    runs = run_rows()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "dt_stability.json").write_text(json.dumps({"spring": springs, "runs": runs, "steps": STEPS}, indent=2))
    lines = ["One node spring (8 PD modes of a 1 mm disk): spectral radius of the step map.", "",
             "| k (N/m) | bound (s) | h omega_max at the bound | at 1 x | at 1.05 x | at 1.5 x |", "|---|---|---|---|---|---|"]
    for r in springs:
        rad = r["radius"]
        lines.append(f"| {r['k_pair']:.0e} | {r['bound']:.3g} | {r['h_omega_max']:.2f} | {rad['1.0']:.6f} | "
                     f"{rad['1.05']:.4f} | {rad['1.5']:.4f} |")
    lines += ["", f"Runs with 8 modes at multiples of the bound, {STEPS} steps: peak energy over the run at the bound.",
              "", "| case | dt / bound | finite | peak energy / at the bound |", "|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['case']} | {r['dt_over_bound']:g} | {r['finite']} | {r['peak_over_bound_run']:.3g} |")
    (OUT / "dt_stability.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
