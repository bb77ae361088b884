"""The contact and body-force laws against references of their own, not against the code under test.

1. A line-by-line transcription of docs/model.md sections 2-5 (Hertz; Kuwabara-Kono / Brilliantov;
   Tsuji, Tanaka & Ishida 1992; the linear spring-dashpot; regularised Coulomb friction; constant
   rolling resistance) and of the contact of a ball with a boundary arc (section 2a), written here
   in scalar Python from the published forms and evaluated pair by pair, against
   :func:`vibro_openmm.contact.pair_forces`, :func:`~vibro_openmm.contact.arc_pair_forces` and the
   plugin's DEMContactForce on the Reference and CPU platforms (the arc formulas themselves are
   checked against the geometry of circles in tests/test_geometry.py). Only the parameters (E*,
   A / alpha / zeta, k_n, mu, gamma_t, mu_r) come from
   :func:`vibro_openmm.contact.build_pair_table`; none of its force functions is called by the
   reference.
2. Analytic solutions run on the serial engine and the OpenMM CPU platform: the exponential decay
   of a free ball under linear drag (section 6), a ball rolling to rest on a flat wall against a
   constant rolling torque (section 5), and the speed-independent restitution of the Tsuji law
   against its dimensionless impact equation integrated here with scipy.
3. The overlap guard: :func:`vibro_openmm.engine.builder.design_speed` and
   :func:`~vibro_openmm.engine.builder.design_overlap` against hand computations, and scenes just
   above and below the limit of :attr:`vibro_openmm.engine.runner.OpenMMEngine.overlap_limit`.

Units: mm, ms, g; N, N mm, m/s (= mm/ms), rad/ms, MPa.
"""

import math

import numpy as np
import openmm
import pytest
from scipy.integrate import solve_ivp

from vibro_openmm import contact
from vibro_openmm.contact import ContactModel, PairProperties
from vibro_openmm.engine import OpenMMEngine
from vibro_openmm.engine.builder import (OVERLAP_BOUNDS, OVERLAP_SAFETY, design_overlap,
                                         design_speed)
from vibro_openmm.engine.runner import OVERLAP_LIMIT, GuardError
from vibro_openmm.geometry.arcs import VERTEX_RADIUS_FRACTION, arc_lines, arc_reach
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.serial import SerialEngine
from vibro_openmm.validation import FLAT_WALL_HALF_LENGTH, make_system, run_impact

from plugin_cases import evaluate, make_force, set_state

#: The materials of the random pairs: three types, every type pair with its own properties.
MATERIALS = [contact.MATERIALS[name] for name in ("steel", "aluminium_2024", "titanium_ti6al4v")]
PROPERTIES = {(0, 0): PairProperties(0.8, 0.30, 0.020), (0, 1): PairProperties(0.6, 0.45, 0.035),
              (0, 2): PairProperties(0.7, 0.25, 0.050), (1, 1): PairProperties(0.5, 0.40, 0.010),
              (1, 2): PairProperties(0.9, 0.35, 0.030), (2, 2): PairProperties(0.65, 0.50, 0.040)}
COMBINATIONS = [("none", "none"), ("coulomb", "none"), ("none", "constant"),
                ("coulomb", "constant")]


def law_table(normal, tangential, rolling):
    """Parameters of the three materials, calibrated for pairs of m* = 0.05 g, R* = 0.6 mm at
    0.5 m/s (the calibration is tested in tests/test_contact.py; here it only supplies numbers)."""
    return contact.build_pair_table(MATERIALS, lambda i, j: PROPERTIES[(i, j)],
                                    ContactModel(normal, tangential, rolling), 0.05, 0.6, 0.5)


# ------------------------------------------------------------------------------------------------
# 1. The reference transcription


def sign(x):
    """sign(x) with sign(0) = 0."""
    return float(x > 0) - float(x < 0)


def contact_law(law, q, delta, n, u, r_star, m_star):
    """Sections 3-4 of docs/model.md for a touching pair, from the overlap delta (mm), the unit
    normal n toward i, the relative velocity u (m/s) of i's contact point, R* (mm) and m* (g).

    Returns F_n (N, >= 0), F_t (N, along t = z x n), the elastic and damping terms (N), the elastic
    energy (mJ) and whether the friction slides.
    """
    normal, tangential, _ = law
    t = (-n[1], n[0])                                       # z x n
    u_n = u[0] * n[0] + u[1] * n[1]                         # < 0 approaching
    u_t = u[0] * t[0] + u[1] * t[1]
    # section 3: normal laws
    if normal == "linear":
        k_n = q["k_n"]
        elastic = k_n * delta
        damping = -2.0 * q["damping"] * math.sqrt(m_star * k_n) * u_n     # 2 zeta sqrt(m* k_n)
        energy = 0.5 * k_n * delta ** 2
    else:
        k1 = 4.0 / 3.0 * q["e_star"] * math.sqrt(r_star)   # Hertz (1882), Johnson (1985) ch. 4
        elastic = k1 * delta ** 1.5
        energy = 2.0 / 5.0 * k1 * delta ** 2.5
        if normal == "hertz":
            damping = 0.0
        elif normal == "hertz_kuwabara_kono":               # Kuwabara & Kono 1987, Brilliantov 1996
            damping = -1.5 * q["damping"] * k1 * delta ** 0.5 * u_n
        elif normal == "hertz_tsuji":                       # Tsuji, Tanaka & Ishida 1992
            eta = q["damping"] * math.sqrt(m_star * k1) * delta ** 0.25
            damping = -eta * u_n
        else:
            raise ValueError(normal)
    fn = max(0.0, elastic + damping)                        # no tension
    # section 4: regularised Coulomb friction
    ft, sliding = 0.0, False
    if tangential == "coulomb":
        cap, viscous = q["mu"] * fn, q["gamma_t"] * m_star * abs(u_t)
        sliding = cap < viscous
        ft = -min(cap, viscous) * sign(u_t)
    return fn, ft, elastic, damping, energy, sliding


