"""Geometry: built-in shapes against analytic perimeters and areas, splines and segments, normals,
the boundary pseudo-particles' arcs against the geometry of circles and against the contour they
stand for, STL sections against analytic contours, refusal of bad geometry."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from vibro_openmm.errors import UserError
from vibro_openmm.geometry import Body, Contour, Curve, check_layout, cut, read_contours
from vibro_openmm.geometry import segment_body, segment_bodies, shapes
from vibro_openmm.geometry.arcs import (VERTEX_RADIUS_FRACTION, arc_contact, arc_geometry,
                                        arc_lines, arc_radius, arc_reach)
from vibro_openmm.geometry.segments import ARC_DEVIATION, MIN_SEGMENT_FRACTION
from vibro_openmm.geometry.stl import section_mesh, section_stl

REL = 2e-5  # arcs are polylines with chords within 1e-3 mm of the arc


def _rib_analytic(wf, tf, wc, tc, hw, tw, rf, re, n, d):
    k = 4.0 - np.pi
    area = wf * tf + wc * tc + tw * hw + k * rf ** 2 - 2 * k * re ** 2 - n * np.pi * d ** 2 / 4
    perimeter = 2 * (wf + wc + tf + tc + hw - tw) - k * (2 * rf + 4 * re) + n * np.pi * d
    return area, perimeter


@pytest.mark.parametrize("params", [
    {},
    dict(flange_width=120, flange_thickness=12, cap_width=90, cap_thickness=10, web_height=80,
         web_thickness=30, fillet_radius=6, edge_radius=1.5, hole_count=1, hole_diameter=20),
    dict(hole_count=0, edge_radius=0.0),
])
def test_rib_profile_area_and_perimeter(params):
    p = dict(flange_width=200, flange_thickness=30, cap_width=160, cap_thickness=26,
             web_height=150, web_thickness=76, fillet_radius=10, edge_radius=3, hole_count=2,
             hole_diameter=36)
    p.update(params)
    body = Body(shapes.rib_profile(**p), "rib")
    area, perimeter = _rib_analytic(*(p[k] for k in (
        "flange_width", "flange_thickness", "cap_width", "cap_thickness", "web_height",
        "web_thickness", "fillet_radius", "edge_radius", "hole_count", "hole_diameter")))
    assert not body.encloses
    assert body.area == pytest.approx(area, rel=REL)
    assert body.length == pytest.approx(perimeter, rel=REL)
    # bounding box: flange width by total height
    lo, hi = body.bounds
    assert hi[0] - lo[0] == pytest.approx(max(p["flange_width"], p["cap_width"]))
    assert hi[1] - lo[1] == pytest.approx(p["flange_thickness"] + p["web_height"] + p["cap_thickness"])


def test_containers_area_and_perimeter():
    w, h = 300.0, 400.0
    (c,) = shapes.u_trough(w, h)
    assert not c.closed and c.signed_area > 0
    assert c.length == pytest.approx(np.pi * w / 2 + 2 * h, rel=REL)
    assert c.signed_area == pytest.approx(np.pi * w ** 2 / 8 + w * h, rel=REL)
    r = 12.0
    (c,) = shapes.rect_box(200, 100, r, open_top=True)
    assert c.length == pytest.approx(200 + 2 * 100 - (4 - np.pi) * r, rel=REL)
    assert c.signed_area == pytest.approx(200 * 100 - (2 - np.pi / 2) * r ** 2, rel=REL)
    (c,) = shapes.rect_box(200, 100, r, open_top=False)
    assert c.closed
    assert c.length == pytest.approx(2 * 300 - 2 * (4 - np.pi) * r, rel=REL)
    assert c.signed_area == pytest.approx(200 * 100 - (4 - np.pi) * r ** 2, rel=REL)
    (c,) = shapes.round_bowl(160.0)
    assert c.length == pytest.approx(2 * np.pi * 160, rel=REL)
    assert c.signed_area == pytest.approx(np.pi * 160 ** 2, rel=REL)
    a = 1.0
    (c,) = shapes.round_bowl(160.0, a)
    theta = 2 * np.pi - a
    assert c.length == pytest.approx(160 * theta, rel=REL)
    assert c.signed_area == pytest.approx(160 ** 2 * (theta - np.sin(theta)) / 2, rel=REL)


def test_orientation_free_side_left():
    square = [(0, 0), (10, 0), (10, 10), (0, 10)]
    part = Contour(square, True, "outside")
    hole = Contour(square, True, "inside")
    assert part.signed_area == pytest.approx(-100) and hole.signed_area == pytest.approx(100)
    assert Contour(square[::-1], True, "outside").signed_area == pytest.approx(-100)
    wall = Contour([(0, 0), (10, 0)], False, "right")
    np.testing.assert_allclose(wall.edge_normals, [[0, -1]])


@pytest.mark.parametrize("kind", ["linear", "quadratic", "cubic"])
def test_closed_curve_is_closed_and_cut_lengths(kind):
    (c,) = shapes.round_bowl(50.0, tolerance=1e-4)
    c = Contour(c.points[::7], True, "inside") if kind != "linear" else c
    curve = Curve(c, kind)
    assert curve.length == pytest.approx(2 * np.pi * 50, rel=1e-4)
    np.testing.assert_allclose(curve.point([0.0]), curve.point([curve.length]), atol=1e-9)
    s = 3.0
    segs = cut(curve, s)
    n = len(segs.length)
    assert n == round(curve.length / s)
    assert np.all(np.abs(segs.length - s) <= 0.5 * s / n + 1e-12)
    assert segs.length.sum() == pytest.approx(curve.length)
    assert segs.end[-1] == pytest.approx(curve.length) and segs.start[0] == 0.0
    # the chords of equal arcs of a circle: 2 r sin(len / 2r)
    pts = curve.point(segs.start)
    chords = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    np.testing.assert_allclose(chords, 2 * 50 * np.sin(segs.length / 100), rtol=2e-4)
    # midpoints on the circle, normals toward its centre (the free side, inside)
    np.testing.assert_allclose(np.linalg.norm(segs.midpoint, axis=1), 50, rtol=2e-4)
    np.testing.assert_allclose(segs.normal, -segs.midpoint / 50, atol=2e-3)


def _default_scene():
    trough = Body(shapes.u_trough(), "trough")
    rib = Body([c.transformed((0.0, -5.0)) for c in shapes.rib_profile()], "rib")
    return trough, rib


@pytest.fixture(scope="module")
def scene_segments():
    bodies = _default_scene()
    return bodies, segment_bodies(bodies, 1.5)


def test_default_scene_counts(scene_segments):
    (trough, rib), segs = scene_segments
    check_layout([trough, rib])
    total = sum(s.count for s in segs)
    ids = np.concatenate([s.segment for s in segs])
    np.testing.assert_array_equal(ids, np.arange(total))
    for s, body in zip(segs, (trough, rib)):
        for k, contour in enumerate(body.contours):
            rows = s.contour == k
            assert s.length[rows].sum() == pytest.approx(contour.length, rel=1e-9)
            # no sharp corners: n equal segments of about one diameter (3 mm), halved where the
            # curvature changes (fillets' ends) down to MIN_SEGMENT_FRACTION R
            n = round(contour.length / 3.0)
            assert rows.sum() >= n
            assert s.length[rows].max() <= contour.length / n * (1 + 1e-9)
            assert s.length[rows].min() >= MIN_SEGMENT_FRACTION * 1.5 * (1 - 1e-9)
    assert total <= 2 * sum(round(c.length / 3.0) for b in (trough, rib) for c in b.contours)


def test_normals_point_to_free_side(scene_segments):
    bodies, segs = scene_segments
    for body, s in zip(bodies, segs):
        np.testing.assert_allclose(np.linalg.norm(s.normal, axis=1), 1.0)
        eps = 0.01
        assert body.free_contains(s.midpoint + eps * s.normal).all()
        assert not body.free_contains(s.midpoint - eps * s.normal).any()


def circle_frame(point, normal, curvature, sigma, gap):
    """Points at a given gap from the circles (or lines) of arcs, built from the circles' centres:
    the reference geometry of the arcs (docs/model.md 2a).

    The circle of arc j touches its line at P_j, with centre C_j = P_j + n_j / kappa_j (on the
    free side where kappa_j > 0); its point at arc length sigma from P_j along tau_j = z x n_j is
    F = C_j + rho_j e, with rho_j = 1 / |kappa_j| and e the direction from C_j to P_j turned by
    -sigma kappa_j; the unit normal there toward the free side is N = -sign(kappa_j) e (n_j and
    P_j + sigma tau_j on a line).

    Parameters
    ----------
    point, normal : ndarray (K, 2)
        P_j (mm) and the unit normal n_j, into the free space.
    curvature : ndarray (K,)
        kappa_j, 1/mm (> 0 concave seen from the free side).
    sigma : ndarray (K,)
        Arc length of the foot point from P_j along tau_j, mm.
    gap : ndarray (K,)
        Distance of the returned point from the foot point along N, mm.

    Returns
    -------
    x : ndarray (K, 2)
        F + gap N, mm.
    contact_normal : ndarray (K, 2)
        N.
    """
    tau = np.column_stack([-normal[:, 1], normal[:, 0]])
    flat = curvature == 0.0
    k = np.where(flat, 1.0, curvature)
    turn = -sigma * k
    start = -np.sign(k)[:, None] * normal                       # from C_j toward P_j
    e = (np.cos(turn)[:, None] * start
         + np.sin(turn)[:, None] * np.column_stack([-start[:, 1], start[:, 0]]))
    foot = point + normal / k[:, None] + e / np.abs(k)[:, None]
    contact_normal = -np.sign(k)[:, None] * e
    foot = np.where(flat[:, None], point + sigma[:, None] * tau, foot)
    contact_normal = np.where(flat[:, None], normal, contact_normal)
    return foot + gap[:, None] * contact_normal, contact_normal


def random_arcs(rng, count, radius):
    """Random arcs around the origin: a quarter each flat, convex (radius of curvature 0.5 to 200
    mm), concave (3 to 200 mm) and sharp convex corners (vertex arcs of 1e-6 R); point (mm), unit
    normal, curvature (1/mm) and half-length (mm)."""
    kind = rng.integers(0, 4, count)
    angle = rng.uniform(0.0, 2.0 * np.pi, count)
    normal = np.column_stack([np.cos(angle), np.sin(angle)])
    point = rng.uniform(-5.0, 5.0, (count, 2))
    rho = np.where(kind == 1, rng.uniform(0.5, 200.0, count), rng.uniform(3.0, 200.0, count))
    rho = np.where(kind == 3, VERTEX_RADIUS_FRACTION * radius, rho)
    curvature = np.choose(kind, [np.zeros(count), -1.0 / rho, 1.0 / rho, -1.0 / rho])
    half = np.where(kind == 3, 0.5 * rng.uniform(0.4, np.pi, count) * rho,
                    rng.uniform(0.1, 2.0, count))
    return point, normal, curvature, np.minimum(half, 0.45 * np.pi * rho)


def test_arc_geometry_against_circles():
    """Gap, ownership and contact normal of points placed at a known gap from a known foot point
    of each arc's circle (:func:`circle_frame`), feet inside and outside the arcs."""
    R = 1.5
    rng = np.random.default_rng(5)
    point, normal, curvature, half = random_arcs(rng, 4000, R)
    rho = np.where(curvature == 0.0, np.inf, 1.0 / np.abs(np.where(curvature == 0, 1, curvature)))
    sigma = rng.uniform(-2.0, 2.0, len(half)) * half
    sigma = np.clip(sigma, -0.9 * np.pi * rho, 0.9 * np.pi * rho)
    gap = rng.uniform(-0.5, 1.2, len(half)) * R
    gap = np.where(curvature > 0.0, np.minimum(gap, 0.9 * rho), gap)   # this side of the centre
    gap = np.where(curvature < 0.0, np.maximum(gap, -0.9 * rho), gap)
    # off a corner's arc only: inside its circle of 1e-6 R the coordinates (5 mm) resolve no normal
    gap = np.where(rho < 1e-3, np.abs(gap) + 0.01 * R, gap)
    x, cn = circle_frame(point, normal, curvature, sigma, gap)
    u = x - point
    start, end = arc_lines(curvature, half)  # arcs of their own circles
    g, owned, cnx, cny = arc_geometry(u[:, 0], u[:, 1], normal[:, 0], normal[:, 1], curvature,
                                      start, end)
    np.testing.assert_allclose(g, gap, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.column_stack([cnx, cny]), cn, rtol=0, atol=1e-9)
    clear = np.minimum(np.abs(sigma - half), np.abs(sigma + half)) > 1e-9
    np.testing.assert_array_equal(owned[clear], ((sigma >= -half) & (sigma < half))[clear])
    assert owned.sum() > 1000 and (~owned).sum() > 1000
    touch, delta, _, _ = arc_contact(u[:, 0], u[:, 1], normal[:, 0], normal[:, 1], curvature,
                                     start, end,
                                     R)
    np.testing.assert_array_equal(touch[clear], (owned & (gap > 0) & (gap < R))[clear])
    np.testing.assert_allclose(delta, R - gap, rtol=0, atol=1e-9)


