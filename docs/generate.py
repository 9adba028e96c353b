"""The generated parts of the documentation, and a check that they are current.

Three kinds of text in ``docs/`` are written by this script, never by hand:

* tables of measured numbers, between the markers ``<!-- generated:NAME -->`` and
  ``<!-- /generated:NAME -->`` in any page, each rendered from a committed results JSON under
  ``experiments/results/`` or ``experiments/bench/results/`` (``BLOCKS`` names the source);
* the scene-file reference, rendered from the schema (:func:`perifem.scene.schema_markdown`),
  in the block ``scene_reference``;
* one page per literate experiment script (``experiments/*.py``,
  ``experiments/validation/*.py``, jupytext percent format) under ``docs/experiments/``: its
  ``# %% [markdown]`` cells become prose, its ``# %%`` cells code blocks.

Usage, from the repository root::

    .venv/bin/python docs/generate.py           # rewrite what is stale
    .venv/bin/python docs/generate.py --check   # exit status 1, naming each stale page
"""
from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RESULTS = ROOT / "experiments" / "results"
BENCH = ROOT / "experiments" / "bench" / "results"
EXPERIMENT_PAGES = DOCS / "experiments"
SCRIPTS = sorted((ROOT / "experiments").glob("*.py")) + sorted((ROOT / "experiments" / "validation").glob("*.py"))
MARKER = re.compile(r"(<!-- generated:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /generated:(?P=name) -->)", re.S)


def _load(path: Path):
    return json.loads(path.read_text())


def _table(head: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def _br(pair, fmt: str = ".4f") -> str:
    return f"[{pair[0]:{fmt}}, {pair[1]:{fmt}}]"


def _pm(mean: float, std: float, fmt: str = ".2f", scale: float = 1.0) -> str:
    return f"{mean * scale:{fmt}} ± {std * scale:{fmt}}"


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.0f}°"


# -- tables from experiments/results --------------------------------------------------------------

def mesh_convergence() -> str:
    data = _load(RESULTS / "mesh_convergence" / "convergence.json")
    rows = []
    for case, d in data.items():
        orders = [""] + [f"{o:.2f}" if math.isfinite(o) else "-" for o in d["orders"]]
        rows += [[case, r["h"], r["nodes"], f"{r['relative_error']:.2e}", o] for r, o in zip(d["rows"], orders)]
    return _table(["case", "h", "nodes", "relative error", "order"], rows)


def accessibility_2d_table2() -> str:
    data = _load(RESULTS / "accessibility_2d" / "summary.json")
    return _table(["hook", "I certified [bracket]", "I, replica of the paper's Algorithm 1", "I, paper (Table 2)"],
                  [[r["hook"], f"{r['I_certified']:.4f} {_br(r['bracket'])}", f"{r['I_baseline_replica']:.4f}",
                    r["I_paper"]] for r in data["table2"]])


def accessibility_2d_figure2() -> str:
    data = _load(RESULTS / "accessibility_2d" / "summary.json")

    def shape(r: dict) -> str:
        return f"{r['family']} hook={r['hook']:.3g}" if "hook" in r else f"{r['family']} mouth={_deg(r['mouth'])}"

    def a_value(r: dict) -> str:
        return f"{r['A']:.4f}" + (f" {_br(r['A_bracket'])}" if "A_bracket" in r else "")

    def work(r: dict) -> str:  # certified: arc segments and CPU s; sampled: rotations and wall s
        if "cpu_seconds" in r:
            return f"certified, {r['arc_segments'] or '-'} arc segments, {r['cpu_seconds']:.1f} s CPU"
        return f"sampled, {r['rotations']} rotations, {r['seconds']:.1f} s"

    return _table(["shape", "A [bracket]", "I [bracket]", "method, cost"],
                  [[shape(r), a_value(r), f"{r['I']:.4f} {_br(r['bracket'])}", work(r)] for r in data["figure2"]])


def accessibility_2d_jumps() -> str:
    data = _load(RESULTS / "accessibility_2d" / "summary.json")
    def analytic(r: dict) -> str:
        return f"{r['analytic']:.5f}" + (f" (polygon {r['analytic_polygon']:.5f})" if "analytic_polygon" in r else "")

    def sampling(r: dict) -> str:
        return ", ".join(f"{k.replace('_', ' ')} {r[k]}" for k in ("rotations", "arc_segments") if k in r)

    return _table(["jump", "analytic", "located (bisection)", "sampling"],
                  [[r["jump"], analytic(r), _br(r["located"], ".5f"), sampling(r)] for r in data["discontinuities"]])


def accessibility_reachable() -> str:
    data = _load(RESULTS / "accessibility_reachable" / "summary.json")
    first = _table(["case", "A exact", "A certified (pixels)", "A reachable, certified",
                    "certainly accessible but unreachable"],
                   [[r["case"], f"{r['A_exact']:.4f}", _br(r["A_bracket"]), _br(r["A_reach_bracket"]),
                     f"{r['certified_difference']:.4f}"] for r in data["reachable"]])
    second = _table(["cross hook", "I of D [bracket]", f"I of D ⊕ disk({data['offset']:g}) [bracket]"],
                    [[f"{r['hook']:g}", f"{r['I']:.4f} {_br(r['I_bracket'])}",
                      f"{r['I_offset']:.4f} {_br(r['I_offset_bracket'])}"] for r in data["offset_shape"]])
    return f"Pixel size {data['pixel']:g} (grain radius 1).\n\n{first}\n\n{second}"


def _rows3d(rows: list[dict]) -> list[list]:
    return [[r["family"], ", ".join(f"{k} {v}" for k, v in r["params"].items()), r["voxel_size"], r["rotations"],
             f"{r['inaccessibility']:.4f}", _br(r["sampled_bracket"]), f"{r['accessibility']:.4f}",
             f"{r['angular_coverage']:.3f}", f"{r['seconds']:.0f}"] for r in rows]


