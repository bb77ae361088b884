"""Tests of the OpenMM plugin (DEMContactForce) on the Reference and CPU platforms.

The forces, torques and energies are compared with an independent NumPy evaluation: every pair of
particles (brute force, no neighbour search) through :func:`vibro_openmm.contact.pair_forces`, the
boundary pseudo-particles passed as their sphere centres (docs/model.md 2a). Events are compared with a
NumPy transcription of docs/model.md section 7 over the same sampled states. Units: mm, ms, g.
"""

import numpy as np
import openmm
import pytest

from vibro_openmm.contact import kuwabara_kono_a
from vibro_openmm.events import EVENT_FIELDS
from vibro_openmm.plugin import DEMContactForce, drain_events

from engine_cases import arc_fields
from plugin_cases import (DENSITY, LAW_PARAMETERS, ROTATING_BODY, contact_cutoff, evaluate,
                          make_force, make_table, numpy_forces, random_scene, relative_error,
                          set_state)


def make_context(scene, force, platform, extra_forces=(), properties=None):
    system = openmm.System()
    for m in scene["mass"]:
        system.addParticle(m)
    system.addForce(force)
    for f in extra_forces:
        system.addForce(f)
    context = openmm.Context(system, openmm.VerletIntegrator(1e-4),
                             openmm.Platform.getPlatformByName(platform), properties or {})
    set_state(context, scene)
    return context


TOLERANCE = {"Reference": 1e-10, "CPU": 1e-5}


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("tangential", ["none", "coulomb"])
@pytest.mark.parametrize("normal", sorted(LAW_PARAMETERS))
def test_forces_match_numpy(normal, tangential, platform):
    # seeds whose scenes exercise the clamp F_n >= 0 for every law
    scene = random_scene(24, 12, seed=7000 + sorted(LAW_PARAMETERS).index(normal) + 10 * len(tangential),
                         shuffle=False)
    table = make_table(normal, tangential, rolling="constant" if tangential == "coulomb" else "none")
    forces, torques, energy, pairs = numpy_forces(scene, table)
    assert np.count_nonzero(scene["is_boundary"][pairs[1]]) >= 10  # boundary contacts are exercised
    if normal != "hertz":  # the clamp F_n >= 0 is exercised
        assert np.count_nonzero(pairs[2].fn == 0.0) > 0
    context = make_context(scene, make_force(scene, table, contact_cutoff(scene, pairs)), platform)
    f, m, e = evaluate(context)
    tol = TOLERANCE[platform]
    assert relative_error(f, forces) < tol
    assert relative_error(m, torques) < tol
    assert abs(e - energy) < tol * abs(energy)


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_large_configuration(platform):
    scene = random_scene(50, 40, seed=3, shuffle=False)  # 2,000 media and 48 boundary pseudo-particles
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant", n_types=3)
    scene["type"] = scene["type"] % 3
    forces, torques, energy, pairs = numpy_forces(scene, table)
    context = make_context(scene, make_force(scene, table, contact_cutoff(scene, pairs)), platform)
    f, m, e = evaluate(context)
    assert relative_error(f, forces) < TOLERANCE[platform]
    assert relative_error(m, torques) < TOLERANCE[platform]


def test_cpu_threads_deterministic():
    scene = random_scene(30, 30, seed=5, shuffle=False)
    table = make_table("hertz_tsuji")
    _, _, _, pairs = numpy_forces(scene, table)
    cutoff = contact_cutoff(scene, pairs)
    results = []
    for threads in ("1", "2", "2", "3"):
        context = make_context(scene, make_force(scene, table, cutoff), "CPU", properties={"Threads": threads})
        results.append(evaluate(context))
    assert np.array_equal(results[1][0], results[2][0]) and np.array_equal(results[1][1], results[2][1])
    assert relative_error(results[0][0], results[1][0]) < 1e-13
    assert relative_error(results[0][0], results[3][0]) < 1e-13


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_newton_and_angular_momentum(platform):
    scene = random_scene(25, 20, seed=11, boundaries=False, shuffle=False)
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    _, _, _, pairs = numpy_forces(scene, table)
    context = make_context(scene, make_force(scene, table, contact_cutoff(scene, pairs)), platform)
    f, m, _ = evaluate(context)
    scale = np.abs(f).sum()
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * scale
    pos = scene["pos"]
    total_torque = np.sum(pos[:, 0] * f[:, 1] - pos[:, 1] * f[:, 0]) + m.sum()
    assert abs(total_torque) < 1e-12 * scale * np.abs(pos).max()


