"""Draw docs/design.png: the data path of a run, from the scene to the results.

Boxes are stages (with the modules that implement them), arrows the data handed on (docs/design.md).
Run:

    python3 scripts/figure_design.py [--out docs/design.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

#: (x, y, width, height, title, modules, colour) of each stage, in data coordinates.
STAGES = [
    (0.2, 6.6, 2.6, 1.1, "scene", "scene.py, schema.py\nTOML, units in key names", "0.9"),
    (3.4, 6.6, 3.0, 1.1, "section and geometry", "section.py, geometry/\ncontours, splines, segments", "0.9"),
    (7.0, 6.6, 2.8, 1.1, "DEMSystem", "system.py, contact.py, motion.py\nmedia + pseudo-particles", "0.9"),
    (0.2, 3.9, 3.0, 1.6, "serial engine", "serial/\nNumPy/SciPy, one core\nthe reference", "#fde2c4"),
    (3.6, 3.9, 6.2, 1.6, "OpenMM engine", "engine/ (builder, integrators, runner)\nplugin/: DEMContactForce, DEMAdamsIntegrator\n"
     "kernels Reference / CPU / OpenCL / CUDA", "#cfe2f3"),
    (0.2, 1.5, 3.0, 1.4, "contact events", "events.py\none per medium and\nbody surface contact", "0.9"),
    (3.6, 1.5, 3.4, 1.4, "statistics and technology", "technology/\nsegments, arc-length bins,\nbatch means, models", "0.9"),
    (7.4, 1.5, 2.4, 1.4, "results and report", "results.py, report.py\nresults.h5, summary.md,\nplots", "0.9"),
]

#: (from stage, to stage, label) of each arrow, stage indices into STAGES.
ARROWS = [(0, 1, "checked scene"), (1, 2, "bodies, media"), (2, 3, ""), (2, 4, "System, Context"),
          (3, 5, ""), (4, 5, "samples"), (5, 6, "events"), (6, 7, "tables")]


def _anchor(stage, side):
    x, y, w, h = stage[:4]
    return {"right": (x + w, y + h / 2), "left": (x, y + h / 2), "top": (x + w / 2, y + h),
            "bottom": (x + w / 2, y)}[side]


def draw(out):
    """Write the figure to ``out`` (PNG)."""
    fig, ax = plt.subplots(figsize=(9.0, 6.0))
    for x, y, w, h, title, modules, colour in STAGES:
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=colour, ec="0.3"))
        ax.text(x + w / 2, y + h - 0.22, title, ha="center", va="top", fontsize=10, weight="bold")
        ax.text(x + w / 2, y + h - 0.55, modules, ha="center", va="top", fontsize=7.5)
    for a, b, label in ARROWS:
        sa, sb = STAGES[a], STAGES[b]
        if abs(sa[1] - sb[1]) < 1e-9:                       # same row: left to right
            p, q = _anchor(sa, "right"), _anchor(sb, "left")
        else:                                               # next row down
            p = _anchor(sa, "bottom")
            q = _anchor(sb, "top")
            if b == 3:
                p = (sa[0] + 0.4, sa[1])
                q = (sb[0] + sb[2] - 0.4, sb[1] + sb[3])
        ax.annotate("", q, p, arrowprops=dict(arrowstyle="->", color="k", lw=1.2))
        if label:
            ax.text((p[0] + q[0]) / 2 + 0.08, (p[1] + q[1]) / 2 + 0.12, label, fontsize=7,
                    color="0.25", ha="center")
    ax.text(5.0, 0.9, "the job (job.py): settle, stiffen, vibrate, stream the statistics, checkpoint; "
            "batch/ packs sections, study/ runs many", ha="center", fontsize=7.5, color="0.25")
    ax.set_xlim(0.0, 10.0)
    ax.set_ylim(0.6, 8.0)
    ax.set_axis_off()
    ax.set_title("vibro-openmm: the data path of a run", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/design.png")
    draw(parser.parse_args().out)


if __name__ == "__main__":
    main()
