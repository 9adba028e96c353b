"""Statistics, tables and figures of the 400-grain entanglement study (:mod:`perifem.studies.bulk`).

* :func:`certified_table`: the certified inaccessibility bracket of each shape, nominal and of
  the contact-effective shape D + disk(Rc / 2), cached in a JSON file;
* :func:`shape_rows`: per shape and kind (settle or column), the mean of each measure over the
  settled replicates with its 95 % percentile-bootstrap interval, and the unsettled count;
* :func:`trend_tests`: Spearman's rank correlation of the shape means against I_eff (pooled and
  per family), permutation p-values, Holm-adjusted over every test of the table;
* :func:`paired_checks` and :func:`check_robustness`: the checks run from the main study's starts
  (e.g. 4 Kn), paired by replicate, and whether the largest change they show could move a trend;
* :func:`report`: ``runs.json``, ``summary.json`` and ``table.md``; :func:`write_figures`: the
  Figure-12-like panel (windowed height change against I_eff) and the measures' panels.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from perifem.studies.provenance import oldest_commit
from perifem.studies.statistics import bootstrap_ci, correlation_test, holm, spearman_range

__all__ = ["certified_table", "MEASURES", "shape_rows", "trend_tests", "paired_checks", "check_robustness",
           "small_study_comparison", "report", "write_figures"]

#: (kind, key, label) of the measures the study reads.
MEASURES = (
    ("settle", "window_height_change", "relative height change (windowed)"),
    ("settle", "packing_fraction_window", "settled packing fraction (windowed)"),
    ("settle", "coordination_number", "coordination number (Rc)"),
    ("settle", "coordination_number_rc125", "coordination number (1.25 Rc)"),
    ("settle", "coordination_number_force", "force-carrying coordination"),
    ("settle", "hull_overlap_pairs_per_grain", "hull-overlap pairs per grain"),
    ("column", "interlocked_pairs_per_grain", "interlocked pairs per grain (column pile)"),
    ("column", "locked_fraction", "locked grains (column pile)"),
    ("column", "locked_fraction_upper", "locked grains, undetermined counted locked (column pile)"),
    ("column", "locked_undetermined_fraction", "grains without a locking verdict (column pile)"),
    ("column", "column_height_ratio", "column height ratio (H/W = 1)"),
    ("column", "pullout_peak_weight", "pull-out peak force over grain weight, pile median (column pile)"),
    ("column", "pullout_work_weight", "pull-out work over grain weight x size, pile median (column pile)"),
)


def certified_table(entries: list, cache: Path, width: float = 1e-3) -> dict[str, dict]:
    """Per (shape, settings) entry, under the shape's label (with a control's suffix): ``I`` and
    ``I_eff`` (certified brackets asked to width ``width``; I_eff of the shape dilated by Rc / 2 in
    its own units) with their point estimates and seconds; computed once and kept in ``cache``."""
    from perifem.accessibility.certified import accessibility_certified_family

    table = json.loads(cache.read_text()) if cache.exists() else {}
    for sh, s in entries:
        key, offset = sh.label + s.label_suffix, s.contact_radius / 2 / s.size
        same = [table[k] for k in (key, sh.label) if k in table and table[k].get("offset") == offset
                and table[k].get("width") == width]
        if same:  # this shape at this offset is known (a check run of a main shape shares its values)
            table[key] = same[0]
            continue
        row = {"offset": offset, "width": width}
        for name, off in (("I", 0.0), ("I_eff", offset)):
            r = accessibility_certified_family(sh.family, sh.params, width=width, offset=off)
            row[name] = r.extra["bracket"]["inaccessibility"]
            row[f"{name}_estimate"] = r.extra["estimate"]["inaccessibility"]
            row[f"{name}_seconds"] = r.seconds
        table[key] = row
        cache.write_text(json.dumps(table, indent=1))
    return table


def _values(rows: list[dict], label: str, kind: str, key: str) -> np.ndarray:
    vals = [r.get(key) for r in rows if r["shape"] == label and r["kind"] == kind and r.get("settled")]
    return np.array([v for v in vals if v is not None and math.isfinite(v)], float)


def shape_rows(rows: list[dict], entries: list, acc: dict) -> list[dict]:
    """Per (shape, settings) entry: I, I_eff (bracket midpoints and brackets), and for each measure
    of :data:`MEASURES` its mean, 95 % bootstrap interval and count over the settled replicates;
    the counts of runs and of unsettled runs per kind."""
    out = []
    for sh, s in entries:
        label = sh.label + s.label_suffix
        row = {"shape": label, "family": sh.family, "value": sh.value, "variant": s.variant,
               "I": float(np.mean(acc[label]["I"])), "I_bracket": acc[label]["I"],
               "I_eff": float(np.mean(acc[label]["I_eff"])), "I_eff_bracket": acc[label]["I_eff"]}
        for kind in ("settle", "column"):
            mine = [r for r in rows if r["shape"] == label and r["kind"] == kind]
            row[f"{kind}_runs"] = len(mine)
            row[f"{kind}_unsettled"] = sum(1 for r in mine if not r.get("settled"))
        for kind, key, _ in MEASURES:
            v = _values(rows, label, kind, key)
            ci = bootstrap_ci(v) if len(v) >= 2 else None
            row[key] = {"mean": float(v.mean()) if len(v) else None, "n": int(len(v)),
                        "ci": [ci.low, ci.high] if ci is not None else None}
        out.append(row)
    return out


def trend_tests(table: list[dict], against: str = "I_eff") -> list[dict]:
    """Spearman's rho of each measure's shape means against ``against``, pooled over the families
    and per family, with permutation p-values and Holm's adjustment over all of them (the main
    study's shapes; controls are compared in their own table)."""
    table = [r for r in table if not r.get("variant")]
    tests = []
    for kind, key, label in MEASURES:
        for family in (None, "cross", "cshape", "pacman"):
            pts = [(r[against], r[key]["mean"]) for r in table
                   if (family is None or r["family"] == family) and r[key]["mean"] is not None]
            if len(pts) < 3 or len({x for x, _ in pts}) < 2 or len({y for _, y in pts}) < 2:
                continue  # too few shapes, or a constant measure (e.g. no interlocked pair anywhere): no test
            x, y = np.array(pts).T
            rho, p = correlation_test(x, y)
            tests.append({"measure": key, "label": label, "family": family or "all", "n": len(pts),
                          "spearman": rho, "p": p})
    if tests:
        for t, q in zip(tests, holm([t["p"] for t in tests])):
            t["p_holm"] = float(q)
    return tests


