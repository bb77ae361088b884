"""Verification cases: the engine against analytic results (``vibro-openmm validate``).

Each case builds small :class:`~vibro_openmm.system.DEMSystem` objects directly, runs them with an
engine and returns :class:`Check` records (measured, expected, error, tolerance, pass). The expected
values are closed-form results written here independently of :mod:`vibro_openmm.contact`, except
where a calibration is the thing under test (the restitution a law was calibrated to).

Cases (with their tolerances):

* ``hertz_impact``: elastic Hertz binary impact at the default time step; contact duration
  2.868 (m*^2/(R* E*^2 v))^(1/5) and largest overlap (15 m* v^2/(16 E* sqrt(R*)))^(2/5), 0.5%.
* ``restitution``: Kuwabara-Kono gives its calibrated e at v_ref (1%) and a lower e at 4 v_ref;
  Tsuji gives the same e from 0.1 to 5 m/s (1%); the clamped linear spring-dashpot gives its analytic
  e and overlap duration (0.5%; at dt = t_c/200, as its force jumps at contact onset).
* ``oblique_impact``: a sphere on a flat wall with Coulomb friction at several impact angles; rebound
  tangential and angular velocity against the rigid-body impulse solution (2%).
* ``energy``: elastic frictionless beds of 500 spheres in closed boxes of wall pseudo-particles;
  relative energy error after 10,000 steps at dt = t_c/50 below 1e-3 for ABM4 PECE and Verlet, and an
  RMS over eight independent beds at least four times smaller with dt/2 over the same time.
* ``vibrating_plate``: a ball on a plate vibrating below the lift-off acceleration stays in contact
  and moves with it; above, it takes off when the plate's downward acceleration reaches g.
* ``impact_speed``: 200 balls falling onto flat walls at 0.05-1 m/s, contact onsets spread over a
  step; the impact speed v_n that each contact event records against the free-flight speed: the
  mean within 1% (the accuracy target for the impact-speed mean) and every impact within 1%, at the default time step.
* ``convergence``: exit-velocity error of an elastic impact against dt for every integrator, with
  the measured order (at least 2: the Hertz force's delta^(3/2) onset caps every scheme near 2.5),
  fitted only on the points above the rounding floor of the engine's force precision
  (:func:`fit_order`, :func:`exit_velocity_floor`); with fewer than three such points (forces in
  single precision: OpenMM's mixed and single on CUDA and OpenCL) the check is flagged, neither
  passed nor failed.

Units: mm, ms, g; m/s; N; mJ.
"""

import functools
import json
import sys
from dataclasses import asdict, dataclass

import numpy as np

from .contact import (DEFAULT_DT_FRACTION, MATERIALS, ContactModel, PairProperties,
                      build_pair_table, default_time_step, sphere_mass)
from .errors import UserError
from .geometry.arcs import arc_contact, arc_lines, arc_radius
from .motion import Harmonic, MotionLaw
from .serial import INTEGRATORS, SerialEngine
from .serial.forces import ForceField
from .system import DEMSystem

STEEL = MATERIALS["steel"]
#: Radius of the steel balls of every case, mm (3 mm balls).
BALL_RADIUS = 1.5
#: Flat walls: one straight arc, its half-length in ball radii.
FLAT_WALL_HALF_LENGTH = 10.0



def _openmm_engine(system, integrator, dt, platform=None, precision=None, allow_unstable=False,
                   integrator_impl="native"):
    try:
        from .engine.runner import OpenMMEngine
    except ImportError as error:
        raise UserError(f"--engine = 'openmm' is not available here ({error}); install the package "
                        f"with its compiled plugin (pip install .) or use --engine serial") from error
    return OpenMMEngine(system, integrator, dt, platform=platform, precision=precision,
                        allow_unstable=allow_unstable, integrator_impl=integrator_impl)


#: Engines a case can run on: name -> factory(system, integrator, dt) of an object with the
#: SerialEngine interface (docs/interfaces.md).
ENGINES = {"serial": SerialEngine, "openmm": _openmm_engine}


@dataclass
class Check:
    """One compared quantity.

    ``relation`` is ``"rel"`` (pass when |measured - expected| / |expected| <= tolerance),
    ``"<="`` or ``">="`` (pass when measured is below / above expected; tolerance unused).
    A non-empty ``flag`` says why the quantity could not be measured (``measured`` is NaN): the
    check is flagged, neither passed nor failed.
    """

    case: str
    quantity: str
    measured: float
    expected: float
    relation: str = "rel"
    tolerance: float = 0.0
    unit: str = ""
    flag: str = ""

    @property
    def error(self):
        """Relative error for ``rel`` checks, else None (also when flagged)."""
        if self.relation != "rel" or self.flag:
            return None
        return abs(self.measured - self.expected) / abs(self.expected)

    @property
    def passed(self):
        """Whether the check holds; None when it is flagged."""
        if self.flag:
            return None
        if self.relation == "rel":
            return bool(self.error <= self.tolerance)
        if self.relation == "<=":
            return bool(self.measured <= self.expected)
        return bool(self.measured >= self.expected)

    def as_dict(self):
        """JSON-ready record, with ``error`` and ``passed`` (null when flagged, as is a NaN
        ``measured``)."""
        out = asdict(self)
        out.update(error=self.error, passed=self.passed)
        if not np.isfinite(out["measured"]):
            out["measured"] = None
        return out


# ------------------------------------------------------------------------------------------------
# building systems


