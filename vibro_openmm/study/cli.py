"""The ``vibro-openmm study`` subcommand: its arguments, and running a study file from them.
"""

import importlib
import json
from pathlib import Path

from ..errors import RunInterrupted, UserError
from .parsing import load_study
from .runner import PROGRESS_MODES, run_study
from .tasks import restrict_study


def _devices_arg(text):
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"--devices {text!r}: give GPU indices separated by commas, e.g. "
                        "0,1,2") from None


def _names(text):
    return [x.strip() for x in text.split(",") if x.strip()] if text else None


def _run(args):
    from ..job import parse_duration
    study = load_study(args.study)
    restrict_study(study, None if args.duration is None else parse_duration(args.duration),
                   _names(args.sections), _names(args.regimes))
    out = args.out or Path("runs") / Path(str(args.study)).stem
    try:
        summary = run_study(study, out, scheduler=args.scheduler, workers=args.workers,
                            devices=None if args.devices is None else _devices_arg(args.devices),
                            platform=args.platform, precision=args.precision, engine=args.engine,
                            progress=args.progress, batch_sections=args.batch_sections or None)
    except KeyboardInterrupt:
        raise RunInterrupted(f"study interrupted (Ctrl-C): the finished tasks are kept in "
                             f"{out / 'tasks'}; run the same command again to run the rest and "
                             "merge") from None
    if args.progress == "bar":
        print(f"study: {summary.study_h5}\nsummary and plots: {summary.summary}")
        for r in summary.failed:
            print(f"failed: {r['id']}: {r['error']}")
    elif args.progress == "quiet":
        print(json.dumps({"study_h5": str(summary.study_h5), "tasks": len(summary.records),
                          "failed": [r["id"] for r in summary.failed]}))
    return 1 if summary.failed else 0


def register(subparsers):
    """Add the ``study`` subcommand (described by the first line of the package's docstring)."""
    package = importlib.import_module(__package__)
    p = subparsers.add_parser("study", help="run a study: sections x regimes on dask, merged",
                              description=package.__doc__.splitlines()[0])
    p.add_argument("study", help="study file (.toml), docs/study.md")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: runs/<study file name>); run again to "
                        "finish what is left")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running dask scheduler, e.g. tcp://host:8786 (default: a local "
                        "cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local workers (default: one per GPU, else one per core)")
    p.add_argument("--devices", default=None, metavar="LIST",
                   help="GPU indices for the local workers, one worker each, e.g. 0,1 "
                        "(default: every GPU found)")
    p.add_argument("--engine", default=None, choices=("openmm", "serial"),
                   help="engine of every task (default: the study's)")
    p.add_argument("--platform", default=None,
                   help="OpenMM platform: CUDA, OpenCL, CPU or Reference (default: the study's, "
                        "else the fastest)")
    p.add_argument("--precision", default=None, choices=("single", "mixed", "double"),
                   help="floating-point precision on CUDA/OpenCL")
    p.add_argument("--batch-sections", action="store_true",
                   help="run each regime's sections together in one engine (default: the "
                        "study's execution.batch_sections)")
    p.add_argument("--duration", default=None,
                   help="simulated vibration time of every task with its unit, e.g. 5ms "
                        "(default: the study's regimes.duration_ms, else the base scene's)")
    p.add_argument("--sections", default=None, metavar="NAMES",
                   help="run only these sections, names separated by commas (default: all)")
    p.add_argument("--regimes", default=None, metavar="LABELS",
                   help="run only these regimes, labels separated by commas as in study.log, "
                        "e.g. 40hz_2mm_circular (the duration may be left off; default: all)")
    p.add_argument("--progress", default="bar", choices=PROGRESS_MODES,
                   help="progress bar over the tasks (default), quiet, or JSON lines")
    p.set_defaults(func=_run)
