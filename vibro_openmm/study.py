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
comparison table of the regimes, with plots and ``summary.md``. Units: mm, ms, g (so m/s, MPa,
W/mm^2).

Output directory::

    study.toml          the study as run
    study.log           one line per task event
    study.h5            merged results (docs/study.md)
    summary.md          tasks, failures, the regime comparison, plots; *.png
    tasks/<id>/         each task: scene.toml, results.h5, plots, task.json (or error.txt)
"""

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time as _time
import tomllib
import traceback
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import UserError
from .schema import REQUIRED, Key, Table, check, reference_markdown

#: Trajectory shapes of a regime: (x, y) amplitude factors and phases (degrees) of the harmonic.
TRAJECTORIES = {
    "circular": ((1.0, 1.0), (90.0, 0.0)),
    "elliptic": ((1.0, None), (90.0, 0.0)),       # y factor: regimes.ellipse_ratio
    "linear_x": ((1.0, 0.0), (0.0, 0.0)),
    "linear_y": ((0.0, 1.0), (0.0, 0.0)),
    "diagonal": ((math.sqrt(0.5), math.sqrt(0.5)), (0.0, 0.0)),
}
#: Regime axes in grid order, with the unit shown in regime labels.
REGIME_AXES = (("frequency_hz", "hz"), ("amplitude_mm", "mm"), ("trajectory", ""),
               ("fill_height_mm", "mm-fill"), ("duration_ms", "ms"))
#: Segment columns interpolated onto the part's surface in study.h5 (those the results carry).
SURFACE_COLUMNS = ("rate_density", "mean_v_n", "energy_flux", "intensity", "coverage", "ra",
                   "residual_stress", "hardened_depth", "removal_depth")
#: Columns of the regime comparison table with their units.
COMPARISON_UNITS = {
    "regime": "", "tasks_done": "", "tasks_failed": "", "impacts": "",
    "mean_impact_speed": "m/s", "coverage_mean": "fraction", "coverage_min": "fraction",
    "intensity_mean": "W/mm^2", "residual_stress_mean": "MPa", "residual_stress_weakest": "MPa",
    "problem_segments": "", "problem_fraction": "fraction"}
STUDY_FORMAT = "vibro-openmm-study"
STUDY_FORMAT_VERSION = 1
PROGRESS_MODES = ("bar", "quiet", "jsonl")


def _numbers(positive=True):
    def ok(v):
        return len(v) > 0 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                  and (x > 0 if positive else x >= 0) for x in v)
    return dict(check=ok, allowed="a non-empty list of positive numbers" if positive else
                "a non-empty list of numbers >= 0")


STUDY_SCHEMA = {
    "study": Table({
        "name": Key("str", "study", "study name (used in outputs)"),
        "description": Key("str", "", "free text"),
        "base_scene": Key("str", REQUIRED, "the scene every task starts from: a scene file "
                          "(relative to the study file) or a built-in scene name (demo)"),
        "part_body": Key("str", None, "name of the body the sections replace (default: the "
                         "first body with role = \"part\")"),
        "driven_body": Key("str", None, "name of the body whose motion the regimes set (default: "
                           "the body the part's motion.same_as names, else the first body with "
                           "harmonics)"),
    }, "identification and the base scene"),
    "part": Table({
        "stl": Key("str", None, "mesh file of the 3-D part (STL or any trimesh format, relative "
                   "to the study file); each section without a shape is its cut by the section "
                   "plane"),
        "scale": Key("float", 1.0, "factor from the mesh file's unit to mm (1000 for metres)",
                     check=lambda v: v > 0, allowed="a positive number"),
    }, "the 3-D part"),
    "sections": Table({
        "name": Key("str", REQUIRED, "section name (unique; part of the task ids)"),
        "origin_mm": Key("list", [0.0, 0.0, 0.0], "a point of the section plane in the part's "
                         "3-D frame, mm; with an STL, the cut goes through it", length=3),
        "normal": Key("list", [0.0, 0.0, 1.0], "normal of the section plane (part frame)",
                      length=3),
        "u_axis": Key("list", None, "direction (part frame) of the section's x axis (default: "
                      "the global axis least aligned with the normal)", length=3),
        "shape": Key("table", None, "the part's contour in this section: a shape table as in a "
                     "scene ({type = \"rib_profile\", ...}, points, stl); default: the [part] STL "
                     "cut by the plane"),
    }, "the part's sections, in order across the part; none: one section, the base scene's own "
       "part (at the default plane)", array=True),
    "regimes": Table({
        "frequency_hz": Key("list", None, "vibration frequencies, Hz", **_numbers()),
        "amplitude_mm": Key("list", None, "vibration amplitudes (the harmonic's larger axis), mm",
                            **_numbers()),
        "trajectory": Key("list", None, "trajectory shapes: " + ", ".join(TRAJECTORIES) +
                          " (circular: [90, 0] degrees of phase; elliptic: y amplitude times "
                          "ellipse_ratio)", check=lambda v: len(v) > 0 and
                          all(x in TRAJECTORIES for x in v),
                          allowed="a non-empty list of " + ", ".join(TRAJECTORIES)),
        "ellipse_ratio": Key("float", 0.5, "y / x amplitude of the elliptic trajectory",
                             check=lambda v: 0 < v < 1, allowed="a number in (0, 1)"),
        "fill_height_mm": Key("list", None, "media fill heights (media.fill_height_mm, replaces "
                              "media.count), mm", **_numbers()),
        "duration_ms": Key("list", None, "simulated vibration times (run.duration_ms), ms",
                           **_numbers()),
    }, "the grid of regimes: every combination of the lists given; an axis not given keeps the "
       "base scene's value"),
    "overrides": Key("table", None, "a partial scene merged into every task's scene (tables "
                     "merged key by key; bodies as a table by body name, e.g. "
                     "[overrides.bodies.box]); e.g. [overrides.run] settle = false"),
    "execution": Table({
        "engine": Key("str", "openmm", "engine of every task", choices=("openmm", "serial")),
        "platform": Key("str", None, "OpenMM platform (default: the fastest on this machine; "
                        "with a scheduler, the fastest on each worker)"),
        "precision": Key("str", None, "precision on CUDA and OpenCL",
                         choices=("single", "mixed", "double")),
        "workers": Key("int", 0, "local workers (0: one per GPU found, else one per core)",
                       check=lambda v: v >= 0, allowed="an integer >= 0"),
        "batch_sections": Key("bool", False, "run the sections of a regime together in one "
                              "engine (vibro_openmm.batch.run_batched: one OpenMM Context, one "
                              "task per regime on the cluster); docs/batch.md"),
        "scheduler": Key("str", None, "address of a running dask scheduler (default: a local "
                         "cluster)"),
        "surface_samples": Key("int", 200, "samples along the contour in the 3-D maps",
                               check=lambda v: v >= 4, allowed="an integer >= 4"),
        "surface_rows": Key("int", 8, "rows of the 3-D maps between two section planes",
                            check=lambda v: v >= 1, allowed="an integer >= 1"),
    }, "how the tasks run"),
}


def study_reference():
    """The study key reference (Markdown), the generated part of ``docs/study.md``."""
    text = reference_markdown(STUDY_SCHEMA, "Study file reference")
    return text.replace("vibro_openmm.scene.SCENE_SCHEMA", "vibro_openmm.study.STUDY_SCHEMA")


# ------------------------------------------------------------------------------------------------
# the study and its tasks

@dataclasses.dataclass
class Study:
    """A checked study file.

    Attributes
    ----------
    data : dict
        The checked document, defaults filled in.
    base : vibro_openmm.scene.Scene
        The base scene.
    source : str
        Where it came from.
    root : Path
        Directory that relative paths of the study file start from.
    """

    data: dict
    base: object
    source: str = "<dict>"
    root: Path = Path(".")


@dataclasses.dataclass
class Task:
    """One section x regime: a full scene and where it runs.

    Attributes
    ----------
    id : str
        ``<section>.<regime>.<hash>``, the hash from the task's scene text (stable).
    section, regime : str
        Section name and regime label.
    scene_toml : str
        The checked task scene (defaults filled in), as ``scene.toml`` holds it.
    plane : dict
        origin (3,), axis_x (3,), axis_y (3,) of the section plane, part frame, mm.
    regime_values : dict
        The regime's axis values (only the axes the grid gives).
    """

    id: str
    section: str
    regime: str
    scene_toml: str
    plane: dict
    regime_values: dict


def parse_study(doc, source="<dict>", root="."):
    """Check a parsed study document and load its base scene; return a :class:`Study`."""
    from .scene import BUILTIN_SCENES, load_scene
    data = check(STUDY_SCHEMA, doc)
    root = Path(root)
    base = data["study"]["base_scene"]
    path = base if base in BUILTIN_SCENES else str(root / base)
    try:
        scene = load_scene(path)
    except UserError as err:
        raise UserError(f"study.base_scene = {base!r}: {err}") from None
    names = [s["name"] for s in data["sections"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise UserError(f"sections: the name {dupes[0]!r} is used twice; give each section its "
                        "own name")
    for k, s in enumerate(data["sections"]):
        if s["shape"] is None and data["part"]["stl"] is None:
            raise UserError(f"sections[{k}] ({s['name']}): give shape = {{type = ...}} or the "
                            "part's mesh, [part] stl = 'PART.stl'")
        if not np.linalg.norm(s["normal"]) > 0:
            raise UserError(f"sections[{k}].normal = {s['normal']!r}: give a non-zero 3-vector")
    data["execution"]["platform"] = _canonical_platform(data["execution"]["platform"],
                                                        "execution.platform")
    study = Study(data, scene, source, root)
    _part_index(study)
    _driven_index(study)
    return study


def _canonical_platform(name, where):
    """The platform's name as OpenMM spells it (None stays None)."""
    if name is None:
        return None
    from .engine.platforms import PLATFORMS
    canonical = {p.lower(): p for p in PLATFORMS}.get(str(name).lower())
    if canonical is None:
        raise UserError(f"{where} = {name!r}: use one of {', '.join(PLATFORMS)}")
    return canonical