def test_split_mode_with_custom_nonbonded():
    """Split mode plus a CustomNonbondedForce with the Hertz energy equals the fused force, and the
    plugin alone equals the NumPy law minus the elastic term of media pairs (clamp on the sum)."""
    scene = random_scene(20, 15, seed=21, shuffle=False)
    table = make_table("hertz_kuwabara_kono", "coulomb")
    fused_f, fused_m, fused_e, pairs = numpy_forces(scene, table)
    split_f, split_m, split_e, _ = numpy_forces(scene, table, media_elastic=False)
    cutoff = contact_cutoff(scene, pairs)
    n = scene["n_media"]
    cnb = openmm.CustomNonbondedForce(
        "0.4*k1*max(0, r1+r2-r)^2.5; k1=4/3*estar(t1, t2)*sqrt(r1*r2/(r1+r2))")
    cnb.addPerParticleParameter("r")
    cnb.addPerParticleParameter("t")
    cnb.addTabulatedFunction("estar", openmm.Discrete2DFunction(
        table.n_types, table.n_types, table.e_star.T.ravel().tolist()))
    for k in range(len(scene["radius"])):
        cnb.addParticle([scene["radius"][k], float(scene["type"][k])])
    cnb.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    cnb.setCutoffDistance(2.5)
    cnb.addInteractionGroup(range(n), range(n))
    cnb.setForceGroup(1)
    force = make_force(scene, table, cutoff, include_elastic=False)
    context = make_context(scene, force, "Reference", extra_forces=[cnb])
    f, m, e = evaluate(context)
    assert relative_error(f, fused_f) < 1e-10
    assert relative_error(m, fused_m) < 1e-10
    assert abs(e - fused_e) < 1e-10 * fused_e
    state = context.getState(getForces=True, getEnergy=True, groups={0})
    plugin_f = np.asarray(state.getForces(asNumpy=True)._value)
    assert relative_error(plugin_f[:, :2], split_f) < 1e-10
    assert abs(state.getPotentialEnergy()._value - split_e) < 1e-10 * split_e


def test_update_parameters_in_context():
    scene = random_scene(15, 10, seed=31, shuffle=False)
    table = make_table("linear", "coulomb", "constant")
    _, _, _, pairs = numpy_forces(scene, table)
    force = make_force(scene, table, contact_cutoff(scene, pairs))
    context = make_context(scene, force, "Reference")
    before = evaluate(context)
    table.k_n *= 1.7
    table.mu *= 0.5
    table.mu_r *= 2.0
    for a in range(table.n_types):
        for c in range(a, table.n_types):
            force.setPairParameters(a, c, table.e_star[a, c], table.damping[a, c], table.k_n[a, c],
                                    table.mu[a, c], table.gamma_t[a, c], table.mu_r[a, c])
    scene["radius"][3] *= 1.1
    radius, t, role, body, seg, nx, ny = force.getParticleParameters(3)
    force.setParticleParameters(3, scene["radius"][3], t, role, body, seg, nx, ny)
    forces, torques, energy, pairs = numpy_forces(scene, table)
    force.setCutoffDistance(contact_cutoff(scene, pairs))  # the larger ball reaches farther
    force.updateParametersInContext(context)
    f, m, e = evaluate(context)
    assert relative_error(before[0], forces) > 1e-3  # the change matters
    assert relative_error(f, forces) < 1e-10
    assert relative_error(m, torques) < 1e-10
    assert abs(e - energy) < 1e-10 * energy
    # what a Context fixes at creation is refused, with the way out named
    force.setIncludeElastic(not force.getIncludeElastic())
    with pytest.raises(openmm.OpenMMException, match="includeElastic cannot change.*new Context"):
        force.updateParametersInContext(context)


