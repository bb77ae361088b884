"""A run that knows when it has enough: the stop rule of ``run.until_converged``.

After the observation window opens, a run with ``run.until_converged`` (or ``vibro-openmm run
--until-converged``) goes on in blocks until the relative 95% half-widths (``<q>_hw / <q>``, from
the batch means over vibration periods of :mod:`~vibro_openmm.technology.batchmeans`) of the
chosen quantities all lie below the target, or the maximum time is reached. The check runs only at
the first block end after each whole batch period from the window start, when the number of
complete batches has grown, so the decision depends on complete batches alone: it is
deterministic, and a resumed run decides exactly as an uninterrupted one. Method in
docs/technology.md section 8.

Units: ms; relative half-widths are fractions (0.05: 5 %).
"""

import math
from dataclasses import dataclass

import numpy as np

from scipy import stats as _scipy_stats

from ..errors import UserError
from ..timestep import steps_covering
from .batchmeans import CONFIDENCE, ESTIMATES, batch_period

#: Levels that must converge: "bins" (every hit part bin and the part level) or "part".
LEVELS = ("bins", "part")
#: Default ``run.convergence_target``: the largest relative 95% half-width, a fraction.
DEFAULT_TARGET = 0.05
#: Default ``run.convergence_quantities``.
DEFAULT_QUANTITIES = ("rate", "mean_v_n", "energy_flux")
#: Default ``run.convergence_level``.
DEFAULT_LEVEL = "bins"
#: Quantities that can be asked to converge (the estimates with a half-width).
QUANTITIES = ESTIMATES
#: ``stop_reason`` of a run stopped by the target, and of one that reached its maximum time.
STOP_TARGET = "target"
STOP_MAXIMUM = "max_duration"
#: Complete batches the first interval needs.
MIN_BATCHES = 2


@dataclass(frozen=True)
class ConvergenceRule:
    """What must converge, and where the checks fall.

    Attributes
    ----------
    target : float
        Largest relative 95% half-width allowed, in (0, 1).
    quantities : tuple of str
        Names from :data:`QUANTITIES`.
    level : {"bins", "part"}
    part_bodies : tuple of int
        Body indices checked: the bodies with role "part" (every body where none has it).
    window_start : float
        Window start after the start of the vibration run, ms.
    period : float
        Batch length, ms (:func:`~vibro_openmm.technology.batchmeans.batch_period`).
    dt : float
        Time step, ms.
    max_duration : float
        Longest vibration run, ms (whole time steps).
    """

    target: float
    quantities: tuple
    level: str
    part_bodies: tuple
    window_start: float
    period: float
    dt: float
    max_duration: float

    def check_step(self, k):
        """The first step at or after the end of batch ``k`` (k whole periods after the window
        start), counted from the start of the vibration run."""
        return int(math.ceil((self.window_start + k * self.period) / self.dt - 1e-9))

    def record(self):
        """The rule as recorded in results.h5's ``/provenance``: ``convergence_target``,
        ``convergence_level``, ``convergence_quantities`` (comma-separated) and ``max_duration``
        (ms)."""
        return {"convergence_target": self.target, "convergence_level": self.level,
                "convergence_quantities": ",".join(self.quantities),
                "max_duration": self.max_duration}