def load_study(path):
    """Read and check a study file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"study file {str(path)!r} not found; give the path of a .toml study file")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"{path}: not valid TOML: {err}") from None
    return parse_study(doc, str(path), path.parent)


def _part_index(study):
    bodies = study.base.data["bodies"]
    names = [b["name"] for b in bodies]
    want = study.data["study"]["part_body"]
    if want is not None:
        if want not in names:
            raise UserError(f"study.part_body = {want!r}: the base scene has no such body; use "
                            f"one of {', '.join(names)}")
        return names.index(want)
    parts = [k for k, b in enumerate(bodies) if b["role"] == "part"]
    if not parts:
        raise UserError("the base scene has no body with role = \"part\"; give one, or name the "
                        "body the sections replace with study.part_body")
    return parts[0]


def _driven_index(study):
    bodies = study.base.data["bodies"]
    names = [b["name"] for b in bodies]
    want = study.data["study"]["driven_body"]
    if want is not None:
        if want not in names:
            raise UserError(f"study.driven_body = {want!r}: the base scene has no such body; use "
                            f"one of {', '.join(names)}")
        return names.index(want)
    same = bodies[_part_index(study)]["motion"]["same_as"]
    if same in names:
        return names.index(same)
    moving = [k for k, b in enumerate(bodies) if b["motion"]["harmonics"]]
    regimes = study.data["regimes"]
    if not moving and any(regimes[k] is not None for k in ("frequency_hz", "amplitude_mm",
                                                           "trajectory")):
        raise UserError("the regimes set the motion, but no body of the base scene has "
                        "motion.harmonics; give the container a motion or name it with "
                        "study.driven_body")
    return moving[0] if moving else None


def _merge(base, extra, where):
    """``extra`` merged into ``base`` (both TOML dicts); bodies by name."""
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if key == "bodies" and where == "overrides":
            if not isinstance(value, dict):
                raise UserError("overrides.bodies: give a table by body name, e.g. "
                                "[overrides.bodies.box]")
            names = [b["name"] for b in out.get("bodies", [])]
            for name, part in value.items():
                if name not in names:
                    raise UserError(f"overrides.bodies.{name}: the base scene has no such body; "
                                    f"use one of {', '.join(names)}")
                k = names.index(name)
                out["bodies"][k] = _merge(out["bodies"][k], part, f"{where}.bodies.{name}")
        elif isinstance(value, dict) and isinstance(out.get(key), dict) and key != "shape":
            out[key] = _merge(out[key], value, f"{where}.{key}")
        else:
            out[key] = copy.deepcopy(value)
    return out


def _regimes(study):
    """(label, values) of every regime of the grid, in grid order."""
    reg = study.data["regimes"]
    axes = [(name, unit, reg[name]) for name, unit in REGIME_AXES if reg[name] is not None]
    if not axes:
        return [("base", {})]
    out = []
    for combo in itertools.product(*[values for _, _, values in axes]):
        values = {name: v for (name, _, _), v in zip(axes, combo)}
        label = "_".join(f"{v:g}{unit}" if not isinstance(v, str) else v
                         for (_, unit, _), v in zip(axes, combo))
        out.append((label, values))
    labels = [label for label, _ in out]
    twice = sorted({lbl for lbl in labels if labels.count(lbl) > 1})
    if twice:
        raise UserError(f"regimes: two regimes are both labelled {twice[0]!r} (values that agree "
                        "to 6 significant digits, or a value given twice); give distinct values")
    return out


def _apply_regime(doc, study, values):
    bodies = doc["bodies"]
    k = _driven_index(study)
    motion_keys = ("frequency_hz", "amplitude_mm", "trajectory")
    if k is not None and any(key in values for key in motion_keys):
        motion = bodies[k].setdefault("motion", {})
        old = (motion.get("harmonics") or [{}])[0]
        amp_old = old.get("amplitude_mm", [0.0, 0.0])
        freq = float(values.get("frequency_hz", old.get("frequency_hz", 0.0)))
        if not freq > 0:
            raise UserError(f"regimes: body {bodies[k]['name']!r} has no harmonic to take the "
                            "frequency from; give regimes.frequency_hz")
        amp = values.get("amplitude_mm")
        if "trajectory" in values:
            (fx, fy), phase = TRAJECTORIES[values["trajectory"]]
            fy = study.data["regimes"]["ellipse_ratio"] if fy is None else fy
            a = float(amp) if amp is not None else float(max(abs(amp_old[0]), abs(amp_old[1])))
            amplitude, phase = [fx * a, fy * a], list(phase)
        else:
            phase = list(old.get("phase_deg", [0.0, 0.0]))
            if amp is None:
                amplitude = list(amp_old)
            else:
                big = max(abs(amp_old[0]), abs(amp_old[1]))
                amplitude = [float(amp) * x / big for x in amp_old] if big > 0 else \
                    [float(amp), float(amp)]
        motion["harmonics"] = [{"frequency_hz": freq, "amplitude_mm": amplitude,
                                "phase_deg": phase}]
        motion.pop("same_as", None)
    if "fill_height_mm" in values:
        if doc.get("media", {}).get("particles"):
            raise UserError("regimes.fill_height_mm: the base scene places explicit "
                            "[[media.particles]]; a fill height needs placed media")
        doc["media"]["fill_height_mm"] = float(values["fill_height_mm"])
        doc["media"].pop("count", None)
    if "duration_ms" in values:
        doc.setdefault("run", {})["duration_ms"] = float(values["duration_ms"])
    return doc


def _plane(section, doc, k_part):
    """The task's section plane. A part cut from an STL lies in the plane of its scene's shape:
    :func:`~vibro_openmm.technology.sections.section_plane`, the one ``run_job`` writes into
    results.h5. Any other shape has no plane in the scene: the section's origin_mm, normal and
    u_axis give it."""
    from .geometry.stl import plane_axes
    from .technology.sections import section_plane
    if (doc["bodies"][k_part].get("shape") or {}).get("type") == "stl":
        return section_plane(doc, k_part)
    if not np.linalg.norm(np.asarray(section["normal"], float)) > 0:
        raise UserError(f"sections ({section['name']}).normal = {section['normal']}: give a "
                        "non-zero 3-vector")
    u, v = plane_axes(section["normal"], section["u_axis"])
    return {"origin": np.asarray(section["origin_mm"], float), "axis_x": u, "axis_y": v}


def _section_shape(study, section):
    if section["shape"] is not None:
        shape = dict(section["shape"])
        if "file" in shape and not Path(shape["file"]).is_absolute():
            shape["file"] = str((study.root / shape["file"]).resolve())
        return shape
    shape = {"type": "stl", "file": str((study.root / study.data["part"]["stl"]).resolve()),
             "origin_mm": [float(x) for x in section["origin_mm"]],
             "normal": [float(x) for x in section["normal"]]}
    if section["u_axis"] is not None:
        shape["u_axis"] = [float(x) for x in section["u_axis"]]
    if study.data["part"]["scale"] != 1.0:
        shape["scale"] = study.data["part"]["scale"]
    return shape


def _slug(text):
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.") or "x"


def expand_study(study):
    """The tasks of a study: every section x regime, in order (sections outer).

    Returns
    -------
    list of Task

    Raises
    ------
    UserError
        When a task's scene is not a valid scene (named by section and regime).
    """
    from .scene import parse_scene
    base = tomllib.loads(study.base.to_toml())
    if study.data["overrides"] is not None:
        base = _merge(base, study.data["overrides"], "overrides")
    k_part = _part_index(study)
    sections = study.data["sections"] or [{"name": "base", "origin_mm": [0.0, 0.0, 0.0],
                                          "normal": [0.0, 0.0, 1.0], "u_axis": None,
                                          "shape": None}]
    tasks = []
    for section in sections:
        for label, values in _regimes(study):
            doc = copy.deepcopy(base)
            if study.data["sections"]:
                doc["bodies"][k_part]["shape"] = _section_shape(study, section)
            doc = _apply_regime(doc, study, values)
            doc.setdefault("scene", {})["name"] = \
                f"{study.data['study']['name']}: {section['name']}, {label}"
            where = f"study task (section {section['name']!r}, regime {label!r})"
            try:
                scene = parse_scene(doc, where)
            except UserError as err:
                raise UserError(f"{where}: {err}") from None
            text = scene.to_toml()
            digest = hashlib.sha256(text.encode()).hexdigest()[:10]
            tasks.append(Task(f"{_slug(section['name'])}.{_slug(label)}.{digest}",
                              section["name"], label, text, _plane(section, doc, k_part),
                              values))
    return tasks


# ------------------------------------------------------------------------------------------------
# devices and the cluster

def discover_devices(platform=None):
    """Indices of the GPUs OpenMM can use here (as its ``DeviceIndex`` counts them).

    In order: ``CUDA_VISIBLE_DEVICES`` where set (its entries, renumbered from 0 as CUDA does),
    else the GPUs ``nvidia-smi -L`` lists, else the devices the default OpenMM GPU platform
    accepts. None where ``platform`` is CPU or Reference or no GPU platform works.

    Parameters
    ----------
    platform : str, optional
        The study's platform.

    Returns
    -------
    list of int
    """
    from .engine import platforms
    if platform in ("CPU", "Reference"):
        return []
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        entries = [e for e in visible.split(",") if e.strip()]
        if entries and entries[0].strip().startswith("-"):
            entries = []                          # "-1": CUDA sees no device
        return list(range(len(entries)))
    try:
        listing = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True,
                                 timeout=30, check=False).stdout
        gpus = [line for line in listing.splitlines() if line.startswith("GPU ")]
        if gpus:
            return list(range(len(gpus)))
    except (OSError, subprocess.SubprocessError):
        pass
    name = platform or platforms.default_platform()
    if name not in platforms.DEVICE_PLATFORMS:
        return []
    return _probe_devices(name)


def _probe_devices(name, limit=16):
    """Device indices that platform ``name`` accepts, probed with one-particle contexts."""
    import openmm
    found = []
    for k in range(limit):
        system = openmm.System()
        system.addParticle(1.0)
        try:
            openmm.Context(system, openmm.VerletIntegrator(1.0),
                           openmm.Platform.getPlatformByName(name), {"DeviceIndex": str(k)})
        except Exception:  # noqa: BLE001 - the first refused index ends the list
            break
        found.append(k)
    return found


def worker_device(device_map=None):
    """The device index of the dask worker this runs on, or None.

    From ``device_map`` (worker name -> device index, set by the local cluster of
    :func:`run_study`), else the worker's ``VIBRO_DEVICE_INDEX`` environment variable (for
    workers started by hand on a cluster, one per GPU), else None (the platform's choice; with
    ``CUDA_VISIBLE_DEVICES`` naming one GPU per worker, that one).
    """
    name = _worker_name()
    if device_map and name in device_map:
        return device_map[name]
    env = os.environ.get("VIBRO_DEVICE_INDEX")
    return int(env) if env not in (None, "") else None


def _worker_name():
    try:
        from distributed import get_worker
        return get_worker().name
    except (ImportError, ValueError):
        return None


def _dask():
    try:
        import distributed
    except ImportError:
        raise UserError("studies need dask.distributed: pip install \"vibro-openmm[study]\" (or "
                        "pip install \"dask[distributed]\")") from None
    return distributed


def start_cluster(workers=0, devices=None, platform=None):
    """A local dask cluster for a study, and the device of each worker.

    Parameters
    ----------
    workers : int
        Number of workers (0: one per device, else one per core).
    devices : list of int, optional
        GPU indices to use, one worker each (default :func:`discover_devices`). On the CPU
        platform a list still gives one worker per entry, each passing its index to the engine
        (which ignores it there, and says so): the way to try GPU placement without GPUs.
    platform : str, optional

    Returns
    -------
    cluster : distributed.LocalCluster
    device_map : dict
        Worker name -> device index (empty without devices).
    """
    distributed = _dask()
    import logging
    devices = discover_devices(platform) if devices is None else [int(d) for d in devices]
    cores = os.cpu_count() or 1
    if devices:
        if workers and workers < len(devices):
            devices = devices[:workers]
        elif workers > len(devices):
            raise UserError(f"--workers {workers}: there are {len(devices)} GPU(s) "
                            f"({devices}), one worker each; give at most {len(devices)}")
        n = len(devices)
    else:
        n = workers or cores
    # each worker's OpenMM CPU platform gets its share of the cores; a task's errors come back in
    # its record, so the workers' own log (heartbeats to a scheduler shutting down) stays quiet
    env = {"OPENMM_CPU_THREADS": str(max(1, cores // n)), "DASK_LOGGING__DISTRIBUTED": "critical"}
    cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR,
                                       env=env)
    names = sorted(cluster.workers)
    return cluster, ({name: dev for name, dev in zip(names, devices)} if devices else {})


# ------------------------------------------------------------------------------------------------
# one task (runs on a worker)

def task_options(study, platform=None, precision=None, engine=None):
    """The :class:`~vibro_openmm.job.JobOptions` fields of every task (a dict), CLI first."""
    ex = study.data["execution"]
    return {"engine": engine or ex["engine"], "platform": platform or ex["platform"],
            "precision": precision or ex["precision"]}


def task_fingerprint(task, options):
    """The main job's fingerprint of a task: its scene, engine, platform, precision, duration."""
    from .job import JobOptions, _fingerprint
    duration = tomllib.loads(task.scene_toml)["run"]["duration_ms"]
    return _fingerprint(task.scene_toml, JobOptions(**options), duration)


