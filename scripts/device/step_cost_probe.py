"""Where a GPU step's time goes: the per-step cost of the native ABM4 PECE step measured by
difference, free of the host synchronisation that ends every timed block.

``bench_scaling.py`` times blocks of ``integrator.step(k)`` each ended by one
``getState(getPositions=True)`` (the synchronisation with the device); at 1e6 media that download
and copy cost tens of ms, a sizeable part of a short block. Here each configuration is timed at two
block lengths k1 < k2 (best of 3 each) and the step cost is (t(k2) - t(k1)) / (k2 - k1); the fixed
part t(k1) - k1 * cost is reported as the synchronisation cost. Configurations, on the 2-D bed of
:func:`benchlib.bed`:

* ``full``: the benchmarks' full model with walls and contact events (as bench_scaling);
* ``full_no_events``: the same with the integrator's event-sample parameter left out (no event
  samples are taken: the pair kernel's sample path and closeDEMContacts are off);
* ``full_no_walls``: the full contact model on the media alone (no vibrating box: no boundary
  pseudo-particles, motion laws or boundary events);
* ``full_shuffled``: ``full`` with the media numbered in a random order (OpenMM does not reorder
  atoms in fused mode, so this is the memory locality of a run in which the media have mixed);
* ``stock_hertz``: stock OpenMM's Hertz-only CustomNonbondedForce, no walls (the ceiling).

With ``--blocks K1 K2 ...`` each record also holds the fastest wall time of ``integrator.step(k)``
blocks (each ended by the synchronising read of the positions) for those k, in that order: a
fixed cost of each block shows as a higher cost a step in the short blocks, a step cost that
changes while the bed evolves as a difference between the same length timed early and late.

With ``--interleave ROUNDS STEPS`` the variants of a size are instead built side by side and timed
in turn, ROUNDS times a block of STEPS steps each; a record holds each variant's fastest block a
step (``interleaved_us``). Interleaving puts every variant under the same load, so small differences
(the cost of the event samples, ``full`` against ``full_no_events``) stand out of a shared
machine's noise.

Usage (on the GPU machine)::

    python3 scripts/device/step_cost_probe.py --platform CUDA --sizes 1000 10000 1000000 \
        --output step_cost_h100.json
    python3 scripts/device/step_cost_probe.py --sizes 1000 --variants full stock_hertz \
        --blocks 1 10 100 1000 3000 --output blocks_h100.json
    python3 scripts/device/step_cost_probe.py --platform CPU --sizes 10000 \
        --variants full full_no_events --interleave 12 300 --output events_cost_cpu.json

Units: wall times in s, step costs in us.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import benchlib  # noqa: E402

from vibro_openmm.contact import ContactModel, PairProperties  # noqa: E402
from vibro_openmm.engine import runner  # noqa: E402


def engine_for(n, variant, platform, precision):
    """OpenMM engine on the bed of about ``n`` media for one probe variant."""
    if variant == "stock_hertz":
        system = benchlib.bed(n, ContactModel("hertz", "none"), PairProperties(1.0, 0.0),
                              walls=False)
    else:
        system = benchlib.bed(n, walls=variant != "full_no_walls",
                              shuffle=variant == "full_shuffled")
    make = runner.make_native_integrator
    if variant == "full_no_events":
        runner.make_native_integrator = lambda s, i, dt, rot, sample, angles: make(
            s, i, dt, rot, None, angles)
    try:
        return runner.OpenMMEngine(system, "abm4_pece", None, platform=platform,
                                   precision=precision)
    finally:
        runner.make_native_integrator = make


def best_block(engine, steps, repeats=3):
    """Fastest wall time (s) of ``repeats`` blocks of ``steps`` steps, each ended by a sync."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        benchlib.advance(engine, steps)
        best = min(best, time.perf_counter() - start)
    return best


def probe(n, variant, platform, precision, block_s, blocks=()):
    """One record: step cost by difference and the fixed (synchronisation) cost of a block, and
    the fastest wall time (s) of 5 blocks of each length in ``blocks``, in their order (a length
    may come twice: the cost of a step may change as the bed evolves)."""
    engine = engine_for(n, variant, platform, precision)
    rec = {"n_particles": int(engine.system.n_media), "n_boundary": int(engine.system.n_boundary),
           "variant": variant, "platform": platform, "precision": engine.precision,
           "device": benchlib.device_name(engine)}
    rec.update(step_cost(engine, block_s))
    if blocks:
        rec["blocks"] = [[int(k), best_block(engine, k, 5)] for k in blocks]
    return rec


