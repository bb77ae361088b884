"""Tests of the OpenMM engine against the serial engine, an ODE solver and hand-written schemes.

References: :class:`vibro_openmm.serial.SerialEngine` (independent NumPy engine), scipy's DOP853 on
the 1-D ball-on-wall equation, and the midpoint/ABM4 formulas written out below. Units: mm, ms, g.
"""

import numpy as np
import openmm
import pytest
from scipy.integrate import solve_ivp

from engine_cases import (ELASTIC_MODEL, FRICTION_MODEL, RADIUS, SOFT, STEEL, arc_fields,
                          media_system, pair_table, sphere_mass, vibrating_box)
from vibro_openmm.contact import hertz_stiffness
from vibro_openmm.engine import (GuardError, OpenMMEngine, build_system, choose_platform,
                                 load_checkpoint, save_checkpoint)
from vibro_openmm.engine.integrators import AB, AM
from vibro_openmm.errors import UserError
from vibro_openmm.motion import Harmonic, MotionLaw
from vibro_openmm.serial import SerialEngine
from vibro_openmm.system import DEMSystem

SCHEMES = ("abm4_pece", "abm4_pec", "verlet")


def _opencl_kernels():
    from vibro_openmm import plugin
    names = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]
    return "OpenCL" in names and any("OpenCL" in path for path in plugin.KERNEL_LIBRARIES)


def _cuda_available():
    from vibro_openmm import plugin
    names = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]
    return "CUDA" in names and any("CUDA" in path for path in plugin.KERNEL_LIBRARIES)


def platform_marks(name):
    """OpenCL is skipped without OpenMM's OpenCL platform or the plugin's kernel (CI installs PoCL
    and allows no skip, tests/conftest.py), CUDA where there is no CUDA device (run on the H100,
    see benchmarks/README.md); Reference and CPU always run."""
    if name == "OpenCL":
        return pytest.mark.skipif(not _opencl_kernels(), reason="no OpenCL platform with the "
                                  "plugin's OpenCL kernel (install pocl-opencl-icd)")
    if name == "CUDA":
        return pytest.mark.skipif(not _cuda_available(),
                                  reason="no CUDA platform with the plugin's CUDA kernel")
    return ()


def platform_params():
    """(platform, tolerance of :func:`relative_error`) parameters: Reference (1e-9), CPU, OpenCL
    and CUDA (1e-4)."""
    return [pytest.param(name, tolerance, marks=platform_marks(name))
            for name, tolerance in (("Reference", 1e-9), ("CPU", 1e-4), ("OpenCL", 1e-4),
                                    ("CUDA", 1e-4))]


