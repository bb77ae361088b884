"""The native ABM4 integrator (DEMAdamsIntegrator) against its definition, the CustomIntegrator.

The CustomIntegrator of vibro_openmm.engine.integrators is an independent implementation of the same
stages (Lepton expressions evaluated by OpenMM); both run the same System and forces, so on the
double-precision Reference and CPU platforms they must agree to rounding, over the start-up and the
Adams steps, with friction, spins, a moving and rocking box, a fixed part, gravity and drag.
"""

import dataclasses

import numpy as np
import pytest

from engine_cases import (ELASTIC_MODEL, FRICTION_MODEL, RADIUS, SOFT, STEEL, media_system,
                          pair_table, vibrating_box)
from vibro_openmm.engine import OpenMMEngine
from vibro_openmm.engine.runner import load_checkpoint, save_checkpoint
from vibro_openmm.errors import UserError
from vibro_openmm.motion import Harmonic, MotionLaw

import vibro_openmm.plugin  # noqa: F401  (loads the plugin: a broken build fails, never skips)

SCHEMES = ("abm4_pece", "abm4_pec")
STATE = ("positions", "velocities", "omega", "angle")


def _relative(a, b):
    """Largest difference over the largest magnitude (the difference itself where b is all zero)."""
    return float(np.max(np.abs(a - b)) / (np.max(np.abs(b)) or 1.0))


def rocking_box():
    """100 soft balls, friction, spins, in a box vibrating elliptically and rocking."""
    return vibrating_box(100, SOFT, FRICTION_MODEL, restitution=0.7, friction=0.4, speed=0.5,
                         spin=0.3, gap=0.02, fill=0.97)


def shaken_part():
    """80 balls, friction, a fixed part, a box shaken by two translation harmonics, drag."""
    motion = MotionLaw(translation=(Harmonic(0.05, (0.3, 0.5), (np.pi / 2, 0.0)),
                                    Harmonic(0.11, (0.05, 0.0), (0.3, 0.0))))
    system = vibrating_box(80, SOFT, FRICTION_MODEL, restitution=0.6, friction=0.3, speed=0.5,
                           spin=0.2, motion=motion, part=4.0)
    return dataclasses.replace(system, drag_linear=0.02, drag_angular=0.05)


def elastic_bed():
    """64 steel balls, elastic, no boundaries (no sample parameter), gravity and drag."""
    rng = np.random.default_rng(3)
    xy = np.array([(i, j) for i in range(8) for j in range(8)], float) * 2.01 * RADIUS
    return media_system(xy, rng.normal(0, 1.0, (64, 2)), pair_table(STEEL, ELASTIC_MODEL), STEEL,
                        gravity=(0, -9.8e-3), drag=(0.01, 0.0))


def _pair(system, scheme, platform):
    native = OpenMMEngine(system, scheme, platform=platform, integrator_impl="native")
    custom = OpenMMEngine(system, scheme, platform=platform, integrator_impl="custom")
    assert native.native and not custom.native
    return native, custom


def _compare(native, custom, tolerance):
    assert native.n_steps == custom.n_steps
    assert native.time == pytest.approx(custom.time, rel=1e-15)
    for name in STATE:
        a, b = getattr(native, name), getattr(custom, name)
        assert np.all(np.isfinite(a))
        assert _relative(a, b) <= tolerance, name
    assert native.kinetic_energy() == pytest.approx(custom.kinetic_energy(), rel=tolerance)
    assert native.elastic_energy() == pytest.approx(custom.elastic_energy(), rel=tolerance,
                                                    abs=1e-15)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("scene", [rocking_box, shaken_part])
