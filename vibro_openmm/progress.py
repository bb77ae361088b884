"""Progress of the phases around the vibration run: settling, stiffening, validation cases.

One :class:`PhaseProgress` per phase: a tqdm bar on stderr (``"bar"``) with the time left,
nothing (``"quiet"``), or one JSON object per update on stdout (``"jsonl"``) of the form
``{"progress": PHASE, "done": ..., "total": ..., "unit": ..., "eta_s": ..., ...}`` with the
phase's own fields (the settling's kinetic energy against the rest criterion, a stiffening
stage, a validation case). The vibration run's own progress is ``job.RunProgress``.
"""

import sys
import time as _time


class PhaseProgress:
    """Progress over ``total`` units (simulated ms, stages, cases) of one phase.

    Parameters
    ----------
    mode : {"bar", "quiet", "jsonl"}
    phase : str
        Name of the phase ("settle", "stiffen", "validate"), the ``progress`` key of a JSON line.
    total : float
        Units of the whole phase (an upper bound where the phase may stop early: the settling's
        ``settle_max_ms``; the time left is then an upper bound too).
    unit : str
        The units' name ("ms", "stage", "case").
    """

    def __init__(self, mode, phase, total, unit):
        self.mode, self.phase, self.total, self.unit = mode, phase, float(total), unit
        self.t0 = _time.perf_counter()
        self.bar = None
        if mode == "bar":
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, unit=unit, desc=phase, file=sys.stderr,
                            dynamic_ncols=True,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} "
                                       "{unit} [{elapsed}<{remaining}{postfix}]")

    def eta(self, done):
        """Seconds of wall time left at the rate so far (inf before any progress)."""
        wall = _time.perf_counter() - self.t0
        return (self.total - done) * wall / done if done > 0 else float("inf")

    def update(self, done, text="", **fields):
        """``done`` units so far; ``text``: the bar's postfix; ``fields``: the JSON line's."""
        if self.bar is not None:
            self.bar.n = min(float(done), self.total)
            self.bar.set_postfix_str(text, refresh=False)
            self.bar.refresh()
        elif self.mode == "jsonl":
            from .job import json_line
            print(json_line({"progress": self.phase, "done": float(done), "total": self.total,
                             "unit": self.unit, "eta_s": self.eta(done), **fields}), flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
