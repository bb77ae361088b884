"""Scenes, an independent NumPy force evaluation and helpers shared by the plugin tests
(tests/test_plugin.py on Reference/CPU, tests/test_plugin_opencl.py on OpenCL/CUDA).

The NumPy evaluation takes every pair of particles (brute force, no neighbour search) through
:func:`vibro_openmm.contact.pair_forces` (media pairs) and :func:`vibro_openmm.contact.arc_pair_forces`
(media on boundary arcs, docs/model.md 2a): it shows that the plugin computes the serial engine's law
(tests/test_serial.py and tests/test_law_references.py check that law against independent
references). Units: mm, ms, g.
"""

import numpy as np
import openmm

from vibro_openmm.contact import ContactModel, PairTable, arc_pair_forces, pair_forces
from vibro_openmm.geometry.arcs import arc_lines, arc_reach
from vibro_openmm.plugin import DEMContactForce, NORMAL_LAWS, ROLLING_LAWS, TANGENTIAL_LAWS

#: Media density, g/mm^3 (steel).
DENSITY = 7.8e-3
#: The body whose wall rotates in :func:`random_scene`.
ROTATING_BODY = 1
#: Curvatures of the floor (convex) and the wall (concave) arcs of :func:`random_scene`, 1/mm.
FLOOR_CURVATURE, WALL_CURVATURE = -1.0 / 49.0, 1.0 / 60.0
#: Per normal law: the damping constant of each type pair and k_n (N/mm; 0 for the Hertz family).
LAW_PARAMETERS = {
    "hertz": dict(damping=0.0, k_n=0.0),
    "hertz_kuwabara_kono": dict(damping=0.02, k_n=0.0),
    "hertz_tsuji": dict(damping=1.5, k_n=0.0),
    "linear": dict(damping=0.4, k_n=2.0e4),
}


def make_table(normal, tangential="coulomb", rolling="none", n_types=2, seed=7):
    """A symmetric PairTable of n_types materials with distinct values in every type pair."""
    rng = np.random.default_rng(seed)

    def sym(low, high):
        a = rng.uniform(low, high, (n_types, n_types))
        return np.triu(a) + np.triu(a, 1).T

    law = LAW_PARAMETERS[normal]
    return PairTable(model=ContactModel(normal, tangential, rolling),
                     e_star=sym(0.8e5, 1.2e5), damping=law["damping"] * sym(0.7, 1.3),
                     k_n=law["k_n"] * sym(0.7, 1.3), mu=sym(0.2, 0.5), gamma_t=sym(150.0, 300.0),
                     mu_r=sym(0.01, 0.05))


def random_scene(nx, ny, seed, boundaries=True, equal=False, n_types=2, shuffle=True):
    """Media on a jittered grid (overlapping neighbours), a floor (body 0, convex arcs) and a
    tilted, rotating wall (body :data:`ROTATING_BODY`, concave arcs) of boundary arcs 2 mm long,
    each an arc of its own circle (scene keys ``curvature`` and ``half_length``,
    :func:`vibro_openmm.geometry.arcs.arc_lines`); random velocities (m/s) and spins (rad/ms).

    equal: one radius and one type for all media, so that OpenMM may reorder them.
    shuffle: media in a random order rather than row by row.
    Returns a dict of arrays over all particles (media first), the wall's angle (rad) and n_media.
    """
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(nx) * 1.9, np.arange(ny) * 1.9)
    pos = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.1, 0.1, (nx * ny, 2))
    if shuffle:
        pos = pos[rng.permutation(len(pos))]
    n = len(pos)
    radius = np.ones(n) if equal else rng.uniform(0.9, 1.1, n)
    types = np.zeros(n, int) if equal else rng.integers(0, n_types, n)
    body, segment, normal = np.full(n, -1), np.full(n, -1), np.zeros((n, 2))
    curvature, half_length = np.zeros(n), np.zeros(n)
    angle = 0.3
    if boundaries:
        floor_x = np.arange(-1.0, nx * 1.9, 2.0)
        wall_y = np.arange(0.0, ny * 1.9, 2.0)
        points = np.vstack([np.column_stack([floor_x, np.full(len(floor_x), -0.95)]),
                            np.column_stack([np.full(len(wall_y), -0.97), wall_y])])
        m = len(points)
        pos = np.vstack([pos, points])
        curvature = np.concatenate([curvature, np.full(len(floor_x), FLOOR_CURVATURE),
                                    np.full(len(wall_y), WALL_CURVATURE)])
        half_length = np.concatenate([half_length, np.ones(m)])
        radius = np.concatenate([radius, arc_reach(*arc_lines(curvature[n:], half_length[n:]),
                                                   curvature[n:], radius.max())])
        types = np.concatenate([types, rng.integers(0, n_types, m)])
        body = np.concatenate([body, np.zeros(len(floor_x), int),
                               np.full(len(wall_y), ROTATING_BODY)])
        segment = np.concatenate([segment, np.arange(m) + 100])
        # The wall's world normal is (1, 0) at the angle 0.3: body-frame normal Rot(-0.3) (1, 0).
        normal = np.vstack([normal, np.tile([0.0, 1.0], (len(floor_x), 1)),
                            np.tile([np.cos(-angle), np.sin(-angle)], (len(wall_y), 1))])
    total = len(pos)
    is_boundary = body >= 0
    vel = rng.uniform(-1.0, 1.0, (total, 2))
    omega = rng.uniform(-1.0, 1.0, total)
    for b in (0, ROTATING_BODY):  # the pseudo-particles of one body share its angular velocity
        omega[body == b] = rng.uniform(-0.2, 0.2)
    mass = np.where(is_boundary, 1.0, 4.0 / 3.0 * np.pi * radius ** 3 * DENSITY)
    return dict(pos=pos, vel=vel, omega=omega, radius=radius, type=types, body=body,
                segment=segment, normal=normal, curvature=curvature, half_length=half_length,
                is_boundary=is_boundary, mass=mass, angle=angle, n_media=n)