def interleaved(n, variants, platform, precision, rounds, steps):
    """Records of the variants of one size timed in turn: the fastest of ``rounds`` blocks of
    ``steps`` steps, a step (us), after a warm-up of 200 steps each."""
    engines = {v: engine_for(n, v, platform, precision) for v in variants}
    for engine in engines.values():
        benchlib.advance(engine, 200)
    best = dict.fromkeys(engines, float("inf"))
    for _ in range(rounds):
        for variant, engine in engines.items():
            best[variant] = min(best[variant], best_block(engine, steps, 1) / steps)
    return [{"n_particles": int(e.system.n_media), "n_boundary": int(e.system.n_boundary),
             "variant": v, "platform": platform, "precision": e.precision,
             "device": benchlib.device_name(e), "rounds": rounds, "steps": steps,
             "interleaved_us": 1e6 * best[v]} for v, e in engines.items()]


def step_cost(engine, block_s, k1=None):
    """Step cost of ``engine`` by difference of two block lengths (fields of a record).

    The block lengths come from a first estimate of the step time with the synchronisation taken
    out (at 1e6 media the read of the positions that ends a block costs about as much as 50
    steps): k2 = 4 k1 steps take about ``block_s`` of stepping; or k1 is given.
    """
    benchlib.advance(engine, 10)
    sync = best_block(engine, 0)
    per_step = max(best_block(engine, 20, 1) - sync, 1e-7) / 20
    k1 = k1 or max(5, int(0.25 * block_s / per_step))
    k2 = 4 * k1
    t1, t2 = best_block(engine, k1), best_block(engine, k2)
    cost = (t2 - t1) / (k2 - k1)
    return {"k1": k1, "k2": k2, "t1_s": t1, "t2_s": t2, "step_cost_us": 1e6 * cost,
            "fixed_cost_ms": 1e3 * (t1 - k1 * cost), "sync_only_ms": 1e3 * sync,
            "steps_per_s_by_difference": 1.0 / cost, "steps_per_s_block_k1": k1 / t1}


def main(argv=None):
    """Measure every size and variant; print one line each and write the JSON records."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--platform", default="CUDA")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 1000000])
    variants = ["full", "full_no_events", "full_no_walls", "full_shuffled", "stock_hertz"]
    p.add_argument("--variants", nargs="+", default=variants, choices=variants)
    p.add_argument("--block-s", type=float, default=0.8, help="wall time of the longer block, s")
    p.add_argument("--blocks", type=int, nargs="*", default=[],
                   help="also time blocks of these numbers of steps (fastest of 5 each)")
    p.add_argument("--interleave", type=int, nargs=2, metavar=("ROUNDS", "STEPS"),
                   help="time the variants of a size in turn instead (fastest of ROUNDS blocks)")
    p.add_argument("--output", default="step_cost.json")
    args = p.parse_args(argv)
    records = []
    if args.interleave:
        for n in args.sizes:
            for rec in interleaved(n, args.variants, args.platform, args.precision,
                                   *args.interleave):
                records.append(rec)
                print(f"{rec['variant']:15s} {rec['n_particles']:8d} media: "
                      f"{rec['interleaved_us']:9.1f} us/step (fastest of {rec['rounds']} "
                      f"interleaved blocks of {rec['steps']})", flush=True)
        with open(args.output, "w") as f:
            json.dump(records, f, indent=2)
        return
    for n in args.sizes:
        for variant in args.variants:
            rec = probe(n, variant, args.platform, args.precision, args.block_s, args.blocks)
            records.append(rec)
            print(f"{variant:15s} {rec['n_particles']:8d} media: {rec['step_cost_us']:9.1f} us/step "
                  f"({rec['steps_per_s_by_difference']:8.0f} steps/s by difference, "
                  f"{rec['steps_per_s_block_k1']:8.0f} in blocks of {rec['k1']}); fixed "
                  f"{rec['fixed_cost_ms']:.2f} ms, sync alone {rec['sync_only_ms']:.2f} ms",
                  flush=True)
            for k, wall in rec.get("blocks", []):
                print(f"    step({k}): {1e3 * wall:9.3f} ms = {1e6 * wall / k:8.1f} us a step",
                      flush=True)
            with open(args.output, "w") as f:
                json.dump(records, f, indent=2)


if __name__ == "__main__":
    main()
