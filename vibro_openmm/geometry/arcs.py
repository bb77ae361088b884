"""Contact of a ball with a boundary pseudo-particle: an arc of the contour (docs/model.md 2a).

Pseudo-particle j is the arc of the contour's osculating circle at its segment midpoint P_j:
unit normal n_j into the free space, tangent tau_j = (-n_y, n_x), signed curvature kappa_j (1/mm;
> 0 where the contour bends toward the free side, concave seen from the media; 0 on a straight
segment) and half-length a_j (mm). A ball of radius R centred at x, u = x - P_j, h = u . n_j,
t = u . tau_j, with c = 1 - kappa h, s = kappa t and q = sqrt(c^2 + s^2), has

    gap     g = (2 h - kappa (h^2 + t^2)) / (1 + q)          centre to circle, mm (h on a line)
    normal  N = (c n_j - s tau_j) / q                         unit, from the arc toward x
    foot    sigma = atan2(s, c) / kappa  (t for kappa = 0)    arc length of the nearest circle
                                                              point from P_j, mm

and touches the arc when sigma lies in [-a_j, a_j) (the arc owns the ball: neighbouring arcs share
their joints, so a ball on a joint touches one arc) and 0 < g < R; its overlap is delta = R - g.
A ball whose centre lies behind the circle (g <= 0: the far face of a thin flange seen from its
front) is not in contact with it. The Hertz radius of the pair is that of a ball on a cylinder of
radius 1/|kappa|, 1/R* = 1/R - kappa, with kappa limited to [-1/R, 1/(2 R)]: a corner or an edge
sharper than the ball counts as a ball of the same size (R* = R/2).

A sharp convex corner of a contour is an arc of curvature -1 / (VERTEX_RADIUS_FRACTION R) spanning
the corner's turn: in effect the corner point, with the ball's normal through it.

The same formulas, in the same order, are the plugin's (plugin/openmmapi/include/internal/
DEMContactLaws.h, demArcContact and demArcRadius). Units: mm.
"""

import numpy as np

#: Radius of curvature of a sharp convex corner's arc, as a fraction of the smallest media radius:
#: the corner point to 1e-6 R.
VERTEX_RADIUS_FRACTION = 1e-6


def arc_geometry(ux, uy, nx, ny, curvature, half_length):
    """Gap, ownership and normal of points against arcs; arrays over (point, arc) pairs.

    Parameters
    ----------
    ux, uy : array_like
        x - P_j, mm.
    nx, ny : array_like
        Unit normal n_j of the arc at P_j, into the free space.
    curvature : array_like
        kappa_j, 1/mm (> 0 concave).
    half_length : array_like
        a_j, mm.

    Returns
    -------
    gap : ndarray
        g, the distance from x to the arc's circle, mm (< 0 behind it).
    owned : ndarray of bool
        sigma in [-a_j, a_j): the arc owns the point.
    cnx, cny : ndarray
        The unit normal N from the circle toward x.
    """
    ux, uy = np.asarray(ux, float), np.asarray(uy, float)
    nx, ny = np.asarray(nx, float), np.asarray(ny, float)
    k = np.asarray(curvature, float)
    h = ux * nx + uy * ny
    t = uy * nx - ux * ny
    c = 1.0 - k * h
    s = k * t
    q = np.sqrt(c * c + s * s)
    gap = (2.0 * h - k * (h * h + t * t)) / (1.0 + q)
    flat = k == 0.0
    sigma = np.where(flat, t, np.arctan2(s, c) / np.where(flat, 1.0, k))
    a = np.asarray(half_length, float)
    return gap, (sigma >= -a) & (sigma < a), (c * nx + s * ny) / q, (c * ny - s * nx) / q


def arc_contact(ux, uy, nx, ny, curvature, half_length, radius):
    """Overlap and contact normal of balls with arcs; arrays over pairs.

    Parameters
    ----------
    ux, uy, nx, ny, curvature, half_length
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
    gap, owned, cnx, cny = arc_geometry(ux, uy, nx, ny, curvature, half_length)
    r = np.asarray(radius, float)
    return owned & (gap > 0.0) & (gap < r), r - gap, cnx, cny


def arc_radius(radius, curvature):
    """Hertz radius R* = R / (1 - R kappa) of a ball of radius R on an arc, kappa in [-1/R, 1/(2R)]; mm."""
    r = np.asarray(radius, float)
    k = np.clip(np.asarray(curvature, float), -1.0 / r, 0.5 / r)
    return r / (1.0 - r * k)


def arc_reach(half_length, curvature, media_radius):
    """Largest |x - P_j| - R of a ball of radius at most R touching the arc, mm.

    A touching ball's centre lies within sqrt(R^2 + (1 + R |kappa|) a^2) of P_j (its foot point on
    the arc within the chord a of P_j, its centre within R of the foot); this is at most R + the
    returned value a sqrt(1 + R |kappa|).
    """
    a = np.asarray(half_length, float)
    return a * np.sqrt(1.0 + float(media_radius) * np.abs(np.asarray(curvature, float)))


__all__ = ["VERTEX_RADIUS_FRACTION", "arc_geometry", "arc_contact", "arc_radius", "arc_reach"]