def make_system(positions, velocities, radius, *, omega=None, walls=None, motions=(MotionLaw(),),
                properties=PairProperties(1.0, 0.0), model=ContactModel("hertz", "none"),
                speed_ref=0.5, gravity=(0.0, 0.0), material=STEEL, linear_contact_time=None):
    """A DEMSystem of steel-like media (type 0) and wall pseudo-particles (type 1).

    Parameters
    ----------
    positions, velocities : array_like (N, 2)
        Media centres (mm) and velocities (m/s).
    radius : float or array_like (N,)
        Media radii, mm.
    omega : array_like (N,), optional
        Media angular velocities, rad/ms.
    walls : dict, optional
        Boundary pseudo-particles: ``points`` (M, 2) contour points P_j, ``normals`` (M, 2) unit
        normals into the free space, ``half_length`` (a_j, mm, scalar or (M,)), ``curvature``
        (kappa_j, 1/mm, scalar or (M,), default 0: flat), ``body`` (scalar or (M,), default 0): arcs
        of their own circles (:func:`~vibro_openmm.geometry.arcs.arc_lines`); see docs/model.md 2a.
    motions : sequence of MotionLaw
        Motion law per body id.
    properties : PairProperties
        For every type pair.
    model : ContactModel
    speed_ref : float
        Reference impact speed of the calibration and of the contact times, m/s.
    gravity : (float, float)
        mm/ms^2.
    material : Material
        Of media and walls.
    linear_contact_time : float, optional
        Contact time of the linear law, ms.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(positions)
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
    walls = walls or {"points": np.zeros((0, 2)), "normals": np.zeros((0, 2)), "half_length": 1.0}
    points = np.asarray(walls["points"], dtype=float).reshape(-1, 2)
    m_w = len(points)
    half = np.broadcast_to(np.asarray(walls["half_length"], dtype=float), (m_w,))
    kappa = np.broadcast_to(np.asarray(walls.get("curvature", 0.0), dtype=float), (m_w,))
    start, end = arc_lines(kappa, half)
    body = np.broadcast_to(np.asarray(walls.get("body", 0), dtype=np.int64), (m_w,))
    mass = sphere_mass(radius, material.density)
    r_ref, m_ref = float(np.mean(radius)), float(np.mean(mass))
    r_star = np.array([[r_ref / 2, float(arc_radius(r_ref, np.mean(kappa))) if m_w else r_ref],
                       [np.nan, np.nan]])
    r_star[1, 0] = r_star[0, 1]
    m_star = np.array([[m_ref / 2, m_ref], [m_ref, np.nan]])
    table = build_pair_table([material, material], lambda i, j: properties, model, m_star, r_star,
                             speed_ref, linear_contact_time=linear_contact_time)
    zeros = np.zeros((n + m_w, 2))
    body_frame, normal_body = zeros.copy(), zeros.copy()
    body_frame[n:] = points
    normal_body[n:] = np.asarray(walls["normals"], dtype=float).reshape(-1, 2)
    om = np.zeros(n + m_w)
    if omega is not None:
        om[:n] = omega
    vel = zeros.copy()
    vel[:n] = np.asarray(velocities, dtype=float).reshape(-1, 2)
    pos = zeros.copy()
    pos[:n] = positions
    system = DEMSystem(
        positions=pos, velocities=vel, omega=om, radius=np.concatenate([radius, np.zeros(m_w)]),
        mass=np.concatenate([mass, np.full(m_w, m_ref)]),
        type=np.concatenate([np.zeros(n, int), np.ones(m_w, int)]),
        is_boundary=np.concatenate([np.zeros(n, bool), np.ones(m_w, bool)]),
        body=np.concatenate([np.full(n, -1), body]),
        segment=np.concatenate([np.full(n, -1), np.arange(m_w)]),
        body_frame=body_frame, normal_body=normal_body, motions=list(motions), table=table,
        gravity=gravity, curvature=np.concatenate([np.zeros(n), kappa]),
        arc_start=np.vstack([np.zeros((n, 4)), start]), arc_end=np.vstack([np.zeros((n, 4)), end]))
    if m_w:
        p, v, w, _ = system.boundary_state(0.0)
        system.positions[n:], system.velocities[n:], system.omega[n:] = p, v, w
    return system


def box_walls(width, height, spacing):
    """Flat wall arcs lining the inside of the box [0, width] x [0, height].

    Each side is cut into equal segments of at most ``spacing`` mm; normals point into the box (its
    corners are concave: no vertex arcs). Returns the ``walls`` dict of :func:`make_system`
    (body 0).
    """
    corners = [((0, 0), (width, 0), (0, 1)), ((width, 0), (width, height), (-1, 0)),
               ((width, height), (0, height), (0, -1)), ((0, height), (0, 0), (1, 0))]
    points, normals, half = [], [], []
    for a, b, nrm in corners:
        a, b = np.array(a, float), np.array(b, float)
        k = int(np.ceil(np.linalg.norm(b - a) / spacing))
        frac = (np.arange(k) + 0.5) / k
        points.append(a + np.outer(frac, b - a))
        normals.append(np.tile(np.array(nrm, float), (k, 1)))
        half.append(np.full(k, 0.5 * np.linalg.norm(b - a) / k))
    return {"points": np.concatenate(points), "normals": np.concatenate(normals),
            "half_length": np.concatenate(half), "body": 0}


def lattice_bed(nx, ny, radius, gap, speed, seed=0, hexagonal=False):
    """Media on a lattice filling a box, with random velocities.

    Parameters
    ----------
    nx, ny : int
        Particles per row and number of rows.
    radius : float
        mm.
    gap : float
        Centre spacing is 2 radius + gap, mm (negative: initial overlaps).
    speed : float
        Standard deviation of each velocity component, m/s (total momentum removed).
    hexagonal : bool
        Offset every other row by half a spacing (rows sqrt(3)/2 spacing apart).

    Returns
    -------
    positions, velocities : ndarray (nx*ny, 2)
    width, height : float
        Box size with a clearance of radius + |gap| at the sides, mm.
    """
    s = 2 * radius + gap
    dy = s * np.sqrt(3) / 2 if hexagonal else s
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = ix * s + (0.5 * s * (iy % 2) if hexagonal else 0.0)
    pos = np.column_stack([x.ravel(), (iy * dy).ravel()]) + (radius + abs(gap))
    vel = np.random.default_rng(seed).normal(0.0, speed, pos.shape)
    vel -= vel.mean(axis=0)
    width = pos[:, 0].max() + radius + abs(gap)
    height = pos[:, 1].max() + radius + abs(gap)
    return pos, vel, width, height


# ------------------------------------------------------------------------------------------------
# measuring impacts


def _overlap(engine, i, j):
    """Overlap (mm) of particle i with j at the engine's time, and the relative normal speed."""
    s = engine.system
    x, v = engine.positions, engine.velocities
    if s.is_boundary[j]:
        nrm = s.boundary_state(engine.time)[3][j - s.n_media]
        u = x[i] - x[j]
        _, delta, nx, ny = arc_contact(u[0], u[1], nrm[0], nrm[1], s.curvature[j],
                                       s.arc_start[j], s.arc_end[j], s.radius[i])
        return float(delta), float(np.dot(v[i] - v[j], (nx, ny)))
    d = x[i] - x[j]
    dist = np.hypot(*d)
    return s.radius[i] + s.radius[j] - dist, float(np.dot(v[i] - v[j], d / dist))