def accessibility_3d() -> str:
    data = _load(RESULTS / "accessibility_3d" / "summary.json")
    head = ["family", "parameters", "h", "rotations", "I (centre)", "sampled bracket", "A", "mean coverage", "s"]
    parts = [("Sphere pacman", data["pacman"]), ("Other families", data["sweeps"]),
             ("Convergence in h (Hopf level 0)", data["convergence"]["by_h"]),
             ("Convergence in rotations", data["convergence"]["by_rotations"])]
    return "\n\n".join(f"**{title}**\n\n{_table(head, _rows3d(rows))}" for title, rows in parts)


def pd_verification() -> str:
    data = _load(RESULTS / "pd_verification" / "verification.json")
    bulk = _table(["dim", "delta/h", "influence", "bulk E error", "nu (model)"],
                  [[r["dim"], f"{r['m']:g}", r["influence"], f"{r['E_error']:+.2%}",
                    f"{r['nu']:.3f} ({r['nu_model']:.3f})"] for r in data["bulk"]])
    plates = _table(["dim", "delta/h", "nodes per side", "whole-plate E error"],
                    [[r["dim"], f"{r['m']:g}", r["n"], f"{r['E_error']:+.2%}"] for r in data["plates"]])
    w = data["wave"]
    return (f"{bulk}\n\n{plates}\n\nWave in a strip 8 horizons wide (pulse 40 horizons long): {w['speed']:.2f} m/s "
            f"against sqrt(E/rho) = {w['bar_speed']:.2f} m/s, error {w['error']:+.2%}.")


def pd_restitution() -> str:
    data = _load(RESULTS / "pd_restitution" / "scan.json")
    return _table(["zeta", "e (Tsuji)", "node, Kn stiff", "centre, Kn stiff", "node, Kn 1e22", "centre, Kn 1e22"],
                  [[f"{r['zeta']:g}", f"{r['tsuji']:.3f}", f"{r['node']:.3f}", f"{r['centre']:.3f}",
                    f"{r['node_soft']:.3f}", f"{r['centre_soft']:.3f}"] for r in data])


def dt_stability() -> str:
    data = _load(RESULTS / "rigid_vs_pd" / "dt_stability.json")
    rows = [[f"{r['factor']:g}", f"{r['dt_over_limit']:g}", r["status"],
             f"{r['settled_at'] * 1e3:.2f}" if r.get("settled_at") else "-",
             f"{r['ke_hold_first']:.2g} -> {r['ke_hold_last']:.2g}" if r.get("ke_hold_first") is not None else "-",
             f"{r['min_r_over_rc']:.3f}"] for r in data["runs"]]
    table = _table(["dt / default", "dt / bound", "outcome", "settled at (ms)", "energy held: first -> last (J/m)",
                    "min r/Rc"], rows)
    return (f"{table}\n\n{data['scene']['grains']} crosses, h = {data['scene']['h']:g} m; default dt "
            f"{data['dt_default']:.3g} s = 0.5 x the bound {data['dt_limit']:.3g} s; the settled pile's largest "
            f"linearised contact frequency is {data['omega_bound_over_settled']:.1f}x below the bound's.")


def _models_vs_pd(path: Path) -> str:
    """Height change per seed and model of a models-against-PD comparison
    (``experiments/validation/stiff_crosses_rigid_vs_pd.py``), the means over the runs at rest, and
    each model's difference from PD against the seed spread."""
    data = _load(path)
    models = list(data["summary"])
    seeds = sorted({s for m in models for s in data["runs"][m]}, key=int)

    def cell(m: str, s: str) -> str:
        r = data["runs"][m].get(s)
        if r is None:
            return "-"
        rest = r.get("at_rest", r["settled"])  # recorded by the script (older files: settled runs only)
        return f"{r['height_change'] * 1e3:.3f}" + ("" if r["settled"] else " (at rest)" if rest else " (moving)")

    rows = [[s] + [cell(m, s) for m in models] for s in seeds]
    rows.append(["mean ± std"] + [_pm(data["summary"][m]["mean"], data["summary"][m]["std"], ".3f", 1e3)
                                  for m in models])
    if all("kinetic_end" in r for m in models for r in data["runs"][m].values()):  # recorded by later runs
        rows.append(["kinetic + elastic energy at the end (J/m, mean)"]
                    + [f"{statistics.fmean(r['kinetic_end'] + r['elastic_end'] for r in data['runs'][m].values()):.3g}"
                       for m in models])
    for key, label in (("seconds", "wall"), ("cpu_seconds", "CPU")):
        if all(key in data["summary"][m] for m in models):
            rows.append([f"{label} time (s, all seeds)"] + [f"{data['summary'][m][key]:.0f}" for m in models])
    notes = [f"- {m} - peridynamic: {d['mean_difference'] * 1e3:+.3f} mm ({d['difference_over_h']:+.2f} h), "
             f"{'within' if d['within_spread'] else 'outside'} the seed spread {d['seed_spread'] * 1e3:.3f} mm"
             for m, d in data.get("vs_pd", data.get("rigid_vs_pd", {})).items()]  # the key before modal grains
    if data["scene"].get("internal_damping"):
        notes.append(f"- every model's grains with the material damping internal_damping = "
                     f"{data['scene']['internal_damping']:g} 1/s")
    auto = data["scene"].get("auto")
    if auto:  # recorded by the script (older files: none)
        why = auto["reason"].split(f"-> {auto['kind']}: ", 1)[-1]
        notes.append(f"- `auto` takes {auto['kind']} for this pile: {why}")
    return _table(["seed"] + [f"{m}: height change (mm)" for m in models], rows) + "\n\n" + "\n".join(notes)


def stiff_crosses() -> str:
    return _models_vs_pd(RESULTS / "rigid_vs_pd" / "stiff_crosses.json")


