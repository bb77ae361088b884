"""The plugin force's overlap record (DEMContactForce.getStepMaxOverlapFractions) holds the
largest overlap of every force evaluation of each step: the record of n steps taken at once is the
record of the steps taken one by one, a step's element is its deepest evaluation, and the record
grows past its first capacity on the GPU kernels.

The case: a soft ball thrown head-on at a flat wall (a pseudo-particle of R_b = 1e4 R), whose
elastic Hertz overlap peaks at (15 m v^2 / (16 E* sqrt(R*)))^(2/5); at the speed v_lim that peak is
OVERLAP_LIMIT R. Units: mm, ms, g; m/s.
"""

import math

import numpy as np
import pytest

from engine_cases import FRICTION_MODEL, SOFT, vibrating_box
from test_engine import platform_marks
from vibro_openmm.contact import ContactModel
from vibro_openmm.engine import OpenMMEngine
from vibro_openmm.engine.runner import OVERLAP_LIMIT
from vibro_openmm.validation import make_system

RADIUS = 1.5
FLOOR = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]], "radius": 1e4 * RADIUS}


def limit_speed():
    """v_lim, m/s: the head-on speed whose elastic Hertz overlap on the floor is OVERLAP_LIMIT R."""
    m = 4.0 / 3.0 * math.pi * RADIUS ** 3 * SOFT.density
    r_star = RADIUS * FLOOR["radius"] / (RADIUS + FLOOR["radius"])
    e_star = 1.0 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus * 2)
    return math.sqrt((OVERLAP_LIMIT * RADIUS) ** 2.5 * 16.0 * e_star * math.sqrt(r_star)
                     / (15.0 * m))


def thrown_ball(factor):
    """The soft ball touching the floor, moving into it at ``factor`` v_lim."""
    return make_system([[0.0, RADIUS]], [[0.0, -factor * limit_speed()]], RADIUS, walls=FLOOR,
                       material=SOFT, model=ContactModel("hertz", "none"))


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
