"""Shared pieces of the benchmark scripts (bench_accuracy, bench_stability, bench_scaling,
bench_economy): engines by name, the 2-D test bed, timing and JSON records.

An engine is named ``serial`` (:class:`vibro_openmm.serial.SerialEngine`, float64) or
``<Platform>:<precision>`` (:class:`vibro_openmm.engine.runner.OpenMMEngine`), e.g. ``CPU:mixed``,
``OpenCL:single``, ``CUDA:mixed``, ``Reference:double``.

Units: mm, ms, g; m/s; wall times in s.
"""

import json
import os
import platform as host
import sys
import time

import numpy as np

from vibro_openmm.contact import ContactModel, PairProperties
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.serial import SerialEngine
from vibro_openmm.validation import BALL_RADIUS, box_walls, lattice_bed, make_system

#: The bed's box vibrates vertically at this frequency (1/ms) and amplitude (mm): 30 Hz, 1 mm.
BED_FREQUENCY, BED_AMPLITUDE = 0.03, 1.0
#: Gravity, mm/ms^2.
GRAVITY = (0.0, -9.80665e-3)
#: Full model of the benchmarks: Kuwabara-Kono e = 0.8 at 0.5 m/s, Coulomb 0.3, rolling 0.01.
FULL_MODEL = ContactModel("hertz_kuwabara_kono", "coulomb", "constant")
FULL_PROPERTIES = PairProperties(0.8, 0.3, 0.01)


