"""Softened moduli (``contact.stiffness_scale``): the dynamics at E x scale, every impact reported
as the real moduli give it (vibro_openmm.contact.real_moduli_events, docs/model.md "Softened
moduli").

The reference is the same impact run at the real moduli, and the analytic Hertz values: a
reconstruction that used the wrong exponent, or none, misses them by scale^(-2/5) = 6.3 at 0.01.
"""

import numpy as np
import pytest

from vibro_openmm import contact
from vibro_openmm.contact import ContactModel, PairProperties, hertz_contact_time
from vibro_openmm.engine.runner import OpenMMEngine
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.serial.engine import SerialEngine
from vibro_openmm.validation import FLAT_WALL_HALF_LENGTH, make_system

RADIUS = 1.5                         # mm
SPEED = 0.5                          # m/s, normal impact on a flat wall
SCALE = 0.01
LAWS = ("hertz", "hertz_kuwabara_kono", "hertz_tsuji", "linear")
#: A flat wall: one straight arc under the ball (R* = R).
WALL = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]],
        "half_length": FLAT_WALL_HALF_LENGTH * RADIUS}


def wall_impact(normal, scale, engine):
    """Peak force (N), duration (ms) and largest overlap (mm) of one ball hitting a flat wall at
    SPEED, the moduli x ``scale``, reconstructed to the real moduli; and the time step (ms)."""
    system = make_system([[0.0, RADIUS + 0.002]], [[0.0, -SPEED]], RADIUS, walls=WALL,
                         properties=PairProperties(0.7, 0.0),
                         model=ContactModel(normal, "none"), speed_ref=SPEED)
    system.table = contact.softened_table(system.table, scale)
    dt = float(system.table.contact_time[0, 1]) / 200
    make = SerialEngine if engine == "serial" else \
        (lambda s, scheme, step: OpenMMEngine(s, scheme, step, platform="CPU"))
    eng = make(system, "abm4_pece", dt)
    eng.step(int(3 * 200))
    [event] = contact.real_moduli_events(eng.drain_events(), scale, normal)
    return float(event["f_max"]), float(event["duration"]), float(event["delta_max"]), dt


@pytest.mark.parametrize("engine", ["serial", "openmm"])
@pytest.mark.parametrize("normal", LAWS)
def test_softened_impact_reconstructs_real_impact(normal, engine):
    f1, d1, x1, dt1 = wall_impact(normal, 1.0, engine)
    fs, ds, xs, dts = wall_impact(normal, SCALE, engine)
    stretch = SCALE ** (-0.5 if normal == "linear" else -0.4)
    assert dts == pytest.approx(dt1 * stretch, rel=1e-12)
    assert fs == pytest.approx(f1, rel=0.01)
    assert ds == pytest.approx(d1, rel=0.01)
    assert xs == pytest.approx(x1, rel=0.01)


def test_softened_hertz_impact_against_analytic_duration():
    """The elastic Hertz impact at scale 0.01, reconstructed, lasts Johnson's 2.868 (m*^2 / (R*
    E*^2 v))^(1/5) at the real E* (a flat wall: R* = R)."""
    f, duration, _, _ = wall_impact("hertz", SCALE, "serial")
    real = make_system([[0.0, RADIUS + 0.002]], [[0.0, -SPEED]], RADIUS, walls=WALL,
                       properties=PairProperties(1.0, 0.0),
                       model=ContactModel("hertz", "none"), speed_ref=SPEED)
    m = float(real.mass[0])
    expected = hertz_contact_time(m, RADIUS, float(real.table.e_star[0, 1]), SPEED)
    assert duration == pytest.approx(expected, rel=0.01)


def test_real_moduli_events_leaves_speeds_and_works():
    events = np.zeros(3, dtype=EVENT_DTYPE)
    events["f_max"], events["duration"], events["delta_max"] = 2.0, 0.1, 0.01
    events["v_n"], events["w_n"], events["w_t"] = 0.3, 1e-3, 2e-4
    out = contact.real_moduli_events(events, 0.1, "hertz_tsuji")
    stretch = 0.1 ** -0.4
    np.testing.assert_allclose(out["f_max"], 2.0 * stretch)
    np.testing.assert_allclose(out["duration"], 0.1 / stretch)
    np.testing.assert_allclose(out["delta_max"], 0.01 / stretch)
    for name in ("v_n", "w_n", "w_t"):
        np.testing.assert_array_equal(out[name], events[name])
    assert contact.real_moduli_events(events, 1.0, "hertz") is events



def _box_file(tmp_path, scale):
    import tomllib
    from vibro_openmm.scene import dump_toml
    from test_job import BOX
    doc = tomllib.loads(BOX)
    doc["contact"]["stiffness_scale"] = scale
    path = tmp_path / f"box_{scale}.toml"
    path.write_text(dump_toml(doc))
    return path


@pytest.mark.parametrize("scale", [0.0, -0.1, 1.5])
def test_bad_stiffness_scale_exits_2_and_writes_nothing(tmp_path, capsys, scale):
    from vibro_openmm.cli import main
    out = tmp_path / "out"
    code = main(["run", str(_box_file(tmp_path, scale)), "--out", str(out), "--platform", "CPU",
                 "--progress", "quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert f"contact.stiffness_scale = {scale!r}" in err and "(0, 1]" in err
    assert "Traceback" not in err and not out.exists()


def test_a_softened_run_records_its_scale_and_steps_longer(tmp_path):
    from vibro_openmm.job import JobOptions, run_job
    from vibro_openmm.results import read_results
    from vibro_openmm.scene import load_scene
    runs = {}
    for scale in (1.0, 0.1):
        out = tmp_path / f"run_{scale}"
        run_job(load_scene(_box_file(tmp_path, scale)), out,
                JobOptions(platform="CPU", progress="quiet", duration=2.0))
        runs[scale] = read_results(out / "results.h5").provenance
    assert runs[0.1]["stiffness_scale"] == 0.1 and runs[1.0]["stiffness_scale"] == 1.0
    assert runs[0.1]["dt"] == pytest.approx(runs[1.0]["dt"] * 0.1 ** -0.4, rel=1e-9)


def test_settling_softens_relative_to_the_real_moduli(tmp_path):
    """run.settle_softening is a factor on the real moduli: a run at stiffness_scale 0.01 settles
    at 1e-3 / 0.01 = 0.1 of its own moduli (not 1e-3 of them, 1e-5 of the real ones), and a run
    softer than the settling factor settles at its own moduli."""
    from vibro_openmm.job import settle_request
    from vibro_openmm.scene import load_scene
    assert settle_request(load_scene(_box_file(tmp_path, 0.01))) == pytest.approx(0.1)
    assert settle_request(load_scene(_box_file(tmp_path, 1e-4))) == 1.0
    assert settle_request(load_scene(_box_file(tmp_path, 1.0))) == pytest.approx(1e-3)
