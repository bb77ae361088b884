"""Accuracy against cost: error against a converged float64 reference versus wall time per simulated
ms, for every integrator over a range of dt/t_c, per engine (platform and precision).

Writes ``<out>/accuracy<tag>.json`` and ``<out>/accuracy<tag>.png`` (error against cost, one line
per engine and integrator, the points along a line are the dt/t_c values). Usage::

    python scripts/bench_accuracy.py                                     # CPU here, minutes
    python scripts/bench_accuracy.py --engines CUDA:single CUDA:mixed CUDA:double --tag _h100

Cases (3 mm steel balls, Kuwabara-Kono e = 0.8 at 0.5 m/s):

* ``binary``: head-on impact of two balls at 0.5 m/s (no friction). Measured: restitution (exit
  over approach speed) and contact time (zero crossings of the sampled overlap, interpolated:
  :func:`vibro_openmm.validation.run_impact`). Cost: a second, fresh engine timed over the same
  number of steps in one call (best of 3 blocks after 3 warm-up steps, which compile the kernels),
  per simulated ms: for two particles it is the per-step overhead of the engine.
* ``bed``: about ``--bed-size`` balls of the full model (Coulomb 0.3, rolling 0.01) in a box
  vibrating at 30 Hz, 1 mm, under gravity, for ``--bed-ms`` ms. Measured from the boundary contact
  events: the mean impact speed v_n, the mean contact duration and the two-sample Kolmogorov-Smirnov
  distance of the v_n distribution to the reference's (and its p-value; ``vn_mean_rel_sem`` is the
relative standard error of the mean v_n). The bed is chaotic: trajectories at two
  time steps part after some ms, so its errors have a floor; ``reference_floor`` is the error of
  the reference at twice its dt. Cost: wall time per ms of the run after its first block of 1000
steps (which compiles the kernels), event drains and the engine's guard included.

Reference: the serial engine (float64) with ABM4 PECE at dt = t_c / ``--ref-divisor`` (binary) or
``--bed-ref-divisor`` (bed; its engine ``--ref-engine``, e.g. ``CUDA:double`` for a large bed).
Runs past a scheme's ``STABILITY_LIMIT`` are refused by the serial engine (recorded as
``refused``); the OpenMM engine runs them (its guard may stop them: recorded as ``failed``).
Units: mm, ms, m/s; cost s/ms.
"""

import argparse
import os
import sys
import time

import numpy as np
from scipy.stats import ks_2samp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib  # noqa: E402

from vibro_openmm.contact import ContactModel, PairProperties  # noqa: E402
from vibro_openmm.errors import UserError  # noqa: E402
from vibro_openmm.serial import INTEGRATORS  # noqa: E402
from vibro_openmm.validation import BALL_RADIUS, make_system, run_impact  # noqa: E402

SPEED = 0.5
BINARY_MODEL = (ContactModel("hertz_kuwabara_kono", "none"), PairProperties(0.8, 0.0))


def binary_system():
    """Two balls 2 um apart approaching at 0.5 m/s; (system, t_c in ms)."""
    r = BALL_RADIUS
    s = make_system([[-r - 0.001, 0.0], [r + 0.001, 0.0]],
                    [[0.5 * SPEED, 0.0], [-0.5 * SPEED, 0.0]], r, model=BINARY_MODEL[0],
                    properties=BINARY_MODEL[1], speed_ref=SPEED)
    return s, float(s.table.contact_time[0, 0])


def binary_run(spec, integrator, fraction):
    """Measure one binary impact; dict of restitution, contact_time (ms), steps, cost (s/ms)."""
    system, t_c = binary_system()
    dt = fraction * t_c
    eng = benchlib.make_engine(system, spec, integrator, dt)
    out = run_impact(eng, settle_steps=5, max_steps=int(20 / fraction) + 100)
    steps = int(round((eng.time - system.time) / dt))
    restitution = (eng.velocities[1, 0] - eng.velocities[0, 0]) / SPEED
    fresh = benchlib.make_engine(system, spec, integrator, dt)
    # best of 3 blocks after 3 warm-up steps (the first steps of a context compile its kernels)
    wall = benchlib.timed(fresh, steps, repeats=3, warmup=3)
    return eng, {"restitution": float(restitution), "contact_time": float(out["duration"]),
                 "steps": steps, "wall_s": wall, "cost_s_per_ms": wall / (steps * dt)}


