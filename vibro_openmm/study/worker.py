"""Running one task, or one regime's sections batched, on a dask worker.

:func:`run_task` and :func:`run_batch_task` are what the study ships to its workers (by this
module's path): each runs the main job (:func:`vibro_openmm.job.run_job`, or
:func:`vibro_openmm.batch.run_batched`) into the task's directory on the worker's device, writes
``task.json`` (or ``error.txt`` for a failure) and returns the task records; they never raise for
a task's own failure. Times in s.
"""

import json
import shutil
import time as _time
import tomllib
import traceback
from pathlib import Path

from ..atomic import write_text
from ..errors import UserError
from .cluster import worker_name, worker_device


def new_record(spec, device):
    """A task's record before it runs (status "failed" until it ends): id, error, wall time (s),
    steps, events, device index, worker and fingerprint."""
    return {"id": spec["id"], "status": "failed", "error": "", "wall_time": 0.0, "steps": 0,
            "events": 0, "device_index": device, "worker": worker_name(),
            "fingerprint": spec["fingerprint"]}


def _message(err):
    return str(err) if isinstance(err, UserError) else f"{type(err).__name__}: {err}"


def record_failure(spec, record, message):
    """Write a failed task's ``error.txt`` (the message and the traceback) and its scene into its
    directory, and put the message into its record."""
    out = Path(spec["out_dir"])
    record["error"] = message
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "scene.toml").is_file():
        write_text(out / "scene.toml", spec["scene_toml"])
    write_text(out / "error.txt", message + "\n\n" + traceback.format_exc())


def write_record(spec, record):
    """Write a task's record as ``task.json`` in its directory (atomically)."""
    write_text(Path(spec["out_dir"]) / "task.json",
                 json.dumps(record, indent=1, default=str) + "\n")


def run_task(spec, device_map=None):
    """Run one task into its directory; never raises for a task's own failure.

    Parameters
    ----------
    spec : dict
        id, scene_toml, out_dir, options (JobOptions fields), fingerprint.
    device_map : dict, optional
        See :func:`~vibro_openmm.study.worker_device`.

    Returns
    -------
    list of dict
        One record: id, status ("done" or "failed"), error (message or ""), wall_time (s),
        steps, events, device_index (or None), worker (name or None), fingerprint.
    """
    from ..job import CHECKPOINT, RESULTS, JobOptions, checkpoint_fingerprint, run_job
    from ..scene import parse_scene
    out = Path(spec["out_dir"])
    device = worker_device(device_map)
    record = new_record(spec, device)
    start = _time.perf_counter()
    try:
        resume = (out / CHECKPOINT).is_file() and not (out / RESULTS).is_file() and \
            checkpoint_fingerprint(out / CHECKPOINT) == spec["fingerprint"]
        if out.exists() and not resume:
            shutil.rmtree(out)
        scene = parse_scene(tomllib.loads(spec["scene_toml"]), f"task {spec['id']}")
        opts = JobOptions(**spec["options"], progress="quiet", resume=resume,
                          device_index=device)
        summary = run_job(scene, out, opts)
        record.update(status="done", steps=summary.steps, events=summary.events,
                      headline=summary.headline, resumed=resume)
    except Exception as err:  # noqa: BLE001 - a failed task is reported, the study goes on
        record_failure(spec, record, _message(err))
    record["wall_time"] = _time.perf_counter() - start
    write_record(spec, record)
    return [record]


def run_batch_task(specs, device_map=None):
    """Run the tasks of one regime's sections together (:func:`vibro_openmm.batch.run_batched`).

    The sections share one engine (one OpenMM Context on the worker's device); each task's
    directory gets what :func:`run_task` would give it. A batch that fails fails each of its
    tasks with the batch's message; an interrupted batch starts again.

    Parameters
    ----------
    specs : list of dict
        See :func:`run_task`; the same options in all.
    device_map : dict, optional

    Returns
    -------
    list of dict
        One record per task (see :func:`run_task`), ``batch`` naming the batch's task ids;
        ``wall_time`` is the batch's.
    """
    from ..batch import run_batched
    from ..job import JobOptions
    from ..scene import parse_scene
    device = worker_device(device_map)
    records = [new_record(spec, device) for spec in specs]
    ids = [spec["id"] for spec in specs]
    start = _time.perf_counter()
    try:
        for spec in specs:
            if Path(spec["out_dir"]).exists():
                shutil.rmtree(spec["out_dir"])
        scenes = [parse_scene(tomllib.loads(spec["scene_toml"]), f"task {spec['id']}")
                  for spec in specs]
        opts = JobOptions(**specs[0]["options"], progress="quiet", device_index=device)
        summaries = run_batched(scenes, [spec["out_dir"] for spec in specs], opts)
        for record, summary in zip(records, summaries):
            record.update(status="done", steps=summary.steps, events=summary.events,
                          headline=summary.headline)
    except Exception as err:  # noqa: BLE001 - a failed batch is reported, the study goes on
        message = f"batch of {len(specs)} sections: {_message(err)}"
        for spec, record in zip(specs, records):
            record_failure(spec, record, message)
    wall = _time.perf_counter() - start
    for spec, record in zip(specs, records):
        record.update(wall_time=wall, batch=ids)
        write_record(spec, record)
    return records
