"""The serial engine against independent implementations and analytic solutions."""

import numpy as np
import pytest

from vibro_openmm.contact import ContactModel, PairProperties
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.motion import Harmonic, MotionLaw, RotationHarmonic
from vibro_openmm.serial import INTEGRATORS, SerialEngine, compute_forces
from vibro_openmm.errors import UserError
from vibro_openmm.serial.integrators import AdamsBashforthMoulton4, VelocityVerlet, make_integrator
from vibro_openmm.timestep import LINEAR_STABILITY
from vibro_openmm.serial.neighbours import NeighbourList
from vibro_openmm.validation import box_walls, lattice_bed, make_system

R = 1.5


def random_system(seed=0, model=ContactModel("hertz_kuwabara_kono", "coulomb", "constant"),
                  motion=MotionLaw(), n=40):
    """Media in a small box with many overlaps, random velocities and spins, and a wall body."""
    rng = np.random.default_rng(seed)
    pos, vel, w, h = lattice_bed(8, n // 8, R, -0.002, 0.3, seed=seed, hexagonal=True)
    pos += rng.normal(0, 0.001, pos.shape)
    walls = box_walls(w, h, 2 * R)
    s = make_system(pos, vel, R * rng.uniform(0.98, 1.02, len(pos)), omega=rng.normal(0, 0.2, len(pos)),
                    walls=walls, motions=(motion,), model=model,
                    properties=PairProperties(0.7, 0.4, 0.05), gravity=(0.001, -0.00981))
    s.drag_linear, s.drag_angular = 0.02, 0.03
    return s


def brute_force(system, t):
    """Forces and torques by a loop over all pairs, straight from docs/model.md (no pair_forces).

    The walls are straight segments (curvature 0): a ball touches segment j when the foot of its
    centre on the segment's line lies within the segment and its distance h from the line is in
    (0, R); overlap R - h, normal n_j, R* = R, the wall's velocity at the contact point from the
    motion law at that point's body-frame position (an independent route to the rigid-body
    velocity), the wall's torque the moment about P_j of the force at the contact point.
    """
    n, tab = system.n_media, system.table
    x = system.positions.copy()
    v = system.velocities.copy()
    w = system.omega.copy()
    f = np.zeros((system.n_particles, 2))
    tq = np.zeros(system.n_particles)
    inv_m = np.where(system.is_boundary, 0.0, 1.0 / system.mass)

    def law(ti, tj, rs, ms, delta, un, ut, wi, wj):
        k1 = 4 / 3 * tab.e_star[ti, tj] * np.sqrt(rs)
        fn = max(0.0, k1 * delta ** 1.5 - 1.5 * tab.damping[ti, tj] * k1 * np.sqrt(delta) * un)
        ft = -min(tab.mu[ti, tj] * fn, tab.gamma_t[ti, tj] * ms * abs(ut)) * np.sign(ut)
        return fn, ft, -tab.mu_r[ti, tj] * rs * fn * np.sign(wi - wj)

    for i in range(n):
        for j in range(i + 1, n):
            d = x[i] - x[j]
            dist = np.hypot(*d)
            delta = system.radius[i] + system.radius[j] - dist
            if delta <= 0:
                continue
            nn = d / dist
            tt = np.array([-nn[1], nn[0]])
            ai, aj = system.radius[i] - delta / 2, system.radius[j] - delta / 2
            u = v[i] - v[j] - (ai * w[i] + aj * w[j]) * tt
            rs = 1 / (1 / system.radius[i] + 1 / system.radius[j])
            fn, ft, mr = law(system.type[i], system.type[j], rs, 1 / (inv_m[i] + inv_m[j]), delta,
                             u @ nn, u @ tt, w[i], w[j])
            f[i] += fn * nn + ft * tt
            f[j] -= fn * nn + ft * tt
            tq[i] += -ai * ft + mr
            tq[j] += -aj * ft - mr
        for j in range(n, system.n_particles):
            motion = system.motions[system.body[j]]
            p = motion.position(system.body_frame[j][None], t)[0]
            nn = motion.rotate(system.normal_body[j][None], t)[0]
            tt = np.array([-nn[1], nn[0]])
            h, s = (x[i] - p) @ nn, (x[i] - p) @ tt
            r = system.radius[i]
            half = system.arc_end[j, 0]  # a straight segment: its joints at -a and a
            if not (0.0 < h < r and -half <= s < half):
                continue
            delta = r - h
            ai = r - delta / 2
            contact = x[i] - ai * nn
            c, sn = motion.rotate(np.array([[1.0, 0.0]]), t)[0]
            offset = np.array([[c, sn], [-sn, c]]) @ (contact - p)  # back to the body frame
            v_wall = motion.velocity((system.body_frame[j] + offset)[None], t)[0]
            u = v[i] - v_wall - ai * w[i] * tt
            fn, ft, mr = law(system.type[i], system.type[j], r, 1 / inv_m[i], delta, u @ nn, u @ tt,
                             w[i], motion.angular_velocity(t))
            force = fn * nn + ft * tt
            f[i] += force
            f[j] -= force
            tq[i] += -ai * ft + mr
            arm = contact - p
            tq[j] += -(arm[0] * force[1] - arm[1] * force[0]) - mr
    f[:n] += system.mass[:n, None] * (system.gravity - system.drag_linear * v[:n])
    tq[:n] -= system.drag_angular * 0.4 * system.mass[:n] * system.radius[:n] ** 2 * w[:n]
    return f, tq


@pytest.mark.parametrize("moving", [False, True])
def test_compute_forces_matches_brute_force(moving):
    motion = MotionLaw(centre=(10.0, 8.0), translation=(Harmonic(0.05, (0.3, 0.2), (0.4, 0.0)),),
                       rotation=(RotationHarmonic(0.05, 0.01, 0.3),)) if moving else MotionLaw()
    s = random_system(1, motion=motion)
    t = 1.7 if moving else 0.0
    p, vp, wb, _ = s.boundary_state(t)
    n = s.n_media
    s.positions[n:], s.velocities[n:], s.omega[n:] = p, vp, wb
    f, tq = compute_forces(s, s.positions, s.velocities, s.omega, t)
    f_ref, tq_ref = brute_force(s, t)
    touching_walls = np.count_nonzero(np.abs(f_ref[n:]).sum(axis=1))
    assert touching_walls > 0 and np.count_nonzero(f_ref[:n, 0] != 0) > 0
    scale = np.abs(f_ref).max()
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(tq, tq_ref, rtol=0, atol=1e-11 * np.abs(tq_ref).max())


def test_neighbour_list_finds_every_pair_within_reach():
    rng = np.random.default_rng(3)
    n, m = 300, 40
    x = rng.uniform(0, 60, (n + m, 2))
    radius = np.concatenate([rng.uniform(1.0, 2.0, n), np.where(np.arange(m) < 20, 50.0, 5000.0)])
    nl = NeighbourList(radius, n, skin=0.4)
    i, j = nl.update(x)
    got = set(zip(i.tolist(), j.tolist()))
    want = {(a, b) for a in range(n) for b in range(a + 1, n + m)
            if np.hypot(*(x[a] - x[b])) < radius[a] + radius[b] + 0.4}
    assert got == want and len(want) > 50
    keys = i * (n + m) + j
    assert np.all(np.diff(keys) > 0)
    # moves below skin/2 keep the list; every touching pair is still in it
    x2 = x + rng.uniform(-0.14, 0.14, x.shape)
    nl.update(x2)
    assert nl.builds == 1
    touching = {(a, b) for (a, b) in want if np.hypot(*(x2[a] - x2[b])) < radius[a] + radius[b]}
    assert touching <= set(zip(nl.i.tolist(), nl.j.tolist()))
    x3 = x.copy()
    x3[0, 0] += 0.21
    nl.update(x3)
    assert nl.builds == 2


def oscillator(W, t, sample):
    return np.column_stack([W[:, 3:6], -W[:, 0:3]])


def exact_oscillator(t):
    """W(t) of ``oscillator`` from W(0) = (1, 0.5, 0, 0, 0.2, 1)."""
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0.5 * c + 0.2 * s, s, -s, -0.5 * s + 0.2 * c, c]])


