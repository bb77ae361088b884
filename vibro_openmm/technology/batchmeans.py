"""Arc-length bin statistics with 95% confidence intervals from batch means over vibration periods.

Impacts within one vibration period are correlated (a whole bed lifts and lands together), so the
impacts are not independent samples. Each bin's impacts are tallied per period (a *batch*: count,
sum of v_n, sum of impact energy), and the batch-means method takes means of batches as
independent (Law & Kelton, *Simulation Modeling and Analysis*, section 9.5.3). Successive periods
may still be correlated (a bed whose circulation drifts over many periods), so the periods are
merged in blocks of 2, 4, 8, ... consecutive periods (the blocking of Flyvbjerg & Petersen, J.
Chem. Phys. 91 (1989) 461) while the lag-1 correlation of the blocks' means exceeds
``CORRELATION_Z`` / sqrt(m) (significant at 5%, Law & Kelton's test of batch independence) and at
least ``MIN_BLOCKS`` blocks remain; each row takes the first level whose blocks do not correlate.
From P complete batches, at the level of blocks of b periods (m = floor(P / b) blocks, the first
m b periods; b = 1: the P periods):

- rate r = mean(n_p) / T, half-width t_{0.975, m-1} s(n_k) / (sqrt(m) T), n_k the blocks' means
  per period;
- energy flux = mean(e_p) / (T L), half-width likewise from the blocks of e_p;
- mean v_n, the ratio estimator R = sum(v_p) / sum(n_p), half-width by the delta method,
  t_{0.975, m-1} s(d_k) / (sqrt(m) mean(n_p)) with d_p = v_p - R n_p;

T the period (ms), L the bin length (mm), s the sample standard deviation. A row without any impact
has no spread to measure: its rate interval is the exact Poisson one of a zero count, [0,
-ln(0.025) / (P T)] (Garwood 1936), and its energy flux and mean v_n intervals are NaN. With fewer
than two complete batches every interval (and the ratio with no impact) is NaN. Method in
docs/technology.md section 2.2.

Units: ms, mm, m/s, mJ; rates 1/ms, energy flux mJ/(ms mm) = W/mm.
"""

import numpy as np
from scipy import stats as _scipy_stats

#: Batch length where the container does not move (no vibration period), ms.
STILL_BATCH_MS = 10.0

#: Confidence level of the intervals.
CONFIDENCE = 0.95
#: Fewest blocks a blocking level may have: coarser levels estimate the spread too noisily.
MIN_BLOCKS = 8
#: Blocks are merged further while the lag-1 correlation of their means exceeds this many standard
#: errors 1/sqrt(m) of an uncorrelated sequence's (one-sided 5%).
CORRELATION_Z = 1.645


def lag_one_correlation(x):
    """Lag-1 autocorrelation of each row of ``x`` (R, m); 0 for a row without spread."""
    d = x - x.mean(axis=1, keepdims=True)
    den = np.einsum("ij,ij->i", d, d)
    num = np.einsum("ij,ij->i", d[:, 1:], d[:, :-1])
    return np.divide(num, den, out=np.zeros(len(x)), where=den > 0)

#: Columns of :meth:`BinStatistics.bin_table` and their units (``<name>_hw``: the half-width).
BIN_UNITS = {"body": "", "contour": "", "closed": "", "s_lo": "mm", "s_hi": "mm", "length": "mm",
             "count": "", "rate": "1/ms", "rate_density": "1/(ms mm)", "mean_v_n": "m/s",
             "energy_flux": "mJ/(ms mm) = W/mm"}

#: The estimated columns that carry a half-width.
ESTIMATES = ("rate", "rate_density", "mean_v_n", "energy_flux")


def batch_period(window):
    """The batch length of a run's bins, ms: the vibration period of its observation window,
    :data:`STILL_BATCH_MS` where no body moves.

    Parameters
    ----------
    window : vibro_openmm.technology.window.ObservationWindow
    """
    return window.period if window.period is not None else STILL_BATCH_MS


