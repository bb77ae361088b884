"""Arc-length parametrised curves through contours, and their cutting into segments.

A :class:`Curve` follows a :class:`~vibro_openmm.geometry.contours.Contour` either exactly (``kind
= "linear"``, the polyline itself, as the paper's linear splines) or through a scipy parametric
spline (``"quadratic"`` or ``"cubic"``, periodic for a closed contour, ``scipy.interpolate.splprep``).
Every curve is parametrised by its arc length s in [0, L]. :func:`cut` cuts it into segments of a
target length, uniform or following a local length limit.

Units: mm.
"""

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep

from ..errors import UserError

KINDS = {"linear": 1, "quadratic": 2, "cubic": 3}


class Curve:
    """A contour as a curve r(s) parametrised by arc length s (mm).

    Parameters
    ----------
    contour : Contour
    kind : {"linear", "quadratic", "cubic"}
        "linear" keeps the polyline; the others fit a spline of degree 2 or 3 through (or, with
        ``smoothing`` > 0, near) the points, periodic when the contour is closed.
    smoothing : float
        scipy's ``s`` (sum of squared residuals allowed, mm^2); 0 interpolates.
    resolution : int
        Samples per input point used to tabulate the arc length of a spline.
    """

    def __init__(self, contour, kind="linear", smoothing=0.0, resolution=20):
        if kind not in KINDS:
            raise UserError(f"spline kind = {kind!r}; use one of {tuple(KINDS)}")
        self.contour = contour
        self.kind = kind
        self.closed = contour.closed
        ring = contour.ring
        if kind == "linear":
            self._ring = ring
            self._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))])
            self.length = float(self._s[-1])
            return
        k = KINDS[kind]
        need = k + 1 if not self.closed else k + 2
        if len(ring) < need:
            raise UserError(f"contour {contour.name!r}: {len(contour.points)} points are too few "
                            f"for a {kind} spline; give at least {need} or use kind='linear'")
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))])
        u = chord / chord[-1]
        self._tck, _ = splprep(ring.T, u=u, k=k, s=smoothing, per=int(self.closed), quiet=2)
        uu = np.linspace(0.0, 1.0, max(2000, resolution * len(ring)) + 1)
        xy = np.column_stack(splev(uu, self._tck))
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        self._u_of_s = (s, uu)
        self.length = float(s[-1])

    def _wrap(self, s):
        s = np.asarray(s, dtype=float)
        return np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)

    def point(self, s):
        """Points r(s), (n, 2) mm, for arc lengths ``s`` (n,) mm."""
        s = self._wrap(s)
        if self.kind == "linear":
            return np.column_stack([np.interp(s, self._s, self._ring[:, k]) for k in range(2)])
        return np.column_stack(splev(np.interp(s, *self._u_of_s), self._tck))

    def tangent(self, s):
        """Unit tangents dr/ds, (n, 2)."""
        s = self._wrap(s)
        if self.kind == "linear":
            e = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._ring) - 2)
            d = self._ring[e + 1] - self._ring[e]
        else:
            d = np.column_stack(splev(np.interp(s, *self._u_of_s), self._tck, der=1))
        return d / np.linalg.norm(d, axis=1)[:, None]

    def normal(self, s):
        """Unit normals z x t, pointing into the free space, (n, 2)."""
        t = self.tangent(s)
        return np.column_stack([-t[:, 1], t[:, 0]])

    def vertex_arc_lengths(self):
        """Arc lengths of a polyline's vertices (mm): each once on a closed curve (from 0), both
        ends included on an open one."""
        if self.kind != "linear":
            raise ValueError("vertex_arc_lengths: a spline has no vertices")
        return self._s[:-1].copy() if self.closed else self._s.copy()

    def sample(self, spacing):
        """Arc lengths and points at most ``spacing`` (mm) apart, including both ends if open."""
        n = max(int(np.ceil(self.length / spacing)), 3 if self.closed else 1)
        s = np.arange(n) * (self.length / n) if self.closed else np.linspace(0, self.length, n + 1)
        return s, self.point(s)


@dataclass(frozen=True)
class Cut:
    """Segments of one curve.

    Attributes
    ----------
    start, end : ndarray (n,)
        Arc lengths of the segment ends, mm.
    middle : ndarray (n,)
        Arc length of the segment midpoints, mm.
    length : ndarray (n,)
        Arc lengths of the segments, mm.
    midpoint : ndarray (n, 2)
        r(middle), mm.
    normal : ndarray (n, 2)
        Unit normal of the chord r(end) - r(start), into the free space (for a straight or
        circular segment, the normal at the midpoint).
    """

    start: np.ndarray
    end: np.ndarray
    middle: np.ndarray
    length: np.ndarray
    midpoint: np.ndarray
    normal: np.ndarray


def cut(curve, segment_length, tolerance=0.25, span=None, whole=True):
    """Cut a curve, or a stretch of it, into equal segments.

    Parameters
    ----------
    curve : Curve
    segment_length : float
        Target segment length s, mm: the stretch is cut into n = round(L/s) equal segments of
        length L/n (at least one; at least three for a whole closed curve).
    tolerance : float
        For a whole curve, the largest relative deviation of L/n from s allowed; a shorter contour
        is refused. A stretch between sharp corners takes the nearest count, however short.
    span : (float, float), optional
        Arc lengths (mm) of the stretch's ends; default the whole curve. On a closed curve the end
        may exceed its length (a stretch through s = 0).
    whole : bool
        Whether the stretch is the whole curve (applies ``tolerance`` and the closed minimum).

    Returns
    -------
    Cut
    """
    lo, hi = (0.0, curve.length) if span is None else (float(span[0]), float(span[1]))
    L = hi - lo
    s = float(segment_length)
    min_n = 3 if curve.closed and whole else 1
    n = max(int(round(L / s)), min_n)
    if whole and abs(L / n - s) > tolerance * s:
        raise UserError(f"contour {curve.contour.name!r}: length {L:.4g} mm cannot be cut into "
                        f"segments of segment_length = {s:.4g} mm within {tolerance:.0%} "
                        f"({n} segments of {L / n:.4g} mm); use a segment length below "
                        f"{L / min_n:.4g} mm or enlarge the contour")
    edges = np.linspace(lo, hi, n + 1)
    return cut_at(curve, edges[:-1], edges[1:])


def cut_at(curve, start, end):
    """The :class:`Cut` of segments with the given start and end arc lengths (mm)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    middle = 0.5 * (start + end)
    chord = curve.point(end) - curve.point(start)
    chord /= np.linalg.norm(chord, axis=1)[:, None]
    normal = np.column_stack([-chord[:, 1], chord[:, 0]])
    return Cut(start, end, middle, end - start, curve.point(middle), normal)
