"""Scenes: one TOML file (or dict) describing one section run completely.

A scene names the materials, the contact model, the media, the bodies (container, part, fixtures:
contours cut into boundary pseudo-particles, each with a motion law), the integrator, the
environment, the run and its outputs. :func:`load_scene` reads and checks a file (or a built-in scene
by name); :meth:`Scene.build_system` turns it into the :class:`~vibro_openmm.system.DEMSystem` every
engine runs. The full key reference is ``docs/scene.md``, generated from :data:`SCENE_SCHEMA`.

Scene files carry SI or explicit units in their key names (``diameter_mm``, ``frequency_hz``,
``density_kg_m3``); values are converted to mm, ms, g here.
"""

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from . import contact, units
from .errors import UserError, read_user_text
from .guard import OVERLAP_LIMIT
from .motion import Harmonic, MotionLaw, RotationHarmonic
from .schema import REQUIRED, Key, Table, check, reference_markdown
from .technology import convergence
from .technology.models import DEFAULT_CUTTING_FRACTION, DEFAULT_WEAR_COEFFICIENT
from .technology.window import DEFAULT_OBSERVE_PERIODS

INTEGRATORS = ("abm4_pece", "abm4_pec", "verlet")
#: Checks of float keys ("positive" means finite and > 0: the schema refuses inf and nan anyway).
POSITIVE = dict(check=lambda v: math.isfinite(v) and v > 0, allowed="a finite number > 0")
NON_NEGATIVE = dict(check=lambda v: math.isfinite(v) and v >= 0, allowed="a finite number >= 0")
#: Fastest impact speed a scene may calibrate at, m/s (far above any vibratory machine's; beyond it
#: the contact laws' scales overflow).
MAX_SPEED_M_S = 1000.0
FRACTION = dict(check=lambda v: 0 < v <= 1, allowed="a number in (0, 1]")

MATERIAL_KEYS = {
    "youngs_modulus_mpa": Key("float", REQUIRED, "Young's modulus E, MPa",
                              check=lambda v: 0 < v <= 1e7,
                              allowed="a modulus in (0, 1e7] MPa (diamond: 1.2e6)"),
    "poisson_ratio": Key("float", REQUIRED, "Poisson's ratio nu", check=lambda v: -1 < v < 0.5,
                         allowed="a number in (-1, 0.5)"),
    "density_kg_m3": Key("float", REQUIRED, "density, kg/m^3", check=lambda v: 0 < v <= 1e5,
                         allowed="a density in (0, 1e5] kg/m^3 (osmium: 22,590)"),
    "yield_stress_mpa": Key("float", 0.0, "yield stress, MPa (technology models)", **NON_NEGATIVE),
    "hardness_mpa": Key("float", 0.0, "hardness as a pressure, MPa (technology models)",
                        **NON_NEGATIVE),
}

PAIR_KEYS = {
    "materials": Key("list", REQUIRED, "the two material names of the pair",
                     check=lambda v: len(v) == 2 and all(isinstance(x, str) for x in v),
                     allowed="two material names"),
    "restitution": Key("float", REQUIRED, "restitution coefficient at the reference speed", **FRACTION),
    "friction": Key("float", REQUIRED, "Coulomb friction coefficient", **NON_NEGATIVE),
    "rolling_friction": Key("float", 0.0, "rolling resistance coefficient", **NON_NEGATIVE),
}

