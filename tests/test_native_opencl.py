"""The native ABM4 integrator's common CUDA/OpenCL kernel, run on OpenCL (PoCL on a CPU in CI).

The same tests run on CUDA with
``VIBRO_GPU_PLATFORM=CUDA python -m pytest tests/test_native_opencl.py`` (the environment variable
names the OpenMM platform; default OpenCL).

Two independent references: the native kernel of the Reference platform (double precision, exact
double forces) and OpenMM's CustomIntegrator of the same scheme on the platform under test (its own
expression kernels, same forces). The forces of a GPU platform are accumulated in 2^-32 fixed point
(and the CustomIntegrator reads them back scaled by 1/0xFFFFFFFF, 2.3e-10 too large), and the
contact dynamics amplify such differences step by step, so "rounding level" over hundreds of steps
is measured against the platform's own CustomIntegrator: the native kernel must be as close to the
Reference as the CustomIntegrator is (within a factor 2) and closer to the CustomIntegrator than
either is to the Reference; over the 3 start-up steps, before the amplification, it must agree with
the Reference to 1e-13 (double) or 1e-12 (mixed: positions stored as float and float remainder).
Units: mm, ms, g.
"""

import os

import numpy as np
import openmm
import pytest

import plugin_cases
from test_native import (STATE, _relative, check_resume_is_exact, elastic_bed, rocking_box,
                         shaken_part)
from vibro_openmm.engine import OpenMMEngine

PLATFORM_NAMES = [openmm.Platform.getPlatform(k).getName()
                  for k in range(openmm.Platform.getNumPlatforms())]
#: The platform under test.
GPU = os.environ.get("VIBRO_GPU_PLATFORM", "OpenCL")
pytestmark = pytest.mark.skipif(GPU not in PLATFORM_NAMES,
                                reason=f"no {GPU} platform (OpenCL: install pocl-opencl-icd)")
import vibro_openmm.plugin  # noqa: F401  (loads the plugin: a broken build fails, never skips)

#: Agreement with the Reference over the start-up steps, per precision (see the module docstring).
STARTUP_TOLERANCE = {"double": 1e-13, "mixed": 1e-12}
#: Steps of the long comparison: past OpenMM's atom reordering after 250 steps.
STEPS = 300


def atom_order(engine):
    """The platform's atom order of an engine's Context (sorted index -> System index)."""
    return plugin_cases.atom_order(engine.context, engine.system.n_particles)


def _engines(system, scheme, precision, fused=None):
    reference = OpenMMEngine(system, scheme, platform="Reference")
    native = OpenMMEngine(system, scheme, platform=GPU, precision=precision, fused=fused)
    custom = OpenMMEngine(system, scheme, platform=GPU, precision=precision, fused=fused,
                          integrator_impl="custom")
    assert reference.native and native.native and not custom.native, native.reasons
    return reference, native, custom


def _step(engines, n):
    for engine in engines:
        engine.step(n)


@pytest.mark.parametrize("precision, fused", [("double", False), ("mixed", True)])
@pytest.mark.parametrize("scheme", ["abm4_pece", "abm4_pec"])
def test_native_gpu_matches_reference_and_custom(scheme, precision, fused):
    """In split mode (double precision here, where the CustomNonbondedForce's elastic term has
    double positions) its CustomNonbondedForce asks OpenMM for a neighbour list, so OpenMM reorders
    the atoms during the run and the Adams history must follow; the fused force keeps its own cell
    list, and nothing reorders."""
    system = rocking_box()
    reference, native, custom = _engines(system, scheme, precision, fused=fused)
    first_order = atom_order(native)
    _step((reference, native, custom), 3)
    for name in STATE:
        assert _relative(getattr(native, name), getattr(reference, name)) <= \
            STARTUP_TOLERANCE[precision], name
    _step((reference, native, custom), STEPS - 3)
    assert native.n_steps == STEPS and native.time == pytest.approx(reference.time, rel=1e-15)
    order = atom_order(native)
    assert np.array_equal(order, first_order) == fused  # OpenMM reordered the atoms (split mode)
    n = system.n_media
    assert np.max(np.abs(native.omega[:n] - system.omega[:n])) > 0.05  # friction spun the balls
    for name in STATE:
        a, b, c = (getattr(e, name) for e in (native, custom, reference))
        assert np.all(np.isfinite(a))
        to_reference, custom_to_reference = _relative(a, c), _relative(b, c)
        assert to_reference <= 2.0 * custom_to_reference + 1e-13, name
        assert _relative(a, b) <= custom_to_reference + 1e-13, name
        assert to_reference <= 1e-3, name  # chaotic growth of rounding differences, bounded
    scale = abs(reference.kinetic_energy())
    assert abs(native.kinetic_energy() - reference.kinetic_energy()) <= \
        2.0 * abs(custom.kinetic_energy() - reference.kinetic_energy()) + 1e-13 * scale
    # the Adams history, in System order whatever the atom order (a history out of order would be
    # O(1) off; 1e-6: in mixed precision the accelerations carry the ~1e-8 velocity differences of
    # the two integrators through the stiff contact damping, 9e-8 here for a0)
    for name in ("a0", "u0", "a3", "phi"):
        a = np.asarray(native.integrator.getPerDofVariableByName(name))
        b = np.asarray(custom.integrator.getPerDofVariableByName(name))
        c = np.asarray(reference.integrator.getPerDofVariableByName(name))
        assert _relative(a, c) <= 2.0 * _relative(b, c) + 1e-6, name
    events = [e.drain_events() for e in (native, custom, reference)]
    assert len(events[0]) == len(events[1]) == len(events[2]) > 0


