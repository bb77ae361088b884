"""Motion laws of rigid bodies (container, part, fixtures): docs/design.md section 5.

A body point with body-frame position X is at

    x(t) = c + Rot(theta(t) - theta(0)) (X - c) + d(t) - d(0),

where d(t) is a sum of harmonics per axis and theta(t) an optional sum of rotation harmonics. The
offsets d(0) and theta(0) make every body start at its body-frame position whatever the phases, so
media placed around the bodies at t = 0 never overlap them (without them a circular motion of
amplitude a would start shifted by a). Velocities and accelerations are the
analytic derivatives. Units: mm, ms, rad; frequencies in 1/ms (kHz).

A ramp R > 0 (``MotionLaw.ramp``, ms; the scene key ``ramp_ms``) scales every harmonic of the body,
translation and rotation, by the amplitude factor s(t) (:func:`ramp_factor`):

    tau = min(max(t / R, 0), 1),  s = 10 tau^3 - 15 tau^4 + 6 tau^5,
    d(t) = sum_k s(t) a_k sin(w_k t + p_k),
    d'(t) = sum_k [s'(t) a_k sin(w_k t + p_k) + s(t) a_k w_k cos(w_k t + p_k)],
    d''(t) = sum_k [s'' a_k sin + 2 s' a_k w_k cos - s a_k w_k^2 sin],

s' = 30 tau^2 (1 - tau)^2 / R (1/ms), s'' = 60 tau (1 - tau) (1 - 2 tau) / R^2 (1/ms^2): position,
velocity and acceleration are continuous at t = 0 and t = R, the body starts at rest (s(0) = s'(0) =
0, so d(0) = 0 and theta(0) = 0: the offsets stay the values at t = 0). The time is the absolute
time t, not the run's start time. R = 0 (the default) is s = 1: the unramped law.
"""

from dataclasses import dataclass, field

import numpy as np


def ramp_factor(t, ramp):
    """The ramp's amplitude factor s(t) and its derivatives s'(t) (1/ms), s''(t) (1/ms^2).

    ``ramp`` R > 0: tau = min(max(t / R, 0), 1), s = tau^3 (10 + tau (-15 + 6 tau)), s' = 30 (tau
    (1 - tau))^2 / R, s'' = 60 tau (1 - tau) (1 - 2 tau) / R^2 (the operations of the plugin's
    DEMAdamsIntegratorUtilities::computeRamp, so that the engines agree to rounding); R = 0: 1, 0, 0.
    ``t`` a float or an array (ms).
    """
    if not ramp > 0:
        if np.ndim(t):
            return np.ones(np.shape(t)), np.zeros(np.shape(t)), np.zeros(np.shape(t))
        return 1.0, 0.0, 0.0
    tau = np.clip(t / ramp, 0.0, 1.0)
    s = tau * tau * tau * (10.0 + tau * (-15.0 + tau * 6.0))
    q = tau * (1.0 - tau)
    ds = 30.0 * q * q / ramp
    dds = 60.0 * q * (1.0 - 2.0 * tau) / (ramp * ramp)
    return s, ds, dds


def _ramped(harmonic, t, ramp, order):
    """The ``order``-th time derivative (0, 1, 2) of s(t) h(t): h = a sin(w t + p) a harmonic's
    (``_sine``; h' its ``_cosine``, h'' = -w^2 h), s the factor of a ramp of ``ramp`` ms
    (:func:`ramp_factor`), by the product rule in the operations of the plugin's kernels."""
    s, ds, dds = ramp_factor(t, ramp)
    sine = harmonic._sine(t)
    if order == 0:
        return s * sine
    if order == 1:
        return ds * sine + s * harmonic._cosine(t)
    return dds * sine + 2.0 * ds * harmonic._cosine(t) - s * (harmonic.omega ** 2 * sine)