#: A pair record where nothing touches.
APART = dict(f=(0.0, 0.0), m_i=0.0, m_j=0.0, energy=0.0, fn=0.0, elastic=0.0, damping=0.0, ft=0.0,
             sliding=False, scale=0.0)


def reference_pair(law, q, x_i, x_j, v_i, v_j, w_i, w_j, r_i, r_j, m_i, m_j):
    """Force on i (N), torques on i and j (N mm) and elastic energy (mJ) of a media pair, written
    out from docs/model.md sections 2-5.

    law: (normal, tangential, rolling); q: dict of the pair's E* (MPa), damping (A in ms, alpha or
    zeta), k_n (N/mm), mu, gamma_t (1/ms), mu_r. Also returns the parts, for the coverage checks.
    """
    # section 2: contact geometry
    gx, gy = x_i[0] - x_j[0], x_i[1] - x_j[1]
    d = math.sqrt(gx * gx + gy * gy)
    delta = r_i + r_j - d                                   # overlap, mm
    if not delta > 0.0:
        return dict(APART)
    n = (gx / d, gy / d)                                    # unit normal from j to i
    t = (-n[1], n[0])
    a_i, a_j = r_i - delta / 2.0, r_j - delta / 2.0         # lever arms, a_i + a_j = d
    spin = a_i * w_i + a_j * w_j
    u = (v_i[0] - v_j[0] - spin * t[0], v_i[1] - v_j[1] - spin * t[1])
    r_star = 1.0 / (1.0 / r_i + 1.0 / r_j)
    m_star = 1.0 / (1.0 / m_i + 1.0 / m_j)
    fn, ft, elastic, damping, energy, sliding = contact_law(law, q, delta, n, u, r_star, m_star)
    m_i_torque, m_j_torque = -a_i * ft, -a_j * ft
    # section 5: constant rolling resistance
    if law[2] == "constant":
        m_r = q["mu_r"] * r_star * fn * sign(w_i - w_j)
        m_i_torque, m_j_torque = m_i_torque - m_r, m_j_torque + m_r
    f = (fn * n[0] + ft * t[0], fn * n[1] + ft * t[1])
    return dict(f=f, m_i=m_i_torque, m_j=m_j_torque, energy=energy, fn=fn, elastic=elastic,
                damping=damping, ft=ft, sliding=sliding,
                scale=abs(elastic) + abs(damping) + abs(ft))


def reference_arc_geometry(u, n_j, kappa):
    """Gap g (mm), foot arc length sigma (mm), unit normal N and the terms c, s, q of a point at
    u = x - P_j (mm) against the circle (or line) of an arc, as vibro_openmm/geometry/arcs.py
    states the formulas (docs/model.md 2a): h = u . n_j, t = u . tau (tau = z x n_j),
    c = 1 - kappa h, s = kappa t, q = sqrt(c^2 + s^2), g = (2 h - kappa (h^2 + t^2)) / (1 + q),
    sigma = atan2(s, c) / kappa (t on a line), N = (c n_j - s tau) / q."""
    h = u[0] * n_j[0] + u[1] * n_j[1]
    t = u[1] * n_j[0] - u[0] * n_j[1]
    c = 1.0 - kappa * h
    s = kappa * t
    q = math.sqrt(c * c + s * s)
    gap = (2.0 * h - kappa * (h * h + t * t)) / (1.0 + q)
    sigma = t if kappa == 0.0 else math.atan2(s, c) / kappa
    return gap, sigma, ((c * n_j[0] + s * n_j[1]) / q, (c * n_j[1] - s * n_j[0]) / q)


def reference_arc_pair(law, q, x_i, p_j, n_j, kappa, half_length, v_i, v_j, w_i, w_j, r_i, m_i):
    """The same for a medium on a boundary arc (docs/model.md 2a): P_j, n_j (unit, into the free
    space), kappa (1/mm) and the half-length a (mm) of the arc, v_j the body's velocity at P_j and
    w_j its angular velocity; the arc's mass is infinite.

    The ball touches where its foot point lies on the arc, -a <= sigma < a, and 0 < g < R
    (:func:`reference_arc_geometry`), with delta = R - g and R* = R / (1 - R kappa) (kappa within
    [-1/R, 1/(2R)]); its contact point is x_i - (R - delta/2) N, where the arc moves at
    v_j + w_j z x (contact point - P_j). The torque on the arc is the moment about P_j of the force
    on it at the contact point.
    """
    u = (x_i[0] - p_j[0], x_i[1] - p_j[1])
    gap, sigma, n = reference_arc_geometry(u, n_j, kappa)
    if not (-half_length <= sigma < half_length and 0.0 < gap < r_i):
        return dict(APART)
    delta = r_i - gap
    tangent = (-n[1], n[0])
    a_i = r_i - delta / 2.0
    cx, cy = u[0] - a_i * n[0], u[1] - a_i * n[1]           # contact point relative to P_j
    rel = (v_i[0] - (v_j[0] - w_j * cy) - a_i * w_i * tangent[0],
           v_i[1] - (v_j[1] + w_j * cx) - a_i * w_i * tangent[1])
    k = min(max(kappa, -1.0 / r_i), 0.5 / r_i)
    r_star = r_i / (1.0 - r_i * k)
    fn, ft, elastic, damping, energy, sliding = contact_law(law, q, delta, n, rel, r_star, m_i)
    f = (fn * n[0] + ft * tangent[0], fn * n[1] + ft * tangent[1])
    m_i_torque, m_j_torque = -a_i * ft, -(cx * f[1] - cy * f[0])
    if law[2] == "constant":
        m_r = q["mu_r"] * r_star * fn * sign(w_i - w_j)
        m_i_torque, m_j_torque = m_i_torque - m_r, m_j_torque + m_r
    return dict(f=f, m_i=m_i_torque, m_j=m_j_torque, energy=energy, fn=fn, elastic=elastic,
                damping=damping, ft=ft, sliding=sliding,
                scale=abs(elastic) + abs(damping) + abs(ft))


