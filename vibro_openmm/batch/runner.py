"""The batched job: :func:`run_batched` checks, settles, packs and vibrates sections of one regime
in one engine, checkpoints the batch and writes each section's output directory as ``run_job``
would.

Units: mm, ms, g; m/s.
"""

import hashlib
import json
import time as _time
from pathlib import Path

from .. import __version__, atomic, contact
from ..checkpoint import write_checkpoint
from ..errors import UserError
from ..events import concatenate_events
from .compatibility import check_batchable
from .layout import PackedSystem
from .packing import pack_sections
from .precision import check_precision
from .settling import settle_packed
from .split import split_events

#: Batch checkpoint, in the first member's output directory.
BATCH_CHECKPOINT = "batch_checkpoint.h5"
#: Every member's record of its batch (members, index, checkpoint), written at the start.
BATCH_MEMBER = "batch.json"


def _member_state(member):
    """A section's part of the batch checkpoint, plain data: its statistics' states, settle
    record, event log (one array) and trajectory frames."""
    return {"stats": member["stats"].state(), "fields": member["fields"].state(),
            "bins": member["bins"].state(), "settle": member["settle"],
            "events": concatenate_events(member["events"]),
            "trajectory_frames": int(member["trajectory_frames"])}


def _restore_member(job, system, total, dt, state):
    """A section's member record from its :func:`_member_state` (the statistics built as the
    batch built them, then set to their states)."""
    from .. import job as J
    stats, fields, bins = J.restore_statistics(job["section"], system, total, dt, job["window"],
                                               state)
    events = concatenate_events([state["events"]])
    return {"stats": stats, "fields": fields, "bins": bins, "settle": state["settle"],
            "events": [events] if len(events) else [],
            "trajectory_frames": int(state["trajectory_frames"])}


def _member_record(out_dirs, k, fingerprint, member_fingerprints, checkpoint):
    """Member ``k``'s :data:`BATCH_MEMBER` record: the batch's directories, its index, the batch's
    fingerprint, its sections' fingerprints and checkpoint path, the package version."""
    return {"members": [str(d) for d in out_dirs], "index": k, "fingerprint": fingerprint,
            "member_fingerprints": list(member_fingerprints), "checkpoint": str(checkpoint),
            "version": __version__}


def _check_resumable(path, saved, fingerprint, member_fingerprints, names):
    """Refuse (UserError) to resume a batch from ``saved``, the batch checkpoint or a member's
    :data:`BATCH_MEMBER` record read from ``path``, where another version of vibro-openmm wrote
    it or it belongs to another batch; the message names the file, what differs and what to do.

    Parameters
    ----------
    path : Path
    saved : dict
        Its ``version``, ``fingerprint`` and ``member_fingerprints`` are read.
    fingerprint : str
        This batch's fingerprint.
    member_fingerprints : list of str
        Its sections' (``prepare_job``'s fingerprints: scene, engine options, duration).
    names : list of str
        Its sections' names, for the message.
    """
    version = saved.get("version")
    if version != __version__:
        raise UserError(f"--resume: {path} was written by vibro-openmm "
                        f"{version if isinstance(version, str) else '(unknown version)'}, not by "
                        f"this version ({__version__}): a batch resumes only a checkpoint of its "
                        "own version; run the batch again without --resume in new directories")
    if saved.get("fingerprint") == fingerprint:
        return
    stored = saved.get("member_fingerprints")
    if not isinstance(stored, list):
        what = "other scenes, their order or options"
    elif len(stored) != len(member_fingerprints):
        what = f"it ran {len(stored)} sections, not {len(member_fingerprints)}"
    else:
        differ = [names[k] for k, (a, b) in enumerate(zip(stored, member_fingerprints)) if a != b]
        what = (", ".join(differ) + (" differs" if len(differ) == 1 else " differ") +
                " from the section the batch ran in that place (scene, engine options or "
                "duration)") if differ else "other options"
    raise UserError(f"--resume: {path} belongs to another batch: {what}; resume with the batch's "
                    "scenes in its order and its options, or run them again without --resume in "
                    "new directories")

def _read_member_record(path):
    """The :data:`BATCH_MEMBER` record at ``path`` (a dict); a file that is not one is a
    UserError."""
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise UserError(f"--resume: {path} is not a batch record ({type(err).__name__}: "
                        f"{str(err)[:120]}); run the batch again without --resume in new "
                        "directories") from None
    if not isinstance(record, dict):
        raise UserError(f"--resume: {path} is not a batch record (no JSON object); run the batch "
                        "again without --resume in new directories")
    return record


