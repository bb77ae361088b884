"""A contact is one medium touching one body surface, whatever the segments it touches.

docs/model.md section 7: however many pseudo-particles of one body a medium touches at once or in
turn, its contact with that body is one event from first touch to separation; f_max is the
largest magnitude of the summed normal force vector over the pseudo-particles in contact.
Checked on every engine (serial NumPy, OpenMM Reference, CPU and, where the plugin's kernel is
built, OpenCL and CUDA) against geometry and statics computed here:

* a ball that lands softly on the top of a round part (a convex wall of 20 arcs of one circle)
  rolls down its side over one arc after another and leaves it at the analytic lift-off angle of a
  rolling ball: one contact;
* a ball resting on the joint of two flat arcs, just beside it, and on a single flat arc: each one
  contact whose peak force is the ball's weight m g (1e-6), the same on the joint as on the single
  arc (1e-9): a ball on a joint touches one arc (docs/model.md 2a).

Units: mm, ms, g; N; m/s.
"""

import numpy as np
import pytest

from vibro_openmm.contact import ContactModel, PairProperties, build_pair_table, sphere_mass
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.system import DEMSystem

from engine_cases import RADIUS, SOFT, arc_fields
from test_engine import platform_marks

G = 9.80665e-3          # mm/ms^2
ENGINES = [pytest.param(name, marks=platform_marks(name))
           for name in ("serial", "Reference", "CPU", "OpenCL", "CUDA")]


def _engine(kind, system, dt):
    if kind == "serial":
        from vibro_openmm.serial import SerialEngine
        return SerialEngine(system, "abm4_pece", dt=dt)
    from vibro_openmm.engine.runner import OpenMMEngine
    return OpenMMEngine(system, "abm4_pece", dt, platform=kind,
                        precision="double" if kind in ("OpenCL", "CUDA") else None)


def _system(ball, velocity, omega, points, normals, curvature, half_length, table, motion=None):
    """One ball and the arcs (P_j, n_j, kappa_j in 1/mm, a_j in mm) of body 0, segments 0..M-1."""
    m_count = len(points)
    mass = float(sphere_mass(RADIUS, SOFT.density))
    return DEMSystem(
        positions=np.vstack([ball, points]), velocities=np.vstack([velocity, np.zeros((m_count, 2))]),
        omega=np.r_[omega, np.zeros(m_count)], radius=np.r_[RADIUS, np.zeros(m_count)],
        mass=np.r_[mass, np.ones(m_count)], type=np.zeros(m_count + 1, int),
        is_boundary=np.r_[False, np.ones(m_count, bool)], body=np.r_[-1, np.zeros(m_count, int)],
        segment=np.r_[-1, np.arange(m_count)], body_frame=np.vstack([[0.0, 0.0], points]),
        normal_body=np.vstack([[0.0, 0.0], normals]),
        **arc_fields(np.r_[0.0, curvature], np.r_[0.0, half_length]), motions=[motion or MotionLaw()],
        table=table,
        gravity=[0.0, -G])


def _table(model, friction, r_star):
    """The soft material's pair table calibrated for the ball (m) on a wall of Hertz radius r_star
    (mm)."""
    mass = float(sphere_mass(RADIUS, SOFT.density))
    return build_pair_table([SOFT], {(0, 0): PairProperties(0.5, friction)}, model, mass, r_star,
                            0.3)


ARC = 20.0              # mm, radius of the round part
SEGMENTS = 20
SPAN = np.radians(70.0)  # the arc covers polar angles 0 (top) .. 70 degrees down the right side
V0 = 0.1                # m/s, the ball's speed along the top


def round_part():
    """Arcs of a convex circle of radius ARC about the origin, polar angles 0..SPAN cut into
    SEGMENTS: midpoints (mm), outward normals, curvature -1/ARC (1/mm), half-lengths (mm) and
    the midpoints' polar angles (rad)."""
    theta = (np.arange(SEGMENTS) + 0.5) * SPAN / SEGMENTS
    normals = np.column_stack([np.sin(theta), np.cos(theta)])
    return (ARC * normals, normals, np.full(SEGMENTS, -1.0 / ARC),
            np.full(SEGMENTS, 0.5 * ARC * SPAN / SEGMENTS), theta)