#: Pairs in the random sample: media-media, medium-arc, media apart, media beside or off an arc.
N_MEDIA_PAIRS, N_BOUNDARY_PAIRS, N_APART, N_BOUNDARY_APART = 160, 80, 10, 10
#: Pairs lie on a grid of GRID columns this far apart, mm, centred on the origin (small
#: coordinates: the float positions of the CPU platform resolve overlaps of 1e-5 mm); the plugin's
#: cutoff (between stored positions: centres, contour points) covers each pair, not its neighbours.
PAIR_SPACING, GRID = 12.0, 16
CUTOFF = 5.0


def f32(a):
    """Values exactly representable in single precision (the CPU platform holds positions in
    float): the reference then sees what every platform sees."""
    return np.asarray(a, float).astype(np.float32).astype(float)


def random_arc(rng, r_i):
    """A random arc for a ball of radius r_i (mm): curvature (1/mm) and half-length (mm) of a flat,
    convex or concave wall (radius of curvature 5-100 mm), a convex edge sharper than the ball
    (0.2-0.9 r_i, R* clamped at R/2), a hole barely wider than it (1.1-1.9 r_i, R* clamped at 2R)
    or a sharp corner (a vertex arc of radius 1e-6 r_i)."""
    kind = rng.integers(0, 6)
    rho = [np.inf, rng.uniform(5.0, 100.0), rng.uniform(5.0, 100.0), rng.uniform(0.2, 0.9) * r_i,
           rng.uniform(1.1, 1.9) * r_i, VERTEX_RADIUS_FRACTION * r_i][kind]
    kappa = [0.0, -1.0 / rho, 1.0 / rho, -1.0 / rho, 1.0 / rho, -1.0 / rho][kind]
    half = 0.5 * rng.uniform(0.3, 1.5) * rho if kind == 5 else rng.uniform(0.3, 2.0)
    return kappa, min(half, 0.45 * np.pi * rho)


def arc_point(p, n, kappa, sigma, gap):
    """The point at ``gap`` (mm) from the arc's circle (or line) over its point at arc length
    ``sigma`` (mm) from P along z x n, built from the circle's centre P + n / kappa."""
    tau = np.array([-n[1], n[0]])
    if kappa == 0.0:
        return p + sigma * tau + gap * n
    start = -np.sign(kappa) * n                              # from the centre toward P
    turn = -sigma * kappa
    e = np.cos(turn) * start + np.sin(turn) * np.array([-start[1], start[0]])
    return p + n / kappa + e / abs(kappa) - np.sign(kappa) * gap * e