HARMONIC_KEYS = {
    "frequency_hz": Key("float", REQUIRED, "frequency, Hz", **POSITIVE),
    "amplitude_mm": Key("list", REQUIRED, "amplitudes (x, y), mm", length=2),
    "phase_deg": Key("list", [0.0, 0.0], "phases (x, y), degrees; circular motion: [90, 0]",
                     length=2),
}
ROTATION_KEYS = {
    "frequency_hz": Key("float", REQUIRED, "frequency, Hz", **POSITIVE),
    "amplitude_deg": Key("float", REQUIRED, "rotation amplitude, degrees"),
    "phase_deg": Key("float", 0.0, "phase, degrees"),
}
MOTION_KEYS = {
    "centre_mm": Key("list", [0.0, 0.0], "centre of rotation (x, y) in the body frame, mm", length=2),
    "same_as": Key("str", None, "name of another body whose motion this body shares (a part "
                                "clamped in the container)"),
    "harmonics": Table(HARMONIC_KEYS, "translation harmonics d(t) = (ax sin(w t + px), "
                                      "ay sin(w t + py)), summed", array=True),
    "rotation": Table(ROTATION_KEYS, "rotation harmonics theta(t), summed", array=True),
    "ramp_ms": Key("float", 0.0, "ramp, ms: every harmonic's amplitude (translation and rotation) "
                                 "rises from 0 to full over it as s(t) = 10 tau^3 - 15 tau^4 + "
                                 "6 tau^5, tau = t / ramp_ms (velocity and acceleration "
                                 "continuous, the body starts at rest); 0: full amplitude from "
                                 "t = 0, the velocity jumping at the start (docs/model.md "
                                 "section 2b; e.g. 2 periods, 66.7 ms at 30 Hz)",
                   check=lambda v: math.isfinite(v) and v >= 0, allowed="a finite number >= 0"),
}
WALL_KEYS = {
    "start_mm": Key("list", REQUIRED, "start point (x, y), mm", length=2),
    "end_mm": Key("list", REQUIRED, "end point (x, y), mm; the free side (where the media are) is "
                                    "on the left of start -> end", length=2),
}
BODY_KEYS = {
    "name": Key("str", REQUIRED, "unique body name"),
    "material": Key("str", REQUIRED, "material name (built-in or from [materials])"),
    "role": Key("str", "container", "container, part or fixture; technology results are reported "
                                    "for parts", choices=("container", "part", "fixture")),
    "shape": Key("table", None, "a built-in contour: {type = NAME, parameters...}; see "
                                "docs/geometry.md"),
    "walls": Table(WALL_KEYS, "explicit straight wall segments (validation cases)", array=True),
    "position_mm": Key("list", [0.0, 0.0], "where the body frame's origin is placed in the "
                                           "scene, mm", length=2),
    "angle_deg": Key("float", 0.0, "rotation of the body frame in the scene, degrees"),
    "segment_length_mm": Key("float", None, "boundary segment length, mm (default: the media "
                                            "diameter)", **POSITIVE),
    "motion": Table(MOTION_KEYS, "the body's motion law (docs/design.md section 5); none: at rest"),
    "section_origin_mm": Key("list", None, "the part's section plane (role = \"part\", a shape "
                             "other than an STL cut, which has its own): the point of the part's "
                             "3-D frame where the body frame's origin lies, mm (default [0, 0, 0]; "
                             "no section_* key: the plane z = 0); results.h5 records the plane "
                             "for the 3-D maps (docs/technology.md 5)", length=3),
    "section_normal": Key("list", None, "normal of the part's section plane (part frame; "
                          "default [0, 0, 1])", length=3),
    "section_u_axis": Key("list", None, "direction (part frame) of the body frame's x axis in "
                          "the section plane (default: the global axis least aligned with the "
                          "normal); the y axis is normal x u", length=3),
}
#: Body keys of the part's section plane (as the STL shape's and the study's origin_mm, normal,
#: u_axis).
SECTION_PLANE_KEYS = ("section_origin_mm", "section_normal", "section_u_axis")
PARTICLE_KEYS = {
    "x_mm": Key("float", REQUIRED, "centre x, mm"),
    "y_mm": Key("float", REQUIRED, "centre y, mm"),
    "diameter_mm": Key("float", None, "diameter, mm (default: media.diameter_mm)", **POSITIVE),
    "vx_m_s": Key("float", 0.0, "velocity x, m/s"),
    "vy_m_s": Key("float", 0.0, "velocity y, m/s"),
    "omega_rad_s": Key("float", 0.0, "angular velocity, rad/s"),
}