def run_impact(engine, i=0, j=1, settle_steps=20, max_steps=200000):
    """Step an engine through one i-j contact and measure it from the sampled overlap.

    Contact start and end are the zero crossings of the overlap, linearly interpolated between
    steps. Runs ``settle_steps`` after the end (so that the multistep history has left the contact).

    Returns
    -------
    dict
        ``duration`` (ms), ``delta_max`` (mm), ``t_on``, ``t_off`` (ms).
    """
    prev_t, prev_d = engine.time, _overlap(engine, i, j)[0]
    t_on = t_off = None
    delta_max = -np.inf
    for _ in range(max_steps):
        engine.step(1)
        t, d = engine.time, _overlap(engine, i, j)[0]
        if t_on is None and d > 0 >= prev_d:
            t_on = prev_t + (t - prev_t) * (-prev_d) / (d - prev_d)
        if t_on is not None:
            delta_max = max(delta_max, d)
            if d <= 0 < prev_d:
                t_off = prev_t + (t - prev_t) * prev_d / (prev_d - d)
                break
        prev_t, prev_d = t, d
    if t_off is None:
        raise RuntimeError("the impact did not end within max_steps")
    engine.step(settle_steps)
    return {"duration": t_off - t_on, "delta_max": delta_max, "t_on": t_on, "t_off": t_off}


def _binary(speed, model, properties, gap_steps=5.5, speed_ref=None, engine="serial",
            integrator="abm4_pece", dt=None, dt_fraction=None):
    """Head-on impact of two steel balls approaching at relative ``speed`` (m/s).

    They start ``gap_steps`` steps of flight apart: a fraction of a step, so that the contact onset
    does not fall on a step (where rounding alone would decide the first step in contact).
    """
    r = BALL_RADIUS
    system = make_system([[-r, 0.0], [r, 0.0]], [[0.5 * speed, 0.0], [-0.5 * speed, 0.0]], r,
                         model=model, properties=properties,
                         speed_ref=speed if speed_ref is None else speed_ref)
    if dt is None:
        dt = default_time_step(system.table.contact_time[0, 0],
                               *(() if dt_fraction is None else (dt_fraction,)))
    gap = gap_steps * dt * speed
    system.positions[:2, 0] += [-0.5 * gap, 0.5 * gap]
    # one short impact: a dt sweep may pass the limit set for lasting contacts (timestep.py)
    eng = ENGINES[engine](system, integrator, dt, allow_unstable=True)
    return eng, system


# ------------------------------------------------------------------------------------------------
# the cases


def hertz_binary_impact(speed, radius=BALL_RADIUS, material=STEEL):
    """Contact duration and largest overlap of the elastic Hertz head-on impact of two equal balls.

    t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5), delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5) with
    m* = m/2, R* = R/2, E* = E / (2 (1 - nu^2)).

    Parameters
    ----------
    speed : float
        Approach speed v, m/s.
    radius : float
        Ball radius R, mm.
    material : Material
        Of both balls.

    Returns
    -------
    t_c : float
        Contact duration, ms.
    delta_max : float
        Largest overlap, mm.
    """
    m_star = 0.5 * sphere_mass(radius, material.density)
    r_star = 0.5 * radius
    e_star = material.youngs_modulus / (2.0 * (1 - material.poisson_ratio ** 2))
    t_c = 2.868 * (m_star ** 2 / (r_star * e_star ** 2 * speed)) ** 0.2
    d_max = (15.0 * m_star * speed ** 2 / (16.0 * e_star * np.sqrt(r_star))) ** 0.4
    return float(t_c), float(d_max)


def case_hertz_impact(engine="serial"):
    """Elastic Hertz binary impact at the default time step, every integrator."""
    v = 0.5
    t_c, d_max = hertz_binary_impact(v)
    checks = []
    for integrator in INTEGRATORS:
        eng, _ = _binary(v, ContactModel("hertz", "none"), PairProperties(1.0, 0.0),
                         engine=engine, integrator=integrator)
        out = run_impact(eng)
        checks += [Check("hertz_impact", f"{integrator}: contact duration", out["duration"], t_c,
                         tolerance=5e-3, unit="ms"),
                   Check("hertz_impact", f"{integrator}: max overlap", out["delta_max"], d_max,
                         tolerance=5e-3, unit="mm")]
    return checks