def random_pairs(seed):
    """Random pair configurations as a scene of the plugin tests (tests/plugin_cases.py): media
    0..N-1 (one per pair, plus the partners of media pairs), boundary arcs after.

    Radii 0.5-2 mm, arcs of :func:`random_arc`, three types, overlaps log-uniform from 1e-5 to
    5e-2 R*, relative velocities and spins of log-uniform magnitude (so that the clamp F_n = 0 and
    both branches of the friction law occur), the ball's foot point anywhere on its arc; media
    pairs apart, and media beside an arc (foot point beyond its end, the circle overlapping) or
    off it (gap above R). Returns the scene dict and the list of pairs (i, j).
    """
    rng = np.random.default_rng(seed)
    n_mm = N_MEDIA_PAIRS + N_APART
    n_b = N_BOUNDARY_PAIRS + N_BOUNDARY_APART
    n_media = 2 * n_mm + n_b
    total = n_media + n_b
    pos, vel = np.zeros((total, 2)), np.zeros((total, 2))
    omega, radius = np.zeros(total), np.zeros(total)
    curvature, half_length = np.zeros(total), np.zeros(total)
    types = rng.integers(0, 3, total)
    body, segment, normal = np.full(total, -1), np.full(total, -1), np.zeros((total, 2))
    is_boundary = np.zeros(total, bool)
    is_boundary[n_media:] = True
    pairs = []

    def magnitude(size):
        return 10.0 ** rng.uniform(-3.0, 0.3, size)

    for k in range(n_mm + n_b):
        boundary = k >= n_mm
        i = k if not boundary else 2 * n_mm + (k - n_mm)
        j = n_mm + k if not boundary else n_media + (k - n_mm)
        apart = N_MEDIA_PAIRS <= k < n_mm or k >= n_mm + N_BOUNDARY_PAIRS
        site = PAIR_SPACING * (np.array([k % GRID, k // GRID]) - GRID / 2)
        while True:  # redrawn until the float-rounded configuration touches as intended
            r_i = rng.uniform(0.5, 2.0)
            x_i = f32(site + rng.uniform(-1.0, 1.0, 2))
            if not boundary:
                r_j = rng.uniform(0.5, 2.0)
                r_star = r_i * r_j / (r_i + r_j)
                delta = -rng.uniform(1e-3, 0.5) if apart else \
                    r_star * 10.0 ** rng.uniform(-5.0, np.log10(5e-2))
                e = rng.normal(size=2)
                x_j = f32(x_i - (r_i + r_j - delta) * e / np.linalg.norm(e))
                if (r_i + r_j - np.linalg.norm(x_i - x_j) > 0) != apart:
                    break
                continue
            kappa, half = random_arc(rng, r_i)
            k_c = min(max(kappa, -1.0 / r_i), 0.5 / r_i)
            r_star = r_i / (1.0 - r_i * k_c)
            delta = r_star * 10.0 ** rng.uniform(-5.0, np.log10(5e-2))
            sigma = rng.uniform(-1.0, 1.0) * half
            if apart and k % 2:                     # beside the arc, overlapping its circle
                sigma = rng.choice([-1.0, 1.0]) * rng.uniform(1.05, 1.5) * half
            elif apart:                                        # off the arc
                delta = -rng.uniform(1e-3, 0.5)
            angle = rng.uniform(0.0, 2.0 * np.pi)
            nrm = np.array([math.cos(angle), math.sin(angle)])
            x_j = f32(x_i - arc_point(np.zeros(2), nrm, kappa, sigma, r_i - delta))
            gap, foot, _ = reference_arc_geometry(tuple(x_i - x_j), tuple(nrm), kappa)
            if (-half <= foot < half and 0.0 < gap < r_i) != apart:
                break
        radius[i], pos[i], pos[j] = r_i, x_i, x_j
        if boundary:
            curvature[j], half_length[j], normal[j] = kappa, half, nrm
        else:
            radius[j] = r_j
        vel[i] = rng.normal(size=2) * magnitude(2)
        omega[i] = rng.normal() * magnitude(1)[0]
        if boundary:
            body[j], segment[j] = 0, k
            vel[j] = rng.normal(size=2) * 0.3
            omega[j] = rng.uniform(-5e-3, 5e-3)
        else:
            vel[j] = rng.normal(size=2) * magnitude(2)
            omega[j] = rng.normal() * magnitude(1)[0]
        pairs.append((i, j))
    # a boundary row's radius: its arc's reach (docs/model.md 2a), as DEMSystem sets it
    radius[n_media:] = arc_reach(*arc_lines(curvature[n_media:], half_length[n_media:]),
                                 curvature[n_media:], radius[:n_media].max())
    density = np.array([m.density for m in MATERIALS])
    mass = np.where(is_boundary, 1.0, 4.0 / 3.0 * np.pi * radius ** 3 * density[types])
    scene = dict(pos=f32(pos), vel=f32(vel), omega=f32(omega), radius=radius, type=types,
                 body=body, segment=segment, normal=normal, curvature=curvature,
                 half_length=half_length, is_boundary=is_boundary, mass=mass, angle=0.0,
                 n_media=n_media)
    return scene, pairs


def reference_scene(scene, table, pairs):
    """The transcription over every pair: forces (N, 2), torques (N,), energy, per-pair records."""
    law = (table.model.normal, table.model.tangential, table.model.rolling)
    total = len(scene["radius"])
    forces, torques, records = np.zeros((total, 2)), np.zeros(total), []
    energy = 0.0
    for i, j in pairs:
        ti, tj = scene["type"][i], scene["type"][j]
        q = {key: float(getattr(table, key)[ti, tj])
             for key in ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r")}
        x_i, x_j = tuple(scene["pos"][i].tolist()), tuple(scene["pos"][j].tolist())
        v_i, v_j = tuple(scene["vel"][i].tolist()), tuple(scene["vel"][j].tolist())
        w_i, w_j = float(scene["omega"][i]), float(scene["omega"][j])
        r_i = float(scene["radius"][i])
        if scene["is_boundary"][j]:
            rec = reference_arc_pair(law, q, x_i, x_j, tuple(scene["normal"][j].tolist()),
                                     float(scene["curvature"][j]), float(scene["half_length"][j]),
                                     v_i, v_j, w_i, w_j, r_i, float(scene["mass"][i]))
            lever = math.dist(x_i, x_j) + r_i              # |contact point - P_j| at most
        else:
            rec = reference_pair(law, q, x_i, x_j, v_i, v_j, w_i, w_j, r_i,
                                 float(scene["radius"][j]), float(scene["mass"][i]),
                                 float(scene["mass"][j]))
            lever = max(r_i, scene["radius"][j])
        forces[i] += rec["f"]
        forces[j] -= rec["f"]
        torques[i] += rec["m_i"]
        torques[j] += rec["m_j"]
        energy += rec["energy"]
        records.append(dict(rec, i=i, j=j, r=lever))
    return forces, torques, energy, records


def assert_per_pair(forces, torques, ref_forces, ref_torques, records, rtol):
    """Every pair's force and torques within rtol of its own magnitude (each particle in one pair)."""
    for rec in records:
        i, j, scale = rec["i"], rec["j"], rec["scale"]
        for k in (i, j):
            err = np.abs(forces[k] - ref_forces[k]).max()
            assert err <= rtol * scale, (rec, forces[k], ref_forces[k])
            # torques: lever arms up to the record's r (mm)
            assert abs(torques[k] - ref_torques[k]) <= rtol * scale * rec["r"], \
                (rec, torques[k], ref_torques[k])
        if scale == 0.0:
            assert np.all(forces[[i, j]] == 0.0) and np.all(torques[[i, j]] == 0.0)


def check_coverage(table, records):
    """The sample exercises what the law has: the clamp, both friction branches, pairs apart."""
    touching = [r for r in records if r["scale"] > 0]
    assert len(touching) == N_MEDIA_PAIRS + N_BOUNDARY_PAIRS
    assert sum(r["scale"] == 0 for r in records) == N_APART + N_BOUNDARY_APART
    if table.model.has_damping:
        assert sum(r["fn"] == 0.0 for r in touching) >= 5          # F_n clamped at 0
        assert sum(r["fn"] > 0.0 and r["damping"] != 0.0 for r in touching) >= 100
    if table.model.tangential == "coulomb":
        assert sum(r["sliding"] and r["fn"] > 0 for r in touching) >= 20   # mu F_n
        assert sum(not r["sliding"] and r["ft"] != 0 for r in touching) >= 20  # gamma_t m* |u_t|


def numpy_law(scene, table, pairs):
    """The same pairs through :func:`vibro_openmm.contact.pair_forces` and
    :func:`~vibro_openmm.contact.arc_pair_forces` (the code under test)."""
    i, j = np.array(pairs).T
    b = scene["is_boundary"][j]
    pos, vel, w, rad, typ = (scene[k] for k in ("pos", "vel", "omega", "radius", "type"))
    inv_m = 1.0 / scene["mass"]
    mi, mj, bi, bj = i[~b], j[~b], i[b], j[b]
    d, dv = pos[mi] - pos[mj], vel[mi] - vel[mj]
    pm = contact.pair_forces(table, *d.T, *dv.T, w[mi], w[mj], rad[mi], rad[mj], inv_m[mi],
                             inv_m[mj], typ[mi], typ[mj])
    u = pos[bi] - pos[bj]
    pb = contact.arc_pair_forces(table, *u.T, vel[bi], w[bi], vel[bj], w[bj], scene["normal"][bj],
                                 scene["curvature"][bj],
                                 *arc_lines(scene["curvature"][bj], scene["half_length"][bj]),
                                 rad[bi], inv_m[bi], typ[bi], typ[bj])
    forces, torques = np.zeros((len(rad), 2)), np.zeros(len(rad))
    energy = 0.0
    for p, pi, pj in ((pm, mi, mj), (pb, bi, bj)):
        np.add.at(forces, pi, np.column_stack([p.fx, p.fy]))
        np.add.at(forces, pj, -np.column_stack([p.fx, p.fy]))
        np.add.at(torques, pi, p.torque_i)
        np.add.at(torques, pj, p.torque_j)
        energy += float(p.energy.sum())
    return forces, torques, energy


def plugin_law(scene, table, platform):
    """The plugin's forces, torques and energy of the scene on ``platform``."""
    system = openmm.System()
    for m in scene["mass"]:
        system.addParticle(float(m))
    system.addForce(make_force(scene, table, CUTOFF))
    properties = {"Threads": "1"} if platform == "CPU" else {}
    context = openmm.Context(system, openmm.VerletIntegrator(1e-4),
                             openmm.Platform.getPlatformByName(platform), properties)
    set_state(context, scene)
    return evaluate(context)


#: Relative tolerance per pair (docs: 1e-12). The CPU platform gets float-exact positions.
RTOL = 1e-12


@pytest.mark.parametrize("tangential,rolling", COMBINATIONS)
@pytest.mark.parametrize("normal", contact.NORMAL_LAWS)
def test_transcription_matches_numpy_and_plugin(normal, tangential, rolling):
    """The transcribed laws against contact.pair_forces and the plugin on Reference and CPU, pair by
    pair at 1e-12 of the pair's force magnitude (torques: times the larger radius), and the elastic
    energy 2/5 k1 delta^(5/2) or 1/2 k_n delta^2 summed."""
    table = law_table(normal, tangential, rolling)
    scene, pairs = random_pairs(seed=contact.NORMAL_LAWS.index(normal) * 10
                                + COMBINATIONS.index((tangential, rolling)))
    ref_f, ref_m, ref_e, records = reference_scene(scene, table, pairs)
    check_coverage(table, records)
    results = {"numpy": numpy_law(scene, table, pairs)}
    for platform in ("Reference", "CPU"):
        results[platform] = plugin_law(scene, table, platform)
    for name, (f, m, e) in results.items():
        assert_per_pair(f, m, ref_f, ref_m, records, RTOL), name
        assert abs(e - ref_e) <= RTOL * ref_e, name


# ------------------------------------------------------------------------------------------------
# 2. Analytic solutions on the serial engine and the OpenMM CPU platform

#: A soft test material (as tests/engine_cases.py): contact times near 0.25 ms for 3 mm balls.
SOFT = contact.Material("soft", 70.0, 0.3, 7.8e-3)
GRAVITY = 9.80665e-3  # mm/ms^2


def engine(name, system, dt=None):
    """The serial engine or the OpenMM engine on the CPU platform, ABM4 PECE."""
    if name == "serial":
        return SerialEngine(system, "abm4_pece", dt, allow_unstable=dt is not None)
    return OpenMMEngine(system, "abm4_pece", dt, platform="CPU", allow_unstable=dt is not None)


ENGINES = ("serial", "openmm")


@pytest.mark.parametrize("name", ENGINES)
def test_linear_drag_decay(name):
    """A free ball under the fluid's linear drag alone (docs/model.md 6): m v' = -c_v m v and
    I omega' = -c_w I omega give v(t) = v0 exp(-c_v t), omega(t) = omega0 exp(-c_w t). At
    c dt = 2e-3 and 5e-3 ABM4 (3 midpoint start-up steps, local error (c dt)^3 / 6) is exact to
    about 1e-7; a drag law off by 1% of c would be 1e-2 off at c t = 1."""
    c_v, c_w, dt = 0.1, 0.25, 0.02
    v0, w0 = np.array([0.3, -0.2]), 0.4
    system = make_system([[0.0, 0.0]], [v0], 1.5, omega=[w0], gravity=(0.0, 0.0))
    system.drag_linear, system.drag_angular = c_v, c_w
    eng = engine(name, system, dt)
    for _ in range(8):
        eng.step(50)
        t = eng.time
        v, w = eng.velocities[0], eng.omega[0]
        assert np.abs(v - v0 * np.exp(-c_v * t)).max() < 3e-7 * np.abs(v0).max(), (t, v)
        assert abs(w - w0 * np.exp(-c_w * t)) < 3e-7 * w0, (t, w)
    assert t == pytest.approx(8.0)
    x = eng.positions[0]  # x(t) = v0 (1 - exp(-c_v t)) / c_v
    assert np.abs(x - v0 * (1 - np.exp(-c_v * t)) / c_v).max() < 1e-7 * np.abs(v0).max() * t


def rolling_ball(mu_r=0.2, v0=0.02, mu=0.5):
    """A soft 3 mm ball resting on a flat wall (one straight arc through the origin, R* = R) at
    its static overlap under gravity, rolling along +x at v0 (m/s) without slip.

    Returns the system, the lever arm a = R - delta/2 (mm), R* (mm) and delta (mm).
    """
    r = 1.5
    props = PairProperties(restitution=0.5, friction=mu, rolling_friction=mu_r)
    model = ContactModel("hertz_kuwabara_kono", "coulomb", "constant")
    walls = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]],
             "half_length": FLAT_WALL_HALF_LENGTH * r}
    system = make_system([[0.0, r]], [[v0, 0.0]], r, walls=walls, properties=props, model=model,
                         gravity=(0.0, -GRAVITY), material=SOFT)
    m = system.mass[0]
    r_star = r
    k1 = 4.0 / 3.0 * system.table.e_star[0, 1] * math.sqrt(r_star)
    delta = (m * GRAVITY / k1) ** (2.0 / 3.0)  # k1 delta^(3/2) = m g
    a = r - delta / 2.0
    system.positions[0, 1] = r - delta
    system.omega[0] = -v0 / a  # rolling: the contact point at rest, v_x + a omega = 0
    return system, a, r_star, delta


@pytest.mark.parametrize("name", ENGINES)
def test_rolling_resistance_stops_a_rolling_ball(name):
    """A ball rolling on a flat wall decelerates at the constant rate of the constant-torque model
    and stops at t_s = v0 / a_r after v0^2 / (2 a_r).

    Equations of motion (docs/model.md 2, 4, 5; wall j below, n = (0, 1), t = (-1, 0), the ball
    rolling along +x with omega < 0): the tangential force F_t along t gives m v_x' = -F_t, the
    torque on the ball I omega' = -a F_t + M_r with the lever arm a = R - delta/2 and
    M_r = -mu_r R* F_n sign(omega) = +mu_r R* F_n; vertically F_n = m g. Rolling without slip,
    v_x = -a omega (up to the constant slip u_t = F_t / (gamma_t m) that the regularised friction
    needs to carry F_t: its derivative vanishes), so v_x' = -a omega' and
        -I v_x' / a = -a (-m v_x') + M_r   =>   v_x' = -M_r a / (I + m a^2) = -a_r,
    a_r = mu_r R* m g a / (I + m a^2), for I = 2/5 m R^2 and a = R* = R: 5/7 mu_r g. The friction
    it needs, m a_r = 5/7 mu_r m g, is below mu m g (mu = 0.5, mu_r = 0.3): no slip. Without the
    rolling torque the ball would roll on at v0."""
    v0, mu_r = 0.02, 0.3
    system, a, r_star, delta = rolling_ball(mu_r, v0)
    m, inertia = system.mass[0], 0.4 * system.mass[0] * 1.5 ** 2
    a_r = mu_r * r_star * m * GRAVITY * a / (inertia + m * a * a)
    t_s, s_stop = v0 / a_r, v0 ** 2 / (2.0 * a_r)
    eng = engine(name, system)
    n_block = max(1, int(round(t_s / 200 / eng.dt)))
    t, x, vx, w = [], [], [], []
    while eng.time < 1.3 * t_s:
        eng.step(n_block)
        t.append(eng.time)
        x.append(eng.positions[0, 0])
        vx.append(eng.velocities[0, 0])
        w.append(eng.omega[0])
    t, x, vx, w = map(np.array, (t, x, vx, w))
    rolling = (t > 0.1 * t_s) & (t < 0.8 * t_s)
    slope, v_fit = np.polyfit(t[rolling], vx[rolling], 1)
    assert -slope == pytest.approx(a_r, rel=2e-3)
    assert v_fit == pytest.approx(v0, rel=2e-3)
    # still rolling (the contact point nearly at rest) while it decelerates
    assert np.abs(vx[rolling] + a * w[rolling]).max() < 1e-2 * v0
    # stopped: below 1% of v0 at 0.99 t_s (analytic), the distance v0^2 / (2 a_r)
    stop = np.flatnonzero(vx < 0.01 * v0)[0]
    t_stop = t[stop - 1] + (t[stop] - t[stop - 1]) * (vx[stop - 1] - 0.01 * v0) / \
        (vx[stop - 1] - vx[stop])
    assert t_stop == pytest.approx(0.99 * t_s, rel=5e-3)
    assert x[-1] == pytest.approx(s_stop, rel=5e-3)
    # at rest after the stop: the torque, reversed with sign(omega), chatters about omega = 0 by
    # about M_r dt / I a step (the constant-torque model's known limit), the ball creeps by ~1e-3 v0
    assert np.abs(vx[t > 1.1 * t_s]).max() < 3e-3 * v0
    assert np.abs(w[t > 1.1 * t_s]).max() < 3e-3 * v0 / a


def tsuji_restitution_ode(alpha):
    """Restitution of the Tsuji law from its dimensionless impact equation, integrated here.

    With x = delta / delta0, tau = t v / delta0 and k1 delta0^(5/2) = m* v^2, the impact
    m* delta'' = -max(0, k1 delta^(3/2) + alpha sqrt(m* k1) delta^(1/4) delta') becomes
    x'' = -max(0, x^(3/2) + alpha x^(1/4) x'), x(0) = 0, x'(0) = 1: no v left in it, so e is the
    same at every speed. The overlap closes (x = 0) with x' = -e; after the force vanishes the
    clamp keeps it at zero (x^(3/2) falls faster than x^(1/4)), a free flight.
    """
    def rhs(_, y):
        x = max(y[0], 0.0)
        return [y[1], -max(0.0, x ** 1.5 + alpha * x ** 0.25 * y[1])]

    def closed(_, y):
        return y[0]
    closed.terminal, closed.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], method="Radau", events=closed, rtol=1e-10,
                    atol=1e-12, first_step=1e-6)
    return -sol.y_events[0][0][1]


