"""The OpenMM engine: a DEMSystem in an OpenMM Context, stepped in blocks with guards and checkpoints.

:class:`OpenMMEngine` has the interface of :class:`vibro_openmm.serial.SerialEngine` (``step``,
``run``, ``time``, ``positions``, ``velocities``, ``omega``, ``angle``, ``drain_events``,
``kinetic_energy``, ``elastic_energy``, ``get_state`` / ``set_state``), so the validation cases and
the tests can take either. :meth:`OpenMMEngine.run_blocks` is the production loop: blocks of steps,
events drained after each, a progress callback, and guards.

Guards (checked after every ``step(n)``, so after every block, and on the initial state):

* an overlap deeper than :attr:`OpenMMEngine.overlap_limit` (``run.overlap_limit``, default
  :data:`~vibro_openmm.guard.OVERLAP_LIMIT` = 10% of the smaller radius of a contact) in any force
  evaluation of any step: the plugin force records the largest overlap of each step on the device
  and the guard reads that record once per ``step(n)`` (:mod:`vibro_openmm.guard`), so it names the
  first step deeper than the limit whatever the blocks; a step too large for the stiffness drives
  particles through each other, soft media at speed press deep at any step;
* a non-finite position or velocity;
* media outside the container.

A guard stops the run with :class:`~vibro_openmm.guard.GuardError` naming the likely cause (the
time step against the contact time, deep contacts at a time step that resolves them, or overlaps
already present at the start) and :meth:`OpenMMEngine.run_blocks` restores the last good state,
which stays the last checkpoint written. Checkpoints hold the OpenMM Context checkpoint (positions,
velocities, the integrator's per-DOF and global variables: the Adams history, the step count and
the time), the plugin's open-contact state and the events not yet drained, so a resumed run
continues exactly. Units: mm, ms, g; m/s; rad/ms; mJ.
"""

import numpy as np
import openmm
from scipy.spatial import cKDTree

from ..checkpoint import read_checkpoint, write_checkpoint
from ..errors import UserError
from ..events import concatenate_events, events_from_flat
from ..geometry.arcs import arc_contact
from ..guard import (OVERLAP_LIMIT, GuardError, check_overlap_limit, first_step_over,
                     overlap_error, time_step_note, time_step_too_long)
from ..timestep import resolve_time_step
from .builder import build_system, design_speed
from .integrators import INTEGRATORS, dof_layout, make_integrator
from .native import make_native_integrator, native_unavailable
from .platforms import choose_platform, device_properties

#: Default number of steps per block of :meth:`OpenMMEngine.run_blocks`.
BLOCK_STEPS = 1000