@pytest.mark.parametrize("kind", ENGINES)
def test_ball_rolling_over_a_round_part_is_one_contact(kind):
    points, normals, curvature, half, theta = round_part()
    # the ball touches the first arc (gap 0) above its midpoint, rolling at V0
    ball = points[0] + RADIUS * normals[0]
    tangent = np.array([normals[0, 1], -normals[0, 0]])
    # Hertz radius of a ball on a cylinder of radius ARC
    table = _table(ContactModel("hertz_tsuji", "coulomb"), 0.6, RADIUS * ARC / (RADIUS + ARC))
    system = _system(ball, V0 * tangent, -V0 / RADIUS, points, normals, curvature, half, table)
    dt = float(table.contact_time[0, 0]) / 50
    engine = _engine(kind, system, dt)
    events, path = [], []
    while engine.time < 120.0 and not (events and len(events[-1])):   # until the ball leaves
        engine.run(1.0)
        events.append(engine.drain_events())
        path.append(np.asarray(engine.positions)[0].copy())
    ev = np.concatenate(events)
    path = np.array(path)

    # Independent geometry: the ball's polar angle about the arc's centre while it stays at the
    # arc's radius plus its own (in contact, to its static overlap), and the arcs it passed over.
    polar = np.arctan2(path[:, 0], path[:, 1])
    on_arc = np.abs(np.hypot(path[:, 0], path[:, 1]) - (ARC + RADIUS)) < 0.02 * RADIUS
    passed = np.count_nonzero(theta < polar[on_arc].max() - 0.5 * SPAN / SEGMENTS)
    # a ball rolling without slip leaves a cylinder where cos(phi) = (10 + 7 V0^2 / (g (ARC + R))) / 17
    lift_off = np.arccos((10 + 7 * V0 ** 2 / (G * (ARC + RADIUS))) / 17)
    assert abs(polar[on_arc].max() - lift_off) < np.radians(2.0)
    assert passed >= 13                          # the contact ran over 13 segments or more
    assert len(ev) == 1                          # and is one event
    assert ev["segment"][0] == 0 and ev["body"][0] == 0 and ev["particle"][0] == 0
    assert ev["v_n"][0] < 0.01                   # a soft landing, not an impact
    assert ev["duration"][0] > 20.0


JOINT = 2 * RADIUS      # mm, segment length of the flat floor


def _resting_force(kind, points, x=0.0):
    """f_max of a ball resting at x (mm) on flat floor arcs of length JOINT centred at ``points``
    (x on y = 0), released at its static Hertz equilibrium on a flat wall (k1 delta^(3/2) = m g,
    k1 = 4/3 E* sqrt(R)) while the floor starts to fall at 2 g: the contact opens at the first
    sample with the equilibrium force and closes as the floor falls away."""
    m = float(sphere_mass(RADIUS, SOFT.density))
    table = _table(ContactModel("hertz", "none"), 0.0, RADIUS)
    k1 = 4.0 / 3.0 * float(table.e_star[0, 0]) * np.sqrt(RADIUS)
    y0 = RADIUS - (m * G / k1) ** (2.0 / 3.0)
    frequency = 0.01     # 1/ms: the floor y = a cos(w t) - a falls at a w^2 = 2 g from t = 0
    amplitude = 2 * G / (2 * np.pi * frequency) ** 2
    motion = MotionLaw(translation=(Harmonic(frequency, (0.0, amplitude), (0.0, np.pi / 2)),))
    n = len(points)
    system = _system([x, y0], [0.0, 0.0], 0.0, np.column_stack([points, np.zeros(n)]),
                     np.tile([0.0, 1.0], (n, 1)), np.zeros(n), np.full(n, 0.5 * JOINT), table,
                     motion)
    engine = _engine(kind, system, float(table.contact_time[0, 0]) / 50)
    engine.run(10.0)
    ev = engine.drain_events()
    return ev, m * G


@pytest.mark.parametrize("kind", ENGINES)
def test_ball_resting_on_a_joint_is_one_contact_with_the_flat_wall_force(kind):
    floor = np.array([-0.5 * JOINT, 0.5 * JOINT])
    joint, weight = _resting_force(kind, floor)
    beside, _ = _resting_force(kind, floor, 1e-3)
    flat, _ = _resting_force(kind, np.array([0.0]))
    assert len(joint) == 1 and len(beside) == 1 and len(flat) == 1
    # an arc owns sigma in [-a, a) along tau = (-1, 0): the joint x = 0 is sigma = -a of segment 0
    assert joint["segment"][0] == 0 and beside["segment"][0] == 1
    assert joint["f_max"][0] == pytest.approx(weight, rel=1e-6)
    assert joint["f_max"][0] == pytest.approx(flat["f_max"][0], rel=1e-9)
    assert beside["f_max"][0] == pytest.approx(flat["f_max"][0], rel=1e-9)
    assert joint["t_start"][0] == 0.0 and joint["duration"][0] < 10.0
