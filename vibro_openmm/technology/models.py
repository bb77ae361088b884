"""Technology models: dents, coverage, roughness, residual stress, hardened depth, metal removal.

Each model, its formula, source and material inputs are in docs/technology.md. Inputs per segment
come from :class:`vibro_openmm.technology.stats.SegmentStatistics` (its streamed sums and
histogram percentiles). Processing times longer than the simulated time are reached by
extrapolation with constant rates.

Units: mm, ms, g, N, mJ, MPa; Ra in mm (reports show micrometres).
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..errors import UserError

#: Ra of a surface covered by shallow spherical dents of depth h: Ra = RA_PER_DEPTH * h.
#: For the parabolic cap profile y = h (1 - u^2), |u| <= 1: mean 2h/3, Ra = 4 / (9 sqrt 3) h.
RA_PER_DEPTH = 4.0 / (9.0 * np.sqrt(3.0))

#: Peak-to-valley height over Ra of the idealised initial profile, a triangular wave: Rt = 4 Ra.
PEAK_TO_VALLEY_PER_RA = 4.0

#: Default Archard/Rabinowicz wear coefficient k (dimensionless, V = k F_n s / H) of a hard steel
#: ball sliding on an aluminium alloy in a wet vibratory bath: Rabinowicz, J. Lubr. Technol. 103
#: (1981) 188, Table 1, partly compatible metal pairs (Fe-Al) under average lubrication (2e-6; for
#: these pairs the table spans about 1e-7, excellent lubrication, to 1e-4, clean). See
#: docs/technology.md 4.6.
DEFAULT_WEAR_COEFFICIENT = 2e-6

#: Default Finnie cutting fraction c of ball media: 0. Finnie's ideal cutting is a model of angular
#: particles; smooth spheres do not cut, they remove material only once repeated impacts have
#: strained the surface to a critical plastic strain (Hutchings, Wear 70 (1981) 269). Give c for
#: media that stand for angular abrasive (docs/technology.md 4.6).
DEFAULT_CUTTING_FRACTION = 0.0

#: Finnie's psi, ratio of the contact length to the depth of cut (Finnie 1960: about 2).
FINNIE_PSI = 2.0


def dent_depth(energy, ball_radius, dynamic_hardness):
    """Depth of the plastic dent of a ball impact (Tabor's dynamic hardness).

    The dent volume pi R h^2 (shallow spherical cap) times the dynamic hardness H_d equals the
    plastic work W: h = sqrt(W / (pi R H_d)).

    Parameters
    ----------
    energy : array_like
        Plastic work W, mJ.
    ball_radius : array_like
        R, mm.
    dynamic_hardness : float
        H_d, MPa.

    Returns
    -------
    ndarray
        h, mm.
    """
    return np.sqrt(np.asarray(energy, dtype=float) / (np.pi * ball_radius * dynamic_hardness))


def dent_diameter(depth, ball_radius):
    """Chordal diameter d = 2 sqrt(2 R h) of a shallow dent of depth h (mm) by a ball of radius R."""
    return 2.0 * np.sqrt(2.0 * ball_radius * np.asarray(depth, dtype=float))


def avrami_coverage(dent_area_flux, time):
    """Coverage of randomly placed dents, C = 1 - exp(-J t) (Avrami 1939; Kirk & Abyaneh 1995).

    Parameters
    ----------
    dent_area_flux : array_like
        J: dent area created per unit surface area per unit time, 1/ms.
    time : array_like
        Processing time, ms.
    """
    return -np.expm1(-np.asarray(dent_area_flux, dtype=float) * time)


def time_to_coverage(dent_area_flux, coverage):
    """Processing time to reach ``coverage`` (0 < C < 1): t = -ln(1 - C) / J, ms (inf where J = 0)."""
    if not 0.0 < coverage < 1.0:
        raise UserError(f"technology.target_coverage = {coverage!r}: give a fraction between 0 and 1 "
                        "(full coverage is conventionally 0.98)")
    j = np.asarray(dent_area_flux, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(j > 0, -np.log1p(-coverage) / j, np.inf)


def flattening_depth(initial_ra, depth):
    """Depth by which a dent flattens the peaks of the initial profile, mm.

    The initial surface is idealised as a triangular (feed-mark) profile of peak-to-valley height
    Rt = 4 Ra_0 (the Ra of a triangular wave is Rt / 4); the fraction of its area above the level
    Rt - u is u / Rt. A ball of radius R pressed into the peaks by d flattens them by d - r^2/(2R)
    at the radius r, displacing pi R d^3 / (3 Rt); equal to Tabor's dent volume pi R h^2 of the
    same plastic work on a flat surface (section 4.1) this gives

        d = (3 Rt h^2)^(1/3),

    independent of R and larger than h on a rough surface (d > h while h < 3 Rt).

    Parameters
    ----------
    initial_ra : array_like
        Ra_0, mm.
    depth : array_like
        Dent depth h on a flat surface, mm.
    """
    rt = PEAK_TO_VALLEY_PER_RA * np.asarray(initial_ra, dtype=float)
    return np.cbrt(3.0 * rt * np.asarray(depth, dtype=float) ** 2)


def truncated_ra(initial_ra, flattened):
    """Ra of the triangular initial profile (Rt = 4 Ra_0) with its peaks flattened by d (all mm).

    Heights uniform on [0, Rt], cut at the level Rt - d; with x = min(d / Rt, 1):

        Ra / Rt = (1 - x^2)^2 / 8 + (1 - x)^4 / 8 + x (1 - x)^2 / 2,

    Ra_0 at d = 0 and 0 at d >= Rt; the first-order terms cancel, so a slight flattening leaves the
    Ra nearly unchanged.
    """
    rt = PEAK_TO_VALLEY_PER_RA * np.asarray(initial_ra, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.clip(np.where(rt > 0, np.asarray(flattened, dtype=float) / rt, 1.0), 0.0, 1.0)
    return rt * ((1 - x * x) ** 2 / 8 + (1 - x) ** 4 / 8 + x * (1 - x) ** 2 / 2)


def roughness(initial_ra, dent_depth_mean, coverage):
    """Ra after processing (all mm).

    The uncovered fraction 1 - C keeps its initial Ra_0; the covered fraction C has the larger of
    the dents' own Ra (RA_PER_DEPTH h) and the Ra of the initial profile with its peaks flattened
    by the dents (:func:`truncated_ra` of :func:`flattening_depth`): a dent much shallower than
    the initial profile flattens its peaks but does not replace it.

        Ra = (1 - C) Ra_0 + C max(RA_PER_DEPTH h, truncated_ra(Ra_0, (3 Rt h^2)^(1/3))).
    """
    h = np.asarray(dent_depth_mean, dtype=float)
    flattened = truncated_ra(initial_ra, flattening_depth(initial_ra, h))
    covered = np.maximum(RA_PER_DEPTH * h, flattened)
    return (1.0 - coverage) * initial_ra + coverage * covered


def hertz_contact(force, ball_radius, e_star):
    """Hertz contact radius a (mm) and peak pressure p0 (MPa) of a ball on a flat at force F (N).

    a = (3 F R / (4 E*))^(1/3), p0 = 3 F / (2 pi a^2) (Johnson 1985, section 4.2).
    """
    force = np.asarray(force, dtype=float)
    a = np.cbrt(3.0 * force * ball_radius / (4.0 * e_star))
    with np.errstate(invalid="ignore", divide="ignore"):
        p0 = np.where(a > 0, 1.5 * force / (np.pi * a * a), 0.0)
    return a, p0


def axis_stresses(zeta, poisson_ratio):
    """Hertz stresses on the axis below a spherical contact, divided by p0 (Johnson 1985, section 3.4).

    Parameters
    ----------
    zeta : array_like
        Depth over contact radius, z / a >= 0.
    poisson_ratio : float

    Returns
    -------
    sigma_r, sigma_z : ndarray
        Radial (= hoop) and axial stress over p0 (compressive negative).
    """
    z = np.asarray(zeta, dtype=float)
    with np.errstate(divide="ignore"):
        atan = np.where(z > 0, np.arctan(1.0 / np.where(z > 0, z, 1.0)), np.pi / 2)
    sigma_z = -1.0 / (1.0 + z * z)
    sigma_r = -(1.0 + poisson_ratio) * (1.0 - z * atan) + 0.5 / (1.0 + z * z)
    return sigma_r, sigma_z


def residual_stress_profile(zeta, p0, yield_stress, poisson_ratio):
    """In-plane residual stress (MPa, compressive negative) below one impact at depths z/a = zeta.

    Elastic-perfectly plastic target after the approach of Li, Mei & Duo (1991): where the loading
    von Mises stress on the axis, |sigma_r - sigma_z|, exceeds the yield stress Y, the excess is
    taken up as plastic strain (Hencky, equivalent plastic strain = excess / 3G); the plastically
    stretched layer, held laterally by the elastic substrate on unloading, carries the equibiaxial
    stress -(1 + nu) / (3 (1 - nu)) (excess), bounded by Y.
    """
    sr, sz = axis_stresses(zeta, poisson_ratio)
    excess = np.maximum(np.abs(sr - sz) * np.asarray(p0, dtype=float)[..., None] - yield_stress, 0.0)
    return -np.minimum((1.0 + poisson_ratio) / (3.0 * (1.0 - poisson_ratio)) * excess, yield_stress)


def von_mises_peak(poisson_ratio):
    """Depth and value of the largest loading von Mises stress on the axis of a Hertz contact.

    The maximum over zeta = z/a >= 0 of |sigma_r - sigma_z| / p0 (:func:`axis_stresses`): a grid
    scan on [0, 3] refined by a bounded scalar minimisation to 1e-12 in zeta. For nu = 0.3 it is
    0.62 at zeta = 0.48 (Johnson 1985, section 3.4 and 6.2); it does not depend on p0.

    Parameters
    ----------
    poisson_ratio : float

    Returns
    -------
    zeta, value : float
        z/a of the maximum and the maximum of |sigma_r - sigma_z| / p0.
    """
    def neg(z):
        sr, sz = axis_stresses(z, poisson_ratio)
        return -float(np.abs(sr - sz))

    grid = np.linspace(0.0, 3.0, 301)
    sr, sz = axis_stresses(grid, poisson_ratio)
    k = int(np.argmax(np.abs(sr - sz)))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    best = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return float(best.x), -float(best.fun)


def plastic_depth(p0, yield_stress, poisson_ratio):
    """Depth of the plastic zone below a Hertz contact, over the contact radius (z_p / a).

    The deepest z where |sigma_r - sigma_z| (p0 times :func:`axis_stresses`) equals the yield
    stress; 0 where the contact stays elastic (p0 below about 1.6 Y for nu = 0.3, Johnson 1985).
    """
    p0 = np.atleast_1d(np.asarray(p0, dtype=float))
    out = np.zeros_like(p0)

    def excess(z, p):
        sr, sz = axis_stresses(z, poisson_ratio)
        return abs(sr - sz) * p - yield_stress

    z_peak, _ = von_mises_peak(poisson_ratio)
    for k, p in enumerate(p0):
        if not np.isfinite(p) or excess(z_peak, p) <= 0:
            continue
        hi = 2.0 * z_peak + 1.0
        while excess(hi, p) > 0:
            hi *= 2.0
        out[k] = brentq(excess, z_peak, hi, args=(p,), xtol=1e-12)
    return out


def peak_residual_stress(p0, yield_stress, poisson_ratio):
    """Most compressive residual stress below one impact and its depth over the contact radius.

    The minimum over the plastic layer 0 <= z <= z_p of :func:`residual_stress_profile`. The
    profile falls with the loading excess |sigma_r - sigma_z| p0 - Y, whose largest value on the
    axis is at the depth of :func:`von_mises_peak` for every p0 (z = 0.48 a, 0.62 p0 for
    nu = 0.3), below the surface: there lies the peak. Where the bound Y is reached the profile
    is -Y over a range of depths that contains that point, and the depth reported is still the
    von Mises maximum's. An elastic contact (no plastic layer) gives 0 MPa at depth 0.

    Parameters
    ----------
    p0 : array_like
        Hertz peak pressure, MPa.
    yield_stress : float
        Y of the part, MPa.
    poisson_ratio : float
        nu of the part.

    Returns
    -------
    stress : ndarray
        MPa, compressive negative (0 where the contact stays elastic).
    zeta : ndarray
        Depth of the peak over the contact radius, z / a (0 where elastic).
    """
    p0 = np.atleast_1d(np.asarray(p0, dtype=float))
    z_peak, vm_peak = von_mises_peak(poisson_ratio)
    plastic = np.isfinite(p0) & (vm_peak * np.nan_to_num(p0) > yield_stress)
    stress = np.where(plastic, residual_stress_profile(np.array([z_peak]), np.nan_to_num(p0),
                                                       yield_stress, poisson_ratio)[..., 0], 0.0)
    return stress, np.where(plastic, z_peak, 0.0)


def finnie_volume(finnie_moment, flow_pressure, k=2.0, psi=FINNIE_PSI, cutting_fraction=1.0):
    """Volume eroded by impacts, Finnie's ductile cutting model (Finnie, Wear 3 (1960) 87).

    V = c sum(m U^2 f(alpha)) / (p psi K), with the sum over impacts the streamed finnie_moment (mJ)
    and p the target's plastic flow pressure (MPa). Returns mm^3.
    """
    return cutting_fraction * np.asarray(finnie_moment, dtype=float) / (flow_pressure * psi * k)


def archard_volume(slip_work, hardness, wear_coefficient, friction):
    """Volume worn by sliding (Archard 1953; Rabinowicz 1965), mm^3.

    Archard's law V = k F_n s / H with the sliding contact's normal load times sliding distance
    F_n s = W_t / mu (the slip work W_t = mu F_n s of Coulomb sliding): V = k W_t / (mu H).

    Parameters
    ----------
    slip_work : array_like
        W_t, mJ.
    hardness : float
        H of the worn surface, MPa.
    wear_coefficient : float
        Archard's dimensionless k.
    friction : float
        Coulomb friction coefficient mu of the sliding pair; 0 (frictionless: no slip work)
        gives no wear.
    """
    slip_work = np.asarray(slip_work, dtype=float)
    if friction <= 0:
        return np.zeros_like(slip_work)
    return wear_coefficient * slip_work / (friction * hardness)


@dataclass(frozen=True)
class TechnologyInputs:
    """Material and process inputs of the technology models.

    Parameters
    ----------
    part : vibro_openmm.contact.Material
        The part's material: E, nu, yield_stress, hardness used.
    media : vibro_openmm.contact.Material
        The balls' material (E, nu for the Hertz contact).
    media_radius : float
        Ball radius of the representative impact, mm.
    section_thickness : float
        Width of the surface strip one 2-D section represents, mm (default: a ball diameter).
    processing_time : float
        Processing time the outputs are given for, ms (extrapolated from the simulated time).
    initial_ra : float
        Ra of the part before processing, mm.
    dynamic_hardness : float or None
        H_d, MPa; None takes the part's hardness.
    flow_pressure : float or None
        Finnie's p, MPa; None takes the part's hardness.
    wear_coefficient : float
        Archard's dimensionless k (V = k F_n s / H; default :data:`DEFAULT_WEAR_COEFFICIENT`).
    cutting_fraction : float
        Finnie's c, the fraction of impacts that cut ideally (1 is Finnie's upper bound; default
        :data:`DEFAULT_CUTTING_FRACTION` = 0: balls do not cut).
    friction : float
        Coulomb friction coefficient mu of the media on the part (the scene's contact pair):
        Archard's F_n s is the slip work over mu.
    target_coverage, target_intensity, target_residual_stress : float or None
        Problem-area thresholds: coverage at the processing time (fraction), impact energy flux
        per unit area (W/mm^2), compressive surface residual stress magnitude (MPa).
    min_impacts : int
        Impacts on a segment from which a missed target is a confirmed problem area; a segment
        with fewer is an unconfirmed one (its estimates scatter by about 1/sqrt(count)).
    """

    part: object
    media: object
    media_radius: float
    processing_time: float
    initial_ra: float = 0.0
    section_thickness: float | None = None
    dynamic_hardness: float | None = None
    flow_pressure: float | None = None
    wear_coefficient: float = DEFAULT_WEAR_COEFFICIENT
    cutting_fraction: float = DEFAULT_CUTTING_FRACTION
    friction: float = 0.3
    target_coverage: float | None = None
    target_intensity: float | None = None
    target_residual_stress: float | None = None
    min_impacts: int = 30

    def __post_init__(self):
        for name in ("media_radius", "processing_time"):
            if not getattr(self, name) > 0:
                raise UserError(f"technology.{name} = {getattr(self, name)!r}: give a positive value")
        if self.part.hardness <= 0 and (self.dynamic_hardness is None or self.flow_pressure is None):
            raise UserError(f"material {self.part.name}: hardness_mpa = {self.part.hardness}: the "
                            "technology models need the part's hardness; give hardness_mpa in "
                            f"[materials.{self.part.name}] (or technology.dynamic_hardness_mpa "
                            "and technology.flow_pressure_mpa)")
        if not self.friction >= 0:
            raise UserError(f"contact friction = {self.friction!r} between the media and the part: "
                            "give a non-negative Coulomb coefficient")
        if self.part.yield_stress <= 0:
            raise UserError(f"material {self.part.name}: yield_stress_mpa = {self.part.yield_stress}:"
                            " the residual stress model needs the part's yield stress")

    @property
    def thickness(self):
        """Section thickness, mm."""
        return self.section_thickness if self.section_thickness else 2.0 * self.media_radius

    @property
    def hd(self):
        """Dynamic hardness, MPa."""
        return self.dynamic_hardness or self.part.hardness

    @property
    def e_star(self):
        """Effective modulus of ball and part, MPa."""
        return 1.0 / ((1 - self.media.poisson_ratio ** 2) / self.media.youngs_modulus
                      + (1 - self.part.poisson_ratio ** 2) / self.part.youngs_modulus)


#: Keys of a scene's technology table: key -> (TechnologyInputs field, factor to internal units;
#: an int factor marks a count).
SCENE_KEYS = {
    "processing_time_min": ("processing_time", 6.0e4),
    "initial_ra_um": ("initial_ra", 1.0e-3),
    "section_thickness_mm": ("section_thickness", 1.0),
    "dynamic_hardness_mpa": ("dynamic_hardness", 1.0),
    "flow_pressure_mpa": ("flow_pressure", 1.0),
    "wear_coefficient": ("wear_coefficient", 1.0),
    "cutting_fraction": ("cutting_fraction", 1.0),
    "target_coverage": ("target_coverage", 1.0),
    "target_intensity_w_mm2": ("target_intensity", 1.0),
    "target_residual_stress_mpa": ("target_residual_stress", 1.0),
    "min_impacts": ("min_impacts", 1),
}


def _internal(value, factor):
    """A technology-table value in internal units (None stays None; counts stay int)."""
    if value is None:
        return None
    return int(value) if isinstance(factor, int) else float(value) * factor


def inputs_from_table(table, part, media, media_radius, friction=0.3):
    """:class:`TechnologyInputs` from a scene's technology table (keys with units in their names).

    Parameters
    ----------
    table : mapping
        Keys of :data:`SCENE_KEYS` (processing_time_min is required); e.g.
        ``{"processing_time_min": 30, "initial_ra_um": 3.2, "target_coverage": 0.98}``.
    part, media : vibro_openmm.contact.Material
    media_radius : float
        mm.
    friction : float
        Coulomb friction coefficient of the media on the part (the scene's contact pair).
    """
    unknown = sorted(set(table) - set(SCENE_KEYS))
    if unknown:
        raise UserError(f"technology.{unknown[0]} = {table[unknown[0]]!r} is not a known key; use "
                        f"one of {', '.join(SCENE_KEYS)}")
    if "processing_time_min" not in table:
        raise UserError("technology.processing_time_min is missing: give the processing time the "
                        "technology results are wanted for, in minutes")
    kwargs = {SCENE_KEYS[k][0]: _internal(v, SCENE_KEYS[k][1]) for k, v in table.items()}
    return TechnologyInputs(part=part, media=media, media_radius=media_radius, friction=friction,
                            **kwargs)


#: Units of the technology columns.
TECHNOLOGY_UNITS = {
    "dent_depth": "mm", "dent_diameter": "mm", "dent_area_flux": "1/ms", "coverage": "",
    "time_to_coverage": "ms", "ra": "mm", "contact_radius": "mm", "p0": "MPa",
    "residual_stress": "MPa", "peak_residual_stress": "MPa", "peak_residual_stress_depth": "mm",
    "hardened_depth": "mm", "intensity": "W/mm^2",
    "erosion_rate": "mm/ms", "abrasion_rate": "mm/ms", "removal_depth": "mm",
    "problem": "",
}


def evaluate(table, duration, inputs, full_coverage=0.98):
    """Technology parameters per row of a statistics table (segments or bodies).

    Parameters
    ----------
    table : dict of ndarray
        From ``SegmentStatistics.segment_table()`` (or ``body_table()``).
    duration : float
        Simulated observation time the sums cover, ms.
    inputs : TechnologyInputs
    full_coverage : float
        Coverage whose processing time is reported as time_to_coverage.

    Returns
    -------
    dict of ndarray
        Columns of :data:`TECHNOLOGY_UNITS`; rates are per ms of processing, and coverage, ra,
        removal_depth are extrapolated to ``inputs.processing_time`` with constant rates.
    """
    hd, b, t_p = inputs.hd, inputs.thickness, inputs.processing_time
    n = table["count"]
    area = table["length"] * b
    with np.errstate(invalid="ignore", divide="ignore"):
        depth = np.where(n > 0, table["sum_dent_depth_moment"] / (n * np.sqrt(np.pi * hd)), 0.0)
        diameter = np.where(n > 0, 2 * np.sqrt(2) * (np.pi * hd) ** -0.25
                            * table["sum_dent_diameter_moment"] / n, 0.0)
    flux = 2.0 * np.sqrt(np.pi / hd) * table["sum_dent_area_moment"] / (duration * area)
    cov = avrami_coverage(flux, t_p)
    force = np.nan_to_num(table["p90_f_max"], nan=0.0)
    a, p0 = hertz_contact(force, inputs.media_radius, inputs.e_star)
    nu, y = inputs.part.poisson_ratio, inputs.part.yield_stress
    sigma = residual_stress_profile(np.zeros(1), p0, y, nu)[..., 0]
    peak, peak_zeta = peak_residual_stress(p0, y, nu)
    hardened = plastic_depth(p0, y, nu) * a
    fp = inputs.flow_pressure or inputs.part.hardness
    erosion = finnie_volume(table["sum_finnie_moment"], fp,
                            cutting_fraction=inputs.cutting_fraction) / (duration * area)
    abrasion = archard_volume(table["slip_work"], inputs.part.hardness,
                              inputs.wear_coefficient, inputs.friction) / (duration * area)
    out = {
        "dent_depth": depth, "dent_diameter": diameter, "dent_area_flux": flux, "coverage": cov,
        "time_to_coverage": time_to_coverage(flux, full_coverage),
        "ra": roughness(inputs.initial_ra, depth, cov),
        "contact_radius": a, "p0": p0, "residual_stress": sigma,
        "peak_residual_stress": peak, "peak_residual_stress_depth": peak_zeta * a,
        "hardened_depth": hardened,
        "intensity": table["energy_flux"] / b,
        "erosion_rate": erosion, "abrasion_rate": abrasion,
        "removal_depth": (erosion + abrasion) * t_p,
    }
    out["problem"] = problem_flags(out, inputs)
    return out


def problem_flags(tech, inputs):
    """Bit flags of rows that miss a target: 1 coverage, 2 intensity, 4 residual stress."""
    flags = np.zeros(len(tech["coverage"]), dtype=np.int64)
    if inputs.target_coverage is not None:
        flags |= np.where(tech["coverage"] < inputs.target_coverage, 1, 0)
    if inputs.target_intensity is not None:
        flags |= np.where(tech["intensity"] < inputs.target_intensity, 2, 0)
    if inputs.target_residual_stress is not None:
        flags |= np.where(-tech["residual_stress"] < inputs.target_residual_stress, 4, 0)
    return flags


#: Names of the problem flags' bits.
PROBLEM_BITS = {1: "coverage", 2: "intensity", 4: "residual stress"}
