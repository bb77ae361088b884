"""Running a study: skip the finished tasks, run the others on dask, log them, then merge.

:func:`run_study` expands the study, writes ``study.toml``, runs every task not yet finished
(:func:`finished`, by its :func:`task_fingerprint`) on a local cluster or a running scheduler,
one task or one regime's batched sections per dask task, logs each to ``study.log`` (and stdout
with ``progress = "jsonl"``) and merges the results (:func:`vibro_openmm.study.merge.merge_study`).
Times in s.
"""

import json
import sys
import time as _time
import tomllib
from datetime import datetime, timezone
from pathlib import Path

from ..atomic import write_text
from ..errors import UserError
from .cluster import distributed_module, start_cluster
from .merge import merge_study
from .parsing import canonical_platform
from .tasks import expand_study
from .worker import (new_record, record_failure, write_record, run_batch_task,
                     run_task)


PROGRESS_MODES = ("bar", "quiet", "jsonl")


def task_options(study, platform=None, precision=None, engine=None):
    """The :class:`~vibro_openmm.job.JobOptions` fields of every task (a dict), CLI first."""
    ex = study.data["execution"]
    return {"engine": engine or ex["engine"], "platform": platform or ex["platform"],
            "precision": precision or ex["precision"]}


def task_fingerprint(task, options):
    """The main job's fingerprint of a task: its scene, engine, platform, precision, duration (a
    run until converged: its maximum duration, as ``prepare_job`` takes it)."""
    from ..job import JobOptions, job_fingerprint, run_duration
    run = tomllib.loads(task.scene_toml)["run"]
    until = bool(run.get("until_converged", False))
    return job_fingerprint(task.scene_toml, JobOptions(**options), run_duration(run, None, until)[1],
                        until)


def finished(out_dir, fingerprint):
    """Whether a task directory holds a finished run of this fingerprint (results.h5 and a
    task.json that says done)."""
    out = Path(out_dir)
    try:
        record = json.loads((out / "task.json").read_text())
    except (OSError, ValueError):
        return False
    return (out / "results.h5").is_file() and record.get("status") == "done" and \
        record.get("fingerprint") == fingerprint


class _Log:
    def __init__(self, path, mode):
        self.path, self.mode = path, mode

    def write(self, record, text):
        stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
        with open(self.path, "a") as handle:
            handle.write(f"{stamp} {text}\n")
        if self.mode == "jsonl":
            print(json.dumps(record, default=str), flush=True)


def run_study(study, out_dir, scheduler=None, workers=None, devices=None, platform=None,
              precision=None, engine=None, progress="bar", batch_sections=None):
    """Run every task of a study not yet finished, then merge; return a
    :class:`~vibro_openmm.study.StudySummary`.

    Parameters
    ----------
    study : Study
    out_dir : str or Path
    scheduler : str, optional
        Address of a running dask scheduler (default: the study's execution.scheduler, else a
        local cluster, :func:`~vibro_openmm.study.start_cluster`).
    workers : int, optional
        Local workers (default: the study's execution.workers).
    devices : list of int, optional
        GPU indices for the local cluster (default :func:`~vibro_openmm.study.discover_devices`).
    platform, precision, engine : str, optional
        Override the study's execution table.
    progress : {"bar", "quiet", "jsonl"}
        A tqdm bar over the tasks, nothing, or one JSON line per finished task on stdout.
    batch_sections : bool, optional
        Run each regime's sections together (:func:`~vibro_openmm.study.run_batch_task`;
        default: the study's execution.batch_sections).
    """
    if progress not in PROGRESS_MODES:
        raise UserError(f"--progress {progress!r}: use one of {', '.join(PROGRESS_MODES)}")
    ex = study.data["execution"]
    scheduler = scheduler or ex["scheduler"]
    workers = ex["workers"] if workers is None else workers
    if workers < 0:
        raise UserError(f"--workers {workers}: give a number of workers >= 0 (0: automatic)")
    options = task_options(study, canonical_platform(platform, "--platform"), precision, engine)
    from ..job import JobOptions, check_options
    check_options(JobOptions(**options))
    if options["engine"] == "openmm":
        from ..engine.platforms import choose_platform, default_platform
        if options["platform"] is None and not scheduler:
            # chosen once here: each worker choosing for itself would probe GPU 0 from every
            # worker; a remote scheduler's workers choose their own
            options["platform"] = default_platform()
        if options["platform"] is not None:
            choose_platform(options["platform"], options["precision"])
    tasks = expand_study(study)
    out = Path(out_dir)
    (out / "tasks").mkdir(parents=True, exist_ok=True)
    if study.source != "<dict>" and Path(study.source).is_file():
        write_text(out / "study.toml", Path(study.source).read_text())
    log = _Log(out / "study.log", progress)
    specs = [{"id": t.id, "regime": t.regime, "scene_toml": t.scene_toml,
              "out_dir": str(out / "tasks" / t.id), "options": options,
              "fingerprint": task_fingerprint(t, options)} for t in tasks]
    records = {}
    todo = []
    for spec in specs:
        if finished(spec["out_dir"], spec["fingerprint"]):
            rec = json.loads((Path(spec["out_dir"]) / "task.json").read_text())
            records[spec["id"]] = {**rec, "status": "skipped"}
        else:
            todo.append(spec)
    log.write({"event": "start", "tasks": len(specs), "to_run": len(todo)},
              f"study {study.data['study']['name']!r}: {len(specs)} tasks, {len(todo)} to run, "
              f"{len(specs) - len(todo)} finished before")
    start = _time.perf_counter()
    if ex["batch_sections"] if batch_sections is None else batch_sections:
        # one unit per regime: its unfinished sections together
        units = [[sp for sp in todo if sp["regime"] == label]
                 for label in dict.fromkeys(sp["regime"] for sp in todo)]
    else:
        units = [[sp] for sp in todo]
    if todo:
        records.update(_run_tasks(units, scheduler, workers, devices, options, log, progress))
    wall = _time.perf_counter() - start
    ordered = [records[s["id"]] for s in specs]
    summary = merge_study(study, tasks, ordered, out, wall)
    log.write({"event": "end", "wall_s": wall, "failed": len(summary.failed),
               "study_h5": str(summary.study_h5)},
              f"study done in {wall:.1f} s: {sum(r['status'] == 'done' for r in ordered)} run, "
              f"{sum(r['status'] == 'skipped' for r in ordered)} skipped, "
              f"{len(summary.failed)} failed; merged into {summary.study_h5}")
    return summary


