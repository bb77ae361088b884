"""Boundary pseudo-particles: contour segments as arcs of the contour (docs/model.md 2a).

Each segment j of a body's contour becomes one pseudo-particle: the arc of the contour's
osculating circle at the segment midpoint P_j, with the segment's unit normal n_j and its curvature
kappa_j (the turn of the tangent over the segment divided by its length; > 0 where the contour
bends toward the free side), bounded by the contour's normal lines at its two joints, which it
shares with its neighbours: a ball touches the arc that owns it
(:mod:`~vibro_openmm.geometry.arcs`), so a ball on a joint makes one contact, and a straight
contour is exactly flat whatever the segment length. Where the curvature changes (a fillet's ends)
segments are halved until their arc stays within ``ARC_DEVIATION`` R of the contour.

Sharp corners of a polyline (a turn of more than ``CORNER_ANGLE_DEG`` at one vertex) end the
segments on both sides. A convex corner gets one more pseudo-particle, a vertex arc: the arc of a
circle of radius ``VERTEX_RADIUS_FRACTION`` R tangent at the corner, spanning the corner's turn (in
effect the corner point). So does each end of an open contour (a quarter turn on its free side).
Vertex arcs report their contacts under the id of the segment before them; they have no length of
their own. Units: mm.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .arcs import VERTEX_RADIUS_FRACTION, arc_geometry
from .splines import Curve, cut, cut_at

#: A polyline vertex that turns the contour by more than this is a sharp corner, degrees.
CORNER_ANGLE_DEG = 20.0
#: Largest distance between a segment's arc and its stretch of contour, as a fraction of the
#: smallest media radius; segments where the curvature changes (a fillet's ends) are halved until
#: they meet it.
ARC_DEVIATION = 1e-3
#: Shortest segment the halving leaves, as a fraction of the smallest media radius.
MIN_SEGMENT_FRACTION = 1.0 / 64.0
#: Contour points per segment at which the deviation is measured.
DEVIATION_SAMPLES = 17


def local_line(point, normal, joint, tangent):
    """Joint lines in the frames of arcs: (t_J, h_J, c_J, s_J) of joint points and unit tangents
    (body frame, (K, 2) each) relative to arcs at ``point`` with ``normal`` ((K, 2)); (K, 4)."""
    tau = np.column_stack([-normal[:, 1], normal[:, 0]])
    d = joint - point
    return np.column_stack([np.einsum("ij,ij->i", d, tau), np.einsum("ij,ij->i", d, normal),
                            np.einsum("ij,ij->i", tangent, tau),
                            np.einsum("ij,ij->i", tangent, normal)])


@dataclass(frozen=True)
class Segments:
    """The segments of one body and its boundary pseudo-particles.

    The first M pseudo-particles are the segments' arcs, in segment order; the vertex arcs of the
    body's convex corners and open ends follow. Every pseudo-particle is bounded by the contour's
    normal lines at its two joints: a joint point and the contour's unit tangent there (body frame);
    neighbours share them.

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
    curvature : ndarray (M,)
        kappa_j, 1/mm (> 0 concave seen from the media).
    joint_start, joint_end : ndarray (M, 2)
        The segment's end points on the contour, mm.
    tangent_start, tangent_end : ndarray (M, 2)
        The contour's unit tangent at them (the mean of both sides', one side's at a sharp corner).
    vertex_point, vertex_normal : ndarray (V, 2)
        Corner points (mm) and the bisectors of their faces' normals.
    vertex_turn : ndarray (V,)
        Turn of the contour at the corner, rad (> 0; a quarter turn at an open end).
    vertex_tangent_start, vertex_tangent_end : ndarray (V, 2)
        The vertex arc's joint lines through the corner: the tangents of the face before and
        after it.
    vertex_owner : ndarray of int (V,)
        Row (0..M-1) of the segment a vertex reports its contacts under.
    media_radius : float
        The media radius R the vertex arcs were sized for, mm.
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
    curvature: np.ndarray
    joint_start: np.ndarray
    joint_end: np.ndarray
    tangent_start: np.ndarray
    tangent_end: np.ndarray
    vertex_point: np.ndarray
    vertex_normal: np.ndarray
    vertex_turn: np.ndarray
    vertex_tangent_start: np.ndarray
    vertex_tangent_end: np.ndarray
    vertex_owner: np.ndarray
    media_radius: float
    closed: tuple = ()

    @property
    def count(self):
        """Number of segments M."""
        return len(self.length)

    @property
    def pseudo_particles(self):
        """Arrays over the M + V pseudo-particles (segment arcs, then vertex arcs).

        Returns
        -------
        point, normal : ndarray (M + V, 2)
            P_j (mm) and n_j.
        curvature : ndarray (M + V,)
            kappa_j, 1/mm.
        start, end : ndarray (M + V, 4)
            The joint lines in each arc's frame (:mod:`~vibro_openmm.geometry.arcs`).
        segment : ndarray of int (M + V,)
            The global segment id each reports its contacts under.
        """
        rho = VERTEX_RADIUS_FRACTION * self.media_radius
        vp = np.reshape(self.vertex_point, (-1, 2))
        vn = np.reshape(self.vertex_normal, (-1, 2))
        point, normal = np.vstack([self.midpoint, vp]), np.vstack([self.normal, vn])
        start = local_line(point, normal, np.vstack([self.joint_start, vp]),
                           np.vstack([self.tangent_start,
                                      np.reshape(self.vertex_tangent_start, (-1, 2))]))
        end = local_line(point, normal, np.vstack([self.joint_end, vp]),
                         np.vstack([self.tangent_end, np.reshape(self.vertex_tangent_end, (-1, 2))]))
        return (point, normal, np.concatenate([self.curvature, np.full(len(vp), -1.0 / rho)]),
                start, end,
                np.concatenate([self.segment, self.segment[np.asarray(self.vertex_owner, int)]]))


