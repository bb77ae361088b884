"""The time step: its default from the contact time, and the stability limit of each scheme.

Every engine and the job take their time step through :func:`resolve_time_step`, so the default
and the refusal past the limit are the same everywhere. Units: ms.
"""

import numpy as np

from .contact import default_time_step
from .errors import UserError

#: Linear stability of each scheme as dt / t_c, with t_c = pi / omega the half period of an
#: undamped oscillator x'' = -omega^2 x: ABM4 amplifies it slightly at every omega dt, and the limit
#: is where the amplitude gains 1% per half period (omega dt = 0.505 for PECE, 0.216 for PEC; the
#: spectral radius of the scheme's linear recurrence, re-measured in tests/test_serial.py); Verlet
#: is neutral up to omega dt = 2.
LINEAR_STABILITY = {"abm4_pece": 0.505 / np.pi, "abm4_pec": 0.216 / np.pi, "verlet": 2.0 / np.pi}

#: Stability limit of each scheme on real contacts, dt / t_c (t_c the Hertz contact time at the
#: reference speed): 0.9 x the largest dt at which no elastic Hertz case ran away (energy doubled)
#: in scripts/bench_stability.py (a ball clamped between two walls and a 100-ball bed: PECE 0.099,
#: PEC 0.043, Verlet 0.31; benchmarks/stability.json). A lasting Hertz contact is stiffer than
#: the linear oscillator of the same half period, so these lie below LINEAR_STABILITY.
STABILITY_LIMIT = {"abm4_pece": 0.089, "abm4_pec": 0.039, "verlet": 0.28}

#: Accuracy warnings of schemes that are stable but measurably wrong on dense beds, by scheme.
#: ABM4 PEC (one force evaluation per step, the history keeps the forces of the predicted state):
#: on the 2,016-ball vibrating bed of scripts/bench_accuracy.py (2 ms, CPU platform) it records 598,
#: 518 and 330 wall contact events at dt = t_c/50, t_c/100, t_c/200 with mean approach speeds of
#: 0.071, 0.074 and 0.103 m/s, where PECE and Verlet record 160-190 events at 0.14-0.17 m/s (the
#: converged bed: 167 events, 0.163 m/s); the H100 shows the same (benchmarks/README.md). A likely
#: cause: its amplification grows far faster with omega dt than PECE's (LINEAR_STABILITY), and the
#: lattice and wall-contact modes of a dense packing are several times stiffer than the binary
#: contact that sets t_c.
ACCURACY_WARNINGS = {
    "abm4_pec": "integrator abm4_pec over-counts wall contact events 2-3x (at half the approach "
                "speed) on dense beds even at dt = t_c/200 (benchmarks/README.md); use abm4_pece "
                "(the default) for technology results",
}


def shortest_contact_time(table):
    """Shortest finite contact time of a pair table, ms (None when it has none)."""
    times = np.asarray(table.contact_time, dtype=float)
    finite = times[np.isfinite(times)]
    return float(finite.min()) if finite.size else None


def check_stability(integrator, dt, contact_time, allow_unstable=False, name="dt"):
    """Refuse ``dt`` (ms) past the stability limit of ``integrator`` for ``contact_time`` (ms)."""
    limit = STABILITY_LIMIT[integrator] * contact_time
    if dt > limit and not allow_unstable:
        raise UserError(f"{name} = {dt:.4g} ms is past the stability limit of {integrator} "
                        f"({limit:.4g} ms = {STABILITY_LIMIT[integrator]:.3f} of the shortest "
                        f"contact time {contact_time:.4g} ms); use a time step <= {limit:.4g} ms, "
                        "or force it (--force)")


def resolve_time_step(table, integrator, dt=None, allow_unstable=False):
    """The time step of a run, ms: ``dt`` checked, or the default fraction of the contact time."""
    t_c = shortest_contact_time(table)
    if dt is None:
        if t_c is None:
            raise UserError("dt = None but the pair table has no contact time; give dt in ms")
        dt = default_time_step(t_c)
    if not dt > 0:
        raise UserError(f"dt = {dt!r} ms: give a positive time step in ms")
    if t_c is not None:
        check_stability(integrator, dt, t_c, allow_unstable)
    return float(dt)


def steps_covering(duration, dt):
    """Number of steps of ``dt`` (ms) that reach ``duration`` (ms): ceil(duration / dt), less a
    tolerance of 1e-9 step, so that a run ends at or after the time asked (a window's last whole
    vibration period is not lost to rounding) and a duration of a whole number of steps gets no
    extra step."""
    return int(np.ceil(duration / dt - 1e-9))
