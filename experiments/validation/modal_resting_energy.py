# %% [markdown]
# # Strain energy of resting grains: modal grains against full PD, error against k
#
# Soft disks (R = 1 mm, h = R/5, E = 1e7 Pa, rho = 1200 kg/m^3, g = 1000 m/s^2: static strains
# rho g R / E ~ 1e-4) resting on a floor: one disk under its own weight, and a vertical stack of
# three (the bottom one carries its neighbours' weight; side walls 2 Rc clear of the disks would
# catch a toppling column). The single disk runs as full PD (`[model] kind = "peridynamic"`),
# both scenes as modal grains (`kind = "modal"`, k = 2, 4, 8, 16, 32 modes of the linearized PD
# operator and of P1 elasticity). Contact damping for restitution 0.3 (PD: on the grain centres,
# modal: node pairs), friction 0.5; the PD bonds are undamped, the modes have damping ratio 0.3
# (undamped, the modal stack was still bouncing after 3 ms; the static state does not depend on
# it). The measure is the grains' strain energy only (PD: the bond energy; modal:
# sum w^2 q^2 / 2; neither holds the contact springs) in the second half of the run (10 ms PD,
# 6 ms modal). The PD grain keeps ringing (it bounces on its own contact compliance, which the
# grain-centre dashpots damp over ~10 ms), so the static energy is estimated as the squared
# time mean of sqrt(U), unbiased by a vibration about the static state (`settled_mean`); the
# plain time mean is given beside it.
#
# The stack is not run as full PD: there its three undamped grains keep bouncing with ~50 times
# the single disk's strain energy (the grain-centre dashpots hardly damp it), the column buckles
# from ~3 ms and the run blows up at 9.8 ms (runaway positions, the energy growing from 2e-4 to
# 5 J/m). Its modal grains are compared with the static energy of all their modes instead.
#
# Beside each modal run: the static energy of its retained modes under its last contact forces
# (`ModalSystem.static_energy`: what the settled grain must hold) and that of all the mesh's
# modes under the same forces (the full linearized grain: the gap to the retained modes is the
# static compliance they miss, the residual flexibility).
#
#     OMP_NUM_THREADS=1 .venv/bin/python experiments/validation/modal_resting_energy.py
#
# writes `experiments/results/modal_run/resting_energy.{json,md,png}`.

# %%
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from perifem.contact.law import damping_mode
from perifem.scene.load import validate
from perifem.solver.calibration import contact_laws
from perifem.solver.modal_run import build_modal, reference_modes
from perifem.solver.model import build_model
from perifem.solver.model_choice import choose_models

OUT = Path(__file__).resolve().parents[1] / "results" / "modal_run"
R, H, E, RHO, G = 1.0e-3, 2.0e-4, 1.0e7, 1200.0, 1000.0
RC = 0.95 * H  # the default contact radius (contact_radius_factor 0.95 of the mesh size)
KS = (2, 4, 8, 16, 32)
#: the contact damping of each model, as in the stiff-crosses scene: PD grains on grain-centre
#: velocities (node dashpots leave a PD grain bouncing on its own compliance at the contact, whose
#: nodes hardly move), modal grains on node pairs calibrated on rigid pairs
CONTACT_DAMPING = {"peridynamic": {"damping": "centre", "zeta_from": "formula"},
                   "modal": {"damping": "node", "zeta_from": "calibrated"}}