def relative_error(a, b):
    """max |a - b| / max |b|: the error of ``a`` relative to the reference ``b``."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def friction_box():
    """100 soft balls, friction, rolling, spins, in a box vibrating elliptically and rocking."""
    return vibrating_box(100, SOFT, FRICTION_MODEL, restitution=0.7, friction=0.4, speed=0.5,
                         spin=0.3, gap=0.02, fill=0.97)


# ------------------------------------------------------------------------------------------
# trajectories


@pytest.mark.parametrize("platform,tolerance", platform_params())
@pytest.mark.parametrize("scheme", SCHEMES)
def test_friction_box_matches_serial(scheme, platform, tolerance):
    system = friction_box()
    serial = SerialEngine(system, scheme)
    engine = OpenMMEngine(system, scheme, platform=platform)
    serial.step(200)
    engine.step(200)
    n = system.n_media
    assert np.max(np.abs(serial.omega[:n] - system.omega[:n])) > 0.1  # friction spun the balls
    assert engine.time == pytest.approx(serial.time, rel=1e-14)
    assert relative_error(engine.positions, serial.positions) < tolerance
    assert relative_error(engine.velocities, serial.velocities) < tolerance
    assert relative_error(engine.omega, serial.omega) < tolerance
    assert relative_error(engine.angle, serial.angle) < tolerance
    assert engine.kinetic_energy() == pytest.approx(serial.kinetic_energy(), rel=tolerance)
    serial.step(200)            # long enough for contacts with the walls to end
    engine.step(200)
    a, b = engine.drain_events(), serial.drain_events()
    assert len(a) == len(b) > 0
    if platform == "Reference":
        a.sort(order=["particle", "segment"])
        b.sort(order=["particle", "segment"])
        for name in a.dtype.names:  # the trajectories part to 1e-7 in 400 chaotic steps
            np.testing.assert_allclose(a[name], b[name], rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize("platform,tolerance", [("Reference", 1e-9), ("CPU", 1e-3),
                                                pytest.param("OpenCL", 1e-4,
                                                             marks=platform_marks("OpenCL"))])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_elastic_bed_stock_openmm_matches_serial(scheme, platform, tolerance):
    """Frictionless elastic media alone: the CustomNonbondedForce, no plugin force. The CPU
    platform computes it in single precision (1e-4 after 200 chaotic steps: tolerance 1e-3)."""
    rng = np.random.default_rng(3)
    pitch = 2.01 * RADIUS
    xy = np.array([(i, j) for i in range(8) for j in range(8)], float) * pitch
    table = pair_table(STEEL, ELASTIC_MODEL)
    system = media_system(xy, rng.normal(0, 1.0, (64, 2)), table, STEEL, gravity=(0, -9.8e-3),
                          drag=(0.01, 0.0))
    built = build_system(system)
    assert built.contact_force is None and built.elastic_force is not None
    serial = SerialEngine(system, scheme)
    engine = OpenMMEngine(system, scheme, platform=platform)
    serial.step(200)
    engine.step(200)
    assert serial.elastic_energy() > 0
    assert relative_error(engine.positions, serial.positions) < tolerance
    assert relative_error(engine.velocities, serial.velocities) < tolerance
    assert engine.elastic_energy() == pytest.approx(serial.elastic_energy(), rel=10 * tolerance,
                                                    abs=1e-12)


def test_kinetic_energy_counts_spins():
    system = friction_box()
    engine = OpenMMEngine(system, "verlet", platform="Reference")
    n = system.n_media
    expected = 0.5 * np.sum(system.mass[:n] * np.sum(system.velocities[:n] ** 2, axis=1)) \
        + 0.5 * np.sum(system.inertia[:n] * system.omega[:n] ** 2)
    assert engine.kinetic_energy() == pytest.approx(expected, rel=1e-13)


# ------------------------------------------------------------------------------------------
# statistics


@pytest.mark.parametrize("platform", [pytest.param(name, marks=platform_marks(name))
                                      for name in ("CPU", "OpenCL", "CUDA")])
def test_vibrating_bed_statistics_match_serial(platform):
    """500 soft balls in a box vibrating at 50 Hz around a fixed part, 0.1 s, dt ~ 5 us, on the
    CPU, OpenCL and CUDA platforms (Reference: its trajectory agrees to 1e-9, above).

    The two engines follow the same trajectory to rounding for a while, then diverge (the bed is
    chaotic), so their statistics differ by sampling noise: a few hundred impacts on the part
    give a mean speed with a standard error of 4-5%. Each quantity must agree within 5% or within
    2.5 combined standard errors, whichever is larger (Poisson for counts).
    """
    motion = MotionLaw(translation=(Harmonic(0.05, (0.0, 0.5)),))
    system = vibrating_box(500, SOFT, FRICTION_MODEL, restitution=0.7, friction=0.4, speed=0.3,
                           gap=0.05, fill=0.8, part=10.0, motion=motion)
    engines = {"serial": SerialEngine(system, "verlet"),
               "openmm": OpenMMEngine(system, "verlet", platform=platform)}
    assert 4e-3 < engines["openmm"].dt < 6e-3
    events = {"openmm": engines["openmm"].run_blocks(100.0, block_steps=5000)}
    engines["serial"].run(100.0)
    events["serial"] = engines["serial"].drain_events()
    for b in (0, 1):
        a, s = (events[k][events[k]["body"] == b] for k in ("openmm", "serial"))
        assert len(s) > 200
        count_tol = max(0.05, 2.5 * np.sqrt(1.0 / len(a) + 1.0 / len(s)))
        assert len(a) == pytest.approx(len(s), rel=count_tol)
        sem = np.hypot(a["v_n"].std() / np.sqrt(len(a)), s["v_n"].std() / np.sqrt(len(s)))
        assert abs(a["v_n"].mean() - s["v_n"].mean()) <= max(0.05 * s["v_n"].mean(), 2.5 * sem)


# ------------------------------------------------------------------------------------------
# start-up and order: a ball resting on a flat wall under strong gravity, always in contact


G_STRONG = 100 * 9.80665e-3


def ball_on_wall(lift=1.5):
    """Ball on a flat wall arc, at rest with overlap ``lift`` times the static one."""
    table = pair_table(SOFT, ELASTIC_MODEL)
    m = sphere_mass(RADIUS, SOFT.density)
    k1 = hertz_stiffness(table.e_star[0, 0], RADIUS)  # a ball on a flat wall: R* = R
    static = (m * G_STRONG / k1) ** (2 / 3)
    system = DEMSystem(positions=[(0, RADIUS - lift * static), (0, 0)], velocities=np.zeros((2, 2)),
                       omega=np.zeros(2), radius=[RADIUS, 0.0], mass=[m, m], type=[0, 0],
                       is_boundary=[False, True], body=[-1, 0], segment=[-1, 0],
                       body_frame=np.zeros((2, 2)), normal_body=[(0, 0), (0, 1)],
                       **arc_fields([0.0, 0.0], [0.0, 5 * RADIUS]),
                       motions=[MotionLaw()], table=table, gravity=(0, -G_STRONG))
    period = 2 * np.pi / np.sqrt(1.5 * k1 * static ** 0.5 / m)
    accel = lambda y: k1 * max(RADIUS - y, 0.0) ** 1.5 / m - G_STRONG  # noqa: E731
    return system, period, accel


def _exact(accel, y0, times):
    sol = solve_ivp(lambda t, s: [s[1], accel(s[0])], (0, times[-1]), [y0, 0.0], t_eval=times,
                    method="DOP853", rtol=1e-13, atol=1e-15)
    return sol.y


@pytest.mark.parametrize("mode", ["pece", "pec"])
def test_startup_midpoint_then_adams(mode):
    """Steps 1-3 are the explicit midpoint method; step 4 on is ABM4 (hand-written here)."""
    system, period, accel = ball_on_wall()
    h = period / 40
    engine = OpenMMEngine(system, f"abm4_{mode}", dt=h, platform="Reference",
                          allow_unstable=True)  # a resting contact, stable at this dt
    f = lambda w: np.array([w[1], accel(w[0])])  # noqa: E731
    v_scale = abs(accel(system.positions[0, 1])) * period / (2 * np.pi)
    w = np.array([system.positions[0, 1], 0.0])
    history = []
    for k in range(8):
        if k < 3:
            f0 = f(w)
            history.insert(0, f0)
            w = w + h * f(w + 0.5 * h * f0)
        else:
            if k == 3:
                history.insert(0, f(w))
            predicted = w + h * sum(c * g for c, g in zip(AB, history))
            f_pred = f(predicted)
            w = w + h * (AM[0] * f_pred + sum(c * g for c, g in zip(AM[1:], history)))
            history = [f(w) if mode == "pece" else f_pred] + history[:3]
        engine.step(1)
        # the overlap is R + R_b - |r - c| with R_b = 1e4 R: rounding of 1e-10 of it
        np.testing.assert_allclose(engine.positions[0, 1], w[0], rtol=1e-12)
        np.testing.assert_allclose(engine.velocities[0, 1], w[1], rtol=0, atol=1e-9 * v_scale)


@pytest.mark.parametrize("scheme,order", [("abm4_pece", 4.0), ("abm4_pec", 4.0), ("verlet", 2.0)])
def test_convergence_order(scheme, order):
    """Error of y after two periods against DOP853. ABM4 is started from exact values (its own
    order); the midpoint start-up's O(h^3) error would cap the global order at 3."""
    system, period, accel = ball_on_wall()
    y0 = system.positions[0, 1]
    errors = []
    for n in (40, 80, 160):
        h = period / n
        engine = OpenMMEngine(system, scheme, dt=h, platform="Reference",
                              allow_unstable=True)  # the dt sweep of a resting contact
        start = 0
        if scheme != "verlet":
            ys, vs = _exact(accel, y0, np.arange(4) * h)
            integrator = engine.integrator
            for name, values in (("a", [accel(y) for y in ys]), ("u", vs)):
                for k in range(3):
                    integrator.setPerDofVariableByName(
                        f"{name}{k}", [openmm.Vec3(0, values[2 - k], 0), openmm.Vec3(0, 0, 0)])
            engine.context.setPositions([(0, ys[3], 0), (0, 0, 0)])
            engine.context.setVelocities([(0, vs[3], 0), (0, 0, 0)])
            integrator.setGlobalVariableByName("nstep", 3)
            integrator.setGlobalVariableByName("t", 3 * h)
            start = 3
        engine.step(2 * n - start)
        exact = _exact(accel, y0, [engine.time])[0, -1]
        errors.append(abs(engine.positions[0, 1] - exact))
    measured = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(measured - order) < 0.75), measured  # ABM4: 4.6 before the asymptote