class OpenMMEngine:
    """Runs a :class:`~vibro_openmm.system.DEMSystem` on an OpenMM platform.

    Parameters
    ----------
    system : DEMSystem
        Initial media state and start time ``system.time``; not modified.
    integrator : {"abm4_pece", "abm4_pec", "verlet"}
    dt : float, optional
        Time step, ms; default :func:`vibro_openmm.contact.default_time_step` of the contact times.
    platform : str, optional
        OpenMM platform name; default :func:`~.platforms.default_platform`.
    precision : str, optional
        ``single``, ``mixed`` or ``double`` (CUDA, OpenCL); see :func:`~.platforms.choose_platform`.
    fused : bool, optional
        Plugin fused mode (see :func:`~.builder.build_system`).
    allow_unstable : bool
        Accept a dt past the scheme's stability limit (:mod:`vibro_openmm.timestep`).
    integrator_impl : {"native", "custom"}
        ``native``: the plugin's DEMAdamsIntegrator (:mod:`.native`) where the scheme and platform
        have a native kernel, else the CustomIntegrator (said in :attr:`reasons`); ``custom``: the
        CustomIntegrator of :mod:`.integrators`.
    device_index : int, optional
        The device to run on, among those CUDA or OpenCL sees (the ``DeviceIndex`` context
        property); ignored on CPU and Reference, which :attr:`reasons` then says.
    overlap_limit : float
        Largest overlap the guard allows, as a fraction of the smaller radius of a contact's pair
        (``run.overlap_limit``); :attr:`overlap_limit` may be lower.

    Attributes
    ----------
    reasons : list of str
        What the builder included and why, and the platform and precision used.
    native : bool
        Whether the native integrator runs.
    peak_overlap_fraction : float
        Largest overlap of the steps the guard has judged since the engine started (a fraction
        of the smaller radius of the pair; with the plugin force every evaluation of every step,
        without it the states after each ``step(n)``).
    """

    def __init__(self, system, integrator="abm4_pece", dt=None, platform=None, precision=None,
                 fused=None, allow_unstable=False, integrator_impl="native", device_index=None,
                 overlap_limit=OVERLAP_LIMIT):
        self.requested_overlap_limit = check_overlap_limit(overlap_limit)
        if integrator not in INTEGRATORS:
            raise UserError(f"integrator = {integrator!r} is not known; use one of {INTEGRATORS}")
        if integrator_impl not in ("native", "custom"):
            raise UserError(f"integrator_impl = {integrator_impl!r} is not known; use 'native' or "
                            "'custom'")
        dt = resolve_time_step(system.table, integrator, dt, allow_unstable)
        self.system = system
        self.integrator_name = integrator
        self.dt = float(dt)
        plat, properties, used = choose_platform(platform, precision)
        built = build_system(system, fused, double_elastic=plat.getName() == "CPU")
        self.built = built
        self.force = built.contact_force
        sample, angles = None, {}
        if self.force is not None:
            sample = self.force.sampleTimeParameter()
            angles = {b: self.force.bodyAngleParameter(b) for b in self.force.getRotatingBodies()}
        why_not = native_unavailable(integrator, plat.getName()) if integrator_impl == "native" else \
            "integrator_impl = 'custom'"
        self.native = why_not is None
        if self.native:
            self.integrator = make_native_integrator(system, integrator, self.dt, built.rotation,
                                                     sample, angles)
        else:
            self.integrator = make_integrator(system, integrator, self.dt,
                                              dof_layout(system, built.rotation), sample, angles)
        self.platform_name, self.precision = plat.getName(), used
        pinned, device_note = device_properties(self.platform_name, device_index)
        try:
            self.context = openmm.Context(built.system, self.integrator, plat,
                                          {**properties, **pinned})
        except openmm.OpenMMException as err:
            if pinned and "DeviceIndex" in str(err):
                raise UserError(f"device index {device_index}: the {self.platform_name} platform "
                                f"has no such device ({err}); give an index below the number of "
                                "devices it sees (nvidia-smi -L lists them)") from None
            raise
        self.reasons = built.reasons + [f"platform {self.platform_name}, {used} precision",
                                        "native integrator" if self.native else
                                        f"CustomIntegrator: {why_not}"]
        if pinned:
            self.reasons.append(f"device index {device_index}")
        elif device_note:
            self.reasons.append(device_note)
        self._set_initial_state()
        self._pending = []
        self.peak_overlap_fraction = 0.0
        self._check()

    # ---------------------------------------------------------------------------------------
    # state

    def _set_initial_state(self):
        s = self.system
        x = np.zeros((s.n_particles, 3))
        v = np.zeros((s.n_particles, 3))
        x[:, 0:2], v[:, 0:2], v[:, 2] = s.positions, s.velocities, s.omega
        if s.n_boundary:
            p, vp, w, _ = s.boundary_state(s.time)
            n = s.n_media
            x[n:, 0:2], v[n:, 0:2], v[n:, 2] = p, vp, w
        self.context.setPositions(x)
        self.context.setVelocities(v)

    def _state(self, **what):
        return self.context.getState(**what)

    @property
    def time(self):
        """Current time, ms."""
        return self.integrator.getGlobalVariableByName("t")

    @property
    def n_steps(self):
        """Steps taken since the start."""
        return int(round(self.integrator.getGlobalVariableByName("nstep")))

    @property
    def positions(self):
        """Positions (N+M, 2), mm; boundary rows are the contour points P_j(t)."""
        return np.asarray(self._state(getPositions=True).getPositions(asNumpy=True)._value)[:, 0:2]

    def _velocity_dofs(self):
        return np.asarray(self._state(getVelocities=True).getVelocities(asNumpy=True)._value)

    @property
    def velocities(self):
        """Velocities (N+M, 2), m/s; boundary rows the body velocity at P_j."""
        return self._velocity_dofs()[:, 0:2]

    @property
    def omega(self):
        """Angular velocities (N+M,), rad/ms; boundary rows the body's theta'(t)."""
        return self._velocity_dofs()[:, 2].copy()

    @property
    def angle(self):
        """Rotation angles (N+M,), rad; boundary rows the body's theta(t)."""
        s = self.system
        phi = np.array([p[2] for p in self.integrator.getPerDofVariableByName("phi")])
        t = self.time
        for row in range(s.n_media, s.n_particles):
            phi[row] = s.motions[s.body[row]].angle(t)
        return phi

    def kinetic_energy(self):
        """Kinetic energy of the media, 1/2 m v^2 + 1/2 I omega^2, mJ."""
        return float(self._state(getEnergy=True).getKineticEnergy()._value)

    def elastic_energy(self):
        """Elastic energy stored in the contacts of the current state, mJ."""
        return float(self._state(getEnergy=True).getPotentialEnergy()._value)

    # ---------------------------------------------------------------------------------------
    # dynamics

    def _contact_time(self):
        return float(np.nanmin(self.system.table.contact_time))

    def _guard_cause(self):
        note = time_step_note(self.dt, self._contact_time())
        return note if time_step_too_long(self.dt, self._contact_time()) else \
            f"{note}; check the start (overlapping or fast media) and the materials"

    def step(self, n=1):
        """Advance ``n`` steps of dt; raise :class:`GuardError` if the state went bad.

        On the Reference and CPU platforms the plugin's Verlet list is rebuilt from the state the
        call starts at, as a restored Context builds it (its cell order, and on CPU the threads'
        row ranges, set the order of the force sums): a run restored between two calls
        (:meth:`set_state`) goes on bit for bit as the run that made the calls straight through.
        The guards judge every step of the ``n`` at their end (the overlap guard names the first
        step deeper than :attr:`overlap_limit`). On a guard the engine is left at the state after
        the ``n`` steps; :meth:`run_blocks` restores the last good one.
        """
        first = self.n_steps
        if int(n) > 0 and self.force is not None and self.platform_name in ("Reference", "CPU"):
            self.force.updateParametersInContext(self.context)   # the list is rebuilt from here
        try:
            self.integrator.step(int(n))
        except openmm.OpenMMException as error:
            raise GuardError(f"the run failed by t = {self.time:g} ms ({error}): "
                             f"{self._guard_cause()}") from error
        self._check(first)

    def run(self, duration):
        """Advance by ``duration`` ms (rounded to a whole number of steps)."""
        self.step(int(round(duration / self.dt)))

    def _largest_radius(self):
        return float(self.system.radius[~self.system.is_boundary].max())

    @property
    def overlap_limit(self):
        """Largest overlap allowed, as a fraction of the smaller radius of a contact: the one
        asked for (``overlap_limit``, default :data:`OVERLAP_LIMIT`), or less where the scene is
        designed for less (:func:`~.builder.design_overlap` over the largest media radius)."""
        covered = self.built.max_overlap
        if covered is None:
            return self.requested_overlap_limit
        return min(self.requested_overlap_limit, covered / self._largest_radius())

    def _step_overlaps(self, n):
        """The largest overlap of each of the last ``n`` steps (list of ``n`` fractions of the
        smaller radius of the pair), the record cleared: with the plugin force its overlap record
        of every evaluation since the last read (``DEMContactForce.getStepMaxOverlapFractions``;
        single precision on CUDA and OpenCL); without it only the current state's
        (:meth:`max_overlap_fraction`), for the last step."""
        if self.force is None:
            return [0.0] * (n - 1) + [self.max_overlap_fraction()] if n > 0 else []
        record = list(self.force.getStepMaxOverlapFractions(self.context))
        return (record + [0.0] * n)[:n]

    def max_overlap_fraction(self):
        """Largest contact overlap over the smaller radius of its pair at the current state,
        searched on the host (a k-d tree; the initial state's guard)."""
        s = self.system
        x = self.positions
        n = s.n_media
        r = s.radius
        worst = 0.0
        # an unbalanced tree builds several times faster and queries as fast (scipy's docs)
        tree = cKDTree(x[:n], balanced_tree=False, compact_nodes=False)
        r_media = r[:n]
        pairs = tree.query_pairs(2.0 * r_media.max(), output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            gap = x[i] - x[j]
            distance = np.hypot(gap[:, 0], gap[:, 1])
            if r_media.min() == r_media.max():  # one media size: the closest pair decides
                worst = max(worst, float(2.0 - distance.min() / r_media[0]))
            else:
                delta = r[i] + r[j] - distance
                worst = max(worst, float(np.max(delta / np.minimum(r[i], r[j]))))
        if s.n_boundary:
            normals = s.boundary_state(self.time)[3]
            # candidates by the contour points P_j within the reach of every arc
            found = tree.sparse_distance_matrix(cKDTree(x[n:]), r[:n].max() + r[n:].max(),
                                                output_type="ndarray")
            if len(found):
                i, jb = found["i"], found["j"]
                u = x[i] - x[n + jb]
                touch, delta, _, _ = arc_contact(u[:, 0], u[:, 1], normals[jb, 0], normals[jb, 1],
                                                 s.curvature[n + jb], s.arc_start[n + jb],
                                                 s.arc_end[n + jb], r[i])
                if touch.any():
                    worst = max(worst, float(np.max(delta[touch] / r[i[touch]])))
        return worst

    def _check(self, first=None):
        """The guards on the steps since ``first`` (:attr:`n_steps` before them); None: on the
        initial state. The overlap guard goes first: its step is the earliest known failure."""
        limit = self.overlap_limit
        if first is not None:
            overlaps = np.asarray(self._step_overlaps(self.n_steps - first), float)
            seen = overlaps[np.isfinite(overlaps)]
            if seen.size:
                self.peak_overlap_fraction = max(self.peak_overlap_fraction, float(seen.max()))
            k = first_step_over(overlaps, limit)
            if k is not None:
                step = first + k + 1
                covered = self.built.max_overlap
                searched = None if covered is None else \
                    (covered / self._largest_radius(), design_speed(self.system))
                raise overlap_error(float(overlaps[k]), step, self.system.time + step * self.dt,
                                    limit, self.dt, self._contact_time(), searched)
        x = self.positions
        v = self._velocity_dofs()
        if not (np.isfinite(x).all() and np.isfinite(v).all()):
            raise GuardError(f"the state became non-finite (NaN) by t = {self.time:g} ms: "
                             f"{self._guard_cause()}")
        escaped = self.system.escaped_media(x[:self.system.n_media], self.time)
        if escaped.size:
            raise GuardError(f"{escaped.size} media left the container by t = {self.time:g} ms "
                             f"(medium {int(escaped[0])} at {x[escaped[0]].round(1).tolist()} mm): "
                             f"{self._guard_cause()}")
        if first is None:
            worst = self.max_overlap_fraction()
            if worst > limit:
                raise GuardError(f"initial state: an overlap of {worst:.3g} of the particle radius "
                                 f"exceeds the limit {limit:.3g}; the start is overlapping: "
                                 f"place the media apart (regenerate the fill)")

    def drain_events(self):
        """Boundary contact events finished since the last call (array of EVENT_DTYPE)."""
        self._collect_events()
        out = concatenate_events(self._pending)
        self._pending = []
        return out

    def _collect_events(self):
        if self.force is not None:
            events = events_from_flat(self.force.getEvents(self.context))
            if len(events):
                self._pending.append(events)

    def run_blocks(self, duration, block_steps=BLOCK_STEPS, progress=None, checkpoint=None):
        """Advance by ``duration`` ms in blocks; drain events; report; guard; checkpoint.

        Parameters
        ----------
        duration : float
            ms, rounded to a whole number of steps.
        block_steps : int
            Steps per block.
        progress : callable, optional
            ``progress(engine, events)`` after every good block, with the events of that block.
        checkpoint : str or os.PathLike, optional
            File rewritten (atomically) with :meth:`get_state` after every good block.

        Returns
        -------
        ndarray of EVENT_DTYPE
            The events of the whole run.

        Raises
        ------
        GuardError
            The engine is back at the last good state (the one in ``checkpoint``).
        """
        total = int(round(duration / self.dt))
        good = self.get_state()
        if checkpoint is not None:
            save_checkpoint(checkpoint, good)
        blocks = []
        done = 0
        while done < total:
            n = min(int(block_steps), total - done)
            try:
                self.step(n)
            except GuardError:
                self.set_state(good)
                raise
            done += n
            events = self.drain_events()
            blocks.append(events)
            good = self.get_state()
            if checkpoint is not None:
                save_checkpoint(checkpoint, good)
            if progress is not None:
                progress(self, events)
        return concatenate_events(blocks)

    # ---------------------------------------------------------------------------------------
    # checkpoints

    def get_state(self):
        """Everything needed to resume exactly: Context checkpoint, open contacts, undrained events."""
        self._collect_events()
        contacts = np.array(self.force.getContactState(self.context), dtype=np.float64) \
            if self.force is not None else None
        return {"checkpoint": bytes(self.context.createCheckpoint()), "contacts": contacts,
                "events": [e.copy() for e in self._pending], "dt": self.dt,
                "integrator": self.integrator_name, "native": self.native}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (of an engine of the same system)."""
        if state["integrator"] != self.integrator_name or state["dt"] != self.dt or \
                state.get("native", False) != self.native:
            raise UserError(f"state of integrator {state['integrator']!r} with dt = {state['dt']} "
                            f"(native {state.get('native', False)}) cannot be set on an engine "
                            f"with {self.integrator_name!r}, dt = {self.dt} (native "
                            f"{self.native}): create the engine with the same integrator, dt and "
                            "integrator_impl")
        self.context.loadCheckpoint(state["checkpoint"])
        if self.force is not None:
            # discard the events and the overlap record of the abandoned trajectory
            self.force.getEvents(self.context)
            self.force.getStepMaxOverlapFractions(self.context)
            self.force.setContactState(self.context,
                                       np.asarray(state["contacts"], dtype=np.float64).tolist())
        self._pending = [e.copy() for e in state["events"]]


def save_checkpoint(path, state):
    """Write an engine state (:meth:`OpenMMEngine.get_state` or the serial engine's, plain data:
    the Context checkpoint is bytes) to ``path`` atomically, an HDF5 file of
    :func:`vibro_openmm.checkpoint.write_checkpoint` (a failed write leaves the old file intact)."""
    write_checkpoint(path, {"engine": state})


def load_checkpoint(path):
    """Read an engine state written by :func:`save_checkpoint` (nothing in the file is run:
    :func:`vibro_openmm.checkpoint.read_checkpoint`; a damaged file is a UserError)."""
    saved = read_checkpoint(path)
    if not isinstance(saved.get("engine"), dict):
        raise UserError(f"{path} holds no engine state; give a file of save_checkpoint")
    return saved["engine"]