def test_hertz_radius_of_arcs():
    """R* = R on a flat wall, R rho / (R + rho) on a cylinder of radius rho, R rho / (rho - R)
    inside a hole of radius rho >= 2 R; a convex edge sharper than the ball counts as a ball of
    the same size (R / 2), a concave one tighter than 2 R as the hole of radius 2 R (2 R)."""
    R = 1.5
    assert arc_radius(R, 0.0) == R
    for rho in (0.5 * R, R, 10.0, 1e4):
        assert arc_radius(R, -1.0 / rho) == pytest.approx(R * max(rho, R) / (R + max(rho, R)),
                                                          rel=1e-14)
    for rho in (2 * R, 18.0, 160.0):
        assert arc_radius(R, 1.0 / rho) == pytest.approx(R * rho / (rho - R), rel=1e-14)
    assert arc_radius(R, -1.0 / (VERTEX_RADIUS_FRACTION * R)) == pytest.approx(R / 2, rel=1e-14)
    assert arc_radius(R, 1.0 / R) == pytest.approx(2 * R, rel=1e-14)


def test_reach_bounds_every_touching_ball():
    """Every ball of radius R that touches an arc (foot point on the arc, gap in (0, R)) has its
    centre within R + reach of P_j."""
    R = 1.5
    point, normal, curvature, half = random_arcs(np.random.default_rng(6), 200, R)
    s, g = np.meshgrid(np.linspace(-1.0, 1.0, 41), np.linspace(0.0, 1.0, 21))
    for j in range(len(half)):
        k = np.full(s.size, curvature[j])
        x, _ = circle_frame(np.tile(point[j], (s.size, 1)), np.tile(normal[j], (s.size, 1)), k,
                            half[j] * s.ravel(), R * g.ravel())
        far = np.linalg.norm(x - point[j], axis=1).max() - R
        assert far <= arc_reach(*arc_lines(curvature[j], half[j]), curvature[j], R) * (1 + 1e-12) \
            + 1e-12, j