def convergence_rule(scene, window, duration, dt, switch="run.until_converged = true",
                     cap="run.duration_ms"):
    """The :class:`ConvergenceRule` of a scene's run, checked against its maximum time.

    Parameters
    ----------
    scene : Scene
        Its ``run.convergence_*`` keys (checked by the schema) and body roles.
    window : ObservationWindow
        The run's observation window (of a run of ``duration``).
    duration : float
        Maximum simulated time of the vibration run as given, ms (the run takes it in whole time
        steps).
    dt : float
        Time step, ms.
    switch, cap : str
        What turned the rule on and what set ``duration``, for the error message.

    Raises
    ------
    UserError
        The maximum time ends before the window start plus :data:`MIN_BATCHES` whole batch
        periods: no interval could ever exist.
    """
    run = scene.data["run"]
    period = batch_period(window)
    need = window.start + MIN_BATCHES * period
    longest = steps_covering(duration, dt) * dt
    if longest < need - 1e-9 * period:
        raise UserError(
            f"{switch}: {cap} = {duration:.4g} ms ends before the observation window start "
            f"({window.start:.4g} ms) plus {MIN_BATCHES} whole vibration periods of "
            f"{period:.4g} ms, at {need:.4g} ms: no 95% interval can exist; give a maximum time "
            f"of at least {need:.4g} ms (run.max_duration_ms or --duration), or start the window "
            "earlier (technology.observe_from_ms)")
    return ConvergenceRule(float(run["convergence_target"]), tuple(run["convergence_quantities"]),
                           run["convergence_level"], checked_bodies(scene), float(window.start),
                           float(period), float(dt), float(longest))


def checked_bodies(scene):
    """Body indices whose intervals are checked: those with role "part", every body where none
    has it."""
    bodies = scene.data["bodies"]
    return tuple(k for k, b in enumerate(bodies) if b["role"] == "part") or \
        tuple(range(len(bodies)))


