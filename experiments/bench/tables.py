# # Benchmark tables for the README
#
# Every benchmark writes JSON under `experiments/bench/results/`; this script turns each into a
# markdown table and rewrites the README between the markers `<!-- bench:NAME -->` and
# `<!-- /bench:NAME -->`, so that the numbers shown are exactly the measured ones.
#
#     .venv/bin/python experiments/bench/tables.py        # (make bench-tables)
from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "bench" / "results"


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def pd_table(data: dict) -> str:
    """Bond updates per second per core of the PMB step, with its time split."""
    head = ["dim", "body", "bonds", "ranks", "path", "bond updates/s/core", "of bandwidth bound", "s/step",
            "forces: fused pass or MatMult + elementwise + transpose"]
    lines = [_row(head), _row(["---"] * len(head))]
    for c in data["cases"]:
        split = c["split_seconds_per_step"]
        parts = (f"{split['fused']:.2g}" if "fused" in split else
                 f"{split['matmult']:.2g} + {split['elementwise']:.2g} + {split['transpose']:.2g}")
        lines.append(_row([c["dim"], c.get("body", "lattice"), c["bonds"], c["ranks"], c.get("path", "matrix"),
                           f"{c['bond_updates_per_second_per_core']:.3g}",
                           f"{c['fraction_of_bandwidth_bound']:.0%}", f"{c['seconds_per_step']:.3g}", parts]))
    load = data.get("machine", {}).get("load_average", ["?"])[0]
    lines.append(f"\nKernel {data['cases'][0].get('kernel')}, matrix {data['cases'][0].get('matrix')}; "
                 f"1-min load average during the run {load:.1f} on {data['machine']['cpus']} cores.")
    return "\n".join(lines)


def contact_table(data: dict) -> str:
    """Contact search + force time per step against grain count, beside brute force."""
    head = ["grains", "boundary nodes", "s/step", "brute force s/step", "speed-up"]
    lines = [_row(head), _row(["---"] * len(head))]
    cases = list(data["cases"]) + ([data["peridem_like"]] if "peridem_like" in data else [])
    for c in cases:
        lines.append(_row([c["grains"], c["boundary_nodes"], f"{c['seconds_per_step']:.3g}",
                           f"{c['brute_force_seconds_per_step']:.3g}", f"{c['speedup_vs_brute_force']:.0f}x"]))
    return "\n".join(lines)


def force_overlap_table(data: dict) -> str:
    """The measured force-overlap curve of two meshed disks beside Hertz's exponents."""
    fo = data["force_overlap"]
    lines = [_row(["overlap (m)", "force (N per m of thickness)"]), _row(["---", "---"])]
    lines += [_row([f"{d:.3g}", f"{f:.4g}"]) for d, f in zip(fo["overlap_m"], fo["force_N"])]
    lines.append(f"\nFitted power law F ~ overlap^{fo['power_law_exponent']:.2f}; Hertz: 3/2 for spheres, "
                 "about 1 (with a logarithmic factor) for 2D cylinders. Node-to-node springs give a linear "
                 "law while one node pair touches and stiffen as more pairs enter Rc.")
    return "\n".join(lines)


def peridem_table(data: dict) -> str:
    """Steps/s and node-steps/s on PeriDEM's compression_large_set, against PeriDEM's own rate."""
    ref = data["peridem_node_steps_per_second_one_core"]
    head = ["ranks", "nodes", "bonds", "steps 0-1000: node-steps/s/core", "steps 1000-4000: node-steps/s/core",
            "all 4000: steps/s", "node-steps/s/core", "x PeriDEM (1 core)", "s/step (bonds / contact / rest)"]
    lines = [_row(head), _row(["---"] * len(head))]
    for c in data["cases"]:
        sp = c["split_seconds_per_step"]
        lines.append(_row([c["ranks"], c["nodes"], c["bonds"], f"{c['legs'][0]['node_steps_per_second_per_core']:.3g}",
                           f"{c['legs'][1]['node_steps_per_second_per_core']:.3g}", f"{c['steps_per_second']:.1f}",
                           f"{c['node_steps_per_second_per_core']:.3g}", f"{c['node_steps_per_second_per_core'] / ref:.1f}",
                           f"{sp['bond_operators']:.2g} / {sp['contact']:.2g} / {sp['rest']:.2g}"]))
    load = data["machine"]["load_average"][0]
    lines.append(f"\nPeriDEM: about {ref:.2g} node-steps/s on one core of this kind of machine; target 4x. "
                 f"1-min load average during the run {load:.1f} on {data['machine']['cpus']} cores.")
    return "\n".join(lines)


