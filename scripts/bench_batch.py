"""Batched sections: section-steps per second, N sections in one Context against one at a time.

Each section is the bed of :func:`benchlib.bed` (about M 3 mm steel balls, hexagonal packing,
Kuwabara-Kono, Coulomb friction, rolling resistance, a box of wall pseudo-particles vibrating at
30 Hz; a different random velocity seed per section). ``single`` records time sections alone, one
Context each, one after another (``--sequential`` of them: they have the same size, so the rest
would cost the same); ``batched`` records time ``--batch-sizes`` sections packed into one Context
by :func:`vibro_openmm.batch.pack_sections`. Throughput is section-steps per second: sections in
the Context times steps over the wall time.

Two timings per Context, both the fastest of ``--repeats`` (3) blocks of ``--steps`` steps
after a warm-up block:

* ``integrator``: ``integrator.step`` alone, synchronised with the device (:func:`benchlib.timed`);
* ``loop``: what :func:`vibro_openmm.batch.run_batched` does per block: ``engine.step`` (the
  guards: finiteness and escape on the host, the overlap read from the plugin force),
  ``drain_events`` and the split of the events to the sections.

The JSON file is rewritten after every record, so a run stopped by a time limit keeps what it
measured. Writes ``<out>/batch<tag>.json`` and ``<out>/batch<tag>.png``. Usage::

    python scripts/bench_batch.py --sections 4 --particles 500 --platform CPU --tag _cpu
    python scripts/bench_batch.py --sections 20 --particles 10000 --platform CUDA \
        --precision mixed --tag _h100

Units: mm, ms; wall times in s.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib  # noqa: E402

from vibro_openmm.batch import pack_sections, split_events  # noqa: E402
from vibro_openmm.engine.runner import OpenMMEngine  # noqa: E402


def sections(count, particles, first_seed=0):
    """``count`` benchmark beds of about ``particles`` media, seeds first_seed, first_seed + 1..."""
    return [benchlib.bed(particles, seed=first_seed + k) for k in range(count)]


def loop_time(engine, layout, steps, repeats=3):
    """Fastest wall time (s) of ``repeats`` blocks of step + drain + split (run_batched's block)."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        engine.step(steps)
        events = engine.drain_events()
        if layout is not None:
            split_events(events, layout)
        best = min(best, time.perf_counter() - start)
    return best


def measure(system, layout, n_sections, args, spec):
    """Build the engine of ``system``; its two records (integrator, loop)."""
    start = time.perf_counter()
    platform, precision = benchlib.parse_engine(spec)
    engine = OpenMMEngine(system, args.integrator, platform=platform,
                          precision=None if platform in ("CPU", "Reference") else precision)
    setup = time.perf_counter() - start
    benchlib.advance(engine, args.steps)  # warm-up: first-use costs (threads, kernels, lists)
    out = []
    for mode in ("integrator", "loop"):
        wall = benchlib.timed(engine, args.steps, args.repeats) if mode == "integrator" else \
            loop_time(engine, layout, args.steps, args.repeats)
        name = "batched" if layout is not None else "single"
        extra = {"mode": mode, "sections": n_sections, "section_particles": args.particles,
                 "section_steps_per_s": n_sections * args.steps / wall, "setup_s": setup}
        if layout is not None:
            extra.update(grid=list(layout.grid), pitch_mm=layout.pitch.tolist(),
                         max_coordinate_mm=layout.max_coordinate)
        out.append(benchlib.record(name, engine, spec, args.steps, wall, **extra))
    return out


def summarise(records):
    """Speed-up of each batch over the single sections, per mode: {(mode, sections): factor}."""
    single = {}
    for r in records:
        if r["name"] == "single":
            single.setdefault(r["mode"], []).append(r)
    rate = {m: sum(r["steps"] for r in rs) / sum(r["wall_s"] for r in rs)
            for m, rs in single.items()}
    return {(r["mode"], r["sections"]): r["section_steps_per_s"] / rate[r["mode"]]
            for r in records if r["name"] == "batched" and r["mode"] in rate}


def chart(records, path):
    """Section-steps/s against the number of sections in the Context, per mode."""
    plt = benchlib.pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for mode, marker in (("integrator", "o"), ("loop", "s")):
        single = [r for r in records if r["name"] == "single" and r["mode"] == mode]
        batched = sorted((r for r in records if r["name"] == "batched" and r["mode"] == mode),
                         key=lambda r: r["sections"])
        if single:
            rate = sum(r["steps"] for r in single) / sum(r["wall_s"] for r in single)
            ax.axhline(rate, ls="--", lw=1, color="C0" if mode == "integrator" else "C1")
        if batched:
            ax.plot([r["sections"] for r in batched], [r["section_steps_per_s"] for r in batched],
                    marker=marker, color="C0" if mode == "integrator" else "C1",
                    label=f"batched, {mode}")
    if records:
        r0 = records[0]
        ax.set_title(f"{r0['device']} ({r0['platform']} {r0['precision']}), "
                     f"{r0['section_particles']} media per section", fontsize=9)
    ax.set_ylim(bottom=0)
    # from 0 sections, so that a chart of one batch size shows where it lies
    ax.set_xlim(0, 1 + max((r["sections"] for r in records), default=1))
    ax.set_xlabel("sections in one Context")
    ax.set_ylabel("section-steps per second")
    ax.text(0.02, 0.02, "dashed: one section at a time", transform=ax.transAxes, fontsize=8)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sections", type=int, default=20, help="largest batch (default 20)")
    p.add_argument("--particles", type=int, default=10000, help="media per section")
    p.add_argument("--batch-sizes", type=int, nargs="*", default=None,
                   help="batches to time (default: --sections alone)")
    p.add_argument("--sequential", type=int, default=2,
                   help="sections timed alone, one after another (default 2)")
    p.add_argument("--platform", default="CPU")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--integrator", default="abm4_pece")
    p.add_argument("--steps", type=int, default=200, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=3, help="timed blocks (the fastest counts)")
    p.add_argument("--out", default="benchmarks")
    p.add_argument("--tag", default="", help="suffix of the output file names")
    args = p.parse_args(argv)
    spec = f"{args.platform}:{args.precision}"
    sizes = sorted(set(args.batch_sizes or [args.sections]))
    json_path = os.path.join(args.out, f"batch{args.tag}.json")
    records = []

    def add(new):
        records.extend(new)
        benchlib.write_json(records, json_path)
        for r in new:
            print(f"{r['name']:8s} {r['mode']:10s} {r['sections']:3d} sections: "
                  f"{r['section_steps_per_s']:10.1f} section-steps/s ({r['wall_s']:.3f} s per "
                  f"{r['steps']} steps, setup {r['setup_s']:.1f} s)", flush=True)

    for k, system in enumerate(sections(args.sequential, args.particles)):
        add(measure(system, None, 1, args, spec))
    for n in sizes:
        packed, layout = pack_sections(sections(n, args.particles))
        add(measure(packed, layout, n, args, spec))
    chart(records, os.path.join(args.out, f"batch{args.tag}.png"))
    for (mode, n), factor in sorted(summarise(records).items()):
        print(f"speed-up of {n} sections batched ({mode}): {factor:.2f}x")


if __name__ == "__main__":
    main()
