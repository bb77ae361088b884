"""Expanding a study into its tasks: one full scene per section x regime, with a stable id.

:func:`expand_study` merges the study's overrides into the base scene, puts each section's part
contour and each regime's motion, fill height and duration into it, checks the result as a scene
and names the :class:`Task` by a hash of its scene text (stable from one run of the study to the
next). Units: mm, ms, Hz.
"""

import copy
import dataclasses
import hashlib
import itertools
import re
import tomllib
from pathlib import Path


from ..errors import UserError
from .parsing import driven_index, part_index
from .schema import TRAJECTORIES


#: Regime axes in grid order, with the unit shown in regime labels.
REGIME_AXES = (("frequency_hz", "hz"), ("amplitude_mm", "mm"), ("trajectory", ""),
               ("fill_height_mm", "mm-fill"), ("duration_ms", "ms"))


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


def study_regimes(study):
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
    if getattr(study, "regimes_only", None) is not None:
        out = [(label, values) for label, values in out if values in study.regimes_only]
    return out


def restrict_study(study, duration_ms=None, sections=None, regimes=None):
    """Shorten a study from the command line (``vibro-openmm study --duration --sections
    --regimes``), in place; return it.

    Parameters
    ----------
    study : Study
    duration_ms : float, optional
        The simulated vibration time of every task (replaces ``regimes.duration_ms``).
    sections : list of str, optional
        Names of the sections to run (a subset of ``[[sections]]``, in the study's order).
    regimes : list of str, optional
        Labels of the regimes to run, as the study labels them (``40hz_2mm_circular_50ms``) or
        without their duration (``40hz_2mm_circular``: every duration of the file, or the one of
        ``duration_ms``).
    """
    if sections:
        names = [s["name"] for s in study.data["sections"]] or ["base"]
        unknown = [n for n in sections if n not in names]
        if unknown:
            raise UserError(f"--sections: {unknown[0]!r} is not a section of the study; use "
                            f"some of {', '.join(names)}")
        if study.data["sections"]:
            study.data["sections"] = [s for s in study.data["sections"] if s["name"] in sections]
    if duration_ms is not None and not duration_ms > 0:
        raise UserError(f"--duration {duration_ms!r} ms: give a positive duration, e.g. 50ms")
    if regimes:
        def strip(values):
            return {k: v for k, v in values.items() if k != "duration_ms"}
        full = study_regimes(dataclasses.replace(study, regimes_only=None))
        reg = dict(study.data["regimes"], duration_ms=None)
        short = study_regimes(dataclasses.replace(study, regimes_only=None,
                                             data={**study.data, "regimes": reg}))
        labels = [label for label, _ in full] + [label for label, _ in short
                                                 if label not in dict(full)]
        unknown = [r for r in regimes if r not in labels]
        if unknown:
            raise UserError(f"--regimes: {unknown[0]!r} is not a regime of the study; use some "
                            f"of {', '.join(labels)}")
        picked = [strip(v) for label, v in full + short if label in regimes]
        if duration_ms is None:
            study.regimes_only = [v for _, v in full if strip(v) in picked]
        else:
            study.regimes_only = [{**v, "duration_ms": float(duration_ms)}
                                  for k, v in enumerate(picked) if v not in picked[:k]]
    if duration_ms is not None:
        study.data["regimes"]["duration_ms"] = [float(duration_ms)]
    return study


def _apply_regime(doc, study, values):
    bodies = doc["bodies"]
    k = driven_index(study)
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


def _set_section_plane(body, section):
    """Give the part body its section's plane: an STL cut lies in the plane of its shape
    (origin_mm, normal, u_axis); any other shape gets the section's origin_mm, normal and u_axis
    as its ``section_*`` keys (:func:`~vibro_openmm.technology.sections.section_plane`, the plane
    ``run_job`` writes into results.h5)."""
    from ..scene import SECTION_PLANE_KEYS
    for key in SECTION_PLANE_KEYS:
        body.pop(key, None)
    if (body.get("shape") or {}).get("type") == "stl":
        return
    body["section_origin_mm"] = [float(x) for x in section["origin_mm"]]
    body["section_normal"] = [float(x) for x in section["normal"]]
    if section["u_axis"] is not None:
        body["section_u_axis"] = [float(x) for x in section["u_axis"]]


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


def slug(text):
    """``text`` as a file-name part: runs of other characters than letters, digits and ``_.-``
    become ``-`` ("x" where nothing is left)."""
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
    from ..scene import parse_scene
    from ..technology.sections import section_plane
    base = tomllib.loads(study.base.to_toml())
    if study.data["overrides"] is not None:
        base = _merge(base, study.data["overrides"], "overrides")
    k_part = part_index(study)
    sections = study.data["sections"] or [{"name": "base", "origin_mm": [0.0, 0.0, 0.0],
                                          "normal": [0.0, 0.0, 1.0], "u_axis": None,
                                          "shape": None}]
    tasks = []
    for section in sections:
        for label, values in study_regimes(study):
            doc = copy.deepcopy(base)
            if study.data["sections"]:
                doc["bodies"][k_part]["shape"] = _section_shape(study, section)
                _set_section_plane(doc["bodies"][k_part], section)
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
            tasks.append(Task(f"{slug(section['name'])}.{slug(label)}.{digest}",
                              section["name"], label, text, section_plane(scene, k_part),
                              values))
    return tasks