@pytest.mark.parametrize("name", ENGINES)
def test_tsuji_restitution_is_independent_of_speed(name):
    """A steel ball on a flat wall (R* = R) with the Tsuji law calibrated to e = 0.7: at 0.05,
    0.5 and 3 m/s the rebound speed over the impact speed equals the e of the dimensionless
    equation (:func:`tsuji_restitution_ode`, with the alpha of the pair table), at dt = t_c / 200
    of the fastest impact (to 3e-4); a Kuwabara-Kono law of that e at 0.5 m/s gives 0.79 at 0.05 m/s
    and 0.61 at 3 m/s."""
    r = 1.5
    walls = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]],
             "half_length": FLAT_WALL_HALF_LENGTH * r}
    model = ContactModel("hertz_tsuji", "none", "none")
    expected = None
    measured = []
    for speed in (0.05, 0.5, 3.0):
        system = make_system([[0.0, r]], [[0.0, -speed]], r, walls=walls, model=model,
                             properties=PairProperties(0.7, 0.0), gravity=(0.0, 0.0))
        alpha = system.table.damping[0, 1]
        if expected is None:
            expected = tsuji_restitution_ode(alpha)
        m, r_star = system.mass[0], r
        e_star = system.table.e_star[0, 1]
        t_c = 2.868 * (m ** 2 / (r_star * e_star ** 2 * 3.0)) ** 0.2
        dt = t_c / 200
        system.positions[0, 1] += 5.5 * dt * speed  # the onset between steps
        eng = engine(name, system, dt)
        run_impact(eng, 0, 1, settle_steps=5)
        v = eng.velocities[0]
        measured.append(v[1] / speed)
        assert abs(v[0]) < 1e-12 * speed
    assert expected == pytest.approx(0.7, abs=1e-4)  # the calibration it was built with
    assert measured == pytest.approx([expected] * 3, abs=3e-4)


