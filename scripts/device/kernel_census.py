"""A fixed number of native ABM4 PECE steps of one step-cost variant, for a kernel census under ncu.

Run under Nsight Compute to list every kernel launch of a few steps with its duration, e.g. (on the
GPU machine)::

    ncu --metrics gpu__time_duration.sum --csv --log-file census_full.csv \\
        --launch-skip 2000 --launch-count 400 \\
        python3 scripts/device/kernel_census.py --media 1000 --variant full --steps 600

The launches per step and the kernel time per step, set beside the step cost that
``step_cost_probe.py`` measures without the profiler, say how much of a step is device work and how
much the host's (launches, synchronisations, atom reorders: a reorder shows as the integrator's
gather kernels and an extra force evaluation).
"""

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.join(HERE, "..")]
import benchlib  # noqa: E402
import step_cost_probe  # noqa: E402


def main(argv=None):
    """Build the variant's engine and advance it ``--steps`` steps in one block."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--media", type=int, default=1000)
    p.add_argument("--variant", default="full", choices=["full", "full_no_events", "full_no_walls",
                                                         "stock_hertz"])
    p.add_argument("--platform", default="CUDA")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--steps", type=int, default=600)
    args = p.parse_args(argv)
    engine = step_cost_probe.engine_for(args.media, args.variant, args.platform, args.precision)
    benchlib.advance(engine, args.steps)
    print(f"{args.variant}: {engine.system.n_media} media, {engine.system.n_boundary} boundary, "
          f"{args.steps} steps done", flush=True)


if __name__ == "__main__":
    main()
