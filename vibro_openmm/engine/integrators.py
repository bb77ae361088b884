"""The DEM time integrators as OpenMM CustomIntegrators (docs/design.md sections 3, 5, 6).

Schemes (the same stages as :mod:`vibro_openmm.serial.integrators`, evaluated at the same states):

* ``abm4_pece`` / ``abm4_pec``: fourth-order Adams-Bashforth predictor and Adams-Moulton corrector,
  the first :data:`STARTUP_STEPS` steps by the explicit midpoint method; PECE evaluates the forces
  at the corrected state, PEC keeps the predicted evaluation in the history;
* ``verlet``: velocity Verlet, forces at x_{n+1} with the half-step velocity.

Degrees of freedom: x and y of media translate; z of media is the rotation (z velocity = omega,
z force = torque, divided by I = 2/5 m R^2, z position never moves, the angle accumulates in the
per-DOF variable ``phi``). Boundary DOFs are kinematic: at every stage time their positions P_j and
velocities follow the body's motion law (:mod:`vibro_openmm.motion`, model.md 2b),
x(t) = c + Rot(theta(t) - theta(0)) (X - c) + d(t) - d(0), encoded per DOF (centre ``kc``, rotation
basis ``kp`` = X - c and ``kq`` = z x (X - c), harmonic amplitudes ``ha<k>``, angular frequencies
``hw<k>``, phases ``hp<k>`` and start offsets ``hd<k>``, rotation harmonics ``ra<r>``, ``rw<r>``,
``rp<r>``, ``rd<r>``, and the body's ramp ``kr`` where a body has one: every harmonic scaled by
s(ts), its rate by s' a sin + s a w cos); their z velocity is theta'(t). Gravity and drag act
inside the integrator: a = (f + m (g - c v)) / m with per-DOF m (mass or inertia), g and c (c_v or c_w).

The time is ``t = t0 + nstep dt`` (global variables). Contact events (plugin force) are sampled
once per step by setting the global parameter ``vibro_sample_time`` right before the evaluation whose
state enters the history (docs/model.md section 7); rotating bodies get their angle parameter set
at every stage. Every force evaluation follows an assignment of ``x`` (OpenMM recomputes forces
only after positions or parameters changed), so the velocity-dependent plugin forces always see
the state they are evaluated at.

Units: mm, ms, g; m/s; rad, rad/ms.
"""

from dataclasses import dataclass, field

import numpy as np
import openmm

INTEGRATORS = ("abm4_pece", "abm4_pec", "verlet")
#: Explicit midpoint steps before the Adams scheme takes over.
STARTUP_STEPS = 3
#: Adams-Bashforth weights on F_k, F_{k-1}, F_{k-2}, F_{k-3}.
AB = (55.0 / 24.0, -59.0 / 24.0, 37.0 / 24.0, -9.0 / 24.0)
#: Adams-Moulton weights on F_{k+1}, F_k, F_{k-1}, F_{k-2}.
AM = (9.0 / 24.0, 19.0 / 24.0, -5.0 / 24.0, 1.0 / 24.0)
#: Acceleration of a DOF: force plus gravity and drag over the mass or inertia.
ACCELERATION = "(f + mi*(gv - cd*v))/mi"
#: Kinetic energy of the media, 1/2 m v^2 + 1/2 I omega^2 (boundary DOFs excluded).
KINETIC_ENERGY = "0.5*mi*v*v*(1-kmask)"


def _num(value):
    """A float literal that Lepton parses back to the same double."""
    return f"({float(value)!r})"


def _combination(weights, names):
    return " + ".join(f"{_num(w)}*{n}" for w, n in zip(weights, names))


@dataclass
class DofLayout:
    """Per-DOF arrays (N+M, 3) of the integrator and the motion-law slot counts.

    Attributes
    ----------
    values : dict of str -> ndarray (N+M, 3)
        Initial values of the constant per-DOF variables.
    n_harmonics, n_rotations : int
        Translation and rotation harmonics per body (the largest over bodies; shorter laws padded
        with zero amplitudes).
    rotation : bool
        Whether media spins are integrated (rmask set on the media z DOFs).
    ramped : bool
        Whether a moving body has a ramp (the per-DOF ``kr``, ms, its value on boundary DOFs).
    """

    values: dict = field(default_factory=dict)
    n_harmonics: int = 0
    n_rotations: int = 0
    rotation: bool = True
    ramped: bool = False


