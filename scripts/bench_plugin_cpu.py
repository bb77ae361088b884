"""Cost of one force evaluation of the DEM plugin on the CPU (and Reference) platform.

A settled-bed contact network: monodisperse 3 mm steel balls on a hexagonal lattice whose neighbours
overlap by 1e-3 R (six contacts per inner ball), in a container of floor and side walls cut into
boundary pseudo-particles. Timed per force evaluation (VerletIntegrator steps with a negligible
time step, one evaluation per step), in one run:

- ``cnb_elastic``: a CustomNonbondedForce with the Hertz elastic energy of media pairs alone;
- ``plugin_fused``: DEMContactForce computing everything (Kuwabara-Kono, Coulomb, rolling);
- ``plugin_split_plus_cnb``: DEMContactForce without the elastic term plus that CustomNonbondedForce.

Usage: ``python scripts/bench_plugin_cpu.py [--media 10000] [--boundary 1800] [--output FILE]``.
Units: mm, ms, g.
"""

import argparse
import json
import os
import platform as host
import sys
import time

import numpy as np
import openmm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchlib import STEEL_E_STAR as E_STAR, contact_force  # noqa: E402


RADIUS = 1.5
DENSITY = 7.8e-3
OVERLAP = 1.0e-3  # of R


def settled_bed(n_media, n_boundary, seed=1):
    """Positions (N+M, 2), radii, masses, boundary mask and body-frame normals of the bed."""
    rng = np.random.default_rng(seed)
    spacing = 2.0 * RADIUS * (1.0 - 0.5 * OVERLAP)
    cols = int(np.ceil(np.sqrt(n_media)))
    k = np.arange(n_media)
    row, col = k // cols, k % cols
    media = np.column_stack([col * spacing + 0.5 * spacing * (row % 2),
                             row * spacing * np.sqrt(3.0) / 2.0])
    # Walls at x = -g and x = x_max + g, floor at y = -g, with g = R (1 - overlap): contacts of the
    # outer balls. The contour (left wall down, floor, right wall up) is cut into equal segments s.
    gap = RADIUS * (1.0 - OVERLAP)
    left, right = -gap, media[:, 0].max() + gap
    height = media[:, 1].max()
    width = right - left
    s = (width + 2.0 * height) / n_boundary
    points, normals = [], []
    for u in (np.arange(n_boundary) + 0.5) * s:
        if u < height:
            points.append((left, height - u))
            normals.append((1.0, 0.0))
        elif u < height + width:
            points.append((left + u - height, -gap))
            normals.append((0.0, 1.0))
        else:
            points.append((right, u - height - width))
            normals.append((-1.0, 0.0))
    pos = np.vstack([media, points]) + np.vstack([rng.normal(0, 1e-5, media.shape),
                                                  np.zeros((n_boundary, 2))])
    n = n_media + n_boundary
    # flat arcs: a boundary row's radius is its reach, half the segment length (docs/model.md 2a)
    radius = np.concatenate([np.full(n_media, RADIUS), np.full(n_boundary, 0.5 * s)])
    mass = np.concatenate([np.full(n_media, 4.0 / 3.0 * np.pi * RADIUS ** 3 * DENSITY),
                           np.ones(n_boundary)])
    is_boundary = np.arange(n) >= n_media
    normal = np.vstack([np.zeros((n_media, 2)), normals])
    return pos, radius, mass, is_boundary, normal, s


def elastic_cnb(radius, n_media):
    """Hertz elastic energy of media pairs; boundary particles carry medium = 0 (an interaction
    group would do the same, but the CPU platform loops over all group pairs: O(N^2))."""
    cnb = openmm.CustomNonbondedForce(
        "medium1*medium2*0.4*k1*max(0, r1+r2-r)^2.5; k1=4/3*estar*sqrt(r1*r2/(r1+r2))")
    cnb.addGlobalParameter("estar", E_STAR)
    cnb.addPerParticleParameter("r")
    cnb.addPerParticleParameter("medium")
    for k, r in enumerate(radius):
        cnb.addParticle([r, 1.0 if k < n_media else 0.0])
    cnb.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    cnb.setCutoffDistance(2.0 * RADIUS * 1.05)
    return cnb