def corners(curve, min_angle):
    """Arc lengths (mm) and signed turns (rad; > 0 toward the free side) of a polyline's sharp
    vertices, those turning by more than ``min_angle`` (rad); none for a spline."""
    if curve.kind != "linear":
        return np.zeros(0), np.zeros(0)
    s = curve.vertex_arc_lengths()
    if not curve.closed:
        s = s[1:-1]
    eps = 1e-9 * curve.length
    t1, t2 = curve.tangent(s - eps), curve.tangent(s + eps)
    turn = np.arctan2(t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0], np.einsum("ij,ij->i", t1, t2))
    keep = np.abs(turn) > min_angle
    return s[keep], turn[keep]


def joint_tangents(curve, s, inward, corner_s=()):
    """Unit tangents of a curve at segment ends ``s`` (arc lengths, mm), (K, 2): the mean of the
    two sides' at a polyline vertex, the segment's own side's (``inward`` = +1 at a start, -1 at
    an end) at a sharp corner (``corner_s``, arc lengths) and at an open curve's ends."""
    s = np.asarray(s, float)
    eps = 1e-9 * curve.length
    t = curve.tangent(s + inward * eps)
    mean = t + curve.tangent(s - inward * eps)
    mean /= np.maximum(np.linalg.norm(mean, axis=1), 1e-300)[:, None]
    corner_s = np.asarray(corner_s, float)
    if not len(corner_s):
        return mean
    d = np.abs(s[:, None] - corner_s[None, :])
    if curve.closed:
        d = np.mod(d, curve.length)
        d = np.minimum(d, curve.length - d)
    return np.where((d.min(axis=1) < 1e3 * eps)[:, None], t, mean)


