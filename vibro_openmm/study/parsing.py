"""Reading a study file: check it against the schema, load its base scene, find its bodies.

:func:`load_study` reads a TOML study file, :func:`parse_study` checks a parsed document
(:data:`~vibro_openmm.study.schema.STUDY_SCHEMA`) and loads the base scene into a :class:`Study`.
The part body (the one the sections replace) and the driven body (the one whose motion the regimes
set) are found here, for the task expansion and the merge. Units: mm.
"""

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..schema import check
from .schema import STUDY_SCHEMA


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
    regimes_only : list of dict, optional
        The values of the regimes to run (:func:`~vibro_openmm.study.restrict_study`); None: every
        regime of the grid.
    """

    data: dict
    base: object
    source: str = "<dict>"
    root: Path = Path(".")
    regimes_only: list | None = None


def parse_study(doc, source="<dict>", root="."):
    """Check a parsed study document and load its base scene; return a :class:`Study`."""
    from ..scene import BUILTIN_SCENES, load_scene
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
    data["execution"]["platform"] = canonical_platform(data["execution"]["platform"],
                                                        "execution.platform")
    study = Study(data, scene, source, root)
    part_index(study)
    driven_index(study)
    return study


def canonical_platform(name, where):
    """The platform's name as OpenMM spells it (None stays None)."""
    if name is None:
        return None
    from ..engine.platforms import PLATFORMS
    canonical = {p.lower(): p for p in PLATFORMS}.get(str(name).lower())
    if canonical is None:
        raise UserError(f"{where} = {name!r}: use one of {', '.join(PLATFORMS)}")
    return canonical


def load_study(path):
    """Read and check a study file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"study file {str(path)!r} not found; give the path of a .toml study file")
    from ..scene import read_toml
    return parse_study(read_toml(path, "study file"), str(path), path.parent)


def _named_body(study, key):
    """Index of the base-scene body that ``study.<key>`` names, or None where it names none."""
    names = [b["name"] for b in study.base.data["bodies"]]
    want = study.data["study"][key]
    if want is None:
        return None
    if want not in names:
        raise UserError(f"study.{key} = {want!r}: the base scene has no such body; use "
                        f"one of {', '.join(names)}")
    return names.index(want)


def part_index(study):
    """Index of the base scene's body that the sections replace: ``study.part_body``, else the
    first body with role "part"."""
    named = _named_body(study, "part_body")
    if named is not None:
        return named
    bodies = study.base.data["bodies"]
    parts = [k for k, b in enumerate(bodies) if b["role"] == "part"]
    if not parts:
        raise UserError("the base scene has no body with role = \"part\"; give one, or name the "
                        "body the sections replace with study.part_body")
    return parts[0]


def driven_index(study):
    """Index of the base scene's body whose motion the regimes set: ``study.driven_body``, else
    the body the part moves with (``same_as``), else the moving body."""
    named = _named_body(study, "driven_body")
    if named is not None:
        return named
    bodies = study.base.data["bodies"]
    names = [b["name"] for b in bodies]
    same = bodies[part_index(study)]["motion"]["same_as"]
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
