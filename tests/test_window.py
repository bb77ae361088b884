"""The steady-state observation window and the fields in the container frame."""

import dataclasses
import tomllib

import numpy as np
import pytest

from vibro_openmm.cli import main
from vibro_openmm.errors import UserError
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.job import JobOptions, job_statistics, prepare_job
from vibro_openmm.motion import Harmonic, MotionLaw, RotationHarmonic
from vibro_openmm.results import read_results
from vibro_openmm.scene import parse_scene
from vibro_openmm.technology.fields import FieldAverager
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import SegmentStatistics
from vibro_openmm.technology.window import DEFAULT_OBSERVE_PERIODS, observation_window

from test_job import BOX


def _box(**technology):
    doc = tomllib.loads(BOX)
    doc["technology"].update(technology)
    return doc


# ---------------------------------------------------------------- the window
def test_window_skips_exactly_the_events_that_start_before_it():
    seg = SegmentTable(segment=np.arange(3), body=np.zeros(3, dtype=int),
                       midpoint=np.zeros((3, 2)), normal=np.tile([0.0, 1.0], (3, 1)),
                       s=np.arange(3.0), length=np.ones(3))
    ev = np.zeros(7, dtype=EVENT_DTYPE)
    ev["segment"] = [0, 0, 1, 1, 2, 2, 2]
    ev["t_start"] = [1.0, 4.999, 5.0, 6.0, 2.0, 9.5, 10.0]
    ev["duration"] = 3.0                  # the 4.999 ms contact is still open at the start: skipped
    ev["v_n"] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
    st = SegmentStatistics(seg, 0.1, 1.0, t_start=5.0)
    st.update(ev[:3], t_now=6.0)
    st.update(ev[3:], t_now=15.0)
    table = st.segment_table()
    np.testing.assert_array_equal(table["count"], [0, 2, 2])
    np.testing.assert_allclose(table["rate"], np.array([0, 2, 2]) / 10.0)
    np.testing.assert_allclose(table["mean_v_n"], [np.nan, 0.35, 0.65])


def test_run_statistics_start_at_the_window_after_the_start_of_the_vibration(tmp_path):
    """The statistics and fields of a run whose settled system's clock stands at 5 ms, observed
    from 2 ms: they begin at 7 ms, and of a synthetic stream they count the events from 7 ms on."""
    scene = parse_scene(_box(observe_from_ms=2.0))
    job = prepare_job(scene, tmp_path / "out", JobOptions(platform="CPU"))
    system = dataclasses.replace(job["section"].system, time=5.0)
    stats, fields, _ = job_statistics(job["section"], system, job["total_steps"], job["dt"],
                                      job["window"])
    assert stats.t_start == 7.0 and fields.t_start == 7.0 and fields.frame_name == "container"
    ev = np.zeros(5, dtype=EVENT_DTYPE)
    ev["segment"] = stats.segments.segment[0]
    ev["t_start"] = [5.0, 6.0, 6.999, 7.0, 7.5]
    ev["v_n"] = 1.0
    stats.update(ev, t_now=9.0)
    assert stats.segment_table()["contacts"][0] == 2 and stats.duration == 2.0
    assert not (tmp_path / "out").exists()
    lab = parse_scene(_box(fields_frame="lab"))
    job = prepare_job(lab, tmp_path / "out", JobOptions(platform="CPU"))
    _, fields, _ = job_statistics(job["section"], job["section"].system, job["total_steps"],
                                  job["dt"], job["window"])
    assert fields.frame is None and fields.frame_name == "lab"


def test_default_window_is_whole_periods_of_the_container_or_the_whole_short_run():
    scene = parse_scene(_box())                    # the box vibrates at 60 Hz: period 1/0.06 ms
    w = observation_window(scene, 200.0)
    assert w.start == pytest.approx(DEFAULT_OBSERVE_PERIODS / 0.06) and w.rule == "default"
    assert w.period == pytest.approx(1 / 0.06) and w.warning is None
    short = observation_window(scene, 8.0)
    assert short.start == 0.0 and short.rule == "default (whole run)"
    assert "whole run" in short.warning and "technology.observe_from_ms" in short.warning
    assert observation_window(parse_scene(_box(observe_from_periods=0.25)), 8.0).start == \
        pytest.approx(0.25 / 0.06)
    assert observation_window(parse_scene(_box(observe_from_ms=3.0)), 8.0).start == 3.0


