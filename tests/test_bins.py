"""Arc-length bins and their batch-means confidence intervals: mapping against hand counts,
coverage of the 95% intervals on correlated synthetic streams, the results file against a recount
of a run's event log, and the bad bin length."""

import tomllib

import numpy as np
import pytest
from scipy import stats as scipy_stats

from vibro_openmm.cli import main
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.results import read_results
from vibro_openmm.scene import dump_toml
from vibro_openmm.technology.arcbins import arc_bins
from vibro_openmm.technology.batchmeans import BinStatistics
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import SegmentStatistics

from test_job import BOX


def _table(lengths_per_contour, closed):
    """Segments of one body laid end to end along each contour; s from 0 on each contour."""
    seg, contour, s, length, shut = [], [], [], [], []
    for c, (lengths, cl) in enumerate(zip(lengths_per_contour, closed)):
        lengths = np.asarray(lengths, float)
        start = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        seg += list(range(len(seg), len(seg) + len(lengths)))
        contour += [c] * len(lengths)
        s += list(start + 0.5 * lengths)
        length += list(lengths)
        shut += [cl] * len(lengths)
    m = len(seg)
    return SegmentTable(segment=seg, body=np.zeros(m, int), midpoint=np.zeros((m, 2)),
                        normal=np.tile([0.0, 1.0], (m, 1)), s=s, length=length, contour=contour,
                        closed=shut)


def test_segments_go_whole_to_the_bins_of_their_contour():
    # hand count. Contour 0, closed, 10 segments of 1 mm, target 3 mm: round(10/3) = 3 bins of
    # 10/3 mm; midpoints 0.5..9.5 fall in floor(mid / 3.33) = 0,0,0,1,1,1,1,2,2,2.
    # Contour 1, open, lengths 1, 2, 1, 2, 2 (8 mm): round(8/3) = 3 bins of 2.67 mm; midpoints
    # 0.5, 2, 3.5, 5, 7 fall in 0, 0, 1, 1, 2.
    table = _table([[1.0] * 10, [1, 2, 1, 2, 2]], [True, False])
    bins = arc_bins(table, 3.0)
    assert bins.of_segment.tolist() == [0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 3, 3, 4, 4, 5]
    assert bins.contour.tolist() == [0, 0, 0, 1, 1, 1]
    assert bins.closed.tolist() == [True] * 3 + [False] * 3
    np.testing.assert_allclose(bins.length, [3, 4, 3, 3, 3, 2])
    np.testing.assert_allclose(bins.s_lo, [0, 3, 7, 0, 3, 6])
    np.testing.assert_allclose(bins.s_hi, [3, 7, 10, 3, 6, 8])
    # target 4 mm: round(2.5) = 2 bins on contour 0 (midpoints below 5 mm in the first), 2 on 1
    assert arc_bins(table, 4.0).of_segment.tolist() == [0] * 5 + [1] * 5 + [2, 2, 2, 3, 3]
    # per-segment tallies summed into bins
    np.testing.assert_array_equal(bins.add(np.arange(15)), [0 + 1 + 2, 3 + 4 + 5 + 6, 7 + 8 + 9,
                                                            10 + 11, 12 + 13, 14])


def _events(segment, t, v_n):
    ev = np.zeros(len(t), dtype=EVENT_DTYPE)
    ev["segment"], ev["t_start"], ev["v_n"] = segment, t, v_n
    ev["duration"], ev["f_max"] = 0.01, 1.0
    return ev


def test_bin_sums_equal_the_segment_tallies():
    table = _table([[1.0] * 12], [True])
    stats = SegmentStatistics(table, mass=0.1, radius=1.0, min_speed=0.2)
    acc = BinStatistics(stats, arc_bins(table, 4.0), period=2.0)
    rng = np.random.default_rng(1)
    for block in range(5):
        ev = _events(rng.integers(0, 12, 400), rng.uniform(2 * block, 2 * block + 2, 400),
                     rng.uniform(0.0, 1.0, 400))
        stats.update(ev, 2.0 * block + 2.0)
        acc.update(ev, 2.0 * block + 2.0)
    seg = stats.segment_table()
    bt = acc.bin_table()
    np.testing.assert_array_equal(bt["count"], [seg["count"][4 * k:4 * k + 4].sum()
                                                for k in range(3)])
    body = acc.body_table()
    assert body["count"][0] == seg["count"].sum()
    np.testing.assert_allclose(body["rate"], seg["count"].sum() / 10.0)


