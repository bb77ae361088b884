"""The main job: build and settle a section, vibrate it, stream the statistics, write the results.

:func:`run_job` is what ``vibro-openmm run`` and ``vibro-openmm demo`` do. Everything a user can get
wrong (scene keys, platform, time step past the stability limit, an overlapping start) is checked
before the output directory is touched. During the run the results so far, the checkpoint and the
trajectory are written atomically or appended, so an interrupted run leaves a consistent directory
that ``--resume`` continues exactly: the vibration advances in blocks of a fixed number of steps,
and a resumed run replays none and skips none of them. Units: mm, ms, g.

Output directory::

    scene.toml      the checked scene, defaults filled in
    results.h5      per-segment statistics and technology, fields, provenance (docs/results.md)
    summary.md      headline numbers and problem areas; plots/*.png
    report.html     summary.md with every plot embedded, one self-contained page
    trajectory.h5   MDTraj HDF5 trajectory (when asked)
    vtk/            ParaView time series written during the run (output.vtk_interval_steps)
    checkpoint.h5   the state to resume from (kept after the end, so a run can be extended)
"""

import dataclasses
import hashlib
import json
import math
import os
import sys
import time as _time
import tomllib
from pathlib import Path

import numpy as np

from . import __version__, atomic, contact, loading
from .checkpoint import read_checkpoint, write_checkpoint
from .contact import effective_modulus
from .errors import RunInterrupted, UserError
from .events import concatenate_events
from .guard import OVERLAP_LIMIT
from .interrupts import DeferredSignals
from .progress import PhaseProgress
from .section import build_section, check_start, initial_overlaps
from .system import DEMSystem
from .technology import models
from .technology.fields import FieldAverager
from .technology.segments import SegmentTable
from .technology.sections import section_plane
from .technology.arcbins import arc_bins, check_bin_length
from .technology.batchmeans import BinStatistics, batch_period
from .technology.convergence import (ConvergenceMonitor, checked_bodies, convergence_rule,
                                     outlook, outlook_lines, summary_line, widest_rows)
from .technology.stats import SegmentStatistics, elastic_limit_speed
from .technology.window import container_body, observation_window
from .timestep import ACCURACY_WARNINGS, check_stability, steps_covering

ENGINES = ("openmm", "serial")
PROGRESS_MODES = ("bar", "quiet", "jsonl")
#: Largest number of steps between two progress reports (the guards judge every step of a block
#: at its end).
MAX_BLOCK_STEPS = 2000
CHECKPOINT = "checkpoint.h5"
#: Keys of the scene's technology table that set the statistics, not the models.
STATISTICS_KEYS = ("min_impact_speed_m_s", "bin_length_mm", "observe_from_ms",
                   "observe_from_periods", "fields_frame")
RESULTS = "results.h5"


@dataclasses.dataclass
class JobOptions:
    """Options of :func:`run_job` (command-line flags).

    Attributes
    ----------
    engine : {"openmm", "serial"}
    platform, precision : str, optional
        OpenMM platform and precision (default: the fastest available; see engine.platforms).
    duration : float, optional
        Simulated vibration time, ms (default: the scene's run.duration_ms).
    resume : bool
        Continue from ``checkpoint.h5`` in the output directory.
    progress : {"bar", "quiet", "jsonl"}
    trajectory_interval : int, optional
        Trajectory every K steps (default: the scene's output.trajectory_interval_steps; 0 off).
    force : bool
        Run a time step past the integrator's stability limit.
    device_index : int, optional
        The GPU to run on (OpenMM's ``DeviceIndex`` on CUDA and OpenCL; ignored, with a note in
        the provenance's ``reasons``, on CPU and Reference and by the serial engine).
    integrator_impl : {"native", "custom"}
        The OpenMM engine's integrator: the plugin's DEMAdamsIntegrator (default; the
        CustomIntegrator where a scheme has no native kernel) or the CustomIntegrator, the
        readable definition of the scheme (docs/native.md).
    until_converged : bool, optional
        Run until the intervals converge (docs/technology.md 8); ``duration`` is then the
        longest simulated time (default: the scene's run.until_converged).
    """

    engine: str = "openmm"
    platform: str | None = None
    precision: str | None = None
    duration: float | None = None
    resume: bool = False
    progress: str = "bar"
    trajectory_interval: int | None = None
    force: bool = False
    device_index: int | None = None
    integrator_impl: str = "native"
    until_converged: bool | None = None


@dataclasses.dataclass
class JobSummary:
    """What a finished job reports: paths and headline numbers; ``convergence``: the record of a
    run until converged (:meth:`ConvergenceMonitor.final`), else None; ``outlook``: what its
    intervals give and what a longer run would add
    (:func:`~vibro_openmm.technology.convergence.outlook`); ``wall_time`` (s) is the whole job's,
    ``settle_wall_time`` (s) its settling and stiffening."""

    out_dir: Path
    results: Path
    plots: list
    simulated_time: float
    wall_time: float
    steps: int
    events: int
    headline: dict
    convergence: dict | None = None
    settle_wall_time: float = 0.0
    outlook: dict | None = None

    @property
    def steps_per_s(self):
        """Steps a second of wall time of the vibration run alone (settling and stiffening, which
        ``wall_time`` includes, left out)."""
        return self.steps / max(self.wall_time - self.settle_wall_time, 1e-9)


def check_options(opts):
    """Refuse (UserError, naming the option) a JobOptions value outside its range."""
    if opts.engine not in ENGINES:
        raise UserError(f"--engine {opts.engine!r}: use one of {', '.join(ENGINES)}")
    if opts.progress not in PROGRESS_MODES:
        raise UserError(f"--progress {opts.progress!r}: use one of {', '.join(PROGRESS_MODES)}")
    if opts.duration is not None and not opts.duration > 0:
        raise UserError(f"--duration {opts.duration!r} ms: give a positive duration, e.g. 50ms")
    if opts.trajectory_interval is not None and not opts.trajectory_interval >= 0:
        raise UserError(f"--trajectory {opts.trajectory_interval!r}: give a number of steps "
                        ">= 0 between frames (0 writes no trajectory)")
    if opts.device_index is not None and (isinstance(opts.device_index, bool) or
                                          not isinstance(opts.device_index, int) or
                                          opts.device_index < 0):
        raise UserError(f"--device {opts.device_index!r}: give a device index >= 0 (0 is the first "
                        "GPU that CUDA or OpenCL sees)")


def make_engine(system, scheme, dt, opts, overlap_limit=OVERLAP_LIMIT):
    """The engine of a run: the serial engine or an OpenMMEngine with the options' platform,
    precision, device and integrator (dt in ms), its overlap guard at ``overlap_limit`` (a
    fraction of the radius: ``run.overlap_limit`` in a job's settling, stiffening and vibration
    run)."""
    if opts.engine == "serial":
        from .serial import SerialEngine
        return SerialEngine(system, scheme, dt, allow_unstable=opts.force,
                            overlap_limit=overlap_limit)
    from .engine.runner import OpenMMEngine
    return OpenMMEngine(system, scheme, dt, platform=opts.platform, precision=opts.precision,
                        allow_unstable=opts.force, device_index=opts.device_index,
                        integrator_impl=opts.integrator_impl, overlap_limit=overlap_limit)