def test_window_period_is_the_lowest_frequency_of_the_first_container():
    doc = _box()
    doc["bodies"][0]["motion"]["harmonics"].append(
        {"frequency_hz": 20.0, "amplitude_mm": [0.0, 0.5]})
    doc["bodies"][0]["motion"]["rotation"] = [{"frequency_hz": 5.0, "amplitude_deg": 0.0}]
    doc["bodies"][1]["motion"] = {"harmonics": [{"frequency_hz": 2.0, "amplitude_mm": [1.0, 0]}]}
    assert observation_window(parse_scene(doc), 1e3).period == pytest.approx(50.0)
    doc["bodies"][0]["motion"] = {}                # container at rest: the moving part's period
    assert observation_window(parse_scene(doc), 1e4).period == pytest.approx(500.0)
    doc["bodies"][1]["motion"] = {}
    still = parse_scene(doc)
    assert observation_window(still, 10.0).start == 0.0
    with pytest.raises(UserError, match="observe_from_periods.*no body of the scene moves"):
        observation_window(parse_scene({**doc, "technology": {"observe_from_periods": 1.0}}), 10.0)


def test_both_window_keys_are_an_error_naming_both():
    with pytest.raises(UserError, match=r"technology.observe_from_ms = 1.0 and "
                                        r"technology.observe_from_periods = 2.0.*only one"):
        parse_scene(_box(observe_from_ms=1.0, observe_from_periods=2.0))


def test_run_counts_exactly_the_logged_events_from_the_window_start(tmp_path):
    """A real run observed from 3.5 ms: its statistics are those of the logged events with
    t_start >= 3.5 ms, counted here from the event log, and its rates divide by the time it
    observed."""
    doc = _box(observe_from_ms=3.5)
    doc["output"] = {**doc["output"], "event_log": True, "field_interval_ms": 0.5}
    path = tmp_path / "box.toml"
    path.write_text(parse_scene(doc).to_toml())
    out = tmp_path / "run"
    assert main(["run", str(path), "--platform", "CPU", "--out", str(out), "--progress",
                 "quiet"]) == 0
    res = read_results(out / "results.h5")
    ev = res.events
    assert np.sum(ev["t_start"] < 3.5) > 0 and np.sum(ev["t_start"] >= 3.5) > 0
    kept = ev[ev["t_start"] >= 3.5]
    segs = res.segments["segment"]
    expected = np.array([np.sum(kept["segment"] == s) for s in segs])
    np.testing.assert_array_equal(res.segments["contacts"], expected)
    np.testing.assert_array_equal(res.segments["carried_contacts"], 0)
    observed = res.provenance["simulated_time"] - 3.5
    assert res.technology["observation_start"] == 3.5
    assert res.technology["observed_time"] == pytest.approx(observed, rel=1e-12)
    np.testing.assert_allclose(res.segments["rate"], res.segments["count"] / observed, rtol=1e-9)
    assert res.provenance["observation_from"] == 3.5
    assert res.provenance["observation_rule"] == "observe_from_ms"
    # the fields: container frame, the snapshots every round(0.5 ms / dt) steps from 3.5 ms on
    # (no whole period of 16.7 ms)
    dt, steps = res.provenance["dt"], res.provenance["steps"]
    every = int(round(0.5 / dt))
    taken = np.arange(every, steps + 1, every) * dt
    assert res.fields["frame"] == "container" and res.fields["whole_periods"] == 0
    assert res.fields["n_snapshots"] == np.sum(taken >= 3.5) >= 8
    assert res.fields["t_start"] == 3.5


# ---------------------------------------------------------------- fields in the container frame
LAW = MotionLaw(centre=(1.0, -2.0),
                translation=(Harmonic(0.03, (2.0, 2.0), (np.pi / 2, 0.0)),),
                rotation=(RotationHarmonic(0.03, np.radians(3.0), 0.4),))


def _bed():
    g = np.arange(-15.0, 15.5, 1.0)
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel()])


