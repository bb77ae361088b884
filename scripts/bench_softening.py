"""What softened moduli cost in accuracy and gain in speed: a measurement.

The scene (default scenes/small_bed.toml: 400 steel balls of 3 mm in a 60 mm U trough around a
small rib, circular 2 mm at 30 Hz) is run with ``contact.stiffness_scale`` = 1, 0.3, 0.1, 0.03 and
0.01 (docs/model.md section 8), each for the same simulated time, the events of the observation
window logged. Per scale and for the part:

* the impact statistics from the event log by batch means over the vibration periods
  (:func:`vibro_openmm.technology.batchmeans.batch_estimates`), each with its 95% half-width:
  impact rate per mm of contour, mean v_n, mean peak force, mean duration and mean slip work of
  the impacts (the statistics' impacts: v_n at least the run's impact threshold);
* the technology along the part (results.h5 /technology): the length-weighted means over the
  part's segments of coverage, dent depth, residual stress, and erosion and abrasion rates;
* the wall time of the vibration run and its time step.

The ratio of each value to the unscaled run's goes to OUT/softening<TAG>.json and the chart
OUT/softening<TAG>.png (ratios with the 95% half-width of the ratio, both runs' errors, against the
scale; the wall-time gain on a second axis); benchmarks/README.md holds the current result.

    python3 scripts/bench_softening.py [--scene scenes/small_bed.toml] [--duration-ms 1400]
        [--scales 1 0.3 0.1 0.03 0.01] [--platform CPU] [--jobs 1] [--settle-max-ms MS]
        [--out benchmarks] [--tag NAME]

The runs are independent (``--jobs`` of them at a time, one process each). At scale 1 the default
1,400 ms are about 7.7 million steps.
"""

import argparse
import os
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import openmm

import benchlib

from vibro_openmm import __version__
from vibro_openmm.job import JobOptions, min_impact_speed, run_job
from vibro_openmm.results import read_results
from vibro_openmm.scene import load_scene
from vibro_openmm.technology.batchmeans import batch_estimates

#: Event means charted, with their units.
MEANS = {"v_n": "m/s", "f_max": "N", "duration": "ms", "w_t": "mJ"}
#: Technology columns charted (length-weighted means over the part's segments).
TECHNOLOGY = ("coverage", "dent_depth", "residual_stress", "erosion_rate", "abrasion_rate")