def distance_to_contours(points, body):
    """Brute-force distance (mm) from points (Q, 2) to the polylines of a body's contours."""
    out = np.full(len(points), np.inf)
    for contour in body.contours:
        a, b = contour.edges
        ab = b - a
        for k in range(0, len(points), 500):
            p = points[k:k + 500, None, :]
            t = np.clip(np.einsum("pek,ek->pe", p - a, ab) / np.einsum("ek,ek->e", ab, ab), 0, 1)
            d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2).min(axis=1)
            out[k:k + 500] = np.minimum(out[k:k + 500], d)
    return out


def test_segment_arcs_follow_the_contour(scene_segments):
    """P_j lies on the contour; each arc, tangent to the contour at P_j, stays within
    ARC_DEVIATION R of it (brute-force distance of 21 points of each arc to the polylines; the
    segmentation checks the deviation at DEVIATION_SAMPLES contour points, between which it may
    exceed the tolerance slightly)."""
    bodies, segs = scene_segments
    R = 1.5
    sigma = np.linspace(-1.0, 1.0, 21)
    for body, s in zip(bodies, segs):
        assert distance_to_contours(s.midpoint, body).max() < 1e-9
        x, _ = circle_frame(np.repeat(s.midpoint, 21, axis=0), np.repeat(s.normal, 21, axis=0),
                            np.repeat(s.curvature, 21), np.outer(0.5 * s.length, sigma).ravel(),
                            np.zeros(21 * s.count))
        d = distance_to_contours(x, body)
        assert d.max() < 1.1 * ARC_DEVIATION * R, (body.name, d.max())