def test_midpoint_startup_caps_global_order_at_three():
    system, period, accel = ball_on_wall()
    errors = []
    for n in (80, 160, 320):
        engine = OpenMMEngine(system, "abm4_pece", dt=period / n, platform="Reference")
        engine.step(2 * n)
        exact = _exact(accel, system.positions[0, 1], [engine.time])[0, -1]
        errors.append(abs(engine.positions[0, 1] - exact))
    measured = np.log2(errors[-2] / errors[-1])
    assert 2.8 < measured < 3.6


# ------------------------------------------------------------------------------------------
# restart


@pytest.mark.parametrize("scheme", SCHEMES)
def test_restart_is_bit_identical_on_reference(scheme, tmp_path):
    system = friction_box()
    whole = OpenMMEngine(system, scheme, platform="Reference")
    whole.step(400)             # long enough for contacts with the walls to end
    events_whole = whole.drain_events()
    first = OpenMMEngine(system, scheme, platform="Reference")
    first.step(2)
    first.step(198)
    path = tmp_path / "state.h5"
    save_checkpoint(path, first.get_state())    # holds the open contacts and the undrained events
    resumed = OpenMMEngine(system, scheme, platform="Reference")
    resumed.set_state(load_checkpoint(path))
    resumed.step(200)
    events = resumed.drain_events()
    assert resumed.time == whole.time
    for name in ("positions", "velocities", "omega", "angle"):
        assert np.array_equal(getattr(resumed, name), getattr(whole, name)), name
    assert len(events) == len(events_whole) > 0
    for name in events.dtype.names:
        assert np.array_equal(np.sort(events[name]), np.sort(events_whole[name])), name


