"""Materials, pair properties and the contact law: the one definition every engine follows.

The laws, their parameters, units and sources are in ``docs/model.md``. This module holds

* :class:`Material`, :class:`PairProperties` and :class:`ContactModel` (the names of the normal,
  tangential and rolling sub-models, as LAMMPS ``pair granular`` composes them);
* the Hertz estimates (contact time, maximum overlap) and the default time step;
* the calibration of the damping constants from a restitution coefficient (Kuwabara-Kono A,
  Tsuji alpha, linear zeta and k_n) by the dimensionless impact equations;
* :class:`PairTable`, the per type-pair parameters, and the vectorised force law of media pairs
  (:func:`pair_forces`) and of media on boundary arcs (:func:`arc_pair_forces`).

Units: mm, ms, g; forces N, stresses MPa, energies mJ, velocities m/s.
"""

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .errors import UserError
from .geometry.arcs import arc_contact, arc_radius

NORMAL_LAWS = ("hertz", "hertz_kuwabara_kono", "hertz_tsuji", "linear")
TANGENTIAL_LAWS = ("none", "coulomb")
ROLLING_LAWS = ("none", "constant")

#: Default time step as a fraction of the shortest contact time (docs/model.md, "Time step").
DEFAULT_DT_FRACTION = 1.0 / 50.0
#: Default regularisation of Coulomb friction: gamma_t = GAMMA_T_CONTACTS / t_c.
GAMMA_T_CONTACTS = 10.0


def _require(name, value, ok, allowed):
    if not ok:
        raise UserError(f"{name} = {value!r} is not allowed: {allowed}")


@dataclass(frozen=True)
class Material:
    """An isotropic elastic-plastic material.

    Parameters
    ----------
    name : str
    youngs_modulus : float
        E, MPa.
    poisson_ratio : float
        nu, dimensionless, in (-1, 0.5).
    density : float
        rho, g/mm^3 (steel 7.8e-3).
    yield_stress : float
        sigma_y, MPa (used by the technology models).
    hardness : float
        Brinell/Vickers-type hardness as a pressure, MPa (used by the technology models).
    """

    name: str
    youngs_modulus: float
    poisson_ratio: float
    density: float
    yield_stress: float = 0.0
    hardness: float = 0.0

    def __post_init__(self):
        _require(f"material {self.name}: youngs_modulus_mpa", self.youngs_modulus,
                 self.youngs_modulus > 0, "give a positive modulus in MPa (steel: 2.1e5)")
        _require(f"material {self.name}: poisson_ratio", self.poisson_ratio,
                 -1.0 < self.poisson_ratio < 0.5, "use a value between -1 and 0.5 (steel: 0.3)")
        _require(f"material {self.name}: density", self.density, self.density > 0,
                 "give a positive density (steel: 7800 kg/m^3)")
        _require(f"material {self.name}: yield_stress_mpa", self.yield_stress,
                 self.yield_stress >= 0, "give a non-negative stress in MPa")
        _require(f"material {self.name}: hardness_mpa", self.hardness, self.hardness >= 0,
                 "give a non-negative hardness in MPa")

    @property
    def reduced_modulus(self):
        """E / (1 - nu^2), MPa."""
        return self.youngs_modulus / (1.0 - self.poisson_ratio ** 2)


#: Built-in materials (handbook values; yield stress and hardness as used by the technology models).
MATERIALS = {
    # bearing steel balls (ShKh15 / AISI 52100, hardened): HRC 62 ~ 7.5 GPa Vickers
    "steel": Material("steel", 2.1e5, 0.30, 7.8e-3, 1650.0, 7500.0),
    # D16T / 2024-T3 aluminium alloy, the wing-rib material: HB 120 ~ 1.2 GPa
    "aluminium_2024": Material("aluminium_2024", 7.2e4, 0.33, 2.78e-3, 345.0, 1200.0),
    # VT6 / Ti-6Al-4V: HV 340 ~ 3.3 GPa
    "titanium_ti6al4v": Material("titanium_ti6al4v", 1.14e5, 0.34, 4.43e-3, 880.0, 3300.0),
    # 30KhGSA / AISI 4130 structural steel, annealed
    "steel_4130": Material("steel_4130", 2.05e5, 0.29, 7.85e-3, 460.0, 2000.0),
}


