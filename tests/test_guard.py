"""The overlap guard sees every force evaluation of every step, whatever the blocks a run is cut
into (vibro_openmm.guard): the same run stops at the same step with a trajectory written every 3
steps and without one, on the serial engine and the OpenMM engine (Reference, CPU, OpenCL); the
largest overlap of n steps taken at once is the largest of the same steps taken one by one. The
plugin force's overlap record (DEMContactForce.getStepMaxOverlapFractions): the record of n steps
is the records of the steps one by one, a step's element is its deepest evaluation, the GPU record
grows past its first capacity, a restored state starts a new one. The limit: the engines'
``overlap_limit``, the scene key ``run.overlap_limit``.

The case: a soft ball thrown head-on at a flat wall (a pseudo-particle of R_b = 1e4 R), whose
elastic Hertz overlap peaks at (15 m v^2 / (16 E* sqrt(R*)))^(2/5); at the speed v_lim that peak is
OVERLAP_LIMIT R. The contact lasts about 50 steps at the default time step (1/50 of the contact
time), the overlap stays above the limit for a few steps around the peak at 1.03 v_lim, and the ball
is off the wall again long before 150 steps. Units: mm, ms, g; m/s.
"""

import math
import tomllib

import numpy as np
import pytest

from engine_cases import FRICTION_MODEL, SOFT, vibrating_box
from test_engine import platform_marks
from vibro_openmm.contact import ContactModel
from vibro_openmm.engine import OpenMMEngine
from vibro_openmm.errors import UserError
from vibro_openmm.guard import OVERLAP_LIMIT, GuardError
from vibro_openmm.job import RunProgress, run_blocks
from vibro_openmm.serial import SerialEngine
from vibro_openmm.validation import make_system

RADIUS = 1.5
#: A flat floor: one straight arc 20 R long (R* = R, docs/model.md 2a).
FLOOR = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]], "half_length": 10.0 * RADIUS}
#: The engines: "serial", or the OpenMM engine on a platform.
ENGINES = [pytest.param(name, marks=platform_marks(name))
           for name in ("serial", "Reference", "CPU", "OpenCL")]
#: Steps of every run: through the whole impact.
STEPS = 150


def limit_speed():
    """v_lim, m/s: the head-on speed whose elastic Hertz overlap on the floor is OVERLAP_LIMIT R."""
    m = 4.0 / 3.0 * math.pi * RADIUS ** 3 * SOFT.density
    r_star = RADIUS
    e_star = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus * 2)
    return math.sqrt((OVERLAP_LIMIT * RADIUS) ** 2.5 * 16.0 * e_star * math.sqrt(r_star)
                     / (15.0 * m))


def thrown_ball(factor):
    """The soft ball touching the floor, moving into it at ``factor`` v_lim."""
    return make_system([[0.0, RADIUS]], [[0.0, -factor * limit_speed()]], RADIUS, walls=FLOOR,
                       material=SOFT, model=ContactModel("hertz", "none"))


def make_engine(name, system):
    """ABM4 PECE at the default time step: the serial engine or the OpenMM engine on ``name``."""
    if name == "serial":
        return SerialEngine(system, "abm4_pece")
    return OpenMMEngine(system, "abm4_pece", platform=name)


def guard_step(engine, every):
    """The step of the GuardError that stops ``STEPS`` steps run by the job's loop with blocks
    ending at the multiples of ``every`` (a trajectory's interval; [0]: none)."""
    with pytest.raises(GuardError, match="exceeds the limit") as stop:
        run_blocks(engine, 0, STEPS, every, lambda done, events: None, lambda done: None,
                   RunProgress("quiet", STEPS, engine.dt), math.inf)
    return stop.value.step