def oscillator_error(scheme, h, exact_start=False):
    """Max position error at t = 4 of a scheme on the harmonic oscillator."""
    s = scheme()
    W, k0 = exact_oscillator(0.0), 0
    if exact_start:  # exact history F_0..F_2 and W_3: tests the Adams formulas alone
        s.set_state({"startup": [oscillator(exact_oscillator(k * h), 0, False) for k in (2, 1, 0)],
                     "steps": 3, "buffer": None, "order": None})
        W, k0 = exact_oscillator(3 * h), 3
    for k in range(k0, int(round(4.0 / h))):
        W = s.step(W, k * h, h, oscillator)
    return np.abs(W[0, 0:3] - exact_oscillator(4.0)[0, 0:3]).max()


@pytest.mark.parametrize("scheme, order, exact_start", [
    # the midpoint start-up (local error h^3 over three steps) bounds the global order at 3
    (lambda: AdamsBashforthMoulton4("pece"), 3, False),
    (lambda: AdamsBashforthMoulton4("pec"), 3, False),
    (lambda: AdamsBashforthMoulton4("pece"), 4, True),
    (lambda: AdamsBashforthMoulton4("pec"), 4, True),
    (VelocityVerlet, 2, False)])
def test_scheme_order_on_harmonic_oscillator(scheme, order, exact_start):
    errors = [oscillator_error(scheme, h, exact_start) for h in (0.02, 0.01)]
    assert abs(np.log2(errors[0] / errors[1]) - order) < 0.25