def bed_run(spec, integrator, fraction, n, duration, block=1000):
    """Run the vibrating bed; (engine, dict of event arrays v_n, duration and the cost)."""
    system = benchlib.bed(n)
    t_c = float(np.nanmin(system.table.contact_time))
    dt = fraction * t_c
    eng = benchlib.make_engine(system, spec, integrator, dt)
    steps = int(round(duration / dt))
    v_n, dur = [], []
    block = min(block, max(1, steps // 4))
    first = min(block, steps)
    for done in range(0, steps, block):
        if done == first:  # the first block compiles the kernels: timed from the second on
            start = time.perf_counter()
        eng.step(min(block, steps - done))
        ev = eng.drain_events()
        v_n.append(ev["v_n"])
        dur.append(ev["duration"])
    timed_steps = steps - first
    wall = time.perf_counter() - start
    return eng, {"v_n": np.concatenate(v_n), "event_duration": np.concatenate(dur),
                 "steps": timed_steps, "wall_s": wall, "cost_s_per_ms": wall / (timed_steps * dt)}


def _rel(a, b):
    return float(abs(a - b) / abs(b))


def binary_errors(res, ref):
    """Relative errors of restitution and contact time against the reference."""
    return {"error_restitution": _rel(res["restitution"], ref["restitution"]),
            "error_contact_time": _rel(res["contact_time"], ref["contact_time"])}


def bed_errors(res, ref):
    """Errors of the event statistics against the reference run."""
    if len(res["v_n"]) == 0:
        return {"error_vn_mean": None, "error_duration_mean": None, "ks_vn": None}
    ks = ks_2samp(res["v_n"], ref["v_n"])
    return {"error_vn_mean": _rel(res["v_n"].mean(), ref["v_n"].mean()),
            "error_duration_mean": _rel(res["event_duration"].mean(),
                                        ref["event_duration"].mean()),
            "ks_vn": float(ks.statistic), "ks_vn_pvalue": float(ks.pvalue)}


def _summary(res):
    out = {k: v for k, v in res.items() if k not in ("v_n", "event_duration", "steps", "wall_s")}
    if "v_n" in res:
        out.update(n_events=int(len(res["v_n"])),
                   vn_mean=float(res["v_n"].mean()) if len(res["v_n"]) else None,
                   duration_mean=float(res["event_duration"].mean()) if len(res["v_n"]) else None,
                   # relative standard error of the mean v_n: mean errors below it are noise
                   vn_mean_rel_sem=float(res["v_n"].std(ddof=1) / np.sqrt(len(res["v_n"]))
                                         / res["v_n"].mean()) if len(res["v_n"]) > 1 else None)
    return out


def run_case(case, args):
    """All records of one case (reference first)."""
    runner = {"binary": lambda spec, integ, frac: binary_run(spec, integ, frac),
              "bed": lambda spec, integ, frac: bed_run(spec, integ, frac, args.bed_size,
                                                       args.bed_ms)}[case]
    errors = binary_errors if case == "binary" else bed_errors
    divisor = args.ref_divisor if case == "binary" else args.bed_ref_divisor
    ref_frac = 1.0 / divisor
    ref_spec = args.ref_engine if case == "bed" else "serial"
    ref_eng, ref = runner(ref_spec, "abm4_pece", ref_frac)
    _, half = runner(ref_spec, "abm4_pece", 2 * ref_frac)
    floor = errors(half, ref)
    records = [benchlib.record(f"accuracy_{case}_reference", ref_eng, ref_spec, ref["steps"],
                               ref["wall_s"], case=case, dt_over_tc=ref_frac, role="reference",
                               reference_floor=floor, **_summary(ref))]
    print(f"{case} reference dt = t_c/{divisor:g}: {_summary(ref)}; floor {floor}",
          flush=True)
    for spec in args.engines:
        for integ in args.integrators:
            for div in (args.divisors if case == "binary" or not args.bed_divisors
                        else args.bed_divisors):
                name = f"accuracy_{case}_{spec}_{integ}_tc/{div:g}"
                try:
                    eng, res = runner(spec, integ, 1.0 / div)
                except UserError as error:
                    plat, prec = benchlib.parse_engine(spec)
                    records.append({"name": name, "case": case, "platform": plat,
                                    "precision": prec, "integrator": integ, "dt_over_tc": 1.0 / div,
                                    "status": "refused" if "stability limit" in str(error)
                                    else "failed", "message": str(error)[:300]})
                    print(f"{name}: {records[-1]['status']}", flush=True)
                    continue
                except RuntimeError as error:  # the impact did not end
                    plat, prec = benchlib.parse_engine(spec)
                    records.append({"name": name, "case": case, "platform": plat,
                                    "precision": prec, "integrator": integ, "dt_over_tc": 1.0 / div,
                                    "status": "failed", "message": str(error)[:300]})
                    continue
                rec = benchlib.record(name, eng, spec, res["steps"], res["wall_s"], case=case,
                                      dt_over_tc=1.0 / div, status="ok", **_summary(res),
                                      **errors(res, ref))
                records.append(rec)
                shown = {k: round(v, 6) for k, v in rec.items()
                         if k.startswith(("error", "ks")) and v is not None}
                print(f"{name}: cost {rec['cost_s_per_ms']:.3g} s/ms, {shown}", flush=True)
    return records


def plot(records, path):
    """Error against cost, one panel per case, one line per engine and integrator."""
    plt = benchlib.pyplot()
    cases = [c for c in ("binary", "bed") if any(r.get("case") == c for r in records)]
    fig, axes = plt.subplots(1, len(cases), figsize=(6.5 * len(cases), 4.8), squeeze=False)
    measure = {"binary": ("error_restitution", "error_contact_time"),
               "bed": ("error_vn_mean", "error_duration_mean")}
    colours = {"abm4_pece": "C0", "abm4_pec": "C1", "verlet": "C2"}
    styles = ["-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1))]
    markers = "osD^v"
    for ax, case in zip(axes[0], cases):
        rows = [r for r in records if r.get("case") == case and r.get("status") == "ok"]
        engines = sorted({(r["platform"], r["precision"]) for r in rows})
        for key in sorted({(r["platform"], r["precision"], r["integrator"]) for r in rows}):
            pts = sorted((-r["dt_over_tc"], r["cost_s_per_ms"], max(r[m] for m in measure[case]))
                         for r in rows if (r["platform"], r["precision"], r["integrator"]) == key)
            _, x, y = zip(*pts)  # along the line dt falls
            k = engines.index(key[:2]) % len(styles)
            ax.plot(x, np.maximum(y, 1e-9), ls=styles[k], marker=markers[k], ms=3, lw=1,
                    color=colours.get(key[2], "k"), label=" ".join(key))
        ref = next(r for r in records if r.get("case") == case and r.get("role") == "reference")
        floor = max(ref["reference_floor"][m] for m in measure[case])
        ax.axhline(floor, color="grey", ls=":", lw=1, label="reference floor")
        if ref.get("vn_mean_rel_sem"):
            ax.axhline(ref["vn_mean_rel_sem"], color="grey", ls="--", lw=1,
                       label="standard error of the reference's mean v_n")
        ax.axhline(5e-3 if case == "binary" else 1e-2, color="k", ls="--", lw=1, label="target")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cost: wall s per simulated ms")
        ax.set_ylabel("relative error: max of " + ", ".join(measure[case]))
        ax.set_title(f"{case}: colour = integrator, line style = engine; along a line dt/t_c "
                     "falls (t_c/10 ... t_c/200)", fontsize=8)
        ax.legend(fontsize=6)
    benchlib.save_figure(fig, path)


def main(argv=None):
    """Run both cases and write the JSON and PNG files."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=["binary", "bed"], choices=["binary", "bed"])
    p.add_argument("--engines", nargs="+",
                   default=["serial", "CPU:mixed", "OpenCL:single", "OpenCL:mixed",
                            "OpenCL:double"])
    p.add_argument("--integrators", nargs="+", default=list(INTEGRATORS), choices=list(INTEGRATORS))
    p.add_argument("--divisors", type=float, nargs="+", default=[10, 20, 35, 50, 100, 200],
                   help="dt = t_c / divisor")
    p.add_argument("--bed-divisors", type=float, nargs="+", default=None,
                   help="dt = t_c / divisor of the bed case (default: --divisors)")
    p.add_argument("--ref-divisor", type=float, default=2000.0)
    p.add_argument("--bed-ref-divisor", type=float, default=400.0)
    p.add_argument("--ref-engine", default="serial",
                   help="engine of the bed reference (a double-precision one: serial, "
                        "CUDA:double, ...)")
    p.add_argument("--bed-size", type=int, default=100)
    p.add_argument("--bed-ms", type=float, default=1.0)
    p.add_argument("--bed-engines", nargs="+", default=None,
                   help="engines of the bed case (default: --engines)")
    p.add_argument("--out", default="benchmarks")
    p.add_argument("--tag", default="")
    args = p.parse_args(argv)
    records = []
    path = os.path.join(args.out, f"accuracy{args.tag}.json")
    engines = args.engines
    for case in args.cases:
        args.engines = engines if case == "binary" or not args.bed_engines else args.bed_engines
        records += run_case(case, args)
        benchlib.write_json(records, path)
    plot(records, os.path.join(args.out, f"accuracy{args.tag}.png"))


if __name__ == "__main__":
    main()
