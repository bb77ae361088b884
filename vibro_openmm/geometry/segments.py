"""Boundary pseudo-particles: contour segments as spheres touching the contour (docs/model.md 2a).

Each segment j of a body's contour becomes one pseudo-particle: a sphere of radius R_b,j touching
the contour at the segment midpoint P_j, centre c_j = P_j - R_b,j n_j inside the solid. A ball of
radius R rolling along the contour rises and falls by the bump height h (:func:`bump_height`;
on a flat contour (R + R_b) - sqrt((R + R_b)^2 - (s/2)^2) ~ s^2 / (8 (R + R_b))).

R_b is chosen for h = f R (f = ``bump_fraction``, default 0.5 %, below the required 1 %; R the
smallest media radius; :func:`sphere_radius`, which is s^2 / (8 f R) - R on a flat contour), capped
at the inscribed radius rho_j (the largest sphere tangent at P_j that stays inside the body's solid:
without it a large sphere would stick out through the far face of a flange or past a corner) and at
100 R (float32 resolution of the overlap); where a cap binds, the segments are shortened
(:func:`length_limit`) so that h stays near f R. Finally :func:`separate` shrinks spheres so that a
ball pressed into any P_j by up to 2 f R touches sphere j alone. See docs/geometry.md section 4.

The requested segment length may not be below the smallest media radius: below it R_b < 24 R on a
flat wall and the boundary's Hertz radius R* = R R_b / (R + R_b) departs from a flat wall's by more
than 4 %.

Units: mm.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .splines import Curve, cut

#: Default bump height as a fraction of the smallest media radius (0.5 %; the requirement is 1 %).
DEFAULT_BUMP_FRACTION = 0.005


#: A ball pressed into a segment's point by up to this many times f R touches that sphere alone
#: (2 f R = 1 % of R at the default f, about 8 times the overlap of a 0.5 m/s steel impact).
SINGLE_CONTACT_FACTOR = 2.0
#: The segment length limit is computed for LIMIT_MARGIN times the cap: on a convex fillet the
#: limit for R_b = rho is unbounded, while the separation and the fillet's ends give R_b a little
#: below rho.
LIMIT_MARGIN = 0.9
#: Largest pseudo-particle radius as a multiple of the smallest media radius. The engines compute
#: the overlap as R + R_b - |r - c_j|; in float32 its resolution is about 6e-8 (R + R_b).
MAX_RADIUS_RATIO = 100.0


def _clamped(curvature, media_radius):
    """Curvature clamped to at most 1/(2R): a concave corner sharper than that is not reached."""
    return np.minimum(np.asarray(curvature, float), 0.5 / media_radius)


def flat_radius(segment_length, media_radius, bump_fraction=DEFAULT_BUMP_FRACTION):
    """R_b that gives a bump h = f R on a flat contour: s^2 / (8 f R) - R, mm."""
    return np.asarray(segment_length) ** 2 / (8.0 * bump_fraction * media_radius) - media_radius


def bump_height(segment_length, media_radius, boundary_radius, curvature=0.0):
    """Bump height felt by a ball of radius R on spheres of radius R_b spaced s apart, mm.

    On a contour of curvature kappa (1/mm; > 0 where it bends toward the free side, concave seen
    from the media; < 0 on a convex fillet) the sphere centres lie on a circle of radius
    D = 1/kappa + R_b about the centre of curvature and the ball centre at r_0 = D - a in front of
    a sphere (a = R + R_b); midway between two spheres, Delta = s kappa apart, it reaches
    r_v = D cos(Delta/2) - sqrt(a^2 - D^2 sin^2(Delta/2)), so

        h = r_v - r_0 = (D sin(Delta/2))^2 / (a + sqrt(a^2 - (D sin(Delta/2))^2))
            - 2 D sin^2(Delta/4),

    which is (R + R_b) - sqrt((R + R_b)^2 - (s/2)^2) on a flat contour and 0 on a convex arc of
    radius R_b (all centres at the arc's centre).
    """
    s = np.asarray(segment_length, float)
    R = float(media_radius)
    k = _clamped(curvature, R)
    a = R + np.asarray(boundary_radius, float)
    small = np.abs(k * s) < 1e-9
    ks = np.where(small, 1.0, k)
    half = np.where(small, 0.5 * s, (1.0 / ks + a - R) * np.sin(0.5 * s * ks))
    sag = np.where(small, 0.0, 2.0 * (1.0 / ks + a - R) * np.sin(0.25 * s * ks) ** 2)
    chord = half * half
    return chord / (a + np.sqrt(np.maximum(a * a - chord, 0.0))) - sag


def sphere_radius(segment_length, media_radius, curvature, cap, bump_fraction):
    """R_b that gives the bump f R, capped; mm.

    From the small-slope form of :func:`bump_height`, h ~ s^2 (1 + R_b kappa)(1 - R kappa) /
    (8 (R + R_b)): R_b = (s^2 (1 - R kappa) - 8 f R^2) / (8 f R - s^2 kappa (1 - R kappa)), and
    ``cap`` where the denominator is not positive (no radius reaches f R) or the value exceeds it.
    On a convex fillet of radius rho this is a little below rho: the bump is kept at f R rather
    than 0, since a smaller bump lets a ball overlap several spheres at once (the overlap at which
    a ball pressed into sphere j first touches j + 1 is about 4 h).
    """
    s2 = np.asarray(segment_length, float) ** 2
    R = float(media_radius)
    k = _clamped(curvature, R)
    f = bump_fraction
    num = s2 * (1.0 - R * k) - 8.0 * f * R * R
    den = 8.0 * f * R - s2 * k * (1.0 - R * k)
    rb = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)
    return np.minimum(np.maximum(rb, 0.0), cap)


def length_limit(media_radius, curvature, cap, bump_fraction):
    """Longest segment whose bump stays f R with R_b = cap: sqrt(8 f R (R + cap) / F), mm.

    F = (1 + cap kappa)(1 - R kappa) is the curvature factor of :func:`sphere_radius`; where it
    vanishes (a convex arc of radius cap) any length is allowed.
    """
    R = float(media_radius)
    k = _clamped(curvature, R)
    factor = (1.0 + cap * k) * (1.0 - R * k)
    ok = factor > 1e-12
    return np.where(ok, np.sqrt(8.0 * bump_fraction * R * (R + cap) / np.where(ok, factor, 1.0)),
                    np.inf)


def curvature(curve, s, window):
    """Curvature (1/mm) at arc lengths ``s``: the turn of the tangent over s +- ``window``.

    Positive where the contour bends toward the free side (concave seen from the media).
    """
    s = np.asarray(s, float)
    lo, hi = s - window, s + window
    if not curve.closed:
        lo, hi = np.clip(lo, 0.0, curve.length), np.clip(hi, 0.0, curve.length)
    t1, t2 = curve.tangent(lo), curve.tangent(hi)
    turn = np.arctan2(t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0], np.einsum("ij,ij->i", t1, t2))
    return turn / np.maximum(hi - lo, 1e-300)


def inscribed_radius(points, normals, solid_samples, exclude, clearance=0.0, far=np.inf, chunk=256):
    """Largest radius of a sphere tangent at each point, centre along -normal, inside the solid.

    A sphere of radius rho tangent at P with centre P - rho n passes through a contour point Q when
    rho = |P - Q|^2 / (2 n . (P - Q)); the smallest such rho over the points Q behind the tangent
    line (n . (P - Q) > 0) and at least ``exclude`` from P is the inscribed radius. The exclusion
    keeps the polyline's own vertices (an arc drawn as chords) from counting as sharp corners; the
    sphere may then cross the contour within ``exclude`` of P by at most exclude^2 / (2 rho).
    Points Q at least ``far`` from P (the opposite face of a flange, another feature) must stay
    ``clearance`` outside the sphere: rho = (|P - Q|^2 - c^2) / (2 (n . (P - Q) + c)), so that a
    ball pressed into that face by up to c does not reach the sphere from behind.

    Parameters
    ----------
    points, normals : ndarray (M, 2)
        Tangent points (mm) and unit normals into the free space.
    solid_samples : ndarray (Q, 2)
        Points densely sampled along all contours of the body, mm.
    exclude : float
        Contour points nearer than this to P are ignored, mm.
    clearance, far : float
        Clearance c (mm) kept from contour points at least ``far`` (mm) from P.

    Returns
    -------
    ndarray (M,)
        mm; ``inf`` where nothing limits the sphere.
    """
    out = np.full(len(points), np.inf)
    scale = max(float(np.abs(solid_samples).max()), 1.0)
    for k in range(0, len(points), chunk):
        p, n = points[k:k + chunk, None, :], normals[k:k + chunk, None, :]
        d = p - solid_samples[None, :, :]
        depth = np.einsum("pqk,pqk->pq", d, np.broadcast_to(n, d.shape))
        dist2 = np.einsum("pqk,pqk->pq", d, d)
        c = np.where(dist2 >= far * far, clearance, 0.0)
        ok = (depth > 1e-9 * scale) & (dist2 >= exclude * exclude)
        rho = np.where(ok, (dist2 - c * c) / (2.0 * np.where(ok, depth + c, 1.0)), np.inf)
        out[k:k + chunk] = rho.min(axis=1)
    return out


@dataclass(frozen=True)
class Segments:
    """The boundary pseudo-particles of one body, arrays over its M segments.

    Attributes
    ----------
    body : int
        Body id.
    contour : ndarray of int (M,)
        Index of the segment's contour in the body.
    segment : ndarray of int (M,)
        Global segment id (``first_segment`` + 0..M-1).
    arc_position : ndarray (M,)
        Arc length of the segment midpoint along its contour, mm.
    length : ndarray (M,)
        Segment arc length s_j, mm.
    midpoint : ndarray (M, 2)
        P_j in the body frame, mm.
    normal : ndarray (M, 2)
        Unit normal n_j into the free space.
    radius : ndarray (M,)
        Pseudo-particle radius R_b,j, mm.
    bump : ndarray (M,)
        Bump height felt by the smallest media ball on a flat stretch, mm.
    media_radius : float
        The media radius R the pseudo-particles were sized for, mm.
    closed : tuple of bool
        Whether each of the body's contours is closed (indexed by ``contour``).
    """

    body: int
    contour: np.ndarray
    segment: np.ndarray
    arc_position: np.ndarray
    length: np.ndarray
    midpoint: np.ndarray
    normal: np.ndarray
    radius: np.ndarray
    bump: np.ndarray
    media_radius: float
    closed: tuple = ()

    @property
    def count(self):
        """Number of pseudo-particles M."""
        return len(self.length)

    @property
    def centres(self):
        """Sphere centres c_j = P_j - R_b,j n_j, (M, 2) mm."""
        return self.midpoint - self.radius[:, None] * self.normal


#: Clearance, as a fraction of R, between a sphere and the far faces of its body (a thin flange's
#: other side): a ball pressed that deep into such a face never touches the sphere from behind, so
#: the engines' neighbour cutoff stays near R + s/2 (docs/model.md 2a).
INSCRIBED_CLEARANCE = 0.15
#: Smallest sphere the single-contact pass leaves, as a fraction of R: on features thinner than a
#: ball (a cap thinner than the ball diameter) a double contact is accepted rather than a sphere
#: that vanishes.
MIN_RADIUS = 0.2
#: A test ball that overlaps a sphere it faces by more than this fraction of R cannot be there.
INFEASIBLE_DEPTH = 0.25
#: Normals closer than 30 degrees belong to one smooth stretch of contour (see :func:`separate`).
SAME_FACE_COSINE = float(np.cos(np.radians(30.0)))


def separate(midpoint, normal, radius, media_radius, depth, chunk=512, max_rounds=20):
    """Shrink spheres so that a ball pressed into any P_j by ``depth`` touches sphere j alone.

    For every j the ball centre x_j = P_j + (R - depth) n_j is tested against every other sphere
    k of the body; where they overlap, R_b,k is reduced to the largest value clear of x_j,
    (|A|^2 - R^2) / (2 (R - A . n_k)) with A = x_j - P_k. Such k are neighbours on the same smooth
    stretch with a much flatter sphere (n_j . n_k > cos 30 deg), or spheres that reach the ball
    from behind their own segment (A . n_k < 0: the opposite face of a thin wall). A ball in a
    concave corner, in front of two faces whose normals differ by more than 30 deg, touches both:
    that is a real double contact and is kept. Radii only shrink, so the rounds converge.

    Parameters
    ----------
    midpoint, normal : ndarray (M, 2)
    radius : ndarray (M,)
        R_b, mm (a reduced copy is returned).
    media_radius : float
        R, mm.
    depth : float
        Overlap up to which a contact must stay single, mm.

    Returns
    -------
    ndarray (M,)
    """
    R = float(media_radius)
    rb = np.array(radius, float)
    x = midpoint + (R - depth) * normal
    for _ in range(max_rounds):
        changed = False
        centres = midpoint - rb[:, None] * normal
        for j0 in range(0, len(x), chunk):
            xj = x[j0:j0 + chunk]
            d = np.linalg.norm(xj[:, None, :] - centres[None, :, :], axis=2)
            depth_k = R + rb[None, :] - d
            rows = np.arange(len(xj))
            depth_k[rows, j0 + rows] = 0.0
            same_face = normal[j0:j0 + chunk] @ normal.T > SAME_FACE_COSINE
            behind = np.einsum("jkc,kc->jk", xj[:, None, :] - midpoint[None, :, :], normal) < 0
            # a ball that cannot be there (wedged into a fillet or corner narrower than itself
            # overlaps a sphere it faces deeply) is no test of the spheres: skip it
            feasible = ~np.any((depth_k > INFEASIBLE_DEPTH * R) & ~behind, axis=1)
            over = (depth_k > 1e-12) & (same_face | behind) & feasible[:, None]
            jj, kk = np.nonzero(over)
            if not len(kk):
                continue
            A = xj[jj] - midpoint[kk]
            den = 2.0 * (R - np.einsum("ij,ij->i", A, normal[kk]))
            allowed = np.where(den > 0, (np.einsum("ij,ij->i", A, A) - R * R)
                               / np.where(den > 0, den, 1.0), rb[kk])
            new = np.full(len(rb), np.inf)
            np.minimum.at(new, kk, np.maximum(allowed * (1 - 1e-9), MIN_RADIUS * R))
            shrink = new < rb
            if shrink.any():
                rb[shrink] = new[shrink]
                centres = midpoint - rb[:, None] * normal
                changed = True
        if not changed:
            return rb
    return rb


def segment_body(body, media_radius, segment_length=None, *, body_id=0, first_segment=0,
                 kind="linear", smoothing=0.0, bump_fraction=DEFAULT_BUMP_FRACTION, refine=True,
                 tolerance=0.25):
    """Cut a body's contours into segments and size their pseudo-particles.

    Parameters
    ----------
    body : Body
    media_radius : float
        Smallest media radius R, mm.
    segment_length : float, optional
        Target segment length s, mm; default one media diameter 2 R. At least R.
    body_id, first_segment : int
        Body id, and the global id of the body's first segment.
    kind, smoothing : see :class:`~vibro_openmm.geometry.splines.Curve`.
    bump_fraction : float
        Target bump height as a fraction of R, in (0, 0.01]; default 0.005.
    refine : bool
        Shorten segments where a cap or the curvature limits R_b (keeps the bump near f R
        everywhere); otherwise keep s and accept the larger bump stored in ``bump``.
    tolerance : float
        See :func:`~vibro_openmm.geometry.splines.cut`.

    Returns
    -------
    Segments
    """
    R = float(media_radius)
    if not R > 0:
        raise UserError(f"media radius = {media_radius!r} mm; give a positive radius")
    s = 2.0 * R if segment_length is None else float(segment_length)
    if not s >= R:
        raise UserError(f"segment_length = {s:.4g} mm is below the limit of {R:.4g} mm (the "
                        "smallest media radius): boundary spheres would be too small for a flat "
                        f"wall; use segment_length >= {R:.4g} mm (default one diameter, {2 * R:.4g})")
    if not 0.0 < bump_fraction <= 0.01:
        raise UserError(f"bump_fraction = {bump_fraction!r}; use a value in (0, 0.01] (the bump "
                        "height must stay below 1 % of the media radius)")
    curves = [Curve(c, kind, smoothing) for c in body.contours]
    probe = s / 8.0
    exclude = 0.25 * R
    clearance, far = INSCRIBED_CLEARANCE * R, 2.0 * R
    window = 0.5 * R
    rb_max = MAX_RADIUS_RATIO * R
    solid = np.vstack([cv.sample(probe)[1] for cv in curves])
    parts = []
    for k, cv in enumerate(curves):
        limit = None
        if refine:
            sk, pk = cv.sample(probe)
            cap = np.minimum(inscribed_radius(pk, cv.normal(sk), solid, exclude, clearance, far),
                             rb_max)
            lim = length_limit(R, curvature(cv, sk, window), LIMIT_MARGIN * cap, bump_fraction)
            if cv.closed:
                sk, lim = np.append(sk, cv.length), np.append(lim, lim[0])
            limit = (sk, lim)
        c = cut(cv, s, limit, tolerance)
        cap = np.minimum(inscribed_radius(c.midpoint, c.normal, solid, exclude, clearance, far),
                         rb_max)
        kappa = curvature(cv, c.middle, window)
        rb = sphere_radius(c.length, R, kappa, cap, bump_fraction)
        parts.append((k, c, rb, kappa))
    contour = np.concatenate([np.full(len(c.length), k) for k, c, _, _ in parts])
    length = np.concatenate([c.length for _, c, _, _ in parts])
    midpoint = np.vstack([c.midpoint for _, c, _, _ in parts])
    normal = np.vstack([c.normal for _, c, _, _ in parts])
    kappa = np.concatenate([kap for _, _, _, kap in parts])
    radius = separate(midpoint, normal, np.concatenate([rb for _, _, rb, _ in parts]), R,
                      SINGLE_CONTACT_FACTOR * bump_fraction * R)
    m = len(length)
    return Segments(
        body=int(body_id), contour=contour, segment=first_segment + np.arange(m),
        arc_position=np.concatenate([c.middle for _, c, _, _ in parts]), length=length,
        midpoint=midpoint, normal=normal, radius=radius,
        bump=bump_height(length, R, radius, kappa), media_radius=R,
        closed=tuple(bool(cv.closed) for cv in curves))


def segment_bodies(bodies, media_radius, segment_length=None, **options):
    """Segments of several bodies, with body ids 0, 1, ... and consecutive global segment ids.

    Parameters
    ----------
    bodies : sequence of Body
    media_radius, segment_length, options
        See :func:`segment_body`.

    Returns
    -------
    list of Segments
    """
    out, first = [], 0
    for k, body in enumerate(bodies):
        seg = segment_body(body, media_radius, segment_length, body_id=k, first_segment=first,
                           **options)
        out.append(seg)
        first += seg.count
    return out
