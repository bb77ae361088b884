"""Speed of the native ABM4 integrator (DEMAdamsIntegrator) beside the CustomIntegrator.

The benchlib bed (:func:`benchlib.bed`): about 10,000 3 mm steel balls, Kuwabara-Kono, Coulomb
friction 0.3 and rolling resistance (so media spins are integrated), gravity, a box of wall
pseudo-particles vibrating at 30 Hz. Both implementations run ABM4 PECE and PEC on one platform
(CPU by default; ``--platform OpenCL`` or ``CUDA`` with ``--precision``) in the same process, on the
same System and time step (the contact-time default); the fastest of ``--repeats`` blocks is kept
(each block ends by reading the positions back, so queued device work is inside it). After the
timing both runs are stepped from the same start for ``--check-steps`` steps and their largest
relative position difference is recorded (``--check-steps 0``: no check, for large beds). The
cost of one force evaluation alone (``getState(getForces=True)``, which always recomputes) gives
the floor of each scheme: PECE evaluates twice per step, PEC once (``force_floor_steps_per_s``).

Usage: ``python scripts/bench_native.py [--platform CPU|OpenCL|CUDA] [--precision mixed]
[--media 10000] [--steps 200] [--threads N] [--output benchmarks/native_<platform>.json]``;
the chart goes next to the JSON (``.png``).
Units: mm, ms, g; wall times in s.
"""

import argparse
import gc
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib  # noqa: E402

from vibro_openmm.engine.runner import OpenMMEngine  # noqa: E402


def engine(system, scheme, impl, args):
    """An OpenMMEngine on the chosen platform with the given integrator implementation."""
    import openmm
    if args.threads and args.platform == "CPU":
        cpu = openmm.Platform.getPlatformByName("CPU")
        cpu.setPropertyDefaultValue("Threads", str(args.threads))
    precision = None if args.platform in ("CPU", "Reference") else args.precision
    e = OpenMMEngine(system, scheme, platform=args.platform, precision=precision,
                     integrator_impl=impl)
    assert e.native == (impl == "native"), e.reasons
    return e


def force_seconds(e, evaluations=20):
    """Fastest of 3 blocks of the time (s) of one force evaluation of the engine's context."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(evaluations):
            e.context.getState(getForces=True)
        best = min(best, (time.perf_counter() - start) / evaluations)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--media", type=int, default=10000)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--check-steps", type=int, default=100)
    parser.add_argument("--threads", type=int, default=0, help="CPU threads (0: OpenMM default)")
    parser.add_argument("--platform", default="CPU", choices=("CPU", "OpenCL", "CUDA"))
    parser.add_argument("--precision", default="mixed", choices=("single", "mixed", "double"),
                        help="OpenCL/CUDA precision (CPU: always mixed)")
    parser.add_argument("--output", default=None,
                        help="JSON records (default benchmarks/native_<platform>.json)")
    args = parser.parse_args()
    output = args.output or f"benchmarks/native_{args.platform.lower()}.json"
    system = benchlib.bed(args.media)
    records = []
    tag = args.platform.lower()
    for scheme in ("abm4_pece", "abm4_pec"):
        for impl in ("native", "custom"):
            e = engine(system, scheme, impl, args)
            wall = benchlib.timed(e, args.steps, repeats=args.repeats)
            per_force = force_seconds(e)
            floor = 1.0 / ((2 if scheme == "abm4_pece" else 1) * per_force)
            extra = {"integrator_impl": impl, "cpu_count": os.cpu_count(),
                     "force_evaluation_s": per_force, "force_floor_steps_per_s": floor}
            if args.platform == "CPU":
                extra["threads"] = e.context.getPlatform().getPropertyValue(e.context, "Threads")
            rec = benchlib.record(f"native_{tag}_{scheme}_{impl}", e,
                                  f"{args.platform}:{e.precision}", args.steps, wall, **extra)
            records.append(rec)
            del e  # free the context before the next is made (live ones slowed later runs on PoCL)
            gc.collect()
            print(f"{scheme:10s} {impl:7s} {rec['particle_steps_per_s']:.3g} particle-steps/s "
                  f"({rec['steps_per_s']:.1f} steps/s; force floor {floor:.1f} steps/s)",
                  flush=True)
        diff = None
        if args.check_steps > 0:
            a, b = (engine(system, scheme, impl, args) for impl in ("native", "custom"))
            a.step(args.check_steps)
            b.step(args.check_steps)
            diff = float(np.max(np.abs(a.positions - b.positions)) / np.max(np.abs(b.positions)))
            del a, b
            gc.collect()
        speedup = records[-2]["particle_steps_per_s"] / records[-1]["particle_steps_per_s"]
        for rec in records[-2:]:
            rec.update(check_steps=args.check_steps, native_vs_custom_position_difference=diff,
                       native_speedup=speedup)
        print(f"{scheme}: native/custom speed-up {speedup:.2f}, position difference after "
              f"{args.check_steps} steps {diff}", flush=True)
    benchlib.write_json(records, output)
    chart = os.path.splitext(output)[0] + ".png"
    plot(records, args.platform, chart)
    print(f"wrote {output}, {chart}")


#: The native integrator's CPU targets (particle-steps/s, 2 cores, 10,000-particle bed).
CPU_TARGETS = {"abm4_pece": 1e7, "abm4_pec": 2e7}


def plot(records, platform, path):
    """Bars of particle-steps/s per scheme (native, CustomIntegrator), the native run's force floor
    (x n_media) as a marker and, on the CPU, the targets as dashes."""
    plt = benchlib.pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    schemes = ("abm4_pece", "abm4_pec")
    for k, scheme in enumerate(schemes):
        for offset, impl, colour in ((-0.2, "native", "tab:blue"), (0.2, "custom", "tab:orange")):
            rec = next(r for r in records
                       if r["integrator"] == scheme and r["integrator_impl"] == impl)
            ax.bar(k + offset, rec["particle_steps_per_s"], width=0.4, color=colour,
                   label=impl if k == 0 else None)
            if impl == "native":
                ax.plot(k + offset, rec["force_floor_steps_per_s"] * rec["n_particles"], "k_",
                        markersize=18, label="force floor" if k == 0 else None)
        if platform == "CPU":
            ax.plot([k - 0.45, k + 0.45], [CPU_TARGETS[scheme]] * 2, "r--",
                    label="target" if k == 0 else None)
    ax.set_xticks(range(len(schemes)), [s.replace("abm4_", "ABM4 ").upper() for s in schemes])
    ax.set_yscale("log")
    ax.set_ylabel("particle-steps/s")
    first = records[0]
    ax.set_title(f"{platform}, {first['n_particles']} media, load {first['load_average']:.1f}")
    ax.legend(fontsize=8)
    benchlib.save_figure(fig, path)


if __name__ == "__main__":
    main()
