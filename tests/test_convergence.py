"""Runs until converged: the stop at the target against a batch-means recount of the event log,
the stop at the maximum time, an exact resume after SIGKILL, and the refused inputs."""

import json
import signal
import subprocess
import sys
import tomllib

import h5py
import numpy as np
import pytest
from scipy import stats as scipy_stats

from vibro_openmm.cli import main
from vibro_openmm.errors import UserError
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.job import JobOptions
from vibro_openmm.results import read_results
from vibro_openmm.scene import dump_toml, parse_scene
from vibro_openmm.technology.arcbins import arc_bins
from vibro_openmm.technology.batchmeans import BinStatistics
from vibro_openmm.technology.convergence import (ConvergenceMonitor, ConvergenceRule, evaluate,
                                                 relative_half_widths)
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import SegmentStatistics

from test_job import BOX, signal_when

PERIOD = 2.0            # ms: the box below vibrates at 500 Hz
WINDOW = 2.0            # ms: the window starts one period after the start of the vibration
MASS = 1e-3 * np.pi / 6 * 4.0 ** 3      # g, the 4 mm balls of 1000 kg/m^3


def _doc(**run):
    """The box of test_job at 500 Hz, its event log kept, the window after one period."""
    doc = tomllib.loads(BOX)
    doc["bodies"][0]["motion"]["harmonics"] = [
        {"frequency_hz": 500.0, "amplitude_mm": [0.3, 0.3], "phase_deg": [90.0, 0.0]}]
    doc["output"]["event_log"] = True
    doc["technology"]["observe_from_periods"] = 1.0
    doc["run"].update(run)
    return doc


def _scene_file(tmp_path, **run):
    path = tmp_path / "converge.toml"
    path.write_text(dump_toml(_doc(**run)))
    return path


def _recount_part(res, batches):
    """Relative 95% half-widths of the part body's rate, mean v_n and energy flux, recomputed
    by batch means over the first ``batches`` whole periods of the event log."""
    ev = res.events
    ev = ev[(ev["body"] == 1) & (ev["t_start"] >= WINDOW)]
    batch = np.floor((ev["t_start"] - WINDOW) / PERIOD).astype(int)
    inside = batch < batches
    n = np.bincount(batch[inside], minlength=batches).astype(float)
    v = np.bincount(batch[inside], weights=ev["v_n"][inside], minlength=batches)
    e = np.bincount(batch[inside], weights=0.5 * MASS * ev["v_n"][inside] ** 2, minlength=batches)
    t = scipy_stats.t.ppf(0.975, batches - 1) / np.sqrt(batches)
    r = v.sum() / n.sum()
    return {"rate": t * n.std(ddof=1) / n.mean(),
            "mean_v_n": t * (v - r * n).std(ddof=1) / n.mean() / r,
            "energy_flux": t * e.std(ddof=1) / e.mean()}