def cpu_model():
    """CPU model name from /proc/cpuinfo (or the platform's processor string)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return host.processor() or host.machine()


def parse_engine(spec):
    """``"serial"`` -> ("serial", "double"); ``"CUDA:mixed"`` -> ("CUDA", "mixed")."""
    if spec == "serial":
        return "serial", "double"
    plat, _, precision = spec.partition(":")
    return plat, precision or None


def make_engine(system, spec, integrator, dt, fused=None):
    """Engine ``spec`` (module docstring) on ``system`` with ``integrator`` and ``dt`` (ms)."""
    plat, precision = parse_engine(spec)
    if plat == "serial":
        return SerialEngine(system, integrator, dt)
    from vibro_openmm.engine.runner import OpenMMEngine
    if plat in ("CPU", "Reference"):
        precision = None  # fixed by the platform (CPU mixed, Reference double)
    return OpenMMEngine(system, integrator, dt, platform=plat, precision=precision, fused=fused)


def device_name(engine):
    """Card or CPU name the engine runs on."""
    ctx = getattr(engine, "context", None)
    if ctx is None:
        return cpu_model()
    plat = ctx.getPlatform()
    for key in ("DeviceName", "CudaDeviceName", "OpenCLDeviceName"):
        try:
            name = plat.getPropertyValue(ctx, key)
        except Exception:  # noqa: BLE001 - OpenMM raises a bare Exception for unknown keys
            continue
        if name:
            return name
    return cpu_model()


def advance(engine, steps):
    """Take ``steps`` steps without the engine's per-call guard (OpenMM) and wait for the device.

    The OpenMM engine's ``step`` checks overlaps on the host after each call; a benchmark times the
    integrator alone and checks once afterwards (:func:`check`).
    """
    if hasattr(engine, "integrator") and hasattr(engine, "context"):
        engine.integrator.step(int(steps))
        engine.context.getState(getPositions=True)  # synchronises with the device
    else:
        engine.step(int(steps))


def check(engine):
    """Guard of the OpenMM engine (non-finite state, runaway overlap); no-op for the serial one."""
    if hasattr(engine, "_check"):
        engine._check()
    elif not np.isfinite(engine.positions).all():
        raise FloatingPointError("serial engine: non-finite positions")


def timed(engine, steps, repeats=3, warmup=5):
    """Fastest wall time (s) of ``repeats`` blocks of ``steps`` steps after ``warmup`` steps.

    The fastest block is kept because other processes on a shared machine only slow blocks down.
    """
    advance(engine, warmup)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        advance(engine, steps)
        best = min(best, time.perf_counter() - start)
    check(engine)
    return best


def record(name, engine, spec, steps, wall, **extra):
    """JSON record of one measurement (the fields of benchmarks/README.md, the machine's load, the
    OpenMM version and the command line, plus ``extra``)."""
    plat, _ = parse_engine(spec)
    s = engine.system
    precision = getattr(engine, "precision", "double")
    out = {"name": name, "device": device_name(engine), "platform": plat, "precision": precision,
           "integrator": engine.integrator_name, "n_particles": int(s.n_media),
           "n_boundary": int(s.n_boundary),
           "dt": float(engine.dt), "steps": int(steps), "wall_s": float(wall),
           "steps_per_s": steps / wall if wall > 0 else None,
           "particle_steps_per_s": s.n_media * steps / wall if wall > 0 else None,
           "load_average": os.getloadavg()[0], "openmm": _openmm_version(),
           "command": " ".join(["python", *sys.argv])}
    out.update(extra)
    return out


def _openmm_version():
    try:
        import openmm
        return openmm.__version__
    except ImportError:
        return None


def bed(n_particles, model=FULL_MODEL, properties=FULL_PROPERTIES, walls=True, seed=0,
        vibrate=True, speed=0.1, shuffle=False):
    """2-D bed of about ``n_particles`` 3 mm steel balls in a box (the bench_serial.py bed).

    Hexagonal packing with 1 um overlap, random velocities (``speed`` m/s per component), gravity,
    a box of flat wall arcs (one per ball diameter, 1/3 empty above the bed) vibrating vertically
    at 30 Hz and 1 mm when ``vibrate``. Without ``walls`` the media are alone.
    The media are numbered row by row (neighbours close in memory), or in a random order with
    ``shuffle``: the worst locality, towards which a long run in which the media mix drifts.
    """
    r = BALL_RADIUS
    nx = max(2, int(round(np.sqrt(n_particles * np.sqrt(3) / 2))))
    ny = max(2, int(round(n_particles / nx)))
    pos, vel, width, height = lattice_bed(nx, ny, r, -0.001, speed, seed=seed, hexagonal=True)
    if shuffle:
        order = np.random.default_rng(seed).permutation(len(pos))
        pos, vel = pos[order], vel[order]
    kwargs = {}
    if walls:
        kwargs["walls"] = box_walls(width, height * 1.5, 2 * r)
        law = MotionLaw(translation=(Harmonic(BED_FREQUENCY, (0.0, BED_AMPLITUDE)),)) if vibrate \
            else MotionLaw()
        kwargs["motions"] = (law,)
    return make_system(pos, vel, r, speed_ref=0.5, model=model, properties=properties,
                       gravity=GRAVITY, **kwargs)


def write_json(records, path):
    """Write the records (a list of dicts) to ``path`` (directories created)."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        json.dump(records, f, indent=2, default=_json_default)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path):
    """Lay out, write (PNG, 120 dpi) and close a matplotlib figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)


#: E* of steel on steel, MPa (N/mm^2), for the force-evaluation benchmarks.
STEEL_E_STAR = 1.154e5


def contact_force(radius, is_boundary, normal, cutoff, include_elastic, *, half_length,
                  curvature=None):
    """The force-evaluation benchmarks' DEMContactForce: one steel type, Kuwabara-Kono (A = 2e-5
    ms), Coulomb mu = 0.3 with gamma_t = 1000 /ms, rolling mu_r = 0.01; boundary arcs on body 0
    with their own segment ids, body-frame normals ``normal`` (N, 2), half-lengths ``half_length``
    (N,) mm and curvatures ``curvature`` (N,) 1/mm (default 0: flat), each an arc of its own circle
    (:func:`vibro_openmm.geometry.arcs.arc_lines`; docs/model.md 2a); a boundary row's ``radius``
    is its arc's reach (:class:`vibro_openmm.system.DEMSystem`); cutoff in mm."""
    from vibro_openmm.geometry.arcs import arc_lines
    from vibro_openmm.plugin import DEMContactForce
    force = DEMContactForce(1)
    force.setNormalLaw(DEMContactForce.HertzKuwabaraKono)
    force.setTangentialLaw(DEMContactForce.Coulomb)
    force.setRollingLaw(DEMContactForce.RollingConstant)
    force.setIncludeElastic(include_elastic)
    force.setCutoffDistance(cutoff)
    force.setPairParameters(0, 0, STEEL_E_STAR, 2.0e-5, 0.0, 0.3, 1000.0, 0.01)
    curvature = np.zeros(len(radius)) if curvature is None else np.asarray(curvature, float)
    start, end = arc_lines(curvature, half_length)
    for k in range(len(radius)):
        role = DEMContactForce.Boundary if is_boundary[k] else DEMContactForce.Medium
        force.addParticle(float(radius[k]), 0, role, 0 if is_boundary[k] else -1,
                          k if is_boundary[k] else -1, *normal[k])
        if is_boundary[k]:
            force.setBoundaryArc(k, float(curvature[k]), *map(float, start[k]), *map(float, end[k]))
    return force