SCENE_SCHEMA = {
    "scene": Table({
        "name": Key("str", "unnamed", "scene name (used in outputs)"),
        "description": Key("str", "", "free text"),
    }, "identification"),
    "materials": Table(MATERIAL_KEYS, "user materials; built-in names ("
                       + ", ".join(contact.MATERIALS) + ") may be used without a table",
                       named=True),
    "contact": Table({
        "normal": Key("str", "hertz_kuwabara_kono", "normal law (docs/model.md 3)",
                      choices=contact.NORMAL_LAWS),
        "tangential": Key("str", "coulomb", "tangential law (docs/model.md 4)",
                          choices=contact.TANGENTIAL_LAWS),
        "rolling": Key("str", "none", "rolling resistance (docs/model.md 5)",
                       choices=contact.ROLLING_LAWS),
        "restitution": Key("float", 0.8, "restitution of pairs not listed in [[contact.pairs]]",
                           **FRACTION),
        "friction": Key("float", 0.3, "friction coefficient of pairs not listed", **NON_NEGATIVE),
        "rolling_friction": Key("float", 0.0, "rolling resistance of pairs not listed",
                                **NON_NEGATIVE),
        "reference_speed_m_s": Key("float", None, "impact speed at which restitution is "
                                   "calibrated and contact times estimated, m/s (default: the "
                                   "largest body peak speed times 2, at least 0.5)",
                                   check=lambda v: 0 < v <= MAX_SPEED_M_S,
                                   allowed=f"a speed in (0, {MAX_SPEED_M_S:g}] m/s"),
        "linear_contact_time_ms": Key("float", None, "contact time of the linear law, ms "
                                      "(default: the Hertz contact time)", **POSITIVE),
        "friction_regularisation_per_ms": Key("float", None, "gamma_t of regularised Coulomb "
                                              "friction, 1/ms (default 10 / t_c)", **POSITIVE),
        "stiffness_scale": Key("float", 1.0, "factor on the Young's moduli (linear: on k_n) of "
                               "the dynamics, restitution kept: the time step grows by "
                               "scale^(-2/5); each impact's peak force, duration and overlap are "
                               "reported as the real moduli give them; a dense bed's impact "
                               "statistics still change with it, by 10% in rate at 0.3 "
                               "(docs/model.md section 8; 1: real moduli)", **FRACTION),
        "pairs": Table(PAIR_KEYS, "properties of particular material pairs", array=True),
    }, "the contact model"),
    "media": Table({
        "material": Key("str", "steel", "media material"),
        "diameter_mm": Key("float", 3.0, "media diameter, mm", **POSITIVE),
        "diameter_spread": Key("float", 0.0, "relative half-width of a uniform diameter "
                               "distribution (0: one size)", check=lambda v: 0 <= v < 0.5,
                               allowed="a number in [0, 0.5)"),
        "count": Key("int", 0, "number of media particles to place (0: only explicit particles)",
                     check=lambda v: v >= 0, allowed="an integer >= 0"),
        "fill_height_mm": Key("float", None, "place media instead of a count up to this y "
                              "coordinate (scene frame, mm): the tops of the placed media reach "
                              "it at most, before settling; the bed's top, not a height above "
                              "the container's bottom", **POSITIVE),
        "seed": Key("int", 1, "random seed of the placement"),
        "particles": Table(PARTICLE_KEYS, "explicit particles", array=True),
    }, "the working medium"),
    "bodies": Table(BODY_KEYS, "container, part and fixtures", array=True),
    "integrator": Table({
        "scheme": Key("str", "abm4_pece", "time integration scheme (abm4_pec, one force "
                      "evaluation a step, over-counts wall events 2-3x on dense beds: a run with "
                      "it prints a warning)", choices=INTEGRATORS),
        "time_step_ms": Key("float", None, "time step, ms (default: time_step_fraction of the "
                            "shortest contact time)", **POSITIVE),
        "time_step_fraction": Key("float", contact.DEFAULT_DT_FRACTION, "default time step as a "
                                  "fraction of the shortest contact time", **FRACTION),
    }, "time integration"),
    "environment": Table({
        "gravity_m_s2": Key("list", [0.0, -units.STANDARD_GRAVITY * 1e3], "gravity (x, y), m/s^2",
                            length=2),
        "drag_linear_per_s": Key("float", 0.0, "linear drag of the fluid on media velocity, 1/s",
                                 **NON_NEGATIVE),
        "drag_angular_per_s": Key("float", 0.0, "linear drag on media spin, 1/s", **NON_NEGATIVE),
    }, "body forces"),
    "technology": Table({
        "processing_time_min": Key("float", 30.0, "processing time the technology results are "
                                   "extrapolated to, minutes", **POSITIVE),
        "initial_ra_um": Key("float", 3.2, "roughness Ra of the part before processing, um",
                             **NON_NEGATIVE),
        "section_thickness_mm": Key("float", None, "width of the surface strip a section "
                                    "represents, mm (default: one media diameter)", **POSITIVE),
        "dynamic_hardness_mpa": Key("float", None, "dynamic hardness of the part, MPa (default: "
                                    "its hardness)", **POSITIVE),
        "flow_pressure_mpa": Key("float", None, "Finnie's flow pressure of the part, MPa "
                                 "(default: its hardness)", **POSITIVE),
        "wear_coefficient": Key("float", DEFAULT_WEAR_COEFFICIENT, "Archard/Rabinowicz wear "
                                "coefficient k (V = k F_n s / H; default: steel on aluminium, "
                                "average lubrication, Rabinowicz 1981)", **NON_NEGATIVE),
        "cutting_fraction": Key("float", DEFAULT_CUTTING_FRACTION, "Finnie's fraction of impacts "
                                "that cut (default 0: balls plough, they do not cut; give it for "
                                "media that stand for angular abrasive)",
                                check=lambda v: 0 <= v <= 1, allowed="a number in [0, 1]"),
        "target_coverage": Key("float", None, "problem area below this coverage at the "
                               "processing time (fraction)", **FRACTION),
        "target_intensity_w_mm2": Key("float", None, "problem area below this impact energy "
                                      "flux, W/mm^2", **POSITIVE),
        "target_residual_stress_mpa": Key("float", None, "problem area where the compressive "
                                          "surface residual stress is below this magnitude, MPa "
                                          "(the peak below the surface is reported apart)",
                                          **POSITIVE),
        "min_impact_speed_m_s": Key("float", None, "contacts approaching slower than this are "
                                    "not impacts (no dent statistics), m/s (default: the speed "
                                    "below which a Hertz impact of the media leaves the part "
                                    "elastic, Johnson 1985 section 11.4; 0: every contact; a run "
                                    "warns where it exceeds the container's peak speed)",
                                    **NON_NEGATIVE),
        "observe_from_ms": Key("float", None, "start of the statistics and fields after the "
                               "start of the vibration run, ms (default: observe_from_periods' "
                               "default; give one of observe_from_ms and observe_from_periods; "
                               "at or past the run's end: an error; docs/technology.md 7)",
                               **NON_NEGATIVE),
        "observe_from_periods": Key("float", None, "start of the statistics and fields after the "
                                    "start of the vibration run, vibration periods (1 / the "
                                    "lowest harmonic frequency of the container's motion law; "
                                    "the container: the first body with role = \"container\"; "
                                    "where it is at rest, of any body's; "
                                    "default " + f"{DEFAULT_OBSERVE_PERIODS:g}" + ", the whole "
                                    "run with a warning where that starts at or past the run's "
                                    "end; docs/technology.md 7)", **NON_NEGATIVE),
        "fields_frame": Key("str", "container", "frame of the media fields: the container's "
                            "(positions in its body frame, velocities relative to its rigid-body "
                            "motion) or the fixed lab frame", choices=("container", "lab")),
        "min_impacts": Key("int", 30, "a segment's problem is confirmed from this many impacts; "
                           "below it the report lists it as unconfirmed (run longer)",
                           check=lambda v: v >= 1, allowed="an integer >= 1"),
        "bin_length_mm": Key("float", None, "length of the arc-length bins the results and the "
                             "report's problem areas are given in, mm; a bin is a run of whole "
                             "segments, one set per contour (default: the mean media diameter; "
                             "between the shortest segment and the shortest contour)", **POSITIVE),
    }, "technology models and problem-area targets (docs/technology.md)"),
    "output": Table({
        "trajectory_interval_steps": Key("int", 0, "write media and boundary positions every K "
                                         "steps to trajectory.h5 (0: no trajectory)",
                                         check=lambda v: v >= 0, allowed="an integer >= 0"),
        "vtk_interval_steps": Key("int", 0, "write a ParaView frame every K steps during the "
                                  "run to vtk/section.pvd and vtk/section_NNNNNN.vtu, readable "
                                  "while the run goes on (0: none; docs/results.md)",
                                  check=lambda v: v >= 0, allowed="an integer >= 0"),
        "event_log": Key("bool", False, "keep every contact event in the results file"),
        "field_interval_ms": Key("float", 1.0, "sampling interval of the coarse-grained media "
                                 "fields, ms", **POSITIVE),
        "field_grid_mm": Key("float", None, "grid spacing of the media fields, mm (default: two "
                             "media diameters)", **POSITIVE),
        "checkpoint_minutes": Key("float", 5.0, "wall-clock interval between checkpoints, "
                                  "minutes", **POSITIVE),
    }, "what the run writes"),
    "run": Table({
        "duration_ms": Key("float", 100.0, "simulated time of the vibration run, ms (with "
                           "until_converged and no max_duration_ms: the longest)", **POSITIVE),
        "until_converged": Key("bool", False, "after the observation window opens, run in blocks "
                               "until the relative 95% half-widths of convergence_quantities at "
                               "convergence_level are all below convergence_target, checked at "
                               "whole vibration periods from the window start, or until "
                               "max_duration_ms (also: vibro-openmm run --until-converged; "
                               "docs/technology.md 8)"),
        "convergence_target": Key("float", convergence.DEFAULT_TARGET, "with until_converged: "
                                  "the largest relative 95% half-width (<q>_hw / <q>) allowed, "
                                  "a fraction (0.05: 5%)",
                                  check=lambda v: 0 < v < 1,
                                  allowed="a number in (0, 1), the relative half-width as a "
                                          "fraction, e.g. 0.05 for 5%"),
        "convergence_quantities": Key("list", list(convergence.DEFAULT_QUANTITIES),
                                      "with until_converged: the estimates of the bins "
                                      "(docs/technology.md 2.2) that must converge",
                                      check=lambda v: len(v) > 0 and all(
                                          isinstance(q, str) and q in convergence.QUANTITIES
                                          for q in v) and len(set(v)) == len(v),
                                      allowed="a non-empty list of distinct names from "
                                              + ", ".join(f'"{q}"' for q in
                                                          convergence.QUANTITIES)),
        "convergence_level": Key("str", convergence.DEFAULT_LEVEL, "with until_converged: what "
                                 "must converge: \"bins\", every bin of the part bodies (role = "
                                 "\"part\"; every body where none has it) with an impact in the "
                                 "complete periods, and each part body; \"part\", each part body "
                                 "only", choices=convergence.LEVELS),
        "max_duration_ms": Key("float", None, "with until_converged: the longest simulated time "
                               "of the vibration run, ms (default: duration_ms; --duration, "
                               "where given, sets it)", **POSITIVE),
        "overlap_limit": Key("float", OVERLAP_LIMIT, "largest overlap the guard allows, as a "
                             "fraction of the smaller radius of a contact's pair: settling, "
                             "stiffening and the vibration run stop at the first step whose force "
                             "evaluations press deeper, whatever the output intervals (the "
                             "contact laws assume small overlaps: steel balls at 1 m/s overlap "
                             "about 0.002, a soft test material about 0.06); the OpenMM engine "
                             "lowers it to the scene's design depth (docs/engine.md, guards)",
                             check=lambda v: 0 < v <= 0.5, allowed="a number in (0, 0.5]"),
        "settle": Key("bool", True, "let placed media settle under gravity with the bodies at "
                      "rest before the vibration starts, until they are at rest "
                      "(vibro_openmm.loading.settle), then stiffened to the real moduli in "
                      "stages and started at rest (vibro_openmm.job.stiffen); explicit particles "
                      "never settle"),
        "settle_softening": Key("float", 1e-3, "factor on the real effective Young's moduli "
                                "while settling, or contact.stiffness_scale where that is smaller "
                                "(a standard DEM device: 1e-3 makes the contact time and "
                                "the time step 16 times longer; the packing of stiff balls under "
                                "gravity does not depend on it; 1: no softening); raised where the "
                                "bed's weight would press soft media deeper than 1% of R "
                                "(vibro_openmm.job.settle_softening)", **FRACTION),
        "settle_max_ms": Key("float", None, "longest settling time, ms (default: 30 free-fall "
                             "times over the bed height)", **POSITIVE),
    }, "what to run"),
}


