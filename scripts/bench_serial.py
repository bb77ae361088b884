"""Benchmark of the serial engine on one core: a dense 2-D bed of steel balls in a vibrating box.

Writes JSON records (one per run) to ``benchmarks/serial.json`` and a chart to
``benchmarks/serial.png``. Usage::

    python scripts/bench_serial.py [--sizes 1000 10000 40000] [--steps 200] [--out benchmarks]

The bed: hexagonal packing of 3 mm steel balls with 1 um initial overlap (six contacts per ball),
random velocities of 0.1 m/s, gravity, Hertz-Kuwabara-Kono normal law (e = 0.8 at 0.5 m/s), Coulomb
friction 0.3, a box of flat wall arcs (one per ball diameter) vibrating at 30 Hz with 1 mm
amplitude, default time step t_c/50.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from vibro_openmm.contact import ContactModel, PairProperties  # noqa: E402
from vibro_openmm.motion import Harmonic, MotionLaw  # noqa: E402
from vibro_openmm.serial import INTEGRATORS, SerialEngine  # noqa: E402
from vibro_openmm.validation import BALL_RADIUS, box_walls, lattice_bed, make_system  # noqa: E402

from benchlib import cpu_model  # noqa: E402


def bed(n_particles, seed=0):
    """The benchmark bed with about ``n_particles`` media (a square-ish hexagonal patch)."""
    r = BALL_RADIUS
    nx = int(round(np.sqrt(n_particles * np.sqrt(3) / 2)))
    ny = int(round(n_particles / nx))
    pos, vel, width, height = lattice_bed(nx, ny, r, -0.001, 0.1, seed=seed, hexagonal=True)
    walls = box_walls(width, height * 1.5, 2 * r)
    law = MotionLaw(translation=(Harmonic(0.03, (0.0, 1.0)),))
    return make_system(pos, vel, r, walls=walls, motions=(law,), speed_ref=0.5,
                       model=ContactModel("hertz_kuwabara_kono", "coulomb"),
                       properties=PairProperties(0.8, 0.3), gravity=(0.0, -9.80665e-3))


def measure(system, integrator, steps, repeats=3, warmup=20):
    """Time ``repeats`` blocks of ``steps`` steps after ``warmup``; the record of the fastest block.

    The fastest block is reported because other processes on a shared machine only ever slow a
    block down; ``load_average`` records how busy the machine was, and ``cpu_s`` (the process's CPU
    time of the fastest block) leaves out the time the process waited for a core.
    """
    eng = SerialEngine(system, integrator)
    eng.step(warmup)
    wall = cpu = np.inf
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        eng.step(steps)
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    n = system.n_media
    return {"name": f"serial_bed_{n}_{integrator}", "device": cpu_model(), "platform": "serial",
            "precision": "double", "integrator": integrator, "n_particles": n,
            "n_boundary": system.n_boundary, "dt": eng.dt, "steps": steps, "wall_s": wall,
            "steps_per_s": steps / wall, "particle_steps_per_s": n * steps / wall,
            "cpu_s": cpu, "particle_steps_per_cpu_s": n * steps / cpu,
            "repeats": repeats, "load_average": os.getloadavg()[0],
            "contacts_per_particle": 2 * _contacts(eng) / n,
            "neighbour_builds": eng.field.neighbours.builds}


def _contacts(eng):
    x, v, w = eng.field.contact_space(eng.positions[:eng.system.n_media],
                                      eng.velocities[:eng.system.n_media],
                                      eng.omega[:eng.system.n_media],
                                      eng.system.boundary_state(eng.time))
    return len(eng.field.evaluate(x, v, w).i)


def plot(records, path):
    """Particle-steps/s against the number of particles, one line per integrator."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for integ in INTEGRATORS:
        rows = sorted((r["n_particles"], r["particle_steps_per_s"]) for r in records
                      if r["integrator"] == integ)
        if rows:
            ax.plot(*zip(*rows), "o-", label=integ)
    ax.axhline(5e5, color="k", ls="--", lw=1, label="target 5e5")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("media particles")
    ax.set_ylabel("particle-steps / s (one core)")
    ax.set_title(f"serial engine, 2-D bed, float64\n{records[0]['device']}", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    """Run the benchmark and write the JSON and PNG files."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 40000])
    p.add_argument("--steps", type=int, default=200, help="steps per timed block (3 blocks)")
    p.add_argument("--out", default="benchmarks")
    args = p.parse_args(argv)
    records = []
    for n in args.sizes:
        system = bed(n)
        for integ in INTEGRATORS:
            rec = measure(system, integ, args.steps)
            records.append(rec)
            print(f"{rec['name']}: {rec['particle_steps_per_s']:.3g} particle-steps/s "
                  f"({rec['particle_steps_per_cpu_s']:.3g} per CPU second) "
                  f"({rec['steps_per_s']:.1f} steps/s, {rec['contacts_per_particle']:.2f} "
                  f"contacts per particle)", flush=True)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "serial.json"), "w") as f:
        json.dump(records, f, indent=2)
    plot(records, os.path.join(args.out, "serial.png"))


if __name__ == "__main__":
    main()
