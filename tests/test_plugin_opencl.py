"""Tests of the common CUDA/OpenCL kernel of DEMContactForce, run on OpenCL (PoCL on a CPU in CI).

The same tests run on CUDA with ``VIBRO_GPU_PLATFORM=CUDA python -m pytest tests/test_plugin_opencl.py``
(the environment variable names the OpenMM platform; default OpenCL).

Forces, torques and energies are compared with an independent NumPy evaluation: every pair of
particles (brute force) through :func:`vibro_openmm.contact.pair_forces` and, for media on boundary
arcs, :func:`vibro_openmm.contact.arc_pair_forces` (docs/model.md 2a). Events are compared with a NumPy transcription of
docs/model.md section 7 over the same sampled states, and with the Reference platform over a run.
Units: mm, ms, g.
"""

import os

import numpy as np
import openmm
import pytest

from vibro_openmm.contact import arc_pair_forces
from vibro_openmm.events import EVENT_FIELDS
from vibro_openmm.geometry.arcs import arc_lines, arc_reach
from vibro_openmm.plugin import DEMContactForce, KERNEL_LIBRARIES, LOAD_FAILURES, drain_events

from plugin_cases import (DENSITY, atom_order, contact_cutoff, evaluate, listing_force,
                          make_force, make_table, numpy_forces, random_scene, relative_error,
                          set_state)

PLATFORM_NAMES = [openmm.Platform.getPlatform(k).getName()
                  for k in range(openmm.Platform.getNumPlatforms())]
#: The platform under test.
GPU = os.environ.get("VIBRO_GPU_PLATFORM", "OpenCL")
pytestmark = pytest.mark.skipif(GPU not in PLATFORM_NAMES,
                                reason=f"no {GPU} platform (OpenCL: install pocl-opencl-icd)")

#: Mixed precision: positions with their correction, geometry and laws in double (docs/gpu.md).
MIXED = {"Precision": "mixed"}
DOUBLE = {"Precision": "double"}

def test_gpu_kernels_are_loaded():
    """The build made libVibroOpenMM<platform> and vibro_openmm loaded it."""
    assert any(f"libVibroOpenMM{GPU}." in path for path in KERNEL_LIBRARIES), \
        (KERNEL_LIBRARIES, LOAD_FAILURES)


def elastic_force(scene, table, cutoff):
    """CustomNonbondedForce with the elastic term of medium pairs (split mode): 2/5 k1 delta^5/2
    (Hertz family) or 1/2 k_n delta^2 (linear). Boundary particles get the flag m = 0."""
    if table.model.is_hertz:
        energy = "m1*m2*0.4*k1*delta^2.5; k1=4/3*estar(t1, t2)*sqrt(r1*r2/(r1+r2))"
        values = table.e_star
    else:
        energy = "m1*m2*0.5*kn(t1, t2)*delta^2"
        values = table.k_n
    f = openmm.CustomNonbondedForce(energy + "; delta=max(0, r1+r2-r)")
    f.addTabulatedFunction("estar" if table.model.is_hertz else "kn",
                           openmm.Discrete2DFunction(table.n_types, table.n_types,
                                                     values.ravel().tolist()))
    for name in ("r", "t", "m"):
        f.addPerParticleParameter(name)
    for k in range(len(scene["radius"])):
        medium = not scene["is_boundary"][k]
        f.addParticle([float(scene["radius"][k]), float(scene["type"][k]), 1.0 if medium else 0.0])
    f.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    f.setCutoffDistance(cutoff)
    return f


#: Unit roundoff of float32 (round to nearest).
U32 = 2.0 ** -24