@dataclass(frozen=True)
class PairProperties:
    """Properties of a contact between two materials.

    Parameters
    ----------
    restitution : float
        Coefficient of normal restitution e in (0, 1] at the reference speed (1: elastic).
    friction : float
        Coulomb friction coefficient mu >= 0.
    rolling_friction : float
        Rolling resistance coefficient mu_r >= 0 (dimensionless; torque mu_r R* F_n).
    """

    restitution: float = 0.8
    friction: float = 0.3
    rolling_friction: float = 0.0

    def __post_init__(self):
        _require("restitution", self.restitution, 0.0 < self.restitution <= 1.0,
                 "use a value in (0, 1]; 1 is elastic")
        _require("friction", self.friction, self.friction >= 0.0, "use a value >= 0")
        _require("rolling_friction", self.rolling_friction, self.rolling_friction >= 0.0,
                 "use a value >= 0")


@dataclass(frozen=True)
class ContactModel:
    """Names of the normal, tangential and rolling sub-models (docs/model.md sections 3-5)."""

    normal: str = "hertz_kuwabara_kono"
    tangential: str = "coulomb"
    rolling: str = "none"

    def __post_init__(self):
        _require("contact.normal", self.normal, self.normal in NORMAL_LAWS, f"one of {NORMAL_LAWS}")
        _require("contact.tangential", self.tangential, self.tangential in TANGENTIAL_LAWS,
                 f"one of {TANGENTIAL_LAWS}")
        _require("contact.rolling", self.rolling, self.rolling in ROLLING_LAWS,
                 f"one of {ROLLING_LAWS}")

    def to_state(self):
        """The model's names (checkpoints): rebuild with :meth:`from_state`."""
        return {"normal": self.normal, "tangential": self.tangential, "rolling": self.rolling}

    @classmethod
    def from_state(cls, state):
        """The model of a :meth:`to_state` (the names checked as the constructor checks them)."""
        return cls(str(state["normal"]), str(state["tangential"]), str(state["rolling"]))

    @property
    def is_hertz(self):
        """True for the three Hertz laws."""
        return self.normal != "linear"

    @property
    def has_damping(self):
        """True when the normal law dissipates (every law but plain ``hertz``)."""
        return self.normal != "hertz"


# --------------------------------------------------------------------------------------------
# Effective values and Hertz estimates


def effective_modulus(a, b):
    """E* with 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b, MPa."""
    return 1.0 / (1.0 / a.reduced_modulus + 1.0 / b.reduced_modulus)


def effective_radius(r_i, r_j):
    """R* = R_i R_j / (R_i + R_j), mm (``np.inf`` for r_j gives r_i: a flat wall)."""
    r_i, r_j = np.broadcast_arrays(np.asarray(r_i, float), np.asarray(r_j, float))
    flat = np.isinf(r_j)
    return np.where(flat, r_i, r_i * r_j / (r_i + np.where(flat, 0.0, r_j)))


def sphere_mass(radius, density):
    """m = 4/3 pi R^3 rho, g."""
    return 4.0 / 3.0 * np.pi * np.asarray(radius, float) ** 3 * density


def hertz_stiffness(e_star, r_star):
    """k1 = 4/3 E* sqrt(R*), N/mm^1.5."""
    return 4.0 / 3.0 * e_star * np.sqrt(r_star)


def hertz_contact_time(m_star, r_star, e_star, speed):
    """Duration of an elastic Hertz impact, ms: 2.868 (m*^2 / (R* E*^2 v))^(1/5) (Johnson 1985, 11.2)."""
    return 2.868 * (m_star ** 2 / (r_star * e_star ** 2 * speed)) ** 0.2


def hertz_max_overlap(m_star, r_star, e_star, speed):
    """Largest overlap of an elastic Hertz impact, mm: (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)."""
    return (15.0 * m_star * speed ** 2 / (16.0 * e_star * np.sqrt(r_star))) ** 0.4