def _run_tasks(units, scheduler, workers, devices, options, log, progress):
    """Run units of tasks (one task, or one regime's sections batched) on a dask cluster."""
    distributed = distributed_module()
    cluster, device_map = None, {}
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="30s")
        except OSError as err:
            raise UserError(f"--scheduler {scheduler!r}: cannot connect ({err}); give the "
                            "address of a running dask scheduler, e.g. tcp://host:8786") from None
    else:
        cluster, device_map = start_cluster(workers, devices, options["platform"])
        client = distributed.Client(cluster)
    where = f"scheduler {scheduler}" if scheduler else \
        f"local cluster of {len(cluster.workers)} workers" + \
        (f", devices {device_map}" if device_map else "")
    log.write({"event": "cluster", "where": where}, f"running on a {where}")
    total = sum(len(u) for u in units)
    bar = None
    if progress == "bar":
        from tqdm import tqdm
        bar = tqdm(total=total, unit="task", file=sys.stderr, dynamic_ncols=True)
    records = {}
    t0 = _time.perf_counter()
    try:
        futures = {(client.submit(run_task, unit[0], device_map, pure=False) if len(unit) == 1
                    else client.submit(run_batch_task, unit, device_map, pure=False)): unit
                   for unit in units}
        for fut in distributed.as_completed(futures):
            unit = futures[fut]
            try:
                recs = fut.result()
            except Exception as err:  # noqa: BLE001 - a lost worker fails its tasks only
                recs = []
                for spec in unit:
                    rec = new_record(spec, None)
                    rec["worker"] = None
                    record_failure(spec, rec, f"{type(err).__name__}: {err} (the worker running "
                                               "it was lost)")
                    write_record(spec, rec)
                    recs.append(rec)
            for rec in recs:
                records[rec["id"]] = rec
                k = len(records)
                wall = _time.perf_counter() - t0
                text = f"task {rec['id']}: {rec['status']} in {rec['wall_time']:.1f} s" + \
                    (f" on worker {rec['worker']}" if rec.get("worker") is not None else "") + \
                    (f", device {rec['device_index']}" if rec.get("device_index") is not None
                     else "") + (f" (batch of {len(rec['batch'])})" if rec.get("batch") else "") \
                    + (f": {rec['error']}" if rec["error"] else "")
                log.write({"event": "task", "task": rec["id"], "status": rec["status"],
                           "error": rec["error"], "done": k, "total": total,
                           "wall_s": rec["wall_time"], "worker": rec.get("worker"),
                           "device_index": rec.get("device_index"), "batch": rec.get("batch"),
                           "eta_s": wall / k * (total - k)}, text)
            if bar is not None:
                bar.update(len(recs))
                bar.set_postfix_str(f"{sum(r['status'] == 'failed' for r in records.values())}"
                                    " failed")
    finally:
        if bar is not None:
            bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return records