def test_a_bed_moving_with_its_container_has_zero_fields_in_the_container_frame():
    X = _bed()
    grid = np.linspace(-4.0, 4.0, 9)
    moving = FieldAverager(grid, grid, 1.0, frame=LAW, frame_name="container")
    lab = FieldAverager(grid, grid, 1.0)
    for t in np.linspace(0.0, 40.0, 17):
        x, v = LAW.position(X, t), LAW.velocity(X, t)       # media velocity = container's field
        moving.add(x, v, 0.02, 0.4, t)
        lab.add(x, v, 0.02, 0.4)
    out = moving.result()
    np.testing.assert_allclose(out["velocity"], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["temperature"], 0.0, atol=1e-20)
    # the bed stays where it is in the container frame: the unit lattice's packing pi R^2
    np.testing.assert_allclose(out["packing_fraction"], np.pi * 0.16, rtol=1e-6)
    assert out["frame"] == "container"
    # the lab frame sees the circular motion: a velocity variance of about v_peak^2 / 4
    assert np.nanmin(lab.result()["temperature"]) > 0.1 * LAW.peak_speed() ** 2 / 4


def test_fields_average_whole_periods_from_the_window_start():
    """Media at rest in the lab move at -v_c(t) in the frame of a container on a circular path:
    over whole periods (12 snapshots each) their mean is zero, over 2.5 periods it is not."""
    law = MotionLaw(translation=(Harmonic(0.05, (1.0, 1.0), (np.pi / 2, 0.0)),))   # period 20 ms
    X = _bed()
    grid = np.linspace(-2.0, 2.0, 5)
    f = FieldAverager(grid, grid, 1.0, frame=law, t_start=10.0, period=20.0)
    times = 10.0 + 20.0 / 12 * (np.arange(30) + 0.5)           # 10 ms to 60 ms: 2.5 periods
    for t in [0.0, 5.0, *times]:
        f.add(X, np.zeros_like(X), 0.02, 0.4, t)
    out = f.result()
    assert out["n_snapshots"] == 24 and out["whole_periods"] == 2 and out["t_start"] == 10.0
    # -v_c averaged over whole periods, weighted by the kernels' density: zero by symmetry of the
    # 12 phases; the density is the time average of the lattice displaced by -d(t)
    v = out["velocity"]
    assert np.nanmax(np.abs(v)) < 1e-3 * law.peak_speed()
    np.testing.assert_allclose(out["packing_fraction"], np.pi * 0.16, rtol=1e-3)
    every = FieldAverager(grid, grid, 1.0, frame=law, t_start=10.0)
    for t in times:
        every.add(X, np.zeros_like(X), 0.02, 0.4, t)
    assert every.result()["n_snapshots"] == 30
    assert np.nanmax(np.abs(every.result()["velocity"])) > 0.02 * law.peak_speed()


def test_transient_script_measures_whole_periods(tmp_path):
    """scripts/transient.py on the box of 100 media shaken at 500 Hz (period 2 ms) for 8 ms: four
    periods, whose rates add up to the part's impacts in the event log, and the bed's energy
    grows from the media placed at rest as they fall."""
    import json
    import os
    import subprocess
    import sys
    doc = _box()
    doc["media"]["count"] = 100
    doc["bodies"][0]["motion"]["harmonics"][0]["frequency_hz"] = 500.0
    doc["bodies"][0]["motion"]["harmonics"][0]["amplitude_mm"] = [0.1, 0.1]
    path = tmp_path / "box.toml"
    path.write_text(parse_scene(doc).to_toml())
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    subprocess.run([sys.executable, os.path.join(root, "scripts", "transient.py"), str(path),
                    "--out", str(tmp_path / "run"), "--platform", "CPU"], check=True,
                   env={**os.environ, "PYTHONPATH": root}, capture_output=True)
    out = json.loads((tmp_path / "run" / "transient.json").read_text())
    assert out["period"] == pytest.approx(2.0) and out["t0"] == 0.0
    rows = out["periods"]
    assert [r["period"] for r in rows] == [1, 2, 3, 4]
    res = read_results(tmp_path / "run" / "results.h5")
    ev = res.events
    hits = (ev["body"] == 1) & (ev["v_n"] >= res.technology["min_speed"]) & (ev["t_start"] > 0)
    end = 2.0 * len(rows)
    impacts = np.sum(hits & (ev["t_start"] < end))
    assert impacts > 0 and sum(r["rate"] * 2.0 for r in rows) == pytest.approx(impacts)
    assert rows[0]["ke_lab"] < rows[1]["ke_lab"] < rows[2]["ke_lab"]