def test_startup_is_explicit_midpoint_then_adams():
    calls = []

    def deriv(W, t, sample):
        calls.append((t, sample))
        return np.column_stack([W[:, 3:6], np.full((len(W), 3), -1.0) * (1 + W[:, 0:3] ** 2)])

    s = AdamsBashforthMoulton4("pece")
    W = np.array([[0.3, 0.0, 0.1, 1.0, 0.0, 0.0]])
    h = 0.1
    ref = W.copy()
    for k in range(3):
        W = s.step(W, k * h, h, deriv)
        ref = ref + h * deriv(ref + 0.5 * h * deriv(ref, k * h, False), k * h + 0.5 * h, False)
        np.testing.assert_array_equal(W, ref)
    calls.clear()
    s.step(W, 3 * h, h, deriv)
    # W_3, the state the start-up ends in, is evaluated once and sampled (it enters the history
    # here, docs/model.md section 7), then predictor and corrector, the corrector sampled
    assert calls == [(3 * h, True), (4 * h, False), (4 * h, True)]


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_event_of_one_impact(integrator):
    walls = {"points": [[0.0, 0.0]], "normals": [[0.0, 1.0]], "half_length": 10 * R}
    s = make_system([[0.0, R]], [[0.2, -0.5]], R, walls=walls, speed_ref=0.5,
                    model=ContactModel("hertz_kuwabara_kono", "coulomb"),
                    properties=PairProperties(0.8, 0.3))
    dt = float(s.table.contact_time[0, 1]) / 400
    s.positions[0, 1] += 10.5 * dt * 0.5  # the contact begins after the start-up steps
    eng = SerialEngine(s, integrator, dt)
    samples = []
    for _ in range(600):
        eng.step(1)
        samples.append((eng.time, R - eng.positions[0, 1]))  # the overlap with the flat wall y = 0
    ev = eng.drain_events()
    assert ev.dtype == EVENT_DTYPE and len(ev) == 1
    t, d = np.array(samples).T
    inside = np.flatnonzero(d > 0)
    assert ev["segment"][0] == 0 and ev["body"][0] == 0 and ev["particle"][0] == 0
    assert ev["t_start"][0] == pytest.approx(t[inside[0]], abs=1e-12)
    assert ev["duration"][0] == pytest.approx(len(inside) * dt)
    # PEC samples the predicted state, the others the state after the step
    assert ev["delta_max"][0] == pytest.approx(d.max(), rel=1e-4 if integrator == "abm4_pec" else 1e-9)
    assert ev["v_n"][0] == pytest.approx(0.5, rel=0.01)
    assert ev["v_t"][0] == pytest.approx(-0.2, rel=0.01)  # t = (-1, 0): u_t = -v_x
    # normal work = kinetic energy lost along the normal; slip work = tangential + spin energy
    # lost. Verlet samples F(x_{n+1}) with v_{n+1/2}: a bias of order dt in its work sums.
    tol = 0.05 if integrator == "verlet" else 0.01
    m = eng.system.mass[0]
    assert ev["w_n"][0] == pytest.approx(0.5 * m * (0.5 ** 2 - eng.velocities[0, 1] ** 2), rel=tol)
    spin = 0.5 * 0.4 * m * R ** 2 * eng.omega[0] ** 2
    lost_t = 0.5 * m * (0.2 ** 2 - eng.velocities[0, 0] ** 2) - spin
    assert ev["w_t"][0] == pytest.approx(lost_t, rel=tol)
    assert ev["f_max"][0] > 0


