"""Streamed per-segment and per-body statistics of boundary contact events.

Events (``vibro_openmm.events.EVENT_DTYPE``, docs/model.md section 7) arrive in blocks; each block
updates counts, exact sums, extrema and fixed-edge histograms, so nothing per event is kept in memory
and feeding the stream in any blocks gives the same counts, histograms and extrema as feeding it all
at once (sums agree to float64 rounding, exactly for dyadic values). Medians and 90th percentiles
come from the histograms (see :func:`histogram_quantile`, resolution one bin). Method and bins are
documented in docs/technology.md.

Units: ms, mm, g, m/s, N, mJ; angles in degrees.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from ..events import open_at_start


@dataclass(frozen=True)
class Quantity:
    """A histogrammed per-impact quantity.

    Attributes
    ----------
    name, unit, description : str
    edges : ndarray (B+1,)
        Bin edges, increasing. Bin k (1..B) holds edges[k-1] <= x < edges[k]; bin 0 is the underflow
        (x < edges[0]) and bin B+1 the overflow (x >= edges[-1]).
    log : bool
        Log-spaced bins: the bin's representative value is the geometric mean of its edges
        (arithmetic mean otherwise).
    """

    name: str
    unit: str
    description: str
    edges: np.ndarray
    log: bool

    @property
    def centres(self):
        """Representative value of each of the B regular bins."""
        e = self.edges
        return np.sqrt(e[:-1] * e[1:]) if self.log else 0.5 * (e[:-1] + e[1:])

    @property
    def n_bins(self):
        """B + 2: regular bins plus underflow and overflow."""
        return len(self.edges) + 1


def _linear(lo, hi, width):
    return np.linspace(lo, hi, int(round((hi - lo) / width)) + 1)


def _log(lo_exp, hi_exp, per_decade=20):
    return np.logspace(lo_exp, hi_exp, (hi_exp - lo_exp) * per_decade + 1)


#: The histogrammed quantities and their fixed default bins.
QUANTITIES = (
    Quantity("v_n", "m/s", "normal impact speed", _linear(0.0, 10.0, 0.02), False),
    Quantity("v_t", "m/s", "tangential impact speed |v_t|", _linear(0.0, 10.0, 0.02), False),
    Quantity("angle", "deg", "impact angle to the surface, atan2(v_n, |v_t|) (90 = normal)",
             _linear(0.0, 90.0, 0.5), False),
    Quantity("f_max", "N", "peak contact force", _log(-4, 5), True),
    Quantity("duration", "ms", "contact duration", _log(-6, 2), True),
    Quantity("energy", "mJ", "impact kinetic energy 1/2 m v_n^2", _log(-12, 2), True),
)

#: Finnie's ratio K of vertical to horizontal force on the cutting particle (Finnie 1960).
FINNIE_K = 2.0

#: Per-event sums kept per segment (besides the histogrammed quantities' sums).
_EXTRA_SUMS = ("w_n", "w_t", "dent_area_moment", "dent_depth_moment", "dent_diameter_moment",
               "finnie_moment")


def finnie_angle_function(angle_deg, k=FINNIE_K):
    """Finnie's angle dependence of ductile erosion, f(alpha).

    f = sin(2 alpha) - (6/K) sin^2(alpha) for tan(alpha) <= K/6, else K cos^2(alpha) / 6
    (Finnie, Wear 3 (1960) 87). The eroded volume of one impact is m U^2 f / (p psi K).

    Parameters
    ----------
    angle_deg : array_like
        Impact angle to the surface, degrees (90 = normal impact).
    k : float
        Finnie's K (about 2).
    """
    a = np.radians(np.asarray(angle_deg, dtype=float))
    shallow = np.tan(a) <= k / 6.0
    return np.where(shallow, np.sin(2 * a) - 6.0 / k * np.sin(a) ** 2, k * np.cos(a) ** 2 / 6.0)


#: Johnson's ratio of the Hertz peak pressure p0 to the yield stress Y at the first yield below the
#: surface (von Mises, nu = 0.3; Johnson, Contact Mechanics (1985), section 6.2: p0 = 1.60 Y).
YIELD_PRESSURE_RATIO = 1.6


def elastic_limit_speed(e_star, yield_stress, density, pressure_ratio=YIELD_PRESSURE_RATIO):
    """Normal impact speed of a ball on a massive flat at which the Hertz contact starts to yield.

    Johnson, Contact Mechanics (1985), section 11.4. A ball of mass m = 4/3 pi R^3 rho and radius R
    meets the flat at V; at the largest overlap d all its kinetic energy is elastic,
    1/2 m V^2 = 8/15 E* R^(1/2) d^(5/2), and the peak pressure is p0 = (2 E*/pi) (d/R)^(1/2).
    Eliminating d: V^2 = (pi^4/40) (p0/E*)^4 p0/rho, independent of R. Yield begins where
    p0 = 1.6 Y (Y the yield stress of the body meant, the part): rho V_y^2 / Y = 25.5 (Y/E*)^4,
    Johnson's rho V_y^2 / Y = 26 (Y/E*)^4. Slower impacts stay elastic and leave no dent. Steel balls on
    aluminium 2024 (E* = 59.8 GPa, Y = 345 MPa, rho = 7.8e-3 g/mm^3): V_y = 0.035 m/s.

    Parameters
    ----------
    e_star : float
        Effective modulus E* of the pair, MPa.
    yield_stress : float
        Y of the body whose yield is meant (the part), MPa; 0 gives 0.
    density : float
        Density of the ball, g/mm^3.
    pressure_ratio : float
        p0 / Y at the first yield.

    Returns
    -------
    float
        V_y, m/s (= mm/ms: MPa mm^3/g = (mm/ms)^2).
    """
    p0 = pressure_ratio * float(yield_stress)
    return float(np.sqrt(np.pi ** 4 / 40.0 * (p0 / e_star) ** 4 * p0 / density))


def histogram_quantile(counts, quantity, q, low, high):
    """Quantile of a fixed-edge histogram, inverted-CDF definition, resolution one bin.

    The q-quantile is the value of rank ceil(q n) (1-based, at least 1) of the n counted values, as
    ``numpy.quantile(..., method="inverted_cdf")``; the bin holding that rank is found exactly and its
    representative value (:attr:`Quantity.centres`) returned. A rank in the underflow (overflow)
    bin returns the exact minimum (maximum) of the values. Values placed at bin centres therefore
    give the exact quantile; otherwise the error is below one bin width.

    Parameters
    ----------
    counts : ndarray (..., B+2)
        Histogram counts with underflow and overflow bins.
    quantity : Quantity
    q : float
        In (0, 1].
    low, high : ndarray (...)
        Exact minima and maxima of the counted values (used for under/overflow ranks).

    Returns
    -------
    ndarray (...)
        NaN where nothing was counted.
    """
    counts = np.asarray(counts)
    n = counts.sum(axis=-1)
    rank = np.maximum(np.ceil(q * n), 1)
    cum = np.cumsum(counts, axis=-1)
    idx = np.argmax(cum >= rank[..., None], axis=-1)
    centres = np.concatenate([[np.nan], quantity.centres, [np.nan]])
    value = centres[idx]
    value = np.where(idx == 0, low, value)
    value = np.where(idx == counts.shape[-1] - 1, high, value)
    return np.where(n > 0, value, np.nan)


class SegmentStatistics:
    """Streamed statistics of the contact events of a set of boundary segments.

    Parameters
    ----------
    segments : vibro_openmm.technology.segments.SegmentTable
        Every segment that events may name.
    mass, radius : float or array_like (N,)
        Mass (g) and radius (mm) of each medium particle, indexed by the event's ``particle``.
    t_start : float
        Start of the observation window, ms: events with ``t_start`` before it (settling) are skipped.
    min_speed : float
        Events with v_n below this (m/s) are contacts but not impacts: they add to the contact count
        and the slip and normal work, not to the impact statistics and histograms. A physical
        choice is :func:`elastic_limit_speed` (below it a Hertz impact leaves no dent); 0 counts
        every contact.
    recording_start : float or None
        Start time of the engine whose events are fed, ms (a run: ``DEMSystem.time`` of the
        settled system, the window start). Events whose contact was open at the engine's first
        sample (:func:`vibro_openmm.events.open_at_start`: carried over from settling; approach
        speed and dent energy unknown) are counted in ``carried_contacts`` only: not as contacts,
        impacts or work. None: the events come from no engine start inside the window (synthetic
        streams; an engine started before ``t_start``, whose carried contacts are skipped with the
        settling).
    dent_energy : {"dissipated", "kinetic"}
        Energy W that makes a dent: the event's normal work w_n (the energy the contact law
        dissipated) or the impact kinetic energy 1/2 m v_n^2 (Tabor's fully plastic bound).
    series_dt : float or None
        Width of the time bins of the rate time series, ms; None records no series.
    finnie_k : float
        Finnie's K used in the erosion moment.
    """

    def __init__(self, segments, mass, radius, t_start=0.0, min_speed=0.0,
                 dent_energy="dissipated", series_dt=None, finnie_k=FINNIE_K,
                 recording_start=None):
        if dent_energy not in ("dissipated", "kinetic"):
            raise UserError(f"technology.dent_energy = {dent_energy!r}: use 'dissipated' or 'kinetic'")
        if series_dt is not None and not series_dt > 0:
            raise UserError(f"technology.series_dt = {series_dt!r} ms: give a positive bin width")
        if not min_speed >= 0:
            raise UserError(f"technology.min_impact_speed_m_s = {min_speed!r}: give a speed "
                            ">= 0 m/s (0 counts every contact as an impact)")
        self.segments = segments
        self.mass = np.asarray(mass, dtype=float)
        self.radius = np.asarray(radius, dtype=float)
        self.t_start = float(t_start)
        self.t_end = float(t_start)
        self.recording_start = None if recording_start is None else float(recording_start)
        self.min_speed = float(min_speed)
        self.dent_energy = dent_energy
        self.series_dt = series_dt
        self.finnie_k = float(finnie_k)
        m = len(segments)
        self.quantities = {q.name: q for q in QUANTITIES}
        self.contacts = np.zeros(m, dtype=np.int64)
        self.carried_contacts = np.zeros(m, dtype=np.int64)
        self.count = np.zeros(m, dtype=np.int64)
        self.sums = {name: np.zeros(m) for name in (*self.quantities, *_EXTRA_SUMS)}
        self.low = {name: np.full(m, np.inf) for name in self.quantities}
        self.high = {name: np.full(m, -np.inf) for name in self.quantities}
        self.histograms = {q.name: np.zeros((m, q.n_bins), dtype=np.int64) for q in QUANTITIES}
        self.bodies = segments.bodies
        self._body_row = np.searchsorted(self.bodies, segments.body)
        self.series_count = np.zeros((len(self.bodies), 0), dtype=np.int64)
        self.series_energy = np.zeros((len(self.bodies), 0))

    def _per_particle(self, values, particle, name):
        if values.ndim == 0:
            return np.full(len(particle), float(values))
        if particle.size and particle.max() >= len(values):
            raise UserError(f"technology.{name}: {len(values)} values, but events name particle "
                            f"{int(particle.max())}; give one value per medium particle")
        return values[particle]

    def event_quantities(self, events):
        """Per-event derived quantities of a block (all events, no filtering).

        Returns
        -------
        dict of ndarray
            v_n, v_t (=|v_t|), angle (deg), f_max, duration, energy (mJ), w_n, w_t and the moments
            dent_area_moment = sqrt(R W), dent_depth_moment = sqrt(W/R),
            dent_diameter_moment = (R W)^(1/4) (W per ``dent_energy``; mm^(1/2) mJ^(1/2) etc.) and
            finnie_moment = m U^2 f(alpha) (mJ, U^2 = v_n^2 + v_t^2).
        """
        particle = np.asarray(events["particle"], dtype=np.int64)
        m = self._per_particle(self.mass, particle, "mass")
        r = self._per_particle(self.radius, particle, "radius")
        v_n = np.maximum(np.asarray(events["v_n"], dtype=float), 0.0)
        v_t = np.abs(np.asarray(events["v_t"], dtype=float))
        energy = 0.5 * m * v_n ** 2
        w = np.maximum(events["w_n"], 0.0) if self.dent_energy == "dissipated" else energy
        angle = np.degrees(np.arctan2(v_n, v_t))
        return {
            "v_n": v_n, "v_t": v_t, "angle": angle,
            "f_max": np.asarray(events["f_max"], dtype=float),
            "duration": np.asarray(events["duration"], dtype=float),
            "energy": energy,
            "w_n": np.asarray(events["w_n"], dtype=float),
            "w_t": np.asarray(events["w_t"], dtype=float),
            "dent_area_moment": np.sqrt(r * w),
            "dent_depth_moment": np.sqrt(w / r),
            "dent_diameter_moment": (r * w) ** 0.25,
            "finnie_moment": m * (v_n ** 2 + v_t ** 2) * finnie_angle_function(angle, self.finnie_k),
        }

    def update(self, events, t_now=None):
        """Add one block of events.

        Parameters
        ----------
        events : ndarray of EVENT_DTYPE (structured, any length)
        t_now : float or None
            Simulated time reached, ms: extends the observation window (rates divide by
            ``t_end - t_start``).
        """
        if t_now is not None:
            self.t_end = max(self.t_end, float(t_now))
        events, carried = self._split(events)
        m = len(self.segments)
        if carried.size:
            self.carried_contacts += np.bincount(self.segments.rows_of(carried["segment"]),
                                                 minlength=m)
        if events.size == 0:
            return
        rows = self.segments.rows_of(events["segment"])
        values = self.event_quantities(events)
        self.contacts += np.bincount(rows, minlength=m)
        for name in ("w_n", "w_t"):
            self.sums[name] += np.bincount(rows, weights=values[name], minlength=m)
        hit = values["v_n"] >= self.min_speed
        rows, values = rows[hit], {k: v[hit] for k, v in values.items()}
        self.count += np.bincount(rows, minlength=m)
        for name in (*self.quantities, *_EXTRA_SUMS[2:]):
            self.sums[name] += np.bincount(rows, weights=values[name], minlength=m)
        for name, q in self.quantities.items():
            x = values[name]
            np.minimum.at(self.low[name], rows, x)
            np.maximum.at(self.high[name], rows, x)
            b = np.searchsorted(q.edges, x, side="right")
            self.histograms[name] += np.bincount(rows * q.n_bins + b, minlength=m * q.n_bins
                                                 ).reshape(m, q.n_bins)
        if self.series_dt is not None and rows.size:
            self._update_series(rows, events["t_start"][hit], values["energy"])

    def _split(self, events):
        """The events of a block inside the window: (not carried over, carried over)."""
        events = np.asarray(events)
        events = events[events["t_start"] >= self.t_start]
        carried = open_at_start(events, self.recording_start) if self.recording_start is not None \
            else np.zeros(len(events), dtype=bool)
        return events[~carried], events[carried]

    def impacts(self, events):
        """The impacts of a block, as :meth:`update` counts them.

        Events before ``t_start``, carried-over contacts and contacts slower than ``min_speed``
        are left out.

        Returns
        -------
        rows : ndarray of int
            Segment-table row of each impact.
        t : ndarray
            Start time of each impact, ms.
        values : dict of ndarray
            :meth:`event_quantities` of each impact.
        """
        events = self._split(events)[0]
        values = self.event_quantities(events)
        hit = values["v_n"] >= self.min_speed
        return (self.segments.rows_of(events["segment"][hit]),
                np.asarray(events["t_start"][hit], dtype=float),
                {k: v[hit] for k, v in values.items()})

    _STATE = ("t_end", "contacts", "carried_contacts", "count", "sums", "low", "high", "histograms",
              "series_count", "series_energy")

    def state(self):
        """The accumulated state (copies), for checkpoints: restore with :meth:`set_state`."""
        out = {}
        for name in self._STATE:
            value = getattr(self, name)
            out[name] = ({k: v.copy() for k, v in value.items()} if isinstance(value, dict)
                         else np.copy(value))
        return out

    def set_state(self, state):
        """Restore a :meth:`state` of an accumulator built with the same arguments."""
        for name in self._STATE:
            value = state[name]
            setattr(self, name, {k: v.copy() for k, v in value.items()}
                    if isinstance(value, dict) else np.copy(value))
        self.t_end = float(self.t_end)

    def _update_series(self, rows, t, energy):
        k = np.floor((t - self.t_start) / self.series_dt).astype(np.int64)
        n_bins = max(self.series_count.shape[1], int(k.max()) + 1)
        if n_bins > self.series_count.shape[1]:
            pad = n_bins - self.series_count.shape[1]
            self.series_count = np.pad(self.series_count, ((0, 0), (0, pad)))
            self.series_energy = np.pad(self.series_energy, ((0, 0), (0, pad)))
        flat = self._body_row[rows] * n_bins + k
        size = len(self.bodies) * n_bins
        self.series_count += np.bincount(flat, minlength=size).reshape(-1, n_bins)
        self.series_energy += np.bincount(flat, weights=energy, minlength=size).reshape(-1, n_bins)

    @property
    def duration(self):
        """Length of the observation window, ms."""
        return self.t_end - self.t_start

    def _rate_time(self):
        if not self.duration > 0:
            raise UserError(f"observation window = {self.duration} ms: pass t_now to update() "
                            "(the simulated time reached) before asking for rates")
        return self.duration

    def _summary(self, count, contacts, carried, sums, hist, low, high, length):
        """Columns for rows with the given counts, sums, histograms, extrema and lengths."""
        t = self._rate_time()
        with np.errstate(invalid="ignore", divide="ignore"):
            cols = {
                "contacts": contacts,
                "carried_contacts": carried,
                "count": count,
                "rate": count / t,
                "rate_density": count / (t * length),
                "energy_flux": sums["energy"] / (t * length),
                "normal_work": sums["w_n"],
                "slip_work": sums["w_t"],
                "slip_power_density": sums["w_t"] / (t * length),
            }
            for name, q in self.quantities.items():
                cols[f"mean_{name}"] = np.where(count > 0, sums[name] / count, np.nan)
                cols[f"median_{name}"] = histogram_quantile(hist[name], q, 0.5, low[name], high[name])
                cols[f"p90_{name}"] = histogram_quantile(hist[name], q, 0.9, low[name], high[name])
                cols[f"max_{name}"] = np.where(count > 0, high[name], np.nan)
        for name in _EXTRA_SUMS[2:]:
            cols[f"sum_{name}"] = sums[name]
        return cols

    def segment_table(self):
        """Per-segment statistics.

        Returns
        -------
        dict of ndarray (M,)
            Geometry (segment, body, x, y, nx, ny, s, length; contour and closed where the
            segment table knows them) and the statistics; units in :func:`column_units`.
        """
        seg = self.segments
        cols = self.geometry_table()
        cols.update(self._summary(self.count, self.contacts, self.carried_contacts, self.sums,
                                  self.histograms, self.low, self.high, seg.length))
        return cols

    def geometry_table(self):
        """The geometry columns of :meth:`segment_table` (segment, body, x, y, nx, ny, s, length;
        contour and closed where the segment table knows them), available before any time is
        observed."""
        seg = self.segments
        cols = {"segment": seg.segment, "body": seg.body, "x": seg.midpoint[:, 0],
                "y": seg.midpoint[:, 1], "nx": seg.normal[:, 0], "ny": seg.normal[:, 1],
                "s": seg.s, "length": seg.length}
        if seg.contour is not None:
            cols["contour"] = seg.contour
        if seg.closed is not None:
            cols["closed"] = seg.closed
        return cols

    def body_table(self):
        """Per-body statistics: the segments' counts, sums and histograms added up per body.

        Returns
        -------
        dict of ndarray (number of bodies,)
        """
        r, nb = self._body_row, len(self.bodies)

        def add(x):
            return np.stack([x[r == b].sum(axis=0) for b in range(nb)]) if nb else x[:0]

        def red(x, f):
            return np.array([f(x[r == b]) for b in range(nb)])

        cols = {"body": self.bodies, "length": add(self.segments.length)}
        cols.update(self._summary(
            add(self.count), add(self.contacts), add(self.carried_contacts),
            {k: add(v) for k, v in self.sums.items()},
            {k: add(v) for k, v in self.histograms.items()},
            {k: red(v, np.min) for k, v in self.low.items()},
            {k: red(v, np.max) for k, v in self.high.items()}, cols["length"]))
        return cols

    def time_series(self):
        """Impact rate and impact energy rate per body in time bins of ``series_dt``.

        Returns
        -------
        dict of ndarray
            t (bin starts, ms, shape (T,)), body (B,), count (B, T) impacts per bin, rate (B, T)
            impacts per ms, energy_rate (B, T) mJ/ms = W.
        """
        n = self.series_count.shape[1]
        dt = self.series_dt if self.series_dt is not None else 1.0
        return {"t": self.t_start + dt * np.arange(n), "body": self.bodies,
                "count": self.series_count, "rate": self.series_count / dt,
                "energy_rate": self.series_energy / dt}


#: Units of the statistics columns (prefixes mean_, median_, p90_, max_ take the quantity's unit).
_UNITS = {
    "segment": "", "body": "", "contour": "", "closed": "", "x": "mm", "y": "mm", "nx": "",
    "ny": "", "s": "mm", "length": "mm",
    "contacts": "", "carried_contacts": "", "count": "", "rate": "1/ms", "rate_density": "1/(ms mm)",
    "energy_flux": "mJ/(ms mm) = W/mm", "normal_work": "mJ", "slip_work": "mJ",
    "slip_power_density": "W/mm", "sum_dent_area_moment": "mm^(1/2) mJ^(1/2)",
    "sum_dent_depth_moment": "mJ^(1/2) mm^(-1/2)", "sum_dent_diameter_moment": "mm^(1/4) mJ^(1/4)",
    "sum_finnie_moment": "mJ",
}


def column_units(name):
    """Unit string of a statistics column (empty for counts and ids)."""
    if name in _UNITS:
        return _UNITS[name]
    for prefix in ("mean_", "median_", "p90_", "max_"):
        if name.startswith(prefix):
            return {q.name: q.unit for q in QUANTITIES}[name[len(prefix):]]
    raise KeyError(name)