def test_serialization_round_trip():
    scene = random_scene(10, 8, seed=41, shuffle=False)
    table = make_table("hertz_tsuji", "coulomb", "constant", n_types=3)
    scene["type"] = scene["type"] % 3
    _, _, _, pairs = numpy_forces(scene, table)
    force = make_force(scene, table, contact_cutoff(scene, pairs), include_elastic=False)
    force.setForceGroup(3)
    context = make_context(scene, force, "Reference")
    xml = openmm.XmlSerializer.serialize(context.getSystem())
    system = openmm.XmlSerializer.deserialize(xml)
    assert openmm.XmlSerializer.serialize(system) == xml
    copy = DEMContactForce.cast(system.getForce(0))
    assert copy.getNumParticles() == force.getNumParticles()
    assert copy.getParticleParameters(60) == force.getParticleParameters(60)
    assert copy.getPairParameters(2, 1) == force.getPairParameters(1, 2)
    assert (copy.getNormalLaw(), copy.getTangentialLaw(), copy.getRollingLaw(), copy.getIncludeElastic(),
            copy.getCutoffDistance(), copy.getForceGroup(), copy.getRotatingBodies()) == \
        (DEMContactForce.HertzTsuji, DEMContactForce.Coulomb, DEMContactForce.RollingConstant, False,
         force.getCutoffDistance(), 3, [ROTATING_BODY])
    other = openmm.Context(system, openmm.VerletIntegrator(1e-4), openmm.Platform.getPlatformByName("Reference"))
    set_state(other, scene)
    assert np.array_equal(evaluate(other)[0], evaluate(context)[0])


# ------------------------------------------------------------------------------------------------
# Contact events

def impact_scene(v_t=0.3, omega=0.5):
    """One ball above one floor segment (three 2 mm segments of a straight floor), falling at
    0.5 m/s."""
    r = 1.0
    pos = np.array([[0.1, 1.005], [-2.0, 0.0], [0.0, 0.0], [2.0, 0.0]])
    n_b = 3
    return dict(pos=pos, vel=np.array([[v_t, -0.5], [0, 0], [0, 0], [0, 0]], float),
                omega=np.array([omega, 0, 0, 0], float), radius=np.array([r, 1.0, 1.0, 1.0]),
                type=np.zeros(4, int), body=np.array([-1, 0, 0, 0]), segment=np.array([-1, 7, 8, 9]),
                normal=np.vstack([[0, 0], np.tile([0.0, 1.0], (n_b, 1))]),
                curvature=np.zeros(4), half_length=np.array([0.0, 1.0, 1.0, 1.0]),
                is_boundary=np.array([False, True, True, True]),
                mass=np.array([4.0 / 3.0 * np.pi * r ** 3 * DENSITY, 1, 1, 1]), angle=0.0, n_media=1)


def expected_events(samples, times):
    """docs/model.md section 7 over the sampled (pairs, PairForces) of each step, in NumPy."""
    open_, events = {}, []
    for k, ((i, j, p), t) in enumerate(zip(samples, times)):
        dt = t - times[k - 1] if k else 0.0
        seen = set()
        for q in range(len(i)):
            key = (int(j[q]), int(i[q]))
            seen.add(key)
            if key not in open_:
                open_[key] = dict(t_start=t, v_n=-p.u_n[q], v_t=p.u_t[q], f_max=p.fn[q],
                                  delta_max=p.delta[q], w_n=0.0, w_t=0.0, n=1)
            else:
                c = open_[key]
                c["f_max"] = max(c["f_max"], p.fn[q])
                c["delta_max"] = max(c["delta_max"], p.delta[q])
                c["w_n"] += p.fn[q] * -p.u_n[q] * dt
                c["w_t"] += abs(p.ft[q] * p.u_t[q]) * dt
                c["n"] += 1
        for key in sorted(set(open_) - seen):
            c = open_.pop(key)
            events.append((key, dict(c, duration=c["n"] * dt)))
    return events


