"""Time-averaged, coarse-grained fields of the media over a section: velocity, packing, temperature.

Gaussian coarse graining (Goldhirsch, Granular Matter 12 (2010) 239; Weinhart et al., Granular
Matter 14 (2012) 289) with the 2-D kernel phi(r) = exp(-|r|^2 / (2 w^2)) / (2 pi w^2) of width w:

    rho(r)  = sum_i m_i phi(r - r_i)            mass per unit section area, g/mm^2
    nu(r)   = sum_i pi R_i^2 phi(r - r_i)      packing (area) fraction of the section's discs
    p(r)    = sum_i m_i v_i phi(r - r_i)       momentum density
    e(r)    = sum_i m_i |v_i|^2 phi(r - r_i)

Each is averaged over the snapshots; then V = <p> / <rho> (the circulation field) and the granular
temperature T = (<e> / <rho> - |V|^2) / 2, the mass-weighted velocity variance per in-plane degree
of freedom about the local time-averaged velocity ((m/s)^2). The kernel is separable, so on a
regular grid the sums are exact matrix products (no cutoff).

The fields are averaged in a frame given by a rigid-body motion law (the container's, by default of
a run; docs/technology.md section 7): a medium at r with velocity v at time t enters at its body-frame
position X (``MotionLaw.body_frame``) with the velocity relative to the frame's rigid-body motion,
Rot(-theta(t)) (v - (d'(t) + theta'(t) z x (r - c(t)))), in the body frame's axes; without a motion
law, in the lab frame as given. Only snapshots from the window start on count, and with a period
only those of the whole periods after it: the snapshots of a period are kept apart until a snapshot
of the next period arrives, so a run's last, incomplete period is left out unless no period is
complete. Units: mm, m/s, g, ms.
"""

import numpy as np

from ..errors import UserError


_SUMS = ("rho", "nu", "p", "e")