def paper_scene_table(data: dict) -> str:
    """The paper's 400 crosses with PD: rates serial and on 2 ranks, time to settle projected."""
    head = ["ranks", "nodes", "bonds", "dt (s)", "set-up (s)", "steps/s", "node-steps/s/core",
            "s/step (bonds / contact / rest)", "steps for 5.04 ms", "projected wall time"]
    lines = [_row(head), _row(["---"] * len(head))]
    for c in data["cases"]:
        sp = c["split_seconds_per_step"]
        lines.append(_row([c["ranks"], c["nodes"], c["bonds"], f"{c['dt']:.3g}", f"{c['setup_seconds']:.0f}",
                           f"{c['steps_per_second']:.1f}", f"{c['node_steps_per_second_per_core']:.3g}",
                           f"{sp['bond_operators']:.2g} / {sp['contact']:.2g} / {sp['rest']:.2g}",
                           f"{c['steps_to_settle']:,}", f"{c['projected_seconds_to_settle'] / 60:.0f} min"]))
    load = data["machine"]["load_average"][0]
    lines.append(f"\nThe first {data['cases'][0]['steps']} steps from the scene's start; 5.04 ms = the paper's 63,000 steps of 8e-8 s, a lower bound on the time to settle. "
                 f"1-min load average during the run {load:.1f} on {data['machine']['cpus']} cores.")
    return "\n".join(lines)


def rigid_vs_pd_table(data: dict) -> str:
    """The same settling scene with rigid and with PD grains: time to settle, height change, speed-up."""
    head = ["h (m)", "rigid: steps, dt, s (CPU s), settled at", "PD: steps, dt, s (CPU s), settled at",
            "height change rigid / PD", "speed-up to settle: wall (CPU)", "dt ratio x step-cost ratio"]
    lines = [_row(head), _row(["---"] * len(head))]

    def model(r: dict) -> str:
        cpu = f" ({r['cpu_seconds']:.0f})" if "cpu_seconds" in r else ""
        end = f"{r['simulated_time'] * 1e3:.2f} ms" if r["settled"] else "not settled"
        return f"{r['steps']:,}, {r['dt']:.3g} s, {r['seconds']:.0f} s{cpu}, {end}"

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
            cpu_cost = (pd["cpu_seconds"] / pd["steps"]) / (rigid["cpu_seconds"] / rigid["steps"])
            cost += f" (CPU {cpu_cost:.1f})"
        lines.append(_row([f"{c['mesh_size']:g}", model(rigid), model(pd),
                           f"{rigid['height_change'] * 1e3:.2f} / {pd_dh} mm", speed, cost]))
    sc = data["scene"]
    lines.append(f"\n{sc['grains']} crosses, g = {-sc['gravity']:g} m/s^2, restitution {sc['restitution']}, friction "
                 f"{sc['friction']}, settled = every grain's rigid-body KE below {sc['settle_tolerance']:g} J/m for "
                 f"{sc['settle_window'] * 1e3:g} ms; target {data['target_speedup']:.0f}x. CPU seconds are the "
                 f"process's own (one thread), robust to other jobs on the machine.")
    return "\n".join(lines)


TABLES = {"rigid_vs_pd": rigid_vs_pd_table, "pd": pd_table, "contact": contact_table, "force_overlap": force_overlap_table, "peridem": peridem_table,
          "paper_scene": paper_scene_table}


def update_readme(readme: Path = ROOT / "README.md") -> list[str]:
    """Rewrite every marked table whose JSON exists; returns the names updated."""
    text = readme.read_text()
    done = []
    for name, make in TABLES.items():
        path = RESULTS / f"{'contact' if name == 'force_overlap' else name}.json"
        pattern = re.compile(rf"(<!-- bench:{name} -->\n)(?:.*?\n)?(<!-- /bench:{name} -->)", re.S)
        if path.exists() and pattern.search(text):
            table = make(json.loads(path.read_text()))
            text = pattern.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text)
            done.append(name)
    readme.write_text(text)
    return done


if __name__ == "__main__":
    print("updated:", ", ".join(update_readme()) or "nothing")