def _restitution_of(eng):
    v = eng.velocities
    v0 = eng.system.velocities
    return (v[1, 0] - v[0, 0]) / (v0[0, 0] - v0[1, 0])


def linear_clamped(zeta, omega0):
    """Restitution and overlap duration (ms) of the clamped linear spring-dashpot.

    delta(t) = v/w exp(-g t) sin(w t) with g = zeta omega0, w = omega0 sqrt(1 - zeta^2); the force
    k delta + c delta' first vanishes at w t_f = pi - atan2(2 g w, omega0^2 - 2 g^2) (Schwager &
    Poeschel 2008); the ball then leaves at speed |delta'(t_f)| and the overlap closes in free flight.
    """
    g = zeta * omega0
    w = omega0 * np.sqrt(1.0 - zeta ** 2)
    t_f = (np.pi - np.arctan2(2.0 * g * w, omega0 ** 2 - 2.0 * g ** 2)) / w
    x_f = np.exp(-g * t_f) * np.sin(w * t_f) / w           # per unit impact speed
    v_f = np.exp(-g * t_f) * (np.cos(w * t_f) - g / w * np.sin(w * t_f))
    return -v_f, t_f + x_f / -v_f


def case_restitution(engine="serial"):
    """Restitution of the three dissipative normal laws."""
    checks = []
    e, v_ref = 0.8, 0.5
    prop = PairProperties(e, 0.0)
    kk = ContactModel("hertz_kuwabara_kono", "none")
    eng, _ = _binary(v_ref, kk, prop, engine=engine)
    run_impact(eng)
    e_ref = _restitution_of(eng)
    checks.append(Check("restitution", f"kuwabara_kono e at v_ref = {v_ref} m/s", e_ref, e,
                        tolerance=1e-2))
    eng, _ = _binary(4 * v_ref, kk, prop, speed_ref=v_ref, engine=engine)
    run_impact(eng)
    checks.append(Check("restitution", f"kuwabara_kono e at {4 * v_ref} m/s below e(v_ref)",
                        _restitution_of(eng), e_ref, relation="<="))
    for v in (0.1, 0.5, 2.0, 5.0):
        eng, _ = _binary(v, ContactModel("hertz_tsuji", "none"), prop, engine=engine)
        run_impact(eng)
        checks.append(Check("restitution", f"tsuji e at {v} m/s", _restitution_of(eng), e,
                            tolerance=1e-2))
    # the linear law's force jumps to c v at contact onset, which makes every scheme first order in
    # dt for it (error in e up to 0.46% at t_c/50, 0.11% at t_c/200): this check runs at t_c/200
    eng, s = _binary(v_ref, ContactModel("linear", "none"), prop, engine=engine, dt_fraction=1 / 200)
    out = run_impact(eng)
    m_star = 0.5 * s.mass[0]
    e_lin, t_lin = linear_clamped(s.table.damping[0, 0], np.sqrt(s.table.k_n[0, 0] / m_star))
    checks += [Check("restitution", "linear e (dt = t_c/200)", _restitution_of(eng), e_lin, tolerance=5e-3),
               Check("restitution", "linear overlap duration", out["duration"], t_lin,
                     tolerance=5e-3, unit="ms")]
    return checks


def case_oblique_impact(engine="serial", angles_deg=(20.0, 45.0, 75.0, 85.0)):
    """Frictional impact of a sphere on a flat wall against the rigid-body impulse solution."""
    r, v_n, mu, e = BALL_RADIUS, 0.5, 0.3, 0.8
    walls = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]], "half_length": FLAT_WALL_HALF_LENGTH * r}
    checks = []
    for angle in angles_deg:
        v_t0 = v_n * np.tan(np.radians(angle))
        system = make_system([[0.0, r]], [[v_t0, -v_n]], r, walls=walls,
                             properties=PairProperties(e, mu),
                             model=ContactModel("hertz_kuwabara_kono", "coulomb"), speed_ref=v_n)
        dt = default_time_step(system.table.contact_time[0, 1])
        lead = 5.5 * dt
        system.positions[0] += [-v_t0 * lead, v_n * lead]
        eng = ENGINES[engine](system, "abm4_pece", dt)
        run_impact(eng, 0, 1)
        vx, vy = eng.velocities[0]
        w = eng.omega[0]
        e_meas = vy / v_n
        impulse = mu * (1.0 + e_meas) * v_n
        if np.tan(np.radians(angle)) > 3.5 * mu * (1.0 + e_meas):
            vx_exp, w_exp, regime = v_t0 - impulse, -2.5 * impulse / r, "sliding"
        else:
            vx_exp = 5.0 / 7.0 * v_t0
            w_exp, regime = -vx_exp / r, "rolling"
        checks += [Check("oblique_impact", f"{angle:g} deg ({regime}): tangential velocity", vx,
                         vx_exp, tolerance=2e-2, unit="m/s"),
                   Check("oblique_impact", f"{angle:g} deg ({regime}): angular velocity", w, w_exp,
                         tolerance=2e-2, unit="rad/ms")]
    return checks