@dataclass
class Scene:
    """A checked scene: the validated document (defaults filled in) and where it came from."""

    data: dict
    source: str = "<dict>"

    # ---------------------------------------------------------------- materials and contact
    def material_names(self):
        """Material names in type-index order: the media first, then bodies in order."""
        names = [self.data["media"]["material"]]
        for body in self.data["bodies"]:
            if body["material"] not in names:
                names.append(body["material"])
        return names

    def material(self, name):
        """The :class:`~vibro_openmm.contact.Material` called ``name``."""
        user = self.data["materials"]
        if name in user:
            m = user[name]
            return contact.Material(name, m["youngs_modulus_mpa"], m["poisson_ratio"],
                                    m["density_kg_m3"] * units.KG_PER_M3, m["yield_stress_mpa"],
                                    m["hardness_mpa"])
        if name in contact.MATERIALS:
            return contact.MATERIALS[name]
        known = sorted(set(user) | set(contact.MATERIALS))
        raise UserError(f"material {name!r} is not defined: define [materials.{name}] or use one "
                        f"of {', '.join(known)}")

    def contact_model(self):
        """The :class:`~vibro_openmm.contact.ContactModel` of the scene."""
        c = self.data["contact"]
        return contact.ContactModel(c["normal"], c["tangential"], c["rolling"])

    def pair_properties(self, a, b):
        """:class:`~vibro_openmm.contact.PairProperties` of materials ``a`` and ``b``."""
        c = self.data["contact"]
        for p in c["pairs"]:
            if sorted(p["materials"]) == sorted([a, b]):
                return contact.PairProperties(p["restitution"], p["friction"],
                                              p["rolling_friction"])
        return contact.PairProperties(c["restitution"], c["friction"], c["rolling_friction"])

    def motion_laws(self):
        """Motion law of each body, in body order (``same_as`` resolved)."""
        bodies = self.data["bodies"]
        names = [b["name"] for b in bodies]
        laws = []
        for b in bodies:
            m = b["motion"]
            if m["same_as"] is not None:
                if m["same_as"] not in names or m["same_as"] == b["name"]:
                    raise UserError(f"bodies[{b['name']}].motion.same_as = {m['same_as']!r}: name "
                                    f"another body, one of {', '.join(names)}")
                m = bodies[names.index(m["same_as"])]["motion"]
            laws.append(MotionLaw(
                centre=tuple(m["centre_mm"]),
                translation=tuple(Harmonic(h["frequency_hz"] * units.HZ, tuple(h["amplitude_mm"]),
                                           tuple(math.radians(p) for p in h["phase_deg"]))
                                  for h in m["harmonics"]),
                rotation=tuple(RotationHarmonic(r["frequency_hz"] * units.HZ,
                                                math.radians(r["amplitude_deg"]),
                                                math.radians(r["phase_deg"]))
                               for r in m["rotation"]),
                ramp=m["ramp_ms"]))
        return laws

    def reference_speed(self):
        """Calibration speed, m/s: given, else max(0.5, 2 x the largest body peak speed)."""
        given = self.data["contact"]["reference_speed_m_s"]
        if given is not None:
            return given
        peaks = [law.peak_speed() for law in self.motion_laws()]
        speed = max([0.5] + [2.0 * p for p in peaks])
        if not speed <= MAX_SPEED_M_S:
            raise UserError(f"the bodies' motion reaches {max(peaks):.4g} m/s (2 x that is the "
                            "default contact.reference_speed_m_s, at most "
                            f"{MAX_SPEED_M_S:g} m/s); give motion amplitudes in mm and "
                            "frequencies in Hz")
        return speed

    def to_toml(self):
        """The checked scene as TOML text (defaults included), for results files."""
        return dump_toml(self.data)