def default_time_step(contact_time, fraction=DEFAULT_DT_FRACTION):
    """Default time step, ms: ``fraction`` of the shortest contact time (default 1/50)."""
    return float(np.min(contact_time)) * fraction


# --------------------------------------------------------------------------------------------
# Calibration by the dimensionless impact equations.
# Scaled overlap x = delta/delta0 and time tau = t v/delta0 with k1 delta0^(5/2) = m* v^2 (Hertz) or
# tau = omega0 t, delta0 = v/omega0 (linear). The impact starts at x = 0, x' = 1; the force is
# clamped at zero (no tension), so the contact ends in free flight once the force vanishes.


def _impact(rhs_force, t_max=20.0):
    """Integrate x'' = -max(0, f(x, x')) from (0, 1); return (restitution, scaled overlap duration)."""

    def rhs(_, y):
        return [y[1], -rhs_force(max(y[0], 0.0), y[1])]

    def force_zero(_, y):
        return rhs_force(max(y[0], 0.0), y[1]) if y[1] < 0 else 1.0

    force_zero.terminal, force_zero.direction = True, -1
    sol = solve_ivp(rhs, (0.0, t_max), [0.0, 1.0], events=force_zero, rtol=1e-11, atol=1e-13,
                    method="DOP853")
    if not sol.t_events[0].size:
        raise RuntimeError("impact did not end: damping too strong for a rebound")
    tau_f = sol.t_events[0][0]
    x_f, v_f = sol.y_events[0][0]
    return -v_f, tau_f + max(x_f, 0.0) / -v_f


@lru_cache(maxsize=256)
def kuwabara_kono_restitution_scaled(beta):
    """e(beta) for x'' = -x^(3/2) - beta x^(1/2) x' (beta = 3/2 A v / delta0)."""
    return _impact(lambda x, v: x ** 1.5 + beta * np.sqrt(x) * v)[0]


@lru_cache(maxsize=256)
def tsuji_restitution(alpha):
    """Restitution of the Tsuji law for damping constant alpha (independent of impact speed)."""
    return _impact(lambda x, v: x ** 1.5 + alpha * x ** 0.25 * v)[0]


def _invert(function, target, lo, hi, name):
    if not function(hi) < target < function(lo):
        raise UserError(f"restitution {target} cannot be reached by the {name} law; use a value "
                        f"between {function(hi):.3f} and {function(lo):.3f}")
    return brentq(lambda p: function(p) - target, lo, hi, xtol=1e-13, rtol=1e-12)


def tsuji_alpha(restitution):
    """alpha(e) of the Tsuji damping eta = alpha sqrt(m* k1) delta^(1/4) (0 for e = 1)."""
    if restitution >= 1.0:
        return 0.0
    return _invert(tsuji_restitution, restitution, 0.0, 4.0, "hertz_tsuji")


def hertz_scale(m_star, r_star, e_star, speed):
    """Overlap scale delta0 = (m* v^2 / k1)^(2/5), mm, of the dimensionless Hertz impact."""
    return (m_star * speed ** 2 / hertz_stiffness(e_star, r_star)) ** 0.4


def kuwabara_kono_a(restitution, m_star, r_star, e_star, speed):
    """Dissipative constant A, ms, giving restitution ``e`` at impact speed ``speed`` (m/s)."""
    if restitution >= 1.0:
        return 0.0
    beta = _invert(kuwabara_kono_restitution_scaled, restitution, 0.0, 6.0, "hertz_kuwabara_kono")
    return beta * hertz_scale(m_star, r_star, e_star, speed) / (1.5 * speed)


def kuwabara_kono_restitution(a, m_star, r_star, e_star, speed):
    """Restitution of the Kuwabara-Kono law with constant A (ms) at impact speed ``speed``."""
    return kuwabara_kono_restitution_scaled(1.5 * a * speed / hertz_scale(m_star, r_star, e_star,
                                                                          speed))