def test_restart_inside_startup_is_bit_identical():
    system = friction_box()
    whole = OpenMMEngine(system, "abm4_pece", platform="Reference")
    whole.step(6)
    part = OpenMMEngine(system, "abm4_pece", platform="Reference")
    part.step(2)
    state = part.get_state()
    part.step(1)  # moves on; the state taken at step 2 must bring it back
    part.set_state(state)
    part.step(4)
    assert np.array_equal(part.positions, whole.positions)
    assert np.array_equal(part.velocities, whole.velocities)


# ------------------------------------------------------------------------------------------
# guards


def test_time_step_too_large_stops_with_last_good_state(tmp_path):
    system = friction_box()
    # past the stability limit, which the engine refuses unless told: the guard is the last line
    with pytest.raises(UserError, match="stability limit"):
        OpenMMEngine(system, "abm4_pece", dt=0.4, platform="Reference")
    engine = OpenMMEngine(system, "abm4_pece", dt=0.4, platform="Reference", allow_unstable=True)
    path = tmp_path / "run.h5"
    with pytest.raises(GuardError, match="time step"):
        engine.run_blocks(400.0, block_steps=1, checkpoint=path)
    good = load_checkpoint(path)
    fresh = OpenMMEngine(system, "abm4_pece", dt=0.4, platform="Reference", allow_unstable=True)
    fresh.set_state(good)
    assert np.array_equal(fresh.positions, engine.positions)  # engine back at the last good state
    assert engine.max_overlap_fraction() <= 0.1
    assert np.isfinite(engine.positions).all()


def test_overlapping_start_is_refused():
    table = pair_table(STEEL, ELASTIC_MODEL)
    system = media_system([(0, 0), (2.5, 0)], np.zeros((2, 2)), table, STEEL)
    with pytest.raises(GuardError, match="overlapping"):
        OpenMMEngine(system, "verlet", platform="Reference")


# ------------------------------------------------------------------------------------------
# OpenMM behaviour the integrators rely on, builder choices, platforms