def impact_speed_ensemble(n=200, speeds=(0.05, 1.0), seed=1):
    """``n`` balls falling without gravity onto their own flat wall points (20 R apart, so that each
    touches one), at speeds drawn uniformly from ``speeds`` (m/s); Kuwabara-Kono e = 0.8 at
    0.5 m/s, no friction. Returns (system, speeds in m/s); positions are at contact, to be lifted
    by the caller to set the onset within a step."""
    r = BALL_RADIUS
    v = np.random.default_rng(seed).uniform(speeds[0], speeds[1], n)
    x = np.arange(n) * 20.0 * r
    walls = {"points": np.column_stack([x, np.zeros(n)]), "normals": np.tile([0.0, 1.0], (n, 1)),
             "half_length": 5.0 * r}
    system = make_system(np.column_stack([x, np.full(n, r)]), np.column_stack([np.zeros(n), -v]),
                         r, walls=walls, properties=PairProperties(0.8, 0.0),
                         model=ContactModel("hertz_kuwabara_kono", "none"), speed_ref=0.5)
    return system, v


def recorded_impact_speeds(engine_factory, integrator, fraction, n=200, seed=1):
    """Impact speeds recorded by the contact events against the true ones.

    The balls of :func:`impact_speed_ensemble` start 5 to 6 steps of flight from contact (the onset
    spread uniformly over a step); dt = ``fraction`` t_c (t_c at 0.5 m/s). Returns (recorded v_n
    per ball, true speeds, number of events).
    """
    system, v = impact_speed_ensemble(n, seed=seed)
    dt = fraction * float(system.table.contact_time[0, 1])
    onset = np.random.default_rng(seed + 1).uniform(0.0, 1.0, n)
    system.positions[:n, 1] += v * dt * (5.0 + onset)
    eng = engine_factory(system, integrator, dt)
    # the slowest impact lasts (1 / 0.05 / 0.5)^(1/5) = 1.6 t_c: 3 t_c covers every one
    eng.step(int(np.ceil(6 + 3.0 / fraction)))
    events = eng.drain_events()
    recorded = np.full(n, np.nan)
    recorded[events["particle"]] = events["v_n"]
    return recorded, v, len(events)


def case_impact_speed(engine="serial", n=200):
    """The impact speeds that the contact events record, against the free-flight speeds.

    Each ball's event must report its approach speed v_n; at the default dt the mean over the
    ensemble must be within 1% (the 1% accuracy target for the impact-speed mean) and every
    single impact within 1% too. With ABM4 PECE the event is sampled at the corrected state of the
    first step in contact, which the contact force has already slowed: the recorded speed is low by
    about 0.1% at t_c/50 (measured on the serial engine: mean 1.1e-3, largest 2.2e-3; 3.5e-4 at
    t_c/100). PEC and Verlet sample before the contact force acts and record the free-flight speed.
    """
    fraction = DEFAULT_DT_FRACTION
    recorded, v, count = recorded_impact_speeds(ENGINES[engine], "abm4_pece", fraction, n)
    per_impact = float(np.nanmax(np.abs(recorded / v - 1.0))) if count else np.inf
    return [Check("impact_speed", f"{n} impacts at 0.05-1 m/s, dt = t_c/50: events", count, n,
                  tolerance=0.0, unit=""),
            Check("impact_speed", "mean recorded impact speed", float(np.nanmean(recorded)),
                  float(v.mean()), tolerance=1e-2, unit="m/s"),
            Check("impact_speed", "largest error of one impact's speed (relative)", per_impact,
                  1e-2, relation="<=", unit="")]


def energy_beds(copies=8):
    """Independent copies of the elastic frictionless 500-sphere bed, each in its own closed box.

    The copies (random velocities of 0.3 m/s with seeds 0, 1, ...) sit side by side, far enough apart
    that no wall sphere of one box reaches into another, and run as one system.

    Returns
    -------
    system : DEMSystem
    copy : ndarray of int (N+M,)
        Copy index of every particle, walls included.
    """
    r = BALL_RADIUS
    pos, vel, points, normals, half, copy_m, copy_w = [], [], [], [], [], [], []
    for k in range(copies):
        p, v, width, height = lattice_bed(25, 20, r, 0.1 * r, 0.3, seed=k)
        shift = np.array([k * (width + 8 * r), 0.0])
        walls = box_walls(width, height, 2 * r)
        pos.append(p + shift)
        vel.append(v)
        points.append(walls["points"] + shift)
        normals.append(walls["normals"])
        half.append(walls["half_length"])
        copy_m.append(np.full(len(p), k))
        copy_w.append(np.full(len(walls["points"]), k))
    walls = {"points": np.concatenate(points), "normals": np.concatenate(normals),
             "half_length": np.concatenate(half)}
    system = make_system(np.concatenate(pos), np.concatenate(vel), r, walls=walls,
                         model=ContactModel("hertz", "none"), properties=PairProperties(1.0, 0.0),
                         speed_ref=0.5)
    return system, np.concatenate(copy_m + copy_w)


def copy_energies(eng, copy):
    """Kinetic plus elastic energy (mJ) of each copy at an engine's current state.

    Computed here from the engine's positions and velocities (the elastic energy of each touching
    pair by the contact law, credited to the copy of its medium), so that any engine can be checked.
    """
    s = eng.system
    n = s.n_media
    v, w = eng.velocities[:n], eng.omega[:n]
    kinetic = 0.5 * s.mass[:n] * np.sum(v * v, axis=1) + 0.5 * s.inertia[:n] * w * w
    field = ForceField(s)
    ev = field.evaluate(*field.contact_space(eng.positions[:n], v, w, s.boundary_state(eng.time)))
    size = copy.max() + 1
    return (np.bincount(copy[:n], kinetic, minlength=size)
            + np.bincount(copy[ev.i], ev.pair.energy, minlength=size))