def dof_layout(system, rotation=True):
    """Build the constant per-DOF variables of a :class:`~vibro_openmm.system.DEMSystem`.

    Parameters
    ----------
    system : DEMSystem
    rotation : bool
        Integrate the media rotation DOFs (``phi`` accumulates); torques are zero otherwise.

    Returns
    -------
    DofLayout
    """
    n_all, n = system.n_particles, system.n_media
    media = ~system.is_boundary
    zeros = lambda: np.zeros((n_all, 3))  # noqa: E731
    v = {name: zeros() for name in ("tmask", "rmask", "kmask", "mi", "gv", "cd", "kc", "kp", "kq", "kz")}
    v["tmask"][media, 0:2] = 1.0
    v["rmask"][media, 2] = 1.0 if rotation else 0.0
    v["kmask"][~media] = 1.0
    v["mi"][:, 0] = v["mi"][:, 1] = system.mass
    v["mi"][:, 2] = np.where(media, system.inertia, system.mass)
    v["gv"][media, 0:2] = system.gravity
    v["cd"][media, 0:2] = system.drag_linear
    v["cd"][media, 2] = system.drag_angular
    laws = system.motions
    n_h = max((len(law.translation) for law in laws), default=0)
    n_r = max((len(law.rotation) for law in laws if law.rotates), default=0)
    for k in range(n_h):
        for name in ("ha", "hw", "hp", "hd"):
            v[f"{name}{k}"] = zeros()
    for r in range(n_r):
        for name in ("ra", "rw", "rp", "rd"):
            v[f"{name}{r}"] = zeros()
    ramped = any(law.ramp > 0 and not law.is_fixed for law in laws) and bool(n_h or n_r)
    if ramped:
        v["kr"] = zeros()
    for row in range(n, n_all):
        law = laws[system.body[row]]
        c = np.asarray(law.centre, dtype=float)
        rel = system.body_frame[row] - c
        v["kc"][row, 0:2] = c
        v["kp"][row, 0:2] = rel
        v["kq"][row, 0:2] = (-rel[1], rel[0])
        v["kz"][row, 2] = 1.0
        if ramped:
            v["kr"][row] = law.ramp
        for k, h in enumerate(law.translation):
            v[f"ha{k}"][row, 0:2] = h.amplitude
            v[f"hw{k}"][row, 0:2] = h.omega
            v[f"hp{k}"][row, 0:2] = h.phase
            v[f"hd{k}"][row, 0:2] = h.displacement(0.0, law.ramp)
        if law.rotates:
            for r, h in enumerate(law.rotation):
                v[f"ra{r}"][row] = h.amplitude
                v[f"rw{r}"][row] = h.omega
                v[f"rp{r}"][row] = h.phase
                v[f"rd{r}"][row] = h.angle(0.0, law.ramp)
    return DofLayout(v, n_h, n_r, rotation, ramped)


def _ramp_definitions(ramp, time):
    """Lepton definitions of the ramp factor ``rs`` and its rate ``rds`` (1/ms) at ``time`` for a
    ramp ``ramp`` (a per-DOF variable or a literal, ms; 0: rs = 1, rds = 0), the operations of
    :func:`vibro_openmm.motion.ramp_factor`."""
    return (f"; rs = select({ramp}, rt*rt*rt*(10 + rt*(-15 + rt*6)), 1)"
            f"; rds = select({ramp}, 30*rq*rq/{ramp}, 0)"
            f"; rq = rt*(1 - rt)"
            f"; rt = min(max({time}/{ramp}, 0), 1)")


def kinematic_expressions(n_harmonics, n_rotations, time="ts", ramped=False):
    """Per-DOF expressions of the boundary positions and velocities at the global ``time``.

    ``ramped``: every harmonic scaled by the ramp factor of the per-DOF ramp ``kr`` (ms).

    Returns
    -------
    position, velocity : str
        c + Rot(theta) (X - c) + d and theta' z x Rot(theta) (X - c) + d' (+ theta' on z), with
        d = d(t) - d(0) and theta = theta(t) - theta(0).
    """
    if ramped:
        disp = " + ".join(f"(rs*(ha{k}*sin(hw{k}*{time}+hp{k})) - hd{k})"
                          for k in range(n_harmonics))
        rate = " + ".join(f"(rds*(ha{k}*sin(hw{k}*{time}+hp{k}))"
                          f" + rs*(ha{k}*hw{k}*cos(hw{k}*{time}+hp{k})))"
                          for k in range(n_harmonics))
        theta = "(" + " + ".join(f"(rs*(ra{r}*sin(rw{r}*{time}+rp{r})) - rd{r})"
                                 for r in range(n_rotations)) + ")"
        omega = "(" + " + ".join(f"(rds*(ra{r}*sin(rw{r}*{time}+rp{r}))"
                                 f" + rs*(ra{r}*rw{r}*cos(rw{r}*{time}+rp{r})))"
                                 for r in range(n_rotations)) + ")"
    else:
        disp = " + ".join(f"(ha{k}*sin(hw{k}*{time}+hp{k}) - hd{k})" for k in range(n_harmonics))
        rate = " + ".join(f"ha{k}*hw{k}*cos(hw{k}*{time}+hp{k})" for k in range(n_harmonics))
        theta = "(" + " + ".join(f"(ra{r}*sin(rw{r}*{time}+rp{r}) - rd{r})"
                                 for r in range(n_rotations)) + ")"
        omega = "(" + " + ".join(f"ra{r}*rw{r}*cos(rw{r}*{time}+rp{r})" for r in range(n_rotations)) + ")"
    if n_rotations:
        position = f"kc + (cos({theta})*kp + sin({theta})*kq)"
        velocity = f"{omega}*(cos({theta})*kq - sin({theta})*kp)"
        if rate:
            velocity += f" + ({rate})"
        velocity += f" + kz*{omega}"
    else:
        position = "kc + kp"
        velocity = f"({rate})" if rate else "0"
    if disp:
        position += f" + ({disp})"
    if ramped:
        position += _ramp_definitions("kr", time)
        velocity += _ramp_definitions("kr", time)
    return position, velocity