def time_evaluations(forces, pos, mass, platform, properties, evaluations):
    """Seconds per force evaluation: the fastest of 5 blocks of steps (the least disturbed by other
    jobs on the machine)."""
    system = openmm.System()
    for m in mass:
        system.addParticle(float(m))
    for f in forces:
        system.addForce(f)
    integrator = openmm.VerletIntegrator(1e-9)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform), properties)
    context.setPositions(np.column_stack([pos, np.zeros(len(pos))]))
    rng = np.random.default_rng(0)
    context.setVelocities(np.column_stack([rng.normal(0, 0.01, (len(pos), 2)), rng.normal(0, 0.01, len(pos))]))
    integrator.step(2)
    blocks = []
    for _ in range(5):
        start = time.perf_counter()
        integrator.step(evaluations)
        context.getState(getEnergy=False)  # waits for the platform to finish
        blocks.append((time.perf_counter() - start) / evaluations)
    return float(np.min(blocks))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--media", type=int, default=10000)
    parser.add_argument("--boundary", type=int, default=1800)
    parser.add_argument("--evaluations", type=int, default=50)
    parser.add_argument("--threads", type=int, default=os.cpu_count())
    parser.add_argument("--output", default="benchmarks/plugin_cpu.json")
    args = parser.parse_args()
    pos, radius, mass, is_boundary, normal, s = settled_bed(args.media, args.boundary)
    cutoff = max(2.0 * RADIUS, RADIUS + 0.5 * s) * 1.05
    half = np.where(is_boundary, 0.5 * s, 0.0)
    n = args.media
    from scipy.spatial import cKDTree
    contacts = len(cKDTree(pos[:n]).query_pairs(2.0 * RADIUS))
    print(f"{n} media, {args.boundary} boundary pseudo-particles, {contacts} media contacts")
    results = {}
    cpu = {"Threads": str(args.threads)}
    cases = {
        "cnb_elastic": lambda: [elastic_cnb(radius, n)],
        "plugin_fused": lambda: [contact_force(radius, is_boundary, normal, cutoff, True,
                                               half_length=half)],
        "plugin_split_plus_cnb": lambda: [contact_force(radius, is_boundary, normal, cutoff, False,
                                                        half_length=half),
                                          elastic_cnb(radius, n)],
    }
    for platform, properties, evaluations in (("CPU", cpu, args.evaluations),
                                              ("Reference", {}, max(5, args.evaluations // 5))):
        for name, make in cases.items():
            seconds = time_evaluations(make(), pos, mass, platform, properties, evaluations)
            results[f"{platform}/{name}"] = seconds
            print(f"{platform:9s} {name:24s} {seconds * 1e3:9.3f} ms per force evaluation", flush=True)
    # Thread scaling of the plugin on the CPU platform.
    seconds = time_evaluations(cases["plugin_fused"](), pos, mass, "CPU", {"Threads": "1"}, args.evaluations)
    results["CPU-1-thread/plugin_fused"] = seconds
    print(f"{'CPU':9s} {'plugin_fused, 1 thread':24s} {seconds * 1e3:9.3f} ms per force evaluation")
    for platform in ("CPU", "Reference"):
        ratio = results[f"{platform}/plugin_fused"] / results[f"{platform}/cnb_elastic"]
        print(f"{platform}: plugin_fused / cnb_elastic = {ratio:.2f}")
    record = {
        "what": "seconds per force evaluation (fastest of 5 blocks), settled hexagonal bed "
                "(docs/plugin.md)",
        "command": "python scripts/bench_plugin_cpu.py " + " ".join(
            f"--{k} {v}" for k, v in vars(args).items() if k != "output"),
        "media": args.media, "boundary": args.boundary, "media_contacts": contacts,
        "cpu_threads": args.threads,
        "cpu": host.processor() or host.machine(), "cores": os.cpu_count(),
        "openmm": openmm.__version__, "load_average_1min_after": os.getloadavg()[0],
        "seconds_per_evaluation": results,
    }
    os.makedirs(os.path.dirname(args.output) or ".", exist_ok=True)
    with open(args.output, "w") as out:
        json.dump(record, out, indent=2)
    print("wrote", args.output)


if __name__ == "__main__":
    main()