def scene_arcs(segs):
    """Every pseudo-particle of the bodies' segments as rows: point (mm), normal, curvature (1/mm),
    joint lines (start, end), body index and row within the body."""
    parts = [s.pseudo_particles for s in segs]
    body = np.concatenate([np.full(len(p[2]), b) for b, p in enumerate(parts)])
    row = np.concatenate([np.arange(len(p[2])) for p in parts])
    return (*(np.concatenate(x) for x in list(zip(*parts))[:5]), body, row)


def touching(x, radius, arcs):
    """Pairs (ball, arc row of ``arcs``) that touch, with the overlap (mm), by brute force over the
    arcs whose P_j lies within 2 R + the farthest joint of the ball (a touching ball is within R of
    its foot point, the foot near the arc between its joints)."""
    point, normal, curvature, start, end = arcs[:5]
    b = np.maximum(np.hypot(start[:, 0], start[:, 1]), np.hypot(end[:, 0], end[:, 1]))
    near = cKDTree(point).query_ball_point(x, 2.0 * radius + b.max())
    ball = np.repeat(np.arange(len(x)), [len(n) for n in near])
    arc = np.concatenate([np.asarray(n, int) for n in near])
    u = x[ball] - point[arc]
    touch, delta, _, _ = arc_contact(u[:, 0], u[:, 1], normal[arc, 0], normal[arc, 1],
                                     curvature[arc], start[arc], end[arc], radius)
    return ball[touch], arc[touch], delta[touch]


