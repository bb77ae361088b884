"""Contact of a ball with a boundary pseudo-particle: an arc of the contour (docs/model.md 2a).

Pseudo-particle j is the arc of the contour's osculating circle at its segment midpoint P_j:
unit normal n_j into the free space, tangent tau_j = (-n_y, n_x), signed curvature kappa_j (1/mm;
> 0 where the contour bends toward the free side, concave seen from the media; 0 on a straight
segment), bounded by the contour's normal lines at its two joints. In the arc's frame a point is
(t, h) = ((x - P_j) . tau_j, (x - P_j) . n_j); a joint line is given by its joint point (t_J, h_J)
and the contour's unit tangent there (c_J, s_J) (= c_J tau_j + s_J n_j), both in that frame. With
c = 1 - kappa h, s = kappa t and q = sqrt(c^2 + s^2) a ball of radius R centred at x has

    gap     g = (2 h - kappa (h^2 + t^2)) / (1 + q)          centre to circle, mm (h on a line)
    normal  N = (c n_j - s tau_j) / q                         unit, from the arc toward x

and the arc owns it when it lies on or after the start line and before the end line,

    (t - t_S) c_S + (h - h_S) s_S >= 0   and   (t - t_E) c_E + (h - h_E) s_E < 0.

Neighbouring arcs share their joint lines (the joint point and the mean of the two sides'
tangents), so the arcs of a contour partition the plane in front of it: a ball touches one arc
of a smooth contour at a time. It touches arc j when j owns it and 0 < g < R; the overlap is
delta = R - g. A ball whose centre lies behind the circle (g <= 0: the far face of a thin flange
seen from its front) is not in contact with it. The Hertz radius of the pair is that of a ball on a
cylinder of radius 1/|kappa|, 1/R* = 1/R - kappa, with kappa limited to [-1/R, 1/(2 R)]: a corner
or an edge sharper than the ball counts as a ball of the same size (R* = R/2).

A sharp convex corner of a contour is a vertex arc of curvature -1 / (VERTEX_RADIUS_FRACTION R)
between the normal lines of its two faces: in effect the corner point, with the ball's normal
through it.

The same formulas, in the same order, are the plugin's (plugin/openmmapi/include/internal/
DEMContactLaws.h, demArcContact and demArcRadius). Units: mm.
"""

import numpy as np

#: Radius of curvature of a sharp convex corner's arc, as a fraction of the smallest media radius:
#: the corner point to 1e-6 R.
VERTEX_RADIUS_FRACTION = 1e-6
#: Relative margin of :func:`arc_reach`.
REACH_MARGIN = 1e-3


def arc_geometry(ux, uy, nx, ny, curvature, start, end):
    """Gap, ownership and normal of points against arcs; arrays over (point, arc) pairs.

    Parameters
    ----------
    ux, uy : array_like
        x - P_j, mm.
    nx, ny : array_like
        Unit normal n_j of the arc at P_j, into the free space.
    curvature : array_like
        kappa_j, 1/mm (> 0 concave).
    start, end : array_like (..., 4)
        The joint lines (t_J, h_J, c_J, s_J) in the arc's frame (mm, mm, unit tangent).

    Returns
    -------
    gap : ndarray
        g, the distance from x to the arc's circle, mm (< 0 behind it).
    owned : ndarray of bool
        x lies between the arc's joint lines.
    cnx, cny : ndarray
        The unit normal N from the circle toward x.
    """
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    nx, ny = np.asarray(nx, float), np.asarray(ny, float)
    k = np.asarray(curvature, float)
    start, end = np.asarray(start, float), np.asarray(end, float)
    h = ux * nx + uy * ny
    t = uy * nx - ux * ny
    c = 1.0 - k * h
    s = k * t
    q = np.sqrt(c * c + s * s)
    gap = (2.0 * h - k * (h * h + t * t)) / (1.0 + q)
    after = (t - start[..., 0]) * start[..., 2] + (h - start[..., 1]) * start[..., 3]
    before = (t - end[..., 0]) * end[..., 2] + (h - end[..., 1]) * end[..., 3]
    return gap, (after >= 0.0) & (before < 0.0), (c * nx + s * ny) / q, (c * ny - s * nx) / q


def arc_contact(ux, uy, nx, ny, curvature, start, end, radius):
    """Overlap and contact normal of balls with arcs; arrays over pairs.

    Parameters
    ----------
    ux, uy, nx, ny, curvature, start, end
        See :func:`arc_geometry`.
    radius : array_like
        Ball radius R, mm.

    Returns
    -------
    touch : ndarray of bool
        The arc owns the ball and 0 < g < R.
    delta : ndarray
        R - g, mm (meaningful where ``touch``).
    cnx, cny : ndarray
        The unit normal N from the arc toward the ball centre.
    """
    gap, owned, cnx, cny = arc_geometry(ux, uy, nx, ny, curvature, start, end)
    r = np.asarray(radius, float)
    return owned & (gap > 0.0) & (gap < r), r - gap, cnx, cny


def arc_lines(curvature, half_length):
    """The joint lines of an arc of the circle itself: curvature kappa (1/mm) and half-length a
    (mm), its joints the circle's points at arc length -a and +a from P_j and the circle's
    tangents there; (start, end), each (..., 4) in the arc's frame (a straight segment for
    kappa = 0: (-a, 0, 1, 0) and (a, 0, 1, 0))."""
    k = np.asarray(curvature, float)
    a = np.broadcast_to(np.asarray(half_length, float), np.shape(k) or np.shape(half_length))
    k = np.broadcast_to(k, a.shape)
    x = k * a
    t = a * np.sinc(x / np.pi)                       # sin(kappa a) / kappa
    h = 0.5 * x * a * np.sinc(x / (2.0 * np.pi)) ** 2  # (1 - cos(kappa a)) / kappa
    c, s = np.cos(x), np.sin(x)
    return np.stack([-t, h, c, -s], axis=-1), np.stack([t, h, c, s], axis=-1)


def arc_radius(radius, curvature):
    """Hertz radius R* = R / (1 - R kappa) of a ball of radius R on an arc, kappa in [-1/R, 1/(2R)]; mm."""
    r = np.asarray(radius, float)
    k = np.clip(np.asarray(curvature, float), -1.0 / r, 0.5 / r)
    return r / (1.0 - r * k)


def arc_reach(start, end, curvature, media_radius):
    """Largest |x - P_j| - R of a ball of radius at most R touching the arc, mm (a bound).

    The foot point of a touching ball lies on the circle between the joint lines, within the
    chord b = max |J - P_j| of P_j (to the arc's deviation from the contour), and its centre within
    R of it: |x - P_j|^2 <= R^2 + (1 + R |kappa|) b^2, at most (R + b sqrt(1 + R |kappa|))^2. The
    returned b sqrt(1 + R |kappa|) carries a relative margin ``REACH_MARGIN`` and, for vertex
    arcs (b = 0), the circle's radius.
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    b = np.maximum(np.hypot(start[..., 0], start[..., 1]), np.hypot(end[..., 0], end[..., 1]))
    k = np.abs(np.asarray(curvature, float))
    rho = np.where(k > 0.0, 1.0 / np.where(k > 0.0, k, 1.0), 0.0)
    r = float(media_radius)
    return (1.0 + REACH_MARGIN) * (b * np.sqrt(1.0 + r * k) + np.minimum(rho, REACH_MARGIN * r))


__all__ = ["VERTEX_RADIUS_FRACTION", "arc_geometry", "arc_contact", "arc_lines", "arc_radius",
           "arc_reach"]