def _atomic_text(path, text):
    tmp = Path(f"{path}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _new_record(spec, device):
    return {"id": spec["id"], "status": "failed", "error": "", "wall_time": 0.0, "steps": 0,
            "events": 0, "device_index": device, "worker": _worker_name(),
            "fingerprint": spec["fingerprint"]}


def _message(err):
    return str(err) if isinstance(err, UserError) else f"{type(err).__name__}: {err}"


def _record_failure(spec, record, message):
    out = Path(spec["out_dir"])
    record["error"] = message
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "scene.toml").is_file():
        _atomic_text(out / "scene.toml", spec["scene_toml"])
    _atomic_text(out / "error.txt", message + "\n\n" + traceback.format_exc())


def _write_record(spec, record):
    _atomic_text(Path(spec["out_dir"]) / "task.json",
                 json.dumps(record, indent=1, default=str) + "\n")


def run_task(spec, device_map=None):
    """Run one task into its directory; never raises for a task's own failure.

    Parameters
    ----------
    spec : dict
        id, scene_toml, out_dir, options (JobOptions fields), fingerprint.
    device_map : dict, optional
        See :func:`worker_device`.

    Returns
    -------
    list of dict
        One record: id, status ("done" or "failed"), error (message or ""), wall_time (s),
        steps, events, device_index (or None), worker (name or None), fingerprint.
    """
    from .job import CHECKPOINT, RESULTS, JobOptions, run_job
    from .scene import parse_scene
    out = Path(spec["out_dir"])
    device = worker_device(device_map)
    record = _new_record(spec, device)
    start = _time.perf_counter()
    try:
        resume = (out / CHECKPOINT).is_file() and not (out / RESULTS).is_file() and \
            _checkpoint_fingerprint(out / CHECKPOINT) == spec["fingerprint"]
        if out.exists() and not resume:
            shutil.rmtree(out)
        scene = parse_scene(tomllib.loads(spec["scene_toml"]), f"task {spec['id']}")
        opts = JobOptions(**spec["options"], progress="quiet", resume=resume,
                          device_index=device)
        summary = run_job(scene, out, opts)
        record.update(status="done", steps=summary.steps, events=summary.events,
                      headline=summary.headline, resumed=resume)
    except Exception as err:  # noqa: BLE001 - a failed task is reported, the study goes on
        _record_failure(spec, record, _message(err))
    record["wall_time"] = _time.perf_counter() - start
    _write_record(spec, record)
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
    from .batch import run_batched
    from .job import JobOptions
    from .scene import parse_scene
    device = worker_device(device_map)
    records = [_new_record(spec, device) for spec in specs]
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
            _record_failure(spec, record, message)
    wall = _time.perf_counter() - start
    for spec, record in zip(specs, records):
        record.update(wall_time=wall, batch=ids)
        _write_record(spec, record)
    return records