def run_impact(table, context_factory, steps=300, dt=1e-4, checkpoint_at=None):
    """Integrate one impact (velocity Verlet on the NumPy forces), feed each step's state to the
    plugin with a new sample time, plus a second, perturbed evaluation at the same sample time that
    must not be sampled; optionally move the contact state to a new Context after step
    ``checkpoint_at``. Returns the NumPy samples, their times and the plugin's events."""
    scene = impact_scene()
    context, force = context_factory(scene)
    samples, times, events = [], [], []
    inv_m = 1.0 / scene["mass"][0]
    inertia = 0.4 * scene["mass"][0] * scene["radius"][0] ** 2
    for step in range(steps):
        t = step * dt
        f, m, _, pairs = numpy_forces(scene, table)
        set_state(context, scene)
        context.setParameter(DEMContactForce.sampleTimeParameter(), t)
        evaluate(context)
        samples.append(pairs)
        times.append(t)
        perturbed = dict(scene, pos=scene["pos"] + np.array([[0.0, -0.01]] + [[0.0, 0.0]] * 3))
        set_state(context, perturbed)
        evaluate(context)
        if checkpoint_at == step:
            state = force.getContactState(context)
            context, force = context_factory(scene)
            force.setContactState(context, state)
        # velocity Verlet for the ball (boundary fixed)
        scene["vel"][0] += 0.5 * dt * f[0] * inv_m
        scene["omega"][0] += 0.5 * dt * m[0] / inertia
        scene["pos"][0] += dt * scene["vel"][0]
        f, m, _, _ = numpy_forces(scene, table)
        scene["vel"][0] += 0.5 * dt * f[0] * inv_m
        scene["omega"][0] += 0.5 * dt * m[0] / inertia
        events.append(drain_events(force, context))
    return samples, times, np.concatenate(events)


def impact_table(normal):
    """One material; a restitution of about 0.7 at 0.5 m/s for the damped laws."""
    table = make_table(normal, "coulomb", n_types=1)
    if normal == "hertz_kuwabara_kono":
        m = 4.0 / 3.0 * np.pi * DENSITY
        table.damping[:] = kuwabara_kono_a(0.7, m, 49.0 / 50.0, table.e_star[0, 0], 0.5)
    return table


def impact_context_factory(table, platform):
    """A function making a (Context, DEMContactForce) of an impact scene."""
    def factory(scene):
        force = make_force(scene, table, 2.5)
        return make_context(scene, force, platform), force
    return factory


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
@pytest.mark.parametrize("normal", ["hertz_kuwabara_kono", "linear"])
def test_single_impact_event(normal, platform):
    table = impact_table(normal)
    samples, times, events = run_impact(table, impact_context_factory(table, platform))
    expected = expected_events(samples, times)
    assert len(expected) == 1 and len(events) == 1
    (j, i), e = expected[0]
    assert e["n"] > 20  # a contact lasting many steps gives one event
    ev = events[0]
    assert (ev["segment"], ev["body"], ev["particle"]) == (8, 0, i) and j == 2
    for name in EVENT_FIELDS[3:]:
        assert ev[name] == pytest.approx(e[name], rel=1e-6, abs=1e-14), name
    assert ev["w_n"] > 0 and ev["w_t"] > 0 and ev["v_n"] > 0.4


def test_event_state_checkpoint():
    """The open-contact state moved to a new Context mid-contact gives the same event."""
    table = impact_table("hertz_kuwabara_kono")
    factory = impact_context_factory(table, "Reference")
    _, _, whole = run_impact(table, factory)
    samples, times, resumed = run_impact(table, factory, checkpoint_at=150)
    assert len(resumed) == 1
    event = expected_events(samples, times)[0][1]
    assert event["t_start"] < times[150] < event["t_start"] + event["duration"]
    for name in EVENT_FIELDS:
        assert resumed[0][name] == pytest.approx(whole[0][name], rel=1e-12), name


def test_no_sample_without_new_time():
    """Evaluations that leave vibro_sample_time unchanged (default -1) record nothing."""
    table = make_table("hertz", "coulomb", n_types=1)
    scene = impact_scene()
    scene["pos"][0, 1] = 0.99
    force = make_force(scene, table, 2.5)
    context = make_context(scene, force, "Reference")
    for _ in range(3):
        evaluate(context)
    assert force.getContactState(context) == [-1.0, 0.0]
    context.setParameter(DEMContactForce.sampleTimeParameter(), 0.0)
    evaluate(context)
    evaluate(context)
    state = force.getContactState(context)
    assert state[:2] == [0.0, 1.0] and len(state) == 2 + DEMContactForce.NumContactStateFields
    assert state[2 + 9] == 1  # one step in contact, whatever the number of evaluations


