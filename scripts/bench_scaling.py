"""Scaling: steps/s and particle-steps/s of 2-D beds against their size, per engine, with stock
OpenMM's Hertz-only CustomNonbondedForce as the ceiling, measured in the same run.

Writes ``<out>/scaling<tag>.json`` (one record per engine, size, integrator and model) and
``<out>/scaling<tag>.png``. Usage::

    python scripts/bench_scaling.py --sizes 1000 4000 --engines serial CPU:mixed OpenCL:mixed
    python scripts/bench_scaling.py --sizes 1000 10000 100000 1000000 --engines serial CUDA:mixed \
        --tag _h100 --limits serial=1000000 --scenes demo

Models (``model`` field of the records):

* ``full``: the bed of :func:`benchlib.bed`: Kuwabara-Kono (e = 0.8 at 0.5 m/s), Coulomb 0.3,
  rolling resistance 0.01, vibrating box of wall pseudo-particles with contact events;
* ``stock_hertz``: the same media without walls, elastic Hertz only: the builder gives stock
  OpenMM's CustomNonbondedForce alone (on the CPU platform it takes the plugin's double-precision
  elastic term instead: see the record's ``reasons``). Same integrator: the ceiling;
* ``scene:<name>`` (``--scenes``): a scene's section as built (media as placed, not settled).

Each record is the fastest of 3 blocks; the block length is set so that a block takes about
``--block-s`` seconds, and at least 50 times the block's closing synchronisation (``sync_s`` of the
record). The OpenMM
engines are timed on ``integrator.step`` alone (their host-side overlap guard runs once after the
blocks). Units: mm, ms.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib  # noqa: E402

from vibro_openmm.contact import ContactModel, PairProperties  # noqa: E402
from vibro_openmm.errors import UserError  # noqa: E402

MODELS = {"full": (benchlib.FULL_MODEL, benchlib.FULL_PROPERTIES, True),
          "stock_hertz": (ContactModel("hertz", "none"), PairProperties(1.0, 0.0), False)}


#: Largest share of a timed block that its closing synchronisation may take.
SYNC_SHARE = 0.02


def _wall(call):
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def block_steps(engine, block_s, max_steps, probe=3):
    """Steps per timed block and the cost of the block's closing synchronisation (s).

    Every timed block ends with one synchronisation with the device (``benchlib.advance``: the
    positions downloaded, tens of ms at 1e6 media). The step cost is taken from two probes of
    ``probe`` and ``4 probe`` steps by difference, and a block lasts about ``block_s`` seconds of
    stepping but at least long enough that the synchronisation is no more than
    :data:`SYNC_SHARE` of it (between 2 and ``max_steps`` steps).
    """
    benchlib.advance(engine, 1)
    sync = min(_wall(lambda: benchlib.advance(engine, 0)) for _ in range(3))
    short = _wall(lambda: benchlib.advance(engine, probe))
    long = _wall(lambda: benchlib.advance(engine, 4 * probe))
    per_step = (long - short) / (3 * probe) if long > short else long / (4 * probe)
    per_step = max(per_step, 1e-7)
    steps = max(block_s / per_step, sync / (SYNC_SHARE * per_step))
    return int(np.clip(steps, 2, max_steps)), sync


def scene_system(name):
    """DEMSystem of a scene (built-in name or TOML path), media as placed."""
    from vibro_openmm.scene import load_scene
    from vibro_openmm.section import build_section
    return build_section(load_scene(name)).system


def measure(n, spec, integrator, model, block_s, max_steps, system=None):
    """One record: the bed of about ``n`` media of ``model`` on engine ``spec`` (or ``system``)."""
    if system is None:
        law, props, walls = MODELS[model]
        system = benchlib.bed(n, law, props, walls=walls)
    build = time.perf_counter()
    engine = benchlib.make_engine(system, spec, integrator, None)
    build = time.perf_counter() - build
    steps, sync = block_steps(engine, block_s, max_steps)
    wall = benchlib.timed(engine, steps, repeats=3, warmup=0)
    return benchlib.record(f"scaling_{model}_{system.n_media}_{spec}_{integrator}", engine, spec,
                           steps, wall, model=model, setup_s=build, sync_s=sync,
                           reasons=list(getattr(engine, "reasons", ["serial engine"])))


def targets(records, platform="CUDA", precision="mixed", integrator="abm4_pece"):
    """The issue-8 numbers from scaling records: rib-scene steps/s, particle-steps/s of the largest
    full bed, its ratio to the stock ceiling of the same size, speed-ups over the serial engine
    (same size and integrator) per size. Missing measurements are left out."""
    def pick(model, n=None, plat=platform, prec=precision):
        return [r for r in records if r["model"] == model and r["platform"] == plat
                and (plat == "serial" or r["precision"] == prec) and r["integrator"] == integrator
                and (n is None or r["n_particles"] == n)]
    out = {"platform": platform, "precision": precision, "integrator": integrator}
    for rec in pick("scene:demo"):
        out["rib_steps_per_s"] = rec["steps_per_s"]
        out["rib_n"] = [rec["n_particles"], rec["n_boundary"]]
        serial = pick("scene:demo", plat="serial")
        if serial:
            out["rib_speedup_over_serial"] = rec["steps_per_s"] / serial[0]["steps_per_s"]
    full = pick("full")
    for rec in full:
        n = rec["n_particles"]
        row = {"particle_steps_per_s": rec["particle_steps_per_s"],
               "steps_per_s": rec["steps_per_s"]}
        ceiling = pick("stock_hertz", n)
        if ceiling:
            row["fraction_of_ceiling"] = rec["steps_per_s"] / ceiling[0]["steps_per_s"]
        serial = pick("full", n, plat="serial")
        if serial:
            row["speedup_over_serial"] = rec["steps_per_s"] / serial[0]["steps_per_s"]
        out[f"n_{n}"] = row
    return out


def plot(records, path):
    """Particle-steps/s against size: one line per engine and model."""
    plt = benchlib.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    keys = sorted({(r["platform"], r["precision"], r["integrator"], r["model"]) for r in records})
    for key in keys:
        rows = sorted((r["n_particles"], r["particle_steps_per_s"]) for r in records
                      if (r["platform"], r["precision"], r["integrator"], r["model"]) == key)
        ax.plot(*zip(*rows), "o--" if key[3] == "stock_hertz" else "o-",
                label=f"{key[0]} {key[1]} {key[2]} {key[3]}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("media particles")
    ax.set_ylabel("particle-steps / s")
    devices = sorted({r["device"] for r in records})
    ax.set_title("2-D bed scaling; " + "; ".join(devices), fontsize=8)
    ax.legend(fontsize=7)
    benchlib.save_figure(fig, path)


def main(argv=None):
    """Run the measurements and write the JSON and PNG files."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000])
    p.add_argument("--engines", nargs="+", default=["serial", "CPU:mixed", "OpenCL:mixed"])
    p.add_argument("--integrators", nargs="+", default=["abm4_pece"])
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    p.add_argument("--limits", nargs="*", default=["serial=20000"],
                   help="ENGINE=N: largest size run on that engine")
    p.add_argument("--scenes", nargs="*", default=[],
                   help="scenes (built-in name or TOML) timed as they are, model 'scene:<name>'")
    p.add_argument("--block-s", type=float, default=1.0, help="target seconds per timed block")
    p.add_argument("--max-steps", type=int, default=20000)
    p.add_argument("--out", default="benchmarks")
    p.add_argument("--tag", default="", help="suffix of the output file names")
    args = p.parse_args(argv)
    limits = {k: int(v) for k, v in (item.split("=") for item in args.limits)}
    records = []
    path = os.path.join(args.out, f"scaling{args.tag}.json")
    for scene in args.scenes:
        system = scene_system(scene)
        for spec in args.engines:
            for integrator in args.integrators:
                try:
                    rec = measure(None, spec, integrator, f"scene:{scene}", args.block_s,
                                  args.max_steps, system)
                except UserError as error:
                    print(f"{spec} scene {scene}: not measured: {error}", flush=True)
                    continue
                records.append(rec)
                print(f"{rec['name']}: {rec['steps_per_s']:.4g} steps/s", flush=True)
                benchlib.write_json(records, path)
    for n in args.sizes:
        for spec in args.engines:
            if n > limits.get(spec, n):
                continue
            for integrator in args.integrators:
                for model in args.models:
                    if spec == "serial" and model == "stock_hertz":
                        continue
                    try:
                        rec = measure(n, spec, integrator, model, args.block_s, args.max_steps)
                    except UserError as error:  # a platform missing here, a guard
                        print(f"{spec} {model} {n}: not measured: {error}", flush=True)
                        continue
                    records.append(rec)
                    print(f"{rec['name']}: {rec['steps_per_s']:.4g} steps/s, "
                          f"{rec['particle_steps_per_s']:.3g} particle-steps/s "
                          f"(load {rec['load_average']:.1f})", flush=True)
                    benchlib.write_json(records, path)
    plot([r for r in records if not r["model"].startswith("scene:")],
         os.path.join(args.out, f"scaling{args.tag}.png"))


if __name__ == "__main__":
    main()
