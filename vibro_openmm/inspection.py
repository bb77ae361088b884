"""``vibro-openmm inspect``: what a scene holds before anything runs.

Counts of media and boundary pseudo-particles per body, fill and packing fraction, the smallest gap
at the start, the contact time and time step estimates, the parts of the model the scene needs (as
the OpenMM System builder would choose them), and optionally a picture of the section.
Units: mm, ms, m/s.
"""

import json
from pathlib import Path

import numpy as np

from . import loading
from .section import build_section, initial_overlaps
from .timestep import STABILITY_LIMIT


def _smallest_gap(system):
    """Smallest surface gap at the start, mm (negative: an overlap), over media pairs and walls."""
    worst = initial_overlaps(system, limit=-np.inf)
    return -worst[0][2] if worst else float("nan")


def describe(section):
    """A dict describing a built :class:`~vibro_openmm.section.Section`."""
    from .engine.builder import build_system
    scene, system = section.scene, section.system
    n = system.n_media
    bodies = []
    for body, seg, spec in zip(section.bodies, section.segments, scene.data["bodies"]):
        bodies.append({"name": body.name, "role": spec["role"], "material": spec["material"],
                       "segments": int(seg.count), "contour_length_mm": float(body.length),
                       "segment_length_mm": [float(seg.length.min()), float(seg.length.max())],
                       "curvature_per_mm": [float(seg.curvature.min()), float(seg.curvature.max())],
                       "corners": int(len(seg.vertex_turn))})
    bed = loading.measure_bed(section.bodies, system.positions[:n], system.radius[:n]) \
        if n and section.bodies else None
    scheme = scene.data["integrator"]["scheme"]
    return {
        "scene": scene.data["scene"]["name"], "source": scene.source,
        "media": {"count": n, "material": scene.data["media"]["material"],
                  "diameter_mm": [float(2 * system.radius[:n].min()),
                                  float(2 * system.radius[:n].max())] if n else None,
                  "placement": section.placement.method},
        "boundary_pseudo_particles": system.n_boundary, "bodies": bodies,
        "fill_height_mm": bed.fill_height if bed else None,
        "fill_fraction": bed.fill_fraction if bed else None,
        "packing_fraction": bed.packing_fraction if bed else None,
        "smallest_gap_mm": _smallest_gap(system) if n else None,
        "reference_speed_m_s": scene.reference_speed(),
        "contact_time_ms": section.contact_time, "time_step_ms": section.dt,
        "time_step_over_contact_time": section.dt / section.contact_time,
        "stability_limit_over_contact_time": STABILITY_LIMIT[scheme], "integrator": scheme,
        "model_parts": build_system(system).reasons,
    }


def picture(section, path):
    """PNG of the section: contours, boundary spheres' contact points, media discs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    system = section.system
    n = system.n_media
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.add_collection(PatchCollection([Circle(p, r) for p, r in zip(system.positions[:n],
                                                                     system.radius[:n])],
                                      facecolor="0.75", edgecolor="0.35", linewidth=0.2))
    for body in section.bodies:
        for c in body.contours:
            pts = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
            ax.plot(pts[:, 0], pts[:, 1], color="C0", linewidth=1.0)
    b = system.positions[n:]
    ax.plot(b[:, 0], b[:, 1], ".", color="C3", markersize=1.5, label="boundary pseudo-particles")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")
    ax.set_title(f"{section.scene.data['scene']['name']}: {n} media, {system.n_boundary} segments")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def _run(args):
    from .scene import load_scene
    section = build_section(load_scene(args.scene))
    info = describe(section)
    if args.picture:
        picture(section, args.picture)
        info["picture"] = str(args.picture)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"scene {info['scene']} ({info['source']})")
    m = info["media"]
    print(f"  media: {m['count']} {m['material']} balls, diameter {m['diameter_mm']} mm, "
          f"placed by {m['placement']}")
    for b in info["bodies"]:
        print(f"  body {b['name']} ({b['role']}, {b['material']}): {b['segments']} segments over "
              f"{b['contour_length_mm']:.1f} mm, curvature {b['curvature_per_mm'][0]:.3g} to "
              f"{b['curvature_per_mm'][1]:.3g} 1/mm, {b['corners']} convex corners and open ends")
    if info["fill_height_mm"] is not None:
        print(f"  fill height {info['fill_height_mm']:.1f} mm, fill fraction "
              f"{info['fill_fraction']:.3f}, packing fraction {info['packing_fraction']:.3f}")
    if info["smallest_gap_mm"] is not None:
        print(f"  smallest gap at the start {info['smallest_gap_mm']:.4g} mm")
    print(f"  contact time {info['contact_time_ms'] * 1e3:.3g} us at {info['reference_speed_m_s']:.3g}"
          f" m/s; time step {info['time_step_ms'] * 1e3:.3g} us = "
          f"{info['time_step_over_contact_time']:.3g} t_c ({info['integrator']} is stable to "
          f"{info['stability_limit_over_contact_time']:.3g} t_c)")
    print("  model: " + "; ".join(info["model_parts"]))
    if args.picture:
        print(f"  picture: {args.picture}")
    return 0


def register(subparsers):
    """Add the ``inspect`` subcommand."""
    p = subparsers.add_parser("inspect", help="counts, fill, gaps, time step and model of a scene")
    p.add_argument("scene", help="scene file (.toml) or a built-in scene name (demo)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--picture", type=Path, default=None, metavar="PNG",
                   help="also draw the section into this PNG file")
    p.set_defaults(func=_run)