def float32_elastic_bound(scene, table, pairs, scale):
    """Worst-case relative force error of :func:`elastic_force` in mixed precision, where OpenMM
    evaluates a CustomNonbondedForce in float32 from the float32 copies of the positions.

    Per media pair, the overlap delta = R_i + R_j - r carries the rounding of the positions,
    u (|x_i| + |x_j|) (u = 2^-24; 1.7e-6 mm at 29 mm from the origin, 1e-5 of a 0.17 mm overlap),
    plus that of the radii, of r = sqrt(dx^2 + dy^2) and of the subtraction, 8 u (R_i + R_j); the
    force |dF/d delta| times that, plus 8 u |F| for the expression's own arithmetic (pow, sqrt,
    products). Summed over each particle's pairs (mm, N); returned over ``scale`` (N).
    """
    i, j, p = pairs
    media = ~scene["is_boundary"][j]
    i, j, delta = i[media], j[media], p.delta[media]
    rad, pos, t = scene["radius"], scene["pos"], scene["type"]
    if table.model.is_hertz:
        k1 = 4.0 / 3.0 * table.e_star[t[i], t[j]] * np.sqrt(rad[i] * rad[j] / (rad[i] + rad[j]))
        force, slope = k1 * delta ** 1.5, 1.5 * k1 * np.sqrt(delta)
    else:
        force, slope = table.k_n[t[i], t[j]] * delta, table.k_n[t[i], t[j]]
    overlap_error = U32 * (np.linalg.norm(pos[i], axis=1) + np.linalg.norm(pos[j], axis=1)) \
        + 8.0 * U32 * (rad[i] + rad[j])
    pair_error = slope * overlap_error + 8.0 * U32 * force
    per_particle = np.bincount(i, pair_error, len(rad)) + np.bincount(j, pair_error, len(rad))
    return float(per_particle.max() / scale)


def make_context(scene, forces, properties, integrator=None, platform=GPU):
    system = openmm.System()
    for m in scene["mass"]:
        system.addParticle(float(m))
    for f in forces:
        system.addForce(f)
    context = openmm.Context(system, integrator or openmm.VerletIntegrator(1e-4),
                             openmm.Platform.getPlatformByName(platform), properties)
    set_state(context, scene)
    return context


@pytest.mark.parametrize("normal, tangential, rolling", [
    ("hertz", "none", "none"), ("hertz", "coulomb", "constant"),
    ("hertz_kuwabara_kono", "coulomb", "none"), ("hertz_kuwabara_kono", "none", "constant"),
    ("hertz_tsuji", "coulomb", "constant"), ("linear", "coulomb", "none"),
    ("linear", "none", "constant")])
@pytest.mark.parametrize("fused", [True, False])
def test_forces_torques_energy_match_numpy(normal, tangential, rolling, fused):
    table = make_table(normal, tangential, rolling)
    scene = random_scene(16, 14, seed=3)
    forces, torques, energy, pairs = numpy_forces(scene, table)
    assert len(pairs[0]) > 300 and np.count_nonzero(scene["is_boundary"][pairs[1]]) > 10
    cutoff = contact_cutoff(scene, pairs)
    extra = [] if fused else [elastic_force(scene, table, cutoff)]
    context = make_context(scene, [make_force(scene, table, cutoff, fused)] + extra, MIXED)
    f, t, e = evaluate(context)
    # Fused: the plugin computes every term from positions with their mixed-precision correction
    # (docs/gpu.md: 4e-8 measured; the target is 1e-5). Split: the elastic term is OpenMM's
    # CustomNonbondedForce, evaluated in float32 from float32 positions (1.0155e-5 on the H100 for
    # Kuwabara-Kono): bounded by that rounding instead.
    bound = 1e-5 if fused else float32_elastic_bound(scene, table, pairs, np.abs(forces).max())
    assert relative_error(f, forces) < bound
    assert relative_error(t, torques) < 1e-5
    assert abs(e - energy) < 1e-5 * abs(energy)


