"""Tests of vibro_openmm.technology: exact statistics of synthetic event streams, models by hand."""

import numpy as np
import pytest
from engine_cases import arc_fields

from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import (QUANTITIES, SegmentStatistics, finnie_angle_function,
                                           histogram_quantile)


def _segments(m=4):
    return SegmentTable(segment=np.arange(10, 10 + m), body=np.array([0, 0, 1, 1])[:m],
                        midpoint=np.column_stack([np.arange(m), np.zeros(m)]),
                        normal=np.tile([0.0, 1.0], (m, 1)), s=np.arange(m) + 0.5,
                        length=np.array([1.0, 2.0, 0.5, 4.0])[:m])


def _stream(n, rng, dyadic=False, centres=False):
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["segment"] = rng.integers(10, 14, n)
    ev["body"] = np.where(ev["segment"] < 12, 0, 1)
    ev["particle"] = rng.integers(0, 3, n)
    ev["t_start"] = np.sort(rng.uniform(0, 100.0, n))
    if dyadic:   # values whose float sums are exact in any order
        ev["v_n"] = (QUANTITIES[0].centres[rng.integers(0, 60, n)] if centres
                     else rng.integers(0, 128, n) / 64.0)
        ev["v_t"] = rng.integers(-64, 64, n) / 64.0
        ev["f_max"] = rng.integers(1, 1024, n) / 8.0
        ev["duration"] = rng.integers(1, 64, n) / 4096.0
        ev["w_n"] = rng.integers(0, 64, n) / 1024.0
        ev["w_t"] = rng.integers(0, 64, n) / 1024.0
    else:
        ev["v_n"] = rng.uniform(0, 2.0, n)
        ev["v_t"] = rng.normal(0, 0.5, n)
        ev["f_max"] = rng.lognormal(2, 1, n)
        ev["duration"] = rng.lognormal(-4, 0.5, n)
        ev["w_n"] = rng.uniform(0, 1e-3, n)
        ev["w_t"] = rng.uniform(0, 1e-3, n)
    return ev


MASS = np.array([0.125, 0.25, 0.5])
RADIUS = np.array([1.0, 1.5, 2.0])


def _stats(events, blocks=1, **kw):
    st = SegmentStatistics(_segments(), MASS, RADIUS, **kw)
    for block in np.array_split(events, blocks):
        st.update(block, t_now=100.0)
    return st


def test_counts_rates_means_exact():
    seg = _segments()
    ev = np.zeros(6, dtype=EVENT_DTYPE)
    ev["segment"] = [10, 10, 10, 11, 13, 13]
    ev["particle"] = [0, 1, 2, 0, 0, 0]
    ev["v_n"] = [1.0, 2.0, 3.0, 0.5, 0.01, 1.0]
    ev["v_t"] = [0.0, -2.0, 0.0, 0.5, 0.0, 0.0]
    ev["w_t"] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    ev["t_start"] = [1, 2, 3, 4, 5, 6]
    st = SegmentStatistics(seg, MASS, RADIUS, min_speed=0.1)
    st.update(ev, t_now=10.0)
    tab = st.segment_table()
    np.testing.assert_array_equal(tab["count"], [3, 1, 0, 1])
    np.testing.assert_array_equal(tab["contacts"], [3, 1, 0, 2])
    np.testing.assert_allclose(tab["rate"], [0.3, 0.1, 0.0, 0.1])
    np.testing.assert_allclose(tab["rate_density"], [0.3, 0.05, 0.0, 0.025])
    np.testing.assert_allclose(tab["mean_v_n"][[0, 1, 3]], [2.0, 0.5, 1.0])
    assert np.isnan(tab["mean_v_n"][2]) and np.isnan(tab["median_v_n"][2])
    # energy 1/2 m v_n^2: (0.0625 + 0.5 + 2.25) mJ on segment 10 over 10 ms and 1 mm
    np.testing.assert_allclose(tab["energy_flux"][0], (0.0625 + 0.5 + 2.25) / 10.0)
    np.testing.assert_allclose(tab["mean_angle"][[0, 1]], [(90 + 45 + 90) / 3, 45.0])
    np.testing.assert_allclose(tab["slip_work"], [6.0, 4.0, 0.0, 11.0])   # slow contacts count
    np.testing.assert_allclose(tab["slip_power_density"], [0.6, 0.2, 0.0, 11.0 / 40.0])
    body = st.body_table()
    np.testing.assert_array_equal(body["count"], [4, 1])
    np.testing.assert_allclose(body["rate_density"], [4 / 30.0, 1 / 45.0])
    np.testing.assert_allclose(body["mean_v_n"], [6.5 / 4, 1.0])


def test_percentiles_exact_at_bin_centres_and_within_a_bin():
    rng = np.random.default_rng(1)
    for q in QUANTITIES:
        counts = np.zeros((1, q.n_bins), dtype=np.int64)
        vals = q.centres[rng.integers(0, len(q.centres), 101)]
        b = np.searchsorted(q.edges, vals, side="right")
        np.add.at(counts[0], b, 1)
        for p in (0.5, 0.9):
            exact = np.quantile(vals, p, method="inverted_cdf")
            got = histogram_quantile(counts, q, p, vals.min(keepdims=True), vals.max(keepdims=True))
            assert got[0] == exact, (q.name, p)
        # arbitrary values: the error is below the width of the bin that holds the exact quantile
        vals = rng.uniform(q.edges[0], q.edges[-1], 57)
        counts[:] = 0
        np.add.at(counts[0], np.searchsorted(q.edges, vals, side="right"), 1)
        for p in (0.5, 0.9):
            exact = np.quantile(vals, p, method="inverted_cdf")
            got = histogram_quantile(counts, q, p, vals.min(keepdims=True), vals.max(keepdims=True))
            k = np.searchsorted(q.edges, exact, side="right")
            assert abs(got[0] - exact) <= q.edges[k] - q.edges[k - 1]