class NaiveRecorder:
    """Dictionary-per-contact recorder, written from docs/model.md section 7."""

    def __init__(self, n_media, dt, segment, body):
        self.open, self.events, self.n, self.dt = {}, [], n_media, dt
        self.segment, self.body = segment, body

    def sample(self, t, ev):
        now = {}
        for k in range(len(ev.i)):
            i, j, p = int(ev.i[k]), int(ev.j[k]), ev.pair
            if j >= self.n and p.delta[k] > 0:
                now[(i, j)] = (p.fn[k], p.ft[k], p.delta[k], p.u_n[k], p.u_t[k])
        for key in list(self.open):
            if key not in now:
                c = self.open.pop(key)
                self.events.append((self.segment[key[1]], self.body[key[1]], key[0], c["t"],
                                    c["n"] * self.dt, c["vn"], c["vt"], c["f"], c["d"], c["wn"],
                                    c["wt"]))
        for key, (fn, ft, delta, un, ut) in now.items():
            if key in self.open:
                c = self.open[key]
                c["f"], c["d"] = max(c["f"], fn), max(c["d"], delta)
                c["wn"] += fn * (-un) * self.dt
                c["wt"] += abs(ft * ut) * self.dt
                c["n"] += 1
            else:
                self.open[key] = dict(t=t, vn=-un, vt=ut, f=fn, d=delta, wn=0.0, wt=0.0, n=1)