def test_run_stops_at_the_first_whole_period_that_meets_the_target(tmp_path, capsys):
    out = tmp_path / "run"
    path = _scene_file(tmp_path, convergence_target=0.5, convergence_level="part",
                       max_duration_ms=60.0)
    assert main(["run", str(path), "--until-converged", "--platform", "CPU", "--out", str(out),
                 "--progress", "quiet"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["converged"] is True and printed["stop_reason"] == "target"
    res = read_results(out / "results.h5")
    p, attrs = res.provenance, res.bins["attrs"]
    stop, dt, k = float(p["simulated_time"]), float(p["dt"]), int(attrs["complete_batches"])
    assert bool(p["converged"]) and p["stop_reason"] == "target"
    assert float(p["stop_time"]) == stop < 60.0 - PERIOD
    # the stop is the first time step at or after the end of batch k
    assert 0.0 <= stop - (WINDOW + k * PERIOD) < dt + 1e-9
    assert int(p["convergence_batches"]) == k
    assert float(p["widest_half_width"]) < 0.5 == float(p["convergence_target"])
    # the decision against an independent recount of the event log, period by period
    widest = {j: max(_recount_part(res, j).values()) for j in range(2, k + 1)}
    assert all(widest[j] >= 0.5 for j in range(2, k)) and widest[k] < 0.5
    recount = _recount_part(res, k)
    for q, value in recount.items():
        assert float(p[f"widest_part_{q}"]) == pytest.approx(value, rel=1e-9)
    assert float(p["widest_half_width"]) == pytest.approx(max(recount.values()), rel=1e-9)
    assert "widest_bins_rate" not in p
    summary = (out / "summary.md").read_text()
    assert "## Convergence" in summary and "because the target was met" in summary


def test_run_stops_at_the_maximum_time_where_the_target_is_out_of_reach(tmp_path):
    out = tmp_path / "run"
    path = _scene_file(tmp_path, until_converged=True, convergence_target=1e-6)
    assert main(["run", str(path), "--duration", "9ms", "--platform", "CPU", "--out", str(out),
                 "--progress", "quiet"]) == 0
    with h5py.File(out / "results.h5") as f:
        p = dict(f["provenance"].attrs)
    assert not p["converged"] and p["stop_reason"] == "max_duration"
    assert float(p["simulated_time"]) == pytest.approx(9.0, abs=float(p["dt"]))
    assert float(p["max_duration"]) == pytest.approx(9.0, abs=float(p["dt"]))
    assert p["convergence_level"] == "bins" and p["convergence_quantities"] == \
        "rate,mean_v_n,energy_flux"
    assert float(p["widest_half_width"]) > 1e-6
    # level "bins": the part bins were checked besides the part
    assert max(float(p[f"widest_bins_{q}"]) for q in ("rate", "mean_v_n", "energy_flux")) \
        == float(p["widest_half_width"])
    assert "maximum time" in (out / "summary.md").read_text()


def _run_cli(args):
    return subprocess.Popen([sys.executable, "-m", "vibro_openmm.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_and_resume_of_a_converging_run_equal_the_uninterrupted_run(tmp_path):
    path = _scene_file(tmp_path, convergence_target=0.5, convergence_level="part",
                       max_duration_ms=60.0)
    common = ["--until-converged", "--platform", "Reference", "--progress", "jsonl"]
    whole = tmp_path / "whole"
    p = _run_cli(["run", str(path), "--out", str(whole), *common])
    stdout, stderr = p.communicate(timeout=600)
    assert p.returncode == 0, stderr
    lines = [json.loads(line) for line in stdout.splitlines()]
    widths = [x["widest_half_width"] for x in lines if x.get("widest_half_width") is not None]
    assert widths and widths[-1] < 0.5 <= widths[0]

    cut = tmp_path / "cut"
    p = _run_cli(["run", str(path), "--out", str(cut), *common])
    # after the first check, before the stop
    signal_when(p, signal.SIGKILL,
                lambda records: (records[-1].get("sim_time_ms") or 0.0) > WINDOW + 2.5 * PERIOD)
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert not (cut / "results.h5").exists()
    p = _run_cli(["run", str(path), "--out", str(cut), "--resume", *common])
    assert p.wait(timeout=600) == 0, p.stderr.read()

    with h5py.File(whole / "results.h5") as a, h5py.File(cut / "results.h5") as b:
        for key in ("simulated_time", "steps", "stop_time", "widest_half_width", "converged",
                    "stop_reason"):
            assert a["provenance"].attrs[key] == b["provenance"].attrs[key], key
        for group in ("bins/arc", "bins/part", "segments"):
            assert set(a[group]) == set(b[group])
            for name in a[group]:
                assert np.array_equal(a[group][name][()], b[group][name][()],
                                      equal_nan=True), f"{group}/{name}"
        assert dict(a["bins"].attrs) == dict(b["bins"].attrs)


@pytest.mark.parametrize("run, args, message", [
    ({"convergence_target": 1.5}, ["--until-converged"],
     "run.convergence_target = 1.5: a number in (0, 1)"),
    ({"convergence_target": 0.0}, ["--until-converged"],
     "run.convergence_target = 0.0: a number in (0, 1)"),
    ({"convergence_quantities": ["rate", "mean_vn"]}, ["--until-converged"],
     "run.convergence_quantities = ['rate', 'mean_vn']: a non-empty list of distinct names from"),
    ({}, ["--until-converged", "--duration", "5ms"],
     "--until-converged: --duration = 5 ms ends before the observation window start (2 ms) plus "
     "2 whole vibration periods of 2 ms, at 6 ms"),
    ({"until_converged": True, "max_duration_ms": 3.0}, [],
     "run.until_converged = true: run.max_duration_ms = 3 ms ends before"),
])
def test_bad_convergence_input_exits_2_and_writes_nothing(tmp_path, capsys, run, args, message):
    out = tmp_path / "out"
    code = main(["run", str(_scene_file(tmp_path, **run)), "--out", str(out), "--platform", "CPU",
                 "--progress", "quiet", *args])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_a_batch_refuses_a_converging_scene_before_writing(tmp_path):
    from vibro_openmm.batch import run_batched
    scene = parse_scene(_doc(until_converged=True))
    dirs = [tmp_path / "a", tmp_path / "b"]
    with pytest.raises(UserError, match=r"run.until_converged = true .*run this scene on its own"):
        run_batched([scene, scene], dirs, JobOptions(platform="CPU", progress="quiet"))
    assert not any(d.exists() for d in dirs)


def _line_bins():
    """Six 1 mm segments of body 0 in a row, in three bins of 2 mm; batches of 2 ms from 0."""
    m = 6
    table = SegmentTable(segment=np.arange(m), body=np.zeros(m, int), midpoint=np.zeros((m, 2)),
                         normal=np.tile([0.0, 1.0], (m, 1)), s=np.arange(m) + 0.5,
                         length=np.ones(m), contour=np.zeros(m, int), closed=[False] * m)
    stats = SegmentStatistics(table, mass=0.1, radius=1.0)
    return stats, BinStatistics(stats, arc_bins(table, 2.0), period=2.0)


def _feed(stats, bins, segment, t, v_n, t_now):
    ev = np.zeros(len(t), dtype=EVENT_DTYPE)
    ev["segment"], ev["t_start"], ev["v_n"] = segment, t, v_n
    ev["duration"], ev["f_max"] = 0.01, 1.0
    stats.update(ev, t_now)
    bins.update(ev, t_now)


def test_bins_without_an_impact_are_left_out_and_a_first_impact_joins_the_check():
    stats, bins = _line_bins()
    rng = np.random.default_rng(4)
    seg = rng.integers(0, 4, 400)                         # bins 0 and 1 only
    _feed(stats, bins, seg, np.sort(rng.uniform(0.01, 20.0, 400)), rng.uniform(0.5, 1.5, 400),
          20.0)
    rule = ConvergenceRule(0.5, ("rate", "mean_v_n", "energy_flux"), "bins", (0,), 0.0, 2.0,
                           0.1, 40.0)
    ev = evaluate(bins, rule)
    table = bins.bin_table()
    assert ev.batches == 10 and ev.unhit_bins == 1
    for q in rule.quantities:
        assert ev.widest[("bins", q)] == relative_half_widths(table, q)[:2].max() < np.inf
        assert np.isinf(relative_half_widths(table, q)[2])
    # one impact in the third bin: it is checked, and its interval of one impact is wide
    _feed(stats, bins, np.array([5]), np.array([3.0]), np.array([1.0]), 20.0)
    ev = evaluate(bins, rule)
    assert ev.unhit_bins == 0 and ev.widest[("bins", "rate")] > 1.0 and not ev.met
    # level "part": the body's row only
    part = evaluate(bins, ConvergenceRule(0.5, ("rate",), "part", (0,), 0.0, 2.0, 0.1, 40.0))
    assert list(part.widest) == [("part", "rate")]
    assert part.widest[("part", "rate")] == relative_half_widths(bins.body_table(), "rate")[0]


def test_checks_fall_at_the_first_step_after_each_whole_period_from_two_on():
    rule = ConvergenceRule(0.5, ("rate",), "part", (0,), 1.0, 2.0, 0.3, 40.0)
    monitor = ConvergenceMonitor(rule)
    # batch k ends at 1 + 2 k ms: steps ceil(5 / 0.3) = 17, ceil(7 / 0.3) = 24, ceil(9 / 0.3) = 30
    assert [monitor.next_stop(d) for d in (0, 16, 17, 23, 24)] == [17, 17, 24, 24, 30]
    stats, bins = _line_bins()
    _feed(stats, bins, np.array([0, 1]), np.array([0.5, 2.5]), np.array([1.0, 1.0]), 3.9)
    assert not monitor.check(bins) and monitor.last is None      # one complete batch: no check


def test_a_run_reaches_the_time_asked_and_keeps_its_last_whole_period(tmp_path):
    """The steps of a run cover its duration (ceil, not round: a duration of k + 0.3 steps is
    k + 1 steps), so a maximum time at the end of a vibration period keeps that period."""
    from vibro_openmm.job import prepare_job
    from vibro_openmm.scene import load_scene
    from vibro_openmm.timestep import steps_covering
    assert steps_covering(1.0, 0.1) == 10 and steps_covering(1.03, 0.1) == 11
    scene = load_scene(_scene_file(tmp_path))
    dt = prepare_job(scene, tmp_path / "a", JobOptions(platform="CPU", progress="quiet"))["dt"]
    duration = (int(8.0 / dt) + 0.3) * dt
    job = prepare_job(scene, tmp_path / "b", JobOptions(platform="CPU", progress="quiet",
                                                        duration=duration))
    assert job["total_steps"] * dt >= duration


def test_the_outlook_counts_the_converged_bins_and_the_time_they_still_need():
    from vibro_openmm.technology.convergence import outlook
    stats, bins = _line_bins()
    rng = np.random.default_rng(5)
    seg = rng.integers(0, 4, 400)                         # bins 0 and 1; bin 2 without impacts
    _feed(stats, bins, seg, np.sort(rng.uniform(0.01, 20.0, 400)), rng.uniform(0.5, 1.5, 400),
          20.0)
    q = ("rate", "mean_v_n")
    rec = outlook(bins, 0.05, q, (0,), 0.0, wall_per_ms=2.0)
    table = bins.bin_table()
    widest = np.maximum(*(relative_half_widths(table, name)[:2] for name in q))
    assert rec["outlook_batches"] == 10 and rec["outlook_observed_ms"] == 20.0
    assert rec["outlook_bins_hit"] == 2 and rec["outlook_bins_unhit"] == 1
    assert rec["outlook_bins_converged"] == int(np.sum(widest < 0.05))
    t = scipy_stats.t.ppf(0.975, [9, np.inf])
    c = widest.max() * np.sqrt(10) / t[0]
    assert rec["outlook_more_ms_all"] == pytest.approx(2.0 * ((t[1] * c / 0.05) ** 2 - 10), rel=0.02)
    assert rec["outlook_more_wall_s_all"] == pytest.approx(2.0 * rec["outlook_more_ms_all"])
    assert rec["outlook_part_rate"] == relative_half_widths(bins.body_table(), "rate")[0]


def test_the_outlook_predicts_the_observation_a_target_needs():
    """On a stationary stream into one bin (Poisson counts per 2 ms period, 20 impacts a period),
    the time the outlook predicts from 10 periods brings the bin's rate interval to the target:
    over 40 seeds, the realised relative half-width after the predicted time averages within 6%
    of it (its noise: about 1.5%; a prediction linear in w / target would miss by a factor 3,
    one that kept the t quantile of 10 periods by 13%)."""
    from vibro_openmm.technology.convergence import outlook
    target, realised = 0.05, []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        stats, bins = _line_bins()

        def stream(t0, t1):
            n = rng.poisson(10.0 * (t1 - t0))
            return (np.sort(rng.uniform(t0, t1, n)), rng.integers(0, 2, n),
                    rng.uniform(0.5, 1.5, n))

        t, seg, v = stream(0.0, 20.0)
        _feed(stats, bins, seg, t, v, 20.0)
        more = outlook(bins, target, ("rate",), (0,), 0.0, 1.0)["outlook_more_ms_all"]
        end = 20.0 + 2.0 * np.ceil(more / 2.0)
        t, seg, v = stream(20.0, end)
        _feed(stats, bins, seg, t, v, end)
        realised.append(relative_half_widths(bins.bin_table(), "rate")[0])
    assert np.mean(realised) == pytest.approx(target, rel=0.06)