# ------------------------------------------------------------------------------------------------
# The DEMSystem helper

def test_build_contact_force_from_dem_system():
    """build_contact_force with its default cutoff finds every contact of a resting bed: two rows of
    balls on a fixed floor against a rotating wall (body 1), at t = 0.3 ms of the wall's motion;
    checked against the brute-force law and the serial engine's compute_forces."""
    from vibro_openmm.motion import MotionLaw, RotationHarmonic
    from vibro_openmm.plugin import build_contact_force
    from vibro_openmm.serial import compute_forces
    from vibro_openmm.system import DEMSystem

    rng = np.random.default_rng(51)
    r, s = 1.5, 3.0
    rb = 49.0 * r
    lower = np.column_stack([-18.5 + 3.1 * np.arange(10), r - rng.uniform(0.0, 3e-3, 10)])
    upper = lower[:-1] + [1.55, np.sqrt((2 * r) ** 2 - 1.55 ** 2)] - [0.0, 2e-3]
    floor_x = np.arange(-20.0, 20.0, s) + 0.5 * s
    wall_y = np.arange(0.0, 9.0, s) + 0.5 * s
    frame = np.vstack([np.zeros((19, 2)), np.column_stack([floor_x, np.zeros(len(floor_x))]),
                       np.column_stack([np.full(len(wall_y), -19.997), wall_y])])
    nb = len(floor_x) + len(wall_y)
    normal = np.vstack([np.zeros((19, 2)), np.tile([0.0, 1.0], (len(floor_x), 1)),
                        np.tile([1.0, 0.0], (len(wall_y), 1))])
    body = np.concatenate([np.full(19, -1), np.zeros(len(floor_x), int), np.ones(len(wall_y), int)])
    motions = [MotionLaw(), MotionLaw(centre=(-18.5 + r, 0.0),
                                      rotation=(RotationHarmonic(0.05, 0.002, 0.3),))]
    t = 0.3
    radius = np.concatenate([np.full(19, r), np.zeros(nb)])
    mass = np.where(body >= 0, 1.0, 4.0 / 3.0 * np.pi * r ** 3 * DENSITY)
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant", n_types=1)
    system = DEMSystem(positions=np.vstack([lower, upper, frame[19:]]),
                       velocities=rng.uniform(-0.5, 0.5, (19 + nb, 2)), omega=rng.uniform(-1, 1, 19 + nb),
                       radius=radius, mass=mass, type=np.zeros(19 + nb, int), is_boundary=body >= 0,
                       body=body, segment=np.where(body >= 0, np.arange(19 + nb), -1), body_frame=frame,
                       normal_body=normal, motions=motions, table=table, gravity=(0.0, 0.0),
                       **arc_fields(np.zeros(19 + nb), np.where(body >= 0, 0.5 * s, 0.0)))
    bpos, bvel, bomega, _ = system.boundary_state(t)
    system.positions[19:], system.velocities[19:], system.omega[19:] = bpos, bvel, bomega
    scene = dict(pos=system.positions, vel=system.velocities, omega=system.omega,
                 radius=system.radius, type=system.type, body=body, segment=system.segment,
                 normal=normal, curvature=system.curvature, half_length=np.where(body >= 0, 0.5 * s, 0.0),
                 is_boundary=system.is_boundary, mass=mass, angle=motions[1].angle(t), n_media=19)
    forces, torques, energy, (i, j, _) = numpy_forces(scene, table)
    assert set(body[j]) == {-1, 0, 1}  # media, floor and wall contacts
    force = build_contact_force(system)
    assert force.getRotatingBodies() == [1]
    context = make_context(scene, force, "Reference")
    f, m, e = evaluate(context)
    assert relative_error(f, forces) < 1e-10
    assert relative_error(m, torques) < 1e-10
    assert abs(e - energy) < 1e-10 * energy
    serial_f, serial_m = compute_forces(system, system.positions, system.velocities, system.omega, t)
    assert relative_error(f, serial_f) < 1e-10
    assert relative_error(m, serial_m) < 1e-10