def linear_impact(zeta):
    """(restitution, omega0 * contact duration) of the clamped linear spring-dashpot.

    x'' = -x - 2 zeta x': the force x + 2 zeta x' first vanishes at omega_d tau_f = pi -
    atan(2 zeta omega_d / (1 - 2 zeta^2)) (omega_d = sqrt(1 - zeta^2)); the particle then leaves
    with speed -x'(tau_f) and the overlap closes after a further x(tau_f)/|x'(tau_f)|
    (Schwager & Poeschel, Phys. Rev. E 77 (2008) 051304). Valid for zeta < 1/sqrt(2).
    """
    if not 0.0 <= zeta < 1.0 / np.sqrt(2.0):
        raise ValueError("zeta must lie in [0, 1/sqrt(2))")
    wd = np.sqrt(1.0 - zeta ** 2)
    tau_f = (np.pi - np.arctan2(2.0 * zeta * wd, 1.0 - 2.0 * zeta ** 2)) / wd
    decay = np.exp(-zeta * tau_f)
    x = decay * np.sin(wd * tau_f) / wd
    v = decay * (np.cos(wd * tau_f) - zeta / wd * np.sin(wd * tau_f))
    return -v, tau_f + x / -v


def linear_zeta(restitution):
    """Damping ratio zeta giving restitution ``e`` for the clamped linear law."""
    if restitution >= 1.0:
        return 0.0
    return _invert(lambda z: linear_impact(z)[0], restitution, 0.0, 1.0 / np.sqrt(2.0) - 1e-9,
                   "linear")


def linear_stiffness(restitution, contact_time, m_star):
    """k_n, N/mm, so that the clamped linear law has overlap duration ``contact_time`` (ms)."""
    tau = linear_impact(linear_zeta(restitution))[1]
    return m_star * (tau / contact_time) ** 2


# --------------------------------------------------------------------------------------------
# Pair table


@dataclass
class PairTable:
    """Per type-pair contact parameters, arrays of shape (T, T), symmetric.

    Attributes
    ----------
    model : ContactModel
    e_star : ndarray
        Effective modulus E*, MPa.
    damping : ndarray
        A (ms) for ``hertz_kuwabara_kono``, alpha for ``hertz_tsuji``, zeta for ``linear``, 0 else.
    k_n : ndarray
        Linear stiffness, N/mm (``linear`` only, else 0).
    mu, gamma_t, mu_r : ndarray
        Friction coefficient, friction regularisation (1/ms), rolling resistance coefficient.
    contact_time : ndarray
        Contact time at the reference speed of each pair, ms (for time steps and reports).
    """

    model: ContactModel
    e_star: np.ndarray
    damping: np.ndarray
    k_n: np.ndarray
    mu: np.ndarray
    gamma_t: np.ndarray
    mu_r: np.ndarray
    contact_time: np.ndarray = field(default=None)

    @property
    def n_types(self):
        """Number of material types T."""
        return self.e_star.shape[0]

    _ARRAYS = ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r", "contact_time")

    def to_state(self):
        """The table as its model's names and (T, T) arrays (copies; checkpoints): rebuild with
        :meth:`from_state`."""
        out = {"model": self.model.to_state()}
        out.update({k: None if getattr(self, k) is None else np.array(getattr(self, k))
                    for k in self._ARRAYS})
        return out

    @classmethod
    def from_state(cls, state):
        """The table of a :meth:`to_state`."""
        return cls(model=ContactModel.from_state(state["model"]),
                   **{k: None if state[k] is None else np.array(state[k], dtype=float)
                      for k in cls._ARRAYS})