def test_single_contact_at_every_segment_point(scene_segments):
    """A ball pressed into any P_j along n_j by 1 % R touches arc j and no other arc of its body,
    overlap 1 % R."""
    _, segs = scene_segments
    R = 1.5
    for s in segs:
        arcs = scene_arcs([s])
        ball, arc, delta = touching(s.midpoint + (R - 0.01 * R) * s.normal, R, arcs)
        np.testing.assert_array_equal(np.bincount(ball, minlength=s.count), 1)
        np.testing.assert_array_equal(arc, ball)
        np.testing.assert_allclose(delta, 0.01 * R, rtol=1e-9)


def test_every_contour_point_touches_one_arc(scene_segments):
    """A ball pressed 5 % R into the contour anywhere (every 0.02 mm along it, along the contour's
    normal) touches exactly one arc of its body: the arcs' ownership covers the contour without gaps
    or doubles, so a ball on a joint makes one contact."""
    bodies, segs = scene_segments
    R = 1.5
    for body, s in zip(bodies, segs):
        arcs = scene_arcs([s])
        for c, contour in enumerate(body.contours):
            curve = Curve(contour, "linear")
            at = np.arange(0.01, curve.length, 0.02)
            x = curve.point(at) + (R - 0.05 * R) * curve.normal(at)
            ball, _, _ = touching(x, R, arcs)
            count = np.bincount(ball, minlength=len(x))
            assert np.all(count == 1), (body.name, c, "no arc over %.2f mm, two over %.2f mm" % (
                0.02 * np.sum(count == 0), 0.02 * np.sum(count == 2)), curve.point(at[count != 1]))