def pile50() -> str:
    return _models_vs_pd(RESULTS / "modal_run" / "pile50.json")


def shallow50() -> str:
    return _models_vs_pd(RESULTS / "modal_run" / "shallow50.json")


def shallow50_damped() -> str:
    return _models_vs_pd(RESULTS / "modal_run" / "shallow50_damped.json")


def resting_energy() -> str:
    data = _load(RESULTS / "modal_run" / "resting_energy.json")
    ks = sorted({r["k"] for case in data["cases"].values() for r in case["modal"]})
    rows = []
    for disks, case in data["cases"].items():
        pd = case["peridynamic"]["energy"] if case["peridynamic"] is not None else None
        for method in sorted({r["method"] for r in case["modal"]}, reverse=True):
            by_k = {r["k"]: r for r in case["modal"] if r["method"] == method}
            cells = [("-" if pd is None else f"{by_k[k]['energy'] / pd:.3f}")
                     + f" ({by_k[k]['energy'] / by_k[k]['static_all_modes']:.3f})"
                     + ("" if abs(by_k[k]["static_retained"] / by_k[k]["energy"] - 1.0) <= 0.1 else " *")
                     if k in by_k else "-" for k in ks]
            rows.append([disks, "-" if pd is None else f"{pd:.3g}", method] + cells)
    est = data["estimate"]
    return (_table(["disks", "full PD strain energy (J/m)", "modes"] + [f"k = {k}" for k in ks], rows)
            + "\n\nCells: modal strain energy / full PD (in brackets: / the static energy of all the mesh's modes "
              "under the modal grain's last contact forces); *: not settled, the strain energy and the static energy "
              "of the retained modes under those forces differ by more than 10%. Order of magnitude: strain "
              f"{est['strain']:.2g}, pi R^2 (rho g R)^2 / (2E) = {est['energy_scale']:.2g} J/m, W^2 / (pi E) = "
              f"{est['line_load_energy']:.2g} J/m.")


def resolution_study() -> str:
    data = _load(RESULTS / "resolution_study" / "summary.json")
    base = data["rows"][0]["height_change"]
    rows = [[r["name"], f"{r['height_initial'] * 1e3:.3f}", f"{r['height_final'] * 1e3:.3f}",
             f"{r['height_change'] * 1e3:.3f}", f"{(r['height_change'] - base) * 1e3:+.3f}",
             f"{r['packing_fraction']:.3f}", r["settled"], r["steps"], f"{r['seconds']:.0f}"] for r in data["rows"]]
    return (_table(["run", "initial height (mm)", "settled height (mm)", "height change (mm)",
                    "change vs seed1 (mm)", "packing fraction", "settled", "steps", "s"], rows)
            + f"\n\nSeed-to-seed standard deviation of the height change: {data['seed_std'] * 1e3:.3f} mm.")


def settling_study() -> str:
    data = _load(RESULTS / "settling_study" / "summary.json")
    rows = [[s["shape"], f"{s['I']:.3f}", f"{s['I_eff']:.3f}", _pm(s["height_change"], s["height_change_std"], scale=1e3),
             _pm(s["relative_height_change"], s["relative_height_change_std"], ".3f"),
             _pm(s["packing_fraction"], s["packing_fraction_std"], ".3f"),
             _pm(s["entangled_pairs_per_grain"], s["entangled_pairs_per_grain_std"]),
             _pm(s["column_height_ratio"], s["column_height_ratio_std"]), f"{s['settled_runs']}/{s['runs']}"]
            for s in data["shapes"]]
    st = data["settings"]
    table = _table(["shape", "I", "I_eff", "height change (mm)", "change / initial height", "settled packing fraction",
                    "entangled pairs / grain", "column height kept", "settled"], rows)
    corr = data["hypothesis"]["I"]
    lines = [f"- {m}: rho = {corr[m]['all']['spearman']:+.2f} (p = {corr[m]['all']['spearman_p']:.2g}) over all "
             f"{corr[m]['all']['n']} runs, crosses {corr[m]['cross']['spearman']:+.2f}"
             for m in ("relative_height_change", "packing_fraction", "entangled_pairs_per_grain", "column_height_ratio")]
    return (f"{table}\n\n{st['grains']} {st['model']} grains per run, {st['seeds']} seeds, {st['statistics']}. "
            f"Spearman rank correlation with I:\n\n" + "\n".join(lines))


def entanglement_study() -> str:
    from perifem.studies.bulk_report import checks_md, comparison_md, robustness_md, table_md

    data = _load(RESULTS / "entanglement_study" / "summary.json")
    text = (table_md(data["shapes"], data["tests"], data["settings"]) + checks_md(data["checks"])
            + robustness_md(data["check_robustness"]) + comparison_md(data["small_study"]))
    return "\n".join(text.splitlines()[2:]).rstrip().replace("\n## ", "\n### ")


def _run_summary(s: dict) -> list[list]:
    return [["grains, nodes, bonds", f"{s['grains']}, {s['nodes']:,}, {s['bonds']:,}"],
            ["steps, dt (s), simulated time (ms)", f"{s['steps']:,}, {s['dt']:.3g}, {s['simulated_time'] * 1e3:.2f}"],
            ["wall time (s), ranks", f"{s['seconds']:.0f}, {s['provenance']['ranks']}"],
            ["maximum height (mm)", f"{s['height_max_initial'] * 1e3:.2f} -> {s['height_max'] * 1e3:.2f}"],
            ["packing fraction", f"{s['packing_fraction_initial']:.3f} -> {s['packing_fraction']:.3f}"],
            ["coordination number, hull-overlap pairs",
             f"{s['coordination_number']:.2f}, {s.get('hull_overlap_pairs', s.get('entangled_pairs'))}"],
            ["settled", str(s["settled"]).lower()]]