def test_state_resumes_to_the_same_tallies():
    table = _table([[1.0] * 6], [False])
    rng = np.random.default_rng(2)
    ev = _events(rng.integers(0, 6, 300), np.sort(rng.uniform(0, 8, 300)), rng.uniform(0, 1, 300))
    whole_stats = SegmentStatistics(table, 0.1, 1.0)
    whole = BinStatistics(whole_stats, arc_bins(table, 2.0), 2.0)
    whole_stats.update(ev, 8.0)
    whole.update(ev, 8.0)
    first_stats = SegmentStatistics(table, 0.1, 1.0)
    first = BinStatistics(first_stats, arc_bins(table, 2.0), 2.0)
    first.update(ev[:150], 4.0)
    second = BinStatistics(SegmentStatistics(table, 0.1, 1.0), arc_bins(table, 2.0), 2.0)
    second.set_state(first.state())
    second.update(ev[150:], 8.0)
    for k, v in whole.bin_table().items():
        np.testing.assert_allclose(second.bin_table()[k], v)


def _correlated_stream(rng, periods, period, rate, shape):
    """Impacts on one segment, correlated within each period: the period's intensity
    G_p ~ Gamma(shape, 1/shape) (mean 1) sets its count N_p ~ Poisson(rate T G_p), and its speed
    factor H_p ~ U(0.5, 1.5) is shared by its impacts, v_n = 0.6 H_p U_i with U_i ~ U(0.5, 1.5).
    True mean rate: ``rate``; true mean v_n: 0.6 m/s."""
    g = rng.gamma(shape, 1.0 / shape, periods)
    h = rng.uniform(0.5, 1.5, periods)
    n = rng.poisson(rate * period * g)
    p = np.repeat(np.arange(periods), n)
    t = (p + rng.uniform(0, 1, p.size)) * period
    return _events(np.zeros(p.size, int), t, 0.6 * h[p] * rng.uniform(0.5, 1.5, p.size))


def test_batch_means_intervals_cover_the_true_rate_and_mean_speed():
    table = _table([[2.0]], [False])
    period, rate, shape, periods = 5.0, 3.0, 2.0, 30
    covered_rate = covered_vn = naive = 0
    seeds = 200
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        ev = _correlated_stream(rng, periods, period, rate, shape)
        acc = BinStatistics(SegmentStatistics(table, 0.1, 1.0), arc_bins(table, 2.0), period)
        acc.update(ev, periods * period)
        b = acc.body_table()
        covered_rate += abs(b["rate"][0] - rate) <= b["rate_hw"][0]
        covered_vn += abs(b["mean_v_n"][0] - 0.6) <= b["mean_v_n_hw"][0]
        # the Poisson interval that takes every impact as independent covers far less often
        naive += abs(b["rate"][0] - rate) <= 1.96 * np.sqrt(len(ev)) / (periods * period)
    assert 0.90 <= covered_rate / seeds <= 0.99
    assert 0.90 <= covered_vn / seeds <= 0.99
    assert naive / seeds < 0.7


def test_blocking_covers_a_rate_that_drifts_over_many_periods():
    """Periods correlated with each other: the intensity of period p follows an AR(1) process,
    log G_p = 0.7 log G_(p-1) + noise (a bed whose circulation drifts over a few periods). The
    intervals, widened over the blocking levels, cover the true rate in at least 88% of 200 seeds
    with P = 128; periods taken as independent (the first level alone) cover about 64%."""
    table = _table([[2.0]], [False])
    period, rate, periods, phi = 5.0, 3.0, 128, 0.7
    covered = first_level = 0
    seeds = 200
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        x = np.zeros(periods)
        x[0] = rng.normal(0.0, 0.3 / np.sqrt(1 - phi ** 2))
        for k in range(1, periods):
            x[k] = phi * x[k - 1] + rng.normal(0.0, 0.3)
        g = np.exp(x - 0.5 * 0.3 ** 2 / (1 - phi ** 2))   # mean 1
        n = rng.poisson(rate * period * g)
        p = np.repeat(np.arange(periods), n)
        ev = _events(np.zeros(p.size, int), (p + rng.uniform(0, 1, p.size)) * period,
                     np.full(p.size, 0.5))
        acc = BinStatistics(SegmentStatistics(table, 0.1, 1.0), arc_bins(table, 2.0), period)
        acc.update(ev, periods * period)
        b = acc.body_table()
        covered += abs(b["rate"][0] - rate) <= b["rate_hw"][0]
        # the first level alone: the periods as independent batches
        first = scipy_stats.t.ppf(0.975, periods - 1) * n.std(ddof=1) / np.sqrt(periods) / period
        first_level += abs(b["rate"][0] - rate) <= first
    assert covered / seeds >= 0.88
    assert first_level / seeds < 0.75