def _checkpoint_fingerprint(path):
    import pickle
    try:
        with open(path, "rb") as handle:
            return pickle.load(handle).get("fingerprint")
    except Exception:  # noqa: BLE001 - an unreadable checkpoint is not resumed
        return None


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


# ------------------------------------------------------------------------------------------------
# the study

@dataclasses.dataclass
class StudySummary:
    """What a finished study reports.

    Attributes
    ----------
    out_dir, study_h5, summary : Path
    records : list of dict
        One per task, in task order (see :func:`run_task`; status "skipped" for tasks found
        finished).
    comparison : dict of ndarray
        The regime comparison table (:data:`COMPARISON_UNITS`).
    plots : list of Path
    wall_time : float
        s.
    """

    out_dir: Path
    study_h5: Path
    summary: Path
    records: list
    comparison: dict
    plots: list
    wall_time: float

    @property
    def failed(self):
        """Records of the failed tasks."""
        return [r for r in self.records if r["status"] == "failed"]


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
    """Run every task of a study not yet finished, then merge; return a :class:`StudySummary`.

    Parameters
    ----------
    study : Study
    out_dir : str or Path
    scheduler : str, optional
        Address of a running dask scheduler (default: the study's execution.scheduler, else a
        local cluster, :func:`start_cluster`).
    workers : int, optional
        Local workers (default: the study's execution.workers).
    devices : list of int, optional
        GPU indices for the local cluster (default :func:`discover_devices`).
    platform, precision, engine : str, optional
        Override the study's execution table.
    progress : {"bar", "quiet", "jsonl"}
        A tqdm bar over the tasks, nothing, or one JSON line per finished task on stdout.
    batch_sections : bool, optional
        Run each regime's sections together (:func:`run_batch_task`; default: the study's
        execution.batch_sections).
    """
    if progress not in PROGRESS_MODES:
        raise UserError(f"--progress {progress!r}: use one of {', '.join(PROGRESS_MODES)}")
    ex = study.data["execution"]
    scheduler = scheduler or ex["scheduler"]
    workers = ex["workers"] if workers is None else workers
    if workers < 0:
        raise UserError(f"--workers {workers}: give a number of workers >= 0 (0: automatic)")
    options = task_options(study, _canonical_platform(platform, "--platform"), precision, engine)
    from .job import JobOptions, _check_options
    _check_options(JobOptions(**options))
    if options["engine"] == "openmm":
        from .engine.platforms import choose_platform, default_platform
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
        _atomic_text(out / "study.toml", Path(study.source).read_text())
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
    distributed = _dask()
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
                    rec = _new_record(spec, None)
                    rec["worker"] = None
                    _record_failure(spec, rec, f"{type(err).__name__}: {err} (the worker running "
                                               "it was lost)")
                    _write_record(spec, rec)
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


