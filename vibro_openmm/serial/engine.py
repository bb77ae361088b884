"""The serial reference engine: NumPy/SciPy only, no OpenMM (docs/design.md section 7).

Media particles move by the chosen integrator; boundary pseudo-particles are kinematic, set from
their body's motion law at every stage time. Contact events of boundary contacts are sampled once
per step (docs/model.md section 7). The overlap guard (:mod:`vibro_openmm.guard`) keeps the largest
overlap of every step's force evaluations and stops the run at the first step deeper than the
limit. Units: mm, ms, g; m/s, rad/ms; N, N mm; mJ.
"""

import numpy as np

from ..errors import UserError
from ..guard import OVERLAP_LIMIT, check_overlap_limit, overlap_error
from .forces import ForceField
from ..timestep import resolve_time_step
from .integrators import INTEGRATORS, make_integrator
from .recorder import EventRecorder

#: Steps between checks of the state for non-finite values and of the overlap guard.
CHECK_STEPS = 1000


class SerialEngine:
    """Runs a :class:`~vibro_openmm.system.DEMSystem` from its stored state and time.

    Parameters
    ----------
    system : DEMSystem
        Initial media state (positions, velocities, omega) and the time ``system.time``.
        The system object is not modified.
    integrator : {"abm4_pece", "abm4_pec", "verlet"}
    dt : float, optional
        Time step, ms; default :func:`vibro_openmm.contact.default_time_step` of the pair table's
        contact times.
    skin : float, optional
        Neighbour-list skin, mm (default: 0.2 of the smallest media radius).
    allow_unstable : bool
        Accept a dt past the scheme's stability limit (:mod:`vibro_openmm.timestep`).
    overlap_limit : float
        Largest overlap the guard allows, as a fraction of the smaller radius of a contact's pair
        (``run.overlap_limit``).

    Attributes
    ----------
    overlap_limit : float
    peak_overlap_fraction : float
        Largest overlap of every force evaluation of the steps taken since the engine started (a
        fraction of the smaller radius of the pair; evaluations of the energy alone not included).
    """

    def __init__(self, system, integrator="abm4_pece", dt=None, skin=None, allow_unstable=False,
                 overlap_limit=OVERLAP_LIMIT):
        self.overlap_limit = check_overlap_limit(overlap_limit)
        if integrator not in INTEGRATORS:
            raise UserError(f"integrator = {integrator!r} is not known; use one of {INTEGRATORS}")
        dt = resolve_time_step(system.table, integrator, dt, allow_unstable)
        self.system = system
        self.integrator_name = integrator
        self.dt = float(dt)
        self.field = ForceField(system, skin)
        self.recorder = EventRecorder(system, self.dt)
        self._scheme = make_integrator(integrator)
        n = system.n_media
        self._W = np.zeros((n, 6))
        self._W[:, 0:2] = system.positions[:n]
        self._W[:, 3:5] = system.velocities[:n]
        self._W[:, 5] = system.omega[:n]
        self._t0 = float(system.time)
        self._steps = 0
        self._fixed = all(m.is_fixed for m in system.motions)
        self._boundary_cache = (None, None)
        self.force_evaluations = 0
        self.peak_overlap_fraction = 0.0
        self._step_overlap = 0.0  # largest overlap of the step in progress
        self._over = None         # (step, overlap) of the first step deeper than the limit

    # ---------------------------------------------------------------------------------------
    # state

    @property
    def time(self):
        """Current time, ms."""
        return self._t0 + self._steps * self.dt

    @property
    def n_steps(self):
        """Steps taken since the start."""
        return self._steps

    def _boundary(self, t):
        if not self.system.n_boundary:
            return None
        key = 0.0 if self._fixed else t
        if self._boundary_cache[0] != key:
            self._boundary_cache = (key, self.system.boundary_state(t))
        return self._boundary_cache[1]

    def _full(self, media, column):
        """Media values with the boundary rows at the current time appended."""
        if not self.system.n_boundary:
            return media.copy()
        return np.concatenate([media, self._boundary(self.time)[column]])

    @property
    def positions(self):
        """Positions (N+M, 2), mm; boundary rows are the contour points P_j(t)."""
        return self._full(self._W[:, 0:2], 0)

    @property
    def velocities(self):
        """Velocities (N+M, 2), m/s; boundary rows the body velocity at P_j."""
        return self._full(self._W[:, 3:5], 1)

    @property
    def omega(self):
        """Angular velocities (N+M,), rad/ms; boundary rows the body's theta'(t)."""
        return self._full(self._W[:, 5], 2)

    @property
    def angle(self):
        """Rotation angles (N+M,), rad; boundary rows the body's theta(t)."""
        s = self.system
        theta = np.array([s.motions[b].angle(self.time) for b in s.body[s.n_media:]])
        return np.concatenate([self._W[:, 2], theta])

    # ---------------------------------------------------------------------------------------
    # dynamics

    def _evaluate(self, W, t):
        x, v, w = self.field.contact_space(W[:, 0:2], W[:, 3:5], W[:, 5], self._boundary(t))
        self.force_evaluations += 1
        return self.field.evaluate(x, v, w)

    def _deriv(self, W, t, sample):
        ev = self._evaluate(W, t)
        if len(ev.i):
            # over the smaller radius of a media pair, the ball's of a boundary pair (a boundary
            # row's radius is its arc's reach)
            r = self.field.radius
            small = np.where(ev.j < self.field.n_media, np.minimum(r[ev.i], r[ev.j]), r[ev.i])
            self._step_overlap = max(self._step_overlap, float(np.max(ev.pair.delta / small)))
        if sample:
            self.recorder.sample(t, ev)
        n = len(W)
        f = np.empty_like(W)
        f[:, 0:3] = W[:, 3:6]
        f[:, 3:5] = ev.forces[:n] / self.field.mass[:, None]
        f[:, 5] = ev.torques[:n] / self.field.inertia
        return f

    def step(self, n=1):
        """Advance ``n`` steps of dt; raise :class:`~vibro_openmm.guard.GuardError` naming the first
        step whose force evaluations overlapped deeper than :attr:`overlap_limit`, and
        FloatingPointError once the state is non-finite or media have left the container
        (:meth:`DEMSystem.escaped_media`).

        The guards are checked every :data:`CHECK_STEPS` steps and at the end (the overlap guard
        first: its step is the earliest known failure); the engine is left at the state checked.
        """
        n = int(n)
        for k in range(1, n + 1):
            self._step_overlap = 0.0
            self._W = self._scheme.step(self._W, self.time, self.dt, self._deriv)
            self._steps += 1
            self.peak_overlap_fraction = max(self.peak_overlap_fraction, self._step_overlap)
            if self._over is None and self._step_overlap > self.overlap_limit:
                self._over = (self._steps, self._step_overlap)
            if k % CHECK_STEPS == 0 or k == n:
                self._check()

    def _check(self):
        """Raise the overlap guard's GuardError, or FloatingPointError for a non-finite state or
        media that left the container."""
        if self._over is not None:
            (step, worst), self._over = self._over, None
            raise overlap_error(worst, step, self._t0 + step * self.dt, self.overlap_limit,
                                self.dt, float(np.nanmin(self.system.table.contact_time)))
        hint = (f"(dt = {self.dt} ms): check dt against the contact time and the initial state "
                "for NaN or deep overlaps")
        if not np.isfinite(self._W).all():
            raise FloatingPointError(f"the state became non-finite by t = {self.time} ms {hint}")
        escaped = self.system.escaped_media(self._W[:, 0:2], self.time)
        if escaped.size:
            raise FloatingPointError(f"{escaped.size} media left the container by t = "
                                     f"{self.time} ms {hint}")

    def run(self, duration):
        """Advance by ``duration`` ms (rounded to a whole number of steps)."""
        self.step(int(round(duration / self.dt)))

    def drain_events(self):
        """Boundary contact events finished since the last call (array of EVENT_DTYPE)."""
        return self.recorder.drain()

    # ---------------------------------------------------------------------------------------
    # energies

    def kinetic_energy(self):
        """Kinetic energy of the media, 1/2 m v^2 + 1/2 I omega^2, mJ."""
        W = self._W
        return float(0.5 * np.sum(self.field.mass * (W[:, 3] ** 2 + W[:, 4] ** 2))
                     + 0.5 * np.sum(self.field.inertia * W[:, 5] ** 2))

    def elastic_energy(self):
        """Elastic energy stored in the contacts of the current state, mJ."""
        return float(np.sum(self._evaluate(self._W, self.time).pair.energy))

    # ---------------------------------------------------------------------------------------
    # checkpoints

    def get_state(self):
        """Everything needed to resume bit-identically (copies)."""
        return {"W": self._W.copy(), "t0": self._t0, "steps": self._steps, "dt": self.dt,
                "integrator": self.integrator_name, "scheme": self._scheme.get_state(),
                "neighbours": self.field.neighbours.get_state(),
                "recorder": self.recorder.get_state()}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (of an engine of the same system)."""
        if state["integrator"] != self.integrator_name or state["dt"] != self.dt:
            raise UserError(f"state of integrator {state['integrator']!r} with dt = {state['dt']} "
                            f"cannot be set on an engine with {self.integrator_name!r}, dt = "
                            f"{self.dt}: create the engine with the same integrator and dt")
        self._W = state["W"].copy()
        self._t0, self._steps = state["t0"], state["steps"]
        self._over = None
        self._scheme.set_state(state["scheme"])
        self.field.neighbours.set_state(state["neighbours"])
        self.recorder.set_state(state["recorder"])