def test_native_gpu_drag_two_harmonics_and_a_fixed_part():
    system = shaken_part()
    reference, native, custom = _engines(system, "abm4_pece", "double")
    _step((reference, native, custom), 3)
    for name in STATE:
        assert _relative(getattr(native, name), getattr(reference, name)) <= 1e-13, name
    _step((reference, native, custom), 197)
    for name in STATE:
        a, b, c = (getattr(e, name) for e in (native, custom, reference))
        assert _relative(a, c) <= 2.0 * _relative(b, c) + 1e-13, name
        assert _relative(a, c) <= 1e-6, name


@pytest.mark.parametrize("scheme", ["abm4_pece", "abm4_pec"])
def test_native_gpu_without_plugin_force(scheme):
    """Elastic bed of the CustomNonbondedForce alone: no bodies, no sample parameter, no spins."""
    reference, native, custom = _engines(elastic_bed(), scheme, "double")
    assert native.force is None
    _step((reference, native, custom), 3)
    for name in STATE:
        assert _relative(getattr(native, name), getattr(reference, name)) <= 1e-13, name
    _step((reference, native, custom), STEPS - 3)
    assert native.elastic_energy() > 0
    for name in STATE:
        a, b, c = (getattr(e, name) for e in (native, custom, reference))
        assert _relative(a, c) <= 2.0 * _relative(b, c) + 1e-13, name
        assert _relative(a, c) <= 1e-6, name


@pytest.mark.parametrize("scheme", ["abm4_pece", "abm4_pec"])
def test_native_gpu_resume_is_exact(scheme, tmp_path):
    """Checkpoint inside the start-up and after it; the resumed run passes a reordering."""
    resumed, whole = check_resume_is_exact(scheme, tmp_path, STEPS, platform=GPU,
                                           precision="mixed")
    for name in ("a0", "u3", "phi"):
        assert np.array_equal(resumed.integrator.getPerDofVariableByName(name),
                              whole.integrator.getPerDofVariableByName(name)), name


#: Sorted against unsorted run after STEPS steps (largest relative difference of the state). The
#: forces are fixed-point sums, exact in any order, but the atom that computes a pair may change
#: with the order, and with it the last bits of the pair's force: none seen in mixed and double,
#: 5e-6 in single.
SORT_TOLERANCE = {"single": 5e-5, "mixed": 1e-12, "double": 1e-12}


@pytest.mark.parametrize("scheme, precision", [("abm4_pece", "mixed"), ("abm4_pec", "mixed"),
                                               ("abm4_pece", "double"), ("abm4_pece", "single")])
def test_spatial_sort_keeps_the_trajectory(scheme, precision, monkeypatch):
    """Where the System has the DEM contact force alone (fused mode: OpenMM never reorders its
    atoms), the native integrator renumbers them along a Hilbert curve every
    VIBRO_DEM_SORT_INTERVAL steps: the atom order changes, and the state and the events are the
    unsorted run's to rounding (SORT_TOLERANCE; the Adams history and the force's per-particle
    data follow the order)."""
    system = rocking_box()
    engines = {}
    for interval in ("40", "0"):
        monkeypatch.setenv("VIBRO_DEM_SORT_INTERVAL", interval)
        engines[interval] = OpenMMEngine(system, scheme, platform=GPU, precision=precision,
                                         fused=True)
    start = atom_order(engines["40"])
    _step(engines.values(), STEPS)  # sorted after every 40 steps; OpenMM never reorders here
    sorted_run, plain = engines["40"], engines["0"]
    assert not np.array_equal(atom_order(sorted_run), start)
    assert np.array_equal(atom_order(plain), start)
    for name in STATE:
        assert _relative(getattr(sorted_run, name), getattr(plain, name)) <= \
            SORT_TOLERANCE[precision], name
    a, b = sorted_run.drain_events(), plain.drain_events()
    key = ["segment", "particle", "body"]
    assert len(a) > 0 and np.array_equal(np.sort(a[key], order=key), np.sort(b[key], order=key))


def test_sort_interval_is_checked(monkeypatch):
    monkeypatch.setenv("VIBRO_DEM_SORT_INTERVAL", "-3")
    with pytest.raises(openmm.OpenMMException, match="VIBRO_DEM_SORT_INTERVAL"):
        OpenMMEngine(rocking_box(), "abm4_pece", platform=GPU, precision="mixed", fused=True)