def test_fewer_than_two_batches_give_nan():
    table = _table([[2.0]], [False])
    acc = BinStatistics(SegmentStatistics(table, 0.1, 1.0), arc_bins(table, 2.0), 5.0)
    acc.update(_events([0, 0], [1.0, 6.0], [0.5, 0.5]), 9.0)
    b = acc.bin_table()
    assert b["count"][0] == 2 and np.isnan(b["rate_hw"][0]) and np.isnan(b["mean_v_n_hw"][0])


#: The box of test_job vibrating at 500 Hz (2 ms periods), its event log kept.
def _fast_box(tmp_path, **technology):
    doc = tomllib.loads(BOX)
    doc["bodies"][0]["motion"]["harmonics"] = [
        {"frequency_hz": 500.0, "amplitude_mm": [0.3, 0.3], "phase_deg": [90.0, 0.0]}]
    doc["output"]["event_log"] = True
    doc["technology"].update(technology)
    path = tmp_path / "fast.toml"
    path.write_text(dump_toml(doc))
    return path


def test_results_bins_equal_a_recount_of_the_event_log(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(_fast_box(tmp_path, bin_length_mm=6.0)), "--platform", "CPU",
                 "--out", str(out), "--duration", "9ms", "--progress", "quiet"]) == 0
    res = read_results(out / "results.h5")
    arc, attrs = res.bins["arc"], res.bins["attrs"]
    period, p = float(attrs["period"]), int(attrs["complete_batches"])
    assert period == pytest.approx(2.0) and p == 4
    assert res.bins["units"]["energy_flux_hw"] == "mJ/(ms mm) = W/mm"
    # recount: impacts are events after the window start and not open at the recording start
    ev = res.events
    ev = ev[(ev["t_start"] >= float(attrs["t_start"])) & (ev["t_start"] != 0.0)]
    seg = res.segments
    row = np.searchsorted(seg["segment"], ev["segment"])
    assert np.all(seg["segment"][row] == ev["segment"])
    s, body, contour = seg["s"][row], seg["body"][row], seg["contour"][row]
    k = np.full(len(ev), -1)
    for j in range(len(arc["body"])):
        k[(body == arc["body"][j]) & (contour == arc["contour"][j]) & (s >= arc["s_lo"][j])
          & (s < arc["s_hi"][j])] = j
    assert np.all(k >= 0)
    batch = np.floor(ev["t_start"] / period).astype(int)
    mass = 1e-3 * np.pi / 6 * 4.0 ** 3                               # g, 4 mm balls of 1000 kg/m^3
    n = np.zeros((len(arc["body"]), p))
    v, e = np.zeros_like(n), np.zeros_like(n)
    inside = batch < p
    np.add.at(n, (k[inside], batch[inside]), 1)
    np.add.at(v, (k[inside], batch[inside]), ev["v_n"][inside])
    np.add.at(e, (k[inside], batch[inside]), 0.5 * mass * ev["v_n"][inside] ** 2)
    np.testing.assert_array_equal(arc["count"], np.bincount(k, minlength=len(arc["body"])))
    assert arc["count"].sum() == seg["count"].sum() and n.sum() >= 10
    tq = scipy_stats.t.ppf(0.975, p - 1)
    np.testing.assert_allclose(arc["rate"], n.mean(axis=1) / period)
    zero_bound = -np.log(0.025) / (p * period)         # Poisson bound of a zero count
    np.testing.assert_allclose(arc["rate_hw"], np.where(
        n.sum(axis=1) > 0, tq * n.std(axis=1, ddof=1) / np.sqrt(p) / period, zero_bound))
    np.testing.assert_allclose(arc["energy_flux"], e.mean(axis=1) / period / arc["length"],
                               rtol=1e-6)
    hit = n.sum(axis=1) > 0
    r = v.sum(axis=1)[hit] / n.sum(axis=1)[hit]
    np.testing.assert_allclose(arc["mean_v_n"][hit], r)
    d = v[hit] - r[:, None] * n[hit]
    np.testing.assert_allclose(arc["mean_v_n_hw"][hit],
                               tq * d.std(axis=1, ddof=1) / np.sqrt(p) / n[hit].mean(axis=1),
                               rtol=1e-9, atol=1e-12)
    # part level: the body's bins added per batch
    part = res.bins["part"]
    b = int(np.flatnonzero(part["body"] == 1)[0])
    nb = n[arc["body"] == 1].sum(axis=0)
    assert part["rate"][b] == pytest.approx(nb.mean() / period)
    assert part["rate_hw"][b] == pytest.approx(tq * nb.std(ddof=1) / np.sqrt(p) / period)