# ------------------------------------------------------------------------------------------------
# merging

def _part_rows(res, body):
    seg = res.segments
    rows = np.flatnonzero(seg["body"] == body)
    return rows[np.argsort(seg["segment"][rows])]


def _comparison(labels, tasks, records, results, body):
    rows = {k: [] for k in COMPARISON_UNITS}
    for label in labels:
        mine = [(t, r) for t, r in zip(tasks, records) if t.regime == label]
        done = [results[t.id] for t, r in mine if t.id in results]
        length, cov, inten, rs, count, vn, prob = [], [], [], [], [], [], []
        for res in done:
            seg, part = res.segments, _part_rows(res, body)
            length.append(seg["length"][part])
            cov.append(seg["coverage"][part])
            inten.append(seg["intensity"][part])
            rs.append(seg["residual_stress"][part])
            count.append(seg["count"][part])
            vn.append(seg["mean_v_n"][part])
            prob.append(seg["problem"][part] != 0 if "problem" in seg else
                        np.zeros(len(part), bool))
        rows["regime"].append(label)
        rows["tasks_done"].append(len(done))
        rows["tasks_failed"].append(sum(r["status"] == "failed" for _, r in mine))
        if not done:
            for k in list(COMPARISON_UNITS)[3:]:
                rows[k].append(0 if k in ("impacts", "problem_segments") else float("nan"))
            continue
        w, cnt = np.concatenate(length), np.concatenate(count)
        c, i, s = np.concatenate(cov), np.concatenate(inten), np.concatenate(rs)
        v, p = np.concatenate(vn), np.concatenate(prob)
        hit = cnt > 0
        rows["impacts"].append(int(cnt.sum()))
        rows["mean_impact_speed"].append(float(np.sum(v[hit] * cnt[hit]) / cnt.sum())
                                         if cnt.sum() else float("nan"))
        rows["coverage_mean"].append(float(np.sum(w * c) / w.sum()))
        rows["coverage_min"].append(float(c.min()))
        rows["intensity_mean"].append(float(np.sum(w * i) / w.sum()))
        rows["residual_stress_mean"].append(float(np.sum(w * s) / w.sum()))
        rows["residual_stress_weakest"].append(float(s.max()))
        rows["problem_segments"].append(int(p.sum()))
        rows["problem_fraction"].append(float(w[p].sum() / w.sum()))
    return {k: np.asarray(v) for k, v in rows.items()}