def test_curvature_of_circles_and_lines():
    """Arcs of a round part (free outside, convex: kappa = -1/rho), a round bowl (free inside,
    concave: +1/rho) and the straight sides of a box (exactly 0 for any segment length). The
    circles are regular polygons of n vertices: a segment turns by a whole number of their turns
    2 pi / n, so its curvature is 1/rho to within 2 pi / (n s); the turns add up to 2 pi."""
    R = 1.5
    a = np.linspace(0.0, 2.0 * np.pi, 2000, endpoint=False)
    part = Contour(20.0 * np.column_stack([np.cos(a), np.sin(a)]), True, "outside")
    seg = segment_body(Body([part]), R)
    np.testing.assert_allclose(seg.curvature, -1.0 / 20.0, rtol=0,
                               atol=2 * np.pi / 2000 / seg.length.min())
    np.testing.assert_allclose(np.linalg.norm(seg.midpoint, axis=1), 20.0, rtol=1e-5)
    np.testing.assert_allclose(seg.normal, seg.midpoint / 20.0, atol=1e-4)
    assert np.sum(seg.curvature * seg.length) == pytest.approx(-2 * np.pi, rel=1e-9)
    assert seg.vertex_turn.size == 0
    (bowl,) = shapes.round_bowl(160.0, tolerance=1e-4)
    seg = segment_body(Body([bowl]), R)
    np.testing.assert_allclose(seg.curvature, 1.0 / 160.0, rtol=0,
                               atol=2 * np.pi / len(bowl.points) / seg.length.min())
    assert np.sum(seg.curvature * seg.length) == pytest.approx(2 * np.pi, rel=1e-9)
    (box,) = shapes.rect_box(200.0, 100.0, open_top=False)
    for length in (R, 2 * R, 7.3):
        seg = segment_body(Body([box]), R, length)
        np.testing.assert_array_equal(seg.curvature, 0.0)
        assert seg.vertex_turn.size == 0                     # its corners are concave
        np.testing.assert_allclose(seg.length.sum(), 600.0, rtol=1e-12)


def test_vertex_arcs_of_corners_and_open_ends():
    """A square part (free outside) has a vertex arc at each convex corner: the corner point, the
    bisector of the faces' normals, a quarter turn, reported under the segment that ends there. A
    ball off a corner touches that arc alone, its overlap and normal those of the corner point; a
    ball over a face next to the corner touches the face's arc alone. An open contour has a vertex
    arc at each end, spanning a quarter turn on its free side; concave corners have none."""
    R = 1.5
    corners = np.array([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)])
    seg = segment_body(Body([Contour(corners, True, "outside")]), R)
    assert seg.vertex_point.shape == (4, 2)
    order = np.lexsort(seg.vertex_point.T[::-1])
    np.testing.assert_allclose(seg.vertex_point[order], corners[np.lexsort(corners.T[::-1])],
                               atol=1e-12)
    outward = (seg.vertex_point - 5.0) / np.linalg.norm(seg.vertex_point - 5.0, axis=1)[:, None]
    np.testing.assert_allclose(seg.vertex_normal, outward, atol=1e-12)
    np.testing.assert_allclose(seg.vertex_turn, 0.5 * np.pi, rtol=1e-9)
    owner = seg.vertex_owner
    forward = np.column_stack([seg.normal[owner, 1], -seg.normal[owner, 0]])    # n = z x t
    ends = seg.midpoint[owner] + 0.5 * seg.length[owner, None] * forward
    np.testing.assert_allclose(ends, seg.vertex_point, atol=1e-9)
    point, normal, curvature, start, end, ids = seg.pseudo_particles
    np.testing.assert_array_equal(ids[seg.count:], seg.segment[owner])
    np.testing.assert_allclose(curvature[seg.count:], -1.0 / (VERTEX_RADIUS_FRACTION * R))
    arcs = (point, normal, curvature, start, end)
    d = 0.01 * R
    for turn in (0.0, np.radians(30.0), -np.radians(40.0)):      # within the corner's quadrant
        e = np.array([np.cos(turn) - np.sin(turn), np.sin(turn) + np.cos(turn)]) / np.sqrt(2)
        ball, arc, delta = touching(corners[2] + (R - d) * e[None, :], R, arcs)
        assert len(arc) == 1 and arc[0] >= seg.count
        np.testing.assert_allclose(point[arc[0]], corners[2], atol=1e-12)
        assert delta[0] == pytest.approx(d, abs=VERTEX_RADIUS_FRACTION * R)
    ball, arc, delta = touching(np.array([[9.9, 10.0 + R - d]]), R, arcs)
    assert len(arc) == 1 and arc[0] < seg.count and normal[arc[0]] @ [0.0, 1.0] == 1.0
    assert delta[0] == pytest.approx(d, rel=1e-9)
    (box,) = shapes.rect_box(200.0, 100.0, open_top=True)       # bottom corners concave
    seg = segment_body(Body([box]), R)
    rims = {-100.0: (1.0, 1.0), 100.0: (-1.0, 1.0)}
    assert seg.vertex_point.shape == (2, 2)
    for p, n, turn, owner in zip(seg.vertex_point, seg.vertex_normal, seg.vertex_turn,
                                 seg.vertex_owner):
        np.testing.assert_allclose(p, [p[0], 50.0], atol=1e-12)
        np.testing.assert_allclose(n, np.array(rims[round(p[0])]) / np.sqrt(2), atol=1e-12)
        assert turn == pytest.approx(0.5 * np.pi) and owner in (0, seg.count - 1)
        assert np.linalg.norm(seg.midpoint[owner] - p) == pytest.approx(0.5 * seg.length[owner])