def _validate_cross_references(scene):
    data = scene.data
    names = [b["name"] for b in data["bodies"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise UserError(f"bodies: the name {dupes[0]!r} is used twice; give each body its own name")
    for name in scene.material_names():
        scene.material(name)
    from .section import check_shape
    for i, b in enumerate(data["bodies"]):
        if b["shape"] is None and not b["walls"]:
            raise UserError(f"bodies[{i}] ({b['name']}): give a shape = {{type = ...}} or "
                            f"[[bodies.walls]]")
        if b["shape"] is not None:
            check_shape(b["shape"], f"bodies[{i}] ({b['name']})")
    _validate_section_plane(data["bodies"])
    tech = data["technology"]
    if tech["observe_from_ms"] is not None and tech["observe_from_periods"] is not None:
        raise UserError(f"technology.observe_from_ms = {tech['observe_from_ms']!r} and "
                        f"technology.observe_from_periods = {tech['observe_from_periods']!r}: "
                        "both give the start of the observation window; give only one")
    for p in data["contact"]["pairs"]:
        for m in p["materials"]:
            scene.material(m)
    media = data["media"]
    if media["count"] and media["fill_height_mm"] is not None:
        raise UserError(f"media.count = {media['count']} and media.fill_height_mm = "
                        f"{media['fill_height_mm']!r}: both say how many media to place; give "
                        "only one")
    if not data["bodies"] and not data["media"]["particles"]:
        raise UserError("the scene has neither bodies nor particles: add [[bodies]] or "
                        "[[media.particles]]")


def _validate_section_plane(bodies):
    """The section_* keys: on the part body only (the one
    :func:`~vibro_openmm.technology.sections.part_body` picks), not with an STL shape, a plane
    they span."""
    def planar(b):
        return (b["shape"] or {}).get("type") == "stl" or \
            any(b[k] is not None for k in SECTION_PLANE_KEYS)
    part = ([i for i, b in enumerate(bodies) if b["role"] == "part"]
            or [i for i, b in enumerate(bodies) if planar(b)] or [None])[0]
    for i, b in enumerate(bodies):
        given = [k for k in SECTION_PLANE_KEYS if b[k] is not None]
        if not given:
            continue
        where = f"bodies[{i}] ({b['name']}).{given[0]}"
        if i != part:
            raise UserError(f"{where}: only the part body (the first with role = \"part\", else "
                            "the first with an STL shape or section_* keys; here "
                            f"{bodies[part]['name']!r}) has a section plane; give this body "
                            f"role = \"part\" instead, or remove {', '.join(given)}")
        if (b["shape"] or {}).get("type") == "stl":
            raise UserError(f"{where}: the shape is an STL cut, which lies in its own cutting "
                            "plane (shape.origin_mm, shape.normal, shape.u_axis); remove "
                            f"{', '.join(given)}")
        normal = b["section_normal"] or [0.0, 0.0, 1.0]
        n2 = sum(x * x for x in normal)
        if not n2 > 0:
            raise UserError(f"bodies[{i}] ({b['name']}).section_normal = {normal}: give a "
                            "non-zero 3-vector")
        u = b["section_u_axis"]
        if u is not None:
            along = sum(a * c for a, c in zip(u, normal)) / n2
            rest = [a - along * c for a, c in zip(u, normal)]
            if not math.sqrt(sum(x * x for x in rest)) > 1e-9 * math.sqrt(sum(x * x for x in u)):
                raise UserError(f"bodies[{i}] ({b['name']}).section_u_axis = {u}: is zero or "
                                f"lies along section_normal = {normal}; give a direction in the section "
                                "plane")


def parse_scene(doc, source="<dict>"):
    """Check a parsed TOML document and return a :class:`Scene`."""
    scene = Scene(check(SCENE_SCHEMA, doc), source)
    _validate_cross_references(scene)
    return scene


BUILTIN_SCENES = ("demo",)


def read_toml(path, what="scene file"):
    """The parsed TOML document of a user's file; any unreadable, non-UTF-8, invalid or absurdly
    nested file is a :class:`UserError` naming it."""
    text = read_user_text(path, what, "save it as a UTF-8 TOML file", "give a readable .toml file")
    return parse_toml(text, str(path))


def parse_toml(text, source):
    """``tomllib.loads`` with its failures (invalid TOML, nesting too deep) as a UserError."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"{source}: not valid TOML: {err}") from None
    except RecursionError:
        raise UserError(f"{source}: arrays or tables nested too deeply to read; a scene needs "
                        "only a few levels") from None


def load_scene(path_or_name):
    """Read a scene file, or a built-in scene by name (``demo``: the rib in a trough).

    The relative ``file`` of a body's shape (points, stl) is taken from the scene file's folder
    (and kept as that absolute path in the scene's data)."""
    if str(path_or_name) in BUILTIN_SCENES:
        text = resources.files("vibro_openmm").joinpath(f"scenes/{path_or_name}.toml").read_text()
        source = f"built-in scene {path_or_name!r}"
        return parse_scene(parse_toml(text, source), source)
    path = Path(path_or_name)
    if not path.is_file():
        raise UserError(f"scene file {str(path)!r} not found; give a path to a .toml file or "
                        f"one of the built-in scenes: {', '.join(BUILTIN_SCENES)}")
    scene = parse_scene(read_toml(path), str(path))
    from .section import resolve_shape_files
    resolve_shape_files(scene.data["bodies"], path.parent)
    return scene


def scene_reference():
    """The scene key reference (Markdown), as kept in ``docs/scene.md``: the schema's keys, then
    the keys of each ``bodies.shape`` type (``vibro_openmm.section``)."""
    from .section import FILE_SHAPE_KEYS, SHAPES, builtin_parameters
    lines = ["## `bodies.shape` types", "",
             "`shape = {type = NAME, ...}`; the built-in shapes' parameters are mm (`_mm`) or "
             "degrees (`_deg`), their defaults those of docs/geometry.md.", "",
             "| type | keys |", "| --- | --- |"]
    for kind in SHAPES:
        keys = [k for k, (name, sort, _) in builtin_parameters(kind).items()
                if k.endswith(("_mm", "_deg")) or sort != "float"]
        lines.append(f"| `{kind}` | " + ", ".join(f"`{k}`" for k in keys) + " |")
    for kind, keys in FILE_SHAPE_KEYS.items():
        lines.append(f"| `{kind}` | " + "; ".join(
            f"`{k}` ({'required' if required else 'optional'}): {what}"
            for k, (_, required, what) in keys.items()) + " |")
    return reference_markdown(SCENE_SCHEMA, "Scene file reference") + "\n" + \
        "\n".join(lines) + "\n"


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    return repr(float(v)) if isinstance(v, float) else str(v)


def dump_toml(data, prefix=""):
    """A scene document (nested dicts and lists of tables) as TOML text; None values are left out.

    Parameters
    ----------
    data : dict
        A table of the document (``Scene.data``, or a raw document for :func:`parse_scene`).
    prefix : str
        Dotted name of the table ``data`` is (its sub-tables' headers); "" at the top.
    """
    lines, tables = [], []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict) and k != "shape":
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, list):
            for item in v:
                out += f"\n[[{name}]]\n" + dump_toml(item, name)
        else:
            out += f"\n[{name}]\n" + dump_toml(v, name)
    return out