def world_normals(scene):
    """n_j(t) = Rot(theta_body) n_j^body; only the wall of :data:`ROTATING_BODY` rotates."""
    normal = scene["normal"].copy()
    rows = scene["body"] == ROTATING_BODY
    c, s = np.cos(scene["angle"]), np.sin(scene["angle"])
    x, y = normal[rows, 0], normal[rows, 1]
    normal[rows] = np.column_stack([c * x - s * y, s * x + c * y])
    return normal


def numpy_forces(scene, table, media_elastic=True):
    """Brute-force forces (N+M, 2), torques and elastic energy, and the touching pairs (i, j, p).

    media_elastic=False leaves out the elastic normal term of media-media pairs (the plugin's
    split mode, where a CustomNonbondedForce adds it).
    """
    b, rad, pos, vel, w = (scene[k] for k in ("is_boundary", "radius", "pos", "vel", "omega"))
    i, j = np.triu_indices(len(rad), 1)
    keep = ~(b[i] & b[j])
    i, j = i[keep], j[keep]
    media = ~b[j]
    inv_m = np.where(b, 0.0, 1.0 / scene["mass"])
    mi, mj = i[media], j[media]
    d = pos[mi] - pos[mj]
    pm = pair_forces(table, d[:, 0], d[:, 1], vel[mi, 0] - vel[mj, 0], vel[mi, 1] - vel[mj, 1],
                     w[mi], w[mj], rad[mi], rad[mj], inv_m[mi], inv_m[mj], scene["type"][mi],
                     scene["type"][mj])
    bi, bj = i[~media], j[~media]
    u = pos[bi] - pos[bj]
    start, end = arc_lines(scene["curvature"][bj], scene["half_length"][bj])
    pb = arc_pair_forces(table, u[:, 0], u[:, 1], vel[bi], w[bi], vel[bj], w[bj],
                         world_normals(scene)[bj], scene["curvature"][bj], start, end, rad[bi],
                         inv_m[bi], scene["type"][bi], scene["type"][bj])
    fields = ("fx", "fy", "torque_i", "torque_j", "fn", "ft", "nx", "ny", "delta", "u_n", "u_t",
              "energy")
    tm, tb = pm.delta > 0, pb.delta > 0
    i, j = np.concatenate([mi[tm], bi[tb]]), np.concatenate([mj[tm], bj[tb]])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    p = type(pm)(**{f: np.concatenate([getattr(pm, f)[tm], getattr(pb, f)[tb]])[order]
                    for f in fields})
    fx, fy, energy = p.fx, p.fy, p.energy
    if not media_elastic:
        media = ~b[j]
        k1 = 4.0 / 3.0 * table.e_star[scene["type"][i], scene["type"][j]] * \
            np.sqrt(rad[i] * rad[j] / (rad[i] + rad[j]))
        elastic = np.where(media, k1 * np.maximum(p.delta, 0.0) ** 1.5, 0.0)
        fx, fy = fx - elastic * p.nx, fy - elastic * p.ny
        energy = np.where(media, 0.0, energy)
    forces, torques = np.zeros((len(rad), 2)), np.zeros(len(rad))
    np.add.at(forces, i, np.column_stack([fx, fy]))
    np.add.at(forces, j, -np.column_stack([fx, fy]))
    np.add.at(torques, i, p.torque_i)
    np.add.at(torques, j, p.torque_j)
    return forces, torques, float(energy.sum()), (i, j, p)


