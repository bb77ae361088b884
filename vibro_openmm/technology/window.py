"""The steady-state observation window of a vibration run and the container's frame.

The vibration run starts with the container at full speed at once; the bed takes a few vibration
periods to reach its circulating state (docs/technology.md section 7). The statistics and the
fields therefore begin at the window start, ``technology.observe_from_ms`` or
``technology.observe_from_periods`` after the start of the vibration run (default
:data:`DEFAULT_OBSERVE_PERIODS` periods). The vibration period is 1 / the lowest frequency of the
container's motion law (:func:`vibration_period`); the container is the body
:func:`container_body` picks. Units: ms.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError

#: Default window start, vibration periods after the start of the vibration run: the bed kinetic
#: energies of the small vibrating bed of docs/technology.md section 7 (scenes/small_bed.toml)
#: stayed within 10 % of the later periods' mean after 6, its part impact rate within its scatter.
DEFAULT_OBSERVE_PERIODS = 6.0


def container_body(bodies):
    """Index of the container among a scene's bodies: the first body with role "container" (the
    role a body has when it names none), else None.

    Parameters
    ----------
    bodies : list of dict
        The scene's ``bodies`` tables (``Scene.data["bodies"]``).
    """
    return next((k for k, b in enumerate(bodies) if b["role"] == "container"), None)


def _frequencies(law):
    """Frequencies (1/ms) of the harmonics of a motion law that move it (non-zero amplitude)."""
    return [h.frequency for h in law.translation if np.any(np.asarray(h.amplitude) != 0)] + \
        [h.frequency for h in law.rotation if h.amplitude != 0]


def vibration_period(scene):
    """The vibration period of a scene, ms: 1 / the lowest frequency among the harmonics (with a
    non-zero amplitude, translation and rotation) of the container's motion law; where there is
    no container or it is at rest, among those of every body's motion law; None where no body
    moves.

    Parameters
    ----------
    scene : Scene
    """
    laws = scene.motion_laws()
    k = container_body(scene.data["bodies"])
    freqs = _frequencies(laws[k]) if k is not None else []
    if not freqs:
        freqs = [f for law in laws for f in _frequencies(law)]
    return 1.0 / min(freqs) if freqs else None


@dataclass(frozen=True)
class ObservationWindow:
    """Where the statistics of a vibration run begin.

    Attributes
    ----------
    start : float
        Window start after the start of the vibration run, ms.
    rule : str
        What set it: "observe_from_ms", "observe_from_periods", "default" or "default (whole run)"
        (the default start was at or past the run's end, so the whole run is observed).
    period : float or None
        The vibration period, ms (:func:`vibration_period`).
    warning : str or None
        What the user is told about the window (a default window that did not fit the run).
    """

    start: float
    rule: str
    period: float | None
    warning: str | None = None

    def record(self):
        """The window as recorded in results.h5's provenance: ``observation_from`` (ms after the
        start of the vibration run), ``observation_rule``, ``vibration_period`` (ms; "" none)."""
        return {"observation_from": self.start, "observation_rule": self.rule,
                "vibration_period": "" if self.period is None else self.period}


def observation_window(scene, duration):
    """The observation window of a vibration run of ``duration`` ms of a scene.

    An explicit ``technology.observe_from_ms`` or ``technology.observe_from_periods`` must start
    the window before the run's end; the default (:data:`DEFAULT_OBSERVE_PERIODS` periods) that
    would start at or past it falls back to the whole run (start 0), with a warning that the
    statistics then include the start-up transient. Without a vibration period (no body moves)
    the default start is 0.

    Parameters
    ----------
    scene : Scene
    duration : float
        Simulated time of the vibration run, ms (``--duration`` or ``run.duration_ms`` rounded to
        whole time steps).

    Returns
    -------
    ObservationWindow

    Raises
    ------
    UserError
        An explicit window start at or past the run's end, or ``observe_from_periods`` in a scene
        where no body moves.
    """
    tech = scene.data["technology"]
    period = vibration_period(scene)
    from_ms, from_periods = tech["observe_from_ms"], tech["observe_from_periods"]
    if from_periods is not None and period is None:
        raise UserError(f"technology.observe_from_periods = {from_periods!r}: no body of the "
                        "scene moves, so there is no vibration period; give "
                        "technology.observe_from_ms instead")
    if from_ms is not None or from_periods is not None:
        key, value, unit = ("observe_from_ms", from_ms, " ms") if from_ms is not None else \
            ("observe_from_periods", from_periods, f" periods of {period:.4g} ms")
        start = from_ms if from_ms is not None else from_periods * period
        if not start < duration:
            raise UserError(
                f"technology.{key} = {value!r}{unit} starts the observation window at "
                f"{start:.4g} ms, at or after the end of the {duration:.4g} ms vibration run: "
                f"nothing would be observed; give a start below {duration:.4g} ms or run longer "
                f"(run.duration_ms or --duration above {start:.4g} ms)")
        return ObservationWindow(float(start), key, period)
    if period is None:
        return ObservationWindow(0.0, "default", None)
    start = DEFAULT_OBSERVE_PERIODS * period
    if start < duration:
        return ObservationWindow(start, "default", period)
    return ObservationWindow(0.0, "default (whole run)", period, warning=(
        f"the default observation window starts after {DEFAULT_OBSERVE_PERIODS:g} vibration "
        f"periods ({start:.4g} ms), at or after the end of the {duration:.4g} ms run: the "
        "statistics and fields cover the whole run, start-up transient included; run longer "
        f"than {start:.4g} ms for steady-state statistics, or set technology.observe_from_ms"))
