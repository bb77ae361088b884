"""The overlap guard of both engines: the limit, the error, the step it names and its message.

The engines keep, for every step, the largest overlap of the step's force evaluations (every
evaluation that computes forces: the start-up stages, predictor and corrector alike), as a fraction
of the smaller radius of the pair: :class:`~vibro_openmm.engine.runner.OpenMMEngine` through the
plugin force's overlap record (``DEMContactForce.getStepMaxOverlapFractions``, read once per
``step(n)``), :class:`~vibro_openmm.serial.SerialEngine` from its own evaluations. Each judges the
steps of a ``step(n)`` at its end: the first step deeper than the limit stops the run with a
:class:`GuardError` naming that step, so the verdict and its step do not depend on how a run is cut
into blocks (output intervals). Units: ms; overlaps as fractions of a radius.
"""

from .contact import DEFAULT_DT_FRACTION
from .errors import UserError

#: Default largest overlap, as a fraction of the smaller radius of the pair (the Hertz laws assume
#: small overlaps; a well-resolved impact of steel balls overlaps about 0.1% of the radius, one of
#: a soft test material at 1 m/s about 6%): the default of the scene key ``run.overlap_limit``.
OVERLAP_LIMIT = 0.1


class GuardError(UserError):
    """A run stopped by a guard (non-finite state, media out of the container, excessive overlap).

    Attributes
    ----------
    step : int or None
        The overlap guard's first step deeper than the limit, counted from the engine's start
        (``n_steps``); None for the other guards and the initial state.
    """

    def __init__(self, message, step=None):
        super().__init__(message)
        self.step = step


def check_overlap_limit(limit):
    """``limit`` as a float; a UserError unless it is in (0, 0.5] (a fraction of a radius)."""
    value = float(limit)
    if not 0.0 < value <= 0.5:
        raise UserError(f"overlap_limit = {limit!r}; give the largest overlap allowed as a "
                        "fraction of the particle radius in (0, 0.5] (default "
                        f"{OVERLAP_LIMIT:g})")
    return value


def first_step_over(overlaps, limit):
    """Index of the first of ``overlaps`` (the largest overlap of each step, fractions) above
    ``limit``, or None; NaN is never above."""
    for k, value in enumerate(overlaps):
        if value > limit:
            return k
    return None


def time_step_too_long(dt, contact_time):
    """Whether the time step ``dt`` exceeds the default fraction of the shortest contact time
    ``contact_time`` (both ms; :data:`~vibro_openmm.contact.DEFAULT_DT_FRACTION`)."""
    return dt / contact_time > DEFAULT_DT_FRACTION * (1.0 + 1e-9)


def time_step_note(dt, contact_time):
    """What the time step says of a run a guard stopped, a clause: too long where
    :func:`time_step_too_long`, else not the likely cause (``dt``, ``contact_time`` in ms)."""
    where = (f"the time step dt = {dt:g} ms is {dt / contact_time:.3g} of the shortest contact "
             f"time {contact_time:g} ms")
    if time_step_too_long(dt, contact_time):
        return (f"{where}, longer than the default {DEFAULT_DT_FRACTION:g} of it, and probably "
                "too long for the contact stiffness: use the default time step or a shorter one")
    return (f"{where}, the default {DEFAULT_DT_FRACTION:g} of it or less, so it resolves the "
            "contacts and is not the likely cause")


def overlap_error(worst, step, time, limit, dt, contact_time, searched=None):
    """The :class:`GuardError` of step ``step`` (at ``time``, ms), the first whose overlap
    ``worst`` exceeded ``limit`` (fractions of the radius), with its likely cause.

    Parameters
    ----------
    dt, contact_time : float
        Time step and shortest contact time, ms (:func:`time_step_note`).
    searched : tuple of (float, float), optional
        On the OpenMM engine with the plugin force: the scene's design depth, as a fraction of the
        largest media radius, and the design speed (m/s) it is sized for
        (:func:`~vibro_openmm.engine.builder.design_overlap`); the limit is never above that depth.
    """
    note = time_step_note(dt, contact_time)
    if time_step_too_long(dt, contact_time):
        cause = note
    elif searched is not None and limit >= searched[0]:
        cause = (f"{note}; the limit is the scene's design depth, 4 times the overlap of a "
                 f"head-on impact at the design speed {searched[1]:g} m/s (docs/engine.md): the "
                 "media press deeper than the scene's motions and start speeds make impacts")
    else:
        deepest = "" if searched is None else \
            f" up to {searched[0]:.3g}, the scene's design depth"
        cause = (f"{note}: the media press this deep (soft media, fast impacts), beyond the small "
                 "overlaps the contact laws assume; use stiffer media or a gentler motion, or "
                 f"allow deeper overlaps (run.overlap_limit{deepest})")
    return GuardError(f"an overlap of {worst:.3g} of the particle radius at step {step} (t = "
                      f"{time:g} ms) exceeds the limit {limit:.3g}: {cause}", step=step)