def relative_half_widths(table, quantity):
    """``|<quantity>_hw / <quantity>|`` per row of a bin or part table; inf where that is not a
    finite number (a NaN interval, fewer than two batches, a zero estimate).

    Parameters
    ----------
    table : dict of ndarray
        :meth:`BinStatistics.bin_table` or :meth:`BinStatistics.body_table`.
    quantity : str
        One of :data:`QUANTITIES`.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.abs(np.asarray(table[quantity + "_hw"], dtype=float) /
                   np.asarray(table[quantity], dtype=float))
    return np.where(np.isfinite(r), r, np.inf)


@dataclass(frozen=True)
class Evaluation:
    """The widest relative half-widths of one check.

    Attributes
    ----------
    batches : int
        Complete batches the intervals are built on.
    widest : dict
        ``(level, quantity)`` -> the widest relative half-width (inf: no finite interval, or no
        row to check) over the part bodies (level "part") or their bins with impacts (level
        "bins", present where the rule's level is "bins").
    unhit_bins : int
        Part bins without an impact in the complete batches (left out of the check).
    target : float
    """

    batches: int
    widest: dict
    unhit_bins: int
    target: float

    @property
    def overall(self):
        """The widest relative half-width of all that is checked."""
        return max(self.widest.values())

    @property
    def met(self):
        """Whether every checked relative half-width lies below the target."""
        return self.overall < self.target

    def to_state(self):
        """The evaluation as plain data (checkpoints): rebuild with :meth:`from_state`."""
        return {"batches": int(self.batches), "unhit_bins": int(self.unhit_bins),
                "target": float(self.target),
                "widest": [[level, q, float(w)] for (level, q), w in self.widest.items()]}

    @classmethod
    def from_state(cls, state):
        """The evaluation of a :meth:`to_state`."""
        return cls(int(state["batches"]), {(str(level), str(q)): float(w)
                                           for level, q, w in state["widest"]},
                   int(state["unhit_bins"]), float(state["target"]))

    def record(self):
        """``widest_half_width`` and ``widest_<level>_<quantity>`` (fractions; inf: none
        finite), ``convergence_batches`` and ``unhit_part_bins``, for results.h5."""
        out = {"widest_half_width": self.overall, "convergence_batches": self.batches,
               "unhit_part_bins": self.unhit_bins}
        out.update({f"widest_{level}_{q}": w for (level, q), w in self.widest.items()})
        return out


def evaluate(bins, rule):
    """Check the complete batches of ``bins`` against ``rule``.

    Part level: each part body's row of :meth:`BinStatistics.body_table`. Bin level: each bin of
    a part body with at least one impact in the complete batches (``rate`` > 0); a bin without
    one has no relative interval to shrink and is left out (counted in ``unhit_bins``); a hit
    bin whose interval is NaN or whose estimate is zero counts as not converged (inf).

    Parameters
    ----------
    bins : BinStatistics
    rule : ConvergenceRule

    Returns
    -------
    Evaluation
    """
    part = bins.body_table()
    on_part = np.isin(part["body"], rule.part_bodies)
    widest = {}

    def wid(r):
        return float(r.max()) if r.size else math.inf

    for q in rule.quantities:
        widest[("part", q)] = wid(relative_half_widths(part, q)[on_part])
    unhit = 0
    if rule.level == "bins":
        table = bins.bin_table()
        in_part = np.isin(table["body"], rule.part_bodies)
        hit = in_part & (np.asarray(table["rate"]) > 0)
        unhit = int(np.sum(in_part & ~hit))
        for q in rule.quantities:
            widest[("bins", q)] = wid(relative_half_widths(table, q)[hit])
    return Evaluation(bins.complete_batches, widest, unhit, rule.target)


class ConvergenceMonitor:
    """The stop decision of a converging run, kept in its checkpoint.

    Parameters
    ----------
    rule : ConvergenceRule

    Attributes
    ----------
    last : Evaluation or None
        The latest check (None before the first).
    stopped : bool
        A check met the target: the run stops.
    """

    def __init__(self, rule):
        self.rule = rule
        self.last = None
        self.stopped = False
        self._checked = 0

    def state(self):
        """The decision so far as plain data (checkpoints): restore with :meth:`set_state` on a
        monitor of the same rule."""
        return {"last": None if self.last is None else self.last.to_state(),
                "stopped": bool(self.stopped), "checked": int(self._checked)}

    def set_state(self, state):
        """Restore a :meth:`state` (of a monitor of the same rule)."""
        self.last = None if state["last"] is None else Evaluation.from_state(state["last"])
        self.stopped = bool(state["stopped"])
        self._checked = int(state["checked"])

    def next_stop(self, done):
        """The step after ``done`` at which the next check falls (a block must end there):
        the first step at or after the end of the next whole batch period from the window start
        (from the end of batch :data:`MIN_BATCHES` on)."""
        rule = self.rule
        k = max(MIN_BATCHES,
                int(math.floor((done * rule.dt - rule.window_start) / rule.period)) + 1)
        while rule.check_step(k) <= done:
            k += 1
        return rule.check_step(k)

    def check(self, bins):
        """At a block end: evaluate where the complete batches have grown since the last check
        (from :data:`MIN_BATCHES` on); return whether the run stops."""
        p = bins.complete_batches
        if not self.stopped and p > self._checked and p >= MIN_BATCHES:
            self._checked = p
            self.last = evaluate(bins, self.rule)
            self.stopped = self.last.met
        return self.stopped

    def final(self, bins, time):
        """The record of the finished run (results.h5 ``/provenance``): the rule, ``converged``
        (the final bins meet the target), ``stop_reason`` (:data:`STOP_TARGET` or
        :data:`STOP_MAXIMUM`), ``stop_time`` (``time``, the simulated time of the vibration run
        at the stop, ms) and the final :class:`Evaluation`'s widest half-widths."""
        end = evaluate(bins, self.rule)
        return {"until_converged": True, **self.rule.record(), "converged": bool(end.met),
                "stop_reason": STOP_TARGET if self.stopped else STOP_MAXIMUM,
                "stop_time": float(time), **end.record()}

    def progress_text(self):
        """``widest ±12.3% (target 5%)`` for the progress bar ("-" before the first interval)."""
        target = f"(target {100 * self.rule.target:.3g}%)"
        if self.last is None or not math.isfinite(self.last.overall):
            return f"widest - {target}"
        return f"widest ±{100 * self.last.overall:.3g}% {target}"


def summary_line(record):
    """One line on a run until converged: converged or not, why it stopped, when, the widest
    relative half-width against the target (``record``: :meth:`ConvergenceMonitor.final` or the
    ``/provenance`` attrs of its results file)."""
    why = {STOP_TARGET: "the target was met", STOP_MAXIMUM: "it reached the maximum time "
           f"({float(record['max_duration']):.4g} ms)"}[record["stop_reason"]]
    widest = float(record["widest_half_width"])
    return (f"{'converged' if record['converged'] else 'not converged'} at level "
            f"{record['convergence_level']} ({record['convergence_quantities']}): stopped at "
            f"t = {float(record['stop_time']):.4g} ms because {why}; widest 95% half-width "
            f"±{100 * widest:.3g}% (target {100 * float(record['convergence_target']):.3g}%) over "
            f"{int(record['convergence_batches'])} periods")


def widest_rows(record):
    """``(level, quantity, widest relative half-width, converged)`` of each checked pair of a
    record (:func:`summary_line`'s)."""
    target = float(record["convergence_target"])
    rows = []
    for level in LEVELS:
        for q in str(record["convergence_quantities"]).split(","):
            key = f"widest_{level}_{q}"
            if key in record:
                rows.append((level, q, float(record[key]), float(record[key]) < target))
    return rows


def outlook(bins, target, quantities, part_bodies, window_start, wall_per_ms):
    """What the intervals of a finished run give, and what a longer run would add.

    The part level and each hit part bin (as :func:`evaluate` checks them) are compared with
    the target;
    a bin's widest relative half-width w over the quantities, after P complete batches of period
    T, is w = t_{0.975, P-1} c / sqrt(P) (batch means of independent periods: c the relative
    standard deviation of one batch), so it meets the target after the P' batches that solve
    t_{0.975, P'-1} c / sqrt(P') = target (:func:`batches_needed`): the observation time still
    needed is (P' - P) T, ms.

    Parameters
    ----------
    bins : BinStatistics
    target : float
        Relative 95% half-width sought (``run.convergence_target``), a fraction.
    quantities : sequence of str
        Names from :data:`QUANTITIES` (``run.convergence_quantities``).
    part_bodies : sequence of int
        Bodies checked (:func:`checked_bodies`).
    window_start : float
        Window start after the start of the vibration run, ms.
    wall_per_ms : float
        Wall time of this run per simulated ms of vibration, s (for the wall-time estimates).

    Returns
    -------
    dict
        ``outlook_batches``, ``outlook_observed_ms`` (P T), ``outlook_window_start_ms``,
        ``outlook_period_ms`` (T), ``outlook_target``, ``outlook_wall_s_per_ms`` (``wall_per_ms``),
        ``outlook_part_<q>``
        (the part level's widest relative half-width per quantity; inf: none), ``outlook_bins_hit``,
        ``outlook_bins_converged`` (hit part bins within the target in every quantity),
        ``outlook_bins_unhit``, ``outlook_more_ms_90`` and ``outlook_more_ms_all`` (observation
        still needed by 90% and by all of the hit bins, ms; 0 where met, inf where no interval
        exists yet), ``outlook_more_wall_s_all`` (the last at this run's speed, s).
    """
    target, parts = float(target), tuple(part_bodies)
    batches = bins.complete_batches
    observed = batches * bins.period
    out = {"outlook_batches": batches, "outlook_observed_ms": observed,
           "outlook_window_start_ms": float(window_start), "outlook_period_ms": bins.period,
           "outlook_target": target, "outlook_wall_s_per_ms": float(wall_per_ms)}
    body = bins.body_table()
    on_part = np.isin(body["body"], parts)
    for q in quantities:
        r = relative_half_widths(body, q)[on_part]
        out[f"outlook_part_{q}"] = float(r.max()) if r.size and batches >= MIN_BATCHES \
            else math.inf
    table = bins.bin_table()
    in_part = np.isin(table["body"], parts)
    hit = in_part & (np.asarray(table["rate"]) > 0)
    widest = np.max([relative_half_widths(table, q)[hit] for q in quantities], axis=0) \
        if hit.any() and batches >= MIN_BATCHES else np.full(int(hit.sum()), math.inf)
    more = (batches_needed(widest, batches, target) - batches) * bins.period
    more = np.where(np.isfinite(more), np.maximum(more, 0.0), math.inf)
    out.update({"outlook_bins_hit": int(hit.sum()),
                "outlook_bins_converged": int(np.sum(widest < target)),
                "outlook_bins_unhit": int(np.sum(in_part & ~hit)),
                "outlook_more_ms_90": float(np.quantile(more, 0.9)) if more.size else 0.0,
                "outlook_more_ms_all": float(more.max()) if more.size else 0.0})
    out["outlook_more_wall_s_all"] = out["outlook_more_ms_all"] * float(wall_per_ms)
    return out


def outlook_lines(record):
    """The summary's lines on a run's intervals (``record``: :func:`outlook`'s, or the
    ``/provenance`` attrs of its results file): what converged, what did not, what a longer run
    would add."""
    target = 100 * float(record["outlook_target"])
    batches = int(record["outlook_batches"])
    window_start, period = float(record["outlook_window_start_ms"]), float(record["outlook_period_ms"])
    if batches < MIN_BATCHES:
        need = window_start + MIN_BATCHES * period
        wall = need * float(record["outlook_wall_s_per_ms"])
        return [f"intervals: none yet: the observation window opens at {window_start:.4g} ms and "
                f"an interval needs {MIN_BATCHES} whole periods of {period:.4g} ms; run at least "
                f"{need:.4g} ms (--duration; about {wall / 60:.3g} min of vibration at this run's "
                "speed, less on a GPU), or until converged (--until-converged)"]
    part = ", ".join(f"{k[len('outlook_part_'):]} ±{100 * float(v):.3g}%"
                     for k, v in record.items() if k.startswith("outlook_part_"))
    lines = [f"intervals over {batches} periods ({float(record['outlook_observed_ms']):.4g} ms "
             f"observed), widest 95% half-widths: part {part}",
             f"  bins: {int(record['outlook_bins_converged'])} of "
             f"{int(record['outlook_bins_hit'])} part bins with impacts within ±{target:.3g}% "
             f"({int(record['outlook_bins_unhit'])} without any)"]
    more, more90 = float(record["outlook_more_ms_all"]), float(record["outlook_more_ms_90"])
    if 0 < more < math.inf:
        wall = float(record["outlook_more_wall_s_all"])
        lines.append(f"  every such bin would need about {more:.4g} ms more observation (90% of "
                     f"them: {more90:.4g} ms), about {wall / 60:.3g} min at this run's speed; a "
                     "GPU (CUDA or OpenCL) shortens that by the ratio of its step rate")
    return lines


def batches_needed(widest, batches, target):
    """Batches P' at which relative half-widths ``widest``, measured over ``batches`` = P
    batches, reach ``target``: the root of t_{0.975, P'-1} c / sqrt(P') = target with
    c = widest sqrt(P) / t_{0.975, P-1}, by fixed-point iteration from t = t_{0.975, inf}
    (:data:`~vibro_openmm.technology.batchmeans.CONFIDENCE`); inf where ``widest`` is not finite.
    """
    widest = np.asarray(widest, float)
    c = widest * math.sqrt(batches) / _t_quantile(batches - 1)
    need = np.full(widest.shape, math.inf)
    ok = np.isfinite(c)
    p = (_t_quantile(math.inf) * c[ok] / target) ** 2
    for _ in range(4):
        p = (_t_quantile(np.maximum(p - 1.0, 1.0)) * c[ok] / target) ** 2
    need[ok] = np.maximum(p, MIN_BATCHES)
    return need


def _t_quantile(dof):
    return _scipy_stats.t.ppf(0.5 + 0.5 * CONFIDENCE, dof)