@pytest.mark.parametrize("name", ENGINES)
def test_the_verdict_and_its_step_do_not_depend_on_the_blocks(name):
    """At 1.03 v_lim the same stop at the same step: blocks of 3 steps (a trajectory every 3
    steps), one block of the whole run (no trajectory: its end finds the ball off the wall again)
    and steps one by one; the step is inside the contact, and the message names it."""
    system = thrown_ball(1.03)
    steps = [guard_step(make_engine(name, system), every) for every in ([3], [0], [1])]
    assert steps[0] == steps[1] == steps[2]
    assert 10 < steps[0] < 50
    engine = make_engine(name, system)
    engine.step(steps[0] - 1)                        # the steps before are below the limit
    with pytest.raises(GuardError, match=rf"at step {steps[0]} \(t = "):
        engine.step(1)


@pytest.mark.parametrize("name", ENGINES)
def test_the_largest_overlap_of_n_steps_is_that_of_the_steps_one_by_one(name):
    """At 0.9 v_lim (below the limit) through the impact: ``peak_overlap_fraction`` after STEPS
    steps at once equals the largest of the steps' own peaks, taken one step at a time; the ball
    is off the wall at the end, so the last step's overlap is none and the peak is mid-run."""
    system = thrown_ball(0.9)
    whole = make_engine(name, system)
    whole.step(STEPS)
    single = make_engine(name, system)
    per_step = []
    for _ in range(STEPS):
        single.peak_overlap_fraction = 0.0
        single.step(1)
        per_step.append(single.peak_overlap_fraction)
    assert whole.peak_overlap_fraction == max(per_step)
    assert per_step[-1] == 0.0
    assert whole.peak_overlap_fraction == pytest.approx(0.9 ** 0.8 * OVERLAP_LIMIT, rel=2e-3)


@pytest.mark.parametrize("platform", [pytest.param(name, marks=platform_marks(name))
                                      for name in ("Reference", "CPU", "OpenCL")])
@pytest.mark.parametrize("impl", ["native", "custom"])
def test_the_overlap_record_of_n_steps_is_that_of_the_steps_one_by_one(platform, impl):
    """100 soft balls with friction in a vibrating box, 40 steps of ABM4 PECE (the native
    integrator and the CustomIntegrator): the record of 40 steps taken at once is, element by
    element, the records of one step each; a read clears it."""
    system = vibrating_box(100, SOFT, FRICTION_MODEL, restitution=0.7, friction=0.4, speed=0.5,
                           spin=0.3, gap=0.02, fill=0.97)
    whole = OpenMMEngine(system, "abm4_pece", platform=platform, integrator_impl=impl)
    single = OpenMMEngine(system, "abm4_pece", platform=platform, integrator_impl=impl)
    whole.integrator.step(40)
    record = whole.force.getStepMaxOverlapFractions(whole.context)
    per_step = []
    for _ in range(40):
        single.integrator.step(1)
        per_step += single.force.getStepMaxOverlapFractions(single.context)
    assert len(record) == 40 and record == per_step and max(record) > 0.0
    assert whole.force.getStepMaxOverlapFractions(whole.context) == []


@pytest.mark.parametrize("platform", [pytest.param(name, marks=platform_marks(name))
                                      for name in ("Reference", "CPU", "OpenCL")])
def test_the_record_keeps_the_deepest_evaluation_of_a_step(platform):
    """Two evaluations at one step count, the ball pressed 5% of R into the floor and then 2%:
    the step's element is the deeper one, whichever came last."""
    engine = OpenMMEngine(thrown_ball(0.0), "abm4_pece", platform=platform)
    for depths in ((0.05, 0.02), (0.02, 0.05)):
        for depth in depths:
            x = np.zeros((engine.system.n_particles, 3))
            x[0, 1] = RADIUS * (1.0 - depth)
            engine.context.setPositions(x)
            engine.context.getState(getForces=True)
        record = engine.force.getStepMaxOverlapFractions(engine.context)
        assert record == [pytest.approx(0.05, rel=1e-5)]


@pytest.mark.parametrize("platform", [pytest.param(name, marks=platform_marks(name))
                                      for name in ("CPU", "OpenCL")])
