"""Loading: media placement without overlaps inside the free region, counts and errors, the
DEMSystem builder, and settling to rest at a packing fraction in the known range for discs."""

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import cKDTree

from vibro_openmm import loading
from vibro_openmm.contact import ContactModel, Material, PairProperties, MATERIALS
from vibro_openmm.errors import UserError
from vibro_openmm.geometry import Body, segment_bodies, shapes
from vibro_openmm.motion import Harmonic, MotionLaw

from test_geometry import circle_frame

R = 1.5
W, H = 300.0, 400.0  # default trough
RIB_DY = -5.0


@pytest.fixture(scope="module")
def scene():
    trough = Body(shapes.u_trough(W, H), "trough")
    rib = Body([c.transformed((0.0, RIB_DY)) for c in shapes.rib_profile()], "rib")
    bodies = [trough, rib]
    return bodies, segment_bodies(bodies, R)


def _no_media_overlap(pos, rad):
    pairs = cKDTree(pos).query_pairs(2 * rad.max(), output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    return np.all(d >= rad[pairs[:, 0]] + rad[pairs[:, 1]])


def _no_arc_overlap(pos, rad, segs, samples=65):
    """Every medium at least its radius from every boundary arc (docs/model.md 2a), brute force
    over ``samples`` points along each arc (spaced at most 3 mm / 64: their distances exceed the
    arc's by under 1e-3 mm)."""
    point, normal, curvature, start, end = (np.concatenate(x) for x in
                                            list(zip(*[s.pseudo_particles for s in segs]))[:5])
    # from joint to joint (the foot points' arc length is their t to within the arc's deviation)
    f = np.linspace(0.0, 1.0, samples)
    sigma = (start[:, 0, None] + (end[:, 0] - start[:, 0])[:, None] * f[None, :]).ravel()
    arc_points, _ = circle_frame(np.repeat(point, samples, axis=0),
                                 np.repeat(normal, samples, axis=0),
                                 np.repeat(curvature, samples), sigma, np.zeros(len(sigma)))
    d, _ = cKDTree(arc_points).query(pos)
    return bool(np.all(d >= rad))


def _distance_to_polyline(pos, ring):
    """Brute-force distance from points to a closed polyline (vertices ``ring``, last = first)."""
    a, b = ring[:-1], ring[1:]
    out = np.full(len(pos), np.inf)
    for k in range(0, len(pos), 500):
        p = pos[k:k + 500, None, :]
        ab = b - a
        t = np.clip(np.einsum("pek,ek->pe", p - a, ab) / np.einsum("ek,ek->e", ab, ab), 0, 1)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2)
        out[k:k + 500] = d.min(axis=1)
    return out


def _inside_trough_outside_rib(pos, rad, rib):
    """The analytic trough; the rib: outside its outer polygon or inside a hole, R clear of both."""
    x, y = pos[:, 0], pos[:, 1]
    half = W / 2 - rad
    inside = (np.abs(x) <= half) & ((y >= 0) | (np.hypot(x, y) <= W / 2 - rad)) & (y + rad <= H)
    outer = rib.contours[0].ring
    yy = y - RIB_DY
    in_hole = np.zeros_like(x, dtype=bool)
    for yc in (-37.5, 37.5):  # the default rib's two holes of 36 mm
        in_hole |= np.hypot(x, yy - yc) <= 18 - rad
    outside = ~MplPath(outer).contains_points(pos) & (_distance_to_polyline(pos, outer) >= rad)
    return inside & (outside | in_hole)


def test_grid_fill_default_scene(scene):
    bodies, segs = scene
    p = loading.place_media(bodies, segs, R, count=10000)
    assert p.count == 10000 and p.wall_time < 30
    assert _no_media_overlap(p.positions, p.radius)
    assert _no_arc_overlap(p.positions, p.radius, segs)
    assert _inside_trough_outside_rib(p.positions, p.radius, bodies[1]).all()
    # the holes of the rib are filled as well
    hole = np.hypot(p.positions[:, 0], p.positions[:, 1] - RIB_DY - 37.5) < 18
    assert hole.sum() > 10


def test_random_fill_polydisperse_below_level(scene):
    bodies, segs = scene
    rng = np.random.default_rng(3)
    radii = rng.uniform(1.2, 1.8, 1500)
    p = loading.place_media(bodies, segs, radii, method="random", fill_level=-20.0, seed=4)
    assert 0 < p.count <= 1500 and p.top <= -20.0 + 1e-9
    np.testing.assert_array_equal(p.radius, radii[:p.count])
    assert _no_media_overlap(p.positions, p.radius)
    assert _no_arc_overlap(p.positions, p.radius, segs)
    assert _inside_trough_outside_rib(p.positions, p.radius, bodies[1]).all()


def test_grid_fill_level(scene):
    bodies, segs = scene
    p = loading.place_media(bodies, segs, R, fill_level=-100.0)
    assert p.top <= -100.0 and p.count == p.capacity > 100
    # the lattice (pitch 2R + 0.3 mm) fills the 300 mm wide bottom below y = -100 mm
    assert (p.positions[:, 1] < -140.0).sum() > 10
    assert _inside_trough_outside_rib(p.positions, p.radius, bodies[1]).all()


def test_count_too_large_says_how_many_fit(scene):
    bodies, segs = scene
    fit = loading.place_media(bodies, segs, R, fill_level=0.0).count
    with pytest.raises(UserError, match=f"count = {fit + 1}: only {fit} media"):
        loading.place_media(bodies, segs, R, count=fit + 1, fill_level=0.0)
    with pytest.raises(UserError, match="count = 20000: only"):
        loading.place_media(bodies, segs, R, count=20000)
    with pytest.raises(UserError, match="method"):
        loading.place_media(bodies, segs, R, count=10, method="hex")