def batch_estimates(n, v, e, period, length):
    """Estimates and 95% half-widths from per-batch totals (rows: bins or bodies).

    Parameters
    ----------
    n, v, e : ndarray (R, P)
        Per complete batch: impact count, sum of v_n (m/s), sum of impact energy (mJ).
    period : float
        Batch length T, ms.
    length : ndarray (R,)
        Length of each row's stretch of boundary, mm.

    Returns
    -------
    dict of ndarray (R,)
        rate, rate_density, mean_v_n, energy_flux and each one's ``_hw`` (NaN where P < 2; at the
        blocking level the module's docstring describes).
    """
    n, v, e = (np.asarray(x, dtype=float) for x in (n, v, e))
    p = n.shape[1]
    length = np.asarray(length, dtype=float)
    quantile = _scipy_stats.t.ppf(0.5 + 0.5 * CONFIDENCE, p - 1) if p >= 2 else np.nan

    def half_width(x):
        if p < 2:
            return np.full(len(x), np.nan)
        out = quantile * x.std(axis=1, ddof=1) / np.sqrt(p)
        blocks, b = x, 1
        correlated = np.ones(len(x), dtype=bool)
        # the blocking levels: blocks of 2b periods where those of b still correlate
        while p // (2 * b) >= MIN_BLOCKS:
            correlated &= lag_one_correlation(blocks) > CORRELATION_Z / np.sqrt(blocks.shape[1])
            if not correlated.any():
                break
            b *= 2
            m = p // b
            blocks = x[:, :m * b].reshape(len(x), m, b).mean(axis=2)
            level = (_scipy_stats.t.ppf(0.5 + 0.5 * CONFIDENCE, m - 1)
                     * blocks.std(axis=1, ddof=1) / np.sqrt(m))
            out = np.where(correlated, level, out)
        return out

    with np.errstate(invalid="ignore", divide="ignore"):
        n_mean = n.mean(axis=1) if p else np.full(len(n), np.nan)
        e_mean = e.mean(axis=1) if p else np.full(len(e), np.nan)
        ratio = np.where(n.sum(axis=1) > 0, v.sum(axis=1) / n.sum(axis=1), np.nan)
        out = {"rate": n_mean / period, "rate_hw": half_width(n) / period,
               "energy_flux": e_mean / (period * length),
               "energy_flux_hw": half_width(e) / (period * length),
               "mean_v_n": ratio, "mean_v_n_hw": half_width(v - ratio[:, None] * n) / n_mean}
    if p >= 2:
        out["rate_hw"] = np.where(n.sum(axis=1) > 0, out["rate_hw"],
                                  -np.log(0.5 - 0.5 * CONFIDENCE) / (p * period))
        out["energy_flux_hw"] = np.where(n.sum(axis=1) > 0, out["energy_flux_hw"], np.nan)
    out["rate_density"] = out["rate"] / length
    out["rate_density_hw"] = out["rate_hw"] / length
    return out