def test_the_overlap_record_grows_past_its_first_capacity(platform):
    """4,200 steps without a read (the GPU record starts at 4,096 and grows): one element a step,
    as the Reference platform records them (the GPU in single precision); energies alone are not
    recorded, forces are, at the step count they are evaluated at."""
    system = thrown_ball(0.9)
    records = []
    for name in ("Reference", platform):
        engine = OpenMMEngine(system, "abm4_pece", platform=name)
        engine.integrator.step(4200)
        records.append(np.array(engine.force.getStepMaxOverlapFractions(engine.context)))
        engine.context.getState(getEnergy=True)
        assert engine.force.getStepMaxOverlapFractions(engine.context) == []
        engine.context.getState(getForces=True)
        assert len(engine.force.getStepMaxOverlapFractions(engine.context)) == 1
    assert len(records[1]) == 4200
    assert np.allclose(records[1], records[0], rtol=1e-5, atol=1e-7)
    assert records[0].max() == pytest.approx(0.9 ** 0.8 * OVERLAP_LIMIT, rel=2e-3)


def test_a_restored_state_starts_a_new_record():
    """set_state discards the record of the abandoned steps: the guard judges only the steps from
    the restored state on."""
    engine = OpenMMEngine(thrown_ball(1.03), "abm4_pece", platform="Reference")
    start = engine.get_state()
    engine.integrator.step(STEPS)                   # through the peak, not judged
    engine.set_state(start)
    assert engine.force.getStepMaxOverlapFractions(engine.context) == []
    assert engine.context.getStepCount() == 0
    engine.set_state(start)
    engine.step(5)                                  # the first 5 steps are below the limit
    assert 0.0 < engine.peak_overlap_fraction < OVERLAP_LIMIT


def test_the_limit_is_the_one_asked_for_and_checked():
    """``overlap_limit`` sets both engines' limit (run.overlap_limit); out of (0, 0.5] is refused.
    At 1.03 v_lim a limit of 0.12 lets the impact run through."""
    system = thrown_ball(1.03)
    for engine in (SerialEngine(system, overlap_limit=0.12),
                   OpenMMEngine(system, platform="Reference", overlap_limit=0.12)):
        assert engine.overlap_limit == 0.12
        engine.step(STEPS)
        assert OVERLAP_LIMIT < engine.peak_overlap_fraction < 0.12
    for bad in (0.0, 0.6, float("nan")):
        with pytest.raises(UserError, match=r"overlap_limit = .* in \(0, 0\.5\]"):
            SerialEngine(system, overlap_limit=bad)
        with pytest.raises(UserError, match=r"overlap_limit = .* in \(0, 0\.5\]"):
            OpenMMEngine(system, platform="Reference", overlap_limit=bad)


def test_the_scene_key_sets_the_limit_of_a_jobs_engines():
    """``run.overlap_limit`` (default OVERLAP_LIMIT, refused outside (0, 0.5]) is the limit of
    the engine :func:`vibro_openmm.job.make_engine` makes with it, serial and OpenMM."""
    from vibro_openmm.job import JobOptions, make_engine as job_engine
    from vibro_openmm.scene import load_scene, parse_scene
    demo = load_scene("demo")
    assert demo.data["run"]["overlap_limit"] == OVERLAP_LIMIT
    doc = tomllib.loads(demo.to_toml())
    doc["run"]["overlap_limit"] = 0.6
    with pytest.raises(UserError, match=r"run\.overlap_limit.*\(0, 0\.5\]"):
        parse_scene(doc)
    system = thrown_ball(1.03)
    for opts in (JobOptions(engine="serial"), JobOptions(platform="Reference")):
        assert job_engine(system, "abm4_pece", None, opts, 0.12).overlap_limit == 0.12
        assert job_engine(system, "abm4_pece", None, opts).overlap_limit == OVERLAP_LIMIT