def relative_energy_errors(system, copy, integrator, dt, steps, engine="serial"):
    """|E(end) - E(0)| / E(0) of each copy, E = kinetic + elastic energy, after ``steps`` of ``dt``."""
    eng = ENGINES[engine](system, integrator, dt)

    def energies():
        return copy_energies(eng, copy)

    e0 = energies()
    eng.step(steps)
    return np.abs(energies() - e0) / e0


def case_energy(engine="serial", steps=10000, copies=8):
    """Energy conservation of elastic frictionless beds, ABM4 PECE and velocity Verlet.

    Each contact changes the energy by an error of order dt^2.5 whose sign depends on where the
    contact onset falls within a step, so the error of one bed is a random walk and its ratio between
    dt and dt/2 scatters (from 1.2 to 27 over eight beds). The ratio is therefore taken between the
    RMS errors of ``copies`` independent beds, over the same simulated time (``steps`` at t_c/50,
    2 ``steps`` at t_c/100); the 1e-3 bound holds for the worst bed.
    """
    system, copy = energy_beds(copies)
    t_c = float(system.table.contact_time[0, 0])
    checks = []
    for integrator in ("abm4_pece", "verlet"):
        err = relative_energy_errors(system, copy, integrator, t_c / 50, steps, engine)
        err_half = relative_energy_errors(system, copy, integrator, t_c / 100, 2 * steps, engine)
        rms, rms_half = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(err_half ** 2))
        checks += [Check("energy", f"{integrator}: worst relative energy error of {copies} beds of "
                         f"500, {steps} steps of t_c/50", float(err.max()), 1e-3, relation="<="),
                   Check("energy", f"{integrator}: RMS error ratio, t_c/50 to t_c/100 over the same "
                         f"time (RMS {rms:.2e} and {rms_half:.2e})", float(rms / rms_half), 4.0,
                         relation=">=")]
    return checks


def case_vibrating_plate(engine="serial", frequency=0.2):
    """A ball on a vertically vibrating plate below and above the lift-off acceleration."""
    r = BALL_RADIUS
    g = 9.80665e-3
    w = 2 * np.pi * frequency
    checks = []
    for ratio in (0.5, 2.0):
        amp = ratio * g / w ** 2
        law = MotionLaw(translation=(Harmonic(frequency, (0.0, amp)),))
        walls = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]],
                 "half_length": FLAT_WALL_HALF_LENGTH * r}
        system = make_system([[0.0, r]], [[0.0, amp * w]], r, walls=walls, motions=(law,),
                             properties=PairProperties(0.8, 0.0),
                             model=ContactModel("hertz_kuwabara_kono", "none"),
                             speed_ref=amp * w, gravity=(0.0, -g))
        m = system.mass[0]
        k1 = 4.0 / 3.0 * system.table.e_star[0, 1] * np.sqrt(r)
        delta0 = (m * g / k1) ** (2.0 / 3.0)
        system.positions[0, 1] -= delta0
        period_n = 2 * np.pi / np.sqrt(1.5 * k1 * np.sqrt(delta0) / m)
        # dt from the resting contact's own frequency (omega dt = 0.16, well inside ABM4's
        # linear limit); the scene-level limit on the impact contact time does not apply
        eng = ENGINES[engine](system, "abm4_pece", period_n / 40, allow_unstable=True)
        y0 = system.positions[0, 1]
        follow, min_overlap = 0.0, np.inf
        steps = int(round(1.0 / frequency / eng.dt))
        for _ in range(steps):
            eng.step(1)
            d, _ = _overlap(eng, 0, 1)
            min_overlap = min(min_overlap, d)
            plate = amp * np.sin(w * eng.time)
            follow = max(follow, abs(eng.positions[0, 1] - y0 - plate))
            if ratio > 1 and d < 0:
                break
        events = eng.drain_events()
        if ratio < 1:
            checks += [Check("vibrating_plate", f"a = {ratio} g: smallest overlap over a period",
                             min_overlap, 0.0, relation=">=", unit="mm"),
                       Check("vibrating_plate", f"a = {ratio} g: |y_ball - y_plate| / amplitude",
                             follow / amp, 1e-2, relation="<=")]
        else:
            t_lift = events["t_start"][0] + events["duration"][0] if len(events) else np.inf
            t_exp = np.arcsin(1.0 / ratio) / w
            checks.append(Check("vibrating_plate", f"a = {ratio} g: lift-off time (error / period)",
                                abs(t_lift - t_exp) * frequency, 1e-2, relation="<=", unit=""))
    return checks


#: Unit roundoff of a force evaluation, by the precision it runs in.
UNIT_ROUNDOFF = {"double": 2.0 ** -53, "single": 2.0 ** -24}


def force_precision(engine):
    """The precision an engine computes its contact forces in: ``"double"`` or ``"single"``.

    The serial engine and OpenMM's Reference platform compute in double; CUDA and OpenCL in their
    chosen precision, where ``mixed`` computes forces in single (and integrates in double); the
    CPU platform in double where the plugin force takes the elastic term (the builder's choice
    wherever the plugin loads), in single where a CustomNonbondedForce does.
    """
    if isinstance(engine, SerialEngine) or engine.platform_name == "Reference":
        return "double"
    if engine.platform_name == "CPU":
        return "single" if engine.built.elastic_force is not None else "double"
    return "double" if engine.precision == "double" else "single"


