"""DEMSystem -> openmm.System: particles, the elastic CustomNonbondedForce, the plugin force.

The builder includes only what a scene needs and says why (:attr:`BuiltSystem.reasons`):

* a frictionless, elastic scene of media alone (normal law ``hertz`` or an undamped ``linear``, no
  tangential or rolling law, no boundary pseudo-particles) needs only the elastic normal term of
  media pairs: a CustomNonbondedForce (CutoffNonPeriodic, interaction group media x media, per
  particle radius and type, E* or k_n per type pair from a Discrete2DFunction);
* normal damping, friction, rolling resistance or boundary pseudo-particles (contour geometry and
  contact events) need the plugin's DEMContactForce (:mod:`vibro_openmm.plugin`), by default in
  fused mode (it computes the elastic term too: one pair pass instead of two); with
  ``fused=False`` the CustomNonbondedForce keeps the elastic media term and the plugin adds the rest;
* media spins are integrated only when torques can arise (friction, rolling resistance) or a
  medium spins at the start.

Gravity and drag are applied by the integrator (:mod:`.integrators`). Every particle gets its mass
from the DEMSystem (boundary pseudo-particles their nominal mass; the integrator's masks keep them
kinematic and the contact laws treat them as infinitely heavy). Units: mm, ms, g; MPa, N/mm.
"""

from dataclasses import dataclass, field

import numpy as np
import openmm

from ..errors import UserError

#: Elastic energy of a media pair per normal law (r: centre distance, mm; energy mJ).
ELASTIC_ENERGY = {
    "hertz": "0.4*k1*dp^2.5; k1 = (4/3)*estar(type1, type2)*sqrt(radius1*radius2/(radius1+radius2))",
    "linear": "0.5*kn(type1, type2)*dp^2",
}


@dataclass
class BuiltSystem:
    """An OpenMM System of a DEMSystem and the choices made for it.

    Attributes
    ----------
    system : openmm.System
    contact_force : DEMContactForce or None
        The plugin force, where the scene needs it.
    elastic_force : openmm.CustomNonbondedForce or None
    rotation : bool
        Whether media spins are integrated.
    reasons : list of str
        One line per choice: what was included or left out, and why.
    max_overlap : float or None
        Deepest overlap the scene is designed for, mm (:func:`design_overlap`): the overlap
        guard's limit.
    """

    system: openmm.System
    contact_force: object = None
    elastic_force: object = None
    rotation: bool = True
    reasons: list = field(default_factory=list)
    max_overlap: float | None = None


def plugin_needs(dem):
    """Reasons why a DEMSystem needs the plugin force (empty: stock OpenMM suffices)."""
    model = dem.table.model
    needs = []
    if dem.n_boundary:
        needs.append(f"{dem.n_boundary} boundary pseudo-particles (contour geometry, contact events)")
    if model.normal == "linear" and np.any(dem.table.damping != 0):
        needs.append("normal damping of the linear law")
    elif model.normal not in ("hertz", "linear"):
        needs.append(f"normal damping ({model.normal})")
    if model.tangential != "none":
        needs.append(f"tangential friction ({model.tangential})")
    if model.rolling != "none":
        needs.append(f"rolling resistance ({model.rolling})")
    return needs


#: Force group of the elastic CustomNonbondedForce (the plugin force stays in group 0).
ELASTIC_FORCE_GROUP = 1


def elastic_force(dem):
    """CustomNonbondedForce of the elastic normal term of media-media pairs.

    Hertz family: energy 2/5 k1 delta^(5/2), k1 = 4/3 E* sqrt(R*); linear: 1/2 k_n delta^2;
    delta = R_i + R_j - r clamped at 0. Cutoff 2 R_max of the media.
    """
    table, model = dem.table, dem.table.model
    law = "hertz" if model.is_hertz else "linear"
    # the per-particle flag "medium" (1 media, 0 boundary) keeps boundary pairs out; an interaction
    # group would do the same but costs O(N^2) on the CPU platform (625 ms against 9 ms at 10^4)
    force = openmm.CustomNonbondedForce(f"medium1*medium2*{ELASTIC_ENERGY[law]}; "
                                        "dp = max(0, radius1+radius2-r)")
    force.addPerParticleParameter("radius")
    force.addPerParticleParameter("type")
    force.addPerParticleParameter("medium")
    n_types = table.n_types
    values = table.e_star if law == "hertz" else table.k_n
    name = "estar" if law == "hertz" else "kn"
    force.addTabulatedFunction(name, openmm.Discrete2DFunction(
        n_types, n_types, [float(values[a, b]) for b in range(n_types) for a in range(n_types)]))
    for r, t, b in zip(dem.radius, dem.type, dem.is_boundary):
        force.addParticle([float(r), float(t), 0.0 if b else 1.0])
    media = [int(k) for k in np.flatnonzero(~dem.is_boundary)]
    force.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    force.setCutoffDistance(2.0 * float(dem.radius[media].max()))
    force.setUseSwitchingFunction(False)
    force.setUseLongRangeCorrection(False)
    # its own group, so that its cost and energy can be read apart from the plugin's
    force.setForceGroup(ELASTIC_FORCE_GROUP)
    return force


#: The runner stops a run whose overlaps go this many times deeper than a head-on Hertz impact at
#: the design speed.
OVERLAP_SAFETY = 4.0
#: Bounds of that depth as fractions of the largest media radius.
OVERLAP_BOUNDS = (0.01, 0.25)