@dataclass(frozen=True)
class Harmonic:
    """One translational harmonic d(t) = (ax sin(w t + px), ay sin(w t + py)), w = 2 pi f.

    Parameters
    ----------
    frequency : float
        f, 1/ms (30 Hz is 0.03).
    amplitude : (float, float)
        (ax, ay), mm.
    phase : (float, float)
        (px, py), rad. A circular motion is amplitude (a, a) with phase (pi/2, 0); linear vertical
        is amplitude (0, a).
    """

    frequency: float
    amplitude: tuple = (0.0, 0.0)
    phase: tuple = (0.0, 0.0)

    @property
    def omega(self):
        """Angular frequency w = 2 pi f, rad/ms."""
        return 2.0 * np.pi * self.frequency

    def _sine(self, t):
        w = self.omega
        return np.array([self.amplitude[0] * np.sin(w * t + self.phase[0]),
                         self.amplitude[1] * np.sin(w * t + self.phase[1])])

    def _cosine(self, t):
        w = self.omega
        return np.array([self.amplitude[0] * w * np.cos(w * t + self.phase[0]),
                         self.amplitude[1] * w * np.cos(w * t + self.phase[1])])

    def displacement(self, t, ramp=0.0):
        """d(t) = s(t) (ax sin(w t + px), ay sin(w t + py)), mm, shape (2,); s the factor of a ramp
        of ``ramp`` ms (:func:`ramp_factor`; 0: s = 1)."""
        return _ramped(self, t, ramp, 0)

    def velocity(self, t, ramp=0.0):
        """d'(t) = s' a sin + s a w cos, m/s, shape (2,)."""
        return _ramped(self, t, ramp, 1)

    def acceleration(self, t, ramp=0.0):
        """d''(t) = s'' a sin + 2 s' a w cos - s a w^2 sin, mm/ms^2, shape (2,)."""
        return _ramped(self, t, ramp, 2)

    def to_state(self):
        """The harmonic as plain numbers (checkpoints): rebuild with :meth:`from_state`."""
        return {"frequency": float(self.frequency),
                "amplitude": [float(a) for a in self.amplitude],
                "phase": [float(p) for p in self.phase]}

    @classmethod
    def from_state(cls, state):
        """The harmonic of a :meth:`to_state`."""
        return cls(float(state["frequency"]), tuple(float(a) for a in state["amplitude"]),
                   tuple(float(p) for p in state["phase"]))


