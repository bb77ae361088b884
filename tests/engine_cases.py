"""DEMSystems for the engine tests: pairs, beds in vibrating boxes of wall pseudo-particles.

Built directly from arrays (no scene file), so that the tests depend only on the DEMSystem contract.
Units: mm, ms, g; m/s; MPa.
"""

import numpy as np

from vibro_openmm.contact import (MATERIALS, ContactModel, Material, PairProperties,
                                  build_pair_table, sphere_mass)
from vibro_openmm.geometry.arcs import VERTEX_RADIUS_FRACTION, arc_lines
from vibro_openmm.motion import Harmonic, MotionLaw, RotationHarmonic
from vibro_openmm.system import DEMSystem

STEEL = MATERIALS["steel"]
#: A soft test material: contact time near 0.25 ms for 3 mm balls at 0.5 m/s (dt near 5 us).
SOFT = Material("soft", 70.0, 0.3, 7.8e-3)
RADIUS = 1.5


def pair_table(material, model, restitution=1.0, friction=0.0, rolling=0.0, speed=0.5,
               radius=RADIUS):
    """One-material pair table calibrated for two balls of ``radius`` at ``speed``."""
    m = sphere_mass(radius, material.density)
    props = PairProperties(restitution, friction, rolling)
    return build_pair_table([material], lambda i, j: props, model, m / 2, radius / 2, speed)


def media_system(positions, velocities, table, material, omega=None, radius=RADIUS,
                 gravity=(0.0, 0.0), drag=(0.0, 0.0)):
    """A DEMSystem of media only."""
    n = len(positions)
    m = sphere_mass(radius, material.density)
    return DEMSystem(positions=positions, velocities=velocities,
                     omega=np.zeros(n) if omega is None else omega, radius=np.full(n, radius),
                     mass=np.full(n, m), type=np.zeros(n, int), is_boundary=np.zeros(n, bool),
                     body=-np.ones(n, int), segment=-np.ones(n, int), body_frame=np.zeros((n, 2)),
                     normal_body=np.zeros((n, 2)), motions=[], table=table, gravity=gravity,
                     drag_linear=drag[0], drag_angular=drag[1])


def arc_fields(curvature, half_length):
    """The DEMSystem fields (``curvature``, ``arc_start``, ``arc_end``) of rows that are arcs of
    their own circles (:func:`vibro_openmm.geometry.arcs.arc_lines`; media rows: zeros)."""
    curvature = np.asarray(curvature, float)
    start, end = arc_lines(curvature, half_length)
    return dict(curvature=curvature, arc_start=start, arc_end=end)


def box_walls(width, height, spacing):
    """Flat wall arcs of a closed rectangular box centred on the origin (docs/model.md 2a).

    Returns
    -------
    points, normals : ndarray (M, 2)
        Contour points P_j (segment midpoints) and inward unit normals.
    half_length : ndarray (M,)
        Half the segment length, mm.
    """
    points, normals, half = [], [], []
    for length, start, direction, normal in (
            (width, (-width / 2, -height / 2), (1, 0), (0, 1)),
            (height, (width / 2, -height / 2), (0, 1), (-1, 0)),
            (width, (width / 2, height / 2), (-1, 0), (0, -1)),
            (height, (-width / 2, height / 2), (0, -1), (1, 0))):
        k = int(round(length / spacing))
        s = np.arange(k) * (length / k) + 0.5 * length / k
        points.append(np.asarray(start) + s[:, None] * np.asarray(direction, float))
        normals.append(np.tile(np.asarray(normal, float), (k, 1)))
        half.append(np.full(k, 0.5 * length / k))
    return np.concatenate(points), np.concatenate(normals), np.concatenate(half)


def corner_arcs(half_side, media_radius):
    """Vertex arcs of the four convex corners of a square of half side ``half_side`` (mm) centred on
    the origin: points, outward bisector normals, curvature -1/rho and half-length rho pi/4 (rho =
    VERTEX_RADIUS_FRACTION R)."""
    rho = VERTEX_RADIUS_FRACTION * media_radius
    points = half_side * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    return (points, points / np.linalg.norm(points, axis=1)[:, None], np.full(4, -1.0 / rho),
            np.full(4, 0.25 * np.pi * rho))