def test_invalid_input_names_the_field():
    force = DEMContactForce(2)
    with pytest.raises(openmm.OpenMMException, match="radius"):
        force.addParticle(-1.0, 0)
    with pytest.raises(openmm.OpenMMException, match="type"):
        force.addParticle(1.0, 2)
    with pytest.raises(openmm.OpenMMException, match="normal"):
        force.addParticle(1.0, 0, DEMContactForce.Boundary, 0, 0, 0.5, 0.5)
    force.addParticle(1.0, 0)
    system = openmm.System()
    system.addParticle(1.0)
    system.addParticle(1.0)
    system.addForce(force)
    with pytest.raises(openmm.OpenMMException, match="addParticle once for every particle"):
        openmm.Context(system, openmm.VerletIntegrator(1e-4), openmm.Platform.getPlatformByName("Reference"))


def test_ball_on_a_pin_of_arcs_is_hertz_on_a_cylinder():
    """Pins of radius rho = 4 mm, each cut into 8 arcs of its circle (kappa = -1/rho,
    a = pi rho / 8), and a ball at rest pressed into each by delta: mid-arc, exactly on a joint,
    just past one. Each ball touches one arc, with the force of a ball on a cylinder,
    F = 4/3 E* sqrt(R rho / (R + rho)) delta^(3/2) along the radius (Hertz; nothing moves, so no
    damping), whatever the cut."""
    from vibro_openmm.motion import MotionLaw
    from vibro_openmm.plugin import build_contact_force
    from vibro_openmm.system import DEMSystem

    r, rho, m, delta = 1.5, 4.0, 8, 3e-3
    angle = 2.0 * np.pi * np.arange(m) / m
    normal = np.column_stack([np.cos(angle), np.sin(angle)])
    at = np.array([0.3, np.pi / 8, 2.0, 5 * np.pi / 8 + 1e-9])
    radial = np.column_stack([np.cos(at), np.sin(at)])
    n = len(at)
    pin = np.column_stack([40.0 * np.arange(n), np.zeros(n)])
    balls = pin + (rho + r - delta) * radial
    points = np.repeat(pin, m, axis=0) + rho * np.tile(normal, (n, 1))
    total = n + n * m
    body = np.concatenate([np.full(n, -1), np.zeros(n * m, int)])
    table = make_table("hertz", "none", n_types=1)
    system = DEMSystem(
        positions=np.vstack([balls, points]), velocities=np.zeros((total, 2)),
        omega=np.zeros(total), radius=np.concatenate([np.full(n, r), np.zeros(n * m)]),
        mass=np.concatenate([np.full(n, 4.0 / 3.0 * np.pi * r ** 3 * DENSITY), np.ones(n * m)]),
        type=np.zeros(total, int), is_boundary=body >= 0, body=body,
        segment=np.where(body >= 0, np.arange(total), -1),
        body_frame=np.vstack([np.zeros((n, 2)), points]),
        normal_body=np.vstack([np.zeros((n, 2)), np.tile(normal, (n, 1))]), motions=[MotionLaw()],
        table=table, gravity=(0.0, 0.0),
        **arc_fields(np.concatenate([np.zeros(n), np.full(n * m, -1.0 / rho)]),
                     np.concatenate([np.zeros(n), np.full(n * m, np.pi * rho / m)])))
    scene = dict(pos=system.positions, vel=system.velocities, omega=system.omega,
                 radius=system.radius, type=system.type, body=body, segment=system.segment,
                 normal=system.normal_body, curvature=system.curvature,
                 half_length=np.concatenate([np.zeros(n), np.full(n * m, np.pi * rho / m)]),
                 mass=system.mass, is_boundary=system.is_boundary,
                 angle=0.0, n_media=n)
    context = make_context(scene, build_contact_force(system), "Reference")
    f, _, _ = evaluate(context)
    expected = 4.0 / 3.0 * table.e_star[0, 0] * np.sqrt(r * rho / (r + rho)) * delta ** 1.5
    np.testing.assert_allclose(f[:n], expected * radial, rtol=1e-9, atol=1e-9 * expected)
    _, _, _, (i, _, _) = numpy_forces(scene, table)
    assert len(i) == n  # one arc per ball