def run_scale(scene_name, scale, duration, platform_name, settle_max_ms=None):
    """One run at ``scale``: its statistics, technology means, time step (ms) and wall time (s)."""
    scene = load_scene(scene_name)
    scene.data["contact"]["stiffness_scale"] = scale
    scene.data["output"]["event_log"] = True
    if settle_max_ms is not None:
        scene.data["run"]["settle_max_ms"] = settle_max_ms
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_job(scene, Path(tmp) / "run",
                          JobOptions(platform=platform_name, progress="quiet", duration=duration))
        res = read_results(summary.results)
    part = [k for k, b in enumerate(scene.data["bodies"]) if b["role"] == "part"]
    attrs = res.bins["attrs"]
    period, start = float(attrs["period"]), float(attrs["t_start"])
    threshold = min_impact_speed(scene)
    segs = res.segments
    on_part = np.isin(segs["body"], part)
    length = float(np.sum(segs["length"][on_part]))
    ev = res.events
    ev = ev[np.isin(ev["body"], part) & (ev["t_start"] >= start) & (ev["v_n"] >= threshold)]
    batches = int((summary.simulated_time - start) // period)
    batch = np.floor((ev["t_start"] - start) / period).astype(int)
    ev, batch = ev[batch < batches], batch[batch < batches]
    n = np.bincount(batch, minlength=batches)[None, :].astype(float)
    out = {}
    for name in MEANS:
        s = np.bincount(batch, weights=ev[name], minlength=batches)[None, :]
        est = batch_estimates(n, s, s, period, [length])          # a ratio of sums, as mean v_n
        out["rate_density"] = (float(est["rate_density"][0]), float(est["rate_density_hw"][0]))
        out[f"mean_{name}"] = (float(est["mean_v_n"][0]), float(est["mean_v_n_hw"][0]))
    weights = segs["length"][on_part]
    for name in TECHNOLOGY:
        column = np.asarray(segs[name], float)[on_part]
        ok = np.isfinite(column)
        out[name] = (float(np.sum(column[ok] * weights[ok]) / np.sum(weights[ok])), float("nan"))
    wall = summary.wall_time - summary.settle_wall_time
    return {"scale": scale, "dt_ms": float(res.provenance["dt"]), "wall_s": wall,
            "steps": summary.steps, "batches": batches, "impacts": int(n.sum()),
            "values": out}


def chart(record, path):
    """Ratio to the unscaled run against the scale, one panel per group, and the wall-time gain."""
    plt = benchlib.pyplot()
    runs = record["runs"]
    ref = next(r for r in runs if r["scale"] == 1.0)
    scales = np.array([r["scale"] for r in runs])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    groups = (("impact statistics", ["rate_density"] + [f"mean_{m}" for m in MEANS]),
              ("technology (part means)", list(TECHNOLOGY)))
    for ax, (title, names) in zip(axes, groups):
        for k, name in enumerate(names):
            value = np.array([r["values"][name][0] for r in runs])
            hw = np.array([r["values"][name][1] for r in runs])
            v0, h0 = ref["values"][name]
            if not np.isfinite(v0) or v0 == 0:       # nothing to compare with (no erosion, say)
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = value / v0
                err = ratio * np.hypot(hw / value, h0 / v0)
            x = scales * (1.0 + 0.04 * (k - len(names) / 2))
            ax.errorbar(x, ratio, yerr=np.nan_to_num(err), marker="o", ms=4, capsize=3,
                        label=name)
        ax.axhspan(0.95, 1.05, color="0.9", zorder=0, label="within 5%")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("stiffness_scale")
        ax.set_ylabel("ratio to the real moduli")
        ax.set_title(title)
        ax.legend(fontsize=7)
    gain = np.array([ref["wall_s"] / r["wall_s"] for r in runs])
    axes[2].plot(scales, gain, "o-", label="measured")
    axes[2].plot(scales, scales ** -0.4, "k--", lw=0.8, label="s^(-2/5)")
    axes[2].set_xscale("log")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("stiffness_scale")
    axes[2].set_ylabel("wall-time gain for the same simulated time")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{record['scene']}: {record['duration_ms']:g} ms each on {record['platform']}")
    benchlib.save_figure(fig, path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="scenes/small_bed.toml",
                        help="scene file, or a built-in scene name (demo)")
    parser.add_argument("--settle-max-ms", type=float, default=None,
                        help="longest settling, ms (default: the scene's run.settle_max_ms)")
    parser.add_argument("--duration-ms", type=float, default=1400.0,
                        help="simulated vibration time of every run, ms")
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.3, 0.1, 0.03, 0.01])
    parser.add_argument("--platform", default="CPU", help="OpenMM platform of the runs")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time")
    parser.add_argument("--out", default="benchmarks", help="directory of the JSON and the chart")
    parser.add_argument("--tag", default="", help="suffix of the file names (softening<TAG>.json)")
    args = parser.parse_args()
    if 1.0 not in args.scales:
        parser.error("--scales must include 1 (the reference)")
    start = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    runs = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_scale, args.scene, scale, args.duration_ms, args.platform,
                               args.settle_max_ms) for scale in args.scales]
        for future in as_completed(futures):       # each run kept as it ends
            runs.append(future.result())
            print(f"scale {runs[-1]['scale']:g}: {runs[-1]['wall_s']:.0f} s", flush=True)
            benchlib.write_json({"partial": True, "runs": runs},
                                os.path.join(args.out, f"softening{args.tag}.partial.json"))
    runs.sort(key=lambda r: -r["scale"])
    ref = next(r for r in runs if r["scale"] == 1.0)
    print(f"{'scale':>6s} {'dt us':>7s} {'wall s':>7s} {'gain':>6s}  ratio to scale 1 (+-95%)")
    for r in runs:
        r["ratio_to_reference"] = {k: v[0] / ref["values"][k][0] if ref["values"][k][0] else
                                   float("nan") for k, v in r["values"].items()}
        r["wall_gain"] = ref["wall_s"] / r["wall_s"]
        print(f"{r['scale']:6g} {1e3 * r['dt_ms']:7.3g} {r['wall_s']:7.0f} {r['wall_gain']:6.2f}  "
              + " ".join(f"{k} {v:.3f}" for k, v in r["ratio_to_reference"].items()), flush=True)
    record = {"benchmark": "softening", "command": "python3 scripts/bench_softening.py "
              f"--scene {args.scene} --duration-ms {args.duration_ms:g} --platform {args.platform} "
              f"--jobs {args.jobs}" + (f" --settle-max-ms {args.settle_max_ms:g}"
                                       if args.settle_max_ms is not None else ""), "version": __version__, "host": platform.node(),
              "cpu": benchlib.cpu_model(), "openmm": openmm.__version__,
              "platform": args.platform, "scene": args.scene,
              "duration_ms": args.duration_ms, "wall_s": time.perf_counter() - start,
              "units": {"rate_density": "1/(ms mm)", **{f"mean_{k}": v for k, v in MEANS.items()},
                        "coverage": "", "dent_depth": "mm", "residual_stress": "MPa",
                        "erosion_rate": "mm/ms", "abrasion_rate": "mm/ms"},
              "runs": runs}
    benchlib.write_json(record, os.path.join(args.out, f"softening{args.tag}.json"))
    os.remove(os.path.join(args.out, f"softening{args.tag}.partial.json"))
    chart(record, os.path.join(args.out, f"softening{args.tag}.png"))


if __name__ == "__main__":
    main()
