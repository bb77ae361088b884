"""Draw docs/contact_merge.png: what one contact of a medium with a body surface is.

Left: a ball on the joint of two flat boundary arcs of one body (docs/model.md 2a) touches one arc,
the one that owns it (the arcs are bounded by the contour's normal lines at their joints): one
pair, one normal force. Right: a ball in a concave corner of one body touches an arc of each
face: two pairs, merged into one contact whose force F is the vector sum of the two pair normal
forces (docs/model.md section 7). Run:

    python3 scripts/figure_contact_merge.py [--out docs/contact_merge.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

#: Ball radius, segment length (mm) and the overlap drawn (exaggerated so that it shows), mm.
RADIUS, SEGMENT, OVERLAP = 1.0, 2.0, 0.08


def draw_arcs(ax, points, normals, label):
    """Flat arcs of length SEGMENT at ``points`` (mm) with unit ``normals``: the arcs, their
    points P_j and joints."""
    for k, (p, n) in enumerate(zip(points, normals)):
        tau = np.array([-n[1], n[0]])
        ends = np.array([p - 0.5 * SEGMENT * tau, p + 0.5 * SEGMENT * tau])
        ax.plot(*ends.T, color="0.3", lw=3.0, solid_capstyle="butt",
                label=label if k == 0 else None)
        for m, e in enumerate(ends):                           # a tick across the contour
            tick = np.array([e - 0.15 * n, e + 0.15 * n])
            ax.plot(*tick.T, color="k", lw=1.2, label="joints" if k + m == 0 and label else None)
        ax.plot(*p, "o", color="0.3", ms=4, label="points $P_j$" if k == 0 and label else None)


def force_arrow(ax, at, force, colour, text, offset):
    """An arrow of ``force`` (drawn length, mm) from ``at`` with a label ``offset`` from its tip."""
    ax.annotate("", at + force, at, arrowprops=dict(arrowstyle="->", color=colour, lw=1.8))
    ax.text(*(at + force + offset), text, color=colour, fontsize=10)


def joint_panel(ax):
    """A ball resting on the joint of two flat arcs: one pair."""
    points = np.array([[-SEGMENT, 0.0], [0.0, 0.0], [SEGMENT, 0.0]]) + [0.5 * SEGMENT, 0.0]
    draw_arcs(ax, points, np.tile([0.0, 1.0], (3, 1)), "arcs $j-1, j, j+1$ of one body")
    ball = np.array([SEGMENT, RADIUS - OVERLAP])
    ax.axvline(SEGMENT, color="tab:green", lw=1.0, ls="--", label="ownership boundary")
    ax.add_patch(Circle(ball, RADIUS, fc="tab:orange", ec="k", lw=1.0, alpha=0.8, label="medium i"))
    force_arrow(ax, ball, np.array([0.0, 1.2]), "tab:red", r"$F = F_{n,ij}\, n_{ij}$",
                np.array([0.1, -0.1]))
    ax.set_title("On a joint: one arc owns the ball, one pair", fontsize=10)
    ax.set_xlim(-0.5, 4.5)
    ax.set_ylim(-0.8, 3.2)


def corner_panel(ax):
    """A ball in a concave corner of one body: a pair with each face, one contact."""
    floor = np.array([[0.5 * SEGMENT, 0.0], [1.5 * SEGMENT, 0.0]])
    wall = np.array([[0.0, 0.5 * SEGMENT], [0.0, 1.5 * SEGMENT]])
    draw_arcs(ax, floor, np.tile([0.0, 1.0], (2, 1)), None)
    draw_arcs(ax, wall, np.tile([1.0, 0.0], (2, 1)), None)
    ball = np.array([RADIUS - OVERLAP, RADIUS - OVERLAP])
    ax.add_patch(Circle(ball, RADIUS, fc="tab:orange", ec="k", lw=1.0, alpha=0.8))
    force_arrow(ax, ball, np.array([0.0, 0.9]), "tab:blue", r"$F_{n,ij}\, n_{ij}$",
                np.array([-0.3, 0.15]))
    force_arrow(ax, ball, np.array([0.9, 0.0]), "tab:blue", r"$F_{n,ik}\, n_{ik}$",
                np.array([0.05, -0.35]))
    force_arrow(ax, ball, np.array([0.9, 0.9]), "tab:red", r"$F = |\sum_j F_{n,ij}\, n_{ij}|$",
                np.array([0.05, 0.05]))
    ax.set_title("In a concave corner: two pairs, one contact", fontsize=10)
    ax.set_xlim(-0.8, 4.2)
    ax.set_ylim(-0.8, 3.2)


def draw(out):
    """Write the figure to ``out`` (PNG)."""
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 4.0))
    joint_panel(axes[0])
    corner_panel(axes[1])
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlabel("x, mm")
    axes[0].set_ylabel("y, mm")
    axes[0].legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/contact_merge.png")
    draw(parser.parse_args().out)


if __name__ == "__main__":
    main()