def exit_velocity_floor(precision, fraction, speed=0.5, radius=BALL_RADIUS):
    """Rounding floor of :func:`exit_velocity_error`: the error left by the force's precision.

    The forces see the ball centres rounded to the precision's unit roundoff u, so each evaluation
    misplaces the overlap by about u 2R (the centre distance) and the Hertz force F ~ delta^(3/2)
    by 1.5 u 2R / delta of itself. Over the n = 1 / ``fraction`` steps of the contact the ball moves
    by hundreds of ulps a step, so these errors are independent and the impulse, hence the exit
    velocity, is off by about 1.5 u 2R / (delta_max sqrt(n)) of itself. For 3 mm steel balls at
    0.5 m/s in single precision that is 2.2e-5 at t_c/50 (measured on OpenCL mixed: errors of
    5e-6 to 1.4e-5 where double gives 5e-7 to 1.6e-5); in double, 4e-14.

    Parameters
    ----------
    precision : {"double", "single"}
        Of the force evaluation (:func:`force_precision`).
    fraction : float
        Time step over the contact duration, dt / t_c.
    speed : float
        Approach speed, m/s.
    radius : float
        Ball radius, mm.

    Returns
    -------
    float
        Relative exit-velocity error, as :func:`exit_velocity_error` measures it.
    """
    _, d_max = hertz_binary_impact(speed, radius)
    return float(1.5 * UNIT_ROUNDOFF[precision] * 2.0 * radius / d_max * np.sqrt(fraction))


def exit_velocity_error(integrator, fraction, engine="serial", offsets=(1 / 6, 1 / 2, 5 / 6)):
    """RMS relative exit-velocity error of an elastic binary impact at dt = t_c * fraction.

    The RMS runs over contact onsets at several offsets within a step.

    Returns
    -------
    error : float
        Relative to the velocity change of a ball (0.5 m/s).
    precision : str
        The engine's force precision (:func:`force_precision`).
    """
    errors = []
    for off in offsets:
        eng, _ = _binary(0.5, ContactModel("hertz", "none"), PairProperties(1.0, 0.0),
                         gap_steps=5.0 + off, engine=engine, integrator=integrator,
                         dt_fraction=fraction)
        run_impact(eng)
        v = eng.velocities
        errors.append((v[0, 0] - (-0.25)) / 0.5)
    return float(np.sqrt(np.mean(np.square(errors)))), force_precision(eng)


#: The smallest step's error and every error within this factor of it form a plateau (the
#: rounding floor) where that holds more than the one point: :func:`fit_order` drops them.
PLATEAU_FACTOR = 3.0
#: Points above the floor a convergence order is fitted on, at least.
MIN_ORDER_POINTS = 3


@dataclass
class OrderFit:
    """A convergence order fitted above the rounding floor (:func:`fit_order`).

    Attributes
    ----------
    order : float
        Slope of log(error) against log(step) over the points used; NaN with fewer than
        ``min_points`` of them.
    used : ndarray of bool (K,)
        The points above the floor.
    plateau : float
        The smallest step's error where the errors plateau there (0.0: no plateau).
    plateau_points : int
        Points in the plateau (0: none).
    """

    order: float
    used: np.ndarray
    plateau: float
    plateau_points: int

    @property
    def enough(self):
        """Whether the order could be fitted."""
        return bool(np.isfinite(self.order))


def fit_order(step, error, floor=0.0, factor=PLATEAU_FACTOR, min_points=MIN_ORDER_POINTS):
    """Convergence order of ``error`` against ``step``, fitted only on the points above the floor.

    A point is dropped when its error is at or below the stated ``floor`` (an estimate from the
    precision, e.g. :func:`exit_velocity_floor`), or when it is part of the plateau the errors
    reach at small steps: the smallest step's error and every error within ``factor`` of it, where
    that is more than the smallest step's own point (a sweep still falling by more than ``factor``
    from one step to the next has no plateau). The order is the least-squares slope of log(error)
    against log(step) over the other points, if there are at least ``min_points``.

    Parameters
    ----------
    step : array_like (K,)
        Step sizes (any unit: only their ratios matter).
    error : array_like (K,)
        The errors at them (an error <= 0 counts as at the floor).
    floor : float or array_like (K,)
        Stated floor, in the error's unit; 0: none.
    factor : float
        Plateau width, > 1.
    min_points : int
        Points the fit needs, >= 2.

    Returns
    -------
    OrderFit
    """
    step = np.asarray(step, dtype=float)
    error = np.asarray(error, dtype=float)
    if step.ndim != 1 or step.shape != error.shape or len(step) == 0:
        raise ValueError(f"fit_order: step {step.shape} and error {error.shape} must be two "
                         "non-empty 1-D arrays of one length")
    e_min = error[np.argmin(step)]
    near = error <= factor * e_min
    plateau_points = int(near.sum()) if near.sum() > 1 else 0
    used = (error > 0) & (error > np.broadcast_to(np.asarray(floor, dtype=float), step.shape))
    if plateau_points:
        used &= ~near
    order = float(np.polyfit(np.log(step[used]), np.log(error[used]), 1)[0]) \
        if used.sum() >= max(min_points, 2) else float("nan")
    return OrderFit(order, used, float(e_min) if plateau_points else 0.0, plateau_points)


