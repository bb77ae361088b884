"""Draw docs/contact_merge.png: a ball on the joint of two segments is one contact.

The pseudo-particle spheres of two flat segments of one body (docs/model.md section 2a; their radius
is drawn smaller than flat_radius gives, so that their curvature shows), a ball resting on both, the
two pair normal forces and their vector sum F, the event's force. Run:

    python3 scripts/figure_contact_merge.py [--out docs/contact_merge.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402


def draw(out):
    """Write the figure to ``out`` (PNG)."""
    r, rb, s = 1.0, 2.5, 2.2                     # ball radius, sphere radius, segment length (mm)
    centres = np.array([[-s / 2, -rb], [s / 2, -rb]])
    y = -rb + np.sqrt((r + rb - 0.08) ** 2 - (s / 2) ** 2)   # ball centre, overlapping both
    ball = np.array([0.0, y])
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ax.axhline(0.0, color="0.6", lw=1.0, ls="--", label="contour")
    for k, c in enumerate(centres):
        ax.add_patch(Circle(c, rb, fc="0.85", ec="0.4", lw=1.0,
                            label="pseudo-particles j, j+1" if k == 0 else None))
        ax.plot(c[0], 0.0, "k|", ms=10, label="segment midpoints $P_j$" if k == 0 else None)
    ax.add_patch(Circle(ball, r, fc="tab:orange", ec="k", lw=1.0, alpha=0.8, label="medium i"))
    total = np.zeros(2)
    for k, c in enumerate(centres):
        n = (ball - c) / np.linalg.norm(ball - c)
        f = 0.9 * n
        total += f
        ax.annotate("", ball + f, ball, arrowprops=dict(arrowstyle="->", color="tab:blue", lw=1.5))
        ax.text(*(ball + f + np.array([0.1 * np.sign(n[0]), -0.25])),
                f"$F_{{n,i{'j' if k == 0 else 'j+1'}}}\\,n$", color="tab:blue", fontsize=10,
                ha="left" if n[0] > 0 else "right")
    ax.annotate("", ball + total, ball, arrowprops=dict(arrowstyle="->", color="tab:red", lw=2.0))
    ax.text(*(ball + total + np.array([0.1, 0.0])), r"$F = |\sum_j F_{n,ij}\, n_{ij}|$",
            color="tab:red", fontsize=11)
    ax.set_xlim(-3.5, 3.5)
    ax.set_ylim(-1.6, 3.4)
    ax.set_aspect("equal")
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")
    ax.set_title("One contact: the pairs (i, j) and (i, j+1) of one body merged")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/contact_merge.png")
    draw(parser.parse_args().out)


if __name__ == "__main__":
    main()