def test_reordered_atoms_keep_their_data():
    """Media of spread radii and two types (of one mass: OpenMM swaps only particles of equal System
    mass) in a shuffled order, beside a force with a cutoff: OpenMM sorts the media spatially (the
    DEMContactForce lets any two particles trade places), the per-particle data follow."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    scene = random_scene(20, 16, seed=11)
    scene["mass"][:scene["n_media"]] = scene["mass"][:scene["n_media"]].mean()
    forces, torques, _, pairs = numpy_forces(scene, table)
    rng = np.random.default_rng(5)
    perm = rng.permutation(scene["n_media"])
    swapped = {key: np.copy(value) for key, value in scene.items()}  # positions swapped among the media
    for key in ("pos", "vel", "omega"):
        swapped[key][:scene["n_media"]] = scene[key][perm]
    swapped_forces, swapped_torques, _, swapped_pairs = numpy_forces(swapped, table)
    cutoff = max(contact_cutoff(scene, pairs), contact_cutoff(swapped, swapped_pairs))
    force = make_force(scene, table, cutoff)
    n = len(scene["radius"])
    context = make_context(scene, [force, listing_force(n, cutoff)], MIXED)
    f, t, _ = evaluate(context)
    order = atom_order(context, n)
    assert not np.array_equal(order, np.arange(n))
    assert np.any(scene["radius"][order] != scene["radius"])  # media of unequal radii traded places
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5
    # Events name System indices: open the contacts at one sample, close them all at the next.
    context.setParameter(DEMContactForce.sampleTimeParameter(), 1.0)
    evaluate(context)
    apart = dict(scene, pos=scene["pos"] * 10.0)
    set_state(context, apart)
    context.setParameter(DEMContactForce.sampleTimeParameter(), 2.0)
    evaluate(context)
    i, j, _ = pairs
    boundary = scene["is_boundary"][j]
    touched = {}  # one contact per (medium, body), named by one of the segments it touches
    for medium, other in zip(i[boundary], j[boundary]):
        touched.setdefault((int(scene["body"][other]), int(medium)), set()).add(int(scene["segment"][other]))
    events = drain_events(force, context)
    assert sorted(zip(events["body"].tolist(), events["particle"].tolist())) == sorted(touched)
    assert all(int(seg) in touched[(int(b), int(p))]
               for seg, b, p in zip(events["segment"], events["body"], events["particle"]))
    # A new configuration is reordered again.
    set_state(context, swapped)
    f, t, _ = evaluate(context)
    assert relative_error(f, swapped_forces) < 1e-5 and relative_error(t, swapped_torques) < 1e-5


def test_split_of_cells_over_work_items_gives_identical_forces(monkeypatch):
    """Each atom's 5 half-shell cells split over 1, 2, 3 or 5 work items (docs/gpu.md): the
    fixed-point sums are exact, so forces and torques are bit for bit the same, and equal NumPy's."""
    table = make_table("hertz_tsuji", "coulomb", "constant")
    scene = random_scene(16, 14, seed=4)
    forces, torques, energy, pairs = numpy_forces(scene, table)
    cutoff = contact_cutoff(scene, pairs)
    results = []
    for split in (1, 2, 3, 5):
        monkeypatch.setenv("VIBRO_DEM_THREADS_PER_PARTICLE", str(split))
        results.append(evaluate(make_context(scene, [make_force(scene, table, cutoff)], MIXED)))
    for f, t, e in results:
        np.testing.assert_array_equal(f, results[0][0])
        np.testing.assert_array_equal(t, results[0][1])
        assert abs(e - energy) < 1e-5 * abs(energy)
    assert relative_error(results[0][0], forces) < 1e-5
    assert relative_error(results[0][1], torques) < 1e-5
    for bad in ("6", "2x", ""):
        monkeypatch.setenv("VIBRO_DEM_THREADS_PER_PARTICLE", bad)
        with pytest.raises(openmm.OpenMMException,
                           match=f"VIBRO_DEM_THREADS_PER_PARTICLE is '{bad}'; it must be an integer"):
            evaluate(make_context(scene, [make_force(scene, table, cutoff)], MIXED))