def settling_3d() -> str:
    data = _load(RESULTS / "settling_3d" / "summary.json")

    def cell(st: dict | None, key: str, scale: float = 1.0, fmt: str = ".2f") -> str:
        s = st and st[key]
        if not s or not s["n"]:
            return "-"
        return f"{s['mean'] * scale:{fmt}}" + (f" ± {s['se'] * scale:{fmt}}" if s["n"] > 1 else " (n=1)")

    rows = []
    for e in data["shapes"]:
        for group in ("settled", "unsettled"):
            st = e[group]
            if st is None:
                continue
            bracket = "not yet" if e["I_bracket"] is None else _br(e["I_bracket"], ".3f")
            rows.append([e["shape"], bracket + (" (unrefined)" if e["bracket_fallback"] else ""),
                         f"{st['height_change']['n']}/{e['runs']} {group}", cell(st, "height_change", 1e3),
                         cell(st, "solid_fraction", fmt=".4f"), cell(st, "coordination_number"),
                         cell(st, "coordination_number_no_rattlers"), cell(st, "entangled_pairs_per_grain", fmt=".3f"),
                         cell(st, "column_height_ratio", fmt=".3f")])
    return (_table(["shape", "certified I", "runs", "height change (mm)", "solid fraction", "coordination",
                    "coordination without rattlers", "entangled pairs / grain", "column height kept"], rows)
            + f"\n\n{data['grains']} rigid grains per run, {data['seeds']} seeds, t_end "
              f"{' then '.join(f'{t:g}' for t in data['t_end'])} s; mean ± standard error of the mean over the "
              f"settled runs, the unsettled runs in their own row"
              + (f"; not run yet: {', '.join(data['missing'])}." if data["missing"] else "."))


def paper_scene_rigid() -> str:
    return _table(["quantity", "value"], _run_summary(_load(RESULTS / "paper_scene_rigid" / "summary.json")))


def demo_run() -> str:
    return _table(["quantity", "value"], _run_summary(_load(RESULTS / "demo" / "summary.json")))


def demo_accessibility() -> str:
    data = _load(RESULTS / "demo" / "accessibility.json")
    rows = [[name, f"{r['inaccessibility']:.4f} {_br(r['inaccessibility_bracket'])}",
             f"{r['accessibility']:.4f}", r["rotations"], f"{r['seconds']:.1f}"]
            for name, r in ((f"certified (rotation intervals, width {data['width']:g})", data["certified"]),
                            ("sampled rotations (upper estimate of I)", data["sampled"]))]
    return _table(["method", "I [bracket]", "A", "rotations", "s"], rows)


def peridem_scenes() -> str:
    from perifem.studies.peridem_parity import PLAN

    data = _load(RESULTS / "peridem_parity" / "summary.json")
    tw, co = data["twop_circ"], data["compression_large_set"]
    r, h, d = tw["restitution_first"], tw["final_height_mm"], tw["drift_mm"]
    rows = [["first-bounce restitution", f"{r['perifem']:.4f}", f"{r['peridem']:.4f}",
             f"{100 * r['relative_difference']:.2f} %"],
            ["centre height at rest (mm)", f"{h['perifem']:.4f}", f"{h['peridem']:.4f}", f"{h['difference']:.4f} mm"],
            ["sideways drift (mm)", f"{d['perifem']:.4f}", f"{d['peridem']:.4f}",
             f"{abs(d['perifem'] - d['peridem']):.4f} mm"],
            ["centre height, largest difference over the run (mm)", "", "", f"{tw['height_max_difference_mm']:.4f} mm"]]
    first = _table(["twop_circ", "perifem", "PeriDEM", "difference"], rows)
    rows = [[name, f"{co[name]['perifem_final']:.6g}", f"{co[name]['peridem_final']:.6g}",
             f"{co[name]['max_relative_difference']:.3g}"]
            for name in ("kinetic", "height", "damage_z", "damage_mean", "plate_fy")]
    second = _table([f"compression_large_set to t = {co['time_end'] * 1e3:.1f} ms", "perifem (end)",
                     "PeriDEM (end)", "largest relative difference"], rows)
    out = f"PeriDEM: {tw['peridem']}; {co['peridem']}.\n\n{first}\n\n{second}"
    for key, length in (("twop_circ_3D", "first"), ("twop_circ_3D_full", "as shipped,")):
        if key not in data:
            continue
        t3 = data[key]
        r, h, d = t3["restitution_first"], t3["final_height_mm"], t3["drift_mm"]
        rows = [[f"first-bounce restitution (from outputs every {PLAN[key].every:,} steps)", f"{r['perifem']:.6f}",
                 f"{r['peridem']:.6f}", f"{r['relative_difference']:.2g} (relative)"],
                ["bounces (approached at over a tenth of the first speed)", str(len(t3["bounces"]["perifem"])),
                 str(len(t3["bounces"]["peridem"])), ""],
                [f"centre height at {t3['time_end'] * 1e3:.1f} ms (mm)", f"{h['perifem']:.6f}", f"{h['peridem']:.6f}",
                 f"{h['difference']:.2g} mm"],
                ["sideways (x, z) drift (mm)", f"{d['perifem']:.6f}", f"{d['peridem']:.6f}",
                 f"{t3['drift_max_difference_mm']:.2g} mm (largest over the run)"],
                ["centre height, largest difference over the run (mm)", "", "", f"{t3['height_max_difference_mm']:.2g} mm"]]
        out += "\n\n" + _table([f"twop_circ_3D, {length} {t3['steps']:,} steps ({t3['peridem']})", "perifem",
                                 "PeriDEM", "difference"], rows)
    if "sphere_wall_impact" in data:
        im = data["sphere_wall_impact"]
        h, bm = im["final_height_mm"], im["beam_y_min_final_mm"]
        rows = [[f"sphere centre height at {im['time_end'] * 1e6:.0f} us (mm)", f"{h['perifem']:.6f}", f"{h['peridem']:.6f}",
                 f"{h['difference']:.2g} mm"],
                ["sphere centre height, largest difference over the run (mm)", "", "",
                 f"{im['height_max_difference_mm']:.2g} mm"],
                [f"beam's lowest node at {im['time_end'] * 1e6:.0f} us (mm)", f"{bm['perifem']:.6f}", f"{bm['peridem']:.6f}",
                 f"{im['beam_y_min_max_difference_mm']:.2g} mm (largest over the run)"],
                ["beam centre height, largest difference over the run (mm)", "", "",
                 f"{im['beam_y_max_difference_mm']:.2g} mm"]]
        out += "\n\n" + _table([f"sphere_wall_impact, first {im['steps']:,} steps ({im['peridem']})", "perifem",
                                 "PeriDEM", "difference"], rows)
    return out


