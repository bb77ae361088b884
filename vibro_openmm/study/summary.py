"""The study's plots and ``summary.md``: the regimes compared, the tasks, the failures.

:func:`plot_comparison` draws the comparison table (coverage in %, intensity in W/mm^2, residual
stress in MPa, impact speed in m/s, problem areas in % of the part's length) as bar charts;
:func:`summary_markdown` writes the Markdown summary of a run (wall times in s).
"""

from pathlib import Path

import numpy as np


#: The regime comparison's panels: (column, title, factor on the value, unit).
COMPARED = (("coverage_mean", "mean coverage", 100.0, "%"),
            ("coverage_min", "lowest coverage", 100.0, "%"),
            ("intensity_mean", "mean impact intensity", 1.0, "W/mm^2"),
            ("residual_stress_mean", "mean residual stress", 1.0, "MPa"),
            ("mean_impact_speed", "mean normal impact speed", 1.0, "m/s"),
            ("problem_fraction", "part length in confirmed problem areas", 100.0, "%"))


def plot_comparison(comparison, path):
    """Bar charts of the regimes: coverage, intensity, residual stress, speed, problem areas."""
    from matplotlib.figure import Figure
    labels = list(comparison["regime"])
    fig = Figure(figsize=(max(8.0, 1.2 * len(labels) + 4), 9), dpi=100)
    x = np.arange(len(labels))
    for k, (col, title, factor, unit) in enumerate(COMPARED):
        ax = fig.add_subplot(3, 2, k + 1)
        values = factor * np.asarray(comparison[col], float)
        ax.bar(x, np.nan_to_num(values), color="tab:blue")
        for i in np.flatnonzero(~np.isfinite(values)):
            ax.text(i, 0.0, "no data", rotation=90, ha="center", va="bottom", fontsize=8,
                    color="0.4")
        if not np.isfinite(values).any():
            ax.set_ylim(0.0, 1.0)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(unit)
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)
    return [path]


def _fmt(v, factor=1.0):
    v = float(v)
    return "-" if not np.isfinite(v) else f"{factor * v + 0.0:.4g}"


def summary_markdown(study, tasks, records, comparison, plots, notes, wall_time, surfaces=()):
    """The study's ``summary.md``: tasks, failures, the regime comparison, the plots and the
    part's surface meshes (``surfaces``, paths of ``.vtu`` and ``.ply`` files)."""
    n_fail = sum(r["status"] == "failed" for r in records)
    lines = [f"# vibro-openmm study: {study.data['study']['name']}", "",
             f"{len(tasks)} tasks ({len({t.section for t in tasks})} sections x "
             f"{len({t.regime for t in tasks})} regimes): "
             f"{sum(r['status'] == 'done' for r in records)} run, "
             f"{sum(r['status'] == 'skipped' for r in records)} finished before, {n_fail} failed; "
             f"{wall_time:.1f} s wall.", "",
             "## Regimes compared", "",
             "Over the part's segments of every section of a regime (length-weighted means). "
             "Residual stress is negative when compressive; 'weakest' is the least compressive "
             "segment; the lowest coverage and the weakest residual stress are over the segments "
             "with at least technology.min_impacts impacts (fewer scatter too much), and so are "
             "the problem segments (unconfirmed ones in brackets).", "",
             "| regime | tasks | impacts | mean v_n, m/s | coverage mean, % | coverage min, % | "
             "intensity, W/mm^2 | residual stress mean, MPa | weakest, MPa | problem segments |",
             "| --- " * 10 + "|"]
    for k, label in enumerate(comparison["regime"]):
        c = {key: comparison[key][k] for key in comparison}
        lines.append(f"| {label} | {c['tasks_done']}/{c['tasks_done'] + c['tasks_failed']} | "
                     f"{c['impacts']} | {_fmt(c['mean_impact_speed'])} | "
                     f"{_fmt(c['coverage_mean'], 100)} | {_fmt(c['coverage_min'], 100)} | "
                     f"{_fmt(c['intensity_mean'])} | {_fmt(c['residual_stress_mean'])} | "
                     f"{_fmt(c['residual_stress_weakest'])} | {c['problem_segments']} "
                     f"({c['unconfirmed_problem_segments']}) |")
    if n_fail:
        lines += ["", "## Failed tasks", ""]
        for t, r in zip(tasks, records):
            if r["status"] == "failed":
                lines.append(f"- `{t.id}` (section {t.section}, regime {t.regime}): "
                             f"{r['error']} (tasks/{t.id}/error.txt)")
    lines += ["", "## Tasks", "",
              "| task | section | regime | status | wall, s | worker | device |",
              "| --- " * 7 + "|"]
    for t, r in zip(tasks, records):
        dev = "-" if r.get("device_index") is None else r["device_index"]
        page = "error.txt" if r["status"] == "failed" else "summary.md"
        lines.append(f"| [{t.id}](tasks/{t.id}/{page}) | {t.section} | {t.regime} | "
                     f"{r['status']} | {float(r.get('wall_time', 0.0)):.1f} | "
                     f"{r.get('worker', '-')} | {dev} |")
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    lines += ["", "## Plots", ""] + [f"- [{Path(p).name}]({Path(p).name})" for p in plots]
    if surfaces:
        lines += ["", "## The part's surface", "",
                  "Triangulated between the section planes, every technology parameter as point "
                  "data in the units of the results files (open the .vtu in ParaView, docs/"
                  "study.md):", ""] + [f"- [{Path(p).name}]({Path(p).name})" for p in surfaces]
    lines += [""]
    return "\n".join(lines)