def test_cell_lists_shared_by_far_cells():
    """Three copies of a scene 1,024 cells apart in x and in y: the torus of cell lists (at most
    16 N = 2^14 lists here, so far fewer columns and rows than the extent has cells) puts every cell
    of a copy in the same list as the matching cells of the others. The distance test must reject
    those atoms: each copy gets the forces NumPy gives it."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    scene = random_scene(14, 12, seed=5)
    _, _, _, pairs = numpy_forces(scene, table)
    cutoff = contact_cutoff(scene, pairs)
    media_radius = scene["radius"][:scene["n_media"]].max()
    cell = 1.01 * max(cutoff * (1 + 1e-4) + 1e-4, 2.002 * media_radius)  # docs/gpu.md
    shifts = 1024 * cell * np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    n = scene["n_media"]
    copies = {}
    for key in ("pos", "vel", "omega", "radius", "type", "body", "normal", "curvature", "half_length",
                "is_boundary", "mass"):
        values = [scene[key] + shift if key == "pos" else scene[key] for shift in shifts]
        copies[key] = np.concatenate([v[:n] for v in values] + [v[n:] for v in values])
    copies["segment"] = np.where(copies["body"] >= 0, np.arange(len(copies["body"])), -1)
    tiled = dict(copies, angle=scene["angle"], n_media=3 * n)
    forces, torques, energy, _ = numpy_forces(tiled, table)
    f, t, e = evaluate(make_context(tiled, [make_force(tiled, table, cutoff)], MIXED))
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5
    assert abs(e - energy) < 1e-5 * abs(energy)


def test_more_chunks_than_work_groups():
    """A scene with more work items than the platform's launch has (6 work groups of 128 per
    multiprocessor: 101,376 on an H100; a few thousand on PoCL): the work groups take the chunks
    left after their first on demand (docs/gpu.md). Every atom is computed once: the forces are
    the CPU platform's (tested against NumPy in tests/test_plugin.py)."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    side = 330 if GPU == "CUDA" else 60
    scene = random_scene(side, side, seed=11)
    cutoff = 2.5
    f, t, e = evaluate(make_context(scene, [make_force(scene, table, cutoff)], MIXED))
    forces, torques, energy = evaluate(make_context(scene, [make_force(scene, table, cutoff)], {},
                                                    platform="CPU"))
    assert np.count_nonzero(np.abs(forces).sum(axis=1)) > 0.9 * scene["n_media"]
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5
    assert abs(e - energy) < 1e-5 * abs(energy)