# ------------------------------------------------------------------------------------------------
# 3. The overlap guard: the design speed and depth by hand, scenes above and below the limit

FLOOR = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]],
         "half_length": FLAT_WALL_HALF_LENGTH * 1.5}


def hand_e_star(material):
    """E* of two bodies of one material: 1/E* = 2 (1 - nu^2) / E."""
    return material.youngs_modulus / (2.0 * (1.0 - material.poisson_ratio ** 2))


def hand_depth(m, r, e_star, v):
    """OVERLAP_SAFETY x the head-on Hertz overlap of a ball (m, R) on a wall at v, clipped."""
    depth = 4.0 * (15.0 * m * v * v / (16.0 * e_star * math.sqrt(r))) ** 0.4
    return min(max(depth, 0.01 * r), 0.25 * r)


def test_design_speed_rules():
    """max(0.25 m/s, 2.5 x the fastest body's peak speed, 1.5 x the fastest medium at the start,
    and -- only where no body moves and there are two media or more -- sqrt(2 g h) over the media's
    extent h along gravity)."""
    assert (OVERLAP_SAFETY, OVERLAP_BOUNDS) == (4.0, (0.01, 0.25))
    still = [[0.0, 1.5], [4.0, 1.5]]
    assert design_speed(make_system(still, [[0, 0], [0, 0]], 1.5, walls=FLOOR)) == 0.25
    # free fall over 10 mm under g: sqrt(2 9.80665e-3 10) = 0.4429 m/s
    tall = [[0.0, 1.5], [4.0, 11.5]]
    dem = make_system(tall, [[0, 0], [0, 0]], 1.5, walls=FLOOR, gravity=(0.0, -GRAVITY))
    assert design_speed(dem) == pytest.approx(math.sqrt(2 * GRAVITY * 10.0), rel=1e-12)
    # a tilted gravity: the extent along it, (8, 6) . (-0.6, -0.8) = -9.6 mm
    dem = make_system([[0.0, 0.0], [8.0, 6.0]], [[0, 0], [0, 0]], 1.5, walls=FLOOR,
                      gravity=(-3e-3, -4e-3))
    assert design_speed(dem) == pytest.approx(math.sqrt(2 * 5e-3 * 9.6), rel=1e-12)
    # one medium: no fall
    dem = make_system([[0.0, 11.5]], [[0, 0]], 1.5, walls=FLOOR, gravity=(0.0, -GRAVITY))
    assert design_speed(dem) == 0.25
    # a moving body: 2.5 a w (a = 0.5 mm at 50 Hz: 0.157 m/s), the fall left out
    shaker = MotionLaw(translation=(Harmonic(0.05, (0.0, 0.5)),))
    dem = make_system(tall, [[0, 0], [0, 0]], 1.5, walls=FLOOR, gravity=(0.0, -GRAVITY),
                      motions=[shaker])
    assert design_speed(dem) == pytest.approx(2.5 * 0.5 * 2 * math.pi * 0.05, rel=1e-12)
    # a fast medium at the start: 1.5 |v| = 1.5 x 0.5
    dem = make_system(tall, [[0.3, -0.4], [0, 0]], 1.5, walls=FLOOR, gravity=(0.0, -GRAVITY),
                      motions=[shaker])
    assert design_speed(dem) == pytest.approx(0.75, rel=1e-12)