@pytest.mark.parametrize("value, message", [(0.01, "the shortest segment"),
                                            (1e4, "the shortest contour")])
def test_bad_bin_length_exits_2_and_writes_nothing(tmp_path, capsys, value, message):
    out = tmp_path / "out"
    code = main(["run", str(_fast_box(tmp_path, bin_length_mm=value)), "--out", str(out),
                 "--platform", "CPU", "--progress", "quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"technology.bin_length_mm = {value!r} mm" in err and message in err
    assert "Traceback" not in err and not out.exists()


def test_a_bin_without_impacts_gets_the_poisson_bound_of_a_zero_count():
    table = _table([[2.0, 2.0]], [False])
    acc = BinStatistics(SegmentStatistics(table, 0.1, 1.0), arc_bins(table, 2.0), 5.0)
    acc.update(_events([0, 0, 0], [1.0, 6.0, 12.0], [0.5, 0.5, 0.5]), 20.0)
    b = acc.bin_table()
    # P = 4 periods of 5 ms, no impact on segment 1: P(0 | rate) = exp(-rate 20 ms) = 0.025
    assert b["rate"][1] == 0.0 and b["rate_hw"][1] == pytest.approx(-np.log(0.025) / 20.0)
    assert np.isnan(b["energy_flux_hw"][1]) and np.isnan(b["mean_v_n"][1])


def test_only_bins_whose_interval_lies_below_the_target_are_problem_areas():
    from vibro_openmm.report import bin_problem_areas
    from vibro_openmm.results import Results
    flux = np.array([1.0, 1.0, 3.0])
    hw = np.array([0.5, 1.5, 0.5])        # upper ends 1.5, 2.5, 3.5 W/mm; thickness 1 mm
    arc = {"body": np.ones(3, int), "contour": np.zeros(3, int), "s_lo": np.arange(3.0),
           "s_hi": np.arange(1.0, 4.0), "count": np.full(3, 9), "energy_flux": flux,
           "energy_flux_hw": hw}
    res = Results(scene_toml='[[bodies]]\nrole = "container"\n[[bodies]]\nrole = "part"\n',
                  provenance={}, segments={"body": np.ones(3, int)}, units={},
                  technology={"section_thickness": 1.0, "target_intensity": 2.0,
                              "target_coverage": ""},
                  bins={"arc": arc, "part": {}, "units": {}, "attrs": {}})
    probs = bin_problem_areas(res)
    assert [p["bin"] for p in probs] == [0] and probs[0]["missed"] == ["intensity"]
    assert probs[0]["intensity_high"] == 1.5
    # the printed headline counts the same bins
    from vibro_openmm.job import headline_numbers
    res.segments.update({"count": np.full(3, 9), "mean_v_n": np.ones(3),
                         "carried_contacts": np.zeros(3, int)})
    tech = {"coverage": np.zeros(3), "residual_stress": np.zeros(3)}
    assert headline_numbers(res, tech)["problem_bins"] == 1


def test_the_plotted_interval_of_a_bin_without_impacts_starts_at_zero():
    """bin_values: an estimate's interval is clipped at 0 (a rate is never negative); a bin
    without impacts spans [0, its Poisson bound]."""
    from types import SimpleNamespace
    from vibro_openmm.report import bin_values
    arc = {"rate": np.array([0.0, 2.0]), "rate_hw": np.array([0.3, 0.5])}
    value, low, high = bin_values(SimpleNamespace(bins={"arc": arc}), "rate")
    np.testing.assert_array_equal(low, [0.0, 1.5])
    np.testing.assert_array_equal(high, [0.3, 2.5])
