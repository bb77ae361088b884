"""The contact law and its calibration against analytic and published results."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibro_openmm import contact as c
from vibro_openmm.errors import UserError

STEEL = c.MATERIALS["steel"]


def steel_pair(radius=1.5):
    m = c.sphere_mass(radius, STEEL.density)
    return m / 2, radius / 2, c.effective_modulus(STEEL, STEEL)


def hertz_impact(m, r, e_star, v, damping=lambda d, dd: 0.0):
    """Independent brute-force integration of a head-on impact: (restitution, duration, max overlap)."""
    k1 = 4.0 / 3.0 * e_star * np.sqrt(r)

    def rhs(_, y):
        d = max(y[0], 0.0)
        f = max(k1 * d ** 1.5 + damping(d, y[1]), 0.0)
        return [y[1], -f / m]

    def out(_, y):
        return y[0]
    out.terminal, out.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [1e-300, v], events=out, rtol=1e-12, atol=1e-16, max_step=1e-4,
                    dense_output=True)
    t_end = sol.t_events[0][0]
    tt = np.linspace(0, t_end, 20001)
    return -sol.y_events[0][0][1] / v, t_end, sol.sol(tt)[0].max()


def test_effective_values():
    al = c.MATERIALS["aluminium_2024"]
    e = c.effective_modulus(STEEL, al)
    assert e == pytest.approx(1 / ((1 - 0.3 ** 2) / 2.1e5 + (1 - 0.33 ** 2) / 7.2e4))
    assert c.effective_radius(1.0, np.inf) == 1.0
    assert c.effective_radius(2.0, 2.0) == pytest.approx(1.0)
    assert c.sphere_mass(1.5, 7.8e-3) == pytest.approx(4 / 3 * np.pi * 3.375 * 7.8e-3)


def test_hertz_estimates_match_integration():
    m, r, es = steel_pair()
    for v in (0.1, 1.0, 5.0):
        _, t_num, d_num = hertz_impact(m, r, es, v)
        assert c.hertz_contact_time(m, r, es, v) == pytest.approx(t_num, rel=2e-4)
        assert c.hertz_max_overlap(m, r, es, v) == pytest.approx(d_num, rel=1e-6)


def test_kuwabara_kono_calibration_and_speed_dependence():
    m, r, es = steel_pair()
    a = c.kuwabara_kono_a(0.8, m, r, es, 0.5)
    k1 = c.hertz_stiffness(es, r)
    e_num = hertz_impact(m, r, es, 0.5, lambda d, dd: 1.5 * a * k1 * np.sqrt(d) * dd)[0]
    assert e_num == pytest.approx(0.8, abs=2e-6)
    assert c.kuwabara_kono_restitution(a, m, r, es, 2.0) < 0.8 < \
        c.kuwabara_kono_restitution(a, m, r, es, 0.1)


def test_kuwabara_kono_small_dissipation_expansion():
    """Schwager & Poeschel, PRE 57 (1998) 650: e = 1 - C1 b rho^(2/5) v^(1/5) + C2 (...)^2.

    Their damping term is rho b xi^(1/2) xi' (rho = k1/m*), so b = 3/2 A in the convention of
    docs/model.md (k2 = 3/2 A k1).
    """
    m, r, es = steel_pair()
    rho = c.hertz_stiffness(es, r) / m
    v = 1.0
    for a in (1e-6, 1e-5):  # C1, C2 are published to 6 digits: tolerance 1e-5 x
        x = 1.5 * a * rho ** 0.4 * v ** 0.2
        expected = 1 - 1.15344 * x + 0.79826 * x ** 2
        assert c.kuwabara_kono_restitution(a, m, r, es, v) == pytest.approx(expected, abs=1e-5 * x + 5 * x ** 3)


def test_tsuji_restitution_is_speed_independent():
    m, r, es = steel_pair()
    alpha = c.tsuji_alpha(0.7)
    k1 = c.hertz_stiffness(es, r)
    for v in (0.1, 1.0, 5.0):
        damp = lambda d, dd: alpha * np.sqrt(m * k1) * d ** 0.25 * dd
        assert hertz_impact(m, r, es, v, damp)[0] == pytest.approx(0.7, abs=2e-6)


def test_linear_clamped_solution_against_integration():
    m = 0.01
    k_n = c.linear_stiffness(0.6, 0.02, m)
    zeta = c.linear_zeta(0.6)
    cn = 2 * zeta * np.sqrt(m * k_n)

    def rhs(_, y):
        d = max(y[0], 0.0)
        return [y[1], -max(k_n * d + cn * y[1], 0.0) / m]

    def out(_, y):
        return y[0]
    out.terminal, out.direction = True, -1
    sol = solve_ivp(rhs, (0, 1), [1e-300, 1.0], events=out, rtol=1e-12, atol=1e-15, max_step=1e-5)
    assert -sol.y_events[0][0][1] == pytest.approx(0.6, rel=1e-6)
    assert sol.t_events[0][0] == pytest.approx(0.02, rel=1e-6)
    # the clamp matters: the unclamped textbook e = exp(-zeta pi / sqrt(1 - zeta^2)) differs
    assert np.exp(-zeta * np.pi / np.sqrt(1 - zeta ** 2)) != pytest.approx(0.6, rel=1e-2)


def test_bad_values_are_refused_with_the_field_name():
    with pytest.raises(UserError, match="restitution"):
        c.PairProperties(restitution=1.5)
    with pytest.raises(UserError, match="contact.normal"):
        c.ContactModel(normal="hooke")
    with pytest.raises(UserError, match="poisson_ratio"):
        c.Material("x", 1e5, 0.7, 1e-3)


def random_pairs(rng, n, table_types=2):
    return dict(dx=rng.normal(size=n), dy=rng.normal(size=n), dvx=rng.normal(size=n),
                dvy=rng.normal(size=n), omega_i=rng.normal(size=n), omega_j=rng.normal(size=n),
                r_i=rng.uniform(0.8, 1.2, n), r_j=rng.uniform(0.8, 1.2, n),
                inv_m_i=rng.uniform(50, 100, n), inv_m_j=rng.uniform(50, 100, n),
                type_i=rng.integers(0, table_types, n), type_j=rng.integers(0, table_types, n))


@pytest.mark.parametrize("normal", c.NORMAL_LAWS)
def test_pair_forces_conserve_momentum_and_angular_momentum(normal):
    model = c.ContactModel(normal=normal, tangential="coulomb", rolling="constant")
    mats = [STEEL, c.MATERIALS["aluminium_2024"]]
    props = c.PairProperties(0.7, 0.4, 0.05)
    table = c.build_pair_table(mats, lambda i, j: props, model, 0.01, 0.5, 1.0)
    rng = np.random.default_rng(1)
    p = random_pairs(rng, 4000)
    f = c.pair_forces(table, **p)
    touching = f.delta > 0
    assert touching.sum() > 500
    # torque about the origin with r_i = (dx, dy), r_j = 0: orbital r_i x F + spins, per pair
    total = p["dx"] * f.fy - p["dy"] * f.fx + f.torque_i + f.torque_j
    assert np.abs(total).max() < 1e-12 * max(1.0, np.abs(f.fx).max())
    assert np.all(f.fn >= 0) and np.all(f.fn[~touching] == 0)
    # the normal force repels: F . n >= 0
    assert np.all(f.fx * p["dx"] + f.fy * p["dy"] >= -1e-12)


def test_friction_opposes_slip_and_is_capped():
    model = c.ContactModel(normal="hertz", tangential="coulomb")
    table = c.build_pair_table([STEEL], lambda i, j: c.PairProperties(1.0, 0.3), model, 0.01, 0.5, 1.0)
    rng = np.random.default_rng(2)
    p = random_pairs(rng, 2000, 1)
    f = c.pair_forces(table, **p)
    assert np.all(f.ft * f.u_t <= 0)
    assert np.all(np.abs(f.ft) <= 0.3 * f.fn + 1e-15)