def job_fingerprint(scene_toml, opts, duration, until_converged):
    """The checkpoint's key: scene, engine options and duration (a run until converged: also
    that, so a fixed-duration run keeps its key)."""
    key = json.dumps([scene_toml, opts.engine, opts.platform, opts.precision, duration,
                      opts.integrator_impl] + (["until_converged"] if until_converged else []))
    return hashlib.sha256(key.encode()).hexdigest()


def _part_material(scene):
    bodies = scene.data["bodies"]
    parts = [b for b in bodies if b["role"] == "part"] or bodies
    return scene.material(parts[0]["material"]) if parts else scene.material(
        scene.data["media"]["material"])


class RunProgress:
    """Progress reporting: a tqdm bar, nothing, or one JSON object per line on stdout."""

    def __init__(self, mode, total_steps, dt, done=0, convergence=None):
        self.mode, self.total, self.dt = mode, total_steps, dt
        self.convergence = convergence
        self.t0, self.done0 = _time.perf_counter(), done
        self.events = 0
        self.bar = None
        if mode == "bar":
            from tqdm import tqdm
            self.bar = tqdm(total=total_steps, initial=done, unit="step", file=sys.stderr,
                            dynamic_ncols=True)

    def update(self, done, n_events, sim_time):
        self.events += n_events
        wall = max(_time.perf_counter() - self.t0, 1e-9)
        rate = (done - self.done0) / wall
        left = (self.total - done) / rate if rate > 0 else float("inf")
        monitor = self.convergence
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix_str(f"t={sim_time:.2f} ms, {self.events / wall:.0f} contacts "
                                     "per wall s"
                                     + (f", {monitor.progress_text()}" if monitor else ""))
        elif self.mode == "jsonl":
            line = {"sim_time_ms": sim_time, "steps": done, "total_steps": self.total,
                    "steps_per_s": rate, "events": self.events,
                    "events_per_s": self.events / wall, "eta_s": left}
            if monitor is not None:
                line.update({"widest_half_width": monitor.last.overall if monitor.last else None,
                             "convergence_target": monitor.rule.target})
            print(json_line(line), flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def say(opts, record, text):
    """A phase message: a line on stderr with the bar, a JSON line on stdout, nothing when quiet."""
    if opts.progress == "bar":
        print(text, file=sys.stderr, flush=True)
    elif opts.progress == "jsonl":
        print(json_line(record), flush=True)


def json_line(record):
    """One line of strict JSON (RFC 8259) for the jsonl and quiet modes: a non-finite number
    (an undefined mean, a bed too shallow for a bulk packing fraction) becomes null."""
    return json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v
                       for k, v in record.items()}, allow_nan=False)


#: Largest static overlap of settling, as a fraction of the media radius, that the softening allows.
SETTLE_OVERLAP = 0.01


def settle_softening(system, requested, overlap=SETTLE_OVERLAP):
    """The modulus factor of settling: ``requested``, raised where it would let the bed's weight
    press media into each other deeper than ``overlap`` R.

    The deepest ball of a bed of height H carries about the weight of the column above it,
    F = m g H / (2 R), doubled for the dynamics of settling; a Hertz contact of two balls
    (R* = R/2) carries F at the overlap delta = (3 F / (4 E* sqrt(R*)))^(2/3), a linear one at
    delta = F / k_n. The factor keeps delta <= overlap R with the smallest media-media E*
    (or k_n), so soft media (polymers, E of a few GPa) are not softened into runaway overlaps
    while steel keeps the 16-times longer time step of 1e-3.

    Parameters
    ----------
    system : DEMSystem
        Placed media (their spread in y gives H), masses (g), radii (mm), gravity (mm/ms^2).
    requested : float
        The scene's ``run.settle_softening``.
    overlap : float
        Allowed static overlap over the mean radius.

    Returns
    -------
    float
        The factor used, in [requested, 1].
    """
    n = system.n_media
    r, m = float(np.mean(system.radius[:n])), float(np.mean(system.mass[:n]))
    height = float(np.ptp(system.positions[:n, 1])) + 2.0 * r
    force = 2.0 * m * float(np.linalg.norm(system.gravity)) * height / (2.0 * r)
    types = np.unique(system.type[:n])
    delta = overlap * r
    if system.table.model.normal == "linear":
        needed = force / delta / float(np.min(system.table.k_n[np.ix_(types, types)]))
    else:
        e_star = float(np.min(system.table.e_star[np.ix_(types, types)]))
        needed = 3.0 * force / (4.0 * np.sqrt(0.5 * r) * delta ** 1.5) / e_star
    return float(min(1.0, max(requested, needed)))


def settle_request(scene):
    """The softening of settling relative to the run's moduli: ``run.settle_softening`` is a
    factor on the real moduli, so a run already softened by ``contact.stiffness_scale`` settles
    at settle_softening / stiffness_scale of its own (at most 1)."""
    return min(1.0, scene.data["run"]["settle_softening"] /
               scene.data["contact"]["stiffness_scale"])


def settle_section(section, opts, scheme, dt):
    """Settle placed media (bodies at rest); return the settled system and the settle record."""
    scene = section.scene
    run = scene.data["run"]
    system = section.system
    if not run["settle"] or section.placement.method == "explicit" or system.n_media == 0:
        return system, None
    factor = settle_softening(system, settle_request(scene))
    scale = scene.data["contact"]["stiffness_scale"]
    soft = dataclasses.replace(system, table=contact.softened_table(system.table, factor))
    soft_dt = dt * np.nanmin(soft.table.contact_time) / np.nanmin(system.table.contact_time)
    say(opts, {"phase": "settle", "media": system.n_media, "softening": factor,
                "dt_ms": soft_dt, "max_ms": run["settle_max_ms"]},
         f"settling {system.n_media} media under gravity (bodies at rest, moduli x "
         f"{factor * scale:.3g}" + (f", raised from run.settle_softening = "
                                    f"{run['settle_softening']:g} to keep the settling overlap "
                                    f"below {SETTLE_OVERLAP:g} R"
                                    if factor > settle_request(scene) else "")
         + f", dt {soft_dt * 1e3:.3g} us)...")
    bar = []

    def on_check(time, max_time, ke, threshold, t_fall):
        # the kinetic energy against the rest criterion of loading.settle; the time left is to
        # settle_max_ms (an upper bound: settling stops earlier at rest)
        if not bar:
            bar.append(PhaseProgress(opts.progress, "settle", max_time, "ms"))
        bar[0].update(time, f"kinetic energy {ke:.3g} mJ, at rest below {threshold:.3g} mJ "
                            f"(after {t_fall:.3g} ms)",
                      sim_time_ms=time, max_ms=max_time, kinetic_energy_mj=ke,
                      rest_threshold_mj=threshold, free_fall_ms=t_fall)

    try:
        result = loading.settle(soft, section.bodies,
                                lambda s: make_engine(s, scheme, soft_dt, opts,
                                                      run["overlap_limit"]),
                                max_time=run["settle_max_ms"], on_check=on_check)
    finally:
        for b in bar:
            b.close()
    say(opts, {"phase": "settled", "settled": bool(result.settled), "time_ms": result.time,
                "wall_s": result.wall_time, "packing_fraction": result.bed.packing_fraction},
         f"settled: {result.time:.3g} ms simulated in {result.wall_time:.0f} s, packing fraction "
         f"{result.bed.packing_fraction:.3f}" + ("" if result.settled else
                                                 " (stopped at settle_max_ms, not at rest)"))
    n = system.n_media
    settled = dataclasses.replace(
        system,
        positions=np.vstack([result.positions, system.positions[n:]]),
        velocities=np.vstack([result.velocities, system.velocities[n:]]),
        omega=np.concatenate([result.omega, system.omega[n:]]), time=0.0)
    record = {"settled": bool(result.settled), "settle_time_ms": float(result.time),
              "settle_wall_s": float(result.wall_time),
              "packing_fraction": float(result.bed.packing_fraction),
              "fill_height_mm": float(result.bed.fill_height)}
    settled, stiffen_record = stiffen(settled, factor, scheme, dt, opts, run["overlap_limit"])
    record.update(stiffen_record)
    return settled, record