@pytest.mark.parametrize("material,speed,regime", [
    (contact.MATERIALS["steel"], 0.0, "low"), (SOFT, 0.0, "within"), (SOFT, 1.0, "high")])
def test_design_overlap_hertz(material, speed, regime):
    """(15 m v^2 / (16 E* sqrt(R)))^(2/5) x 4 for the heaviest medium (R_max: media of 1 and
    1.5 mm) at the design speed, clipped at 1% and 25% of R_max: steel at rest is below the clip,
    soft at rest within, soft at 1 m/s (design 1.5 m/s) above."""
    dem = make_system([[0.0, 1.0], [4.0, 1.5]], [[0.0, -speed], [0, 0]], [1.0, 1.5], walls=FLOOR,
                      material=material)
    v = max(0.25, 1.5 * speed)
    m = 4.0 / 3.0 * math.pi * 1.5 ** 3 * material.density
    raw = 4.0 * (15.0 * m * v * v / (16.0 * hand_e_star(material) * math.sqrt(1.5))) ** 0.4
    assert {"low": raw < 0.015, "within": 0.015 < raw < 0.375, "high": raw > 0.375}[regime]
    assert design_overlap(dem) == pytest.approx(hand_depth(m, 1.5, hand_e_star(material), v),
                                                rel=1e-12)


