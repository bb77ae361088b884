"""What the native integrator's spatial sort of the atoms (docs/gpu.md, "Atom order") buys and
costs on a bed whose media are numbered at random.

The bed of :func:`benchlib.bed` with ``shuffle=True`` (step_cost_probe's ``full_shuffled``): its
step cost by difference (step_cost_probe.step_cost) before the first sort, the wall time of the
block of steps that contains it, and the step cost after it, each from blocks of k1 and 4 k1
steps (31 + 15 k1 steps a measurement). VIBRO_DEM_SORT_INTERVAL is set to ``--interval`` before
the Context is built; both measurements must fit between two sorts (the script checks).

Usage (on the GPU machine)::

    python3 scripts/device/sort_probe.py --media 1000000 --interval 4000 --output sort_h100.json

Units: wall times in s, step costs in us.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import benchlib  # noqa: E402
import step_cost_probe  # noqa: E402


def main(argv=None):
    """Measure before and after the first sort; print and write one JSON record."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--platform", default="CUDA")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--media", type=int, default=1000000)
    p.add_argument("--interval", type=int, default=4000, help="steps between sorts")
    p.add_argument("--k1", type=int, default=100,
                   help="the shorter block of the difference, steps (the longer: 4 k1)")
    p.add_argument("--output", default="sort_probe.json")
    args = p.parse_args(argv)
    os.environ["VIBRO_DEM_SORT_INTERVAL"] = str(args.interval)
    engine = step_cost_probe.engine_for(args.media, "full_shuffled", args.platform, args.precision)
    rec = {"n_particles": int(engine.system.n_media), "interval": args.interval,
           "platform": args.platform, "precision": engine.precision,
           "device": benchlib.device_name(engine)}
    before = step_cost_probe.step_cost(engine, None, args.k1)
    done = engine.integrator.getStepCount()
    if done >= args.interval:
        raise SystemExit(f"the first measurement took {done} steps, more than --interval")
    left = args.interval - done
    start = time.perf_counter()
    benchlib.advance(engine, left + 10)  # the sort comes after step `interval`
    block = time.perf_counter() - start
    after = step_cost_probe.step_cost(engine, None, args.k1)
    if engine.integrator.getStepCount() >= 2 * args.interval:
        raise SystemExit("the second measurement ran past the second sort; raise --interval")
    # the block's steps before the sort at the cost before, its last 10 at the cost after
    rec.update(before=before, after=after, sort_block_steps=left + 10, sort_block_s=block,
               sort_cost_s=block - 1e-6 * (left * before["step_cost_us"] +
                                          10 * after["step_cost_us"]))
    print(f"{rec['n_particles']} media in a random order: {before['step_cost_us']:.1f} us a step; "
          f"after the sort {after['step_cost_us']:.1f} us; the sort about "
          f"{1e3 * rec['sort_cost_s']:.0f} ms", flush=True)
    with open(args.output, "w") as f:
        json.dump(rec, f, indent=2)


if __name__ == "__main__":
    main()