# -- tables from experiments/bench/results ---------------------------------------------------------

def _load_note(data: dict) -> str:
    m = data["machine"]
    return f"1-min load average during the run {m['load_average'][0]:.1f} on {m['cpus']} cores."


def bench_pd() -> str:
    data = _load(BENCH / "pd.json")
    rows = []
    for c in data["cases"]:
        sp = c["split_seconds_per_step"]
        parts = (f"{sp['fused']:.2g}" if "fused" in sp else
                 f"{sp['matmult']:.2g} + {sp['elementwise']:.2g} + {sp['transpose']:.2g}")
        rows.append([c["dim"], c.get("body", "lattice"), c["bonds"], c["ranks"], c.get("path", "matrix"),
                     f"{c['bond_updates_per_second_per_core']:.3g}", f"{c['fraction_of_bandwidth_bound']:.0%}",
                     f"{c['seconds_per_step']:.3g}", parts])
    return (_table(["dim", "body", "bonds", "ranks", "path", "bond updates/s/core", "of bandwidth bound", "s/step",
                    "forces: fused pass, or MatMult + elementwise + transpose"], rows)
            + f"\n\nKernel {data['cases'][0].get('kernel')}, matrix {data['cases'][0].get('matrix')}; {_load_note(data)}")


def bench_contact() -> str:
    data = _load(BENCH / "contact.json")
    cases = list(data["cases"]) + ([data["peridem_like"]] if "peridem_like" in data else [])
    return _table(["grains", "boundary nodes", "s/step", "brute force s/step", "speed-up"],
                  [[c["grains"], c["boundary_nodes"], f"{c['seconds_per_step']:.3g}",
                    f"{c['brute_force_seconds_per_step']:.3g}", f"{c['speedup_vs_brute_force']:.0f}x"] for c in cases])


def bench_force_overlap() -> str:
    fo = _load(BENCH / "contact.json")["force_overlap"]
    return (_table(["overlap (m)", "force (N per m of thickness)"],
                   [[f"{d:.3g}", f"{f:.4g}"] for d, f in zip(fo["overlap_m"], fo["force_N"])])
            + f"\n\nFitted power law F ~ overlap^{fo['power_law_exponent']:.2f}.")


def bench_accessibility() -> str:
    data = _load(BENCH / "accessibility.json")
    rows, at5 = [], []
    for c in data["cases"]:
        ref = c["reference"]
        rows.append([c["family"], f"reference ({ref['arc_segments'] or 'exact'} arc segments, {ref['rotations']} rot)",
                     f"{ref['I']:.5f} {_br(ref['bracket'], '.5f')}", "-", f"{ref['seconds']:.2f}", "-"])
        rows += [[c["family"], r["label"], f"{r['I']:.5f}", f"{r['rel_error']:.2%}", f"{r['seconds']:.3f}",
                  f"{r['speedup_vs_baseline_0.2']:.1f}x"] for r in c["runs"]]
        exact36 = next(r for r in c["runs"] if r["label"] == "exact 36 rot/turn")
        at5.append([c["family"], f"{c['baseline_seconds_at_5pct']:.0f}", f"{exact36['seconds']:.2f}",
                    f"{c['speedup_at_5pct']:.0f}x"])
    sweeps = [[f"{s['family']} {s['param']}", s["values"], s["ranks"], f"{s['wall_seconds']:.1f}",
               f"{s['max_bracket_width']:.2e}"] for s in data["sweeps"]]
    sweeps.append(["**total**", sum(s["values"] for s in data["sweeps"]), data["sweeps"][0]["ranks"],
                   f"{sum(s['wall_seconds'] for s in data['sweeps']):.1f}", ""])
    return "\n\n".join([
        _table(["case", "method", "I", "relative error", "time (s)", "speed-up vs baseline step 0.2"], rows),
        _table(["case", "baseline time extrapolated to 5% error (s)", "exact, 36 rotations a turn (s)",
                "speed-up at 5%"], at5),
        _table(["sweep", "values", "ranks", "wall (s)", "widest I bracket"], sweeps),
        _load_note(data)])


