"""The pair kernel's launch shape against the step cost: one system per size, one Context per
configuration of the kernel's tuning variables, the native ABM4 PECE step cost by difference
(:func:`step_cost_probe.step_cost`).

A configuration is ``NAME`` or ``NAME:VAR=VALUE,VAR=VALUE`` with the variables that
``CommonCalcDEMContactForceKernel::createKernels`` reads (VIBRO_DEM_THREADS_PER_PARTICLE), set
while the Context is built and its kernels compiled. Sizes are media counts of :func:`benchlib.bed` (full model with
walls and events), ``demo`` (the rib scene as placed, as ``bench_scaling.py --scenes demo``) or
``batchS`` (S sections of 10,000 media packed into one Context, as ``bench_batch.py``).

Usage (on the GPU machine)::

    python3 scripts/device/kernel_sweep.py --sizes 1000 10000 demo 1000000 \\
        --configs auto t1:VIBRO_DEM_THREADS_PER_PARTICLE=1 --output sweep.json

Units: step costs in us.
"""

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.join(HERE, "..")]
import benchlib  # noqa: E402
import step_cost_probe  # noqa: E402

from vibro_openmm.engine import runner  # noqa: E402


def parse_config(text):
    """(name, {variable: value}) of ``NAME[:VAR=VALUE,...]``."""
    name, _, rest = text.partition(":")
    env = {}
    for item in filter(None, rest.split(",")):
        var, sep, value = item.partition("=")
        if not sep or not var.startswith("VIBRO_DEM_"):
            raise SystemExit(f"--configs: '{item}' in '{text}' is not VIBRO_DEM_<NAME>=<value>")
        env[var] = value
    return name, env


def system_for(size):
    """The DEMSystem of one ``--sizes`` entry."""
    if size == "demo":
        from bench_scaling import scene_system
        return scene_system("demo")
    if size.startswith("batch"):
        from bench_batch import sections
        from vibro_openmm.batch import pack_sections
        return pack_sections(sections(int(size[len("batch"):]), 10000))[0]
    return benchlib.bed(int(size))


def main(argv=None):
    """Measure every size and configuration; print one line each and write the JSON records."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--platform", default="CUDA")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--sizes", nargs="+", default=["1000", "10000", "demo", "1000000"])
    p.add_argument("--configs", nargs="+", default=["auto"])
    p.add_argument("--block-s", type=float, default=0.4, help="wall time of the longer block, s")
    p.add_argument("--output", default="kernel_sweep.json")
    args = p.parse_args(argv)
    configs = [parse_config(c) for c in args.configs]
    records = []
    for size in args.sizes:
        system = system_for(size)
        for name, env in configs:
            os.environ.update(env)
            try:
                engine = runner.OpenMMEngine(system, "abm4_pece", None, platform=args.platform,
                                             precision=args.precision)
                rec = {"size": size, "config": name, "env": env,
                       "n_particles": int(system.n_media), "n_boundary": int(system.n_boundary),
                       "platform": args.platform, "precision": engine.precision,
                       "device": benchlib.device_name(engine)}
                rec.update(step_cost_probe.step_cost(engine, args.block_s))
                del engine
            except Exception as error:  # noqa: BLE001 - a configuration that fails is recorded
                rec = {"size": size, "config": name, "env": env, "error": str(error)}
            finally:
                for var in env:
                    os.environ.pop(var, None)
            records.append(rec)
            if "error" in rec:
                print(f"{size:>8s} {name:12s} failed: {rec['error']}", flush=True)
            else:
                print(f"{size:>8s} {name:12s} {rec['step_cost_us']:9.1f} us/step "
                      f"({rec['steps_per_s_by_difference']:8.0f} steps/s)", flush=True)
            with open(args.output, "w") as f:
                json.dump(records, f, indent=2)


if __name__ == "__main__":
    main()