@pytest.mark.parametrize("shift", [(7000.0, -3000.0), (-250.0, 40000.0)])
def test_cells_far_from_the_origin(shift):
    """The same scene moved far from the origin (negative cell indices, large ones): the cell list
    finds the same contacts, and the mixed-precision geometry keeps the forces."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    scene = random_scene(14, 12, seed=9)
    forces, torques, _, pairs = numpy_forces(scene, table)
    cutoff = contact_cutoff(scene, pairs)
    moved = dict(scene, pos=scene["pos"] + np.asarray(shift))
    f, t, _ = evaluate(make_context(moved, [make_force(moved, table, cutoff)], MIXED))
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5


def test_newton_third_law_and_angular_momentum():
    table = make_table("hertz_tsuji", "coulomb", "constant")
    scene = random_scene(18, 15, seed=21, boundaries=False)
    _, _, _, pairs = numpy_forces(scene, table)
    context = make_context(scene, [make_force(scene, table, contact_cutoff(scene, pairs))], DOUBLE)
    f, t, _ = evaluate(context)
    scale = np.abs(f).max()
    assert np.abs(f.sum(axis=0)).max() < 1e-9 * scale * len(f)
    x, y = scene["pos"][:, 0], scene["pos"][:, 1]
    total_torque = np.sum(x * f[:, 1] - y * f[:, 0] + t)
    assert abs(total_torque) < 1e-9 * scale * np.abs(scene["pos"]).max() * len(f)


def test_update_parameters_in_context():
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    scene = random_scene(12, 10, seed=4)
    _, _, _, pairs = numpy_forces(scene, table)
    force = make_force(scene, table, contact_cutoff(scene, pairs))
    context = make_context(scene, [force], MIXED)
    evaluate(context)
    table.mu[:] *= 0.5
    table.e_star[:] *= 1.3
    for a in range(table.n_types):
        for c in range(a, table.n_types):
            force.setPairParameters(a, c, table.e_star[a, c], table.damping[a, c],
                                    table.k_n[a, c], table.mu[a, c], table.gamma_t[a, c],
                                    table.mu_r[a, c])
    force.updateParametersInContext(context)
    forces, torques, _, _ = numpy_forces(scene, table)
    f, t, _ = evaluate(context)
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5


# ---------------------------------------------------------------------------------------------
# Events


def impact_scene(normal_angle=0.0):
    """One ball above one convex floor arc (curvature -1/49 per mm, 4 mm long; body 0), normal
    (sin a, cos a)."""
    return dict(pos=np.array([[0.2, 1.5], [0.0, 0.0]]), vel=np.zeros((2, 2)), omega=np.zeros(2),
                radius=np.array([1.0, arc_reach(*arc_lines(-1.0 / 49.0, 2.0), -1.0 / 49.0, 1.0)]),
                type=np.array([0, 0]),
                body=np.array([-1, 0]), segment=np.array([-1, 7]),
                normal=np.array([[0.0, 0.0], [np.sin(normal_angle), np.cos(normal_angle)]]),
                curvature=np.array([0.0, -1.0 / 49.0]), half_length=np.array([0.0, 2.0]),
                is_boundary=np.array([False, True]), mass=np.array([4 / 3 * np.pi * DENSITY, 1.0]),
                angle=0.0, n_media=1)


def trajectory(steps, dt):
    """Prescribed states of the ball: it moves down and sideways through the floor and back up
    (a parabola in y), spinning; the floor moves sideways. Returns per step (pos, vel, omega)."""
    t = np.arange(steps) * dt
    period = steps * dt
    y = 0.987 - 0.006 * np.sin(np.pi * t / period)
    vy = -0.006 * np.pi / period * np.cos(np.pi * t / period)
    x = 0.2 + 0.3 * t
    return [(np.array([[x[k], y[k]], [0.05 * t[k], 0.0]]),
             np.array([[0.3, vy[k]], [0.05, 0.0]]), np.array([2.0 - 0.5 * t[k], 0.0]))
            for k in range(steps)]


def numpy_events(scene, table, states, times):
    """docs/model.md section 7 over the given states (one contact: ball 0, segment particle 1)."""
    events, open_contact, last = [], None, None
    for (pos, vel, omega), time in zip(states, times):
        d = pos[0] - pos[1]
        p = arc_pair_forces(table, [d[0]], [d[1]], vel[:1], [omega[0]], vel[1:], [omega[1]],
                            scene["normal"][1:], scene["curvature"][1:],
                            *arc_lines(scene["curvature"][1:], scene["half_length"][1:]),
                            [1.0], [1.0 / scene["mass"][0]], [0], [0])
        dt = 0.0 if last is None else time - last
        last = time
        if p.delta[0] > 0:
            fn, ft, un, ut, delta = p.fn[0], p.ft[0], p.u_n[0], p.u_t[0], p.delta[0]
            if open_contact is None:
                open_contact = dict(t_start=time, v_n=-un, v_t=ut, f_max=fn, delta_max=delta,
                                    w_n=0.0, w_t=0.0, n=1)
            else:
                c = open_contact
                c["f_max"], c["delta_max"] = max(c["f_max"], fn), max(c["delta_max"], delta)
                c["w_n"] += fn * (-un) * dt
                c["w_t"] += abs(ft * ut) * dt
                c["n"] += 1
        elif open_contact is not None:
            c = open_contact
            events.append(dict(segment=7, body=0, particle=0, duration=c["n"] * dt, **{
                k: c[k] for k in ("t_start", "v_n", "v_t", "f_max", "delta_max", "w_n", "w_t")}))
            open_contact = None
    return events


@pytest.mark.parametrize("normal", ["hertz_kuwabara_kono", "linear"])
def test_single_impact_event_matches_numpy(normal):
    """A contact sampled over k steps gives one event, equal to the NumPy values within 1e-6;
    evaluating the forces several times per step samples once."""
    table = make_table(normal, "coulomb", "none", n_types=1)
    scene = impact_scene(normal_angle=0.1)
    dt, steps = 2e-3, 60
    states = trajectory(steps, dt)
    times = 10.0 + dt * np.arange(steps)
    expected = numpy_events(scene, table, states, times)
    assert len(expected) == 1 and 10 < expected[0]["duration"] / dt < steps - 5
    force = make_force(scene, table, 1.5)
    context = make_context(scene, [force], DOUBLE)
    for (pos, vel, omega), time in zip(states, times):
        context.setPositions(np.column_stack([pos, np.zeros(2)]))
        context.setVelocities(np.column_stack([vel, omega]))
        context.setParameter(DEMContactForce.sampleTimeParameter(), time)
        for _ in range(3):  # e.g. the evaluations of a predictor-corrector step
            context.getState(getForces=True)
    events = drain_events(force, context)
    assert len(events) == 1
    for name in EVENT_FIELDS:
        assert events[0][name] == pytest.approx(expected[0][name], rel=1e-6, abs=1e-12), name
    assert len(drain_events(force, context)) == 0


def drop_scene(n_balls):
    """Balls in a row above a floor of segments, falling at different speeds, spinning."""
    floor_x = np.arange(-2.0, 2.0 * n_balls + 2.0, 1.6)
    m = len(floor_x)
    x = 2.0 * np.arange(n_balls) + 0.3
    pos = np.vstack([np.column_stack([x, np.full(n_balls, 1.02)]),
                     np.column_stack([floor_x, np.zeros(m)])])
    total = n_balls + m
    vel = np.zeros((total, 2))
    vel[:n_balls, 1] = -np.linspace(0.3, 0.8, n_balls)
    vel[:n_balls, 0] = np.linspace(-0.2, 0.2, n_balls)
    omega = np.zeros(total)
    omega[:n_balls] = np.linspace(-0.3, 0.3, n_balls)
    is_boundary = np.arange(total) >= n_balls
    radius = np.where(is_boundary, 0.8, 1.0)  # flat arcs 1.6 mm long: their reach is 0.8 mm
    return dict(pos=pos, vel=vel, omega=omega, radius=radius, type=np.zeros(total, int),
                curvature=np.zeros(total), half_length=np.where(is_boundary, 0.8, 0.0),
                body=np.where(is_boundary, 0, -1),
                segment=np.where(is_boundary, np.arange(total) - n_balls, -1),
                normal=np.where(is_boundary[:, None], [0.0, 1.0], 0.0), is_boundary=is_boundary,
                mass=np.where(is_boundary, 1.0, 4 / 3 * np.pi * DENSITY), angle=0.0,
                n_media=n_balls)


def dem_integrator(scene, dt):
    """Velocity Verlet over (x, y, rotation) with the kinematic floor held fixed; sets the sample
    time once per step, after the position update."""
    integrator = openmm.CustomIntegrator(dt)
    integrator.addGlobalVariable("t", 0.0)
    integrator.addPerDofVariable("inv", 0.0)
    integrator.addPerDofVariable("move", 0.0)
    inertia = 0.4 * scene["mass"] * scene["radius"] ** 2
    inv = np.column_stack([1 / scene["mass"], 1 / scene["mass"], 1 / inertia])
    inv[scene["is_boundary"]] = 0.0
    move = np.column_stack([np.ones(len(inv)), np.ones(len(inv)), np.zeros(len(inv))])
    move[scene["is_boundary"]] = 0.0
    integrator.addComputePerDof("v", "v+0.5*dt*f*inv")
    integrator.addComputePerDof("x", "x+dt*v*move")
    integrator.addComputeGlobal("t", "t+dt")
    integrator.addComputeGlobal(DEMContactForce.sampleTimeParameter(), "t")
    integrator.addComputePerDof("v", "v+0.5*dt*f*inv")
    return integrator, inv, move


def run_drop(platform, properties, steps, checkpoint_at=None):
    """Run the drop scene; optionally move the open-contact state to a fresh context mid-run."""
    scene = drop_scene(6)
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant", n_types=1)

    def new_context():
        integrator, inv, move = dem_integrator(scene, 2e-4)
        force = make_force(scene, table, 1.4)
        system = openmm.System()
        for m in scene["mass"]:
            system.addParticle(float(m))
        system.addForce(force)
        context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform),
                                 properties)
        integrator.setPerDofVariableByName("inv", inv.tolist())
        integrator.setPerDofVariableByName("move", move.tolist())
        return context, force, integrator

    context, force, integrator = new_context()
    set_state(context, scene)
    events = []
    if checkpoint_at is not None:
        integrator.step(checkpoint_at)
        contact_state = force.getContactState(context)
        assert len(contact_state) > DEMContactForce.NumContactStateHeader  # contacts are open
        state = context.getState(getPositions=True, getVelocities=True)
        events.append(drain_events(force, context))
        t = integrator.getGlobalVariableByName("t")
        context, force, integrator = new_context()
        context.setPositions(state.getPositions())
        context.setVelocities(state.getVelocities())
        integrator.setGlobalVariableByName("t", t)
        context.setParameter(DEMContactForce.sampleTimeParameter(), t)
        force.setContactState(context, contact_state)
        steps -= checkpoint_at
    for _ in range(4):
        integrator.step(steps // 4)
        events.append(drain_events(force, context))
    return np.concatenate(events)


def test_run_events_match_reference_and_survive_checkpoint():
    """Balls bouncing on a floor: the GPU events equal the Reference platform's (an independent
    implementation), and moving the open-contact state to a new context mid-contact changes nothing."""
    reference = run_drop("Reference", {}, 800)
    assert len(reference) >= 6
    for events in (run_drop(GPU, DOUBLE, 800), run_drop(GPU, DOUBLE, 800, 300)):
        assert len(events) == len(reference)
        for name in EVENT_FIELDS:
            np.testing.assert_allclose(events[name], reference[name], rtol=1e-6, atol=1e-12,
                                       err_msg=name)


def test_full_event_buffer_loses_nothing():
    """More finished events between two drains than the device buffer holds (4096): the contacts
    that do not fit wait on the device and come with the same drain, in sample order."""
    n = 300
    x = 3.0 * np.arange(n)
    scene = dict(pos=np.vstack([np.column_stack([x, np.full(n, 0.999)]),
                                np.column_stack([x, np.zeros(n)])]),
                 vel=np.zeros((2 * n, 2)), omega=np.zeros(2 * n),
                 radius=np.ones(2 * n), type=np.zeros(2 * n, int),
                 curvature=np.zeros(2 * n), half_length=np.concatenate([np.zeros(n), np.ones(n)]),
                 body=np.concatenate([np.full(n, -1), np.zeros(n, int)]),
                 segment=np.concatenate([np.full(n, -1), np.arange(n)]),
                 normal=np.vstack([np.zeros((n, 2)), np.tile([0.0, 1.0], (n, 1))]),
                 is_boundary=np.arange(2 * n) >= n, angle=0.0, n_media=n,
                 mass=np.concatenate([np.full(n, 4 / 3 * np.pi * DENSITY), np.ones(n)]))
    table = make_table("hertz", "none", "none", n_types=1)
    force = make_force(scene, table, 1.5)
    context = make_context(scene, [force], MIXED)
    touching, apart = scene["pos"], scene["pos"] + np.where(scene["is_boundary"][:, None], 0.0,
                                                              [0.0, 0.1])
    cycles = 15  # 15 * 300 = 4500 events
    for k in range(2 * cycles):
        context.setPositions(np.column_stack([touching if k % 2 == 0 else apart, np.zeros(2 * n)]))
        context.setParameter(DEMContactForce.sampleTimeParameter(), 0.5 * k)
        evaluate(context)
    events = drain_events(force, context)
    assert len(events) == cycles * n
    np.testing.assert_array_equal(events["t_start"], np.repeat(np.arange(cycles) * 1.0, n))
    np.testing.assert_array_equal(events["segment"], np.tile(np.arange(n), cycles))
    np.testing.assert_array_equal(events["particle"], np.tile(np.arange(n), cycles))
    np.testing.assert_allclose(events["duration"], 0.5)
    np.testing.assert_allclose(events["delta_max"], 1e-3, rtol=1e-6)


@pytest.mark.parametrize("group", [0, 1])
def test_split_mode_other_cutoff(group):
    """The force keeps its own cell list: a CustomNonbondedForce of another cutoff may share its
    force group (OpenMM's neighbour list allows one cutoff per group, which bound the force while
    it walked that list) or sit in another, with the same forces."""
    table = make_table("hertz", "coulomb", "none")
    scene = random_scene(8, 6, seed=2)
    forces, torques, _, pairs = numpy_forces(scene, table)
    cutoff = contact_cutoff(scene, pairs)
    cnb = elastic_force(scene, table, 2.3)
    cnb.setForceGroup(group)
    context = make_context(scene, [make_force(scene, table, cutoff, False), cnb], MIXED)
    f, t, _ = evaluate(context)
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5


def test_repeated_evaluation_samples_once():
    """Another force's neighbour list overflows (a CustomNonbondedForce of zero energy and a cutoff
    far larger than the contacts); OpenMM enlarges it and repeats the whole evaluation: the forces
    are right and the sample is taken once."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "none")
    scene = random_scene(40, 40, seed=8)
    forces, torques, _, pairs = numpy_forces(scene, table)
    force = make_force(scene, table, contact_cutoff(scene, pairs))
    context = make_context(scene, [force, listing_force(len(scene["radius"]), 60.0)], MIXED)
    context.setParameter(DEMContactForce.sampleTimeParameter(), 1.0)
    f, t, _ = evaluate(context)
    assert relative_error(f, forces) < 1e-5 and relative_error(t, torques) < 1e-5
    set_state(context, dict(scene, pos=scene["pos"] * 10.0))
    context.setParameter(DEMContactForce.sampleTimeParameter(), 2.0)
    evaluate(context)
    events = drain_events(force, context)
    i, j, p = pairs
    boundary = scene["is_boundary"][j]
    # one contact per (medium, body), its force the magnitude of the summed normal force vectors
    keys = i[boundary] * (scene["body"].max() + 1) + scene["body"][j[boundary]]
    unique, rows = np.unique(keys, return_inverse=True)
    fx = np.bincount(rows, weights=p.fn[boundary] * p.nx[boundary])
    fy = np.bincount(rows, weights=p.fn[boundary] * p.ny[boundary])
    assert len(events) == len(unique) > 20
    np.testing.assert_array_equal(events["t_start"], 1.0)
    np.testing.assert_allclose(np.sort(events["f_max"]), np.sort(np.hypot(fx, fy)), rtol=1e-6)