def body_angle_expression(law, time="ts"):
    """Global expression of a body's rotation angle theta(t) - theta(0), rad, literal constants."""
    if law.ramp > 0:
        return " + ".join(f"(rs*({_num(h.amplitude)}*sin({_num(h.omega)}*{time}+{_num(h.phase)}))"
                          f" - {_num(h.angle(0.0, law.ramp))})" for h in law.rotation) + \
            _ramp_definitions(_num(law.ramp), time)
    return " + ".join(f"({_num(h.amplitude)}*sin({_num(h.omega)}*{time}+{_num(h.phase)})"
                      f" - {_num(h.angle(0.0))})" for h in law.rotation)


class _Builder:
    """Adds the stages of one scheme to a CustomIntegrator."""

    def __init__(self, integrator, system, layout, sample_parameter, angle_parameters):
        self.i = integrator
        self.system = system
        self.sample = sample_parameter
        self.angles = angle_parameters
        self.pos, self.vel = kinematic_expressions(layout.n_harmonics, layout.n_rotations,
                                                   ramped=layout.ramped)
        self.moving = bool(layout.n_harmonics or layout.n_rotations)

    def stage_time(self, offset):
        """Set ts = t + offset dt, the rotating bodies' angle parameters, and the motion law's
        positions ``kx`` and velocities ``kv`` at ts (once per stage time: moves reuse them)."""
        self.i.addComputeGlobal("ts", "t" if offset == 0 else f"t + {_num(offset)}*dt")
        for body, name in self.angles.items():
            self.i.addComputeGlobal(name, body_angle_expression(self.system.motions[body]))
        if self.moving:
            self.i.addComputePerDof("kx", self.pos)
            self.i.addComputePerDof("kv", self.vel)

    def move(self, position, velocity, angle=None):
        """Dynamic DOFs to the given expressions, kinematic DOFs to the motion law at ts."""
        self.i.addComputePerDof("x", f"select(kmask, kx, {position})")
        if angle is not None:
            self.i.addComputePerDof("phi", angle)
        self.i.addComputePerDof("v", f"select(kmask, kv, {velocity})")
        # CUDA/OpenCL merge consecutive per-DOF steps and evaluate forces before the merged block:
        # without this no-op position step the next "f" would see the old velocities.
        self.i.addComputePerDof("x", "x")

    def mark_sample(self, time):
        """Make the next force evaluation the step's event sample (plugin present)."""
        if self.sample is not None:
            self.i.addComputeGlobal(self.sample, time)

    def push_history(self, acceleration, rate):
        """Shift the Adams history and put (rate, acceleration) in front."""
        for name, new in (("a", acceleration), ("u", rate)):
            for k in (3, 2, 1):
                self.i.addComputePerDof(f"{name}{k}", f"{name}{k - 1}")
            self.i.addComputePerDof(f"{name}0", new)

    def save_state(self):
        for name, source in (("xk", "x"), ("vk", "v"), ("phik", "phi")):
            self.i.addComputePerDof(name, source)

    def advance_time(self):
        self.i.addComputeGlobal("nstep", "nstep + 1")
        self.i.addComputeGlobal("t", "t0 + nstep*dt")

    def abm4(self, mode):
        i = self.i
        i.beginIfBlock(f"nstep < {STARTUP_STEPS}")
        self.mark_sample("t")
        self.push_history(ACCELERATION, "v")
        self.save_state()
        self.stage_time(0.5)
        self.move("xk + 0.5*dt*vk*tmask", "vk + 0.5*dt*a0")
        i.addComputePerDof("ap", ACCELERATION)
        self.stage_time(1.0)
        self.move("xk + dt*v*tmask", "vk + dt*ap", angle="phik + dt*v*rmask")
        i.endBlock()
        i.beginIfBlock(f"nstep >= {STARTUP_STEPS}")
        i.beginIfBlock(f"nstep = {STARTUP_STEPS}")
        self.mark_sample("t")  # W_3 enters the history here: its one event sample
        self.push_history(ACCELERATION, "v")  # F at the last start-up state W_3
        i.endBlock()
        self.save_state()
        self.stage_time(1.0)
        predict_u = _combination(AB, ("u0", "u1", "u2", "u3"))
        predict_a = _combination(AB, ("a0", "a1", "a2", "a3"))
        self.move(f"xk + dt*({predict_u})*tmask", f"vk + dt*({predict_a})")
        if mode == "pec":
            self.mark_sample("ts")
        i.addComputePerDof("ap", ACCELERATION)
        i.addComputePerDof("up", "v")
        correct_u = _combination(AM, ("up", "u0", "u1", "u2"))
        correct_a = _combination(AM, ("ap", "a0", "a1", "a2"))
        self.move(f"xk + dt*({correct_u})*tmask", f"vk + dt*({correct_a})",
                  angle=f"phik + dt*({correct_u})*rmask")
        if mode == "pece":
            self.mark_sample("ts")
            self.push_history(ACCELERATION, "v")
        else:
            self.push_history("ap", "up")
        i.endBlock()
        self.advance_time()

    def verlet(self):
        i = self.i
        i.beginIfBlock("nstep = 0")
        i.addComputePerDof("a0", ACCELERATION)
        i.endBlock()
        i.addComputePerDof("v", "select(kmask, v, v + 0.5*dt*a0)")
        self.stage_time(1.0)
        self.move("x + dt*v*tmask", "v", angle="phi + dt*v*rmask")
        self.mark_sample("ts")
        i.addComputePerDof("a0", ACCELERATION)
        i.addComputePerDof("v", "select(kmask, v, v + 0.5*dt*a0)")
        self.advance_time()


