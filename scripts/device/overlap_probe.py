"""The largest overlap of the benchmark bed every few steps, media pairs and wall contacts apart.

On the H100 the 1e6-media bed of :func:`benchlib.bed` (CUDA, mixed, ABM4 PECE, native integrator)
reached an overlap of 0.01 R by t = 0.042 ms (bench_native's guard), while CPU and OpenCL (PoCL,
the same common kernels) stay at 0.0018 R over the same 210 steps: a difference of physics between
platforms. This script prints, every ``--every`` steps, the worst media-media overlap and the worst
media-wall overlap (fractions of R) with the height where each occurs, to locate it. Usage (from
the repository root)::

    python3 scripts/device/overlap_probe.py --media 1000000 --platform CUDA --steps 300 --every 25

Units: mm, ms.
"""

import argparse
import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import benchlib  # noqa: E402

from vibro_openmm.engine.runner import OpenMMEngine  # noqa: E402
from vibro_openmm.geometry.arcs import arc_contact  # noqa: E402


def worst_overlaps(engine):
    """(media-media, media-wall) worst overlaps as (fraction of R, height in mm); the walls are
    boundary arcs (docs/model.md 2a), their overlap R - g where an arc owns the ball."""
    s, x = engine.system, engine.positions
    m, r = s.n_media, s.radius
    tree = cKDTree(x[:m])
    pairs = tree.query_pairs(2.0 * r[:m].max(), output_type="ndarray")
    d = r[pairs[:, 0]] + r[pairs[:, 1]] - np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    k = int(np.argmax(d))
    normals = s.boundary_state(engine.time)[3]
    found = tree.sparse_distance_matrix(cKDTree(x[m:]), engine.force.getCutoffDistance(),
                                        output_type="ndarray")
    i, j = found["i"], found["j"]
    u = x[i] - x[m + j]
    touch, delta, _, _ = arc_contact(u[:, 0], u[:, 1], normals[j, 0], normals[j, 1],
                                     s.curvature[m + j], s.arc_start[m + j], s.arc_end[m + j],
                                     r[i])
    db = np.where(touch, delta, 0.0)
    kb = int(np.argmax(db))
    return (d[k] / r[pairs[k, 0]], x[pairs[k, 0], 1]), (db[kb] / r[i[kb]], x[i[kb], 1])


def main(argv=None):
    """Step the bed and print the worst overlaps every ``--every`` steps."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--media", type=int, default=1000000)
    p.add_argument("--platform", default="CUDA")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--every", type=int, default=25)
    args = p.parse_args(argv)
    t0 = time.time()
    engine = OpenMMEngine(benchlib.bed(args.media), "abm4_pece", platform=args.platform,
                          precision=None if args.platform in ("CPU", "Reference") else "mixed")
    print(f"built in {time.time() - t0:.0f} s: {engine.system.n_media} media, dt {engine.dt:g} ms, "
          f"overlap limit {engine.overlap_limit:g} R", flush=True)
    done = 0
    while done < args.steps:
        engine.integrator.step(args.every)
        done += args.every
        (media, y_media), (wall, y_wall) = worst_overlaps(engine)
        print(f"{done} steps, t = {engine.time:.4f} ms: media {media:.4f} R at y = {y_media:.1f} mm;"
              f" wall {wall:.4f} R at y = {y_wall:.1f} mm ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