def vibrating_box(n_media, material, model, restitution=1.0, friction=0.0, rolling=0.0,
                  motion=None, speed=0.3, seed=0, spin=0.0, gravity=(0.0, -9.80665e-3),
                  fill=0.55, gap=0.08, part=0.0):
    """Media on a square lattice with random velocities in a closed box that vibrates.

    Parameters
    ----------
    n_media : int
    material : Material
        Of media and walls.
    model : ContactModel
    motion : MotionLaw, optional
        Default: elliptic vibration 50 Hz, amplitudes (0.3, 0.5) mm, plus a 0.5 degree rocking.
    speed : float
        Standard deviation of the initial velocity components, m/s.
    spin : float
        Standard deviation of the initial spins, rad/ms.
    fill : float
        Fraction of the box width taken by the lattice.
    gap : float
        Lattice gap between neighbours, in radii.
    part : float
        Half side (mm) of a fixed square part (body 1) at the centre of the box; 0: no part. The
        lattice is grown until ``n_media`` sites lie clear of it.
    """
    rng = np.random.default_rng(seed)
    pitch = (2.0 + gap) * RADIUS
    side = int(np.ceil(np.sqrt(n_media)))
    while True:
        sites = (np.array([(i, j) for j in range(side) for i in range(side)], float)
                 - (side - 1) / 2) * pitch
        sites = sites[np.max(np.abs(sites), axis=1) > 4 * part / 3 + 1.2 * RADIUS] if part else sites
        if len(sites) >= n_media:
            break
        side += 1
    lattice = sites[:n_media]
    width = side * pitch / fill
    spacing = 2.0 * RADIUS
    points, normals, half = box_walls(width, width, spacing)
    bodies = np.zeros(len(points), int)
    kappa = np.zeros(len(points))
    if part:  # a square part: its faces at the box's spacing, and its four convex corners
        inner, inner_n, inner_half = box_walls(2 * part, 2 * part, spacing)
        c_points, c_normals, c_kappa, c_half = corner_arcs(part, RADIUS)
        points = np.concatenate([points, inner, c_points])
        normals = np.concatenate([normals, -inner_n, c_normals])
        half = np.concatenate([half, inner_half, c_half])
        kappa = np.concatenate([kappa, np.zeros(len(inner)), c_kappa])
        bodies = np.concatenate([bodies, np.ones(len(inner) + 4, int)])
    m_count = len(points)
    if motion is None:
        motion = MotionLaw(translation=(Harmonic(0.05, (0.3, 0.5), (np.pi / 2, 0.0)),),
                           rotation=(RotationHarmonic(0.05, np.radians(0.5), 0.3),))
    table = pair_table(material, model, restitution, friction, rolling)
    m = sphere_mass(RADIUS, material.density)
    n_all = n_media + m_count
    positions = np.concatenate([lattice, points])
    velocities = np.concatenate([rng.normal(0.0, speed, (n_media, 2)), np.zeros((m_count, 2))])
    omega = np.concatenate([rng.normal(0.0, spin, n_media) if spin else np.zeros(n_media),
                            np.zeros(m_count)])
    body_frame = np.concatenate([np.zeros((n_media, 2)), points])
    normal_body = np.concatenate([np.zeros((n_media, 2)), normals])
    return DEMSystem(positions=positions, velocities=velocities, omega=omega,
                     radius=np.concatenate([np.full(n_media, RADIUS), np.zeros(m_count)]),
                     mass=np.full(n_all, m), type=np.zeros(n_all, int),
                     is_boundary=np.arange(n_all) >= n_media,
                     body=np.concatenate([np.full(n_media, -1), bodies]),
                     segment=np.where(np.arange(n_all) >= n_media, np.arange(n_all) - n_media, -1),
                     body_frame=body_frame, normal_body=normal_body,
                     motions=[motion, MotionLaw()] if part else [motion], table=table,
                     gravity=gravity, **arc_fields(np.concatenate([np.zeros(n_media), kappa]),
                                                   np.concatenate([np.zeros(n_media), half])))


FRICTION_MODEL = ContactModel("hertz_kuwabara_kono", "coulomb", "none")
ELASTIC_MODEL = ContactModel("hertz", "none", "none")