def bench_accessibility_3d() -> str:
    data = _load(BENCH / "accessibility_3d.json")
    rows = [[r["grid"], r["fft_size"], f"{r['voxel_size']:.3g}", "yes" if r["bracket"] else "no", r["rotations"],
             f"{r['seconds_per_rotation']:.2f}", f"{r['rasterize_per_rotation']:.2f}", f"{r['fft_per_rotation']:.2f}"]
            for r in data["per_rotation"]]
    out = [_table(["grid", "FFT size", "h", "bracket", "rotations", "s/rotation", "rasterize", "FFT"], rows)]
    bc = data["bracket_vs_cost"]
    out.append(_table(["h", "Hopf level", "rotations", "s", "I (centre)", "sampled bracket", "width", "certified width"],
                      [[r["voxel_size"], r["level"], r["rotations"], f"{r['seconds']:.1f}",
                        f"{r['inaccessibility']:.4f}", _br(r["sampled_bracket"]), f"{r['sampled_width']:.4f}",
                        f"{r['certified_width']:.4f}"] for r in bc["runs"]]))
    out.append("Extrapolated, not measured (power law through the last three rows): " + "; ".join(
        f"{name.replace('_', ' ')} ~ seconds^{e['exponent']:.2f}, {e['extrapolated_width_at_3600s']:.3f} after one "
        f"hour" for name, e in bc["extrapolation"].items()) + ".")
    g = data["gmsh_scan_baseline"]
    scan, same, best = g["gmsh_scan"], g["fft_same_rotations"], g["fft_best"]
    out.append(_table(["method", "settings", "I", "s"], [
        ["Gmsh/OCC scan (the paper's method)", f"step {g['case']['scan_step']}, {scan['placements']} placements, "
         f"{g['case']['rotations']} rotations", f"{scan['inaccessibility']:.4f}", f"{scan['seconds']:.1f}"],
        ["voxel FFT", f"h = {same['voxel_size']}, the same rotations", f"{same['inaccessibility']:.4f}",
         f"{same['seconds']:.1f}"],
        ["voxel FFT (best estimate)", f"h = {best['voxel_size']}, {best['rotations']} rotations",
         f"{best['inaccessibility']:.4f} {_br(best['sampled_bracket'])}", f"{best['seconds']:.1f}"]]))
    out.append(f"Sphere pacman mouth {g['case']['params']['mouth']}; time ratio scan / FFT at the same rotations "
               f"{g['time_ratio_scan_over_fft']:.0f}, per tested placement {g['seconds_per_placement_ratio']:.2g}.")
    return "\n\n".join(out)


def bench_accessibility_certified3d() -> str:
    """The certified 3D bracket's runs (bench_accessibility_certified3d.py), the main JSON and any
    second invocation ``accessibility_certified3d_*.json`` beside it."""
    files = [BENCH / "accessibility_certified3d.json"] + sorted(BENCH.glob("accessibility_certified3d_*.json"))
    rows, notes = [], []
    for k, path in enumerate(files, 1):
        data = _load(path)
        load = 0.5 * (data["reference_before"]["load_factor"] + data["reference_after"]["load_factor"])
        notes.append(f"run {k} (`{path.name}`): {data['ranks']} ranks, load average "
                     f"{data['load_average_before'][0]:.1f} -> {data['load_average_after'][0]:.1f}, load factor "
                     f"{load:.1f}")
        for r in data["certified"]:
            w = r["work"]
            tree = sum(v for key, v in w["by_level"].items() if key.isdigit())
            fine = "—" if r["refine"] == 1 else f"{r['fine_voxel_size']:.4f}"
            rows.append([k, "certified", r["voxel_size"], fine, "yes" if r.get("exact_test") else "no",
                         r.get("flush_spins", 0) or "—", f"{r['aligned_spins']} ({w['critical_rotations']})", tree, w.get("refined_rotations", "—"),
                         f"{r['seconds']:.0f}", f"{r['seconds'] / load:.0f}", f"{r['cpu_seconds_all_ranks']:.0f}",
                         _br(r["bracket"]), f"{r['width']:.4f} ({r['width_voxel']:.4f} + {r['width_rotation']:.4f})"])
        for r in data["fft_sampled"]:
            rows.append([k, "voxel FFT", r["voxel_size"], "—", "no", "—", "—", f"{r['rotations']} rotations", "—",
                         f"{r['seconds']:.0f}", f"{r['seconds'] / load:.0f}", f"{r['cpu_seconds_all_ranks']:.0f}",
                         _br(r["certified_bracket"]), f"{r['certified_width']:.4f}"])
    head = ["run", "method", "h", "fine h", "exact test", "flush spins", "spins (critical rotations)", "tree cells",
            "refined rotations", "wall s", "projected s", "CPU s (all ranks)", "bracket", "width (voxel + rotation)"]
    return _table(head, rows) + "\n\n" + "; ".join(notes) + (
        ". Projected s = wall s over the load factor (a fixed FFT workload's wall over CPU seconds, "
        "before and after).")


def bench_peridem() -> str:
    return _bench_peridem("peridem.json")


def bench_peridem_3d() -> str:
    return _bench_peridem("peridem_twop_circ_3D.json", measured=True)


def _bench_peridem(name: str, measured: bool = False) -> str:
    """The table of one bench_peridem report; ``measured``: against PeriDEM's rate timed in the same
    run (node-steps/s of its side-by-side steps) instead of the nominal one-core rate."""
    data = _load(BENCH / name)
    ref = data["peridem_node_steps_per_second_one_core"]
    note = f"PeriDEM: about {ref:.2g} node-steps/s on one core of this kind of machine."
    if measured:
        ref = data["peridem_side_by_side"]["steps_per_second"] * data["cases"][0]["nodes"]
        note = f"PeriDEM, timed in the same run: {ref:.2g} node-steps/s (one thread)."
    rows = []
    for c in data["cases"]:
        sp = c["split_seconds_per_step"]
        rows.append([c["ranks"], c["nodes"], c["bonds"], f"{c['legs'][0]['node_steps_per_second_per_core']:.3g}",
                     f"{c['legs'][1]['node_steps_per_second_per_core']:.3g}", f"{c['steps_per_second']:.1f}",
                     f"{c['node_steps_per_second_per_core']:.3g}", f"{c['node_steps_per_second_per_core'] / ref:.1f}",
                     f"{sp['bond_operators']:.2g} / {sp['contact']:.2g} / {sp['rest']:.2g}"])
    legs = data["cases"][0]["legs"]
    return (_table(["ranks", "nodes", "bonds",
                    f"steps 0-{legs[0]['steps']}: node-steps/s/core",
                    f"steps {legs[1]['from_step']}-{legs[1]['from_step'] + legs[1]['steps']}: node-steps/s/core",
                    f"all {data['cases'][0]['steps']}: steps/s", "node-steps/s/core", "x PeriDEM (1 core)",
                    "s/step (bonds / contact / rest)"], rows)
            + f"\n\n{note} {_load_note(data)}"
            + _side_by_side(data))


