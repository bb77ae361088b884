"""Force-evaluation cost of the full DEM model (DEMContactForce) against a CustomNonbondedForce with
the elastic Hertz term alone, same system, same run, on one OpenMM platform (CUDA, OpenCL, ...).

The system is the rib-sized bed of the issue: by default 10,000 media (3 mm steel balls, radii
1.35-1.65 mm) in a dense random packing, settled in a box under a stepwise "gravity" and relaxed
(overlaps of a few 1e-2 R remain; discs closer than 5e-3 R are made to touch: about 2.5 contacts
per ball), the box's floor and side walls, up to the fill height, cut into 1,800 boundary
pseudo-particles (flat arcs of the segment length, docs/model.md 2a).

Cases, each timed per force evaluation (one evaluation per step of a CustomIntegrator that moves
the media by a negligible step, so the contact network stays):

- ``cnb_elastic``: CustomNonbondedForce, Hertz elastic energy 2/5 k1 delta^(5/2) of media pairs;
- ``plugin_fused``: DEMContactForce computing everything (Kuwabara-Kono, Coulomb, rolling), with a
  contact-event sample at every step;
- ``plugin_fused_no_sampling``: the same without event samples;
- ``plugin_split_plus_cnb``: DEMContactForce without the elastic term of media pairs, plus the
  CustomNonbondedForce, event samples at every step.

Usage::

    python scripts/bench_plugin_force.py --platform CUDA --precision mixed
    python scripts/bench_plugin_force.py --platform OpenCL --media 2000 --boundary 400

Writes JSON into benchmarks/ (default ``benchmarks/plugin_force_<platform>_<precision>.json``).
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
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchlib import STEEL_E_STAR as E_STAR, contact_force  # noqa: E402
from vibro_openmm.plugin import DEMContactForce  # noqa: E402


DENSITY = 7.8e-3
R_MEAN, R_SPREAD = 1.5, 0.15  # media radii R_MEAN +- R_SPREAD, mm
CONTACT_GAP = 5.0e-3  # discs closer than this fraction of R after settling touch
PACKING = 0.84  # area fraction of the settled bed, for the box width


def relax(pos, radius, width, iterations, drop, factor):
    """Settle discs in the box [0, width] x [0, inf): each iteration moves every disc down by
    ``drop(k)`` (mm) and pushes overlapping pairs apart by ``factor`` times the overlap each (a
    Jacobi step). Returns pos and the largest remaining overlap, mm."""
    reach = 2.0 * radius.max()
    worst = 0.0
    for k in range(iterations):
        pos[:, 1] -= drop(k)
        pairs = cKDTree(pos).query_pairs(reach, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        d = pos[i] - pos[j]
        dist = np.linalg.norm(d, axis=1)
        gap = dist - radius[i] - radius[j]
        over = gap < 0
        worst = float(-gap.min())
        push = (-factor * gap[over] / np.maximum(dist[over], 1e-12))[:, None] * d[over]
        np.add.at(pos, i[over], push)
        np.add.at(pos, j[over], -push)
        pos[:, 0] = np.clip(pos[:, 0], radius, width - radius)
        pos[:, 1] = np.maximum(pos[:, 1], radius)
    return pos, worst


def settled_bed(n_media, n_boundary, seed=1):
    """The benchmark system.

    Returns
    -------
    dict
        pos (N+M, 2), radius, mass, is_boundary, normal (body-frame normals), segment length s,
        number of media contacts.
    """
    rng = np.random.default_rng(seed)
    radius = rng.uniform(R_MEAN - R_SPREAD, R_MEAN + R_SPREAD, n_media)
    area = np.sum(np.pi * radius ** 2) / PACKING
    width = np.sqrt(2.0 * area)  # a bed twice as wide as high
    height = area / width
    pos = np.column_stack([rng.uniform(0, width, n_media), rng.uniform(0, 1.3 * height, n_media)])
    # Settle under a decreasing "gravity" step, then relax the overlaps left by the compression.
    pos, _ = relax(pos, radius, width, 300, lambda k: 0.02 * R_MEAN * (1.0 - k / 300.0), 0.5)
    pos, worst = relax(pos, radius, width, 500, lambda k: 0.0, 0.3)
    # Neighbours closer than CONTACT_GAP R touch: the radii grow by half of it.
    radius = radius * (1.0 + 0.5 * CONTACT_GAP)
    fill = float((pos[:, 1] + radius).max())
    # Contour: left wall (top to bottom), floor, right wall (bottom to top), cut into equal segments.
    length = 2.0 * fill + width
    s = length / n_boundary
    u = (np.arange(n_boundary) + 0.5) * s
    left, floor = u < fill, (u >= fill) & (u < fill + width)
    right = u >= fill + width
    points = np.zeros((n_boundary, 2))
    normals = np.zeros((n_boundary, 2))
    points[left] = np.column_stack([np.zeros(left.sum()), fill - u[left]])
    normals[left] = (1.0, 0.0)
    points[floor] = np.column_stack([u[floor] - fill, np.zeros(floor.sum())])
    normals[floor] = (0.0, 1.0)
    points[right] = np.column_stack([np.full(right.sum(), width), u[right] - fill - width])
    normals[right] = (-1.0, 0.0)
    # Centre the section on the origin (docs/design.md section 6, precision).
    all_pos = np.vstack([pos, points]) - [0.5 * width, 0.5 * fill]
    n = n_media + n_boundary
    contacts = cKDTree(pos).query_pairs(2.0 * radius.max(), output_type="ndarray")
    touching = np.linalg.norm(pos[contacts[:, 0]] - pos[contacts[:, 1]], axis=1) < \
        radius[contacts[:, 0]] + radius[contacts[:, 1]]
    # a flat arc's radius is its reach, half its length (docs/model.md 2a)
    return dict(pos=all_pos, radius=np.concatenate([radius, np.full(n_boundary, 0.5 * s)]),
                mass=np.concatenate([4.0 / 3.0 * np.pi * radius ** 3 * DENSITY, np.ones(n_boundary)]),
                is_boundary=np.arange(n) >= n_media,
                normal=np.vstack([np.zeros((n_media, 2)), normals]), s=s,
                media_contacts=int(touching.sum()),
                max_overlap_mm=worst + CONTACT_GAP * R_MEAN)


def elastic_cnb(bed, cutoff):
    """Hertz elastic energy of media pairs; boundary particles carry medium = 0."""
    cnb = openmm.CustomNonbondedForce(
        "medium1*medium2*0.4*k1*max(0, r1+r2-r)^2.5; k1=4/3*estar*sqrt(r1*r2/(r1+r2))")
    cnb.addGlobalParameter("estar", E_STAR)
    cnb.addPerParticleParameter("r")
    cnb.addPerParticleParameter("medium")
    for r, b in zip(bed["radius"], bed["is_boundary"]):
        cnb.addParticle([float(r), 0.0 if b else 1.0])
    cnb.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    cnb.setCutoffDistance(cutoff)
    return cnb


def integrator_for(bed, sample):
    """One force evaluation per step; media move by dt v (dt negligible), boundaries stay; the
    event sample time advances every step when ``sample``."""
    integrator = openmm.CustomIntegrator(1e-9)
    integrator.addPerDofVariable("move", 0.0)
    if sample:
        integrator.addGlobalVariable("t", 0.0)
        integrator.addComputeGlobal("t", "t+1e-4")
        integrator.addComputeGlobal(DEMContactForce.sampleTimeParameter(), "t")
    integrator.addComputePerDof("v", "v+dt*f/m*move")
    integrator.addComputePerDof("x", "x+dt*v*move")
    move = np.where(bed["is_boundary"][:, None], 0.0, [1.0, 1.0, 0.0])
    return integrator, move


def time_case(bed, forces, sample, platform, properties, evaluations, repeats):
    """Seconds per force evaluation: the median over ``repeats`` blocks of ``evaluations`` steps."""
    system = openmm.System()
    for m in bed["mass"]:
        system.addParticle(float(m))
    for f in forces:
        system.addForce(f)
    integrator, move = integrator_for(bed, sample)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform),
                             properties)
    integrator.setPerDofVariableByName("move", move.tolist())
    n = len(bed["mass"])
    context.setPositions(np.column_stack([bed["pos"], np.zeros(n)]))
    rng = np.random.default_rng(0)
    context.setVelocities(np.column_stack([rng.normal(0, 0.01, (n, 2)), rng.normal(0, 0.01, n)]))
    integrator.step(5)  # kernels compiled, neighbour list sized
    context.getState(getPositions=True)
    blocks = []
    for _ in range(repeats):
        start = time.perf_counter()
        integrator.step(evaluations)
        context.getState(getPositions=True)  # waits for the device
        blocks.append((time.perf_counter() - start) / evaluations)
    try:
        device = context.getPlatform().getPropertyValue(context, "DeviceName")
    except Exception:  # platforms without a DeviceName property (CPU, Reference)
        device = host.processor() or host.machine()
    return float(np.median(blocks)), f"{context.getPlatform().getName()}: {device}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--platform", default="CUDA", help="OpenMM platform (CUDA, OpenCL, CPU)")
    parser.add_argument("--precision", default="mixed", choices=("single", "mixed", "double"))
    parser.add_argument("--media", type=int, default=10000)
    parser.add_argument("--boundary", type=int, default=1800)
    parser.add_argument("--evaluations", type=int, default=1000, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=5, help="timed blocks (median reported)")
    parser.add_argument("--output", default=None, help="JSON file (default in benchmarks/)")
    args = parser.parse_args()
    bed = settled_bed(args.media, args.boundary)
    r_max = bed["radius"][:args.media].max()
    cnb_cutoff = 2.0 * r_max * 1.05
    dem_cutoff = max(cnb_cutoff, (r_max + 0.5 * bed["s"]) * 1.05)  # R + the arcs' reach
    half = np.where(bed["is_boundary"], 0.5 * bed["s"], 0.0)
    print(f"{args.media} media, {args.boundary} boundary pseudo-particles (s = {bed['s']:.3f} mm), "
          f"{bed['media_contacts']} media contacts "
          f"(largest overlap {bed['max_overlap_mm']:.3f} mm); "
          f"cutoffs CNB {cnb_cutoff:.3f} mm, DEM {dem_cutoff:.3f} mm")
    properties = {}
    if args.platform in ("CUDA", "OpenCL"):
        properties["Precision"] = args.precision
    # The split case puts the CNB in force group 1: a NonbondedUtilities force group has one cutoff.
    split_cnb = elastic_cnb(bed, cnb_cutoff)
    split_cnb.setForceGroup(1)
    cases = {
        "cnb_elastic": ([elastic_cnb(bed, cnb_cutoff)], False),
        "plugin_fused": ([contact_force(bed["radius"], bed["is_boundary"], bed["normal"], dem_cutoff, True, half_length=half)], True),
        "plugin_fused_no_sampling": ([contact_force(bed["radius"], bed["is_boundary"], bed["normal"], dem_cutoff, True, half_length=half)], False),
        "plugin_split_plus_cnb": ([contact_force(bed["radius"], bed["is_boundary"], bed["normal"], dem_cutoff, False, half_length=half), split_cnb], True),
    }
    results, device = {}, None
    for name, (forces, sample) in cases.items():
        seconds, device = time_case(bed, forces, sample, args.platform, properties,
                                    args.evaluations, args.repeats)
        results[name] = seconds
        print(f"{name:26s} {seconds * 1e6:10.1f} us per force evaluation", flush=True)
    ratios = {name: results[name] / results["cnb_elastic"] for name in results}
    for name, ratio in ratios.items():
        print(f"{name:26s} {ratio:6.2f} x cnb_elastic")
    record = {
        "what": "seconds per force evaluation (one CustomIntegrator step), rib-sized settled bed",
        "command": "python scripts/bench_plugin_force.py " + " ".join(
            f"--{k} {v}" for k, v in vars(args).items() if k != "output" and v is not None),
        "platform": device, "precision": args.precision, "media": args.media,
        "boundary": args.boundary, "media_contacts": bed["media_contacts"],
        "max_overlap_mm": bed["max_overlap_mm"],
        "segment_length_mm": bed["s"],
        "cutoff_cnb_mm": cnb_cutoff, "cutoff_dem_mm": dem_cutoff,
        "cpu": host.processor() or host.machine(), "cores": os.cpu_count(),
        "openmm": openmm.__version__, "seconds_per_evaluation": results,
        "ratio_to_cnb_elastic": ratios,
    }
    output = args.output or f"benchmarks/plugin_force_{args.platform.lower()}_{args.precision}.json"
    os.makedirs(os.path.dirname(output) or ".", exist_ok=True)
    with open(output, "w") as out:
        json.dump(record, out, indent=2)
    print("wrote", output)


if __name__ == "__main__":
    main()
