"""Motion laws: analytic velocities and accelerations against finite differences and closed forms."""

import numpy as np
import pytest

from vibro_openmm.motion import Harmonic, MotionLaw, RotationHarmonic, ramp_factor


def law():
    return MotionLaw(centre=(1.0, -2.0),
                     translation=(Harmonic(0.03, (2.0, 1.0), (np.pi / 2, 0.0)),
                                  Harmonic(0.06, (0.0, 0.5), (0.0, 0.3))),
                     rotation=(RotationHarmonic(0.03, 0.05, 0.2),))


def test_derivatives_match_finite_differences():
    m, X, h = law(), np.array([[3.0, 4.0], [-1.0, 0.5], [1.0, -2.0]]), 1e-4
    for t in (0.0, 3.7, 12.1):
        v_fd = (m.position(X, t + h) - m.position(X, t - h)) / (2 * h)
        a_fd = (m.velocity(X, t + h) - m.velocity(X, t - h)) / (2 * h)
        np.testing.assert_allclose(m.velocity(X, t), v_fd, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(m.acceleration(X, t), a_fd, rtol=1e-7, atol=1e-9)


def test_circular_motion_has_constant_speed_and_radius():
    a, f = 2.0, 0.03
    m = MotionLaw(translation=(Harmonic(f, (a, a), (np.pi / 2, 0.0)),))
    t = np.linspace(0, 100, 37)
    d = np.array([m.displacement(ti) for ti in t])
    v = np.array([m.velocity(np.zeros((1, 2)), ti)[0] for ti in t])
    np.testing.assert_allclose(d[0], 0.0, atol=1e-15)  # every body starts at its body frame
    np.testing.assert_allclose(np.hypot(*(d - [-a, 0.0]).T), a, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(*v.T), a * 2 * np.pi * f, rtol=1e-12)
    assert m.peak_speed() == pytest.approx(np.hypot(a, a) * 2 * np.pi * f)


def test_rest_and_rotation_about_centre():
    assert MotionLaw().is_fixed and not law().is_fixed and law().rotates
    m = MotionLaw(centre=(1.0, 1.0), rotation=(RotationHarmonic(0.01, 0.3),))
    np.testing.assert_allclose(m.position([[2.0, 1.0]], 0.0), [[2.0, 1.0]])
    t = 25.0  # quarter period: theta = 0.3
    p = m.position([[2.0, 1.0], [1.0, 1.0]], t)
    np.testing.assert_allclose(p[0], [1 + np.cos(0.3), 1 + np.sin(0.3)], rtol=1e-12)
    np.testing.assert_allclose(p[1], [1.0, 1.0])
    np.testing.assert_allclose(m.rotate([[1.0, 0.0]], t)[0], [np.cos(0.3), np.sin(0.3)])


# ------------------------------------------------------------------------------------------
# the ramp (MotionLaw.ramp, scene key ramp_ms)

RAMP = 40.0  # ms: 1.2 periods of the 30 Hz harmonic


def _smoothstep(t, ramp):
    """s, s', s'' written out as the polynomials of the docs (not the Horner form of the code)."""
    tau = min(max(t / ramp, 0.0), 1.0)
    s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    ds = (30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4) / ramp
    dds = (60 * tau - 180 * tau ** 2 + 120 * tau ** 3) / ramp ** 2
    return s, ds, dds


def ramped_law(ramp=RAMP):
    return MotionLaw(centre=(1.0, -2.0),
                     translation=(Harmonic(0.03, (2.0, 1.0), (np.pi / 2, 0.0)),
                                  Harmonic(0.06, (0.0, 0.5), (0.0, 0.3))),
                     rotation=(RotationHarmonic(0.03, 0.05, 0.2),), ramp=ramp)


def test_ramped_harmonic_matches_the_analytic_formula():
    """A circular 2 mm 30 Hz motion ramped over 40 ms: d = s a sin, d' = s' a sin + s a w cos,
    d'' = s'' a sin + 2 s' a w cos - s a w^2 sin, the body at its body-frame point at t = 0."""
    a, f = np.array([2.0, 2.0]), 0.03
    p, w = np.array([np.pi / 2, 0.0]), 2 * np.pi * 0.03
    m = MotionLaw(translation=(Harmonic(f, tuple(a), tuple(p)),), ramp=RAMP)
    X = np.zeros((1, 2))
    for t in (0.0, 1e-3, 7.0, 20.0, 33.3, RAMP, 55.0):
        s, ds, dds = _smoothstep(t, RAMP)
        sin, cos = a * np.sin(w * t + p), a * w * np.cos(w * t + p)
        np.testing.assert_allclose(m.position(X, t)[0], s * sin, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(m.velocity(X, t)[0], ds * sin + s * cos, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(m.acceleration(X, t)[0], dds * sin + 2 * ds * cos - s * w * w * sin,
                                   rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(m.velocity(X, 0.0), 0.0)      # no velocity jump at the start
    np.testing.assert_array_equal(m.acceleration(X, 0.0), 0.0)
    unramped = MotionLaw(translation=m.translation)
    assert np.hypot(*unramped.velocity(X, 0.0)[0]) == pytest.approx(0.377, abs=1e-3)
    for t in (RAMP, 61.0, 100.0):  # full amplitude after the ramp; the unramped law subtracts
        # its d(0) = a sin(p) = (2, 0) to start at the body frame, the ramped one has d(0) = 0
        np.testing.assert_allclose(m.velocity(X, t), unramped.velocity(X, t), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(m.position(X, t) - unramped.position(X, t), [[2.0, 0.0]],
                                   atol=1e-14)


def test_ramped_derivatives_match_finite_differences_across_the_ramp():
    m, X, h = ramped_law(), np.array([[3.0, 4.0], [-1.0, 0.5], [1.0, -2.0]]), 1e-4
    for t in (h, 0.3, 5.0, 19.7, 20.0, 31.0, RAMP - 2 * h, RAMP, RAMP + 2 * h, 47.3):
        v_fd = (m.position(X, t + h) - m.position(X, t - h)) / (2 * h)
        a_fd = (m.velocity(X, t + h) - m.velocity(X, t - h)) / (2 * h)
        np.testing.assert_allclose(m.velocity(X, t), v_fd, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(m.acceleration(X, t), a_fd, rtol=1e-6, atol=1e-8)
        w_fd = (m.angle(t + h) - m.angle(t - h)) / (2 * h)
        assert m.angular_velocity(t) == pytest.approx(w_fd, rel=1e-7, abs=1e-12)
        w2_fd = (m.angular_velocity(t + h) - m.angular_velocity(t - h)) / (2 * h)
        assert m.angular_acceleration(t) == pytest.approx(w2_fd, rel=1e-6, abs=1e-10)


def test_ramp_is_continuous_at_its_end_and_starts_at_rest():
    m, X, e = ramped_law(), np.array([[3.0, 4.0], [1.0, -2.0]]), 1e-9
    for quantity in (m.position, m.velocity, m.acceleration):
        np.testing.assert_allclose(quantity(X, RAMP - e), quantity(X, RAMP + e), rtol=1e-7, atol=1e-8)
    np.testing.assert_array_equal(m.position(X, 0.0), X)
    np.testing.assert_array_equal(m.velocity(X, 0.0), 0.0)
    np.testing.assert_array_equal(m.acceleration(X, 0.0), 0.0)
    assert m.angle(0.0) == m.angular_velocity(0.0) == m.angular_acceleration(0.0) == 0.0
    # the ramp shapes the amplitude: half of it at mid-ramp
    assert ramp_factor(RAMP / 2, RAMP)[0] == pytest.approx(0.5, abs=1e-15)
    assert ramp_factor(RAMP, RAMP) == (1.0, 0.0, 0.0) and ramp_factor(5.0, 0.0) == (1.0, 0.0, 0.0)


def test_ramp_keeps_the_peak_speed_and_rejects_bad_values():
    m = MotionLaw(translation=(Harmonic(0.03, (2.0, 2.0), (np.pi / 2, 0.0)),), ramp=2 / 0.03)
    assert m.peak_speed() == MotionLaw(translation=m.translation).peak_speed()
    t = np.linspace(0.0, 2 / 0.03, 4001)
    speeds = [np.hypot(*m.velocity(np.zeros((1, 2)), ti)[0]) for ti in t]
    accelerations = [np.hypot(*m.acceleration(np.zeros((1, 2)), ti)[0]) for ti in t]
    assert max(speeds) <= m.peak_speed() * (1 + 1e-12)
    assert max(accelerations) <= m.peak_acceleration() * (1 + 1e-12)
    short = MotionLaw(translation=m.translation, ramp=0.2 / 0.03)  # a fifth of a period
    t = np.linspace(0.0, 0.2 / 0.03, 4001)
    assert max(np.hypot(*short.velocity(np.zeros((1, 2)), ti)[0]) for ti in t) <= short.peak_speed()
    assert short.peak_speed() > m.peak_speed()
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="ramp"):
            MotionLaw(ramp=bad)
