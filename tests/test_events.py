"""Contacts open when the recording starts are not impacts (vibro_openmm.events.open_at_start).

A ball that rests on the part, pressed in by three times its static overlap (as a bed settled
with softened moduli is when the full moduli come on), unloads and lifts off: an event whose
contact was open at the first sample, t_start = t_0 exactly, with a large f_max and v_n = 0. A
second ball falls from rest through a height h onto the part: an impact with the approach speed
sqrt(2 g h). Both engines (serial NumPy, OpenMM Reference through the plugin) must record the
first as carried and the second as the one impact of its segment. Units: mm, ms, g; m/s.
"""

import numpy as np
import pytest

from vibro_openmm.contact import ContactModel, PairProperties, build_pair_table, sphere_mass
from vibro_openmm.events import open_at_start
from vibro_openmm.motion import MotionLaw
from vibro_openmm.system import DEMSystem
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import SegmentStatistics

from engine_cases import RADIUS, SOFT, arc_fields

G = 9.80665e-3          # mm/ms^2
DROP = 0.05             # mm, gap under the falling ball
PRESS = 3.0             # the resting ball's overlap in static overlaps
REST_SEG, DROP_SEG = 7, 8


def resting_and_falling():
    """Two flat segments 10 mm long of one fixed body, side by side; ball 0 pressed into segment 7,
    ball 1 at rest DROP above segment 8."""
    r = RADIUS
    m = float(sphere_mass(r, SOFT.density))
    v_ref = np.sqrt(2 * G * DROP)
    table = build_pair_table([SOFT], {(0, 0): PairProperties(1.0, 0.0)},
                             ContactModel("hertz", "none"), m, r, v_ref)
    k1 = 4.0 / 3.0 * table.e_star[0, 0] * np.sqrt(r)  # a ball on a flat wall: R* = R
    static = (m * G / k1) ** (2.0 / 3.0)
    system = DEMSystem(
        positions=[[-5.0, r - PRESS * static], [5.0, r + DROP], [-5.0, 0.0], [5.0, 0.0]],
        velocities=np.zeros((4, 2)), omega=np.zeros(4), radius=[r, r, 0.0, 0.0],
        mass=[m, m, 1.0, 1.0], type=np.zeros(4, int), is_boundary=[False, False, True, True],
        body=[-1, -1, 0, 0], segment=[-1, -1, REST_SEG, DROP_SEG],
        body_frame=[[0.0, 0.0], [0.0, 0.0], [-5.0, 0.0], [5.0, 0.0]],
        normal_body=[[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 1.0]],
        **arc_fields(np.zeros(4), [0.0, 0.0, 5.0, 5.0]),
        motions=[MotionLaw()], table=table, gravity=[0.0, -G])
    return system, m, v_ref, table.contact_time[0, 0]


def _engine(kind, system, dt):
    if kind == "serial":
        from vibro_openmm.serial import SerialEngine
        return SerialEngine(system, "abm4_pece", dt=dt)
    from vibro_openmm.engine.runner import OpenMMEngine
    return OpenMMEngine(system, "abm4_pece", dt, platform="Reference")


@pytest.mark.parametrize("kind", ["serial", "reference"])
def test_contact_open_at_start_is_not_an_impact(kind):
    system, m, v_fall, t_c = resting_and_falling()
    dt = t_c / 40
    engine = _engine(kind, system, dt)
    seg = SegmentTable([REST_SEG, DROP_SEG], [0, 0], [[-5.0, 0.0], [5.0, 0.0]],
                       [[0.0, 1.0], [0.0, 1.0]], [0.0, 10.0], [2 * RADIUS, 2 * RADIUS])
    stats = SegmentStatistics(seg, m, RADIUS, t_start=0.0, recording_start=system.time)
    t_fall = np.sqrt(2 * DROP / G)
    events = []
    while engine.time < t_fall + 2 * t_c:       # the fall, one contact, not the rebound's return
        engine.run(0.5)
        events.append(engine.drain_events())
        stats.update(events[-1], t_now=engine.time)
    ev = np.concatenate(events)

    carried = open_at_start(ev, system.time)
    assert carried.sum() == 1                            # the pressed ball, and only it
    first = ev[carried][0]
    assert first["segment"] == REST_SEG and first["t_start"] == 0.0
    assert first["f_max"] > 2 * m * G                    # unloading from 3 static overlaps
    fall = ev[ev["segment"] == DROP_SEG]
    assert len(fall) == 1 and fall["t_start"][0] > 0
    # sampled after entering by at most v dt: v_n^2 = 2 g (h + delta_1), delta_1 <= v dt
    assert v_fall <= fall["v_n"][0] <= np.sqrt(2 * G * (DROP + v_fall * dt))
    assert fall["t_start"][0] == pytest.approx(t_fall, abs=2 * dt)

    tab = stats.segment_table()
    later_rest = np.count_nonzero((ev["segment"] == REST_SEG) & ~carried)  # its own bounces
    np.testing.assert_array_equal(tab["carried_contacts"], [1, 0])
    np.testing.assert_array_equal(tab["count"], [later_rest, 1])
    np.testing.assert_array_equal(tab["contacts"], [later_rest, 1])
    assert tab["mean_v_n"][1] == fall["v_n"][0]
    assert tab["max_f_max"][1] == pytest.approx(fall["f_max"][0])
    assert tab["normal_work"][0] == pytest.approx(np.sum(ev["w_n"][(ev["segment"] == REST_SEG)
                                                                   & ~carried]), abs=1e-15)
