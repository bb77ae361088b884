"""Arc-length bins: groups of consecutive whole boundary segments along each contour of each body.

Segments are sized for the contact geometry (about one media diameter); results for an engineer
are given per bin of a chosen length along the arc (scene key ``technology.bin_length_mm``). The
rule (docs/technology.md section 2.2): a contour of length L (the sum of its segment lengths) gets
n = max(1, round(L / target)) bins of nominal length L / n, the nominal length nearest the target
that tiles the contour; each segment goes, whole, to the nominal bin holding its midpoint (arc
position measured from the start of the contour's first segment). A bin is therefore a run of
consecutive whole segments whose length is within one segment length of L / n; a nominal bin that
gets no segment midpoint (possible only where a segment is longer than L / n) is dropped. A closed
contour's bins tile its whole length (the last bin ends where the first begins); an open contour's
bins run from its first segment's start to its last segment's end.

Units: mm.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError


@dataclass
class ArcBins:
    """K arc-length bins of a segment table and the bin of each of its M segments.

    Attributes
    ----------
    of_segment : ndarray of int (M,)
        Bin index (0..K-1) of each row of the segment table.
    body, contour : ndarray of int (K,)
        Body id and contour index (within the body) of each bin; bins are ordered by body, contour
        and arc length.
    closed : ndarray of bool (K,)
        Whether the bin's contour is closed.
    s_lo, s_hi : ndarray (K,)
        Arc-length edges of each bin on its contour (start of its first segment, end of its last),
        mm; on a contour the bins are contiguous, s_hi[k] = s_lo[k + 1].
    length : ndarray (K,)
        Sum of the lengths of the bin's segments, mm.
    target : float
        The bin length asked for, mm.
    """

    of_segment: np.ndarray
    body: np.ndarray
    contour: np.ndarray
    closed: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    length: np.ndarray
    target: float

    def __len__(self):
        return len(self.body)

    def add(self, values):
        """Sum per-segment values into the bins.

        Parameters
        ----------
        values : ndarray (M, ...)
            One row per segment-table row.

        Returns
        -------
        ndarray (K, ...)
        """
        values = np.asarray(values)
        out = np.zeros((len(self),) + values.shape[1:], dtype=values.dtype)
        np.add.at(out, self.of_segment, values)
        return out


def _contours(segments):
    contour = segments.contour if segments.contour is not None else \
        np.zeros(len(segments), dtype=np.int64)
    closed = segments.closed if segments.closed is not None else np.zeros(len(segments), bool)
    return contour, closed


def check_bin_length(segments, bin_length, key="technology.bin_length_mm"):
    """Refuse a bin length shorter than the shortest segment or longer than the shortest contour.

    Parameters
    ----------
    segments : vibro_openmm.technology.segments.SegmentTable
    bin_length : float
        mm.
    key : str
        The scene key named in the error.

    Raises
    ------
    UserError
        Naming the key, the value and the allowed range.
    """
    contour, _ = _contours(segments)
    shortest = float(segments.length.min())
    pairs = np.unique(np.column_stack([segments.body, contour]), axis=0)
    longest_allowed = min(float(segments.length[(segments.body == b) & (contour == c)].sum())
                          for b, c in pairs)
    if not shortest <= bin_length <= longest_allowed:
        raise UserError(f"{key} = {bin_length!r} mm: give a bin length between the shortest "
                        f"segment ({shortest:.4g} mm) and the shortest contour "
                        f"({longest_allowed:.4g} mm), e.g. one media diameter; leave the key out "
                        "for the default (the mean media diameter)")


def arc_bins(segments, bin_length):
    """Group the segments of every contour of every body into arc-length bins.

    Parameters
    ----------
    segments : vibro_openmm.technology.segments.SegmentTable
        Uses body, contour, closed, s and length (no contour column: one open contour per body).
    bin_length : float
        Target bin length, mm (> 0).

    Returns
    -------
    ArcBins
    """
    if not bin_length > 0:
        raise UserError(f"technology.bin_length_mm = {bin_length!r} mm: give a positive length")
    contour, closed = _contours(segments)
    of_segment = np.empty(len(segments), dtype=np.int64)
    cols = {k: [] for k in ("body", "contour", "closed", "s_lo", "s_hi", "length")}
    for b, c in np.unique(np.column_stack([segments.body, contour]), axis=0):
        rows = np.flatnonzero((segments.body == b) & (contour == c))
        rows = rows[np.argsort(segments.s[rows], kind="stable")]
        s, length = segments.s[rows], segments.length[rows]
        start = s[0] - 0.5 * length[0]
        total = float(length.sum())
        n = max(1, int(round(total / bin_length)))
        nominal = np.minimum(np.floor((s - start) / (total / n)).astype(np.int64), n - 1)
        kept, local = np.unique(nominal, return_inverse=True)
        of_segment[rows] = len(cols["body"]) + local
        for k in range(len(kept)):
            mine = local == k
            cols["body"].append(b)
            cols["contour"].append(c)
            cols["closed"].append(bool(closed[rows[0]]))
            cols["s_lo"].append(float(s[mine][0] - 0.5 * length[mine][0]))
            cols["s_hi"].append(float(s[mine][-1] + 0.5 * length[mine][-1]))
            cols["length"].append(float(length[mine].sum()))
    return ArcBins(of_segment=of_segment,
                   body=np.array(cols["body"], dtype=np.int64),
                   contour=np.array(cols["contour"], dtype=np.int64),
                   closed=np.array(cols["closed"], dtype=bool),
                   s_lo=np.array(cols["s_lo"]), s_hi=np.array(cols["s_hi"]),
                   length=np.array(cols["length"]), target=float(bin_length))