#: How :func:`run_batched` settles: each section alone (as its own run), or packed together.
SETTLE_MODES = ("each", "packed")


def run_batched(scenes, out_dirs, opts=None, *, settle="each"):
    """Run sections of one regime together in one engine; write each one's output directory.

    Each scene is checked and built as :func:`vibro_openmm.job.run_job` does (``prepare_job``) and
    settled alone (``settle="each"``: the same settled state as its own run) or together
    (``settle="packed"``, :func:`settle_packed`: one engine, each section stopped by its own rest
    criterion; statistically the same state, not the same numbers); then the settled sections are
    packed (:func:`pack_sections`) and vibrated together for the common duration in blocks (the same
    blocks as ``run_job`` where the scenes' output intervals agree); every block's events are
    split back to the sections' statistics. Each output directory gets what ``run_job`` writes
    (``scene.toml``, ``results.h5``, plots, ``summary.md``, ``trajectory.h5`` when asked) with
    the provenance attributes ``batch_size``, ``batch_index``, ``batch_members`` (the output
    directories, ``;``-separated), ``batch_offset_mm``, ``batch_max_coordinate_mm`` and
    ``batch_position_resolution_mm``; ``wall_time`` is the batch's. Instead of ``checkpoint.h5``
    each directory holds ``batch.json`` (the batch's members) and the first one the batch
    checkpoint ``batch_checkpoint.h5``: ``opts.resume`` continues the whole batch.

    Parameters
    ----------
    scenes : sequence of Scene
    out_dirs : sequence of str or Path
        One new (or empty) directory per scene; with ``opts.resume`` the batch's directories.
    opts : JobOptions, optional
        As for ``run_job``; ``opts.duration`` (or the scenes' common run.duration_ms) applies to
        all.
    settle : {"each", "packed"}
        Settle the sections one by one (default) or packed in one engine.

    Returns
    -------
    list of JobSummary
        In scene order.

    Raises
    ------
    UserError
        Anything ``run_job`` refuses, and sections that cannot be batched (:func:`check_batchable`:
        the field is named), durations or overlap limits (``run.overlap_limit``) that differ, or
        a scene run until converged
        (``run.until_converged``: its duration is not known in advance), or a scene with
        ``output.vtk_interval_steps`` (a batch writes no ParaView series during the run).
    """
    from .. import job as J
    from ..engine.runner import GuardError
    from ..trajectory import TrajectoryWriter

    opts = opts or J.JobOptions()
    if settle not in SETTLE_MODES:
        raise UserError(f"run_batched: settle = {settle!r}; use one of {', '.join(SETTLE_MODES)}")
    scenes, out_dirs = list(scenes), [Path(d) for d in out_dirs]
    if len(scenes) != len(out_dirs):
        raise UserError(f"run_batched: {len(scenes)} scenes but {len(out_dirs)} output "
                        "directories; give one directory per scene")
    if not scenes:
        raise UserError("run_batched: no scenes; give at least one scene to run")
    if len({d.resolve() for d in out_dirs}) != len(out_dirs):
        raise UserError("run_batched: output directories repeat; give each scene its own")
    jobs = [J.prepare_job(scene, d, opts, checkpoint_name=BATCH_MEMBER)
            for scene, d in zip(scenes, out_dirs)]
    names = [f"scene {k} ({scene.data['scene']['name']!r})" for k, scene in enumerate(scenes)]
    for k, j in enumerate(jobs):
        if j["convergence"] is not None:
            raise UserError(f"{names[k]}: run.until_converged = true (or --until-converged): the "
                            "sections of a batch vibrate for one common duration; run this scene "
                            "on its own (vibro-openmm run), or set run.until_converged = false")
    for k, scene in enumerate(scenes):
        if scene.data["output"]["vtk_interval_steps"]:
            raise UserError(f"{names[k]}: output.vtk_interval_steps = "
                            f"{scene.data['output']['vtk_interval_steps']}: a batched run writes "
                            "no ParaView series during the run; set it to 0 and write the series "
                            "after the run with output.trajectory_interval_steps (or --trajectory) "
                            "and vibro-openmm export RUN_DIR --vtk, or run this scene on its own "
                            "(vibro-openmm run)")
    check_batchable([j["section"].system for j in jobs], dt=[j["dt"] for j in jobs],
                    scheme=[j["scheme"] for j in jobs], names=names)
    for k, j in enumerate(jobs):
        if j["duration"] != jobs[0]["duration"] or j["total_steps"] != jobs[0]["total_steps"]:
            raise UserError(f"{names[k]}: run.duration_ms = {j['duration']} ms differs from "
                            f"{names[0]}'s {jobs[0]['duration']} ms; batch only runs of one "
                            "duration (or give --duration)")
    limit = scenes[0].data["run"]["overlap_limit"]
    for k, scene in enumerate(scenes):
        if scene.data["run"]["overlap_limit"] != limit:
            raise UserError(f"{names[k]}: run.overlap_limit = {scene.data['run']['overlap_limit']}"
                            f" differs from {names[0]}'s {limit}; one overlap guard watches every "
                            "section of a batch: give the scenes one limit")
    for k, j in enumerate(jobs):
        if j["window"].warning:
            J.say(opts, {"phase": "warning", "section": k, "warning": j["window"].warning},
                   f"warning: {names[k]}: {j['window'].warning}")
    scheme, dt, total = jobs[0]["scheme"], jobs[0]["dt"], jobs[0]["total_steps"]
    if opts.engine == "serial":
        precision = "double"
    else:
        from ..engine.platforms import choose_platform
        precision = choose_platform(opts.platform, opts.precision)[2]
    member_fingerprints = [j["fingerprint"] for j in jobs]
    fingerprint = hashlib.sha256(json.dumps(member_fingerprints).encode()).hexdigest()
    ckpt_path = out_dirs[0] / BATCH_CHECKPOINT
    traj_every = [opts.trajectory_interval if opts.trajectory_interval is not None else
                  s.data["output"]["trajectory_interval_steps"] for s in scenes]
    field_every = [max(1, int(round(s.data["output"]["field_interval_ms"] / dt))) for s in scenes]
    keep_log = [s.data["output"]["event_log"] for s in scenes]
    interval = min(s.data["output"]["checkpoint_minutes"] for s in scenes) * 60.0
    wall_start = _time.perf_counter()

    if opts.resume:
        for k, d in enumerate(out_dirs):
            record = _read_member_record(d / BATCH_MEMBER)
            _check_resumable(d / BATCH_MEMBER, record, fingerprint, member_fingerprints, names)
            if record.get("index") != k:
                raise UserError(f"--resume: {d / BATCH_MEMBER} is member {record.get('index')!r} "
                                f"of its batch, given as member {k}; give the directories in the "
                                "batch's order")
        if not ckpt_path.is_file():
            raise UserError(f"--resume: no {BATCH_CHECKPOINT} in {str(out_dirs[0])!r}; the batch "
                            "stopped before its first checkpoint: run it again without --resume "
                            "in new directories")
        saved = J.load_checkpoint(ckpt_path)
        _check_resumable(ckpt_path, saved, fingerprint, member_fingerprints, names)
        try:
            packed = PackedSystem.from_state(saved["system"])
            layout = packed.layout
            engine = J.make_engine(packed, scheme, dt, opts, limit)
            engine.set_state(saved["engine"])
            members = [_restore_member(j, system, total, dt, m) for j, system, m in
                       zip(jobs, layout.systems, saved["sections"], strict=True)]
            done, wall_before = int(saved["steps"]), float(saved["wall_time"])
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
            raise UserError(f"--resume: {ckpt_path} does not hold the state of this batch "
                            f"({type(err).__name__}: {str(err)[:120]}); run it again without "
                            "--resume in new directories") from None
    else:
        # single precision far from the origin is refused before the settling, not after
        placed, placed_layout = pack_sections([j["section"].system for j in jobs], names=names)
        check_precision(placed, placed_layout, precision)
        if settle == "packed":
            settled = settle_packed([j["section"] for j in jobs], opts, scheme, dt, names)
        else:
            settled = [J.settle_section(j["section"], opts, scheme, dt) for j in jobs]
        packed, layout = pack_sections([s for s, _ in settled], dt=[dt] * len(jobs),
                                       scheme=[scheme] * len(jobs), names=names)
        engine = J.make_engine(packed, scheme, dt, opts, limit)
        members = []
        for j, (system, settle_record) in zip(jobs, settled):
            stats, fields, bins = J.job_statistics(j["section"], system, total, dt, j["window"])
            members.append({"stats": stats, "fields": fields, "bins": bins, "settle": settle_record,
                            "events": [], "trajectory_frames": 0})
        done, wall_before = 0, 0.0
    coordinate, resolution = check_precision(packed, layout, precision)
    if not opts.resume:
        for k, (scene, d) in enumerate(zip(scenes, out_dirs)):
            d.mkdir(parents=True, exist_ok=True)
            atomic.write_text(d / "scene.toml", scene.to_toml())
            atomic.write_text(d / BATCH_MEMBER,
                              json.dumps(_member_record(out_dirs, k, fingerprint,
                                                        member_fingerprints, ckpt_path), indent=2))
    J.say(opts, {"phase": "batch", "sections": layout.n_sections, "grid": list(layout.grid),
                  "pitch_mm": layout.pitch.tolist(), "max_coordinate_mm": coordinate,
                  "position_resolution_mm": resolution},
           f"batch of {layout.n_sections} sections in one engine: grid {layout.grid[0]} x "
           f"{layout.grid[1]}, cells {layout.pitch[0]:g} x {layout.pitch[1]:g} mm, coordinates "
           f"up to {coordinate:.4g} mm (position resolution {resolution:.2g} mm)")
    systems = layout.systems
    trajs = []
    for k, (d, every) in enumerate(zip(out_dirs, traj_every)):
        trajs.append(TrajectoryWriter(d / "trajectory.h5", systems[k],
                                      keep_frames=members[k]["trajectory_frames"]
                                      if opts.resume else None) if every else None)
    progress = J.RunProgress(opts.progress, total, dt, done)
    scales = [scene.data["contact"]["stiffness_scale"] for scene in scenes]

    def save(done):
        for m, traj in zip(members, trajs):
            if traj is not None:
                traj.flush()
                m["trajectory_frames"] = traj.frames
        write_checkpoint(ckpt_path, {
            "fingerprint": fingerprint, "system": packed.state(), "engine": engine.get_state(),
            "member_fingerprints": member_fingerprints,
            "sections": [_member_state(m) for m in members], "steps": int(done),
            "wall_time": wall_before + _time.perf_counter() - wall_start, "version": __version__})

    def write_frames(every_ok):
        positions, angle, velocities = engine.positions, engine.angle, engine.velocities
        omega = engine.omega
        for k, traj in enumerate(trajs):
            if traj is not None and every_ok(k):
                n = systems[k].n_media
                traj.write(engine.time, layout.section_positions(k, positions),
                           layout.section_rows(k, angle)[:n], layout.section_rows(k, velocities),
                           layout.section_rows(k, omega)[:n])

    def step(steps):
        try:
            engine.step(steps)
        except GuardError as error:
            ranges = ", ".join(f"{names[k]}: {s.media[0]}-{s.media[1] - 1}"
                               for k, s in enumerate(layout.slots))
            raise GuardError(f"{error} (batched run; packed media of the sections: "
                             f"{ranges})", step=error.step) from error

    def record(done, events):
        per_section = split_events(events, layout)
        field_due = [done % f == 0 for f in field_every]
        if any(field_due):
            positions, velocities = engine.positions, engine.velocities
        for k, (m, ev) in enumerate(zip(members, per_section)):
            ev = contact.real_moduli_events(ev, scales[k], systems[k].table.model.normal)
            m["stats"].update(ev, engine.time)
            m["bins"].update(ev, engine.time)
            if keep_log[k] and len(ev):
                m["events"].append(ev)
            if field_due[k]:
                s, n = systems[k], systems[k].n_media
                m["fields"].add(layout.section_positions(k, positions)[:n],
                                layout.section_rows(k, velocities)[:n], s.mass[:n],
                                s.radius[:n], engine.time)
        if any(t and done % t == 0 for t in traj_every):
            write_frames(lambda k: traj_every[k] and done % traj_every[k] == 0)

    try:
        done = J.run_blocks(engine, done, total, field_every + traj_every, record, save, progress,
                            interval,
                            begin=(lambda: write_frames(lambda k: True)) if done == 0 else None,
                            step=step)
    finally:
        for traj in trajs:
            if traj is not None:
                traj.close()

    wall = wall_before + _time.perf_counter() - wall_start
    summaries = []
    for k, (scene, d, m) in enumerate(zip(scenes, out_dirs, members)):
        provenance = J.engine_provenance(engine, opts, scheme, dt, done, wall, m["settle"])
        provenance.update(jobs[k]["window"].record())
        provenance.update({
            "batch_size": layout.n_sections, "batch_index": k,
            "batch_members": ";".join(str(x) for x in out_dirs),
            "batch_offset_mm": layout.slots[k].offset.tolist(),
            "batch_max_coordinate_mm": coordinate, "batch_position_resolution_mm": resolution})
        summaries.append(J.write_job_outputs(
            scene, d, systems[k], m["stats"], m["fields"],
            concatenate_events(m["events"]) if keep_log[k] else None, provenance, m["bins"]))
    return summaries