def _write_table(group, table, units):
    import h5py
    for name, values in table.items():
        values = np.asarray(values)
        if values.dtype.kind == "U":
            ds = group.create_dataset(name, data=values.astype(object), dtype=h5py.string_dtype())
        else:
            ds = group.create_dataset(name, data=values)
        ds.attrs["unit"] = units.get(name, "")


def merge_study(study, tasks, records, out_dir, wall_time=0.0):
    """Merge the finished tasks into ``study.h5``, the comparison plots and ``summary.md``.

    Parameters
    ----------
    study : Study
    tasks : list of Task
    records : list of dict
        One per task (:func:`run_task`), in task order.
    out_dir : Path
    wall_time : float
        Wall time of the run, s.
    """
    import h5py
    from .report import plot_surface_3d
    from .results import atomic_h5, read_results
    from .technology.sections import surface_maps
    out = Path(out_dir)
    body = _part_index(study)
    results = {t.id: read_results(out / "tasks" / t.id / "results.h5")
               for t, r in zip(tasks, records) if r["status"] in ("done", "skipped")}
    labels = list(dict.fromkeys(t.regime for t in tasks))
    comparison = _comparison(labels, tasks, records, results, body)
    ex = study.data["execution"]
    surfaces, notes = {}, []
    for label in labels:
        mine = [t for t in tasks if t.regime == label]
        done = [t for t in mine if t.id in results]
        if len(mine) < 2:
            continue
        if len(done) < len(mine):
            notes.append(f"regime {label}: no 3-D map, {len(mine) - len(done)} of its sections "
                         "failed")
            continue
        cols = [c for c in SURFACE_COLUMNS if all(c in results[t.id].segments for t in done)]
        try:
            surfaces[label] = surface_maps([results[t.id] for t in done], body, cols,
                                           ex["surface_samples"], ex["surface_rows"],
                                           planes=[t.plane for t in done])
        except UserError as err:
            notes.append(f"regime {label}: no 3-D map, {err}")
    path = out / "study.h5"
    with atomic_h5(path) as f:
        f.attrs["format"], f.attrs["format_version"] = STUDY_FORMAT, STUDY_FORMAT_VERSION
        f.attrs["name"] = study.data["study"]["name"]
        f.attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        f.attrs["wall_time"] = float(wall_time)
        if study.source != "<dict>" and Path(study.source).is_file():
            f.create_dataset("study", data=Path(study.source).read_text(),
                             dtype=h5py.string_dtype())
        index = {"id": [t.id for t in tasks], "section": [t.section for t in tasks],
                 "regime": [t.regime for t in tasks],
                 "status": [r["status"] for r in records],
                 "error": [r.get("error", "") for r in records],
                 "wall_time": [float(r.get("wall_time", 0.0)) for r in records],
                 "device_index": [-1 if r.get("device_index") is None else
                                  int(r["device_index"]) for r in records],
                 "worker": [str(r.get("worker")) for r in records],
                 "origin": [t.plane["origin"] for t in tasks],
                 "axis_x": [t.plane["axis_x"] for t in tasks],
                 "axis_y": [t.plane["axis_y"] for t in tasks]}
        _write_table(f.create_group("task_index"), index,
                     {"wall_time": "s", "origin": "mm", "axis_x": "", "axis_y": ""})
        g = f.create_group("tasks")
        for t in tasks:
            if t.id not in results:
                continue
            dst = g.create_group(t.id)
            dst.attrs["section"], dst.attrs["regime"] = t.section, t.regime
            with h5py.File(out / "tasks" / t.id / "results.h5", "r") as src:
                for name in src:
                    src.copy(src[name], dst, name=name)
                for key, value in src.attrs.items():
                    dst.attrs[key] = value
        reg = f.create_group("regimes")
        for label, values in [(lbl, v) for lbl, v in _regimes(study) if lbl in labels]:
            r = reg.create_group(label)
            for key, value in values.items():
                r.attrs[key] = value
            r.attrs["tasks"] = [t.id for t in tasks if t.regime == label]
            for k, maps in enumerate(surfaces.get(label, [])):
                g_map = r.create_group(f"surface/{k}")
                g_map.attrs["closed"] = maps["closed"]
                for name, arr in maps.items():
                    if name == "closed":
                        continue
                    ds = g_map.create_dataset(name, data=arr, compression="gzip")
                    ds.attrs["unit"] = "mm" if name == "points" else \
                        results[next(iter(results))].units.get(name, "")
        _write_table(f.create_group("comparison"), comparison, COMPARISON_UNITS)
    plots = plot_comparison(comparison, out / "comparison.png") if results else []
    for label, maps in surfaces.items():
        for c in ("coverage", "intensity", "residual_stress"):
            if c in maps[0]:
                plots.append(plot_surface_3d(maps, c, out / f"surface_{_slug(label)}_{c}.png",
                                             f"regime {label}"))
    summary = out / "summary.md"
    _atomic_text(summary, summary_markdown(study, tasks, records, comparison, plots, notes,
                                           wall_time))
    return StudySummary(out, path, summary, records, comparison, plots, wall_time)