def test_design_overlap_linear():
    """Linear law: 4 v sqrt(m / k_n) (the largest overlap of an undamped linear impact) with the
    softest k_n of the media's type pairs: here the media pair's, calibrated for m* = m/2 and so
    half the wall pair's (m* = m)."""
    dem = make_system([[0.0, 1.5], [4.0, 1.5]], [[0.0, -0.4], [0, 0]], 1.5, walls=FLOOR,
                      model=ContactModel("linear", "none"), material=SOFT,
                      properties=PairProperties(0.8, 0.0), linear_contact_time=0.3)
    m = 4.0 / 3.0 * math.pi * 1.5 ** 3 * SOFT.density
    k_n = min(dem.table.k_n[0, 0], dem.table.k_n[0, 1])
    assert dem.table.k_n[0, 0] == pytest.approx(0.5 * dem.table.k_n[0, 1], rel=1e-12)
    depth = 4.0 * 0.6 * math.sqrt(m / k_n)
    assert 0.015 < depth < 0.375
    assert design_overlap(dem) == pytest.approx(depth, rel=1e-12)


def pressed_ball(fraction_of_radius):
    """A soft ball at rest pressed into a flat wall by ``fraction_of_radius`` x R."""
    r = 1.5
    return make_system([[0.0, r - fraction_of_radius * r]], [[0.0, 0.0]], r, walls=FLOOR,
                       material=SOFT, model=ContactModel("hertz", "none"))


def test_guard_on_the_initial_overlap():
    """At rest the limit is the contact search's depth, 4 x the Hertz overlap at 0.25 m/s over R
    (0.075, below OVERLAP_LIMIT): a ball 2% deeper stops the engine at its start, with the message
    that names the overlapping start; 2% shallower runs."""
    m = 4.0 / 3.0 * math.pi * 1.5 ** 3 * SOFT.density
    e_star = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus * 2)
    limit = hand_depth(m, 1.5, e_star, 0.25) / 1.5  # R* = R: a flat wall
    assert 0.05 < limit < OVERLAP_LIMIT
    eng = engine("openmm", pressed_ball(0.98 * limit))
    assert eng.overlap_limit == pytest.approx(limit, rel=1e-12)
    eng.step(10)
    worst = 1.02 * limit
    with pytest.raises(GuardError, match=(
            rf"^initial state: an overlap of {worst:.3g} of the particle radius exceeds the limit "
            rf"{limit:.3g}; the start is overlapping: place the media apart")):
        engine("openmm", pressed_ball(worst))


def test_guard_during_an_impact():
    """A fast impact: the design speed 1.5 v makes the search depth clip at 25% of R, so the limit
    is OVERLAP_LIMIT (10% of R). The elastic head-on overlap (15 m v^2 / (16 E* sqrt(R*)))^(2/5)
    reaches 0.1 R at v_lim; at 0.97 v_lim the impact runs through, at 1.03 v_lim the engine stops
    with the message saying that the default time step resolves the contact: the overlap is the
    soft ball's, not the time step's."""
    r = 1.5
    m = 4.0 / 3.0 * math.pi * r ** 3 * SOFT.density
    r_star = r                                      # a flat wall
    e_star = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus * 2)
    v_lim = math.sqrt((OVERLAP_LIMIT * r) ** 2.5 * 16.0 * e_star * math.sqrt(r_star) / (15.0 * m))
    for factor, stops in ((0.97, False), (1.03, True)):
        speed = factor * v_lim
        system = make_system([[0.0, r]], [[0.0, -speed]], r, walls=FLOOR, material=SOFT,
                             model=ContactModel("hertz", "none"))
        eng = engine("openmm", system)
        assert eng.overlap_limit == OVERLAP_LIMIT
        n = int(round(1.0 / eng.dt))  # 1 ms at most, one step a time, until the ball is off
        if not stops:
            for _ in range(n):
                eng.step(1)
                if eng.positions[0, 1] > r:
                    break
            assert eng.velocities[0, 1] == pytest.approx(speed, rel=1e-3)
            continue
        with pytest.raises(GuardError, match=(
                r"^an overlap of 0\.1\d* of the particle radius at step \d+ \(t = [0-9.e-]+ ms\) "
                r"exceeds the limit 0\.1: the time step dt = [0-9.e-]+ ms is 0\.02 of the shortest "
                r"contact time [0-9.e-]+ ms, the default 0\.02 of it or less, so it resolves the "
                r"contacts and is not the likely cause: the media press this deep")):
            for _ in range(n):
                eng.step(1)
        assert eng.time < 0.5