@dataclass(frozen=True)
class RotationHarmonic:
    """One rotation harmonic theta(t) = amplitude sin(2 pi f t + phase) (rad; f in 1/ms)."""

    frequency: float
    amplitude: float = 0.0
    phase: float = 0.0

    @property
    def omega(self):
        """Angular frequency, rad/ms."""
        return 2.0 * np.pi * self.frequency

    def _sine(self, t):
        w = self.omega
        return self.amplitude * np.sin(w * t + self.phase)

    def _cosine(self, t):
        w = self.omega
        return self.amplitude * w * np.cos(w * t + self.phase)

    def angle(self, t, ramp=0.0):
        """theta(t) = s(t) a sin(w t + p), rad; s the factor of a ramp of ``ramp`` ms."""
        return _ramped(self, t, ramp, 0)

    def rate(self, t, ramp=0.0):
        """theta'(t) = s' a sin + s a w cos, rad/ms."""
        return _ramped(self, t, ramp, 1)

    def rate2(self, t, ramp=0.0):
        """theta''(t) = s'' a sin + 2 s' a w cos - s a w^2 sin, rad/ms^2."""
        return _ramped(self, t, ramp, 2)

    def to_state(self):
        """The harmonic as plain numbers (checkpoints): rebuild with :meth:`from_state`."""
        return {"frequency": float(self.frequency), "amplitude": float(self.amplitude),
                "phase": float(self.phase)}

    @classmethod
    def from_state(cls, state):
        """The harmonic of a :meth:`to_state`."""
        return cls(float(state["frequency"]), float(state["amplitude"]), float(state["phase"]))


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class MotionLaw:
    """Rigid motion of a body: translation harmonics plus optional rotation about ``centre``.

    ``MotionLaw()`` is a body at rest. ``ramp`` (ms, >= 0): every harmonic's amplitude rises from 0
    to full over ``ramp`` (module docstring; 0: full amplitude from t = 0).
    """

    centre: tuple = (0.0, 0.0)
    translation: tuple = field(default_factory=tuple)
    rotation: tuple = field(default_factory=tuple)
    ramp: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.ramp) and self.ramp >= 0):
            raise ValueError(f"MotionLaw.ramp = {self.ramp!r}: give a finite number of ms >= 0")

    def to_state(self):
        """The law as plain numbers (checkpoints): rebuild with :meth:`from_state`."""
        return {"centre": [float(c) for c in self.centre],
                "translation": [h.to_state() for h in self.translation],
                "rotation": [h.to_state() for h in self.rotation], "ramp": float(self.ramp)}

    @classmethod
    def from_state(cls, state):
        """The law of a :meth:`to_state`."""
        return cls(tuple(float(c) for c in state["centre"]),
                   tuple(Harmonic.from_state(h) for h in state["translation"]),
                   tuple(RotationHarmonic.from_state(h) for h in state["rotation"]),
                   float(state["ramp"]))

    @property
    def is_fixed(self):
        """True when the body never moves."""
        return not any(np.any(np.asarray(h.amplitude) != 0) for h in self.translation) and \
            not any(h.amplitude != 0 for h in self.rotation)

    @property
    def rotates(self):
        """True when theta(t) is not identically zero."""
        return any(h.amplitude != 0 for h in self.rotation)

    def displacement(self, t):
        """d(t) - d(0), mm (ramped)."""
        r = self.ramp
        return sum((h.displacement(t, r) - h.displacement(0.0, r) for h in self.translation),
                   np.zeros(2))

    def translation_velocity(self, t):
        """d'(t), m/s, shape (2,)."""
        return sum((h.velocity(t, self.ramp) for h in self.translation), np.zeros(2))

    def translation_acceleration(self, t):
        """d''(t), mm/ms^2, shape (2,)."""
        return sum((h.acceleration(t, self.ramp) for h in self.translation), np.zeros(2))

    def angle(self, t):
        """theta(t) - theta(0), rad."""
        r = self.ramp
        return float(sum(h.angle(t, r) - h.angle(0.0, r) for h in self.rotation))

    def angular_velocity(self, t):
        """theta'(t), rad/ms."""
        return float(sum(h.rate(t, self.ramp) for h in self.rotation))

    def angular_acceleration(self, t):
        """theta''(t), rad/ms^2."""
        return float(sum(h.rate2(t, self.ramp) for h in self.rotation))

    def position(self, X, t):
        """World positions (M, 2) of body-frame points ``X`` (M, 2) at time ``t`` (ms)."""
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        c = np.asarray(self.centre, dtype=float)
        rel = (X - c) @ _rotation(self.angle(t)).T
        return c + rel + self.displacement(t)

    def body_frame(self, x, t):
        """Body-frame positions (M, 2) of the world points ``x`` (M, 2) at time ``t`` (ms), mm: the
        inverse of :meth:`position`."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        c = np.asarray(self.centre, dtype=float)
        return c + (x - c - self.displacement(t)) @ _rotation(self.angle(t))

    def velocity(self, X, t):
        """World velocities (M, 2), m/s, of body-frame points ``X``: d' + theta' z x (R (X - c))."""
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        c = np.asarray(self.centre, dtype=float)
        rel = (X - c) @ _rotation(self.angle(t)).T
        w = self.angular_velocity(t)
        spin = w * np.column_stack([-rel[:, 1], rel[:, 0]])
        return spin + self.translation_velocity(t)

    def relative_velocity(self, x, v, t):
        """Velocities (M, 2), m/s, of world points ``x`` (M, 2) moving at ``v`` (M, 2) relative to
        the body at time ``t`` (ms), in the body frame's axes: Rot(-theta) (v - (d' + theta' z x
        (x - c(t)))), c(t) the centre's world position."""
        X = self.body_frame(x, t)
        rel = np.asarray(v, dtype=float).reshape(-1, 2) - self.velocity(X, t)
        return rel @ _rotation(self.angle(t))

    def acceleration(self, X, t):
        """World accelerations (M, 2), mm/ms^2, of body-frame points ``X``."""
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        c = np.asarray(self.centre, dtype=float)
        rel = (X - c) @ _rotation(self.angle(t)).T
        w, a = self.angular_velocity(t), self.angular_acceleration(t)
        perp = np.column_stack([-rel[:, 1], rel[:, 0]])
        return a * perp - w * w * rel + self.translation_acceleration(t)

    def rotate(self, vectors, t):
        """Rotate body-frame direction vectors (M, 2) by theta(t)."""
        return np.asarray(vectors, dtype=float).reshape(-1, 2) @ _rotation(self.angle(t)).T

    def _ramp_gain(self, omega, order):
        """max over the ramp of |d'| / (|a| w) (order 1) or |d''| / (|a| w^2) (order 2) of one
        harmonic of angular frequency ``omega`` (rad/ms), at least 1 (the full amplitude after the
        ramp): by Cauchy-Schwarz |s' a sin + s a w cos| <= |a| sqrt(s'^2 + (s w)^2),
        |(s'' - s w^2) a sin + 2 s' a w cos| <= |a| sqrt((s'' - s w^2)^2 + (2 s' w)^2), maximised
        on 2001 points of the ramp. Order 1 is 1 for ramps longer than about 0.4 periods (the
        speed bound of the unramped law holds); order 2 stays above 1 (1.12 for a ramp of one
        period, 1.02 for two)."""
        if not self.ramp > 0 or omega <= 0:
            return 1.0
        s, ds, dds = ramp_factor(np.linspace(0.0, self.ramp, 2001), self.ramp)
        if order == 1:
            gain = np.sqrt(ds * ds + (s * omega) ** 2) / omega
        else:
            gain = np.sqrt((dds - s * omega ** 2) ** 2 + (2.0 * ds * omega) ** 2) / omega ** 2
        return max(1.0, float(gain.max()))

    def peak_speed(self):
        """Upper bound of the translational speed, m/s (sum of a w over harmonics and axes; a ramp
        shorter than about 0.4 periods raises it, :meth:`_ramp_gain`)."""
        return float(sum(np.hypot(*h.amplitude) * h.omega * self._ramp_gain(h.omega, 1)
                         for h in self.translation))

    def peak_acceleration(self):
        """Upper bound of the translational acceleration, mm/ms^2 (a w^2 summed, each raised by its
        ramp's gain, :meth:`_ramp_gain`)."""
        return float(sum(np.hypot(*h.amplitude) * h.omega ** 2 * self._ramp_gain(h.omega, 2)
                         for h in self.translation))
