"""The study-file schema: every key of a study file, its type, default, unit and meaning.

:data:`STUDY_SCHEMA` is checked by :func:`vibro_openmm.schema.check` when a study file is read
(:func:`vibro_openmm.study.parsing.parse_study`) and rendered by :func:`study_reference` into the
generated part of ``docs/study.md``. :data:`TRAJECTORIES` are the trajectory shapes a regime may
name. Units: mm, ms, Hz.
"""

import math

from ..schema import REQUIRED, Key, Table, reference_markdown


#: Trajectory shapes of a regime: (x, y) amplitude factors and phases (degrees) of the harmonic.
TRAJECTORIES = {
    "circular": ((1.0, 1.0), (90.0, 0.0)),
    "elliptic": ((1.0, None), (90.0, 0.0)),       # y factor: regimes.ellipse_ratio
    "linear_x": ((1.0, 0.0), (0.0, 0.0)),
    "linear_y": ((0.0, 1.0), (0.0, 0.0)),
    "diagonal": ((math.sqrt(0.5), math.sqrt(0.5)), (0.0, 0.0)),
}


def _numbers(positive=True):
    def ok(v):
        return len(v) > 0 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                  and math.isfinite(x) and (x > 0 if positive else x >= 0)
                                  for x in v)
    return dict(check=ok, allowed="a non-empty list of finite positive numbers" if positive else
                "a non-empty list of finite numbers >= 0")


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
                     check=lambda v: v > 0, allowed="a finite number > 0"),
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