#: Stiffening after a softened settle (:func:`stiffen`): the number of stages per factor of 10 in
#: the moduli, the length of a stage in its own contact times, and the media drag of a stage as
#: 1 / (that many of its contact times).
STIFFEN_STAGES_PER_DECADE = 1.7
STIFFEN_CONTACT_TIMES = 150.0
STIFFEN_DRAG_CONTACT_TIMES = 20.0


def stiffening_factors(softening):
    """The modulus factors of the stiffening stages after a settle at ``softening`` (< 1): a
    geometric sequence from it to 1, about 4x a stage (STIFFEN_STAGES_PER_DECADE); empty at 1."""
    if softening >= 1.0:
        return []
    stages = int(np.ceil(STIFFEN_STAGES_PER_DECADE * np.log10(1.0 / softening)))
    return [float(softening ** (1.0 - k / stages)) for k in range(1, stages + 1)]


def stiffen(system, softening, scheme, dt, opts, overlap_limit=OVERLAP_LIMIT):
    """Bring media settled at the moduli x ``softening`` to the real moduli, at rest.

    A bed settled soft carries its weight at overlaps (1/softening)^(2/3) times those of the real
    moduli (Hertz): 86x at 1.25e-3. Started at once with the real moduli it pops: the demo's
    settled bed went from a mean media speed of 0.10 m/s to 0.89 m/s (largest 4.4 m/s) within
    0.2 ms of the vibration run (benchmarks/README.md, "The settled bed's start"), and overlaps
    left by the soft run can exceed the real system's contact search (its initial-state guard).
    Here the moduli return to the real ones in stages (:func:`stiffening_factors`), each run from
    rest (media velocities and spins zero, bodies at rest) for STIFFEN_CONTACT_TIMES of its
    contact times at the time step scaled with them, with a media drag of
    1 / (STIFFEN_DRAG_CONTACT_TIMES contact times): the bed expands to the overlaps of the real
    moduli and the energy that frees is dissipated. About 37,500 steps of the real time step from
    a softening of 1.25e-3.

    Parameters
    ----------
    system : DEMSystem
        The settled section (real moduli, motion laws, time 0).
    softening : float
        The settle's modulus factor.
    scheme : str
    dt : float
        Vibration time step, ms.
    opts : JobOptions
    overlap_limit : float
        The engines' overlap limit, a fraction of the radius (``run.overlap_limit``).

    Returns
    -------
    (DEMSystem, dict)
        The system with the stiffened media at rest, and the record fields ``stiffen_stages``,
        ``stiffen_wall_s`` and ``start_overlap_mm`` (the largest overlap of the start,
        :func:`~vibro_openmm.section.initial_overlaps`).
    """
    factors = stiffening_factors(softening)
    if not factors or system.n_media == 0:
        return system, {"stiffen_stages": 0}
    start = _time.perf_counter()
    n = system.n_media
    real_tc = float(np.nanmin(system.table.contact_time))
    say(opts, {"phase": "stiffen", "stages": len(factors)},
         f"stiffening the settled bed to the real moduli in {len(factors)} stages...")
    positions = system.positions[:n]
    rest = loading.hold_bodies(dataclasses.replace(
        system, velocities=np.zeros_like(system.velocities), omega=np.zeros_like(system.omega)))
    bar = PhaseProgress(opts.progress, "stiffen", len(factors), "stage")
    for k, factor in enumerate(factors, 1):
        table = contact.softened_table(system.table, factor)
        tc = float(np.nanmin(table.contact_time))
        drag = 1.0 / (STIFFEN_DRAG_CONTACT_TIMES * tc)
        stage = dataclasses.replace(
            rest, table=table, drag_linear=system.drag_linear + drag,
            drag_angular=system.drag_angular + drag,
            positions=np.vstack([positions, rest.positions[n:]]))
        engine = make_engine(stage, scheme, dt * tc / real_tc, opts, overlap_limit)
        engine.run(STIFFEN_CONTACT_TIMES * tc)
        positions = np.array(engine.positions[:n])
        bar.update(k, f"stage {k} of {len(factors)}, moduli x {factor:.3g}", stage=k,
                   stages=len(factors), modulus_factor=factor)
    bar.close()
    stiff = dataclasses.replace(
        system, positions=np.vstack([positions, system.positions[n:]]),
        velocities=np.vstack([np.zeros((n, 2)), system.velocities[n:]]),
        omega=np.concatenate([np.zeros(n), system.omega[n:]]))
    overlaps = initial_overlaps(stiff)
    overlap = overlaps[0][2] if overlaps else 0.0
    wall = _time.perf_counter() - start
    say(opts, {"phase": "stiffened", "wall_s": wall, "start_overlap_mm": overlap},
         f"stiffened in {wall:.0f} s: largest overlap {overlap:.2g} mm")
    return stiff, {"stiffen_stages": len(factors), "stiffen_wall_s": wall,
                   "start_overlap_mm": overlap}


def _field_grid(section, t_start, period):
    """The section's field averager: a grid over the bodies' bounds at rest, in the container's
    frame (``technology.fields_frame``) or the lab's, from ``t_start`` (ms) over whole periods."""
    scene = section.scene
    x, y, spacing = _field_axes(section)
    k = container_body(scene.data["bodies"])
    if scene.data["technology"]["fields_frame"] == "container" and k is not None:
        return FieldAverager(x, y, spacing, frame=scene.motion_laws()[k], frame_name="container",
                             t_start=t_start, period=period)
    return FieldAverager(x, y, spacing, t_start=t_start, period=period)


def run_duration(run, duration=None, until_converged=False):
    """The (longest) simulated time of a vibration run and what set it.

    Parameters
    ----------
    run : dict
        The scene's ``run`` table.
    duration : float or None
        ``--duration``, ms (None: not given).
    until_converged : bool
        Whether the run goes until converged.

    Returns
    -------
    source : str
        "--duration" where given; else "run.max_duration_ms" for a run until converged that sets
        it; else "run.duration_ms".
    duration : float
        ms.
    """
    if duration is not None:
        return "--duration", duration
    if until_converged and run.get("max_duration_ms") is not None:
        return "run.max_duration_ms", run["max_duration_ms"]
    return "run.duration_ms", run["duration_ms"]