def turn_over(curve, start, end, corner_s=()):
    """Turn of the tangent from ``start`` to ``end`` (arc lengths, mm), rad (> 0 concave).

    A polyline vertex at a segment's end counts half for each of the two segments it joins, except
    at a sharp corner, whose turn belongs to its vertex arc (:func:`joint_tangents`).
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    f = np.linspace(0.0, 1.0, 33)[1:-1]
    inner = curve.tangent((start[:, None] + (end - start)[:, None] * f[None, :]).ravel())
    t = np.concatenate([joint_tangents(curve, start, 1.0, corner_s)[:, None, :],
                        inner.reshape(len(start), len(f), 2),
                        joint_tangents(curve, end, -1.0, corner_s)[:, None, :]], axis=1)
    a, b = t[:, :-1], t[:, 1:]
    step = np.arctan2(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], np.einsum("ijk,ijk->ij", a, b))
    return step.sum(axis=1)


def arc_deviation(curve, start, end, corner_s=()):
    """Largest distance between each segment's arc and its stretch of contour, mm.

    The arc is the one of docs/model.md 2a: through the contour point at the middle, with the
    chord's normal and the curvature :func:`turn_over` / length; the distance is the absolute gap
    (:func:`~vibro_openmm.geometry.arcs.arc_geometry`) of contour points sampled along the stretch.
    """
    middle = 0.5 * (start + end)
    length = end - start
    point = curve.point(middle)
    chord = curve.point(end) - curve.point(start)
    chord /= np.linalg.norm(chord, axis=1)[:, None]
    normal = np.column_stack([-chord[:, 1], chord[:, 0]])
    kappa = turn_over(curve, start, end, corner_s) / length
    f = np.linspace(0.0, 1.0, DEVIATION_SAMPLES)
    samples = curve.point((start[:, None] + length[:, None] * f[None, :]).ravel())
    u = samples.reshape(len(start), len(f), 2) - point[:, None, :]
    gap, _, _, _ = arc_geometry(u[..., 0], u[..., 1], normal[:, None, 0], normal[:, None, 1],
                                kappa[:, None], np.zeros(4), np.zeros(4))  # the gap alone
    return np.abs(gap).max(axis=1)


def refine(curve, start, end, corner_s, tolerance, shortest):
    """Halve the segments whose arc departs from the contour by more than ``tolerance`` (mm),
    down to ``shortest`` (mm); returns the new (start, end) arc lengths, in order. ``corner_s``:
    see :func:`turn_over`."""
    for _ in range(32):
        bad = (arc_deviation(curve, start, end, corner_s) > tolerance) & \
            (end - start > 2.0 * shortest)
        if not bad.any():
            break
        mid = 0.5 * (start + end)
        start = np.sort(np.concatenate([start, mid[bad]]))
        end = np.sort(np.concatenate([end, mid[bad]]))
    return start, end


def _pieces(curve, corner_s):
    """(start, end) arc lengths of the stretches between sharp corners; end may exceed L on a
    closed curve (the stretch that wraps)."""
    L = curve.length
    if not len(corner_s):
        return [(0.0, L)]
    if curve.closed:
        edges = np.append(corner_s, corner_s[0] + L)
        return list(zip(edges[:-1], edges[1:]))
    edges = np.concatenate([[0.0], corner_s, [L]])
    return list(zip(edges[:-1], edges[1:]))


def segment_body(body, media_radius, segment_length=None, *, body_id=0, first_segment=0,
                 kind="linear", smoothing=0.0, tolerance=0.25):
    """Cut a body's contours into segments and build their pseudo-particles.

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
    tolerance : float
        See :func:`~vibro_openmm.geometry.splines.cut` (for a contour without sharp corners).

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
                        "smallest media radius): shorter segments add neighbour work and no "
                        f"accuracy; use segment_length >= {R:.4g} mm (default one diameter, "
                        f"{2 * R:.4g})")
    curves = [Curve(c, kind, smoothing) for c in body.contours]
    rows = {k: [] for k in ("contour", "start", "end", "middle", "length", "midpoint", "normal")}
    vertices = {k: [] for k in ("point", "normal", "turn", "owner", "tangent_start", "tangent_end")}
    first_row = 0
    corner_list = []
    for k, cv in enumerate(curves):
        corner_s, corner_turn = corners(cv, np.radians(CORNER_ANGLE_DEG))
        corner_list.append(corner_s)
        pieces = []
        for span in _pieces(cv, corner_s):
            piece = cut(cv, s, tolerance=tolerance, span=span, whole=not len(corner_s))
            start, end = refine(cv, piece.start, piece.end, corner_s, ARC_DEVIATION * R,
                                MIN_SEGMENT_FRACTION * R)
            pieces.append(cut_at(cv, start, end))
        for piece in pieces:
            for name in ("start", "end", "middle", "length", "midpoint", "normal"):
                rows[name].append(getattr(piece, name))
            rows["contour"].append(np.full(len(piece.length), k))
        # row of the last segment of each piece: the segment before the corner that ends it
        last = first_row + np.cumsum([len(p.length) for p in pieces]) - 1
        for c, (cs, turn) in enumerate(zip(corner_s, corner_turn)):
            if turn >= 0.0:
                continue  # a concave corner: the arcs of its two faces meet there
            eps = 1e-9 * cv.length
            bis = cv.normal([cs - eps])[0] + cv.normal([cs + eps])[0]
            vertices["point"].append(cv.point([cs])[0])
            vertices["normal"].append(bis / np.linalg.norm(bis))
            vertices["turn"].append(-turn)
            vertices["tangent_start"].append(cv.tangent([cs - eps])[0])
            vertices["tangent_end"].append(cv.tangent([cs + eps])[0])
            # closed: corner c ends piece c - 1 (corner 0 the piece that wraps); open: piece c
            vertices["owner"].append(int(last[c - 1] if cv.closed else last[c]))
        if not cv.closed:
            # the quarter on the free side beyond each end: from the normal to the tangent at the
            # start, from the tangent to the normal at the end
            for at, row, sign in ((0.0, first_row, -1.0), (cv.length, int(last[-1]), 1.0)):
                n, t = cv.normal([at])[0], cv.tangent([at])[0]
                bis = n + sign * t
                vertices["point"].append(cv.point([at])[0])
                vertices["normal"].append(bis / np.linalg.norm(bis))
                vertices["turn"].append(0.5 * np.pi)
                vertices["owner"].append(row)
                vertices["tangent_start"].append(n if sign < 0 else t)
                vertices["tangent_end"].append(t if sign < 0 else -n)
        first_row = int(last[-1]) + 1
    start, end = (np.concatenate(rows[n]) for n in ("start", "end"))
    contour = np.concatenate(rows["contour"])
    length = np.concatenate(rows["length"])
    curvature = np.empty(len(length))
    joints = {k: np.empty((len(length), 2)) for k in ("js", "je", "ts", "te")}
    for k, cv in enumerate(curves):
        mine = contour == k
        curvature[mine] = turn_over(cv, start[mine], end[mine], corner_list[k]) / length[mine]
        joints["js"][mine], joints["je"][mine] = cv.point(start[mine]), cv.point(end[mine])
        joints["ts"][mine] = joint_tangents(cv, start[mine], 1.0, corner_list[k])
        joints["te"][mine] = joint_tangents(cv, end[mine], -1.0, corner_list[k])
    # each contour's segments in the order of their arc position from s = 0 (a closed contour's
    # stretch through s = 0 is cut there)
    arc = np.mod(np.concatenate(rows["middle"]), np.array([curves[c].length for c in contour]))
    order = np.lexsort((arc, contour))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    m = len(length)
    return Segments(
        body=int(body_id), contour=contour[order], segment=first_segment + np.arange(m),
        arc_position=arc[order], length=length[order],
        midpoint=np.vstack(rows["midpoint"])[order], normal=np.vstack(rows["normal"])[order],
        curvature=curvature[order], joint_start=joints["js"][order], joint_end=joints["je"][order],
        tangent_start=joints["ts"][order], tangent_end=joints["te"][order],
        vertex_point=np.reshape(np.array(vertices["point"], float), (-1, 2)),
        vertex_normal=np.reshape(np.array(vertices["normal"], float), (-1, 2)),
        vertex_turn=np.array(vertices["turn"], float),
        vertex_tangent_start=np.reshape(np.array(vertices["tangent_start"], float), (-1, 2)),
        vertex_tangent_end=np.reshape(np.array(vertices["tangent_end"], float), (-1, 2)),
        vertex_owner=rank[np.array(vertices["owner"], int)],
        media_radius=R, closed=tuple(bool(cv.closed) for cv in curves))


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
