"""Studies: the sections of a part times a grid of vibration regimes, run on dask.distributed.

A study file (TOML, reference in ``docs/study.md``, generated from :data:`STUDY_SCHEMA`) names a
base scene, the part's sections (an STL cut by section planes, or a contour per section, or the
base scene's own part), a grid of regimes (frequency, amplitude, trajectory shape, fill height,
duration) and how to run. :func:`expand_study` turns it into tasks, one per section x regime; each
task is a full scene (the base scene with the section's part contour and the regime's motion, fill
and duration), written to ``OUT/tasks/<id>/scene.toml`` and runnable alone by ``vibro-openmm
run``. The id is a hash of that scene, so it stays the same from one run of the study to the next.

:func:`run_study` runs the tasks with :func:`~vibro_openmm.job.run_job` on a dask.distributed
cluster: a local one by default (one worker per GPU where GPUs are found, each worker pinning its
GPU through OpenMM's ``DeviceIndex``; else one single-threaded worker per core), or a running
scheduler; with ``execution.batch_sections`` the sections of a regime run together in one engine
(:func:`vibro_openmm.batch.run_batched`). A task whose ``results.h5`` is there with a matching
fingerprint is not run again; a task that fails writes ``error.txt`` and its message goes to
``study.log`` and ``summary.md`` while the others go on. The results are merged into
``OUT/study.h5`` (atomically): each task's tables, per regime the part's parameters interpolated
across the section planes on every contour of the part
(:func:`vibro_openmm.technology.sections.surface_maps`, in the tasks' section planes), a
comparison table of the regimes, with plots and ``summary.md``; and per regime the part's
triangulated surface with every parameter as point data, ``part_surface_<regime>.vtu`` and
``.ply`` (:mod:`vibro_openmm.technology.surface_mesh`). Units: mm, ms, g (so m/s, MPa, W/mm^2).

Output directory::

    study.toml          the study as run
    study.log           one line per task event
    study.h5            merged results (docs/study.md)
    summary.md          tasks, failures, the regime comparison, plots; *.png
    part_surface_<regime>.vtu, .ply   the part's triangulated surface, every parameter on it
    tasks/<id>/         each task: scene.toml, results.h5, plots, task.json (or error.txt)

Modules (one job each)::

    schema.py           the study-file schema (STUDY_SCHEMA) and its generated reference
    parsing.py          reading and checking a study file, its part and driven bodies
    tasks.py            expanding a study into tasks: one scene per section x regime
    cluster.py          GPU discovery, the local dask cluster, each worker's device
    worker.py           running one task, or one regime's sections batched, on a worker
    runner.py           running a study: skip the finished tasks, run the others, log, merge
    merge.py            merging the tasks into study.h5: the 3-D maps and the regime comparison
    summary.py          the comparison plots and summary.md
    cli.py              the ``vibro-openmm study`` subcommand
"""

from ..errors import UserError
from .cli import register
from .cluster import discover_devices, start_cluster, worker_device
from .merge import (COMPARISON_UNITS, STUDY_FORMAT, STUDY_FORMAT_VERSION, SURFACE_COLUMNS,
                    StudySummary, merge_study, read_study)
from .parsing import Study, load_study, parse_study
from .runner import PROGRESS_MODES, finished, run_study, task_fingerprint, task_options
from .schema import STUDY_SCHEMA, TRAJECTORIES, study_reference
from .summary import plot_comparison, summary_markdown
from .tasks import REGIME_AXES, Task, expand_study, restrict_study
from .worker import run_batch_task, run_task

__all__ = [
    "STUDY_SCHEMA", "TRAJECTORIES", "study_reference",
    "Study", "load_study", "parse_study",
    "REGIME_AXES", "Task", "expand_study", "restrict_study",
    "discover_devices", "start_cluster", "worker_device",
    "run_batch_task", "run_task",
    "PROGRESS_MODES", "finished", "run_study", "task_fingerprint", "task_options",
    "COMPARISON_UNITS", "STUDY_FORMAT", "STUDY_FORMAT_VERSION", "SURFACE_COLUMNS",
    "StudySummary", "merge_study", "read_study",
    "plot_comparison", "summary_markdown",
    "register",
    "UserError",
]