def contact_cutoff(scene, pairs):
    """A cutoff (mm, between stored positions) just above the widest touching pair."""
    i, j, _ = pairs
    d = np.linalg.norm(scene["pos"][i] - scene["pos"][j], axis=1)
    return max(float(d.max()) * 1.01, 2.0 * scene["radius"][:scene["n_media"]].max())


def make_force(scene, table, cutoff, include_elastic=True):
    """The DEMContactForce of a scene dict and a PairTable."""
    force = DEMContactForce(table.n_types)
    force.setNormalLaw(NORMAL_LAWS[table.model.normal])
    force.setTangentialLaw(TANGENTIAL_LAWS[table.model.tangential])
    force.setRollingLaw(ROLLING_LAWS[table.model.rolling])
    force.setIncludeElastic(include_elastic)
    force.setCutoffDistance(cutoff)
    for a in range(table.n_types):
        for c in range(a, table.n_types):
            force.setPairParameters(a, c, table.e_star[a, c], table.damping[a, c],
                                    table.k_n[a, c], table.mu[a, c], table.gamma_t[a, c],
                                    table.mu_r[a, c])
    for k in range(len(scene["radius"])):
        role = DEMContactForce.Boundary if scene["is_boundary"][k] else DEMContactForce.Medium
        force.addParticle(float(scene["radius"][k]), int(scene["type"][k]), role,
                          int(scene["body"][k]), int(scene["segment"][k]), *scene["normal"][k])
        if scene["is_boundary"][k]:
            start, end = arc_lines(scene["curvature"][k], scene["half_length"][k])
            force.setBoundaryArc(k, float(scene["curvature"][k]), *map(float, start), *map(float, end))
    force.setBodyRotates(ROTATING_BODY, True)
    return force


def listing_force(n_particles, cutoff):
    """A CustomNonbondedForce of zero energy with a cutoff (mm): it makes OpenMM's CUDA/OpenCL
    platforms build their neighbour list, and so reorder the atoms, which the DEMContactForce
    alone (its own cell list) does not."""
    force = openmm.CustomNonbondedForce("0*r")
    for _ in range(n_particles):
        force.addParticle([])
    force.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    force.setCutoffDistance(cutoff)
    return force


def atom_order(context, n_particles):
    """The platform's atom order (sorted index -> System index), read from a Context checkpoint.

    The checkpoint of a CUDA/OpenCL context holds the atom index array after the positions and
    velocities: the first run of N 32-bit integers that is a permutation of 0..N-1.
    """
    data = context.createCheckpoint()
    n = n_particles
    for shift in range(4):
        ints = np.frombuffer(data[shift:len(data) - (len(data) - shift) % 4], dtype=np.int32)
        if len(ints) < n:
            continue
        # candidates: windows whose values sum to n(n-1)/2
        sums = np.convolve(ints.astype(np.int64), np.ones(n, np.int64), "valid")
        for start in np.flatnonzero(sums == n * (n - 1) // 2):
            window = ints[start:start + n]
            if np.array_equal(np.sort(window), np.arange(n)):
                return window.copy()
    raise AssertionError("no atom index array found in the checkpoint")


def set_state(context, scene):
    """Positions, velocities (z: spin) and the rotating wall's angle of a scene dict."""
    zeros = np.zeros((len(scene["radius"]), 1))
    context.setPositions(np.hstack([scene["pos"], zeros]))
    context.setVelocities(np.column_stack([scene["vel"], scene["omega"]]))
    name = DEMContactForce.bodyAngleParameter(ROTATING_BODY)
    if name in context.getParameters():
        context.setParameter(name, scene["angle"])


def evaluate(context):
    """In-plane forces (N, 2), z torques and the potential energy of a Context."""
    state = context.getState(getForces=True, getEnergy=True)
    f = np.asarray(state.getForces(asNumpy=True)._value)
    return f[:, :2], f[:, 2], state.getPotentialEnergy()._value


def relative_error(actual, expected):
    """Largest deviation over the largest expected magnitude (absolute where all are zero)."""
    scale = np.max(np.abs(expected))
    return np.max(np.abs(actual - expected)) / (scale if scale > 0 else 1.0)