def build_pair_table(materials, properties, model, m_star_ref, r_star_ref, speed_ref,
                     linear_contact_time=None, gamma_t=None):
    """Derive the per type-pair parameters from materials and pair properties.

    Parameters
    ----------
    materials : sequence of Material
        One per type index.
    properties : callable or mapping
        ``properties(i, j)`` or ``properties[(i, j)]`` -> PairProperties for types i <= j.
    model : ContactModel
    m_star_ref, r_star_ref : array_like (T, T)
        Reference effective mass (g) and radius (mm) of each type pair: the calibration of
        Kuwabara-Kono A and linear k_n and the contact time are made for this pair size.
        Entries of pairs that never touch may be ``nan``.
    speed_ref : float
        Reference impact speed, m/s.
    linear_contact_time : float, optional
        Contact time of the linear law, ms; default: the Hertz contact time of the pair.
    gamma_t : float, optional
        Friction regularisation, 1/ms; default ``GAMMA_T_CONTACTS / contact_time`` per pair.
    """
    n = len(materials)
    get = properties if callable(properties) else (lambda i, j: properties[(i, j)])
    m_ref = np.broadcast_to(np.asarray(m_star_ref, float), (n, n))
    r_ref = np.broadcast_to(np.asarray(r_star_ref, float), (n, n))
    names = ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r", "contact_time")
    out = {k: np.zeros((n, n)) for k in names}
    for i in range(n):
        for j in range(i, n):
            p = get(i, j)
            es = effective_modulus(materials[i], materials[j])
            m, r = m_ref[i, j], r_ref[i, j]
            values = dict(e_star=es, mu=p.friction, mu_r=p.rolling_friction)
            if np.isfinite(m) and np.isfinite(r):
                tc = hertz_contact_time(m, r, es, speed_ref)
                if model.normal == "hertz_kuwabara_kono":
                    values["damping"] = kuwabara_kono_a(p.restitution, m, r, es, speed_ref)
                elif model.normal == "hertz_tsuji":
                    values["damping"] = tsuji_alpha(p.restitution)
                elif model.normal == "linear":
                    tc = linear_contact_time if linear_contact_time is not None else tc
                    values["damping"] = linear_zeta(p.restitution)
                    values["k_n"] = linear_stiffness(p.restitution, tc, m)
                values["contact_time"] = tc
                values["gamma_t"] = gamma_t if gamma_t is not None else GAMMA_T_CONTACTS / tc
            else:
                values["contact_time"] = np.nan
            for key, v in values.items():
                out[key][i, j] = out[key][j, i] = v
    return PairTable(model=model, **out)


def moduli_stretch(normal, factor):
    """Factor on every time of a binary impact when the moduli are scaled by ``factor``.

    The impact equations of each normal law, with the damping calibrated to the same restitution,
    are invariant when time is stretched by factor^(-2/5) (Hertz laws: k1 ~ E*, A ~ t) or
    factor^(-1/2) (``linear``: k_n ~ factor); overlaps grow by the stretch, forces shrink by it
    (the impulse F t is the momentum change), the velocities and works are unchanged.
    """
    return float(factor) ** (-0.5 if normal == "linear" else -0.4)


def softened_table(table, factor):
    """The pair table with E* (and linear k_n) scaled by ``factor``, restitution kept.

    Contact times scale by :func:`moduli_stretch`; the Kuwabara-Kono A (a time) and the friction
    rate gamma_t scale with them, so that the restitution at the reference speed and the number of
    contact times friction needs stay the same: a binary impact of the softened table is the real
    one with time and overlap stretched and forces divided by the stretch.
    """
    stretch = moduli_stretch(table.model.normal, factor)
    damping = table.damping * stretch if table.model.normal == "hertz_kuwabara_kono" else \
        table.damping
    return replace(table, e_star=table.e_star * factor, k_n=table.k_n * factor, damping=damping,
                   gamma_t=table.gamma_t / stretch, contact_time=table.contact_time * stretch)


def real_moduli_events(events, scale, normal):
    """Contact events of a run at the moduli x ``scale`` as the real moduli give them, mm, ms, N.

    By the similarity of :func:`moduli_stretch` (exact for a binary impact of every law, friction
    and rolling resistance included; gravity during the contact is neglected): the peak force
    f_max times the stretch, the duration and the largest overlap delta_max divided by it; the
    approach speeds v_n, v_t and the works w_n, w_t unchanged (docs/model.md, "Softened moduli").

    Parameters
    ----------
    events : ndarray of vibro_openmm.events.EVENT_DTYPE
    scale : float
        ``contact.stiffness_scale`` of the run, in (0, 1]; 1 returns ``events`` itself.
    normal : str
        The normal law.

    Returns
    -------
    ndarray of vibro_openmm.events.EVENT_DTYPE
    """
    if scale == 1.0 or not len(events):
        return events
    stretch = moduli_stretch(normal, scale)
    out = events.copy()
    out["f_max"] *= stretch
    out["duration"] /= stretch
    out["delta_max"] /= stretch
    return out