class FieldAverager:
    """Accumulates coarse-grained fields on a regular grid over snapshots.

    Parameters
    ----------
    x, y : array_like
        Grid point coordinates along each axis, mm (in the frame's body frame with ``frame``).
    width : float
        Gaussian coarse-graining width w, mm (a ball diameter is a common choice).
    frame : vibro_openmm.motion.MotionLaw or None
        The motion law of the frame the fields are averaged in; None: the lab frame.
    frame_name : str or None
        Name of the frame, recorded with the fields (default "lab" without ``frame``, else "body").
    t_start : float
        Window start, ms: snapshots taken earlier are skipped.
    period : float or None
        Vibration period, ms: only the snapshots of whole periods after ``t_start`` are averaged
        (where at least one is complete); None: every snapshot from ``t_start`` on.
    """

    def __init__(self, x, y, width, frame=None, frame_name=None, t_start=0.0, period=None):
        if not width > 0:
            raise UserError(f"fields.width = {width!r} mm: give a positive coarse-graining width")
        if period is not None and not period > 0:
            raise ValueError(f"period = {period!r} ms: give a positive period or None")
        self.x = np.asarray(x, dtype=float)
        self.y = np.asarray(y, dtype=float)
        self.width = float(width)
        self.frame = frame
        self.frame_name = frame_name or ("lab" if frame is None else "body")
        self.t_start = float(t_start)
        self.period = None if period is None else float(period)
        shape = (len(self.y), len(self.x))
        self._shapes = {"rho": shape, "nu": shape, "p": shape + (2,), "e": shape}
        self._whole = self._zeros()
        self._open = self._zeros()
        #: Snapshots counted (inside the window), ``result`` may average fewer (whole periods).
        self.n_snapshots = 0
        self._whole_snapshots = 0
        self._open_snapshots = 0
        self._open_period = 0
        self.whole_periods = 0

    _COUNTS = ("n_snapshots", "_whole_snapshots", "_open_snapshots", "_open_period",
               "whole_periods")

    def state(self):
        """The accumulated sums and counts (copies), for checkpoints: restore with
        :meth:`set_state` on an averager built with the same arguments."""
        out = {"whole": {k: v.copy() for k, v in self._whole.items()},
               "open": {k: v.copy() for k, v in self._open.items()}}
        out.update({k.lstrip("_"): int(getattr(self, k)) for k in self._COUNTS})
        return out

    def set_state(self, state):
        """Restore a :meth:`state` of an averager built with the same arguments."""
        for name in ("whole", "open"):
            sums = state[name]
            if set(sums) != set(self._shapes) or any(
                    np.shape(sums[k]) != self._shapes[k] for k in self._shapes):
                raise ValueError(f"FieldAverager.set_state: {name} sums of another grid")
        self._whole = {k: np.array(state["whole"][k], dtype=float) for k in self._shapes}
        self._open = {k: np.array(state["open"][k], dtype=float) for k in self._shapes}
        for k in self._COUNTS:
            setattr(self, k, int(state[k.lstrip("_")]))

    def _zeros(self):
        return {k: np.zeros(shape) for k, shape in self._shapes.items()}

    def _kernel(self, grid, coord):
        d = (grid[None, :] - coord[:, None]) / self.width
        return np.exp(-0.5 * d * d) / (np.sqrt(2 * np.pi) * self.width)

    def to_frame(self, positions, velocities, time):
        """Positions (mm) and velocities (m/s), (N, 2), of lab-frame media in the averager's frame
        at ``time`` (ms): body-frame positions and velocities relative to the frame's rigid-body
        motion, in the body frame's axes; unchanged without a frame."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        vel = np.asarray(velocities, dtype=float).reshape(-1, 2)
        if self.frame is None:
            return pos, vel
        return self.frame.body_frame(pos, time), self.frame.relative_velocity(pos, vel, time)

    def add(self, positions, velocities, mass, radius, time=None):
        """Add one snapshot of the media.

        Parameters
        ----------
        positions, velocities : array_like (N, 2)
            Lab frame, mm and m/s.
        mass, radius : float or array_like (N,)
            g and mm.
        time : float or None
            Time of the snapshot, ms; None (only without a frame, window or period): counted.

        Returns
        -------
        bool
            Whether the snapshot was counted (inside the window).
        """
        if time is None:
            if self.frame is not None or self.period is not None or self.t_start != 0.0:
                raise ValueError("FieldAverager.add: give the snapshot's time (a frame, window "
                                 "start or period is set)")
        elif time < self.t_start:
            return False
        if self.period is not None:
            k = int(np.floor((time - self.t_start) / self.period))
            if k > self._open_period:
                self._close_period()
                self._open_period = k
        pos, vel = self.to_frame(positions, velocities, time)
        n = len(pos)
        m = np.broadcast_to(np.asarray(mass, dtype=float), (n,))
        area = np.pi * np.broadcast_to(np.asarray(radius, dtype=float), (n,)) ** 2
        gx, gy = self._kernel(self.x, pos[:, 0]), self._kernel(self.y, pos[:, 1])

        def field(weights):
            return gy.T @ (weights[:, None] * gx)

        acc = self._open if self.period is not None else self._whole
        acc["rho"] += field(m)
        acc["nu"] += field(area)
        acc["p"][..., 0] += field(m * vel[:, 0])
        acc["p"][..., 1] += field(m * vel[:, 1])
        acc["e"] += field(m * (vel * vel).sum(axis=1))
        if self.period is not None:
            self._open_snapshots += 1
        else:
            self._whole_snapshots += 1
        self.n_snapshots += 1
        return True

    def _close_period(self):
        """Move the open period's sums to the whole periods' (when it holds snapshots)."""
        if not self._open_snapshots:
            return
        for k in _SUMS:
            self._whole[k] += self._open[k]
        self._whole_snapshots += self._open_snapshots
        self.whole_periods += 1
        self._open, self._open_snapshots = self._zeros(), 0

    def result(self, min_packing=1e-3):
        """Time-averaged fields.

        Parameters
        ----------
        min_packing : float
            Velocity and temperature are NaN where the mean packing fraction is below this (no media).

        Returns
        -------
        dict
            x, y (grid, mm), width (mm), n_snapshots (averaged), frame (its name), t_start
            (ms), period (ms, NaN: none), whole_periods (the
            complete periods averaged; 0 where none was complete and the snapshots of the
            incomplete one are averaged), density (ny, nx) g/mm^2, packing_fraction (ny, nx),
            velocity (ny, nx, 2) m/s, temperature (ny, nx) (m/s)^2.
        """
        sums, count = self._whole, self._whole_snapshots
        if count == 0:
            sums, count = self._open, self._open_snapshots
        if count == 0:
            raise UserError("fields: no snapshots were added; set the fields interval below the "
                            "length of the observation window")
        k = 1.0 / count
        rho, nu, p, e = (sums[name] * k for name in _SUMS)
        empty = nu < min_packing
        with np.errstate(invalid="ignore", divide="ignore"):
            vel = p / rho[..., None]
            temp = 0.5 * (e / rho - (vel * vel).sum(axis=-1))
        vel[empty] = np.nan
        temp = np.where(empty, np.nan, np.maximum(temp, 0.0))
        return {"x": self.x, "y": self.y, "width": self.width, "n_snapshots": count,
                "frame": self.frame_name, "t_start": self.t_start,
                "period": np.nan if self.period is None else self.period,
                "whole_periods": self.whole_periods,
                "density": rho, "packing_fraction": nu, "velocity": vel, "temperature": temp}

