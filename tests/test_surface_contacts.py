"""A contact is one medium touching one body surface, whatever the segments it touches.

docs/model.md section 7: however many pseudo-particles of one body a medium touches at once or in
turn, its contact with that body is one event from first touch to separation; f_max is the
largest magnitude of the summed normal force vector over the pseudo-particles in contact.
Checked on every engine (serial NumPy, OpenMM Reference, CPU and, where the plugin's kernel is
built, OpenCL and CUDA) against geometry and statics computed here:

* a ball that lands softly on the top of a round part (a convex arc of 20 segments) rolls down
  its side over one segment after another and leaves it at the analytic lift-off angle of a
  rolling ball: one contact;
* a ball resting on the joint of two flat segments, and one resting on a single flat segment:
  each one contact whose peak force is the ball's weight m g (1e-6).

Units: mm, ms, g; N; m/s.
"""

import numpy as np
import pytest
from scipy.optimize import brentq

from vibro_openmm.contact import ContactModel, PairProperties, build_pair_table, sphere_mass
from vibro_openmm.geometry.segments import flat_radius, sphere_radius
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.system import DEMSystem

from engine_cases import RADIUS, SOFT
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


def _system(ball, velocity, omega, points, normals, radii, table, motion=None):
    """One ball and the pseudo-particles (P_j, n_j, R_j) of body 0, segments 0..M-1."""
    m_count = len(points)
    mass = float(sphere_mass(RADIUS, SOFT.density))
    return DEMSystem(
        positions=np.vstack([ball, points]), velocities=np.vstack([velocity, np.zeros((m_count, 2))]),
        omega=np.r_[omega, np.zeros(m_count)], radius=np.r_[RADIUS, radii],
        mass=np.r_[mass, np.ones(m_count)], type=np.zeros(m_count + 1, int),
        is_boundary=np.r_[False, np.ones(m_count, bool)], body=np.r_[-1, np.zeros(m_count, int)],
        segment=np.r_[-1, np.arange(m_count)], body_frame=np.vstack([[0.0, 0.0], points]),
        normal_body=np.vstack([[0.0, 0.0], normals]), motions=[motion or MotionLaw()],
        table=table, gravity=[0.0, -G])


def _table(model, friction, radius_b):
    mass = float(sphere_mass(RADIUS, SOFT.density))
    return build_pair_table([SOFT], {(0, 0): PairProperties(0.5, friction)}, model, mass,
                            RADIUS * radius_b / (RADIUS + radius_b), 0.3)


ARC = 20.0              # mm, radius of the round part
SEGMENTS = 20
SPAN = np.radians(70.0)  # the arc covers polar angles 0 (top) .. 70 degrees down the right side
V0 = 0.1                # m/s, the ball's speed along the top


def round_part():
    """Pseudo-particles of a convex arc: midpoints, outward normals, radii as the geometry module
    sizes them for a curvature of -1/ARC and a bump of 0.02% of R, below the ball's static
    overlap (0.05% of R), so that the ball rolls without hopping from sphere to sphere; the
    spheres (19.4 mm) nearly share the arc's centre, and the ball touches two or three at once."""
    length = ARC * SPAN / SEGMENTS
    theta = (np.arange(SEGMENTS) + 0.5) * SPAN / SEGMENTS
    normals = np.column_stack([np.sin(theta), np.cos(theta)])
    rb = float(sphere_radius(length, RADIUS, -1.0 / ARC, cap=100 * RADIUS, bump_fraction=2e-4))
    return ARC * normals, normals, np.full(SEGMENTS, rb), theta


@pytest.mark.parametrize("kind", ENGINES)
def test_ball_rolling_over_a_round_part_is_one_contact(kind):
    points, normals, radii, theta = round_part()
    # the ball touches the first segment's sphere (gap 0) above its midpoint, rolling at V0
    c0 = points[0] - radii[0] * normals[0]
    ball = c0 + (RADIUS + radii[0]) * normals[0]
    tangent = np.array([normals[0, 1], -normals[0, 0]])
    table = _table(ContactModel("hertz_tsuji", "coulomb"), 0.6, radii[0])
    system = _system(ball, V0 * tangent, -V0 / RADIUS, points, normals, radii, table)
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
    # arc's radius plus its own (in contact, to the bumps), and the segments it passed over.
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


def _resting_force(kind, points):
    """f_max of a ball resting on flat-floor spheres at ``points`` (x on y = 0), released at its
    static equilibrium while the floor starts to fall at 2 g: the contact opens at the first
    sample with the equilibrium force and closes as the floor falls away."""
    m = float(sphere_mass(RADIUS, SOFT.density))
    rb = float(flat_radius(JOINT, RADIUS))
    table = _table(ContactModel("hertz", "none"), 0.0, rb)
    k1 = 4.0 / 3.0 * float(table.e_star[0, 0]) * np.sqrt(RADIUS * rb / (RADIUS + rb))
    centres = np.column_stack([points, np.full(len(points), -rb)])

    def vertical(y):       # summed vertical contact force minus the weight, N
        d = np.hypot(centres[:, 0], y - centres[:, 1])
        delta = np.maximum(RADIUS + rb - d, 0.0)
        return np.sum(k1 * delta ** 1.5 * (y - centres[:, 1]) / d) - m * G
    y0 = brentq(vertical, RADIUS - 0.05, RADIUS + 0.01, xtol=1e-15, rtol=1e-15)
    frequency = 0.01     # 1/ms: the floor y = a cos(w t) - a falls at a w^2 = 2 g from t = 0
    amplitude = 2 * G / (2 * np.pi * frequency) ** 2
    motion = MotionLaw(translation=(Harmonic(frequency, (0.0, amplitude), (0.0, np.pi / 2)),))
    n = len(points)
    system = _system([0.0, y0], [0.0, 0.0], 0.0, np.column_stack([points, np.zeros(n)]),
                     np.tile([0.0, 1.0], (n, 1)), np.full(n, rb), table, motion)
    engine = _engine(kind, system, float(table.contact_time[0, 0]) / 50)
    engine.run(10.0)
    ev = engine.drain_events()
    return ev, m * G


@pytest.mark.parametrize("kind", ENGINES)
def test_ball_resting_on_a_joint_is_one_contact_with_the_flat_wall_force(kind):
    joint, weight = _resting_force(kind, np.array([-0.5 * JOINT, 0.5 * JOINT]))
    flat, _ = _resting_force(kind, np.array([0.0]))
    assert len(joint) == 1 and len(flat) == 1
    assert joint["segment"][0] == 0              # equal forces: the first of the two segments
    assert joint["f_max"][0] == pytest.approx(weight, rel=1e-6)
    assert joint["f_max"][0] == pytest.approx(flat["f_max"][0], rel=1e-6)
    assert joint["t_start"][0] == 0.0 and joint["duration"][0] < 10.0