# --------------------------------------------------------------------------------------------
# The force law


@dataclass
class PairForces:
    """Result of :func:`pair_forces`, arrays over pairs.

    fx, fy: force on i (N), its opposite acts on j; torque_i, torque_j: z torques (N mm);
    fn: normal force magnitude (N, >= 0); ft: tangential force along t (N); nx, ny: unit normal n
    from j to i; delta: overlap (mm, negative when apart); u_n, u_t: normal and tangential
    relative velocity of the contact points (m/s); energy: elastic energy of the pair (mJ).
    """

    fx: np.ndarray
    fy: np.ndarray
    torque_i: np.ndarray
    torque_j: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    delta: np.ndarray
    u_n: np.ndarray
    u_t: np.ndarray
    energy: np.ndarray


def pair_forces(table, dx, dy, dvx, dvy, omega_i, omega_j, r_i, r_j, inv_m_i, inv_m_j,
                type_i, type_j):
    """Contact forces and torques of media pairs (i, j): docs/model.md sections 2-5.

    Parameters
    ----------
    table : PairTable
    dx, dy : array_like
        r_i - r_j, mm.
    dvx, dvy : array_like
        v_i - v_j, m/s.
    omega_i, omega_j : array_like
        Angular velocities, rad/ms.
    r_i, r_j : array_like
        Radii, mm.
    inv_m_i, inv_m_j : array_like
        Inverse masses, 1/g.
    type_i, type_j : array_like of int
        Material type indices.

    Returns
    -------
    PairForces
    """
    dx, dy = np.asarray(dx, float), np.asarray(dy, float)
    r_i, r_j = np.asarray(r_i, float), np.asarray(r_j, float)
    d = np.sqrt(dx * dx + dy * dy)
    delta = r_i + r_j - d
    touch = delta > 0.0
    dpos = np.where(touch, delta, 0.0)
    safe_d = np.where(d > 0.0, d, 1.0)
    nx, ny = dx / safe_d, dy / safe_d
    a_i, a_j = r_i - 0.5 * dpos, r_j - 0.5 * dpos
    spin = a_i * np.asarray(omega_i, float) + a_j * np.asarray(omega_j, float)
    inv_m = np.asarray(inv_m_i, float) + np.asarray(inv_m_j, float)
    m_star = 1.0 / np.where(inv_m > 0.0, inv_m, np.inf)
    law = _pair_law(table, nx, ny, delta, touch, np.asarray(dvx, float), np.asarray(dvy, float),
                    spin, r_i * r_j / (r_i + r_j), m_star, type_i, type_j, omega_i, omega_j)
    fn, ft, m_r = law[0], law[1], law[5]
    return PairForces(fx=fn * nx - ft * ny, fy=fn * ny + ft * nx, torque_i=-a_i * ft + m_r,
                      torque_j=-a_j * ft - m_r, fn=fn, ft=ft, nx=nx, ny=ny, delta=delta,
                      u_n=law[2], u_t=law[3], energy=law[4])