def test_percentiles_of_stream_equal_numpy():
    rng = np.random.default_rng(2)
    ev = _stream(3000, rng, dyadic=True, centres=True)
    tab = _stats(ev).segment_table()
    for row, seg in enumerate(range(10, 14)):
        vn = ev["v_n"][ev["segment"] == seg]
        assert tab["median_v_n"][row] == np.quantile(vn, 0.5, method="inverted_cdf")
        assert tab["p90_v_n"][row] == np.quantile(vn, 0.9, method="inverted_cdf")
        assert tab["count"][row] == len(vn)
        assert tab["max_v_n"][row] == vn.max()


def test_overflow_quantile_is_exact_extreme():
    seg = _segments(1)
    ev = np.zeros(3, dtype=EVENT_DTYPE)
    ev["segment"] = 10
    ev["v_n"] = [20.0, 30.0, 40.0]        # beyond the last edge (10 m/s)
    st = SegmentStatistics(seg, 1.0, 1.0)
    st.update(ev, t_now=1.0)
    tab = st.segment_table()
    assert tab["median_v_n"][0] == 40.0 and tab["p90_v_n"][0] == 40.0


@pytest.mark.parametrize("dyadic", [True, False])
def test_blockwise_equals_all_at_once(dyadic):
    rng = np.random.default_rng(3)
    ev = _stream(5000, rng, dyadic=dyadic)
    one = _stats(ev, 1, series_dt=7.0, t_start=5.0)
    many = _stats(ev, 37, series_dt=7.0, t_start=5.0)
    a, b = one.segment_table(), many.segment_table()
    for name in a:
        exact = name.startswith(("count", "contacts", "median", "p90", "max"))
        if exact or (dyadic and not name.startswith(("sum_dent", "sum_finnie", "mean_angle"))):
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
        else:
            np.testing.assert_allclose(a[name], b[name], rtol=1e-12, err_msg=name)
    for name in one.histograms:
        np.testing.assert_array_equal(one.histograms[name], many.histograms[name])
    sa, sb = one.time_series(), many.time_series()
    np.testing.assert_array_equal(sa["count"], sb["count"])
    assert sa["count"].sum() == (ev["t_start"] >= 5.0).sum()
    t = ev["t_start"][ev["t_start"] >= 5.0]
    np.testing.assert_array_equal(sa["count"].sum(axis=0),
                                  np.bincount(((t - 5.0) // 7.0).astype(int)))


def test_finnie_angle_function():
    # K = 2: shallow branch up to tan(alpha) = 1/3; maximum at tan(2 alpha) = K/3 ... by hand:
    a = np.degrees(np.arctan(1 / 3))
    f_shallow = np.sin(2 * np.radians(a)) - 3 * np.sin(np.radians(a)) ** 2
    f_steep = 2 * np.cos(np.radians(a)) ** 2 / 6
    assert f_shallow == pytest.approx(f_steep)          # continuous at the branch point
    assert f_steep == pytest.approx(0.3)                # cos^2 = 0.9 -> 2*0.9/6
    assert finnie_angle_function(90.0) == pytest.approx(0.0, abs=1e-15)
    assert finnie_angle_function(0.0) == 0.0
    # the maximum of sin 2a - 3 sin^2 a is at tan 2a = 2/3
    amax = 0.5 * np.degrees(np.arctan(2 / 3))
    grid = np.linspace(0, 90, 90001)
    assert grid[np.argmax(finnie_angle_function(grid))] == pytest.approx(amax, abs=2e-3)


# ---------------------------------------------------------------- technology models, by hand
from vibro_openmm.contact import MATERIALS  # noqa: E402
from vibro_openmm.technology import models  # noqa: E402


def test_dent_by_hand():
    # W = 1 mJ, R = 2 mm, H_d = 1000 MPa: h = sqrt(1 / (2000 pi)) = 0.0126157 mm
    h = models.dent_depth(1.0, 2.0, 1000.0)
    assert h == pytest.approx(0.01261566, rel=1e-6)
    assert np.pi * 2.0 * h ** 2 * 1000.0 == pytest.approx(1.0)     # Tabor: H_d V = W
    assert models.dent_diameter(h, 2.0) == pytest.approx(0.449280, rel=1e-5)


def test_avrami_by_hand_and_against_random_dents():
    assert models.avrami_coverage(0.01, 100.0) == pytest.approx(1 - np.exp(-1))
    assert models.time_to_coverage(0.01, 0.98) == pytest.approx(np.log(50) / 0.01)
    # Boolean model: discs of radius 0.05 at random centres on a periodic unit square
    rng = np.random.default_rng(4)
    n, r = 400, 0.05
    centres = rng.uniform(0, 1, (n, 2))
    g = (np.arange(200) + 0.5) / 200
    px, py = np.meshgrid(g, g)
    pts = np.column_stack([px.ravel(), py.ravel()])
    d = np.abs(pts[:, None, :] - centres[None])
    d = np.minimum(d, 1 - d)
    covered = ((d ** 2).sum(-1) < r * r).any(axis=1).mean()
    expected = models.avrami_coverage(n * np.pi * r * r, 1.0)      # J t = dent area per area
    assert covered == pytest.approx(expected, abs=0.03)


def test_roughness_constant_and_mixture():
    u = np.linspace(-1, 1, 2_000_001)
    y = 1.0 - u ** 2                                  # parabolic dent profile, depth 1
    assert np.mean(np.abs(y - y.mean())) == pytest.approx(models.RA_PER_DEPTH, rel=1e-5)
    assert models.roughness(1.6e-3, 0.01, 0.0) == pytest.approx(1.6e-3)
    # dents deeper than the initial profile (Rt = 6.4 um < 10 um) replace it
    assert models.roughness(1.6e-3, 0.01, 1.0) == pytest.approx(0.01 * 4 / (9 * np.sqrt(3)))
    assert models.roughness(0.0, 1e-4, 1.0) == pytest.approx(1e-4 * models.RA_PER_DEPTH)


def _triangle_wave(x, rt, wavelength):
    """Heights of a triangular profile, 0 at the valleys, rt at the peaks."""
    phase = np.mod(x / wavelength, 1.0)
    return rt * (1.0 - 2.0 * np.abs(phase - 0.5))


def test_truncated_ra_against_a_sampled_profile():
    ra0 = 3.2e-3
    rt = 4 * ra0
    x = np.linspace(0.0, 10.0, 2_000_001)
    y = _triangle_wave(x, rt, 1.0)
    assert np.mean(np.abs(y - y.mean())) == pytest.approx(ra0, rel=1e-5)     # Ra = Rt/4
    for d in (0.0, 0.1 * rt, 0.37 * rt, 0.8 * rt, rt, 2 * rt):
        yc = np.minimum(y, rt - min(d, rt))
        assert models.truncated_ra(ra0, d) == pytest.approx(np.mean(np.abs(yc - yc.mean())),
                                                            rel=1e-4, abs=1e-12)


def test_flattening_depth_is_tabors_volume_taken_from_the_peaks():
    """A ball pressed into a fine triangular profile by d displaces Tabor's dent volume pi R h^2."""
    ra0, r = 3.2e-3, 1.5
    rt = 4 * ra0
    for h in (1e-5, 2.5e-4, 2.5e-3):
        d = models.flattening_depth(ra0, h)
        a = np.sqrt(2 * r * d)                            # footprint radius of the flattening
        x = np.linspace(-a, a, 2_000_001)
        y = _triangle_wave(x, rt, a / 40)                 # feed marks along y, 40 under the ball
        # the ball's lowest point is d below the peaks; excess e of the profile over the ball
        # along x, then exactly along y: integral of max(e - y^2 / 2R, 0) = (4/3) e sqrt(2 R e)
        e = np.maximum(y - (rt - d) - x ** 2 / (2 * r), 0.0)
        volume = np.sum(4.0 / 3.0 * e * np.sqrt(2 * r * e)) * (x[1] - x[0])
        assert volume == pytest.approx(np.pi * r * h * h, rel=0.01)
        assert d > h


def test_roughness_of_shallow_dents_keeps_the_initial_profile():
    """Full coverage by dents much shallower than the profile barely changes Ra (the old mixture
    rule sent Ra to RA_PER_DEPTH h: 0.003 um from 3.2 um on the CPU demo)."""
    ra0 = 3.2e-3
    x = np.linspace(0.0, 10.0, 2_000_001)
    y = _triangle_wave(x, 4 * ra0, 1.0)
    for h in (1e-5, 2.5e-4, 2.5e-3):
        d = models.flattening_depth(ra0, h)
        yc = np.minimum(y, 4 * ra0 - d)
        expected = max(np.mean(np.abs(yc - yc.mean())), models.RA_PER_DEPTH * h)
        assert models.roughness(ra0, h, 1.0) == pytest.approx(expected, rel=1e-4)
    assert models.roughness(ra0, 1e-5, 1.0) > 0.999 * ra0
    assert models.roughness(ra0, 2.5e-3, 1.0) < 0.6 * ra0    # 1 m/s dents of 2.5 um smooth it
    h = 4 * ra0 / np.sqrt(3)                                  # from here on the dents replace it
    assert models.truncated_ra(ra0, models.flattening_depth(ra0, h)) == pytest.approx(0, abs=1e-12)
    assert models.roughness(ra0, 1.5 * h, 1.0) == pytest.approx(models.RA_PER_DEPTH * 1.5 * h)


def test_hertz_contact_matches_impact_solution():
    # ball impact at v on a rigid-ish flat: delta_max = (15 m v^2 / (16 E* sqrt R))^(2/5),
    # F_max = 4/3 E* sqrt(R) delta_max^1.5, a = sqrt(R delta_max)
    e_star, r, m, v = 1.15e5, 1.5, 0.11, 0.5
    dmax = (15 * m * v * v / (16 * e_star * np.sqrt(r))) ** 0.4
    fmax = 4 / 3 * e_star * np.sqrt(r) * dmax ** 1.5
    a, p0 = models.hertz_contact(fmax, r, e_star)
    assert a == pytest.approx(np.sqrt(r * dmax), rel=1e-12)
    assert p0 == pytest.approx(2 * e_star * a / (np.pi * r), rel=1e-12)


def test_axis_stresses_against_johnson():
    # Johnson 1985 sec. 3.4: at the surface sigma_z = -p0, sigma_r = -(1 + 2 nu)/2 p0; the largest
    # shear on the axis is 0.31 p0 at z = 0.48 a (nu = 0.3); yield first at p0 = 1.60 Y.
    sr, sz = models.axis_stresses(np.array([0.0]), 0.3)
    assert sz[0] == -1.0 and sr[0] == pytest.approx(-0.8)
    z = np.linspace(0, 2, 200001)
    sr, sz = models.axis_stresses(z, 0.3)
    k = np.argmax(np.abs(sr - sz))
    assert np.abs(sr - sz)[k] / 2 == pytest.approx(0.31, abs=0.005)
    assert z[k] == pytest.approx(0.48, abs=0.01)
    y = 100.0
    onset = 1.0 / np.abs(sr - sz)[k]                  # p0 / Y at first yield
    assert onset == pytest.approx(1.60, abs=0.02)
    assert models.plastic_depth(0.99 * onset * y, y, 0.3)[0] == 0.0
    assert models.plastic_depth(1.01 * onset * y, y, 0.3)[0] == pytest.approx(z[k], abs=0.1)
    zp = models.plastic_depth(5 * y, y, 0.3)[0]
    srp, szp = models.axis_stresses(np.array([zp]), 0.3)
    assert abs(srp - szp)[0] * 5 * y == pytest.approx(y, rel=1e-9)
    assert zp > 1.0


def test_residual_stress_by_hand():
    y, nu = 300.0, 0.3
    # surface: |sigma_r - sigma_z| = (1 - 2 nu)/2 p0 = 0.2 p0
    assert models.residual_stress_profile(np.zeros(1), 3 * y, y, nu)[0] == 0.0   # 0.6 Y < Y
    s = models.residual_stress_profile(np.zeros(1), 10 * y, y, nu)[0]            # excess = Y
    assert s == pytest.approx(-(1.3 / 2.1) * y)
    assert models.residual_stress_profile(np.zeros(1), 100 * y, y, nu)[0] == -y  # capped at Y


def test_peak_residual_stress_below_the_surface():
    """Just past first yield (p0 = 1.7 Y > 1.6 Y) the surface stays elastic (0.2 p0 < Y) but the
    layer below yields: the peak sits where the on-axis von Mises stress peaks, 0.62 p0 at
    z = 0.48 a (Johnson 1985, sec. 3.4/6.2; nu = 0.3), with the value of the formula of
    docs/technology.md 4.4 there, and agrees with a dense scan of the profile over 0..z_p."""
    y, nu = 300.0, 0.3
    p0 = 1.7 * y
    stress, zeta = models.peak_residual_stress(p0, y, nu)
    assert models.residual_stress_profile(np.zeros(1), p0, y, nu)[0] == 0.0      # surface
    assert zeta[0] == pytest.approx(0.48, abs=0.005)
    # Johnson's rounded 0.62 (+-0.005) moves the excess by 0.005 p0 at most
    assert stress[0] == pytest.approx(-(1.3 / 2.1) * (0.62 * p0 - y), abs=(1.3 / 2.1) * 0.005 * p0)
    zp = models.plastic_depth(p0, y, nu)[0]
    z = np.linspace(0.0, zp, 400001)
    profile = models.residual_stress_profile(z, np.array([p0]), y, nu)[0]
    k = np.argmin(profile)
    assert stress[0] < 0 and stress[0] == pytest.approx(profile[k], rel=1e-9)
    assert zeta[0] == pytest.approx(z[k], abs=2 * (z[1] - z[0]))
    sr, sz = models.axis_stresses(z[k], nu)
    assert stress[0] == pytest.approx(-(1.3 / 2.1) * (abs(sr - sz) * p0 - y), rel=1e-6)
    # elastic contact: no layer; far past yield: bounded by Y
    assert models.peak_residual_stress(1.55 * y, y, nu)[0][0] == 0.0
    assert models.peak_residual_stress(1.55 * y, y, nu)[1][0] == 0.0
    assert models.peak_residual_stress(5 * y, y, nu)[0][0] == -y
    # through evaluate: the force whose Hertz p0 is 1.7 Y on aluminium 2024 under a 1.5 mm ball
    part, media = MATERIALS["aluminium_2024"], MATERIALS["steel"]
    ti = models.TechnologyInputs(part=part, media=media, media_radius=1.5, processing_time=6e4,
                                 target_residual_stress=1.0)
    p0 = 1.7 * part.yield_stress
    a = np.pi * p0 * 1.5 / (2 * ti.e_star)
    table = {"count": np.array([40]), "length": np.array([1.0]),
             "sum_dent_depth_moment": np.ones(1), "sum_dent_diameter_moment": np.ones(1),
             "sum_dent_area_moment": np.ones(1),
             "p90_f_max": np.array([2 * np.pi * a * a * p0 / 3]),     # F = 2/3 pi a^2 p0
             "sum_finnie_moment": np.zeros(1), "slip_work": np.zeros(1), "energy_flux": np.ones(1)}
    tech = models.evaluate(table, 10.0, ti)
    assert tech["p0"][0] == pytest.approx(p0, rel=1e-12)
    assert tech["residual_stress"][0] == 0.0 and tech["problem"][0] == 4   # target: the surface
    peak, zeta = models.peak_residual_stress(p0, part.yield_stress, part.poisson_ratio)
    assert tech["peak_residual_stress"][0] == pytest.approx(peak[0], rel=1e-9) and peak[0] < 0
    assert tech["peak_residual_stress_depth"][0] == pytest.approx(zeta[0] * a, rel=1e-9)
    assert 0 < tech["peak_residual_stress_depth"][0] < tech["hardened_depth"][0]
    assert set(models.TECHNOLOGY_UNITS) == set(tech)


def test_finnie_and_archard_by_hand():
    from vibro_openmm.technology.stats import finnie_angle_function
    m, u, p = 0.1, 1.0, 1000.0
    f20 = 2 * np.cos(np.radians(20)) ** 2 / 6          # tan 20 deg > K/6: steep branch
    assert finnie_angle_function(20.0) == pytest.approx(f20)
    assert models.finnie_volume(m * u * u * f20, p) == pytest.approx(7.3585e-6, rel=1e-4)
    f10 = np.sin(np.radians(20)) - 3 * np.sin(np.radians(10)) ** 2
    assert finnie_angle_function(10.0) == pytest.approx(f10)
    assert f10 == pytest.approx(0.251558, rel=1e-5)
    assert models.archard_volume(10.0, 1000.0, 1e-4, 0.5) == pytest.approx(2e-6)
    assert models.archard_volume(10.0, 1000.0, 1e-4, 0.0) == 0.0


def test_archard_from_the_slip_work_of_a_sliding_ball():
    """Archard's V = k F_n s / H for a ball sliding under a load, from its slip work
    sum |F_t u_t| dt (the events' w_t) with Coulomb F_t = mu F_n."""
    f_n, mu, u, dt, n = 2.0, 0.3, 0.4, 1e-3, 5000     # N, -, m/s = mm/ms, ms, steps
    t = np.arange(n) * dt
    speed = u * (1 + 0.5 * np.sin(2 * np.pi * t / (n * dt)))      # varying slip speed, mm/ms
    load = f_n * (1 + 0.3 * np.cos(6 * np.pi * t / (n * dt)))     # varying load, N
    slip_work = np.sum(mu * load * speed * dt)                    # N mm = mJ
    distance_load = np.sum(load * speed * dt)                     # F_n s, N mm
    k, h = 2e-6, 1200.0
    assert models.archard_volume(slip_work, h, k, mu) == pytest.approx(k * distance_load / h)


def test_removal_defaults():
    """Balls do not cut by default (c = 0); Finnie's cutting and Archard's k stay settable."""
    part, media = MATERIALS["aluminium_2024"], MATERIALS["steel"]
    ti = models.TechnologyInputs(part=part, media=media, media_radius=1.5, processing_time=6e4)
    assert ti.cutting_fraction == 0.0 and ti.wear_coefficient == 2e-6
    from vibro_openmm.scene import SCENE_SCHEMA
    keys = SCENE_SCHEMA["technology"].keys
    assert keys["cutting_fraction"].default == ti.cutting_fraction
    assert keys["wear_coefficient"].default == ti.wear_coefficient
    table = {"count": np.array([10]), "length": np.array([1.0]), "sum_dent_depth_moment": np.ones(1),
             "sum_dent_diameter_moment": np.ones(1), "sum_dent_area_moment": np.ones(1),
             "p90_f_max": np.ones(1), "sum_finnie_moment": np.array([0.5]),
             "slip_work": np.array([3.0]), "energy_flux": np.ones(1)}
    tech = models.evaluate(table, 10.0, ti)
    assert tech["erosion_rate"][0] == 0.0
    assert tech["abrasion_rate"][0] == pytest.approx(2e-6 * 3.0 / (0.3 * 1200.0) / (10.0 * 3.0))
    cut = models.inputs_from_table({"processing_time_min": 1, "cutting_fraction": 1.0,
                                    "wear_coefficient": 1e-4}, part, media, 1.5, friction=0.5)
    tech = models.evaluate(table, 10.0, cut)
    assert tech["erosion_rate"][0] == pytest.approx(0.5 / (1200.0 * 2 * 2) / (10.0 * 3.0))
    assert tech["abrasion_rate"][0] == pytest.approx(1e-4 * 3.0 / (0.5 * 1200.0) / (10.0 * 3.0))


def test_evaluate_matches_per_event_models():
    """The streamed moments give the same dents and coverage as the models applied event by event."""
    rng = np.random.default_rng(5)
    ev = _stream(400, rng)
    st = _stats(ev)
    part, media = MATERIALS["aluminium_2024"], MATERIALS["steel"]
    inputs = models.TechnologyInputs(part=part, media=media, media_radius=1.5,
                                     processing_time=6e4, initial_ra=2e-3, target_coverage=0.9)
    tech = models.evaluate(st.segment_table(), st.duration, inputs)
    r = RADIUS[ev["particle"]]
    h = models.dent_depth(ev["w_n"], r, part.hardness)
    d = models.dent_diameter(h, r)
    area = np.pi * d ** 2 / 4
    for row, seg in enumerate(range(10, 14)):
        sel = ev["segment"] == seg
        assert tech["dent_depth"][row] == pytest.approx(h[sel].mean(), rel=1e-10)
        assert tech["dent_diameter"][row] == pytest.approx(d[sel].mean(), rel=1e-10)
        j = area[sel].sum() / (100.0 * _segments().length[row] * 3.0)
        assert tech["coverage"][row] == pytest.approx(1 - np.exp(-j * 6e4), rel=1e-10)
    assert set(np.unique(tech["problem"])) <= {0, 1}
    np.testing.assert_array_equal(tech["problem"] == 1, tech["coverage"] < 0.9)


# ---------------------------------------------------------------- coarse-grained fields
from vibro_openmm.technology.fields import FieldAverager  # noqa: E402


def _lattice(n=40, spacing=1.0):
    g = (np.arange(n) - (n - 1) / 2) * spacing
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel()])


def test_fields_uniform_lattice_and_rigid_rotation():
    pos = _lattice()
    grid = np.linspace(-5, 5, 11)
    f = FieldAverager(grid, grid, width=1.0)
    omega = 0.01                                         # rad/ms; v = omega z x r
    vel = omega * np.column_stack([-pos[:, 1], pos[:, 0]]) + [0.2, -0.1]
    f.add(pos, vel, mass=0.02, radius=0.4)
    out = f.result()
    np.testing.assert_allclose(out["packing_fraction"], np.pi * 0.16, rtol=1e-7)
    np.testing.assert_allclose(out["density"], 0.02, rtol=1e-7)
    gx, gy = np.meshgrid(grid, grid)
    np.testing.assert_allclose(out["velocity"][..., 0], 0.2 - omega * gy, atol=1e-9)
    np.testing.assert_allclose(out["velocity"][..., 1], -0.1 + omega * gx, atol=1e-9)
    # a linear velocity field has no fluctuation except the kernel's spread of it: T = omega^2 w^2 / 2
    np.testing.assert_allclose(out["temperature"], 0.5 * omega ** 2 * 1.0 ** 2 * 2, rtol=1e-6)


def test_fields_temperature_and_mass():
    pos = _lattice()
    grid = np.linspace(-5, 5, 11)
    f = FieldAverager(grid, grid, width=1.5)
    f.add(pos, np.tile([0.3, 0.4], (len(pos), 1)), 0.02, 0.4)
    f.add(pos, np.tile([-0.3, -0.4], (len(pos), 1)), 0.02, 0.4)
    out = f.result()
    np.testing.assert_allclose(out["velocity"], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["temperature"], 0.125, rtol=1e-9)
    # the density integrates to the mass: one particle far from the grid's edges
    fine = np.linspace(-10, 10, 401)
    g = FieldAverager(fine, fine, width=1.0)
    g.add([[0.3, -0.2]], [[0.0, 0.0]], 0.05, 1.0)
    assert g.result()["density"].sum() * 0.05 ** 2 == pytest.approx(0.05, rel=1e-9)


# ---------------------------------------------------------------- interpolation across sections
from vibro_openmm.technology.sections import SectionSurface, interpolate_surface  # noqa: E402


def _cone_section(z, m=200):
    r = 10.0 + 0.5 * z
    theta = 2 * np.pi * (np.arange(m) + 0.5) / m
    xy = r * np.column_stack([np.cos(theta), np.sin(theta)])
    f = np.cos(theta) + 0.1 * z * z                     # the known surface field
    return SectionSurface(np.array([0, 0, z]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                          xy, r * theta, 2 * np.pi * r, f)


def test_interpolation_across_three_sections():
    m, nb = 200, 8
    pts, val = interpolate_surface([_cone_section(z, m) for z in (0.0, 5.0, 10.0)], n_u=360,
                                   n_between=nb)
    assert pts.shape == (2 * nb + 1, 360, 3)
    z = pts[..., 2]
    theta = np.arctan2(pts[..., 1], pts[..., 0])
    exact = np.cos(theta) + 0.1 * z * z
    # bound: h_u^2/8 max|f_uu| + h_z^2/8 max|f_zz|, h_u = 2 pi / m in theta, h_z = 5, f_zz = 0.2
    tau = (np.arange(2 * nb + 1) % nb) / nb
    bound_z = 0.5 * 0.2 * tau * (1 - tau) * 25.0          # exact lerp error of a quadratic
    err = np.abs(val - exact)
    bound_u = (2 * np.pi / m) ** 2 / 8 + 1e-12
    assert np.all(err <= bound_z[:, None] + bound_u)
    # the quadratic's lerp error is attained: the method is not better than claimed by accident
    np.testing.assert_allclose((val - exact).mean(axis=1)[nb // 2], bound_z[nb // 2], rtol=1e-3)
    # on the planes the field is reproduced within the contour interpolation error
    assert np.abs(val - exact)[::nb].max() <= bound_u
    # the points lie on the cone (chord error of the contour polygon only)
    r = np.hypot(pts[..., 0], pts[..., 1])
    np.testing.assert_allclose(r, 10.0 + 0.5 * z, rtol=(2 * np.pi / m) ** 2 / 8 + 1e-12)


# ---------------------------------------------------------------- bouncing ball on a vibrating plate
from scipy.optimize import brentq  # noqa: E402


def bouncing_ball_impacts(y0, v0, radius, amplitude, omega, restitution, g, t_end):
    """Independent event-driven bouncing ball: parabolic flights, instantaneous impacts.

    The plate surface is at A sin(omega t); the ball (centre height y, radius R) flies freely
    (y'' = -g) until the gap y - R - A sin(omega t) reaches zero (scanned in steps of 1/400 of a
    period, then bracketed root), where its velocity relative to the plate is reversed and scaled
    by the restitution e. Returns (impact times (ms), approach speeds (m/s)).
    """
    t, y, v = 0.0, y0, v0
    h = 2 * np.pi / omega / 400
    times, speeds = [], []
    while True:
        def gap(tau, t=t, y=y, v=v):
            dt = tau - t       # plate rise since t written without cancellation
            rise = 2 * amplitude * np.cos(omega * (tau + t) / 2) * np.sin(omega * dt / 2)
            return (y - radius - amplitude * np.sin(omega * t)) + v * dt - 0.5 * g * dt * dt - rise
        tau = t + 1e-6 * h
        while gap(tau + h) > 0:
            tau += h
            if tau > t_end:
                return np.array(times), np.array(speeds)
        ti = brentq(gap, tau, tau + h, xtol=1e-13)
        vb = v - g * (ti - t)
        vp = amplitude * omega * np.cos(omega * ti)
        times.append(ti)
        speeds.append(vp - vb)
        t, y, v = ti, radius + amplitude * np.sin(omega * ti), vp - restitution * (vb - vp)


def test_bouncing_ball_on_vibrating_plate():
    """The serial engine's recorded impacts and their statistics against the event-driven ball.

    A steel ball on its stable period-1 orbit over a plate vibrating at 200 Hz with
    Gamma = A w^2 / g = 1.3 and e = 0.5 (hertz_tsuji: restitution independent of speed). The
    event-driven reference has instantaneous impacts; the DEM contact lasts t_c = 0.02 ms, during
    which plate acceleration (about 1.1 g here) and gravity change the relative velocity by about
    (a + g) t_c = 5e-4 m/s, 1.5 % of v_n, and shift impact times by about t_c: hence the tolerances.
    """
    from vibro_openmm import serial
    from vibro_openmm.contact import ContactModel, PairProperties, build_pair_table, sphere_mass
    from vibro_openmm.motion import Harmonic, MotionLaw
    from vibro_openmm.system import DEMSystem

    steel = MATERIALS["steel"]
    r, e, g, f = 1.5, 0.5, 9.81e-3, 0.2
    w, period = 2 * np.pi * f, 1 / f
    amp = 1.3 * g / w ** 2
    # period-1 orbit: leaves at g T/2, falls back at -g T/2; the plate then rises at
    # v_p = g T (1 - e) / (2 (1 + e)); approach speed v_orbit = g T / 2 + v_p
    v_p = g * period * (1 - e) / (2 * (1 + e))
    v_orbit = g * period / 2 + v_p
    phi = np.arccos(v_p / (amp * w))                 # the stable impact phase
    since = (-phi / w) % period                      # t = 0 this long after an orbit impact
    y0 = r + amp * np.sin(phi) + g * period / 2 * since - g * since ** 2 / 2 + 0.002  # perturbed
    v0 = g * period / 2 - g * since
    m = float(sphere_mass(r, steel.density))
    # one segment: a flat plate, a straight arc of 20 R under the ball (R* = R)
    table = build_pair_table([steel], {(0, 0): PairProperties(e, 0.0)},
                             ContactModel("hertz_tsuji", "none"), m, r, v_orbit)
    system = DEMSystem(
        positions=[[0.0, y0], [0.0, 0.0]], velocities=[[0.0, v0], [0.0, amp * w]],
        omega=[0.0, 0.0], radius=[r, 0.0], mass=[m, 1.0], type=[0, 0], is_boundary=[False, True],
        body=[-1, 0], segment=[-1, 7], body_frame=[[0.0, 0.0], [0.0, 0.0]],
        normal_body=[[0.0, 0.0], [0.0, 1.0]], **arc_fields([0.0, 0.0], [0.0, 10.0 * r]),
        motions=[MotionLaw(translation=(Harmonic(f, (0.0, amp)),))], table=table,
        gravity=[0.0, -g])
    engine = serial.SerialEngine(system, "abm4_pece", dt=table.contact_time[0, 0] / 25)
    t_end = 30.0
    seg = SegmentTable([7], [0], [[0.0, 0.0]], [[0.0, 1.0]], [0.0], [2 * r])
    stats = SegmentStatistics(seg, m, r, t_start=period)     # a whole number of periods
    events = []
    for _ in range(4):                                      # to t_end in blocks of 7.5 ms
        engine.run(t_end / 4)
        events.append(engine.drain_events())
        stats.update(events[-1], t_now=engine.time)
    ev = np.concatenate(events)
    t_ref, v_ref = bouncing_ball_impacts(y0, v0, r, amp, w, e, g, t_end - 0.5)
    assert len(ev) == len(t_ref) == 6
    np.testing.assert_allclose(ev["t_start"], t_ref, atol=0.05)
    np.testing.assert_allclose(ev["v_n"], v_ref, rtol=0.03)
    np.testing.assert_allclose(ev["v_n"], v_orbit, rtol=0.03)
    tab = stats.segment_table()
    late = t_ref >= period
    assert tab["count"][0] == late.sum()
    assert stats.duration == pytest.approx(t_end - period, abs=engine.dt)
    assert tab["rate"][0] == pytest.approx(late.sum() / stats.duration, rel=1e-12)
    assert tab["rate"][0] == pytest.approx(f, rel=0.05)       # one impact per period
    assert tab["mean_v_n"][0] == pytest.approx(v_ref[late].mean(), rel=0.03)
    assert tab["mean_energy"][0] == pytest.approx(0.5 * m * np.mean(v_ref[late] ** 2), rel=0.06)


def test_segment_table_from_geometry_segments():
    from vibro_openmm.geometry import segments as geometry
    from types import SimpleNamespace
    fields = {f.name for f in geometry.Segments.__dataclass_fields__.values()}
    assert {"body", "contour", "closed", "segment", "midpoint", "normal", "arc_position",
            "length"} <= fields
    a = SimpleNamespace(body=0, contour=np.array([0, 1]), closed=(True, False),
                        segment=np.array([0, 1]), midpoint=np.zeros((2, 2)),
                        normal=np.tile([0, 1.0], (2, 1)), arc_position=np.array([0.5, 1.5]),
                        length=np.ones(2))
    b = SimpleNamespace(body=3, contour=np.array([0]), closed=(False,), segment=np.array([2]),
                        midpoint=np.ones((1, 2)), normal=np.array([[1.0, 0]]),
                        arc_position=np.array([0.25]), length=np.array([0.5]))
    t = SegmentTable.from_segments([a, b])
    np.testing.assert_array_equal(t.body, [0, 0, 3])
    np.testing.assert_array_equal(t.contour, [0, 1, 0])
    np.testing.assert_array_equal(t.closed, [True, False, False])
    np.testing.assert_array_equal(t.rows_of([2, 0]), [2, 0])
    with pytest.raises(ValueError, match="not in the segment table"):
        t.rows_of([5])


def test_inputs_from_scene_table():
    from vibro_openmm.errors import UserError
    part, media = MATERIALS["aluminium_2024"], MATERIALS["steel"]
    ti = models.inputs_from_table({"processing_time_min": 30, "initial_ra_um": 3.2,
                                   "target_coverage": 0.98}, part, media, 1.5)
    assert ti.processing_time == 30 * 6e4 and ti.initial_ra == pytest.approx(3.2e-3)
    assert ti.thickness == 3.0 and ti.hd == part.hardness and ti.target_coverage == 0.98
    with pytest.raises(UserError, match="technology.coverage_target"):
        models.inputs_from_table({"processing_time_min": 1, "coverage_target": 0.9}, part, media, 1.5)
    with pytest.raises(UserError, match="processing_time_min is missing"):
        models.inputs_from_table({}, part, media, 1.5)


def test_state_resume_equals_uninterrupted():
    rng = np.random.default_rng(6)
    ev = _stream(2000, rng)
    whole = _stats(ev, 1, series_dt=5.0)
    first = SegmentStatistics(_segments(), MASS, RADIUS, series_dt=5.0)
    first.update(ev[:700], t_now=40.0)
    saved = first.state()
    first.update(ev[700:900], t_now=50.0)          # work lost at the crash
    resumed = SegmentStatistics(_segments(), MASS, RADIUS, series_dt=5.0)
    resumed.set_state(saved)
    resumed.update(ev[700:], t_now=100.0)
    a, b = whole.segment_table(), resumed.segment_table()
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, err_msg=name)
    np.testing.assert_array_equal(whole.time_series()["count"], resumed.time_series()["count"])


def test_elastic_limit_speed_by_hand_and_against_hertz():
    """Johnson's yield velocity of steel balls on aluminium 2024, and p0 = 1.6 Y at that speed."""
    from vibro_openmm.contact import effective_modulus, hertz_max_overlap, sphere_mass
    from vibro_openmm.technology.stats import elastic_limit_speed
    part, ball = MATERIALS["aluminium_2024"], MATERIALS["steel"]
    e_star = effective_modulus(part, ball)
    # by hand: 1/E* = 0.91/2.1e5 + 0.8911/7.2e4 -> E* = 59,845 MPa; p0 = 552 MPa;
    # V^2 = pi^4/40 (552/59845)^4 552/7.8e-3 = 2.4352 * 7.2383e-9 * 70769 = 1.2474e-3
    assert e_star == pytest.approx(59845, rel=1e-4)
    v_y = elastic_limit_speed(e_star, part.yield_stress, ball.density)
    assert v_y == pytest.approx(0.035319, rel=1e-4)
    for radius in (1.0, 1.5, 4.0):       # Hertz at V_y: p0 = (2 E*/pi) sqrt(delta_max / R)
        m = float(sphere_mass(radius, ball.density))
        delta = hertz_max_overlap(m, radius, e_star, v_y)
        assert 2 * e_star / np.pi * np.sqrt(delta / radius) == pytest.approx(1.6 * 345.0, rel=1e-12)
    assert elastic_limit_speed(e_star, 0.0, ball.density) == 0.0


def test_min_impact_speed_scene_key():
    """Default: the media's elastic limit on the part; 0 restores every contact as an impact."""
    from vibro_openmm.contact import effective_modulus
    from vibro_openmm.job import min_impact_speed
    from vibro_openmm.scene import load_scene
    from vibro_openmm.technology.stats import elastic_limit_speed
    from vibro_openmm.errors import UserError
    scene = load_scene("demo")
    part = next(scene.material(b["material"]) for b in scene.data["bodies"] if b["role"] == "part")
    media = scene.material(scene.data["media"]["material"])
    assert min_impact_speed(scene) == elastic_limit_speed(effective_modulus(part, media),
                                                          part.yield_stress, media.density)
    assert 0.02 < min_impact_speed(scene) < 0.05       # steel on aluminium: 0.035 m/s
    scene.data["technology"]["min_impact_speed_m_s"] = 0.0
    assert min_impact_speed(scene) == 0.0
    with pytest.raises(UserError, match="min_impact_speed_m_s"):
        SegmentStatistics(_segments(), MASS, RADIUS, min_speed=-0.1)
    slow = _stream(20, np.random.default_rng(7))
    slow["v_n"] = 0.01                                   # a resting bed: contacts, no impacts
    st = SegmentStatistics(_segments(), MASS, RADIUS, min_speed=0.035, series_dt=5.0)
    st.update(slow, t_now=100.0)
    assert st.segment_table()["contacts"].sum() == 20 and st.count.sum() == 0


def test_summary_extremes_only_over_confirmed_segments():
    """summary.md's min/mean/max take the part segments with >= min_impacts impacts; the
    all-segment extremes stand apart, labelled."""
    from types import SimpleNamespace
    from vibro_openmm.report import technology_rows
    seg = {"body": np.array([0, 0, 0, 1]), "count": np.array([40, 30, 2, 500]),
           "coverage": np.array([0.5, 0.7, 0.99, 0.01])}            # body 1 is not the part
    res = SimpleNamespace(segments=seg, technology={"min_impacts": 30}, units={},
                          scene_toml='[[bodies]]\nrole = "part"\n[[bodies]]\nrole = "container"\n')
    lines = technology_rows(res)
    assert "2 of 3 part segments with at least 30 impacts" in "\n".join(lines)
    row = next(line for line in lines if line.startswith("| coverage"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:] == ["50", "60", "70", "50", "99"]          # percent