def test_cubic_spline_segments_of_coarse_circle():
    """24 points of a 40 mm hole fitted by a periodic cubic: segments on the circle, normals inward,
    the arcs' curvature that of the hole (concave: +1/40), no vertex arcs on a smooth curve."""
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    hole = Contour(40.0 * np.column_stack([np.cos(a), np.sin(a)]), True, "inside")
    seg = segment_body(Body([hole]), 1.5, kind="cubic")
    assert seg.length.sum() == pytest.approx(2 * np.pi * 40.0, rel=1e-5)
    np.testing.assert_allclose(np.linalg.norm(seg.midpoint, axis=1), 40.0, rtol=2e-4)
    np.testing.assert_allclose(seg.normal, -seg.midpoint / 40.0, atol=1e-3)
    np.testing.assert_allclose(seg.length, 3.0, rtol=0.02)
    np.testing.assert_allclose(seg.curvature, 1.0 / 40.0, rtol=1e-2)
    assert seg.vertex_turn.size == 0


def _box_mesh_section():
    box = trimesh.creation.box(extents=(40.0, 20.0, 10.0))
    return section_mesh(box, (0.0, 0.0, 1.0), (0.0, 0.0, 1.0))


def test_stl_box_section_is_rectangle(tmp_path):
    (c,) = _box_mesh_section()
    assert c.signed_area == pytest.approx(-800.0)  # free outside: clockwise
    assert c.length == pytest.approx(120.0)
    lo, hi = c.points.min(axis=0), c.points.max(axis=0)
    np.testing.assert_allclose([lo, hi], [[-20, -10], [20, 10]], atol=1e-9)
    # from a file, and a slanted plane through the box centre about the y axis: 40 / cos by 20
    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=(40.0, 20.0, 10.0)).export(path)
    a = np.deg2rad(10.0)
    (c,) = section_stl(path, (0, 0, 0), (np.sin(a), 0, np.cos(a)), u_axis=(1, 0, 0))
    assert abs(c.signed_area) == pytest.approx(10 / np.sin(a) * 20 if 40 * np.tan(a) > 10
                                               else 40 / np.cos(a) * 20, rel=1e-9)