def prepare_job(scene, out_dir, opts, checkpoint_name=CHECKPOINT):
    """Check everything and build the section; touches nothing on disk.

    ``checkpoint_name`` is the file a resumed run needs in ``out_dir`` (a batched run's members
    hold ``batch.json`` instead, :mod:`vibro_openmm.batch`).

    A run until converged (``opts.until_converged``, else ``run.until_converged``) runs at most
    ``--duration``, else ``run.max_duration_ms``, else ``run.duration_ms``; one too short for an
    interval is refused (:func:`~vibro_openmm.technology.convergence.convergence_rule`).

    Returns
    -------
    dict
        section, scheme, dt, duration (the longest, ms), total_steps, fingerprint, window (the
        :class:`~vibro_openmm.technology.window.ObservationWindow`), convergence (the
        :class:`~vibro_openmm.technology.convergence.ConvergenceRule`, None for a run of a fixed
        duration).
    """
    check_options(opts)
    section = build_section(scene)
    if section.system.n_media == 0:
        raise UserError("media: the scene places no media (media.count = 0, no "
                        "media.fill_height_mm, no [[media.particles]]); give a media.count")
    check_start(section.system)
    bin_length(section)
    technology_inputs(scene, section.system)
    check_field_grid(section)
    scheme = scene.data["integrator"]["scheme"]
    check_stability(scheme, section.dt, section.contact_time, opts.force,
                    name="integrator.time_step_ms")
    run = scene.data["run"]
    until = opts.until_converged if opts.until_converged is not None else run["until_converged"]
    cap, duration = run_duration(run, opts.duration, until)
    total = steps_covering(duration, section.dt)
    if total < 1:
        raise UserError(f"--duration {duration} ms is shorter than one time step "
                        f"({section.dt:.4g} ms)")
    window = observation_window(scene, total * section.dt)
    rule = convergence_rule(
        scene, window, duration, section.dt, cap=cap,
        switch="--until-converged" if opts.until_converged else "run.until_converged = true") \
        if until else None
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    checkpoint = out_dir / checkpoint_name
    fingerprint = job_fingerprint(scene.to_toml(), opts, duration, until)
    if opts.resume:
        if not checkpoint.is_file():
            raise UserError(f"--resume: no {checkpoint_name} in {str(out_dir)!r}; run without "
                            "--resume to start")
    elif out_dir.exists() and any(out_dir.iterdir()):
        raise UserError(f"--out {str(out_dir)!r} is not empty; choose a new directory, or "
                        "--resume to continue the run there")
    if opts.engine == "openmm":
        from .engine.platforms import choose_platform
        choose_platform(opts.platform, opts.precision)
    return dict(section=section, scheme=scheme, dt=section.dt, duration=duration,
                total_steps=total, fingerprint=fingerprint, window=window, convergence=rule)


