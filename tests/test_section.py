"""Scene -> section: bodies placed, segments numbered, media placed, units converted, time step."""

import tomllib

import numpy as np
import pytest

from vibro_openmm import contact, units
from vibro_openmm.errors import UserError
from vibro_openmm.geometry import Curve
from vibro_openmm.scene import parse_scene
from vibro_openmm.section import build_section

TROUGH = """
[contact]
normal = "hertz_kuwabara_kono"
restitution = 0.75

[media]
diameter_mm = 4.0
count = 150

[[bodies]]
name = "trough"
material = "steel"
shape = {type = "u_trough", width_mm = 80.0, wall_height_mm = 90.0}
[bodies.motion]
harmonics = [{frequency_hz = 30.0, amplitude_mm = [2.0, 2.0], phase_deg = [90.0, 0.0]}]

[[bodies]]
name = "rib"
material = "aluminium_2024"
role = "part"
position_mm = [0.0, 30.0]
shape = {type = "rib_profile", flange_width_mm = 40.0, flange_thickness_mm = 6.0, cap_width_mm = 30.0, cap_thickness_mm = 5.0, web_height_mm = 20.0, web_thickness_mm = 12.0, fillet_radius_mm = 2.0, edge_radius_mm = 1.0, hole_count = 0}
[bodies.motion]
same_as = "trough"
"""


def section():
    return build_section(parse_scene(tomllib.loads(TROUGH)))


def test_section_counts_ids_and_placement():
    s = section()
    sys = s.system
    assert sys.n_media == 150
    assert [seg.body for seg in s.segments] == [0, 1]
    ids = np.concatenate([seg.segment for seg in s.segments])
    np.testing.assert_array_equal(ids, np.arange(sum(seg.count for seg in s.segments)))
    # the segment arcs in order, then the vertex arcs of convex corners and open ends, each under
    # the id of a segment of its body
    arcs = np.concatenate([seg.pseudo_particles[5] for seg in s.segments])
    np.testing.assert_array_equal(sys.segment[sys.n_media:], arcs)
    assert set(arcs) == set(ids) and sys.n_boundary == len(ids) + sum(
        len(seg.vertex_turn) for seg in s.segments)
    # the rib is placed at y = 30: its boundary points lie around there
    rib = sys.body == 1
    assert sys.positions[rib, 1].min() > 30 - 10 - 6 - 1e-9
    # every medium is clear of every other medium and of the contours (by brute force over dense
    # samples of the bodies' contours: the arcs follow them)
    med = sys.positions[:150]
    d = np.linalg.norm(med[:, None] - med[None], axis=2) + np.eye(150) * 1e9
    assert d.min() >= 4.0
    samples = np.vstack([c.sample(0.05)[1] for body in s.bodies for c in
                         (Curve(contour) for contour in body.contours)])
    assert (np.linalg.norm(med[:, None] - samples[None], axis=2).min(axis=1) - 2.0).min() >= 0


def test_arcs_turn_the_contours_once_around():
    """The segment arcs and vertex arcs of a closed contour turn its tangent by 2 pi in all (the
    turning number): sum of kappa_j s_j plus the vertex turns is +2 pi for the trough's inside
    (free side inside, concave) and -2 pi for the rib (free side outside, convex)."""
    s = section()
    for seg, sign in zip(s.segments, (1.0, -1.0)):
        for k, closed in enumerate(seg.closed):
            rows = seg.contour == k
            corners = seg.contour[seg.vertex_owner] == k
            turn = np.sum(seg.curvature[rows] * seg.length[rows]) - seg.vertex_turn[corners].sum()
            if closed:
                assert turn == pytest.approx(sign * 2 * np.pi, rel=1e-6)


def test_section_units_materials_and_time_step():
    s = section()
    sys = s.system
    assert sys.gravity[1] == pytest.approx(-units.STANDARD_GRAVITY)
    steel, al = contact.MATERIALS["steel"], contact.MATERIALS["aluminium_2024"]
    assert sys.type[sys.body == 1][0] == 1 and sys.type[0] == 0
    assert sys.table.e_star[0, 1] == pytest.approx(contact.effective_modulus(steel, al))
    # same_as: the rib moves with the trough
    v = sys.velocities[sys.n_media:]
    np.testing.assert_allclose(v[sys.body[sys.n_media:] == 1], v[sys.body[sys.n_media:] == 0][:1]
                               .repeat((sys.body == 1).sum(), 0), atol=1e-12)
    # reference speed: twice the peak speed of the circular motion, 2 * 2 mm * 2 pi * 0.03 / ms
    assert s.scene.reference_speed() == pytest.approx(2 * np.hypot(2, 2) * 2 * np.pi * 0.03)
    assert s.dt == pytest.approx(s.contact_time * contact.DEFAULT_DT_FRACTION)
    m = contact.sphere_mass(2.0, steel.density)
    tc = contact.hertz_contact_time(m / 2, 1.0, contact.effective_modulus(steel, steel),
                                    s.scene.reference_speed())
    assert s.contact_time <= tc * (1 + 1e-12)


def test_unknown_shape_parameter_is_named():
    doc = tomllib.loads(TROUGH)
    doc["bodies"][0]["shape"]["widht_mm"] = 3.0
    with pytest.raises(UserError, match="widht_mm.*did you mean 'width_mm'"):
        build_section(parse_scene(doc))
