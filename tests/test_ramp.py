"""The motion-law ramp (MotionLaw.ramp, scene key ramp_ms) in every engine and in scene files.

The serial engine and the OpenMM engines (native DEMAdamsIntegrator on Reference, CPU and OpenCL,
the CustomIntegrator on Reference) run a box of media whose ramped motion starts at rest; the
boundary states the engines compute (the plugin evaluates the law in C++ and in the common kernel)
agree with vibro_openmm.motion, and the trajectories agree as in tests/test_engine.py. Units: mm,
ms, g.
"""

import tomllib

import numpy as np
import pytest

from engine_cases import FRICTION_MODEL, SOFT, vibrating_box
from test_engine import platform_params, relative_error
from vibro_openmm.engine import OpenMMEngine
from vibro_openmm.motion import Harmonic, MotionLaw, RotationHarmonic
from vibro_openmm.serial import SerialEngine

#: Elliptic 50 Hz vibration with rocking, ramped over 0.5 ms (dt is about 5 microseconds: 200
#: steps reach past it; a short ramp, its s' and s'' large).
RAMP = 0.5


def ramped_motion(ramp=RAMP):
    return MotionLaw(translation=(Harmonic(0.05, (0.3, 0.5), (np.pi / 2, 0.0)),),
                     rotation=(RotationHarmonic(0.05, np.radians(0.5), 0.3),), ramp=ramp)


def ramped_box(ramp=RAMP):
    return vibrating_box(100, SOFT, FRICTION_MODEL, restitution=0.7, friction=0.4, speed=0.5,
                         spin=0.3, gap=0.02, fill=0.97, motion=ramped_motion(ramp))


def _law_state(system, t):
    """Boundary positions and velocities of vibro_openmm.motion at t."""
    p, v, _, _ = system.boundary_state(t)
    return p, v


@pytest.mark.parametrize("platform,tolerance", platform_params())
def test_ramped_box_matches_serial(platform, tolerance):
    system = ramped_box()
    n = system.n_media
    serial = SerialEngine(system, "abm4_pece")
    engine = OpenMMEngine(system, "abm4_pece", platform=platform)
    assert engine.native
    # the ramp starts the box at rest: no velocity jump at t = 0 (up to 0.2 m/s without it)
    assert np.all(engine.velocities[n:] == 0.0) and np.all(serial.velocities[n:] == 0.0)
    assert np.all(engine.omega[n:] == 0.0)
    unramped = OpenMMEngine(ramped_box(0.0), "abm4_pece", platform="Reference")
    assert np.max(np.abs(unramped.velocities[n:])) > 0.1
    checked = []
    for chunk in (5, 15, 60, 120):  # inside the ramp (dt is a few microseconds) and past it
        serial.step(chunk)
        engine.step(chunk)
        t = engine.time
        assert t == pytest.approx(serial.time, rel=1e-14)
        p, v = _law_state(system, t)
        # the plugin's motion law (C++ / common kernel) against vibro_openmm.motion
        law_tol = 1e-12 if platform == "Reference" else tolerance
        assert relative_error(engine.positions[n:], p) < law_tol
        assert np.max(np.abs(engine.velocities[n:] - v)) < law_tol * np.max(np.abs(v))
        assert relative_error(engine.positions, serial.positions) < tolerance
        assert relative_error(engine.velocities, serial.velocities) < tolerance
        assert relative_error(engine.omega, serial.omega) < tolerance
        assert relative_error(engine.angle, serial.angle) < tolerance
        checked.append(t)
    assert checked[0] < RAMP < checked[-1], checked
    assert engine.kinetic_energy() == pytest.approx(serial.kinetic_energy(), rel=tolerance)
    # past the ramp the box moves at the full amplitude: 0.5 mm x 2 pi 50 Hz = 0.157 m/s peak
    assert np.max(np.abs(engine.velocities[n:, 1])) > 0.05


def test_ramped_custom_integrator_matches_native_on_reference():
    system = ramped_box()
    native = OpenMMEngine(system, "abm4_pece", platform="Reference", integrator_impl="native")
    custom = OpenMMEngine(system, "abm4_pece", platform="Reference", integrator_impl="custom")
    assert native.native and not custom.native
    for chunk in (20, 180):
        native.step(chunk)
        custom.step(chunk)
        for name in ("positions", "velocities", "omega", "angle"):
            assert relative_error(getattr(native, name), getattr(custom, name)) < 1e-9, name
    p, v = _law_state(system, custom.time)
    n = system.n_media
    assert relative_error(custom.positions[n:], p) < 1e-12
    assert relative_error(custom.velocities[n:], v) < 1e-12


def test_ramp_survives_the_xml_round_trip():
    import openmm
    engine = OpenMMEngine(ramped_box(), "abm4_pece", platform="Reference")
    xml = openmm.XmlSerializer.serialize(engine.integrator)
    assert 'ramp=".5"' in xml  # OpenMM writes 0.5 as .5
    assert engine.integrator.getBodyRamp(0) == RAMP
    copy = openmm.XmlSerializer.deserialize(xml)  # an openmm.Integrator: compare its XML
    assert openmm.XmlSerializer.serialize(copy) == xml
    # a file of proxy version 1 (before the ramp) loads, its bodies unramped
    old = xml.replace('version="2"', 'version="1"', 1)
    assert old != xml
    again = openmm.XmlSerializer.serialize(openmm.XmlSerializer.deserialize(old))
    assert 'ramp="0"' in again and 'ramp=".5"' not in again


@pytest.mark.parametrize("value", ["-5.0", "inf", "nan"])
def test_bad_ramp_ms_exits_2_through_the_cli(tmp_path, capsys, value):
    from test_job import BOX
    from vibro_openmm.cli import main
    text = BOX.replace("[bodies.motion]\n", f"[bodies.motion]\nramp_ms = {value}\n", 1)
    assert f"ramp_ms = {value}" in text and tomllib.loads(text)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--platform", "CPU", "--progress", "quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "bodies[0].motion.ramp_ms" in err and "a finite number >= 0" in err
    assert "Traceback" not in err and not out.exists()