class BinStatistics:
    """Streamed per-period tallies of the impacts of each arc-length bin.

    Parameters
    ----------
    stats : vibro_openmm.technology.stats.SegmentStatistics
        The segment statistics fed the same blocks: its :meth:`~SegmentStatistics.impacts` picks
        the impacts (window, carried contacts, impact speed) and its ``t_start`` is the start of the
        first batch.
    bins : vibro_openmm.technology.arcbins.ArcBins
        Bins of ``stats.segments``.
    period : float
        Batch length, ms: one vibration period (``technology.window.vibration_period``).
    """

    def __init__(self, stats, bins, period):
        if not period > 0:
            raise ValueError(f"batch period = {period!r} ms; give a positive length")
        self.stats = stats
        self.bins = bins
        self.period = float(period)
        self.t_end = float(stats.t_start)
        shape = (len(bins), 0)
        self.count = np.zeros(shape, dtype=np.int64)
        self.sum_v_n = np.zeros(shape)
        self.sum_energy = np.zeros(shape)

    @property
    def t_start(self):
        """Start of the first batch, ms: the segment statistics' window start."""
        return self.stats.t_start

    @property
    def complete_batches(self):
        """Number of whole periods between ``t_start`` and the time reached."""
        return max(0, int(np.floor((self.t_end - self.t_start) / self.period + 1e-9)))

    def update(self, events, t_now=None):
        """Add one block of events (the block given to ``stats.update``).

        Parameters
        ----------
        events : ndarray of EVENT_DTYPE
        t_now : float or None
            Simulated time reached, ms.
        """
        if t_now is not None:
            self.t_end = max(self.t_end, float(t_now))
        rows, t, values = self.stats.impacts(events)
        if rows.size == 0:
            return
        batch = np.floor((t - self.t_start) / self.period).astype(np.int64)
        n_batches = int(batch.max()) + 1
        if n_batches > self.count.shape[1]:
            pad = ((0, 0), (0, n_batches - self.count.shape[1]))
            self.count, self.sum_v_n, self.sum_energy = (
                np.pad(x, pad) for x in (self.count, self.sum_v_n, self.sum_energy))
        width = self.count.shape[1]
        flat = self.bins.of_segment[rows] * width + batch
        size = len(self.bins) * width
        self.count += np.bincount(flat, minlength=size).reshape(-1, width)
        self.sum_v_n += np.bincount(flat, weights=values["v_n"], minlength=size).reshape(-1, width)
        self.sum_energy += np.bincount(flat, weights=values["energy"],
                                       minlength=size).reshape(-1, width)

    _STATE = ("t_end", "count", "sum_v_n", "sum_energy")

    def state(self):
        """The accumulated state (copies), for checkpoints: restore with :meth:`set_state`."""
        return {name: np.copy(getattr(self, name)) for name in self._STATE}

    def set_state(self, state):
        """Restore a :meth:`state` of an accumulator built with the same arguments."""
        for name in self._STATE:
            setattr(self, name, np.copy(state[name]))
        self.t_end = float(self.t_end)

    def _batches(self, x):
        p = self.complete_batches
        out = np.zeros((x.shape[0], p), dtype=x.dtype)
        k = min(p, x.shape[1])
        out[:, :k] = x[:, :k]
        return out

    def bin_table(self):
        """Per-bin estimates over the complete batches.

        Returns
        -------
        dict of ndarray (K,)
            body, contour, closed, s_lo, s_hi, length (mm), count (every impact fed, the trailing
            incomplete period included) and :data:`ESTIMATES` with their ``_hw`` half-widths;
            units in :data:`BIN_UNITS`.
        """
        b = self.bins
        cols = {"body": b.body, "contour": b.contour, "closed": b.closed, "s_lo": b.s_lo,
                "s_hi": b.s_hi, "length": b.length, "count": self.count.sum(axis=1)}
        cols.update(batch_estimates(self._batches(self.count), self._batches(self.sum_v_n),
                                    self._batches(self.sum_energy), self.period, b.length))
        return cols

    def body_table(self):
        """Part-level estimates: each body's bins added up per batch.

        Returns
        -------
        dict of ndarray (number of bodies,)
            body, length (mm), count and :data:`ESTIMATES` with their ``_hw`` half-widths.
        """
        b = self.bins
        bodies = np.unique(b.body)

        def per_body(x):
            return np.stack([x[b.body == body].sum(axis=0) for body in bodies])

        length = np.array([b.length[b.body == body].sum() for body in bodies])
        cols = {"body": bodies, "length": length, "count": per_body(self.count).sum(axis=1)}
        cols.update(batch_estimates(self._batches(per_body(self.count)),
                                    self._batches(per_body(self.sum_v_n)),
                                    self._batches(per_body(self.sum_energy)), self.period, length))
        return cols


def bin_units(name):
    """Unit of a bin or part-level column (a ``_hw`` half-width takes its estimate's unit)."""
    return BIN_UNITS[name[:-3] if name.endswith("_hw") else name]