def check_out_dir(out_dir):
    """Refuse an output directory that is a file, lies below a file, or cannot be written (the
    nearest existing folder on its path is not writable); touches nothing."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out {str(out_dir)!r} is a file, not a directory; give a directory "
                        "(a new one is made)")
    existing = out_dir
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UserError(f"--out {str(out_dir)!r}: {str(existing)!r} on its path is a file; give "
                        "a directory path")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"--out {str(out_dir)!r}: {str(existing)!r} is not writable; give a "
                        "directory you can write to")


#: Most cells of the media fields' grid (output.field_grid_mm).
MAX_FIELD_CELLS = 1_000_000


def _field_axes(section):
    """The field grid's x and y cell centres and its spacing (mm), as :func:`_field_grid` makes
    them; a grid of more than :data:`MAX_FIELD_CELLS` cells is refused before it is made."""
    scene = section.scene
    spacing = scene.data["output"]["field_grid_mm"] or 2.0 * scene.data["media"]["diameter_mm"]
    pts = np.vstack([b.bounds for b in section.bodies]) if section.bodies else \
        section.system.positions
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cells = np.prod((hi - lo) / spacing + 1.5)
    if not cells <= MAX_FIELD_CELLS:
        key = "output.field_grid_mm" if scene.data["output"]["field_grid_mm"] else \
            "output.field_grid_mm (default: two media.diameter_mm)"
        raise UserError(f"{key} = {spacing!r}: the media fields over the bodies' "
                        f"{hi[0] - lo[0]:.4g} x {hi[1] - lo[1]:.4g} mm would need about "
                        f"{cells:.3g} grid cells (at most {MAX_FIELD_CELLS:,}); give a coarser "
                        "field_grid_mm, in mm")
    x = np.arange(lo[0], hi[0] + 0.5 * spacing, spacing)
    y = np.arange(lo[1], hi[1] + 0.5 * spacing, spacing)
    return x, y, spacing


def check_field_grid(section):
    """Refuse a media field grid of more than :data:`MAX_FIELD_CELLS` cells."""
    _field_axes(section)


def technology_inputs(scene, system):
    """The technology models' inputs of a scene (:func:`models.inputs_from_table`), the media
    radius the mean of ``system``'s media: built up front, so that a part without hardness or
    yield stress is refused before the run, not while its results are written."""
    n = system.n_media
    tech_table = {k: v for k, v in scene.data["technology"].items()
                  if v is not None and k not in STATISTICS_KEYS}
    part, media = _part_material(scene), scene.material(scene.data["media"]["material"])
    return models.inputs_from_table(tech_table, part, media,
                                    float(np.mean(system.radius[:n])) if n else 1.0,
                                    scene.pair_properties(media.name, part.name).friction)


def load_checkpoint(path):
    """The saved tree of the checkpoint ``path`` (:func:`vibro_openmm.checkpoint.read_checkpoint`:
    plain data, nothing in the file is run); an empty, truncated, foreign or crafted file is a
    UserError."""
    try:
        saved = read_checkpoint(path)
    except UserError as err:
        raise UserError(f"--resume: {err}; run again without --resume in a new "
                        "directory") from None
    if not isinstance(saved.get("fingerprint"), str):
        raise UserError(f"--resume: {path} is not a vibro-openmm checkpoint; run again without "
                        "--resume in a new directory")
    return saved


def checkpoint_fingerprint(path):
    """The fingerprint of the checkpoint ``path``; None where it is missing or not a valid
    checkpoint."""
    try:
        fingerprint = read_checkpoint(path).get("fingerprint")
    except (UserError, OSError):
        return None
    return fingerprint if isinstance(fingerprint, str) else None


def restore_statistics(section, system, total_steps, dt, window, saved):
    """The statistics of :func:`job_statistics`, built as the run built them and set to their
    checkpointed ``saved`` states (``stats``, ``fields``, ``bins``)."""
    stats, fields, bins = job_statistics(section, system, total_steps, dt, window)
    stats.set_state(saved["stats"])
    fields.set_state(saved["fields"])
    bins.set_state(saved["bins"])
    return stats, fields, bins


def record_overrides(scene, opts):
    """Write the command line's settings into the scene's tables, so that ``scene.toml`` and the
    results' ``/scene`` are the scene as run: ``--duration`` (as ``run.max_duration_ms`` for a
    run until converged, else ``run.duration_ms``), ``--until-converged`` and ``--trajectory``
    (``output.trajectory_interval_steps``). Run again, that scene reproduces the run."""
    run = scene.data["run"]
    if opts.until_converged is not None:
        run["until_converged"] = bool(opts.until_converged)
    if opts.duration is not None:
        run["max_duration_ms" if run["until_converged"] else "duration_ms"] = float(opts.duration)
    if opts.trajectory_interval is not None:
        scene.data["output"]["trajectory_interval_steps"] = int(opts.trajectory_interval)


def run_job(scene, out_dir, opts=None):
    """Run the main job on a checked scene into ``out_dir``; return a :class:`JobSummary`."""
    opts = opts or JobOptions()
    job = prepare_job(scene, out_dir, opts)
    record_overrides(scene, opts)
    section, scheme, dt, total = job["section"], job["scheme"], job["dt"], job["total_steps"]
    if scheme in ACCURACY_WARNINGS:
        say(opts, {"phase": "warning", "warning": ACCURACY_WARNINGS[scheme]},
             "warning: " + ACCURACY_WARNINGS[scheme])
    threshold = impact_threshold_warning(scene)
    if threshold:
        say(opts, {"phase": "warning", "warning": threshold}, "warning: " + threshold)
    if job["window"].warning:
        say(opts, {"phase": "warning", "warning": job["window"].warning},
             "warning: " + job["window"].warning)
    out_dir = Path(out_dir)
    ckpt_path = out_dir / CHECKPOINT
    traj_every = opts.trajectory_interval if opts.trajectory_interval is not None else \
        scene.data["output"]["trajectory_interval_steps"]
    field_every = max(1, int(round(scene.data["output"]["field_interval_ms"] / dt)))
    vtk_every = scene.data["output"]["vtk_interval_steps"]
    wall_start = _time.perf_counter()

    if opts.resume:
        saved = load_checkpoint(ckpt_path)
        if saved.get("version") != __version__ or "bins" not in saved:
            raise UserError(f"--resume: {ckpt_path} was written by vibro-openmm "
                            f"{saved.get('version', '(unknown)')} without the state this version "
                            f"({__version__}) keeps; run again without --resume")
        if saved["fingerprint"] != job["fingerprint"]:
            raise UserError(f"--resume: {ckpt_path} belongs to another scene or other options "
                            "(engine, platform, precision, duration); resume with the same ones")
        try:
            system = DEMSystem.from_state(saved["system"])
            engine = make_engine(system, scheme, dt, opts, scene.data["run"]["overlap_limit"])
            engine.set_state(saved["engine"])
            stats, fields, bins = restore_statistics(section, system, total, dt, job["window"],
                                                     saved)
            done = int(saved["steps"])
            monitor = None
            if job["convergence"]:
                monitor = ConvergenceMonitor(job["convergence"])
                monitor.set_state(saved["convergence"])
            settle_record = saved["settle"]
            all_events = [concatenate_events([saved["events"]])] if len(saved["events"]) else []
            wall_before, traj_frames = float(saved["wall_time"]), int(saved["trajectory_frames"])
            vtk_frames = int(saved.get("vtk_frames", 0))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
            raise UserError(f"--resume: {ckpt_path} does not hold the state of this run "
                            f"({type(err).__name__}: {str(err)[:120]}); run again without "
                            "--resume in a new directory") from None
    else:
        system, settle_record = settle_section(section, opts, scheme, dt)
        engine = make_engine(system, scheme, dt, opts, scene.data["run"]["overlap_limit"])
        stats, fields, bins = job_statistics(section, system, total, dt, job["window"])
        monitor = ConvergenceMonitor(job["convergence"]) if job["convergence"] else None
        done, all_events, wall_before, traj_frames, vtk_frames = 0, [], 0.0, 0, 0
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            atomic.write_text(out_dir / "scene.toml", scene.to_toml())
        except OSError as err:
            raise UserError(f"--out {str(out_dir)!r} cannot be written ({err.strerror or err}); "
                            "give a directory you can write to") from None
    for name in (CHECKPOINT, RESULTS, "scene.toml"):      # left by a run killed mid-write
        atomic.remove_stale(out_dir / name)

    traj = None
    if traj_every:
        from .trajectory import TrajectoryWriter
        traj = TrajectoryWriter(out_dir / "trajectory.h5", system,
                                keep_frames=traj_frames if opts.resume else None)
    vtk = run_vtk_series(scene, out_dir, system, stats, vtk_frames if opts.resume else None) \
        if vtk_every else None
    inputs = technology_inputs(scene, system)
    keep_log = scene.data["output"]["event_log"]
    interval = scene.data["output"]["checkpoint_minutes"] * 60.0
    progress = RunProgress(opts.progress, total, dt, done, convergence=monitor)
    n = system.n_media
    scale, normal = scene.data["contact"]["stiffness_scale"], system.table.model.normal

    def save(done):
        if traj is not None:
            traj.flush()
        write_checkpoint(ckpt_path, {
            "fingerprint": job["fingerprint"], "system": system.state(),
            "engine": engine.get_state(), "stats": stats.state(), "fields": fields.state(),
            "bins": bins.state(), "convergence": monitor.state() if monitor else None,
            "steps": int(done), "settle": settle_record, "events": concatenate_events(all_events),
            "wall_time": wall_before + _time.perf_counter() - wall_start,
            "trajectory_frames": traj.frames if traj is not None else 0,
            "vtk_frames": vtk.frames if vtk is not None else 0, "version": __version__})

    def write_frame():
        traj.write(engine.time, engine.positions, engine.angle[:n], engine.velocities,
                   engine.omega[:n])

    def write_vtk():
        vtk.write(engine.time, engine.positions, engine.velocities, engine.angle,
                  engine.omega, run_segment_table(stats, bins, inputs))

    def begin():
        if traj is not None:
            write_frame()
        if vtk is not None:
            write_vtk()

    def record(done, events):
        events = contact.real_moduli_events(events, scale, normal)
        stats.update(events, engine.time)
        bins.update(events, engine.time)
        if keep_log and len(events):
            all_events.append(events)
        if done % field_every == 0:
            fields.add(engine.positions[:n], engine.velocities[:n], system.mass[:n],
                       system.radius[:n], engine.time)
        if traj is not None and done % traj_every == 0:
            write_frame()
        if vtk is not None and done % vtk_every == 0:
            write_vtk()

    try:
        done = run_blocks(engine, done, total, [field_every, traj_every, vtk_every], record, save,
                          progress, interval, begin=begin if done == 0 else None,
                          next_stop=monitor.next_stop if monitor else None,
                          stop=(lambda done: monitor.check(bins)) if monitor else None)
    finally:
        if traj is not None:
            traj.close()

    wall = wall_before + _time.perf_counter() - wall_start
    provenance = engine_provenance(engine, opts, scheme, dt, done, wall, settle_record)
    provenance.update(job["window"].record())
    convergence = monitor.final(bins, engine.time - system.time) if monitor else None
    if convergence:
        provenance.update(convergence)
    summary = write_job_outputs(scene, out_dir, system, stats, fields,
                                concatenate_events(all_events) if keep_log else None, provenance,
                                bins)
    return dataclasses.replace(summary, convergence=convergence)


def run_segment_table(stats, bins, inputs):
    """The per-segment table of a run so far, as results.h5 will hold it at the end: the
    statistics (:meth:`~vibro_openmm.technology.stats.SegmentStatistics.segment_table`), the
    technology parameters evaluated on them (:func:`~vibro_openmm.technology.models.evaluate`) and
    the arc-length ``bin``. Before the observation window opens (no time observed yet) only the
    geometry columns and ``bin``."""
    if stats.duration > 0:
        table = stats.segment_table()
        table.update(models.evaluate(table, stats.duration, inputs))
    else:
        table = stats.geometry_table()
    table["bin"] = bins.bins.of_segment
    return table


def run_vtk_series(scene, out_dir, system, stats, keep_frames=None):
    """The :class:`~vibro_openmm.vtk_export.VtkSeries` a run writes into ``out_dir/vtk``
    (``output.vtk_interval_steps``): the segments of ``stats``, moved by the scene's motion laws,
    the media radii of ``system``; ``keep_frames``: the frames of an interrupted run to keep."""
    from .vtk_export import DEFAULT_DIR, Boundaries, VtkSeries, boundary_materials
    boundaries = Boundaries(stats.geometry_table(), scene.motion_laws(), boundary_materials(scene))
    return VtkSeries(Path(out_dir) / DEFAULT_DIR, boundaries, system.radius[:system.n_media],
                     keep_frames=keep_frames)


def run_blocks(engine, done, total, every, record, save, progress, interval, begin=None,
               step=None, next_stop=None, stop=None):
    """Step an engine from ``done`` to ``total`` steps in blocks: the loop of a run.

    A block ends at the next multiple of each of ``every``, after MAX_BLOCK_STEPS steps, at
    ``next_stop(done)``, or at ``total``, whichever comes first. After each block the events are
    drained and passed to ``record``, ``stop`` is asked whether to end the run there, the
    progress is updated and, once ``interval`` seconds of wall time have passed since the last
    checkpoint, the checkpoint is written; at the end the checkpoint is written. SIGINT and SIGTERM
    end the run at the end of the block in progress (:mod:`vibro_openmm.interrupts`): the
    checkpoint is written there and :class:`~vibro_openmm.errors.RunInterrupted` raised. Anything
    else that raises (a guard stop, a second Ctrl-C) leaves the last checkpoint as it was, a state
    at a block boundary with its own step count. The progress is closed in every case.

    Parameters
    ----------
    engine : OpenMMEngine or SerialEngine
    done, total : int
        Steps taken so far and in all.
    every : list of int
        Step intervals whose multiples end a block (field, trajectory and vtk intervals; 0:
        none).
    record : callable
        ``record(done, events)`` after each block: statistics, fields, trajectory frames.
    save : callable
        ``save(done)``: writes the checkpoint.
    progress : RunProgress
    interval : float
        Wall time between checkpoints, s.
    begin : callable, optional
        Called first, under the same closing: the first trajectory and vtk frames of a run.
    step : callable, optional
        ``step(steps)``; default ``engine.step``.
    next_stop : callable, optional
        ``next_stop(done)``: a step after ``done`` at which a block must end (the next
        convergence check).
    stop : callable, optional
        ``stop(done)`` -> bool, after each block's ``record`` and once before the first block
        (a resumed run that had stopped takes no step): True ends the run there.

    Returns
    -------
    int
        The steps taken: ``total``, or fewer where ``stop`` ended the run.
    """
    step = engine.step if step is None else step
    last_ckpt = _time.perf_counter()
    try:
        with DeferredSignals() as signals:
            if begin is not None:
                begin()
            stopped = stop is not None and stop(done)
            while done < total and not stopped:
                stops = [total, done + MAX_BLOCK_STEPS] + [(done // e + 1) * e for e in every if e]
                if next_stop is not None:
                    stops.append(next_stop(done))
                steps = min(stops) - done
                step(steps)
                done += steps
                events = engine.drain_events()
                record(done, events)
                stopped = stop is not None and stop(done)
                progress.update(done, len(events), engine.time)
                if signals.received:
                    save(done)
                    raise RunInterrupted(
                        f"{signals.received}: stopped at step {done} of {total} (t = "
                        f"{engine.time:.6g} ms), the checkpoint written there; continue with "
                        "--resume and the same options")
                if _time.perf_counter() - last_ckpt > interval:
                    save(done)
                    last_ckpt = _time.perf_counter()
            save(done)
    finally:
        progress.close()
    return done


def job_statistics(section, system, total_steps, dt, window):
    """Fresh statistics of a section's vibration run: segment statistics, field averager and the
    arc-length bins' batch tallies (:func:`job_bins`), all from the window start (``window.start``
    after the vibration's start, ``system.time``).

    Parameters
    ----------
    section : Section
    system : DEMSystem
        The system that vibrates (settled), in the section's own frame.
    total_steps : int
    dt : float
        Time step, ms (with ``total_steps`` it sets the time-series bins, ms).
    window : ObservationWindow
        From :func:`prepare_job`.

    Returns
    -------
    (SegmentStatistics, FieldAverager, BinStatistics)
    """
    n = system.n_media
    t_start = system.time + window.start
    stats = SegmentStatistics(SegmentTable.from_segments(section.segments), system.mass[:n],
                              system.radius[:n], t_start=t_start,
                              min_speed=min_impact_speed(section.scene),
                              series_dt=max(1.0, total_steps * dt / 50.0),
                              recording_start=system.time)
    return stats, _field_grid(section, t_start, window.period), job_bins(section, stats, window)


def bin_length(section):
    """The scene's ``technology.bin_length_mm``, mm, checked against the section's segments; by
    default the mean media diameter (bins of about one segment).

    Raises
    ------
    UserError
        A given length below the shortest segment or above the shortest contour
        (:func:`~vibro_openmm.technology.arcbins.check_bin_length`).
    """
    value = section.scene.data["technology"]["bin_length_mm"]
    if value is None:
        n = section.system.n_media
        return 2.0 * float(np.mean(section.system.radius[:n])) if n else \
            section.scene.data["media"]["diameter_mm"]
    check_bin_length(SegmentTable.from_segments(section.segments), value)
    return float(value)


def job_bins(section, stats, window):
    """The arc-length bin accumulator of a run: bins of :func:`bin_length`, batches of one
    vibration period (:func:`~vibro_openmm.technology.batchmeans.batch_period`) from
    ``stats.t_start`` on."""
    return BinStatistics(stats, arc_bins(stats.segments, bin_length(section)),
                         batch_period(window))


def min_impact_speed(scene):
    """The scene's ``technology.min_impact_speed_m_s``, m/s; by default the media's elastic limit
    speed on the part (:func:`~vibro_openmm.technology.stats.elastic_limit_speed`, the part's
    yield stress)."""
    value = scene.data["technology"]["min_impact_speed_m_s"]
    if value is not None:
        return float(value)
    part, media = _part_material(scene), scene.material(scene.data["media"]["material"])
    return elastic_limit_speed(effective_modulus(part, media), part.yield_stress, media.density)


def impact_threshold_warning(scene):
    """A warning where the impact threshold (:func:`min_impact_speed`) exceeds the container's
    peak speed (m/s, :meth:`~vibro_openmm.motion.MotionLaw.peak_speed`): the media move at about
    the container's speeds, so few or no contacts would count as impacts. None otherwise (and
    where no body is the container)."""
    k = container_body(scene.data["bodies"])
    if k is None:
        return None
    peak, threshold = scene.motion_laws()[k].peak_speed(), min_impact_speed(scene)
    if threshold <= peak:
        return None
    given = scene.data["technology"]["min_impact_speed_m_s"] is not None
    return (f"the impact threshold {threshold:.3g} m/s ("
            + ("technology.min_impact_speed_m_s" if given else
               "by default the media's elastic limit speed on the part")
            + f") is above the container's peak speed {peak:.3g} m/s: few or no contacts will "
            "count as impacts; give technology.min_impact_speed_m_s below it (0 counts every "
            "contact)")


def engine_provenance(engine, opts, scheme, dt, steps, wall, settle_record=None):
    """Provenance of a run (results.h5): platform, precision, integrator, dt (ms), simulated and
    wall time (ms, s), engine, steps, whether the native integrator ran, the builder's reasons and
    the settle record."""
    provenance = {"platform": getattr(engine, "platform_name", "serial"),
                  "precision": getattr(engine, "precision", "double"), "integrator": scheme,
                  "dt": dt, "simulated_time": engine.time, "wall_time": wall,
                  "engine": opts.engine, "steps": steps,
                  "native_integrator": bool(getattr(engine, "native", False)),
                  "reasons": "; ".join(getattr(engine, "reasons", []))}
    if settle_record:
        provenance.update(settle_record)
    return provenance


def write_job_outputs(scene, out_dir, system, stats, fields, events, provenance, bins):
    """Technology, results.h5, plots and summary.md of a finished run; its :class:`JobSummary`.

    results.h5 records the scene's section plane
    (:func:`~vibro_openmm.technology.sections.section_plane`: an STL part's cutting plane, else
    the plane of the part body's ``section_*`` keys, else z = 0).

    Parameters
    ----------
    scene : Scene
    out_dir : Path
    system : DEMSystem
        The section's system (media masses and radii).
    stats : SegmentStatistics
    fields : FieldAverager
    events : ndarray of EVENT_DTYPE or None
        The event log (None: not kept).
    provenance : dict
        From :func:`engine_provenance` (simulated_time, wall_time and steps are read back).
    bins : BinStatistics
        The arc-length bins' batch tallies (the ``/bins`` group).
    """
    from . import report, results as results_io
    out_dir = Path(out_dir)
    inputs = technology_inputs(scene, system)
    seg = stats.segment_table()
    tech = models.evaluate(seg, stats.duration, inputs)
    vibration_ms = max(float(provenance["simulated_time"]) - system.time, 1e-300)
    wall_per_ms = (float(provenance["wall_time"]) - float(provenance.get("settle_wall_s", 0.0))
                   - float(provenance.get("stiffen_wall_s", 0.0))) / vibration_ms
    run = scene.data["run"]
    intervals = outlook(bins, run["convergence_target"], run["convergence_quantities"],
                        checked_bodies(scene), bins.t_start - system.time, wall_per_ms)
    provenance = {**provenance, **intervals,
                  "stiffness_scale": scene.data["contact"]["stiffness_scale"]}
    res = results_io.from_statistics(stats, scene.to_toml(), provenance, technology=tech,
                                     technology_inputs=inputs,
                                     fields=fields.result() if fields.n_snapshots else None,
                                     events=events, section=section_plane(scene), bins=bins)
    results_path = out_dir / RESULTS
    results_io.write_results(results_path, res)
    plots = report.make_report([results_path], out_dir)
    headline = headline_numbers(res, tech)
    preparing = float(provenance.get("settle_wall_s", 0.0)) + \
        float(provenance.get("stiffen_wall_s", 0.0))
    return JobSummary(out_dir, results_path, plots, provenance["simulated_time"],
                      provenance["wall_time"], provenance["steps"], int(np.sum(seg["count"])),
                      headline, settle_wall_time=preparing, outlook=intervals)


def _scene_has_part(res):
    try:
        bodies = tomllib.loads(res.scene_toml).get("bodies", [])
    except tomllib.TOMLDecodeError:
        return False
    return any(b.get("role") == "part" for b in bodies)


def headline_numbers(res, tech):
    """Mean impact speed, peak compressive residual stress, coverage range, surface residual
    stress range and problem areas of the parts.

    ``peak_residual_stress_mpa``: the most compressive (most negative) peak residual stress below
    the surface over the confirmed part segments, with its depth
    (``peak_residual_stress_depth_mm``) and body, from ``technology.models.peak_residual_stress``:
    the number an engineer asks for first (the surface value is often near 0).

    The ranges are over the confirmed part segments, those with at least ``technology.min_impacts``
    impacts (``confirmed_segments`` of them; NaN where there is none): a segment with a few
    impacts scatters too much to give an extreme (docs/technology.md section 4.7).
    ``carried_contacts_on_parts`` counts the contacts open when the recording started (not impacts).
    ``has_part``: whether a body has the role "part" (otherwise the part numbers are over every
    body). ``problem_bins``: the part's arc-length bins whose 95% interval lies wholly below a target
    (:func:`~vibro_openmm.report.bin_problem_areas`, the report's rule); the per-segment counts
    stay beside it.
    """
    from .report import (bin_problem_areas, min_impacts, part_bodies, peak_compressive,
                         problem_areas)
    segs = res.segments
    parts = np.isin(segs["body"], part_bodies(res))
    count = segs["count"][parts]
    hit = parts & (segs["count"] > 0)
    mean_vn = float(np.sum(segs["mean_v_n"][hit] * segs["count"][hit]) / count.sum()) \
        if count.sum() else float("nan")
    confirmed = parts & (segs["count"] >= min_impacts(res))
    cov = tech["coverage"][confirmed]
    rs = tech["residual_stress"][confirmed]
    peak = peak_compressive(res, tech)
    return {"has_part": bool(_scene_has_part(res)), "impacts_on_parts": int(count.sum()),
            "carried_contacts_on_parts": int(np.sum(segs["carried_contacts"][parts])),
            "confirmed_segments": int(confirmed.sum()), "mean_impact_speed_m_s": mean_vn,
            "coverage_min": float(np.nanmin(cov)) if cov.size else float("nan"),
            "coverage_max": float(np.nanmax(cov)) if cov.size else float("nan"),
            "peak_residual_stress_mpa": peak["stress"], "peak_residual_stress_depth_mm":
            peak["depth"], "peak_residual_stress_body": peak["body"],
            "residual_stress_min_mpa": float(np.nanmin(rs)) if rs.size else float("nan"),
            "residual_stress_max_mpa": float(np.nanmax(rs)) if rs.size else float("nan"),
            "problem_bins": len(bin_problem_areas(res)),
            "problem_areas": len(problem_areas(res)),
            "unconfirmed_problem_areas": len(problem_areas(res, confirmed=False))}


# ------------------------------------------------------------------------------------------------
# command line

_DURATION_UNITS = {"ms": 1.0, "s": 1000.0, "us": 1e-3, "min": 60000.0}


def parse_duration(text):
    """A duration with its unit (``50ms``, ``0.5s``, ``200us``, ``2min``) in ms."""
    value = str(text).strip().replace(" ", "")
    for unit in sorted(_DURATION_UNITS, key=len, reverse=True):
        if value.endswith(unit):
            try:
                return float(value[: -len(unit)]) * _DURATION_UNITS[unit]
            except ValueError:
                break
    raise UserError(f"--duration {text!r}: give a number with its unit, e.g. 50ms or 0.5s "
                    f"(units: {', '.join(_DURATION_UNITS)})")


def _add_run_options(p):
    p.add_argument("--engine", default="openmm", choices=ENGINES,
                   help="OpenMM (default) or the serial NumPy reference engine")
    p.add_argument("--platform", default=None,
                   help="OpenMM platform: CUDA, OpenCL, CPU or Reference (default: the fastest)")
    p.add_argument("--precision", default=None, choices=("single", "mixed", "double"),
                   help="floating-point precision on CUDA/OpenCL")
    p.add_argument("--duration", default=None, help="simulated vibration time with its unit, "
                                                     "e.g. 50ms or 0.5s (default: the scene's)")
    p.add_argument("--out", type=Path, default=None, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--progress", default="bar", choices=PROGRESS_MODES,
                   help="progress bar (default), quiet, or one JSON line per block")
    p.add_argument("--trajectory", type=int, default=None, metavar="K",
                   help="write a trajectory frame every K steps (default: the scene's setting)")
    p.add_argument("--force", action="store_true",
                   help="run a time step past the integrator's stability limit")
    p.add_argument("--device", type=int, default=None, metavar="INDEX",
                   help="GPU index on CUDA or OpenCL (OpenMM's DeviceIndex; default: the "
                        "platform's choice)")
    p.add_argument("--integrator-impl", default="native", choices=("native", "custom"),
                   help="the plugin's native ABM4 integrator (default) or the CustomIntegrator")
    p.add_argument("--until-converged", action="store_true", default=None,
                   help="after the observation window opens, run until the 95%% intervals meet "
                        "run.convergence_target, at most --duration (default: "
                        "run.max_duration_ms, else run.duration_ms)")


def _options(args):
    return JobOptions(engine=args.engine, platform=args.platform, precision=args.precision,
                      duration=None if args.duration is None else parse_duration(args.duration),
                      resume=args.resume, progress=args.progress,
                      trajectory_interval=args.trajectory, force=args.force,
                      device_index=args.device, integrator_impl=args.integrator_impl,
                      until_converged=args.until_converged)


def peak_stress_text(h):
    """The headline's peak compressive residual stress and its depth, in words."""
    if not math.isfinite(h.get("peak_residual_stress_mpa", float("nan"))):
        return "none (no part segment with enough impacts)"
    return (f"{h['peak_residual_stress_mpa'] + 0.0:.4g} MPa at "
            f"{h['peak_residual_stress_depth_mm'] + 0.0:.3g} mm below the surface")


def _print_summary(summary, quiet):
    h = summary.headline
    where = "the part" if h["has_part"] else "the bodies (the scene names no part)"
    speed = f"{h['mean_impact_speed_m_s']:.3g} m/s" if h["impacts_on_parts"] else "no impact"
    lines = [
        f"results: {summary.results}",
        f"plots and summary: {summary.out_dir} (summary.md, *.png)",
        f"simulated {summary.simulated_time:.4g} ms in {summary.wall_time:.1f} s wall "
        f"(settling {summary.settle_wall_time:.1f} s; the vibration run {summary.steps_per_s:.0f} "
        f"steps/s), {h['impacts_on_parts']} impacts on {where} "
        f"({h['carried_contacts_on_parts']} contacts open at the start, not counted)",
        f"mean impact speed on {where}: {speed}",
        f"over the {h['confirmed_segments']} part segments with enough impacts "
        "(technology.min_impacts):",
        f"  peak compressive residual stress: {peak_stress_text(h)}",
        f"  coverage at the processing time: {h['coverage_min']:.3g} to {h['coverage_max']:.3g}",
        f"  surface residual stress: {h['residual_stress_min_mpa'] + 0.0:.4g} to "
        f"{h['residual_stress_max_mpa'] + 0.0:.4g} MPa",
        f"problem areas: {h['problem_bins']} arc-length bins whose 95% interval lies below a "
        f"target (per segment: {h['problem_areas']}, {h['unconfirmed_problem_areas']} more with "
        "too few impacts)",
    ]
    c = summary.convergence
    if c is not None:
        lines += [summary_line(c)] + [
            f"  {level} {q}: widest ±{100 * value:.3g}%" + ("" if ok else " (not converged)")
            for level, q, value, ok in widest_rows(c)]
    if summary.outlook is not None:
        lines += outlook_lines(summary.outlook)
    if quiet:
        print(json_line({"results": str(summary.results), **h, **(c or {}),
                         **(summary.outlook or {})}))
    else:
        print("\n".join(lines))


def _demo_device(args):
    """"gpu" where the demo's options will run it on CUDA or OpenCL, else "cpu"."""
    from .engine.platforms import available_platforms
    gpu = any(p in ("CUDA", "OpenCL") for p in available_platforms()) and \
        args.platform not in ("CPU", "Reference") and args.engine == "openmm"
    return "gpu" if gpu else "cpu"


def _run(args):
    from .scene import load_scene
    scene = load_scene(args.scene)
    if str(args.scene) == "demo" and scene.data["run"]["settle_max_ms"] is None:
        # the built-in demo settles within the same cap under `run demo` as under `demo`
        scene.data["run"]["settle_max_ms"] = DEMO_SETTLE_MS[_demo_device(args)]
    out = args.out or Path("runs") / Path(str(args.scene)).stem
    summary = run_job(scene, out, _options(args))
    _print_summary(summary, args.progress != "bar")
    return 0


def _demo(args):
    device = _demo_device(args)
    if args.duration is None:
        args.duration = f"{DEMO_DURATION_MS[device]:g}ms"
    if args.until_converged is None and device == "gpu":
        args.until_converged = True
    args.scene = "demo"
    if args.out is None:
        args.out = Path("runs") / "demo"
    return _run(args)


#: Simulated vibration time of ``vibro-openmm demo``, ms. On a CPU a fixed 20 ms (about 80 s on two
#: cores with the native integrator at about 1,400 steps/s, benchmarks/README.md): shorter than
#: the observation window (6 periods, 200 ms), so the run says how long an interval would take.
#: On a GPU the longest run until the part-level intervals converge (the demo scene's
#: ``run.convergence_level = "part"``): at about 16,000 steps/s on an H100, 1,500 ms take about
#: 9 minutes; the 5% target needs about 14 whole periods, 670 ms.
DEMO_DURATION_MS = {"cpu": 20.0, "gpu": 1500.0}
#: Longest (softened) settling of the demo, ms: the grid placement is close to a packing (150 ms:
#: 70-90 s on two CPU cores, bulk packing 0.85); on a GPU up to 300 ms, beyond the free-fall
#: time over the bed (about 240 ms), though on the H100 the bed had not yet met the rest criterion
#: of loading.settle at 300 ms (9.5 s of settling, packing 0.871; benchmarks/README.md).
DEMO_SETTLE_MS = {"cpu": 150.0, "gpu": 300.0}


def register(subparsers):
    """Add the ``run`` and ``demo`` subcommands."""
    p = subparsers.add_parser("run", help="run a scene: settle, vibrate, write results and plots")
    p.add_argument("scene", help="scene file (.toml) or a built-in scene name (demo)")
    _add_run_options(p)
    p.set_defaults(func=_run)
    d = subparsers.add_parser("demo", help="the built-in rib scene (about 10,000 steel balls)")
    _add_run_options(d)
    d.set_defaults(func=_demo)