def _side_by_side(data: dict) -> str:
    """PeriDEM timed in the same benchmark run, when it was."""
    s = data.get("peridem_side_by_side")
    if s is None:
        return ""
    return (f" Timed in the same run (`--peridem`), one thread, {s['steps']:,} steps: PeriDEM "
            f"{s['steps_per_second']:.3g} steps/s, perifem {s['perifem_steps_per_second_first_leg']:.3g} steps/s "
            f"(1 rank), {s['speedup_vs_peridem']:.1f}x.")


def _paper_scene(name: str) -> str:
    data = _load(BENCH / name)
    rows = []
    for c in data["cases"]:
        sp = c["split_seconds_per_step"]
        rows.append([c["ranks"], c["nodes"], c["bonds"], f"{c['dt']:.3g}", f"{c['setup_seconds']:.0f}",
                     f"{c['steps_per_second']:.1f}", f"{c['node_steps_per_second_per_core']:.3g}",
                     f"{sp['bond_operators']:.2g} / {sp['contact']:.2g} / {sp['rest']:.2g}",
                     f"{c['steps_to_settle']:,}", f"{c['projected_seconds_to_settle'] / 60:.0f} min"])
    return (_table(["ranks", "nodes", "bonds", "dt (s)", "set-up (s)", "steps/s", "node-steps/s/core",
                    "s/step (bonds / contact / rest)", "steps for 5.04 ms", "projected wall time"], rows)
            + f"\n\nThe first {data['cases'][0]['steps']} steps from the scene's start. {_load_note(data)}")


def bench_paper_scene() -> str:
    return _paper_scene("paper_scene.json")


def bench_paper_scene_before() -> str:
    return _paper_scene("paper_scene_89a41bc.json")


def bench_rigid_vs_pd() -> str:
    data = _load(BENCH / "rigid_vs_pd.json")

    def model(r: dict) -> str:
        cpu = f" ({r['cpu_seconds']:.0f})" if "cpu_seconds" in r else ""
        end = f"{r['simulated_time'] * 1e3:.2f} ms" if r["settled"] else "not settled"
        return f"{r['steps']:,}, {r['dt']:.3g} s, {r['seconds']:.0f} s{cpu}, {end}"

    rows = []
    for c in data["cases"]:
        rigid, pd = c["rigid"], c["peridynamic"]
        if c.get("settle_speedup") is not None and not c.get("settle_speedup_is_estimate"):
            cpu = f" ({c['settle_speedup_cpu']:.0f}x)" if c.get("settle_speedup_cpu") else ""
            speed = f"**{c['settle_speedup']:.0f}x**{cpu}"
        else:
            speed = f"~{c['speedup_per_simulated_second']:.0f}x (estimate)"
        pd_dh = f"{pd['height_change'] * 1e3:.2f}" if pd["settled"] else "-"
        cost = f"{c['dt_ratio']:.1f} x {c['step_cost_ratio']:.1f}"
        if "cpu_seconds" in rigid:
            cost += f" (CPU {(pd['cpu_seconds'] / pd['steps']) / (rigid['cpu_seconds'] / rigid['steps']):.1f})"
        rows.append([f"{c['mesh_size']:g}", model(rigid), model(pd), f"{rigid['height_change'] * 1e3:.2f} / {pd_dh} mm",
                     speed, cost])
    sc = data["scene"]
    return (_table(["h (m)", "rigid: steps, dt, s (CPU s), settled at", "PD: steps, dt, s (CPU s), settled at",
                    "height change rigid / PD", "speed-up to settle: wall (CPU)", "dt ratio x step-cost ratio"], rows)
            + f"\n\n{sc['grains']} crosses, g = {-sc['gravity']:g} m/s^2, restitution {sc['restitution']}, friction "
              f"{sc['friction']}; settled = every grain's rigid-body kinetic energy below {sc['settle_tolerance']:g} J/m "
              f"for {sc['settle_window'] * 1e3:g} ms. CPU seconds are the process's own (one thread).")


def bench_engine_damping() -> str:
    """Step cost of the damped and undamped peridynamic pile, two trees side by side (bench_engine.py --damped)."""
    data = _load(BENCH / "engine_before_after_damping.json")
    best = {tree: {case: min(r["cpu_seconds_per_step"] for r in runs) for case, runs in by.items() if runs}
            for tree, by in data["runs"].items()}
    rows = [[case, *(f"{best[t][case] * 1e3:.3f}" for t in ("before", "after")),
             f"{data[f'{case}_step_cost_after_over_before']:.2f}"] for case in best["after"]]
    load = data["load_average"][0]
    return (_table(["case", "before: CPU ms/step", "after: CPU ms/step", "after / before"], rows)
            + f"\n\nBest of {len(data['runs']['after']['rigid'])} repeats per tree, the trees alternating; "
              f"1-min load average at the end {load:.1f} on 2 cores.")


def bench_rigid_study_pile() -> str:
    """Rigid step of a study pile, two trees side by side (bench_rigid_step.py --case study)."""
    data = _load(BENCH / "rigid_step_study_pile.json")
    rows = [[f"{p['phase']} (from {p['warm_time_s']:g} s, {p['before']['warm_steps']:,} steps)",
             f"{p['before']['cpu_ms_per_step']:.3f}", f"{p['after']['cpu_ms_per_step']:.3f}",
             f"{p['after_over_before']:.2f}", f"{p['after']['candidates']:,} / {p['after']['active_pairs']:,}",
             "yes" if p["same_state"] else "no"] for p in data["phases"]]
    st = data["settle"]
    rows.append([f"whole settle ({st['after']['steps']:,} steps)", f"{st['before']['seconds']:.1f} s",
                 f"{st['after']['seconds']:.1f} s", f"{st['after_over_before']:.2f}", "-",
                 "yes" if st["same_result"] else "no"])
    load = max(p["after"]["load_average"][0] for p in data["phases"])
    return (_table(["part of the run", "before: CPU ms/step", "after: CPU ms/step", "after / before",
                    "Verlet pairs / active pairs (after)", "same state"], rows)
            + f"\n\nBefore {data['before']}, after {data['after']}; each pair of runs started together, one process "
              f"each on the 2 cores; 1-min load average at most {load:.1f}. Same state: equal SHA-256 of every body "
              f"state after the timed steps (whole settle: equal steps, heights, packing fraction and coordination).")