def arc_pair_forces(table, ux, uy, v_i, omega_i, v_j, omega_j, normal_j, curvature_j,
                    start_j, end_j, r_i, inv_m_i, type_i, type_j):
    """Contact forces and torques of media i on boundary arcs j: docs/model.md 2a and 2-5.

    Parameters
    ----------
    table : PairTable
    ux, uy : array_like
        x_i - P_j, mm.
    v_i : array_like (K, 2)
        Velocity of ball i, m/s.
    omega_i : array_like
        Angular velocity of ball i, rad/ms.
    v_j : array_like (K, 2)
        The body's velocity at P_j, m/s.
    omega_j : array_like
        The body's angular velocity, rad/ms.
    normal_j : array_like (K, 2)
        n_j at the time of the state.
    curvature_j : array_like
        kappa_j, 1/mm.
    start_j, end_j : array_like (K, 4)
        The arcs' joint lines (:mod:`~vibro_openmm.geometry.arcs`).
    r_i, inv_m_i : array_like
        Ball radius (mm) and inverse mass (1/g).
    type_i, type_j : array_like of int

    Returns
    -------
    PairForces
        torque_j is the torque on the pseudo-particle about P_j, N mm; delta is -1 where the arc
        does not touch the ball.
    """
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    r_i = np.asarray(r_i, float)
    normal_j, v_i, v_j = (np.reshape(np.asarray(x, float), (-1, 2)) for x in (normal_j, v_i, v_j))
    touch, delta, nx, ny = arc_contact(ux, uy, normal_j[:, 0], normal_j[:, 1], curvature_j,
                                       start_j, end_j, r_i)
    delta = np.where(touch, delta, -1.0)
    a_i = r_i - 0.5 * np.where(touch, delta, 0.0)
    # the contact point x_i - a_i N relative to P_j, and the body's velocity there
    cx, cy = ux - a_i * nx, uy - a_i * ny
    w_j = np.asarray(omega_j, float)
    dvx, dvy = v_i[:, 0] - (v_j[:, 0] - w_j * cy), v_i[:, 1] - (v_j[:, 1] + w_j * cx)
    m_star = 1.0 / np.where(np.asarray(inv_m_i, float) > 0.0, inv_m_i, np.inf)
    law = _pair_law(table, nx, ny, delta, touch, dvx, dvy, a_i * np.asarray(omega_i, float),
                    arc_radius(r_i, curvature_j), m_star, type_i, type_j, omega_i, omega_j)
    fn, ft, m_r = law[0], law[1], law[5]
    fx, fy = fn * nx - ft * ny, fn * ny + ft * nx
    return PairForces(fx=fx, fy=fy, torque_i=-a_i * ft + m_r, torque_j=-(cx * fy - cy * fx) - m_r,
                      fn=fn, ft=ft, nx=nx, ny=ny, delta=delta, u_n=law[2], u_t=law[3],
                      energy=law[4])


def _pair_law(table, nx, ny, delta, touch, dvx, dvy, spin, r_star, m_star, type_i, type_j,
              omega_i, omega_j):
    """The normal, tangential and rolling laws of touching pairs (docs/model.md 3-5).

    ``dvx, dvy`` is the relative velocity of the contact points without the spin term, which is
    ``spin`` (m/s) along t = (-n_y, n_x). Returns (F_n, F_t, u_n, u_t, elastic energy, rolling
    torque on i), zeros where not ``touch``.
    """
    model = table.model
    tx, ty = -ny, nx
    ux, uy = dvx - spin * tx, dvy - spin * ty
    u_n, u_t = ux * nx + uy * ny, ux * tx + uy * ty
    dpos = np.where(touch, delta, 0.0)
    ti, tj = np.asarray(type_i, int), np.asarray(type_j, int)
    if model.is_hertz:
        k1 = hertz_stiffness(table.e_star[ti, tj], r_star)
        root = np.sqrt(dpos)
        elastic = k1 * dpos * root
        energy = 0.4 * elastic * dpos
        if model.normal == "hertz_kuwabara_kono":
            damp = -1.5 * table.damping[ti, tj] * k1 * root * u_n
        elif model.normal == "hertz_tsuji":
            damp = -table.damping[ti, tj] * np.sqrt(m_star * k1) * np.sqrt(root) * u_n
        else:
            damp = 0.0
    else:
        k_n = table.k_n[ti, tj]
        elastic = k_n * dpos
        energy = 0.5 * elastic * dpos
        damp = -2.0 * table.damping[ti, tj] * np.sqrt(m_star * k_n) * u_n
    fn = np.where(touch, np.maximum(elastic + damp, 0.0), 0.0)
    if model.tangential == "coulomb":
        ft = -np.minimum(table.mu[ti, tj] * fn, table.gamma_t[ti, tj] * m_star * np.abs(u_t)) \
            * np.sign(u_t)
        ft = np.where(touch, ft, 0.0)
    else:
        ft = np.zeros_like(fn)
    m_r = np.zeros_like(fn)
    if model.rolling == "constant":
        m_r = -table.mu_r[ti, tj] * r_star * fn * np.sign(np.asarray(omega_i) - np.asarray(omega_j))
    return fn, ft, u_n, u_t, np.where(touch, energy, 0.0), m_r
