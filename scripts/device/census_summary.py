"""Per-kernel summary of an Nsight Compute census: launches and device time per step.

Reads the ``--csv --log-file`` output of ``ncu --metrics gpu__time_duration.sum`` (the census
steps of ``h100_session.sh probe``) and prints, per kernel, the launches per step, the mean time
per launch and the time per step, the steps counted by the launches of the integrator's predictor
kernel (``adamsPredict``, one per step of the native ABM4 integrator). ncu flushes the caches and
fixes the clocks before each launch, so its durations are upper bounds of a normal run's. Usage::

    python scripts/device/census_summary.py $OUT/census_full.csv

Units: us.
"""

import argparse
import collections
import csv

#: ncu's duration units, in us.
UNITS_US = {"ns": 1e-3, "nsecond": 1e-3, "us": 1.0, "usecond": 1.0, "ms": 1e3, "msecond": 1e3}


def read_census(path, metric="gpu__time_duration.sum"):
    """[(kernel name, duration in us)] of every profiled launch, in launch order."""
    with open(path, newline="") as f:
        rows = csv.DictReader(line for line in f if line.startswith('"'))
        out = []
        for row in rows:
            if row.get("Metric Name") != metric:
                continue
            unit = row["Metric Unit"]
            if unit not in UNITS_US:
                raise ValueError(f"{path}: metric unit {unit!r} of {metric} is not one of "
                                 f"{sorted(UNITS_US)}")
            value = float(row["Metric Value"].replace(",", ""))
            out.append((row["Kernel Name"].split("(")[0], value * UNITS_US[unit]))
    return out


def summarise(launches, step_kernel="adamsPredict"):
    """Per kernel: (launches per step, us per launch, us per step), and the number of steps."""
    steps = sum(1 for name, _ in launches if name == step_kernel)
    if steps == 0:
        raise ValueError(f"no launch of {step_kernel!r} among {len(launches)}: no steps to count")
    count, total = collections.Counter(), collections.defaultdict(float)
    for name, us in launches:
        count[name] += 1
        total[name] += us
    table = {name: (count[name] / steps, total[name] / count[name], total[name] / steps)
             for name in count}
    return table, steps


def main(argv=None):
    """Print the summary of each census file."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("paths", nargs="+")
    args = p.parse_args(argv)
    for path in args.paths:
        launches = read_census(path)
        table, steps = summarise(launches)
        print(f"{path}: {len(launches)} launches, {steps} steps")
        for name, (per_step, per_launch, us_step) in sorted(table.items(), key=lambda kv: -kv[1][2]):
            print(f"  {name:32s} {per_step:5.2f} launches/step {per_launch:9.2f} us/launch "
                  f"{us_step:9.2f} us/step")
        print(f"  total {sum(v[2] for v in table.values()):.2f} us/step of kernels, "
              f"{len(launches) / steps:.2f} launches/step")


if __name__ == "__main__":
    main()