def case_convergence(engine="serial", fractions=(1 / 25, 1 / 50, 1 / 100, 1 / 200)):
    """Exit-velocity error against dt for every integrator, with the order measured above the
    rounding floor (:func:`fit_order` with :func:`exit_velocity_floor` of the engine's force
    precision); flagged where fewer than :data:`MIN_ORDER_POINTS` points lie above it."""
    checks = []
    fractions = np.asarray(fractions, dtype=float)
    for integrator in INTEGRATORS:
        runs = [exit_velocity_error(integrator, f, engine) for f in fractions]
        err = np.array([e for e, _ in runs])
        precision = runs[0][1]
        floor = np.array([exit_velocity_floor(precision, f) for f in fractions])
        fit = fit_order(fractions, err, floor)
        steps = ", ".join(f"{1 / f:g}" for f in fractions)
        plateau = (f", plateau {fit.plateau:.2e} over {fit.plateau_points} points"
                   if fit.plateau_points else ", no plateau")
        used = ", ".join(f"{1 / f:g}" for f in fractions[fit.used]) or "none"
        quantity = (f"{integrator}: order of the exit-velocity error (errors "
                    f"{', '.join(f'{x:.2e}' for x in err)} at t_c/{steps}; rounding floor of "
                    f"{precision}-precision forces {floor.min():.1e} to {floor.max():.1e}{plateau}; "
                    f"fitted on t_c/{used})")
        flag = "" if fit.enough else (
            f"not enough points above the rounding floor ({int(fit.used.sum())} of "
            f"{len(fractions)}, {MIN_ORDER_POINTS} needed): the {precision}-precision forces hide "
            "the order at these steps; run the convergence case in double precision "
            "(--precision double)")
        checks.append(Check("convergence", quantity, fit.order, 2.0, relation=">=", flag=flag))
    return checks


CASES = {
    "hertz_impact": case_hertz_impact,
    "restitution": case_restitution,
    "oblique_impact": case_oblique_impact,
    "energy": case_energy,
    "vibrating_plate": case_vibrating_plate,
    "impact_speed": case_impact_speed,
    "convergence": case_convergence,
}


def run_cases(names=None, engine="serial", platform=None, precision=None, integrator_impl="native",
              progress="quiet"):
    """Run the named cases (default all) and return their checks.

    ``platform``, ``precision`` and ``integrator_impl`` ("native" or "custom") choose the OpenMM
    platform and integrator of ``engine="openmm"``. ``progress``: a bar over the cases on stderr
    with the time left ("bar"), nothing ("quiet"), or a JSON line on stdout after each case
    ("jsonl", :class:`~vibro_openmm.progress.PhaseProgress`).
    """
    from .progress import PhaseProgress
    names = list(CASES) if not names else list(names)
    for name in names:
        if name not in CASES:
            raise UserError(f"--case = {name!r} is not a validation case; use one of {list(CASES)}")
    if engine not in ENGINES:
        raise UserError(f"--engine = {engine!r} is not available; use one of {list(ENGINES)}")
    if engine != "openmm" and (platform or precision or integrator_impl != "native"):
        raise UserError("--platform, --precision and --integrator-impl go with --engine openmm")
    checks = []
    ENGINES["openmm"] = functools.partial(_openmm_engine, platform=platform, precision=precision,
                                          integrator_impl=integrator_impl)
    bar = PhaseProgress(progress, "validate", len(names), "case")
    try:
        for k, name in enumerate(names, 1):
            if bar.bar is not None:
                bar.bar.set_postfix_str(f"case {k} of {len(names)}: {name}")
            found = CASES[name](engine=engine)
            checks += found
            bar.update(k, f"case {k} of {len(names)}: {name} done", case=name, cases=len(names),
                       checks=len(found), failed=sum(c.passed is False for c in found))
    finally:
        ENGINES["openmm"] = _openmm_engine
        bar.close()
    return checks


def format_table(checks):
    """Human-readable lines: quantity, measured, expected, error, pass/fail."""
    lines = []
    for c in checks:
        if c.flag:
            lines.append(f"[FLAG] {c.case}: {c.quantity}: {c.flag}")
            continue
        err = f"{c.error:.2e} (tol {c.tolerance:.1e})" if c.relation == "rel" else f"{c.relation} bound"
        unit = f" {c.unit}" if c.unit else ""
        lines.append(f"[{'PASS' if c.passed else 'FAIL'}] {c.case}: {c.quantity}: measured "
                     f"{c.measured:.6g}{unit}, expected {c.expected:.6g}{unit}, error {err}")
    return lines


def _command(args):
    checks = run_cases(args.case, args.engine, args.platform, args.precision,
                       args.integrator_impl, progress=args.progress)
    if args.json:
        json.dump([c.as_dict() for c in checks], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(format_table(checks)))
        flagged = sum(bool(c.flag) for c in checks)
        print(f"{sum(c.passed is True for c in checks)} of {len(checks)} checks passed"
              + (f", {flagged} flagged (not measurable here: see [FLAG])" if flagged else ""))
    return 1 if any(c.passed is False for c in checks) else 0


def register(subparsers):
    """Add the ``validate`` subcommand."""
    p = subparsers.add_parser("validate", help="run the verification cases against analytic results")
    p.add_argument("--engine", default="serial", choices=sorted(ENGINES),
                   help="engine to validate (default serial)")
    p.add_argument("--case", action="append", choices=list(CASES), metavar="NAME",
                   help=f"run only this case (repeatable): {', '.join(CASES)}")
    p.add_argument("--platform", default=None,
                   help="OpenMM platform of --engine openmm: CUDA, OpenCL, CPU or Reference")
    p.add_argument("--precision", default=None, choices=("single", "mixed", "double"),
                   help="precision of --engine openmm on CUDA/OpenCL")
    p.add_argument("--integrator-impl", default="native", choices=("native", "custom"),
                   help="integrator of --engine openmm: the plugin's native ABM4 (default) or "
                        "the CustomIntegrator")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.add_argument("--progress", default="bar", choices=("bar", "quiet", "jsonl"),
                   help="a bar over the cases with the time left on stderr (default), nothing, "
                        "or a JSON line on stdout after each case")
    p.set_defaults(func=_command)