def test_native_matches_custom_on_reference_over_1000_steps(scene, scheme):
    system = scene()
    native, custom = _pair(system, scheme, "Reference")
    native.step(3)  # start-up alone
    custom.step(3)
    _compare(native, custom, 1e-12)
    native.step(997)
    custom.step(997)
    n = system.n_media
    assert np.max(np.abs(native.omega[:n] - system.omega[:n])) > 0.05  # friction spun the balls
    _compare(native, custom, 1e-12)
    a, b = native.drain_events(), custom.drain_events()
    assert len(a) == len(b) > 0
    a.sort(order=["particle", "segment", "t_start"])
    b.sort(order=["particle", "segment", "t_start"])
    for name in a.dtype.names:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_native_matches_custom_without_plugin_force(scheme):
    native, custom = _pair(elastic_bed(), scheme, "Reference")
    assert native.force is None
    native.step(300)
    custom.step(300)
    assert native.elastic_energy() > 0
    _compare(native, custom, 1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_native_matches_custom_on_cpu(scheme):
    native, custom = _pair(rocking_box(), scheme, "CPU")
    native.step(300)
    custom.step(300)
    _compare(native, custom, 1e-11)
    assert len(native.drain_events()) == len(custom.drain_events())


def check_resume_is_exact(scheme, tmp_path, steps, **engine_options):
    """A run of ``steps`` against one checkpointed inside the start-up (and set back there),
    saved at step 100 and resumed in a new engine: state and events bit-identical.

    Returns the resumed and the uninterrupted engines."""
    system = rocking_box()
    whole = OpenMMEngine(system, scheme, **engine_options)
    assert whole.native
    whole.step(steps)
    events_whole = whole.drain_events()
    first = OpenMMEngine(system, scheme, **engine_options)
    first.step(2)  # inside the start-up
    inside = first.get_state()
    first.step(5)
    first.set_state(inside)  # back into the start-up, then on past it
    first.step(98)
    path = tmp_path / "state.h5"
    save_checkpoint(path, first.get_state())
    events = [first.drain_events()]
    resumed = OpenMMEngine(system, scheme, **engine_options)
    resumed.set_state(load_checkpoint(path))
    assert resumed.n_steps == 100
    resumed.step(steps - 100)
    events = np.concatenate(events + [resumed.drain_events()])
    assert resumed.time == whole.time
    for name in STATE:
        assert np.array_equal(getattr(resumed, name), getattr(whole, name)), name
    assert len(events) == len(events_whole) > 0
    for name in events.dtype.names:
        assert np.array_equal(np.sort(events[name]), np.sort(events_whole[name])), name
    return resumed, whole


@pytest.mark.parametrize("scheme", SCHEMES)
def test_native_resume_is_exact_on_reference(scheme, tmp_path):
    check_resume_is_exact(scheme, tmp_path, 250, platform="Reference")


def test_impl_choice_fallback_and_state_mismatch():
    system = rocking_box()
    verlet = OpenMMEngine(system, "verlet", platform="Reference")
    assert not verlet.native
    assert "CustomIntegrator: scheme 'verlet' has no native kernel" in verlet.reasons[-1]
    custom = OpenMMEngine(system, "abm4_pece", platform="Reference", integrator_impl="custom")
    native = OpenMMEngine(system, "abm4_pece", platform="Reference")
    with pytest.raises(UserError, match="integrator_impl"):
        native.set_state(custom.get_state())
    with pytest.raises(UserError, match="integrator_impl = 'fast'"):
        OpenMMEngine(system, "abm4_pece", platform="Reference", integrator_impl="fast")


def test_xml_round_trip_runs_the_same_trajectory():
    import openmm
    engine = OpenMMEngine(rocking_box(), "abm4_pec", platform="Reference")
    xml = openmm.XmlSerializer.serialize(engine.integrator)
    copy = openmm.XmlSerializer.deserialize(xml)
    assert openmm.XmlSerializer.serialize(copy) == xml
    start = engine.context.getState(getPositions=True, getVelocities=True)
    context = openmm.Context(engine.built.system, copy,
                             openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(start.getPositions())
    context.setVelocities(start.getVelocities())
    engine.step(20)
    copy.step(20)
    x = context.getState(getPositions=True).getPositions(asNumpy=True)._value[:, 0:2]
    assert np.array_equal(x, engine.positions)


def test_platforms_without_a_native_kernel_fall_back():
    from vibro_openmm.engine.native import native_unavailable
    assert native_unavailable("abm4_pece", "Reference") is None
    assert native_unavailable("abm4_pec", "CPU") is None
    assert native_unavailable("abm4_pece", "OpenCL") is None
    assert native_unavailable("abm4_pec", "CUDA") is None
    assert "platform HIP has no native integrator kernel" in native_unavailable("abm4_pece", "HIP")
    assert "verlet" in native_unavailable("verlet", "CPU")