def make_integrator(system, scheme, dt, layout=None, sample_parameter=None, angle_parameters=None):
    """Build the CustomIntegrator of a scheme for a DEMSystem.

    Parameters
    ----------
    system : DEMSystem
        Supplies masses, inertias, gravity, drag, motion laws and the start time ``system.time``.
    scheme : {"abm4_pece", "abm4_pec", "verlet"}
    dt : float
        Time step, ms.
    layout : DofLayout, optional
        Default :func:`dof_layout` of ``system`` with rotation.
    sample_parameter : str, optional
        Name of the plugin's event sample-time parameter (None without the plugin force).
    angle_parameters : dict of int -> str, optional
        Rotating body id -> name of its angle parameter in the plugin force.

    Returns
    -------
    openmm.CustomIntegrator
        Global variables ``t0``, ``nstep``, ``t``, ``ts`` (ms); per-DOF ``phi`` (rotation angle on z,
        rad) among others.
    """
    if scheme not in INTEGRATORS:
        raise ValueError(f"unknown integrator {scheme!r}; use one of {INTEGRATORS}")
    layout = dof_layout(system) if layout is None else layout
    integrator = openmm.CustomIntegrator(float(dt))
    for name in ("t0", "t", "ts"):
        integrator.addGlobalVariable(name, float(system.time))
    integrator.addGlobalVariable("nstep", 0.0)
    state = ["phi", "xk", "vk", "phik", "ap", "up"] + [f"{n}{k}" for n in "au" for k in range(4)]
    for name in state:
        integrator.addPerDofVariable(name, 0.0)
    # Kinematic positions and velocities at the stage time; constant for bodies that never move.
    integrator.addPerDofVariable("kx", 0.0)
    integrator.addPerDofVariable("kv", 0.0)
    if not (layout.n_harmonics or layout.n_rotations):
        kx = layout.values["kc"] + layout.values["kp"]
        integrator.setPerDofVariableByName("kx", np.ascontiguousarray(kx, dtype=float))
    for name, values in layout.values.items():
        integrator.addPerDofVariable(name, 0.0)
        # a NumPy array, not a list of Vec3: 150 times faster (seconds at 10^5 particles)
        integrator.setPerDofVariableByName(name, np.ascontiguousarray(values, dtype=float))
    integrator.setKineticEnergyExpression(KINETIC_ENERGY)
    builder = _Builder(integrator, system, layout, sample_parameter, angle_parameters or {})
    if scheme == "verlet":
        builder.verlet()
    else:
        builder.abm4(scheme.split("_")[1])
    return integrator