def _cell(m: dict) -> str:
    if m["mean"] is None:
        return "-"
    ci = f" [{m['ci'][0]:.3g}, {m['ci'][1]:.3g}]" if m["ci"] else ""
    return f"{m['mean']:.3g}{ci} (n={m['n']})"


def _bracket(pair) -> str:
    lo, hi = pair
    return f"{0.5 * (lo + hi):.4f} ± {0.5 * (hi - lo):.4f}"


def table_md(table: list[dict], tests: list[dict], meta: dict) -> str:
    """The study's table (shape means with 95 % intervals) and its trend tests, as markdown."""
    head = ["shape", "I", "I_eff", "runs (unsettled)"] + [label for _, _, label in MEASURES]
    lines = ["# Entanglement at 400 grains", "",
             f"{meta['grains']} rigid grains per settle pile, box {meta['width_grains']:g} outer diameters wide, "
             f"deposition start at bulk packing fraction {meta['phi0']:g}; column piles of H/W = "
             f"{meta['column_aspect']:g}, {meta['column_width_grains']:g} diameters wide. Means over the settled "
             "replicates with 95 % bootstrap intervals; I and I_eff are certified brackets (midpoint ± half "
             "the width; asked width 1e-3, the dilated shapes stop at the time limit). "
             + (f"The column piles' locking tests (in their settled, walled state) are measured again from "
                f"their final placements with the starting pixel halved {meta['lock_refine']} times "
                f"({meta.get('locked_measured', '?')} of the column piles so far; the locking columns read "
                "only those). " if meta.get("lock_refine") else "")
             + (f"Pull-out: {meta['pull_grains']} grains a pile, their centres nearest {meta['pull_depth']:g} grain "
                f"sizes below the highest one in the middle third, pulled up {meta['pull_distance']:g} sizes at "
                f"{meta['pull_speed']:g} m/s from the settled, walled column pile, the pile's {meta['pull_statistic']} "
                f"over them ({meta['pulled_piles']} piles so far). " if meta.get("pulled_piles") else "")
             + "Code "
             + str((meta.get("code") or {}).get("describe", "?")) + ".", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        runs = f"{r['settle_runs']} ({r['settle_unsettled']}) / {r['column_runs']} ({r['column_unsettled']})"
        lines.append("| " + " | ".join([r["shape"], _bracket(r["I_bracket"]), _bracket(r["I_eff_bracket"]), runs]
                                       + [_cell(r[key]) for _, key, _ in MEASURES]) + " |")
    lines += ["", "## Trends against I_eff (Spearman's rho of the shape means, permutation p, Holm-adjusted)", "",
              "| measure | family | n shapes | rho | p | p (Holm) |", "|---|---|---|---|---|---|"]
    for t in tests:
        lines.append(f"| {t['label']} | {t['family']} | {t['n']} | {t['spearman']:+.2f} | {t['p']:.3g} | "
                     f"{t['p_holm']:.3g} |")
    return "\n".join(lines) + "\n"


def _reference(sh, st, entries: list) -> str | None:
    """The label a check entry is paired with: the main study's shape for a check from its draws
    (``draws == ""``, e.g. the Kn check), the rigid twin from the same draws for a check of
    another grain model (the peridynamic check); None for the others."""
    if not st.variant:
        return None
    if st.draws == "":
        return sh.label
    if st.draws and st.model != "rigid":
        return next((sh.label + s2.label_suffix for sh2, s2 in entries
                     if sh2 == sh and s2.draws == st.draws and s2.model == "rigid"), None)
    return None


def paired_checks(rows: list[dict], entries: list) -> list[dict]:
    """For every check entry with a reference (the main study's runs from the same draws, e.g. the
    Kn check, or the rigid twin of the peridynamic check): per settle measure, the mean difference
    check - reference over the replicates both have, the number of pairs, and the reference's
    seed spread (sample standard deviation over its replicates) to set it against."""
    out = []
    for sh, st in entries:
        ref = _reference(sh, st, entries)
        if ref is None:
            continue
        for kind, key, label in MEASURES:
            if kind != "settle":
                continue
            main = {r["replicate"]: r.get(key) for r in rows if r["shape"] == ref and r["kind"] == kind}
            check = {r["replicate"]: r.get(key) for r in rows if r["shape"] == sh.label + st.label_suffix
                     and r["kind"] == kind}
            diffs = [check[k] - main[k] for k in sorted(set(main) & set(check))
                     if main[k] is not None and check[k] is not None]
            spread = [v for v in main.values() if v is not None]
            out.append({"shape": sh.label, "check": st.variant, "reference": ref, "measure": label,
                        "pairs": len(diffs), "mean_difference": float(np.mean(diffs)) if diffs else None,
                        "differences": diffs,
                        "main_seed_std": float(np.std(spread, ddof=1)) if len(spread) > 1 else None})
    return out


def checks_md(checks: list[dict]) -> str:
    """The table of :func:`paired_checks`."""
    if not checks:
        return ""
    lines = ["", "## Checks from the same starts (difference check - reference, paired by replicate)", "",
             "| shape | check | reference | measure | pairs | mean difference | reference seed spread (std) |",
             "|---|---|---|---|---|---|---|"]
    for c in checks:
        md = "-" if c["mean_difference"] is None else f"{c['mean_difference']:+.3g}"
        sd = "-" if c["main_seed_std"] is None else f"{c['main_seed_std']:.3g}"
        ref = c["reference"][len(c["shape"]):].strip(" ()") or "main"  # the variant of the reference
        lines.append(f"| {c['shape']} | {c['check']} | {ref} | {c['measure']} | {c['pairs']} | {md} | {sd} |")
    return "\n".join(lines) + "\n"


def check_robustness(table: list[dict], tests: list[dict], checks: list[dict]) -> list[dict]:
    """For every trend test whose measure a paired check measured (:func:`paired_checks`): the
    largest change of one replicate in any of the check's shapes, ``shift``, and the range of
    Spearman's rho the test's shape means can give when each is moved by up to ``shift``
    (:func:`perifem.studies.statistics.spearman_range`); ``sign_kept`` when every rho of that range
    has the measured rho's sign. The check's shapes stand for all (they are picked as the most
    sensitive ones, e.g. the deepest penetrations for the contact stiffness)."""
    table = [r for r in table if not r.get("variant")]
    out = []
    for check in sorted({c["check"] for c in checks}):
        for t in tests:
            diffs = [abs(d) for c in checks if c["check"] == check and c["measure"] == t["label"]
                     for d in c["differences"]]
            if not diffs:
                continue
            pts = [(r["I_eff"], r[t["measure"]]["mean"]) for r in table
                   if t["family"] in ("all", r["family"]) and r[t["measure"]]["mean"] is not None]
            x, y = np.array(pts).T
            lo, hi = spearman_range(x, y, max(diffs))
            out.append({"check": check, "measure": t["label"], "family": t["family"], "n": t["n"],
                        "spearman": t["spearman"], "shift": max(diffs), "spearman_range": [lo, hi],
                        "sign_kept": bool(lo * t["spearman"] > 0 and hi * t["spearman"] > 0)})
    return out


def robustness_md(rows: list[dict]) -> str:
    """The table of :func:`check_robustness`."""
    if not rows:
        return ""
    lines = ["", "## Could the checks move the trends? (every shape mean moved by up to the check's largest "
             "paired change)", "",
             "| check | measure | family | shapes | rho | largest change | rho range | sign kept |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lo, hi = r["spearman_range"]
        lines.append(f"| {r['check']} | {r['measure']} | {r['family']} | {r['n']} | {r['spearman']:+.2f} | "
                     f"{r['shift']:.3g} | {lo:+.2f} .. {hi:+.2f} | {'yes' if r['sign_kept'] else 'no'} |")
    return "\n".join(lines) + "\n"


#: 400-grain measure -> the 30-grain study's closest measure (its summary's ``hypothesis`` keys).
SMALL_STUDY = {"window_height_change": "relative_height_change", "packing_fraction_window": "packing_fraction",
               "hull_overlap_pairs_per_grain": "entangled_pairs_per_grain", "column_height_ratio": "column_height_ratio"}


def small_study_comparison(tests: list[dict], small_summary: Path) -> list[dict]:
    """For the measures both studies have, the pooled and per-family Spearman rho against I_eff
    here (shape means) and in the 30-grain study (its per-run trend; its own p), side by side."""
    if not small_summary.exists():
        return []
    small = json.loads(small_summary.read_text())["hypothesis"]["I_eff"]
    out = []
    for t in tests:
        key = SMALL_STUDY.get(t["measure"])
        other = small.get(key, {}).get(t["family"]) if key else None
        if other is None:
            continue
        out.append({"measure": t["label"], "family": t["family"], "rho_400": t["spearman"], "p_holm_400": t["p_holm"],
                    "rho_30": other["spearman"], "p_30": other["spearman_p"], "n_30": other["n"],
                    "same_sign": bool(np.sign(t["spearman"]) == np.sign(other["spearman"]))})
    return out


def comparison_md(rows: list[dict]) -> str:
    """The side-by-side table of :func:`small_study_comparison`."""
    if not rows:
        return ""
    lines = ["", "## Against the 30-grain study (lattice start, 3 seeds; its Spearman rho over runs)", "",
             "| measure | family | rho, 400 grains | p (Holm) | rho, 30 grains | p | same sign |",
             "|---|---|---|---|---|---|---|"]
    for c in rows:
        lines.append(f"| {c['measure']} | {c['family']} | {c['rho_400']:+.2f} | {c['p_holm_400']:.3g} | "
                     f"{c['rho_30']:+.2f} | {c['p_30']:.3g} | {'yes' if c['same_sign'] else 'no'} |")
    return "\n".join(lines) + "\n"


def _runs_code(rows: list[dict], report_code: dict | None) -> dict | None:
    """The code record of the study's results: that of its runs when they share one commit, else of
    the oldest of their commits (:func:`perifem.studies.provenance.oldest_commit`: the results are
    only as recent as their oldest run), flagged ``dirty`` when any run or the report came from a
    changed working tree; ``run_commits`` lists every commit the runs were made with."""
    codes = [r["code"] for r in rows if r.get("code")] or ([report_code] if report_code else [])
    if not codes:
        return None
    commits = sorted({c["commit"] for c in codes})
    oldest = oldest_commit(commits) if len(commits) > 1 else commits[0]
    first = next(c for c in codes if c["commit"] == oldest)
    return {**first, "dirty": any(c.get("dirty") for c in codes) or bool((report_code or {}).get("dirty")),
            "run_commits": commits}


def report(rows: list[dict], entries: list, acc: dict, meta: dict, out: Path,
           small_summary: Path | None = None) -> str:
    """Write ``runs.json``, ``summary.json`` and ``table.md`` into ``out`` for the (shape, settings)
    ``entries`` (the main study's and the controls'); return the table text. ``small_summary``: the
    30-grain study's summary.json, compared with where both have a measure."""
    table = shape_rows(rows, entries, acc)
    tests = trend_tests(table)
    compare = small_study_comparison(tests, small_summary) if small_summary is not None else []
    checks = paired_checks(rows, entries)
    robust = check_robustness(table, tests, checks)
    meta = {**meta}
    code = _runs_code(rows, meta.get("code"))
    (out / "runs.json").write_text(json.dumps({"code": code, "settings": meta, "runs": rows}, indent=1, default=float))
    (out / "summary.json").write_text(json.dumps({"code": code, "settings": meta, "shapes": table, "tests": tests,
                                                  "small_study": compare, "checks": checks,
                                                  "check_robustness": robust,
                                                  "accessibility": acc},
                                                 indent=1, default=float))
    text = table_md(table, tests, meta) + checks_md(checks) + robustness_md(robust) + comparison_md(compare)
    (out / "table.md").write_text(text)
    return text


def write_figures(rows: list[dict], entries: list, acc: dict, out: Path) -> None:
    """``figure12.png`` (windowed height change against I_eff, per family, replicates and means with
    95 % intervals) and ``measures.png`` (every measure of :data:`MEASURES` the same way), for the
    main study's entries (no controls)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = shape_rows(rows, [(sh, st) for sh, st in entries if not st.variant], acc)
    colours = {"cross": "tab:blue", "cshape": "tab:orange", "pacman": "tab:green"}

    def panel(ax, kind: str, key: str, label: str) -> None:
        for fam, c in colours.items():
            mine = sorted((r for r in table if r["family"] == fam and r[key]["mean"] is not None),
                          key=lambda r: r["I_eff"])  # the line follows I_eff
            for r in mine:
                v = _values(rows, r["shape"], kind, key)
                ax.plot(np.full(len(v), r["I_eff"]), v, ".", color=c, alpha=0.3, ms=4)
            if mine:
                x = [r["I_eff"] for r in mine]
                y = [r[key]["mean"] for r in mine]
                err = np.array([[m - r[key]["ci"][0], r[key]["ci"][1] - m] if r[key]["ci"] else [0, 0]
                                for r, m in zip(mine, y)]).T
                ax.errorbar(x, y, yerr=err, fmt="o-", color=c, capsize=3, label=fam)
        ax.set_xlabel("certified I_eff")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)

    fig, ax = plt.subplots(figsize=(5.5, 4))
    panel(ax, *MEASURES[0])
    ax.legend()
    ax.set_title("Height change against inaccessibility (400 grains)")
    fig.tight_layout()
    fig.savefig(out / "figure12.png", dpi=150)
    plt.close(fig)
    n_rows = math.ceil(len(MEASURES) / 3)
    fig, axes = plt.subplots(n_rows, 3, figsize=(13, 3.5 * n_rows))
    for ax, m in zip(axes.ravel(), MEASURES):
        panel(ax, *m)
    for ax in axes.ravel()[len(MEASURES):]:
        ax.axis("off")
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(out / "measures.png", dpi=120)
    plt.close(fig)