def test_stl_cylinder_sections():
    r, h, n = 10.0, 30.0, 64
    cyl = trimesh.creation.cylinder(radius=r, height=h, sections=n)
    (c,) = section_mesh(cyl, (0, 0, 3.0), (0, 0, 1))
    # the mesh is a prism on a regular n-gon inscribed in the circle
    assert abs(c.signed_area) == pytest.approx(0.5 * n * r * r * np.sin(2 * np.pi / n), rel=1e-9)
    assert c.length == pytest.approx(2 * n * r * np.sin(np.pi / n), rel=1e-9)
    radii = np.linalg.norm(c.points, axis=1)
    assert radii.max() == pytest.approx(r) and radii.min() >= r * np.cos(np.pi / n) - 1e-9
    (c,) = section_mesh(cyl, (0, 0, 0), (0, 1, 0))  # through the axis: 2r by h
    assert abs(c.signed_area) == pytest.approx(2 * r * h, rel=1e-9)
    tube = trimesh.creation.annulus(r_min=5.0, r_max=10.0, height=10.0, sections=n)
    outer, hole = sorted(section_mesh(tube, (0, 0, 1), (0, 0, 1)), key=lambda c: c.signed_area)
    body = Body([outer, hole], "tube")
    ngon = 0.5 * n * np.sin(2 * np.pi / n)
    assert body.area == pytest.approx(ngon * (100 - 25), rel=1e-9)
    assert body.free_contains([[0.0, 0.0], [20.0, 0.0]]).all()
    assert not body.free_contains([[7.5, 0.0]]).any()


def test_read_csv_and_json(tmp_path):
    csv = tmp_path / "square.csv"
    csv.write_text("x,y\n0,0\n0.01,0\n0.01,0.01\n0,0.01\n")
    (c,) = read_contours(csv, closed=True, scale=1000.0)
    assert c.signed_area == pytest.approx(-100.0)
    js = tmp_path / "parts.json"
    js.write_text(json.dumps([{"points": [[0, 0], [4, 0], [4, 3]], "closed": True,
                               "free": "inside", "name": "tri"},
                              {"points": [[0, 0], [5, 0]], "closed": False}]))
    tri, wall = read_contours(js)
    assert tri.signed_area == pytest.approx(6.0) and tri.length == pytest.approx(12.0)
    assert not wall.closed


def test_bad_geometry_refused(tmp_path):
    with pytest.raises(UserError, match="intersects itself"):
        Contour([(0, 0), (10, 10), (10, 0), (0, 10)], True, "outside", "bow tie")
    with pytest.raises(UserError, match="intersects itself"):
        Contour([(0, 0), (10, 0), (10, 5), (5, -5)], False, "left")
    trough = Body(shapes.u_trough(100.0, 50.0), "trough")
    rib = Body([c.transformed((0.0, 60.0)) for c in shapes.rib_profile(
        60, 8, 50, 8, 40, 20, 3, 1, 1, 10)], "rib")
    with pytest.raises(UserError, match="not inside|cross"):
        check_layout([trough, rib])
    far = Body([c.transformed((500.0, 0.0)) for c in shapes.rib_profile(
        60, 8, 50, 8, 40, 20, 3, 1, 1, 10)], "rib")
    with pytest.raises(UserError, match="not inside"):
        check_layout([trough, far])
    with pytest.raises(UserError, match="segment_length = 1 mm is below the limit of 1.5 mm"):
        segment_body(trough, 1.5, 1.0)
    box = trimesh.creation.box(extents=(40.0, 20.0, 10.0))
    with pytest.raises(UserError, match="misses the mesh"):
        section_mesh(box, (0, 0, 50.0), (0, 0, 1))
    with pytest.raises(UserError, match="hole_diameter"):
        shapes.rib_profile(hole_diameter=100.0)
    with pytest.raises(UserError, match="fillets"):
        shapes.rect_box(10, 10, corner_radius=6.0)
    hole_outside = Contour([(50, 0), (60, 0), (60, 10)], True, "inside")
    with pytest.raises(UserError, match="free side"):
        Body([shapes.rib_profile()[0], hole_outside], "rib")