def scene(kind: str, disks: int, work: Path, modes: int = 0, method: str = "pd", t_end: float = 1e-2,
          modal_damping: float = 0.0):
    """The validated scene: ``disks`` disks stacked on the floor (lowest node Rc above it, gaps Rc)."""
    work.mkdir(parents=True, exist_ok=True)
    ys = R + RC + np.arange(disks) * (2.0 * R + RC)
    np.savetxt(work / "stack.csv", np.column_stack([np.zeros(disks), ys, np.zeros(disks)]), delimiter=",",
               header="x,y,theta", comments="")
    side = R + 2.0 * RC
    data = {
        "packing": {"dim": 2, "container": [-side, 0.0, side, ys[-1] + 2.0 * R]},
        "model": {"kind": kind, **({"modes": modes, "mode_method": method, "modal_damping": modal_damping}
                                   if kind == "modal" else {})},
        "materials": {"soft": {"rho": RHO, "E": E}},
        "grains": [{"name": "disk", "family": "circle", "size": R, "mesh_size": H, "material": "soft",
                    "placement": "stack.csv"}],
        "walls": [{"kind": "plane", "name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0]},
                  {"kind": "plane", "name": "left", "point": [-side, 0.0], "normal": [1.0, 0.0]},
                  {"kind": "plane", "name": "right", "point": [side, 0.0], "normal": [-1.0, 0.0]}],
        "loads": {"gravity": [0.0, -G]},
        "time": {"t_end": t_end},
        "contact": {"restitution": 0.3, "friction": 0.5, **CONTACT_DAMPING[kind]},
        "output": {"every": 1000000, "xdmf": False, "png": False},
    }
    return validate(data, source=f"{kind}{modes}{method}.toml", base_dir=work)


def strain_energy_history(sc, samples: int = 2000) -> dict:
    """Step ``sc`` to its end time; the grains' strain energy (J per m of thickness) and largest
    rigid-body kinetic energy at ``samples`` instants, the step and the CPU time (s)."""
    cpu = time.process_time()
    comm = MPI.COMM_SELF
    choice = choose_models(sc)
    if choice.all_modal:
        model = build_modal(sc, comm)
        engine = model.engine

        def strain() -> float:
            return engine.bodies.modal_energy()[1]
    else:
        model = build_model(sc, comm, lambda s, system: contact_laws(s, system, comm, choice.kinds, damping_mode(s),
                                                                       lambda line: None))
        engine = model.engine
        strain = engine.elastic_energy  # the bonds only
    dt = model.ts.dt
    n = int(math.ceil(sc.time.t_end / dt))
    every = max(1, n // samples)
    rows = []
    for k in range(1, n + 1):
        engine.step()
        if k % every == 0:
            rows.append((engine.time, strain(), engine.max_grain_rigid_energy()))
    xc, _ = engine.grain_centres()
    t, u, ke = np.array(rows).T
    out = {"t": t, "strain": u, "rigid_ke": ke, "dt": dt, "steps": n, "cpu_seconds": time.process_time() - cpu,
           "centres_final": np.asarray(xc).tolist()}
    if choice.all_modal:  # the static energy of the retained and of (almost) all modes under the last contact load
        f = engine.forces.nodal
        out["static_retained"] = float(engine.bodies.static_energy(f).sum())
        out["static_all_modes"] = float(engine.bodies.static_energy(f, all_modes(sc, model.system)).sum())
    return out


def all_modes(sc, system) -> list:
    """Every elastic mode the grain's mesh gives but the highest (``reference_modes``' bound)."""
    n = max(len(ref.points) for ref in system.references)
    most = n * sc.packing.dim - 3 - 1
    return reference_modes(dataclasses.replace(sc, model=dataclasses.replace(sc.model, modes=most)), system)


def settled_mean(h: dict) -> dict:
    """The static strain energy estimated over the second half of the run (J per m of thickness).

    ``energy``: (mean of sqrt(U))^2. A grain ringing in one mode about its static state has
    U = (k/2)(d + A(t) cos wt)^2, whose time mean is (k/2)(d^2 + A^2/2) (biased up by the
    vibration) while the mean of sqrt(U) is sqrt(k/2) d (unbiased while A < d). ``energy_mean``:
    the plain time mean; ``energy_std``: U's standard deviation over the window; the two
    quarters of the window tell whether the estimate still drifts.
    """
    tail = h["t"] >= 0.5 * h["t"][-1]
    u = h["strain"][tail]
    q = max(1, len(u) // 4)
    static = {"energy": float(np.sqrt(u).mean() ** 2), "energy_mean": float(u.mean()), "energy_std": float(u.std()),
              "energy_first_quarter": float(np.sqrt(u[:q]).mean() ** 2),
              "energy_last_quarter": float(np.sqrt(u[-q:]).mean() ** 2)}
    return {**static, "rigid_ke_tail_max": float(h["rigid_ke"][tail].max()), "dt": h["dt"], "steps": h["steps"],
            "cpu_seconds": h["cpu_seconds"], "centres_final": h["centres_final"],
            **{k: h[k] for k in ("static_retained", "static_all_modes") if k in h}}


# %% [markdown]
# ## Order of magnitude
#
# A disk of weight W = rho g pi R^2 (per m of thickness) on a point support: stresses ~ rho g R,
# strains ~ rho g R / E = 1.2e-4, strain energy ~ pi R^2 (rho g R)^2 / (2E) = 2.3e-7 J/m, times an
# O(1) factor that grows like ln(R/a) with the width a of the contact (the 2D point-load
# singularity: the energy W^2/(pi E) ln(R/a) of a line load). The bottom disk of the stack carries
# 3W below it and 2W above: ~13 times the single disk's energy when the energy goes as the
# square of the loads (1 + (1 + 4) + (4 + 9) = 19 single-disk units for the whole stack, against
# 1 for one disk, if each contact counts as a point load on each disk it touches).


# %%
def main() -> None:
    p = argparse.ArgumentParser(description="strain energy of resting disks: modal grains against full PD")
    p.add_argument("--t-end", type=float, default=1e-2, help="simulated time of the PD runs (s)")
    p.add_argument("--t-end-modal", type=float, default=6e-3, help="simulated time of the modal runs (s)")
    p.add_argument("--ks", type=int, nargs="+", default=list(KS))
    p.add_argument("--modal-damping", type=float, default=0.3,
                   help="model.modal_damping of the modal runs (the static state does not depend on it)")
    p.add_argument("--methods", nargs="+", default=["pd", "p1"])
    p.add_argument("--disks", type=int, nargs="+", default=[1, 3])
    p.add_argument("--pd-disks", type=int, nargs="*", default=[1],
                   help="the scenes also run as full PD (the 3-disk PD column topples and blows up, see above)")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    weight = RHO * G * math.pi * R**2
    scale = math.pi * R**2 * (RHO * G * R) ** 2 / (2.0 * E)
    result = {"scene": {"R": R, "h": H, "E": E, "rho": RHO, "g": G, "Rc": RC, "t_end": args.t_end,
                        "t_end_modal": args.t_end_modal, "modal_damping": args.modal_damping,
                        "estimator": "(time mean of sqrt(U))^2 over the second half of the run"},
              "estimate": {"strain": RHO * G * R / E, "energy_scale": scale,
                           "line_load_energy": weight**2 / (math.pi * E)},
              "cases": {}}
    histories = {}
    with tempfile.TemporaryDirectory() as tmp:
        for disks in args.disks:
            case = {"peridynamic": None, "modal": []}
            if disks in args.pd_disks:
                h = strain_energy_history(scene("peridynamic", disks, Path(tmp) / f"pd{disks}", t_end=args.t_end))
                case["peridynamic"] = settled_mean(h)
                histories[(disks, "pd", 0)] = h
                print(disks, "pd", case["peridynamic"]["energy"], f"{h['cpu_seconds']:.0f} s CPU", flush=True)
            for method in args.methods:
                for k in args.ks:
                    h = strain_energy_history(scene("modal", disks, Path(tmp) / f"m{disks}{method}{k}", k, method,
                                                    args.t_end_modal, args.modal_damping))
                    r = {"method": method, "k": k, **settled_mean(h)}
                    pd = case["peridynamic"]
                    r["error"] = None if pd is None else r["energy"] / pd["energy"] - 1.0
                    case["modal"].append(r)
                    histories[(disks, method, k)] = h
                    print(disks, method, k, r["energy"], r["error"], r["static_all_modes"],
                          f"{h['cpu_seconds']:.0f} s CPU", flush=True)
            result["cases"][str(disks)] = case
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "resting_energy.json").write_text(json.dumps(result, indent=2))
    write_md(result, args.out / "resting_energy.md")
    plot(result, histories, args.out / "resting_energy.png")


def write_md(result: dict, path: Path) -> None:
    """The table: energies (J/m) and relative errors against full PD, per scene, method and k."""
    est = result["estimate"]
    sc = result["scene"]
    lines = [f"Strain energy of resting disks (R = {R * 1e3:g} mm, h = R/5, E = {E:g} Pa, rho = {RHO:g}, "
             f"g = {G:g} m/s^2), static estimate (mean sqrt U)^2 over the second half of t = {sc['t_end'] * 1e3:g} ms "
             f"(PD), {sc['t_end_modal'] * 1e3:g} ms (modal). Order of magnitude: strain {est['strain']:.2g}, "
             f"energy scale pi R^2 (rho g R)^2/(2E) = {est['energy_scale']:.3g} J/m, line load W^2/(pi E) = "
             f"{est['line_load_energy']:.3g} J/m.", ""]
    head = ["method", "k", "energy (J/m)", "time mean (J/m)", "std over window", "energy / PD - 1",
            "static, retained modes (J/m)", "static, all modes (J/m)", "dt (ns)", "CPU (s)"]
    for disks, case in result["cases"].items():
        pd = case["peridynamic"]
        if pd is None:
            lines += [f"{disks} disk(s): no full PD run", ""]
        else:
            lines += [f"{disks} disk(s): full PD {pd['energy']:.4g} J/m (std over the window {pd['energy_std']:.2g}, "
                      f"time mean {pd['energy_mean']:.4g}, first/last quarter of the window "
                      f"{pd['energy_first_quarter']:.4g}/{pd['energy_last_quarter']:.4g}, "
                      f"dt {pd['dt'] * 1e9:.0f} ns, {pd['cpu_seconds']:.0f} s CPU)", ""]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in case["modal"]:
            cells = [r["method"], r["k"], f"{r['energy']:.4g}", f"{r['energy_mean']:.4g}", f"{r['energy_std']:.2g}",
                     "-" if r["error"] is None else f"{r['error']:+.3f}", f"{r['static_retained']:.4g}",
                     f"{r['static_all_modes']:.4g}",
                     f"{r['dt'] * 1e9:.0f}", f"{r['cpu_seconds']:.0f}"]
            lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        lines.append("")
    path.write_text("\n".join(lines))
    print("\n".join(lines))


def plot(result: dict, histories: dict, path: Path) -> None:
    """Left: the strain energy histories of PD and the modal runs (pd modes); right: error against k."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for (disks, method, k), h in histories.items():
        if method == "pd" and (k == 0 or k in (4, 32)):
            label = f"{disks} disk(s), " + ("full PD" if k == 0 else f"k = {k}")
            a.plot(h["t"] * 1e3, h["strain"], lw=0.8, label=label)
    a.set_xlabel("t (ms)")
    a.set_ylabel("strain energy (J/m)")
    a.set_yscale("log")
    a.legend(fontsize=7)
    for disks, case in result["cases"].items():
        for method, marker in (("pd", "o"), ("p1", "s")):
            rs = [r for r in case["modal"] if r["method"] == method]
            b.plot([r["k"] for r in rs], [r["energy"] / r["static_all_modes"] for r in rs], marker + "-",
                   label=f"{disks} disk(s), {method} modes")
        if case["peridynamic"] is not None:
            rs = [r for r in case["modal"] if r["method"] == "pd"]
            b.plot([r["k"] for r in rs], [r["energy"] / case["peridynamic"]["energy"] for r in rs], "k^:",
                   label=f"{disks} disk(s), pd modes / full PD run")
    b.axhline(1.0, color="k", lw=0.8)
    b.set_xscale("log", base=2)
    b.set_yscale("log")
    b.set_xlabel("modes k")
    b.set_ylabel("modal strain energy / static energy of all modes")
    b.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