def test_build_system_layout(scene):
    bodies, segs = scene
    p = loading.place_media(bodies, segs, R, count=200)
    steel, alu = MATERIALS["steel"], MATERIALS["aluminium_2024"]
    circular = MotionLaw(translation=(Harmonic(0.030, (2.0, 2.0), (0.0, np.pi / 2)),))
    system = loading.build_system(bodies, segs, p, [steel, alu], PairProperties(0.7, 0.2),
                                  motions=[circular, MotionLaw()], body_types=[0, 1])
    arcs = [s.pseudo_particles for s in segs]          # segment arcs, then vertex arcs, per body
    point, normal, curvature, start, end, ids = (np.concatenate(x) for x in zip(*arcs))
    n, m = 200, len(curvature)
    assert m == sum(s.count for s in segs) + 2         # the trough's open ends
    assert system.n_media == n and system.n_boundary == m
    np.testing.assert_allclose(system.body_frame[n:], point)
    np.testing.assert_allclose(system.normal_body[n:], normal)
    np.testing.assert_allclose(system.curvature[n:], curvature)
    np.testing.assert_allclose(system.arc_start[n:], start)
    np.testing.assert_allclose(system.arc_end[n:], end)
    np.testing.assert_array_equal(system.curvature[:n], 0.0)
    # radius of a boundary row: at least the arc's reach b sqrt(1 + R |kappa|), b the farther
    # joint's distance from P_j (docs/model.md 2a)
    b = np.maximum(np.hypot(start[:, 0], start[:, 1]), np.hypot(end[:, 0], end[:, 1]))
    assert np.all(system.radius[n:] >= b * np.sqrt(1.0 + R * np.abs(curvature)))
    assert np.all(system.radius[n:] <= 1.01 * b * np.sqrt(1.0 + R * np.abs(curvature)) + 1e-3 * R)
    np.testing.assert_array_equal(system.segment[n:], ids)
    np.testing.assert_array_equal(system.body[n:], np.repeat([0, 1], [len(a[2]) for a in arcs]))
    # trough at t = 0 at its body-frame place (d(t) - d(0)), moving at (2 pi f A, 0)
    rows = n + np.arange(len(arcs[0][2]))
    np.testing.assert_allclose(system.positions[rows], system.body_frame[rows], atol=1e-12)
    v = np.broadcast_to([2 * np.pi * 0.030 * 2.0, 0.0], (len(rows), 2))
    np.testing.assert_allclose(system.velocities[rows], v, atol=1e-12)
    np.testing.assert_allclose(system.mass[:n], 4 / 3 * np.pi * R ** 3 * steel.density)
    assert system.type[rows[-1] + 1] == 1 and np.isfinite(system.table.contact_time[0, 1])


def test_arc_clearance_is_the_distance_to_the_walls():
    """Inside a closed box (concave corners) every point lies over one arc of each side: its
    clearance is the distance to the nearest side less the radius."""
    box = Body(shapes.rect_box(60.0, 200.0, open_top=False), "box")
    segs = segment_bodies([box], R)
    pts = np.random.default_rng(8).uniform((-29.0, -99.0), (29.0, 99.0), (500, 2))
    walls = np.column_stack([30.0 - np.abs(pts[:, 0]), 100.0 - np.abs(pts[:, 1])]).min(axis=1)
    np.testing.assert_allclose(loading.arc_clearance(pts, R, segs), walls - R, rtol=0, atol=1e-9)


def test_settling_reaches_rest_at_random_packing():
    """Bidisperse (1 : 1.4) frictional discs settle to rest in a box.

    Reference: frictionless bidisperse discs jam at phi = 0.84 (O'Hern et al., Phys. Rev. E 68,
    011306, 2003; monodisperse random close packing 0.82 +- 0.02, Berryman, Phys. Rev. A 27, 1053,
    1983); friction loosens the packing, to about 0.77 at large friction (2-D frictional jamming,
    Papanikolaou, O'Hern & Shattuck, Phys. Rev. Lett. 110, 198002, 2013). Settled frictional
    packings lie between; the random sequential addition start (about 0.42) and a hexagonal
    crystal (0.907) are outside the range.
    """
    box = Body(shapes.rect_box(60.0, 200.0), "box")
    rng = np.random.default_rng(1)
    radii = np.where(rng.random(250) < 0.5, R, 1.4 * R)
    segs = segment_bodies([box], radii.min())
    p = loading.place_media([box], segs, radii, method="random", seed=2)
    start = loading.measure_bed([box], p.positions, p.radius).packing_fraction
    assert start < 0.5
    soft = Material("soft steel", 2.0e2, 0.3, 7.8e-3)  # soft: a long time step; same packing
    system = loading.build_system([box], segs, p, [soft], PairProperties(0.3, 0.3),
                                  model=ContactModel("hertz_tsuji", "coulomb"), speed_ref=0.3,
                                  drag_linear=0.005)
    res = loading.settle(system, [box])
    assert res.settled and res.kinetic_energy < res.threshold
    assert 0.77 <= res.bed.packing_fraction <= 0.85
    assert _no_media_overlap(res.positions, radii * 0.99)
    # the bed's depth follows from its area and bulk fraction (looser wall layers: within 10 %)
    area = np.pi * np.sum(radii ** 2)
    depth = res.bed.fill_height + 100.0
    assert depth == pytest.approx(area / (res.bed.packing_fraction * 60.0), rel=0.1)