@pytest.mark.parametrize("velocity_first", [True, False])
def test_velocity_update_before_force_use(velocity_first):
    """OpenMM's common CustomIntegrator merges consecutive per-DOF steps into one kernel and
    evaluates the forces before that kernel: a velocity update merged with a step that reads f is
    not seen by this velocity-dependent force. Updating v before the last x update of a block
    (which invalidates the forces) gives the Reference platform's forces (docs/gpu.md)."""
    table = make_table("hertz_kuwabara_kono", "coulomb", "none", n_types=1)
    scene = impact_scene()
    scene["pos"][0, 1] = 0.999
    results = []
    for platform, properties in (("Reference", {}), (GPU, DOUBLE)):
        integrator = openmm.CustomIntegrator(1e-4)
        integrator.addPerDofVariable("a", 0.0)
        steps = [("v", "v+1"), ("x", "x+0*dt")]
        for variable, expression in (steps if velocity_first else steps[::-1]):
            integrator.addComputePerDof(variable, expression)
        integrator.addComputePerDof("a", "f")
        system = openmm.System()
        for m in scene["mass"]:
            system.addParticle(float(m))
        system.addForce(make_force(scene, table, 1.5))
        context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform),
                                 properties)
        set_state(context, scene)
        integrator.step(1)
        results.append(np.array(integrator.getPerDofVariableByName("a"))[0])
    matches = np.allclose(results[1], results[0], rtol=1e-9, atol=1e-9)
    assert matches == velocity_first, results
