"""Do the impact statistics depend on how the boundary is cut into segments? A measurement.

A vibrating bed of 134 soft balls (radii 0.9-1.1 R, R = 1.5 mm; E = 30 MPa, restitution 0.6,
friction 0.3, Hertz-Tsuji with Coulomb) in a box (flat floor and walls, body 0) around a fixed round
part (body 1, radius 10 mm), the box vibrating elliptically (0.3 x 0.7 mm at 30 Hz), run on the
OpenMM CPU platform for 12 s with the boundary cut into segments of 2R (one diameter, the default
length: the reference), R and 4R (half and double), each segment an arc of the contour
(docs/model.md section 2a: straight on the box, of the part's circle on the part).
The trajectories differ (the bed is chaotic), so the runs are independent samples of one process.
The reference cut is run again from another start (other radii and velocities drawn): the scatter
between two runs of one geometry, against which the cuts' differences are judged. Per body: the
impact rate per mm of contour, the mean normal impact speed, the mean contact
duration and the mean peak force of the impacts (contacts from 200 ms on with v_n >= 0.02 m/s),
each with its 95% half-width by batch means over the vibration periods
(`vibro_openmm.technology.batchmeans.batch_estimates`), and the ratio of each cut's value to the
reference's. Writes OUT/discretisation.json and the chart OUT/discretisation.png (the ratios with
the 95% half-widths of the ratio); benchmarks/README.md holds the current result.

    python3 scripts/bench_discretisation.py [--out benchmarks] [--duration-ms 12200] [--single-only]

First, as ``single`` in the JSON: one ball dropped at 0.1 m/s onto the flat wall of each cut, from
over a segment's middle to over a joint (:func:`single_impacts`): the contact law's own dependence
on the cut and on where the ball lands.

About 12 minutes on 2 cores at the default 12.2 s, four times that at 48.2 s.
"""

import argparse
import os
import platform
import time

import numpy as np

import benchlib

from vibro_openmm import __version__
from vibro_openmm.contact import ContactModel, Material, PairProperties, build_pair_table, \
    sphere_mass
from vibro_openmm.engine.runner import OpenMMEngine
from vibro_openmm.geometry.arcs import arc_lines
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.system import DEMSystem
from vibro_openmm.technology.batchmeans import batch_estimates
from vibro_openmm.validation import box_walls

RADIUS = 1.5                        # mm, the media's nominal radius R
GEL = Material("gel", 30.0, 0.3, 7.8e-3)
WIDTH, HEIGHT = 40.0, 60.0          # box, mm
PART, PART_Y = 10.0, -8.0           # round part: radius and centre height, mm
FREQUENCY = 0.03                    # 1/ms: 30 Hz, a period of 33.3 ms
SETTLE = 200.0                      # ms: impacts from SETTLE on are counted
MIN_SPEED = 0.02                    # m/s: slower contacts are not impacts
CUTS = (2.0, 1.0, 4.0)              # segment lengths in R: the reference (one diameter), half, double
REPLICA = -2.0                      # the reference cut from another start (rows with cut_R = -2)


def bed(spacing, seed=1):
    """The bed with its boundary cut into segments of about ``spacing`` mm, its media radii and
    start velocities drawn with ``seed``.

    Returns
    -------
    (DEMSystem, contour lengths of body 0 and body 1 in mm, time step in ms)
    """
    r = RADIUS
    walls = box_walls(WIDTH, HEIGHT, spacing)
    box, box_n = walls["points"] - [WIDTH / 2, HEIGHT / 2], walls["normals"]
    k = int(round(2 * np.pi * PART / spacing))
    angle = (np.arange(k) + 0.5) * 2 * np.pi / k
    part_n = np.column_stack([np.cos(angle), np.sin(angle)])
    part = np.array([0.0, PART_Y]) + PART * part_n
    # straight arcs on the box, arcs of the part's circle on the part: their joint lines are the
    # circle's radii, shared by neighbours
    curvature = np.concatenate([np.zeros(len(box)), np.full(k, -1.0 / PART)])
    start, end = arc_lines(curvature, np.concatenate([walls["half_length"],
                                                      np.full(k, np.pi * PART / k)]))
    pitch = 2.2 * r
    sites = np.array([(x, y) for y in np.arange(-27, 25, pitch)
                      for x in np.arange(-17, 17.1, pitch)])
    sites = sites[np.hypot(sites[:, 0], sites[:, 1] - PART_Y) > PART + 1.5 * r][:150]
    n, m_count = len(sites), len(box) + len(part)
    rng = np.random.default_rng(seed)
    radius = rng.uniform(0.9 * r, 1.1 * r, n)          # spread radii: the bed does not crystallise
    mass = float(sphere_mass(r, GEL.density))
    props = PairProperties(0.6, 0.3)
    table = build_pair_table([GEL], lambda i, j: props, ContactModel("hertz_tsuji", "coulomb"),
                             mass / 2, r / 2, 0.3)
    boundary = np.concatenate([box, part])
    system = DEMSystem(
        positions=np.concatenate([sites, boundary]),
        velocities=np.concatenate([rng.normal(0.0, 0.1, (n, 2)), np.zeros((m_count, 2))]),
        omega=np.zeros(n + m_count),
        radius=np.concatenate([radius, np.zeros(m_count)]),
        mass=np.concatenate([sphere_mass(radius, GEL.density), np.full(m_count, mass)]),
        type=np.zeros(n + m_count, int),
        is_boundary=np.arange(n + m_count) >= n,
        body=np.concatenate([np.full(n, -1), np.zeros(len(box), int), np.ones(len(part), int)]),
        segment=np.where(np.arange(n + m_count) >= n, np.arange(n + m_count) - n, -1),
        body_frame=np.concatenate([np.zeros((n, 2)), boundary]),
        normal_body=np.concatenate([np.zeros((n, 2)), box_n, part_n]),
        motions=[MotionLaw(translation=(Harmonic(FREQUENCY, (0.3, 0.7), (np.pi / 2, 0.0)),)),
                 MotionLaw()],
        table=table, gravity=(0.0, -9.80665e-3), curvature=np.concatenate([np.zeros(n), curvature]),
        arc_start=np.vstack([np.zeros((n, 4)), start]), arc_end=np.vstack([np.zeros((n, 4)), end]))
    return system, (2 * (WIDTH + HEIGHT), 2 * np.pi * PART), float(table.contact_time[0, 0]) / 40


