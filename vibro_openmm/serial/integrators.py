"""Time integration schemes of the serial engine, on the media state W = (x, y, phi, vx, vy, omega).

The derivative is W' = F(W, t) = (vx, vy, omega, Fx/m, Fy/m, M/I), an array (N, 6). Each scheme calls
``deriv(W, t, sample)``; ``sample`` is True for exactly one evaluation per step, the state that enters
the history (docs/model.md section 7), where the contact events are recorded.

* ``abm4_pece`` / ``abm4_pec``: the paper's fourth-order Adams-Bashforth predictor and Adams-Moulton
  corrector (the published method's integrator), with the explicit midpoint method for the first three steps.
  PECE evaluates F at the corrected state (two evaluations per step); PEC keeps F at the predicted
  state in the history (one evaluation per step).
* ``verlet``: velocity Verlet; forces at x_{n+1} with the half-step velocity v_{n+1/2}.

Units: mm, ms, rad; W' in m/s, rad/ms, mm/ms^2, rad/ms^2.
"""

import numpy as np

INTEGRATORS = ("abm4_pece", "abm4_pec", "verlet")

#: Number of explicit midpoint steps before the Adams scheme takes over.
STARTUP_STEPS = 3

_AB = np.array([55.0, -59.0, 37.0, -9.0]) / 24.0   # on F_k, F_{k-1}, F_{k-2}, F_{k-3}
_AM = np.array([9.0, 19.0, -5.0, 1.0]) / 24.0      # on F_{k+1}, F_k, F_{k-1}, F_{k-2}


class AdamsBashforthMoulton4:
    """ABM4 predictor-corrector with midpoint start-up.

    Parameters
    ----------
    mode : {"pece", "pec"}
    """

    def __init__(self, mode="pece"):
        if mode not in ("pece", "pec"):
            raise ValueError(f"mode must be 'pece' or 'pec', not {mode!r}")
        self.mode = mode
        self.startup = []     # F of the start-up states, newest first
        self.buffer = None    # (4, N, 6): F_k, F_{k-1}, F_{k-2}, F_{k-3} in rotating slots
        self.order = None     # slots of F_k, F_{k-1}, F_{k-2}, F_{k-3}
        self.steps = 0

    def _combine(self, coefficients):
        """Sum of coefficients[m] times the m-th newest stored F (one pass over the buffer)."""
        weights = np.zeros(4)
        weights[self.order[:len(coefficients)]] = coefficients
        return np.einsum("k,kij->ij", weights, self.buffer)

    def step(self, W, t, h, deriv):
        """Advance W from t to t + h; return the new W."""
        if self.steps < STARTUP_STEPS:
            f0 = deriv(W, t, True)
            f_half = deriv(W + 0.5 * h * f0, t + 0.5 * h, False)
            self.startup.insert(0, f0)
            self.steps += 1
            return W + h * f_half
        if self.buffer is None:  # F at the last start-up state, W_3, completes the history
            self.buffer = np.stack([deriv(W, t, True)] + self.startup)
            self.order = [0, 1, 2, 3]
            self.startup = []
        predicted = W + self._combine(h * _AB)
        f_pred = deriv(predicted, t + h, self.mode == "pec")
        corrected = W + h * _AM[0] * f_pred + self._combine(h * _AM[1:])
        oldest = self.order[3]
        self.buffer[oldest] = deriv(corrected, t + h, True) if self.mode == "pece" else f_pred
        self.order = [oldest] + self.order[:3]
        self.steps += 1
        return corrected

    def get_state(self):
        """Copy of the history and step count."""
        return {"startup": [f.copy() for f in self.startup], "steps": self.steps,
                "buffer": None if self.buffer is None else self.buffer.copy(),
                "order": None if self.order is None else list(self.order)}

    def set_state(self, state):
        """Restore a state from :meth:`get_state`."""
        self.startup = [f.copy() for f in state["startup"]]
        self.buffer = None if state["buffer"] is None else state["buffer"].copy()
        self.order = None if state["order"] is None else list(state["order"])
        self.steps = state["steps"]


class VelocityVerlet:
    """Velocity Verlet for the translations and rotations (kick-drift-kick)."""

    def __init__(self):
        self.accel = None  # W' at the current state (its columns 3:6 are the accelerations)
        self.steps = 0

    def step(self, W, t, h, deriv):
        """Advance W from t to t + h; return the new W."""
        if self.accel is None:
            self.accel = deriv(W, t, False)
        new = W.copy()
        new[:, 3:6] += 0.5 * h * self.accel[:, 3:6]
        new[:, 0:3] += h * new[:, 3:6]
        self.accel = deriv(new, t + h, True)
        new[:, 3:6] += 0.5 * h * self.accel[:, 3:6]
        self.steps += 1
        return new

    def get_state(self):
        """Copy of the stored accelerations and step count."""
        return {"accel": None if self.accel is None else self.accel.copy(), "steps": self.steps}

    def set_state(self, state):
        """Restore a state from :meth:`get_state`."""
        self.accel = None if state["accel"] is None else state["accel"].copy()
        self.steps = state["steps"]


def make_integrator(name):
    """Return a fresh scheme object for an integrator name in :data:`INTEGRATORS`."""
    if name == "abm4_pece":
        return AdamsBashforthMoulton4("pece")
    if name == "abm4_pec":
        return AdamsBashforthMoulton4("pec")
    if name == "verlet":
        return VelocityVerlet()
    raise ValueError(f"unknown integrator {name!r}; use one of {INTEGRATORS}")