def scene_reference() -> str:
    from perifem.scene import schema_markdown

    return re.sub(r"^#### ", "## ", schema_markdown(), flags=re.M).rstrip()


BLOCKS: dict[str, Callable[[], str]] = {f.__name__: f for f in (
    mesh_convergence, accessibility_2d_table2, accessibility_2d_figure2, accessibility_2d_jumps,
    accessibility_reachable, accessibility_3d, pd_verification, pd_restitution, dt_stability, stiff_crosses, pile50,
    shallow50, shallow50_damped,
    resting_energy, resolution_study, settling_study, entanglement_study, settling_3d, paper_scene_rigid, demo_accessibility, demo_run,
    peridem_scenes, bench_pd, bench_contact, bench_force_overlap, bench_accessibility, bench_accessibility_3d,
    bench_accessibility_certified3d, bench_peridem, bench_peridem_3d, bench_paper_scene, bench_paper_scene_before,
    bench_rigid_vs_pd, bench_engine_damping, bench_rigid_study_pile, scene_reference)}


# -- pages ----------------------------------------------------------------------------------------

def fill_blocks(text: str, page: str) -> str:
    """``text`` with every generated block rendered anew; an unknown block name is an error."""
    def render(m: re.Match) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            raise KeyError(f"{page}: unknown generated block '{name}' (known: {', '.join(BLOCKS)})")
        return m.group(1) + "\n" + BLOCKS[name]() + "\n\n" + m.group(4)
    return MARKER.sub(render, text)


CELL_MARKER = re.compile(r"^# %%(?P<markdown> \[markdown\])?(?: .*)?$")


def cells(script: Path) -> list[tuple[str, str]]:
    """The cells of a jupytext percent script, in order: ``("markdown", text)`` with the comment
    marks stripped, or ``("code", text)``. Lines before the first ``# %%`` marker form a code cell.
    A markdown cell line that is not a comment (``#``, ``# ...``) or blank is an error; so is a
    script without any marker (every experiment is a percent script)."""
    lines = script.read_text().splitlines()
    if not any(CELL_MARKER.match(line) for line in lines):
        raise ValueError(f"{script}: no '# %%' cell markers: write it as a jupytext percent script")
    out: list[tuple[str, list[str]]] = [("code", [])]
    for n, line in enumerate(lines, 1):
        marker = CELL_MARKER.match(line)
        if marker:
            out.append(("markdown" if marker.group("markdown") else "code", []))
        elif out[-1][0] == "markdown":
            if line.strip() and line != "#" and not line.startswith("# "):
                raise ValueError(f"{script}:{n}: a markdown cell holds a line that is not a '# ' comment: {line!r}")
            out[-1][1].append(line[2:])
        else:
            out[-1][1].append(line)
    return [(kind, "\n".join(lines).strip("\n")) for kind, lines in out if "\n".join(lines).strip()]


def literate_page(script: Path) -> str:
    """A jupytext percent script as a MyST page: markdown cells as prose, code cells as code blocks."""
    rel = script.relative_to(ROOT).as_posix()
    out: list[str] = []
    for kind, text in cells(script):
        out.append(text if kind == "markdown" else f"```python\n{text}\n```")
        if kind == "markdown" and len(out) == 1:
            out.append(f"*This page is the script `{rel}`, rendered: run it from the repository root with "
                       f"`.venv/bin/python {rel}`.*")
    return "<!-- generated from " + rel + " by docs/generate.py: edit the script, not this page -->\n\n" \
        + "\n\n".join(out) + "\n"


def expected_pages() -> dict[Path, str]:
    """Every file this script writes, with the text it should hold now."""
    pages = {}
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text()
        if MARKER.search(text):
            pages[page] = fill_blocks(text, page.name)
    for script in SCRIPTS:
        pages[EXPERIMENT_PAGES / f"{script.stem}.md"] = literate_page(script)
    return pages


def stale() -> list[str]:
    """Pages whose generated text differs from what this script writes, and orphaned experiment pages."""
    pages = expected_pages()
    out = [p.relative_to(ROOT).as_posix() for p, text in pages.items() if not p.exists() or p.read_text() != text]
    out += [f"{p.relative_to(ROOT).as_posix()} (no script of that name)" for p in EXPERIMENT_PAGES.glob("*.md")
            if p not in pages]
    return out


def write() -> list[str]:
    """Rewrite every stale page (and remove orphaned experiment pages); returns what changed."""
    changed = stale()
    pages = expected_pages()
    EXPERIMENT_PAGES.mkdir(exist_ok=True)
    for p, text in pages.items():
        if not p.exists() or p.read_text() != text:
            p.write_text(text)
    for p in EXPERIMENT_PAGES.glob("*.md"):
        if p not in pages:
            p.unlink()
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale pages (exit status 1 if any)")
    args = parser.parse_args(argv)
    if args.check:
        bad = stale()
        for name in bad:
            print(f"docs/generate.py: stale: {name}", file=sys.stderr)
        if bad:
            print("docs/generate.py: run `.venv/bin/python docs/generate.py` to regenerate", file=sys.stderr)
        return 1 if bad else 0
    print("docs/generate.py: rewrote", ", ".join(write()) or "nothing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
