"""Motion laws of rigid bodies (container, part, fixtures): DESIGN.md section 5.

A body point with body-frame position X is at

    x(t) = c + Rot(theta(t) - theta(0)) (X - c) + d(t) - d(0),

where d(t) is a sum of harmonics per axis and theta(t) an optional sum of rotation harmonics. The
offsets d(0) and theta(0) make every body start at its body-frame position whatever the phases, so
media placed around the bodies at t = 0 never overlap them (DESIGN.md section 5 writes the law
without them; a circular motion of amplitude a would otherwise start shifted by a). Velocities and accelerations are the
analytic derivatives. Units: mm, ms, rad; frequencies in 1/ms (kHz).
"""

from dataclasses import dataclass, field

import numpy as np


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

    def displacement(self, t):
        """d(t), mm, shape (2,)."""
        w = self.omega
        return np.array([self.amplitude[0] * np.sin(w * t + self.phase[0]),
                         self.amplitude[1] * np.sin(w * t + self.phase[1])])

    def velocity(self, t):
        """d'(t), m/s, shape (2,)."""
        w = self.omega
        return np.array([self.amplitude[0] * w * np.cos(w * t + self.phase[0]),
                         self.amplitude[1] * w * np.cos(w * t + self.phase[1])])

    def acceleration(self, t):
        """d''(t), mm/ms^2, shape (2,)."""
        return -self.omega ** 2 * self.displacement(t)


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

    def angle(self, t):
        """theta(t), rad."""
        return self.amplitude * np.sin(self.omega * t + self.phase)

    def rate(self, t):
        """theta'(t), rad/ms."""
        return self.amplitude * self.omega * np.cos(self.omega * t + self.phase)

    def rate2(self, t):
        """theta''(t), rad/ms^2."""
        return -self.omega ** 2 * self.angle(t)


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class MotionLaw:
    """Rigid motion of a body: translation harmonics plus optional rotation about ``centre``.

    ``MotionLaw()`` is a body at rest.
    """

    centre: tuple = (0.0, 0.0)
    translation: tuple = field(default_factory=tuple)
    rotation: tuple = field(default_factory=tuple)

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
        """d(t) - d(0), mm."""
        return sum((h.displacement(t) - h.displacement(0.0) for h in self.translation), np.zeros(2))

    def angle(self, t):
        """theta(t) - theta(0), rad."""
        return float(sum(h.angle(t) - h.angle(0.0) for h in self.rotation))

    def angular_velocity(self, t):
        """theta'(t), rad/ms."""
        return float(sum(h.rate(t) for h in self.rotation))

    def angular_acceleration(self, t):
        """theta''(t), rad/ms^2."""
        return float(sum(h.rate2(t) for h in self.rotation))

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
        return spin + sum((h.velocity(t) for h in self.translation), np.zeros(2))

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
        return a * perp - w * w * rel + sum((h.acceleration(t) for h in self.translation), np.zeros(2))

    def rotate(self, vectors, t):
        """Rotate body-frame direction vectors (M, 2) by theta(t)."""
        return np.asarray(vectors, dtype=float).reshape(-1, 2) @ _rotation(self.angle(t)).T

    def peak_speed(self):
        """Upper bound of the translational speed, m/s (sum of a w over harmonics and axes)."""
        return float(sum(np.hypot(*h.amplitude) * h.omega for h in self.translation))

    def peak_acceleration(self):
        """Upper bound of the translational acceleration, mm/ms^2."""
        return float(sum(np.hypot(*h.amplitude) * h.omega ** 2 for h in self.translation))