def test_forces_are_reused_until_positions_change():
    """A CustomIntegrator reuses forces after a velocity-only change: velocity-dependent (damping)
    forces must follow an assignment of x, as every stage of our integrators does."""
    table = pair_table(STEEL, FRICTION_MODEL, restitution=0.5)
    system = media_system([(0, 0), (2.99, 0)], [(0.5, 0), (-0.5, 0)], table, STEEL)
    built = build_system(system)
    integrator = openmm.CustomIntegrator(1e-6)
    for name in ("a", "b", "c"):
        integrator.addPerDofVariable(name, 0)
    integrator.addComputePerDof("a", "f")
    integrator.addComputePerDof("v", "-v")
    integrator.addComputePerDof("b", "f")
    integrator.addComputePerDof("x", "x")
    integrator.addComputePerDof("c", "f")
    context = openmm.Context(built.system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions([(0, 0, 0), (2.99, 0, 0)])
    context.setVelocities([(0.5, 0, 0), (-0.5, 0, 0)])
    integrator.step(1)
    a, b, c = (integrator.getPerDofVariableByName(n)[0][0] for n in "abc")
    assert b == a  # reused: the reversed velocities were not seen
    assert c > a  # recomputed after x was assigned: separating, damping lowers the repulsion


def test_builder_includes_only_what_the_scene_needs():
    table = pair_table(STEEL, ELASTIC_MODEL)
    elastic = build_system(media_system([(0, 0), (3.1, 0)], np.zeros((2, 2)), table, STEEL))
    assert elastic.contact_force is None and not elastic.rotation
    assert any("CustomNonbondedForce" in r for r in elastic.reasons)
    box = friction_box()
    fused = build_system(box)
    assert fused.contact_force is not None and fused.elastic_force is None and fused.rotation
    assert any("friction" in r for r in fused.reasons)
    split = build_system(box, fused=False)
    assert split.contact_force is not None and split.elastic_force is not None
    assert not split.contact_force.getIncludeElastic()


def test_split_mode_matches_fused():
    box = friction_box()
    a = OpenMMEngine(box, "abm4_pece", platform="Reference", fused=True)
    b = OpenMMEngine(box, "abm4_pece", platform="Reference", fused=False)
    a.step(100)
    b.step(100)
    assert relative_error(b.positions, a.positions) < 1e-12
    assert relative_error(b.omega, a.omega) < 1e-9


def test_platform_errors_name_the_choices(monkeypatch):
    from vibro_openmm.engine import platforms
    monkeypatch.setattr(platforms, "available_platforms", lambda: ["CPU", "Reference"])
    with pytest.raises(UserError, match=r"not available.*\['CPU', 'Reference'\]"):
        choose_platform("CUDA")
    assert platforms.default_platform() == "CPU"
    monkeypatch.undo()
    with pytest.raises(UserError, match="one of"):
        choose_platform("Metal")
    with pytest.raises(UserError, match="precision"):
        choose_platform("Reference", "single")


@platform_marks("OpenCL")
def test_platform_names_ignore_case():
    platform, properties, precision = choose_platform("opencl", "mixed")
    assert platform.getName() == "OpenCL"
    assert properties == {"Precision": "mixed"} and precision == "mixed"


def test_run_past_the_stability_limit_is_stopped_when_media_escape():
    """Forced past the limit, an elastic bed blows up and the balls leave through the walls: the
    guards stop it rather than letting it finish silently (benchmarks/README.md, stability); the
    serial engine's overlap guard sees the first overlap too deep, at step 2."""
    system = vibrating_box(100, SOFT, ELASTIC_MODEL, restitution=1.0, friction=0.0, speed=0.5,
                           gap=0.02, fill=0.97)
    t_c = float(np.nanmin(system.table.contact_time))
    engine = OpenMMEngine(system, "abm4_pec", dt=0.3 * t_c, platform="Reference",
                          allow_unstable=True)
    with pytest.raises(GuardError, match="left the container|overlap|non-finite"):
        engine.run_blocks(400 * t_c, block_steps=20)
    serial = SerialEngine(system, "abm4_pec", dt=0.3 * t_c, allow_unstable=True)
    with pytest.raises(GuardError, match="at step 2 .* the time step dt = .* too long"):
        serial.run(400 * t_c)


@pytest.mark.parametrize("platform", [pytest.param(name, marks=platform_marks(name))
                                      for name in ("Reference", "CPU", "OpenCL", "CUDA")])
@pytest.mark.parametrize("sizes", [(1.5,), (1.0, 1.5, 2.0)])
def test_guard_overlap_is_the_largest_overlap(sizes, platform):
    """The guard's overlap measure against a brute-force scan of every pair: a jittered grid of
    media with no contact, one media pair pressed to 0.4% of its smaller radius and one medium
    pressed into a wall of pseudo-particles by 0.6% (a boundary contact is the larger); one media
    size (the host search's closest pair decides) and three. Both ways the engine measures it:
    the plugin force's overlap record (single precision on GPUs) and the host search of the
    initial check."""
    from vibro_openmm.validation import box_walls, make_system
    rng = np.random.default_rng(4)
    r_max = max(sizes)
    grid = 4.0 * r_max * (1.0 + np.stack(np.meshgrid(np.arange(12), np.arange(12)), -1)
                          .reshape(-1, 2))
    positions = grid + rng.uniform(-0.25 * r_max, 0.25 * r_max, grid.shape)
    radius = rng.choice(sizes, len(grid))
    # the pressed partner of medium 0, at 45 degrees (clear of every grid neighbour)
    direction = np.array([1.0, 1.0]) / np.sqrt(2.0)
    pressed = radius[0] + radius[1] - 0.004 * min(radius[0], radius[1])
    positions[1] = positions[0] + pressed * direction
    # a box of flat wall arcs (0.5 r_max long); medium 2 pressed into its floor, right above a
    # segment's point
    side = grid.max() + 4.0 * r_max
    walls = box_walls(side, side, 0.5 * r_max)
    points, normals = walls["points"], walls["normals"]
    floor = np.flatnonzero(normals[:, 1] == 1.0)
    k_wall = floor[np.argmin(np.abs(points[floor, 0] - positions[2, 0]))]
    positions[2] = [points[k_wall, 0], radius[2] * (1.0 - 0.006)]
    system = make_system(positions, np.zeros_like(positions), radius, walls=walls)
    engine = OpenMMEngine(system, "verlet", platform=platform)
    i, j = np.triu_indices(len(radius), 1)
    delta = radius[i] + radius[j] - np.hypot(*(positions[i] - positions[j]).T)
    media = np.max(delta / np.minimum(radius[i], radius[j]))
    # the floor and the walls are the box's sides: a ball's overlap with a side is R - its distance
    gap = np.min(np.stack([positions[:, 0], side - positions[:, 0], positions[:, 1],
                           side - positions[:, 1]]), axis=0)
    wall = np.max((radius - gap) / radius)
    assert media == pytest.approx(0.004, rel=1e-6) and wall == pytest.approx(0.006, rel=1e-6)
    assert engine.max_overlap_fraction() == pytest.approx(wall, rel=1e-9)  # the host search
    engine.context.getState(getForces=True)                     # one force evaluation
    record = engine.force.getStepMaxOverlapFractions(engine.context)
    assert record == [pytest.approx(wall, rel=1e-5)]
    assert engine.force.getStepMaxOverlapFractions(engine.context) == []  # read, so cleared
    engine.step(1)            # the guard reads the record of the step's evaluations (x0 and x1)
    assert engine.peak_overlap_fraction == pytest.approx(max(wall, engine.max_overlap_fraction()),
                                                         rel=1e-5)


def test_a_still_bed_is_searched_for_the_free_fall_landing():
    """Bodies at rest (settling): the contact search is sized for the free-fall speed over the
    media's height, sqrt(2 g h) (h = 100 mm: 1.40 m/s), so the top ball's landing overlap is
    inside the guard; with a moving body the speed of the motion rules instead."""
    from vibro_openmm.engine.builder import design_speed
    from vibro_openmm.validation import make_system
    g = (0.0, -9.80665e-3)
    still = make_system([[0.0, 5.0], [10.0, 105.0]], np.zeros((2, 2)), 2.0, gravity=g)
    assert design_speed(still) == pytest.approx(np.sqrt(2 * 9.80665e-3 * 100.0), rel=1e-12)
    shaken = make_system([[0.0, 5.0], [10.0, 105.0]], np.zeros((2, 2)), 2.0, gravity=g,
                         motions=[MotionLaw(translation=(Harmonic(0.03, (0.0, 1.0)),))])
    assert design_speed(shaken) == pytest.approx(max(0.25, 2.5 * 2 * np.pi * 0.03))