def impacts(spacing, duration, seed=1):
    """The impacts of the bed cut at ``spacing`` mm (start drawn with ``seed``) over ``duration``
    ms, its contour lengths and the wall time of the run (s)."""
    system, lengths, dt = bed(spacing, seed)
    engine = OpenMMEngine(system, "abm4_pece", dt, platform="CPU")
    events, start = [], time.perf_counter()
    while engine.time < duration:
        engine.run(100.0)
        events.append(engine.drain_events())
    wall = time.perf_counter() - start
    ev = np.concatenate(events)
    return ev[(ev["t_start"] >= SETTLE) & (ev["v_n"] >= MIN_SPEED)], lengths, wall


def statistics(ev, length, duration):
    """Per quantity: (estimate, 95% half-width) by batch means over whole vibration periods."""
    period = 1.0 / FREQUENCY
    p = int((duration - SETTLE) // period)
    batch = np.floor((ev["t_start"] - SETTLE) / period).astype(int)
    keep = batch < p
    batch, ev = batch[keep], ev[keep]
    n = np.bincount(batch, minlength=p)[None, :]
    out = {}
    for name in ("v_n", "duration", "f_max"):      # each a ratio of batch sums to batch counts
        s = np.bincount(batch, weights=ev[name], minlength=p)[None, :]
        est = batch_estimates(n, s, np.zeros_like(s), period, [length])
        out["rate"] = (float(est["rate_density"][0]), float(est["rate_density_hw"][0]))
        out[name] = (float(est["mean_v_n"][0]), float(est["mean_v_n_hw"][0]))
    return out


def single_impacts(speed=0.1, offsets=6):
    """One ball of radius R dropped normally at ``speed`` (m/s) onto a flat wall of segments of
    R, 2R and 4R (straight arcs), no gravity, at lateral offsets from a segment's middle (u = 0)
    to a joint (u = 1), OpenMM Reference: per cut and offset, the contact's duration (ms) and peak
    force (N)."""
    r = RADIUS
    mass = float(sphere_mass(r, GEL.density))
    table = build_pair_table([GEL], lambda i, j: PairProperties(0.6, 0.3),
                             ContactModel("hertz_tsuji", "coulomb"), mass / 2, r / 2, 0.3)
    dt = float(table.contact_time[0, 0]) / 200
    out = {}
    for cut in CUTS:
        s = cut * r
        wall = np.column_stack([np.arange(-10, 11) * s, np.zeros(21)])
        m = len(wall)
        start, end = arc_lines(np.zeros(m + 1), np.r_[0.0, np.full(m, 0.5 * s)])
        rows = []
        for u in np.linspace(0.0, 1.0, offsets):
            pos = np.vstack([[u * s / 2, r + 0.01], wall])
            system = DEMSystem(
                positions=pos, velocities=np.vstack([[0.0, -speed], np.zeros((m, 2))]),
                omega=np.zeros(m + 1), radius=np.concatenate([[r], np.zeros(m)]),
                mass=np.full(m + 1, mass), type=np.zeros(m + 1, int),
                is_boundary=np.arange(m + 1) >= 1, body=np.concatenate([[-1], np.zeros(m, int)]),
                segment=np.concatenate([[-1], np.arange(m)]),
                body_frame=np.vstack([[0.0, 0.0], wall]),
                normal_body=np.vstack([[0.0, 0.0], np.tile([0.0, 1.0], (m, 1))]),
                motions=[MotionLaw()], table=table, gravity=(0.0, 0.0),
                curvature=np.zeros(m + 1), arc_start=start, arc_end=end)
            engine = OpenMMEngine(system, "abm4_pece", dt, platform="Reference")
            engine.run(1.5)
            [event] = engine.drain_events()
            rows.append({"offset": float(u), "duration": float(event["duration"]),
                         "f_max": float(event["f_max"])})
        out[str(cut)] = rows
    return out


def chart(rows, path):
    """Bar chart of each cut's ratio to the reference, per body and quantity, with the 95%
    half-width of the ratio (both runs' errors) and the 3% band."""
    plt = benchlib.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    quantities = ("rate", "v_n", "duration", "f_max")
    for b, ax in enumerate(axes):
        for k, cut in enumerate(CUTS[1:] + (REPLICA,)):
            x = np.arange(len(quantities)) + (k - 1.0) * 0.27
            sel = [r for q in quantities for r in rows
                   if r["body"] == b and r["quantity"] == q and r["cut_R"] == cut]
            ref = {r["quantity"]: r for r in rows if r["body"] == b and r["cut_R"] == CUTS[0]}
            ratio = np.array([r["ratio_to_reference"] for r in sel])
            err = ratio * np.hypot([r["half_width_95"] / r["value"] for r in sel],
                                   [ref[r["quantity"]]["half_width_95"] / ref[r["quantity"]]["value"]
                                    for r in sel])
            ax.bar(x, ratio - 1.0, 0.27, bottom=1.0, yerr=err, capsize=3,
                   label=f"segments of {cut:g} R" if cut > 0 else
                   f"segments of {-cut:g} R, another start")
        ax.axhspan(0.97, 1.03, color="0.9", zorder=0, label="within 3%")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(quantities)), ["rate\nper mm", "mean\nv_n", "mean\nduration",
                                                   "mean\npeak force"])
        ax.set_title(("box (flat walls)", "round part")[b])
        ax.set_ylim(0.85, 1.15)
    axes[0].set_ylabel(f"ratio to segments of {CUTS[0]:g} R")
    axes[0].legend(fontsize=8, loc="upper left")
    benchlib.save_figure(fig, path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks", help="directory of the JSON and the chart")
    parser.add_argument("--duration-ms", type=float, default=12200.0,
                        help="simulated time of each run, ms (the first 200 ms are not counted)")
    parser.add_argument("--single-only", action="store_true",
                        help="only the single impacts (OUT/discretisation_single.json, a minute)")
    args = parser.parse_args()
    single = single_impacts()
    for cut, rows in single.items():
        print(f"single impact, segments of {cut} R: " + ", ".join(
            f"u {r['offset']:.1f}: {r['duration']:.4f} ms {r['f_max']:.4f} N" for r in rows))
    if args.single_only:
        benchlib.write_json({"benchmark": "discretisation_single", "command":
                             "python3 scripts/bench_discretisation.py --single-only",
                             "version": __version__, "speed_m_s": 0.1, "single": single},
                            os.path.join(args.out, "discretisation_single.json"))
        return
    runs = {}
    # the three cuts from one start, and the reference cut again from another start (REPLICA):
    # the scatter between two runs of one geometry
    for cut, seed in [(c, 1) for c in CUTS] + [(REPLICA, 2)]:
        ev, lengths, wall = impacts(abs(cut) * RADIUS, args.duration_ms, seed)
        runs[cut] = {"wall_s": wall, "bodies": {b: statistics(ev[ev["body"] == b], lengths[b],
                                                              args.duration_ms) for b in (0, 1)}}
        print(f"segments of {abs(cut):g} R, seed {seed}: {wall:.0f} s", flush=True)
    print(f"{'body':>4s} {'quantity':>9s} {'cut':>5s} {'value':>11s} {'+-95%':>8s} {'/ ref':>7s}")
    rows = []
    for b in (0, 1):
        for q in ("rate", "v_n", "duration", "f_max"):
            ref = runs[CUTS[0]]["bodies"][b][q][0]
            for cut in CUTS + (REPLICA,):
                value, hw = runs[cut]["bodies"][b][q]
                rows.append({"body": b, "quantity": q, "cut_R": cut, "value": value,
                             "half_width_95": hw, "ratio_to_reference": value / ref})
                print(f"{b:4d} {q:>9s} {cut:5.1f} {value:11.5g} {100 * hw / value:7.2f}% "
                      f"{value / ref:7.4f}")
    command = "python3 scripts/bench_discretisation.py" + (
        "" if args.duration_ms == 12200.0 else f" --duration-ms {args.duration_ms:g}")
    record = {"benchmark": "discretisation", "command": command,
              "version": __version__, "host": platform.node(), "cpu": platform.processor(),
              "duration_ms": args.duration_ms, "units": {"rate": "1/(ms mm)", "v_n": "m/s",
                                                         "duration": "ms", "f_max": "N"},
              "wall_s": {str(c): runs[c]["wall_s"] for c in runs}, "rows": rows,
              "single": single}
    benchlib.write_json(record, os.path.join(args.out, "discretisation.json"))
    chart(rows, os.path.join(args.out, "discretisation.png"))


if __name__ == "__main__":
    main()