def read_study(path):
    """The comparison table and task index of a ``study.h5`` (dicts of arrays)."""
    import h5py
    path = Path(path)
    if not path.is_file():
        raise UserError(f"study file {str(path)!r} does not exist; give the study.h5 of a "
                        "finished study")
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != STUDY_FORMAT:
            raise UserError(f"{path}: not a vibro-openmm study file")

        def table(g):
            return {k: (g[k].asstr()[()] if g[k].dtype.kind == "O" else g[k][()]) for k in g}
        return {"comparison": table(f["comparison"]), "task_index": table(f["task_index"])}


# ------------------------------------------------------------------------------------------------
# plots and summary

_COMPARED = (("coverage_mean", "mean coverage", 100.0, "%"),
             ("coverage_min", "lowest coverage", 100.0, "%"),
             ("intensity_mean", "mean impact intensity", 1.0, "W/mm^2"),
             ("residual_stress_mean", "mean residual stress", 1.0, "MPa"),
             ("mean_impact_speed", "mean normal impact speed", 1.0, "m/s"),
             ("problem_fraction", "part length in problem areas", 100.0, "%"))


def plot_comparison(comparison, path):
    """Bar charts of the regimes: coverage, intensity, residual stress, speed, problem areas."""
    from matplotlib.figure import Figure
    labels = list(comparison["regime"])
    fig = Figure(figsize=(max(8.0, 1.2 * len(labels) + 4), 9), dpi=100)
    x = np.arange(len(labels))
    for k, (col, title, factor, unit) in enumerate(_COMPARED):
        ax = fig.add_subplot(3, 2, k + 1)
        ax.bar(x, factor * np.asarray(comparison[col], float), color="tab:blue")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(unit)
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)
    return [path]


