# %% [markdown]
# # Verification of the peridynamic grains (PMB)
#
# A bond-based model fixes Poisson's ratio (1/3 in 2D plane stress, 1/4 in 3D) and honours one
# modulus: our micromodulus is built from Young's modulus E (perifem/pd/material.py). This study
# measures what the discrete model really does, on regular lattices:
#
# 1. the bulk E and nu under uniaxial stress (energy density of an interior node), for both
#    influence functions and several horizon-to-spacing ratios m = delta/h;
# 2. the whole-plate E (free surfaces soften it) as h -> 0 at fixed m: the error must fall;
# 3. the speed of a smooth pulse in a free strip against the bar speed sqrt(E/rho).
#
#     .venv/bin/python experiments/pd_verification.py
#
# writes `experiments/results/pd_verification/{verification.json,table.md,plate_convergence.png}`.


# %%
from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from perifem.pd.verification import interior_modulus, plate_modulus, strip_wave_speed  # noqa: E402

OUT = Path(__file__).parent / "results" / "pd_verification"
E, RHO = 1e9, 1e3


# %% [markdown]
# ## 1. Bulk modulus and Poisson's ratio


# %%
def bulk_rows() -> list[dict]:
    """Bulk E error and nu of an interior node per (dim, delta/h, influence function)."""
    rows = []
    for dim, m, influence in [(2, 3.0, "constant"), (2, 4.0, "constant"), (2, 4.0, "conical"),
                              (3, 3.0, "constant"), (3, 3.0, "conical")]:
        t = time.perf_counter()
        modulus, nu = interior_modulus(dim, m, E, RHO, influence)
        rows.append({"dim": dim, "m": m, "influence": influence, "E_error": modulus / E - 1,
                     "nu": nu, "nu_model": 1 / 3 if dim == 2 else 0.25, "seconds": time.perf_counter() - t})
    return rows


# %% [markdown]
# ## 2. Whole plates at fixed delta/h


# %%
def plate_rows() -> list[dict]:
    """Whole-plate E error per (dim, delta/h, nodes per side n)."""
    rows = []
    for dim, m, sizes in [(2, 4.0, (12, 24, 48, 96)), (3, 3.0, (6, 9, 12, 16))]:
        for n in sizes:
            rows.append({"dim": dim, "m": m, "n": n, "h": 1.0 / n, "E_error": plate_modulus(dim, n, m, E, RHO) / E - 1})
    return rows


# %% [markdown]
# ## 3. A wave in a free strip, and the outputs
#
# `strip_wave_speed` times a smooth pulse along a strip 8 horizons wide; then the JSON, the table
# and the plot of the plate errors against h.


# %%
def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    bulk, plates = bulk_rows(), plate_rows()
    speed, bar = strip_wave_speed(E, RHO)
    result = {"bulk": bulk, "plates": plates, "wave": {"speed": speed, "bar_speed": bar, "error": speed / bar - 1}}
    (OUT / "verification.json").write_text(json.dumps(result, indent=2))
    lines = ["| dim | delta/h | influence | bulk E error | nu (model) |", "|---|---|---|---|---|"]
    lines += [f"| {r['dim']} | {r['m']:g} | {r['influence']} | {r['E_error']:+.2%} | {r['nu']:.3f} ({r['nu_model']:.3f}) |"
              for r in bulk]
    lines += ["", "| dim | delta/h | n per side | whole-plate E error |", "|---|---|---|---|"]
    lines += [f"| {r['dim']} | {r['m']:g} | {r['n']} | {r['E_error']:+.2%} |" for r in plates]
    lines += ["", f"Wave in a strip 8 delta wide (pulse 40 delta): {speed:.2f} m/s against sqrt(E/rho) = "
              f"{bar:.2f} m/s, error {speed / bar - 1:+.2%}."]
    (OUT / "table.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    for dim in (2, 3):
        r = [p for p in plates if p["dim"] == dim]
        ax.loglog([p["h"] for p in r], [abs(p["E_error"]) for p in r], "o-", label=f"{dim}D, delta/h = {r[0]['m']:g}")
    ax.set_xlabel("h (plate side = 1)")
    ax.set_ylabel("|E_plate / E - 1|")
    ax.legend()
    fig.savefig(OUT / "plate_convergence.png", dpi=120, bbox_inches="tight")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