def test_recorder_matches_naive_recorder_on_a_vibrating_box():
    r = R
    pos, vel, w, h = lattice_bed(10, 6, r, 0.02, 0.4, seed=4)
    motion = MotionLaw(translation=(Harmonic(0.5, (0.01, 0.02)),))
    s = make_system(pos, vel, r, walls=box_walls(w, h, 2 * r), motions=(motion,),
                    model=ContactModel("hertz_kuwabara_kono", "coulomb"),
                    properties=PairProperties(0.8, 0.3), gravity=(0, -9.81e-3))
    eng = SerialEngine(s, "abm4_pece")
    naive = NaiveRecorder(s.n_media, eng.dt, s.segment, s.body)
    original = eng.recorder.sample

    def both(t, ev):
        original(t, ev)
        naive.sample(t, ev)

    eng.recorder.sample = both
    eng.step(1500)
    got = eng.drain_events()
    want = np.array(naive.events, dtype=EVENT_DTYPE)
    assert len(want) > 20
    order_got = np.lexsort((got["particle"], got["segment"], got["t_start"]))
    order_want = np.lexsort((want["particle"], want["segment"], want["t_start"]))
    for name in EVENT_DTYPE.names:
        np.testing.assert_allclose(got[name][order_got], want[name][order_want], rtol=1e-12,
                                   atol=1e-300)
    assert eng.recorder.n_open == len(naive.open)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_resume_is_bit_identical(integrator):
    s = random_system(2, motion=MotionLaw(translation=(Harmonic(0.3, (0.0, 0.01)),)))
    a = SerialEngine(s, integrator)
    a.step(2)
    state = a.get_state()
    a.step(200)
    b = SerialEngine(s, integrator)
    b.set_state(state)
    b.step(200)
    for name in ("positions", "velocities", "omega", "angle"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.time == b.time
    ea, eb = a.drain_events(), b.drain_events()
    assert len(ea) > 0 and ea.tobytes() == eb.tobytes()


def test_free_flight_under_gravity_is_exact():
    g = np.array([0.001, -9.81e-3])
    s = make_system([[0.0, 0.0], [50.0, 0.0]], [[0.3, 0.8], [-0.1, 0.0]], R, omega=[0.5, -0.2],
                    gravity=g, model=ContactModel("hertz_kuwabara_kono", "coulomb"),
                    properties=PairProperties(0.8, 0.3))
    for integrator in INTEGRATORS:
        eng = SerialEngine(s, integrator, dt=5e-4, allow_unstable=True)  # free flight
        eng.step(400)
        t = eng.time
        x = s.positions + s.velocities * t + 0.5 * g * t * t
        np.testing.assert_allclose(eng.positions, x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(eng.angle, s.omega * t, rtol=1e-12)
        assert eng.kinetic_energy() == pytest.approx(
            0.5 * np.sum(s.mass[:, None] * (s.velocities + g * t) ** 2)
            + 0.5 * np.sum(0.4 * s.mass * R ** 2 * s.omega ** 2), rel=1e-12)


def test_boundary_rows_follow_the_motion_law():
    motion = MotionLaw(centre=(5.0, 5.0), translation=(Harmonic(0.2, (0.1, 0.3)),),
                       rotation=(RotationHarmonic(0.2, 0.02),))
    s = random_system(5, motion=motion)
    eng = SerialEngine(s, "abm4_pece")
    eng.step(37)
    n = s.n_media
    p, v, w, _ = s.boundary_state(eng.time)
    np.testing.assert_array_equal(eng.positions[n:], p)
    np.testing.assert_array_equal(eng.velocities[n:], v)
    np.testing.assert_array_equal(eng.omega[n:], w)
    assert eng.angle[n] == pytest.approx(motion.angle(eng.time))


def gain_per_half_period(name, omega_h, steps=2000):
    """Amplitude gain per half period of the oscillator, measured over the second half of a run."""
    s, W = make_integrator(name), exact_oscillator(0.0)
    amp = []
    for k in range(steps):
        W = s.step(W, k * omega_h, omega_h, oscillator)
        amp.append(np.hypot(W[0, 0], W[0, 3]))
    return (amp[-1] / amp[steps // 2 - 1]) ** (np.pi / (omega_h * (steps - steps // 2)))


@pytest.mark.parametrize("name", INTEGRATORS)
def test_stability_limits(name):
    limit = LINEAR_STABILITY[name] * np.pi
    with np.errstate(all="ignore"):
        below, above = gain_per_half_period(name, 0.97 * limit), gain_per_half_period(name, 1.03 * limit)
    if name == "verlet":
        assert abs(below - 1) < 1e-3 and not above < 1.5
    else:
        assert 1.0 < below < 1.01 < above


def test_engine_refuses_unstable_dt_and_reports_blow_up():
    s = random_system(6)
    t_c = float(s.table.contact_time[0, 0])
    with pytest.raises(UserError, match="stability limit"):
        SerialEngine(s, "abm4_pec", dt=0.08 * t_c)
    SerialEngine(s, "abm4_pece", dt=0.08 * t_c)
    s.velocities[0, 0] = np.nan
    with pytest.raises(FloatingPointError, match="non-finite"):
        SerialEngine(s, "abm4_pece").step(2)