def _fmt(v, factor=1.0):
    v = float(v)
    return "-" if not np.isfinite(v) else f"{factor * v + 0.0:.4g}"


def summary_markdown(study, tasks, records, comparison, plots, notes, wall_time):
    """The study's ``summary.md``: tasks, failures, the regime comparison and the plots."""
    n_fail = sum(r["status"] == "failed" for r in records)
    lines = [f"# vibro-openmm study: {study.data['study']['name']}", "",
             f"{len(tasks)} tasks ({len({t.section for t in tasks})} sections x "
             f"{len({t.regime for t in tasks})} regimes): "
             f"{sum(r['status'] == 'done' for r in records)} run, "
             f"{sum(r['status'] == 'skipped' for r in records)} finished before, {n_fail} failed; "
             f"{wall_time:.1f} s wall.", "",
             "## Regimes compared", "",
             "Over the part's segments of every section of a regime (length-weighted means). "
             "Residual stress is negative when compressive; 'weakest' is the least compressive "
             "segment.", "",
             "| regime | tasks | impacts | mean v_n, m/s | coverage mean, % | coverage min, % | "
             "intensity, W/mm^2 | residual stress mean, MPa | weakest, MPa | problem segments |",
             "| --- " * 10 + "|"]
    for k, label in enumerate(comparison["regime"]):
        c = {key: comparison[key][k] for key in comparison}
        lines.append(f"| {label} | {c['tasks_done']}/{c['tasks_done'] + c['tasks_failed']} | "
                     f"{c['impacts']} | {_fmt(c['mean_impact_speed'])} | "
                     f"{_fmt(c['coverage_mean'], 100)} | {_fmt(c['coverage_min'], 100)} | "
                     f"{_fmt(c['intensity_mean'])} | {_fmt(c['residual_stress_mean'])} | "
                     f"{_fmt(c['residual_stress_weakest'])} | {c['problem_segments']} |")
    if n_fail:
        lines += ["", "## Failed tasks", ""]
        for t, r in zip(tasks, records):
            if r["status"] == "failed":
                lines.append(f"- `{t.id}` (section {t.section}, regime {t.regime}): "
                             f"{r['error']} (tasks/{t.id}/error.txt)")
    lines += ["", "## Tasks", "",
              "| task | section | regime | status | wall, s | worker | device |",
              "| --- " * 7 + "|"]
    for t, r in zip(tasks, records):
        dev = "-" if r.get("device_index") is None else r["device_index"]
        page = "error.txt" if r["status"] == "failed" else "summary.md"
        lines.append(f"| [{t.id}](tasks/{t.id}/{page}) | {t.section} | {t.regime} | "
                     f"{r['status']} | {float(r.get('wall_time', 0.0)):.1f} | "
                     f"{r.get('worker', '-')} | {dev} |")
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    lines += ["", "## Plots", ""] + [f"- [{Path(p).name}]({Path(p).name})" for p in plots] + [""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# command line

def _devices_arg(text):
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"--devices {text!r}: give GPU indices separated by commas, e.g. "
                        "0,1,2") from None


def _run(args):
    study = load_study(args.study)
    out = args.out or Path("runs") / Path(str(args.study)).stem
    summary = run_study(study, out, scheduler=args.scheduler, workers=args.workers,
                        devices=None if args.devices is None else _devices_arg(args.devices),
                        platform=args.platform, precision=args.precision, engine=args.engine,
                        progress=args.progress, batch_sections=args.batch_sections or None)
    if args.progress == "bar":
        print(f"study: {summary.study_h5}\nsummary and plots: {summary.summary}")
        for r in summary.failed:
            print(f"failed: {r['id']}: {r['error']}")
    elif args.progress == "quiet":
        print(json.dumps({"study_h5": str(summary.study_h5), "tasks": len(summary.records),
                          "failed": [r["id"] for r in summary.failed]}))
    return 1 if summary.failed else 0


def register(subparsers):
    """Add the ``study`` subcommand."""
    p = subparsers.add_parser("study", help="run a study: sections x regimes on dask, merged",
                              description=__doc__.splitlines()[0])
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
    p.add_argument("--progress", default="bar", choices=PROGRESS_MODES,
                   help="progress bar over the tasks (default), quiet, or JSON lines")
    p.set_defaults(func=_run)
