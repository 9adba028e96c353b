"""What the settling study reports: per-shape statistics over the seeds, the trends of each measure
against the inaccessibility, the table, the verdict worded from the numbers, and the plots.

The rows are those of :func:`perifem.studies.settling.settle_and_stand` with the shape's ``shape``
(label), ``family``, ``param``, ``value``, ``seed``, ``I`` and ``I_eff`` added. Statistics over the
seeds are mean and sample standard deviation (ddof = 1); the trends take every run as a point
(:func:`perifem.studies.statistics.trend`), so that the seeds' spread enters the slope's error.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from perifem.shapes import get_family
from perifem.studies.settling import DEG, GRAIN, Settings, Shape
from perifem.studies.statistics import mean_std, trend

__all__ = ["FAMILIES", "PAPER_TABLE2", "STATS", "HYPOTHESIS_MEASURES", "PLOTS", "aggregate", "hypothesis",
           "initial_packing_check", "significant", "table_md", "verdict_text", "report_md", "plot_measure",
           "draw_packings"]

#: Marker and colour of each family in the plots.
FAMILIES = {"cross": ("o", "tab:blue"), "cshape": ("s", "tab:orange"), "pacman": ("^", "tab:green")}
#: The paper's Table 2, by hook: (I, height change).
PAPER_TABLE2 = {0.5: (0.0078, 0.023), 0.75: (0.0166, 0.019), 1.0: (0.0473, 0.014)}
#: Measures averaged over the seeds.
STATS = ("height_change", "relative_height_change", "packing_fraction_initial", "packing_fraction",
         "coordination_number", "coordination_number_no_rattlers", "entangled_pairs_per_grain",
         "hull_overlap_fraction", "column_height_ratio", "column_height_ratio_p95", "column_spread",
         "column_outside_fraction", "seconds", "column_seconds", "steps", "deepest_penetration_ratio")
#: Measures whose trend with I and I_eff is tested.
HYPOTHESIS_MEASURES = ("relative_height_change", "height_change", "packing_fraction_initial", "packing_fraction",
                       "entangled_pairs_per_grain", "column_height_ratio", "column_height_ratio_p95",
                       "column_outside_fraction")
#: (measure, y label, file name, title) of each plot.
PLOTS = (("relative_height_change", "height change / initial height", "height_change.png", "Settling"),
         ("packing_fraction", "settled packing fraction", "packing_fraction.png", "Packing fraction"),
         ("entangled_pairs_per_grain", "entangled pairs per grain", "entangled_pairs.png", "Entanglement"),
         ("column_height_ratio", "column height / settled height (max node)", "column_collapse.png",
          "Free-standing column"),
         ("column_height_ratio_p95", "column height / settled height (95th percentile)", "column_collapse_p95.png",
          "Free-standing column"),
         ("column_spread", "spread of the grain positions, after / before", "column_spread.png",
          "Free-standing column"),
         ("column_outside_fraction", "fraction of grains outside the box footprint", "column_outside.png",
          "Free-standing column"))


def aggregate(runs: list[dict], shapes: list[Shape], acc: dict) -> list[dict]:
    """Per shape: its inaccessibilities (``acc``: :func:`~perifem.studies.settling.accessibility_table`)
    and the mean and std (``<measure>_std``) of every measure of :data:`STATS` over its runs."""
    rows = []
    for sh in shapes:
        mine = [r for r in runs if r["shape"] == sh.label]
        nominal = acc[sh.label]["nominal"]
        row = {"shape": sh.label, "family": sh.family, "param": sh.param, "value": sh.value, "runs": len(mine),
               "settled_runs": sum(bool(r["settled"]) for r in mine), "I": nominal["I"],
               "I_bracket": nominal["I_bracket"], "I_eff": acc[sh.label]["effective"]["I"], "A": nominal["A"]}
        for k in STATS:
            row[k], row[k + "_std"] = mean_std([r.get(k) for r in mine])
        rows.append(row)
    return rows


def _groups(runs: list[dict]) -> dict[str, list[dict]]:
    """All runs, then the runs of each family that has any."""
    groups = {"all": runs} | {f: [r for r in runs if r["family"] == f] for f in FAMILIES}
    return {f: rs for f, rs in groups.items() if rs}


def hypothesis(runs: list[dict], rows: list[dict]) -> dict:
    """``[x][measure][group]``: the trend of each measure of :data:`HYPOTHESIS_MEASURES` against
    x = I and I_eff over the runs, pooled ("all") and per family."""
    out: dict = {}
    for xkey in ("I", "I_eff"):
        by_shape = {r["shape"]: r[xkey] for r in rows}
        out[xkey] = {y: {f: trend([by_shape[r["shape"]] for r in rs], [r.get(y) for r in rs])
                         for f, rs in _groups(runs).items()} for y in HYPOTHESIS_MEASURES}
    return out


def initial_packing_check(runs: list[dict]) -> dict:
    """Trend of Δh/h0 against the initial packing fraction φ0, pooled and per family."""
    return {f: trend([r["packing_fraction_initial"] for r in rs], [r["relative_height_change"] for r in rs])
            for f, rs in _groups(runs).items()}


def significant(c: dict, sign: int, p: float = 0.05) -> bool:
    """Whether a trend has the given sign with Spearman p below ``p``."""
    return bool(np.isfinite(c["spearman"]) and np.sign(c["spearman"]) == sign and c["spearman_p"] < p)


def _fmt(mean: float, std: float, digits: int = 3) -> str:
    return "n/a" if not np.isfinite(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def table_md(rows: list[dict]) -> str:
    """The paper's Table 2, extended: every shape, every measure as mean ± std over the seeds."""
    head = ("| shape | I [bracket] | I_eff | Δh (mm) | Δh / h0 | φ0 | φ | Z (no rattlers) "
            "| entangled pairs / grain "
            "| column H / H_settled | column H95 / H95_settled | column spread | settled | paper I | paper Δh |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        paper = PAPER_TABLE2.get(r["value"]) if r["family"] == "cross" else None
        lo, hi = r["I_bracket"]
        lines.append(
            f"| {r['shape']} | {r['I']:.4f} [{lo:.4f}, {hi:.4f}] | {r['I_eff']:.4f} "
            f"| {_fmt(r['height_change'] * 1e3, r['height_change_std'] * 1e3, 2)} "
            f"| {_fmt(r['relative_height_change'], r['relative_height_change_std'])} "
            f"| {_fmt(r['packing_fraction_initial'], r['packing_fraction_initial_std'])} "
            f"| {_fmt(r['packing_fraction'], r['packing_fraction_std'])} "
            f"| {_fmt(r['coordination_number_no_rattlers'], r['coordination_number_no_rattlers_std'], 2)} "
            f"| {_fmt(r['entangled_pairs_per_grain'], r['entangled_pairs_per_grain_std'])} "
            f"| {_fmt(r['column_height_ratio'], r['column_height_ratio_std'])} "
            f"| {_fmt(r['column_height_ratio_p95'], r['column_height_ratio_p95_std'])} "
            f"| {_fmt(r['column_spread'], r['column_spread_std'], 2)} | {r['settled_runs']}/{r['runs']} "
            f"| {paper[0] if paper else ''} | {paper[1] if paper else ''} |")
    return "\n".join(lines) + "\n"


def _trend_tables(hyp: dict) -> list[str]:
    lines = []
    for xkey, by_y in hyp.items():
        fams = list(next(iter(by_y.values())))
        lines += [f"x = {xkey}:", "", "| measure | " + " | ".join(fams) + " |", "|---|" + "---|" * len(fams)]
        for y, cs in by_y.items():
            cells = []
            for f in fams:
                c = cs[f]
                cell = "n/a" if not np.isfinite(c["spearman"]) else f"{c['spearman']:+.2f} ({c['spearman_p']:.2g})"
                if y == "relative_height_change" and np.isfinite(c["slope"]):
                    cell += f"; slope {c['slope']:+.3f} ± {c['slope_se']:.3f} ({c['slope_p']:.2g})"
                cells.append(cell)
            lines.append(f"| {y} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _word(c: dict, down: str, up: str, flat: str) -> str:
    return down if significant(c, -1) else up if significant(c, +1) else flat


def _reading(hyp: dict) -> str:
    """Each measure's trend with I_eff and I (pooled and crosses), in words.

    Both heights are maximum node heights over the same width and grain area, so
    Δh/h0 = 1 - φ0/φ exactly: the relative height change is fixed by the initial packing
    fraction φ0 (set by the lattice, i.e. by the grain's circumscribed radius) and the settled
    one φ. Only φ carries the settling; the reading looks at both.
    """
    out = []
    for xkey in ("I", "I_eff"):
        h = hyp[xkey]
        for fam in ("all", "cross"):
            dh, f0 = h["relative_height_change"][fam], h["packing_fraction_initial"][fam]
            f1 = h["packing_fraction"][fam]
            ent, col = h["entangled_pairs_per_grain"][fam], h["column_height_ratio_p95"][fam]
            out.append(
                f"- {xkey}, {fam}: Δh/h0 {_word(dh, 'falls', 'rises', 'shows no significant trend')} with {xkey} "
                f"(ρ {dh['spearman']:+.2f}); the initial packing fraction φ0 "
                f"{_word(f0, 'falls', 'rises', 'has no trend')} with it (ρ {f0['spearman']:+.2f}), the settled φ "
                f"{_word(f1, 'falls', 'rises', 'has no significant trend')} (ρ {f1['spearman']:+.2f}); entangled "
                f"pairs per grain {_word(ent, 'fall', 'rise', 'show no trend')} (ρ {ent['spearman']:+.2f}); the "
                f"free-standing column keeps {_word(col, 'less', 'more', 'about the same')} of its height "
                f"(ρ {col['spearman']:+.2f}).")
    return ("Reading (Δh/h0 = 1 - φ0/φ exactly, both heights being maximum node heights: the settling itself is "
            "in φ; ρ with p < 0.05 called a trend):\n\n" + "\n".join(out))


def _verdict(hyp: dict, phi0: dict) -> str:
    """One paragraph: does the table's reading hold, and is it the settling or the initial packing."""
    h = hyp["I"]
    face = significant(h["relative_height_change"]["all"], -1)
    carried = [f for f, c in phi0.items() if significant(c, -1)]
    phi_down = [f for f in FAMILIES if f in h["packing_fraction"] and significant(h["packing_fraction"][f], -1)]
    tangle_down = significant(h["entangled_pairs_per_grain"]["all"], -1)
    column_down = significant(h["column_height_ratio_p95"]["all"], -1)
    text = ["Verdict: " + ("at face value the data follow the paper's Table 2 (Δh/h0 falls with I over all runs)."
                           if face else "Δh/h0 does not fall significantly with I over all runs.")]
    if carried:
        text.append(f"Δh/h0 follows the initial packing fraction φ0 of the lattice ({', '.join(carried)}), "
                    "which the shape sets through its circumscribed radius, not the settling.")
    text.append("The settled packing fraction " + (f"falls with I within {', '.join(phi_down)}." if phi_down else
                                                   "does not fall with I within any family."))
    if tangle_down or column_down:
        text.append("Entangled pairs per grain" + (" and the free-standing column height" if column_down else "")
                    + " fall with I: larger inaccessibility goes with less entanglement, not more.")
    supported = face and not carried and (phi_down or not tangle_down)
    text.append("The hypothesis 'larger inaccessibility, smaller height change' as an effect of entanglement is "
                + ("supported." if supported else "not supported by these data."))
    return " ".join(text)


def verdict_text(hyp: dict, rows: list[dict], phi0: dict) -> str:
    """The trend tables, the seed spread against the range of the shapes, the reading and the
    verdict, all from the numbers (``hyp``: :func:`hypothesis`, ``phi0``: :func:`initial_packing_check`)."""
    lines = ["Hypothesis (the paper's Table 2): larger inaccessibility, smaller height change. Every run is a "
             "point (n = seeds x shapes); Spearman rank correlation ρ (p) of each measure with I and I_eff, and "
             "for Δh/h0 the least-squares slope ± its standard error (p). A negative ρ/slope of the height change "
             "supports the hypothesis. n/a: x constant within the group (crosses below hook 0.875 all have I = 0).",
             "", *_trend_tables(hyp)]
    rel = [r["relative_height_change"] for r in rows]
    spread = np.nanmean([r["relative_height_change_std"] for r in rows])
    lines.append(f"Seed spread of Δh/h0 (mean std over shapes): {spread:.3f}; range of the shape means: "
                 f"{np.nanmax(rel) - np.nanmin(rel):.3f}.")
    cells = [f"{f} {c['spearman']:+.2f} ({c['spearman_p']:.2g})" for f, c in phi0.items() if np.isfinite(c["spearman"])]
    lines.append("Δh/h0 against the initial packing fraction φ0 (Spearman ρ, p): " + ", ".join(cells) + ".")
    return "\n".join(lines) + "\n\n" + _reading(hyp) + "\n\n" + _verdict(hyp, phi0) + "\n"


def _tag(r: dict) -> str:
    return f"{r['value'] / DEG:.0f}°" if r["param"] == "mouth" else f"h{r['value']:g}"


def plot_measure(rows: list[dict], key: str, ylabel: str, path: Path, title: str) -> None:
    """PNG of ``key`` (mean ± std over seeds) against I and I_eff, one marker per family."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, xkey, xlabel in zip(axes, ("I", "I_eff"), ("inaccessibility I (nominal shape)",
                                                         "I_eff (shape dilated by Rc/2)")):
        for fam, (marker, color) in FAMILIES.items():
            mine = [r for r in rows if r["family"] == fam]
            if mine:
                ax.errorbar([r[xkey] for r in mine], [r[key] for r in mine], yerr=[r[key + "_std"] for r in mine],
                            fmt=marker, color=color, capsize=3, label=fam, ls="none")
                for r in mine:
                    ax.annotate(_tag(r), (r[xkey], r[key]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(ylabel)
    axes[0].legend()
    fig.suptitle(title + " (mean ± std over seeds)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def draw_packings(shapes: list[Shape], s: Settings, folders: list[Path], path: Path) -> None:
    """PNG of the settled packing (top) and the column after the side walls went (bottom) of each
    shape's run folder (``folders``, one per shape)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import shapely
    from shapely import affinity

    fig, axes = plt.subplots(2, len(shapes), figsize=(3.0 * len(shapes), 3.4), squeeze=False, sharey=True)
    for j, (sh, base) in enumerate(zip(shapes, folders)):
        fam = get_family(sh.family)
        grain = affinity.scale(fam.make(fam.resolve(sh.params), resolution=64), s.size, s.size, origin=(0, 0))
        for i, csv in enumerate((base / f"final_{GRAIN}.csv", base / "column" / f"final_{GRAIN}.csv")):
            ax = axes[i, j]
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if csv.exists():
                for x, y, theta, _ in np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2):
                    p = affinity.translate(affinity.rotate(grain, theta, origin=(0, 0), use_radians=True), x, y)
                    ax.fill(*np.asarray(shapely.get_exterior_ring(p).coords).T * 1e3, lw=0.3, ec="k",
                            fc=FAMILIES[sh.family][1], alpha=0.7)
            ax.axhline(0, color="k", lw=0.8)
            if i == 0:
                ax.axvline(0, color="k", lw=0.8)
                ax.axvline(s.width * 1e3, color="k", lw=0.8)
                ax.set_title(sh.label.replace(" ", "\n"), fontsize=8)
            ax.set_xlim(-0.75 * s.width * 1e3, 1.75 * s.width * 1e3)
    axes[0, 0].set_ylabel("settled")
    axes[1, 0].set_ylabel(f"column, t = {s.column_time:g} s")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def report_md(rows: list[dict], runs: list[dict], s: Settings, hyp: dict, phi0: dict, seconds: float,
              seconds_accessibility: float) -> str:
    """The study's ``table.md``: the settings, :func:`table_md`, :func:`verdict_text` and the costs
    (``seconds``: this invocation's wall time, s)."""
    md = [f"# Settling study ({s.model} grains, {s.grains} per run, {s.seeds} seeds)", "",
          f"Box width {s.width * 1e3:g} mm, grain size {s.size * 1e3:g} mm, mesh size {s.mesh_size * 1e3:g} mm, "
          f"Rc {s.contact_radius * 1e3:.3g} mm, Kn {s.Kn:g} N/m^7, mu {s.friction}, e {s.restitution}, "
          f"g {s.gravity} m/s^2, settled: every grain slower than {s.settle_speed * 1e3:g} mm/s (KE) for "
          f"{s.settle_window} s (cap {s.t_end} s); column: floor only for {s.column_time} s. "
          f"Values: mean ± sample std over seeds. I: exact, nominal shape [rotation/arc bracket]; I_eff: shape "
          f"dilated by Rc/2. Paper columns: its Table 2 (coarse brute force; height change units unstated).", "",
          table_md(rows), verdict_text(hyp, rows, phi0),
          f"Simulation time summed over the {len(runs)} settling + {len(runs)} column runs: "
          f"{sum(r['seconds'] + r['column_seconds'] for r in runs) / 60:.1f} min (per settling run "
          f"{np.mean([r['seconds'] for r in runs]):.1f} s, per column run "
          f"{np.mean([r['column_seconds'] for r in runs]):.1f} s, from each run's summary.json, also when a run "
          f"was reused); this invocation: {seconds / 60:.1f} min wall, accessibility {seconds_accessibility:.0f} s."]
    return "\n".join(md) + "\n"