def design_speed(dem):
    """Impact speed the overlap guard is sized for, m/s: the largest of 0.25 m/s, 2.5 x the
    fastest body's peak speed (balls thrown by the container hit at up to about twice it) and
    1.5 x the fastest medium at the start; where no body moves (settling, a bed poured into a
    still container) also the free-fall speed sqrt(2 g h) over the height h of the media along
    gravity (g in mm/ms^2, h in mm), at which the top ball can land."""
    media = ~dem.is_boundary
    start = float(np.linalg.norm(dem.velocities[media], axis=1).max()) if media.any() else 0.0
    peak = max([m.peak_speed() for m in dem.motions] + [0.0])
    fall = 0.0
    g = float(np.linalg.norm(dem.gravity))
    if peak == 0.0 and g > 0.0 and media.sum() > 1:
        height = dem.positions[media] @ (np.asarray(dem.gravity, float) / g)
        fall = float(np.sqrt(2.0 * g * (height.max() - height.min())))
    return max(0.25, 2.5 * peak, 1.5 * start, fall)


def design_overlap(dem):
    """Deepest overlap a run of the scene may reach, mm (the overlap guard's limit).

    OVERLAP_SAFETY times the largest overlap of a head-on impact of a medium at
    :func:`design_speed` on any material of the scene (Hertz: (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)
    with m* = m, R* = R, a wall; linear: v sqrt(m / k_n)), within OVERLAP_BOUNDS of R_max.
    """
    from ..contact import hertz_max_overlap
    media = ~dem.is_boundary
    r_max = float(dem.radius[media].max())
    m = float(dem.mass[media].max())
    types = np.unique(dem.type)
    v = design_speed(dem)
    mt = int(np.bincount(dem.type[media]).argmax())
    table = dem.table
    if table.model.is_hertz:
        depth = max(hertz_max_overlap(m, r_max, table.e_star[mt, t], v) for t in types)
    else:
        depth = max(v * np.sqrt(m / table.k_n[mt, t]) for t in types if table.k_n[mt, t] > 0)
    lo, hi = OVERLAP_BOUNDS
    return float(np.clip(OVERLAP_SAFETY * depth, lo * r_max, hi * r_max))


def _plugin():
    try:
        from .. import plugin
    except ImportError as error:
        return None, str(error)
    return plugin, None


def build_system(dem, fused=None, double_elastic=False):
    """Build the OpenMM System of a DEMSystem.

    Parameters
    ----------
    dem : DEMSystem
    fused : bool, optional
        Where the plugin force is needed: compute the elastic media term in it (True, the default)
        or in a CustomNonbondedForce (False). Ignored without the plugin force.
    double_elastic : bool
        Use the plugin force (fused) for the elastic term even where stock OpenMM would do, when the
        plugin loads: the CPU platform computes a CustomNonbondedForce in single precision, which
        floors the error of an impact near 1e-5 (the plugin's CPU kernel is double).

    Returns
    -------
    BuiltSystem

    Raises
    ------
    UserError
        When the scene needs the plugin force and the plugin is not built, or has no media.
    """
    if dem.n_media == 0:
        raise UserError("system: n_media = 0; add media particles to the scene")
    system = openmm.System()
    for m in dem.mass:
        if not (np.isfinite(m) and m > 0):
            raise UserError(f"particle mass = {m!r} g: every particle, boundary pseudo-particles "
                            "included, needs a finite positive (nominal) mass")
        system.addParticle(float(m))
    built = BuiltSystem(system)
    needs = plugin_needs(dem)
    model = dem.table.model
    media_omega = dem.omega[~dem.is_boundary]
    torques = model.tangential != "none" or model.rolling != "none"
    built.rotation = bool(torques or np.any(media_omega != 0))
    built.reasons.append("media rotation integrated: " + (
        "friction or rolling resistance give torques" if torques else
        "media spin at the start" if built.rotation else "off (no torques and no initial spin)"))
    if not needs and double_elastic and _plugin()[0] is not None:
        needs = ["the elastic term in double precision (the CPU platform's CustomNonbondedForce "
                 "is single precision)"]
        fused = True
    if not needs:
        built.elastic_force = elastic_force(dem)
        system.addForce(built.elastic_force)
        built.reasons.append("CustomNonbondedForce for the elastic normal term of media pairs: a "
                             "frictionless, elastic scene without boundaries needs nothing else")
        built.reasons.append("no plugin force: no damping, friction, rolling or boundaries")
        return built
    plugin, why = _plugin()
    if plugin is None:
        raise UserError(f"the scene needs the DEMContactForce plugin for {'; '.join(needs)}, but it "
                        f"cannot be loaded ({why}); build and install it with `pip install .`")
    fused = True if fused is None else bool(fused)
    built.max_overlap = design_overlap(dem)
    built.contact_force = plugin.build_contact_force(dem, include_elastic=fused)
    system.addForce(built.contact_force)
    built.reasons.append("plugin DEMContactForce for " + "; ".join(needs))
    if fused:
        built.reasons.append("fused mode: the plugin force computes the elastic media term too")
    else:
        built.elastic_force = elastic_force(dem)
        system.addForce(built.elastic_force)
        built.reasons.append("split mode: CustomNonbondedForce for the elastic media term, the "
                             "plugin force for the rest")
    return built
