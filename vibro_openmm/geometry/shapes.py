"""Built-in parametric shapes: the wing-rib butt profile section and vibratory-machine containers.

Every function returns a list of :class:`~vibro_openmm.geometry.contours.Contour` with the free
side set (part: outside; container: inside). Arcs are polylines whose chords deviate from the arc
by at most ``tolerance`` (mm). Each section is centred near the origin (float32 positions resolve
best there, docs/design.md section 6). The defaults make the built-in default scene: the rib in the
U trough (docs/geometry.md, "Default scene").

Units: mm.
"""

import numpy as np

from ..errors import UserError
from .contours import Contour

#: Default largest chord-to-arc deviation of arc polylines, mm.
ARC_TOLERANCE = 1e-3
#: Most points of one arc polyline (a radius or tolerance that would need more is refused).
MAX_ARC_POINTS = 1_000_000


def _arc_steps(radius, sweep, tolerance):
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise UserError(f"tolerance = {tolerance!r} mm; give a positive chord tolerance in mm "
                        f"(default {ARC_TOLERANCE:g})")
    dtheta = 2.0 * np.arccos(max(1.0 - tolerance / radius, -1.0))
    steps = abs(sweep) / dtheta if dtheta > 0 else np.inf
    if not steps <= MAX_ARC_POINTS:
        raise UserError(f"an arc of radius {radius:.4g} mm at tolerance {tolerance:.4g} mm would "
                        f"need more than {MAX_ARC_POINTS:,} points; raise tolerance_mm or use "
                        "sizes in mm (not um)")
    return max(int(np.ceil(steps)), 2)


def arc(centre, radius, start, sweep, tolerance=ARC_TOLERANCE):
    """Points of a circular arc from angle ``start`` through ``sweep`` (rad; > 0 counter-clockwise).

    Returns
    -------
    ndarray (n + 1, 2)
        Both ends included, mm.
    """
    n = _arc_steps(radius, sweep, tolerance)
    a = start + sweep * np.arange(n + 1) / n
    return np.asarray(centre) + radius * np.column_stack([np.cos(a), np.sin(a)])


def rounded_polyline(vertices, radii, closed, tolerance=ARC_TOLERANCE, names=None):
    """A polyline with the corner at vertex k replaced by a tangent arc of radius ``radii[k]``.

    Parameters
    ----------
    vertices : array_like (K, 2)
        Corner points, mm.
    radii : array_like (K,)
        Fillet radius at each vertex, mm (0: sharp; the end points of an open polyline are kept).
    closed : bool
    names : sequence of str, optional
        Parameter name of each radius, for messages.

    Raises
    ------
    UserError
        When the fillets of two neighbouring corners do not fit on their common edge.
    """
    v = np.asarray(vertices, float)
    r = np.asarray(radii, float)
    k_all = len(v)
    prev = np.roll(v, 1, axis=0)
    nxt = np.roll(v, -1, axis=0)
    u_in = (v - prev) / np.linalg.norm(v - prev, axis=1)[:, None]
    u_out = (nxt - v) / np.linalg.norm(nxt - v, axis=1)[:, None]
    cross = u_in[:, 0] * u_out[:, 1] - u_in[:, 1] * u_out[:, 0]
    turn = np.arctan2(cross, np.einsum("ij,ij->i", u_in, u_out))
    if not closed:
        r = r.copy()
        r[0] = r[-1] = 0.0
    tan_len = r * np.tan(0.5 * np.abs(turn))
    n_edges = k_all if closed else k_all - 1
    for e in range(n_edges):
        a, b = e, (e + 1) % k_all
        edge = np.linalg.norm(v[b] - v[a])
        if tan_len[a] + tan_len[b] > edge * (1 + 1e-12):
            who = (f"{names[a]} and {names[b]}" if names is not None else f"corners {a} and {b}")
            raise UserError(f"fillets {who} (radii {r[a]:.4g} and {r[b]:.4g} mm) do not fit on "
                            f"an edge {edge:.4g} mm long; reduce the radii or enlarge the shape")
    out = []
    for k in range(k_all):
        if r[k] <= 0.0 or abs(turn[k]) < 1e-12:
            out.append(v[k:k + 1])
            continue
        t1 = v[k] - tan_len[k] * u_in[k]
        left = np.array([-u_in[k, 1], u_in[k, 0]])
        centre = t1 + r[k] * np.sign(turn[k]) * left
        start = np.arctan2(*(t1 - centre)[::-1])
        out.append(arc(centre, r[k], start, turn[k], tolerance))
    return np.vstack(out)


def _positive(**values):
    for name, value in values.items():
        if not (np.isfinite(value) and value > 0):
            raise UserError(f"{name} = {value!r} mm; give a positive length in mm")


def rib_profile(flange_width=200.0, flange_thickness=30.0, cap_width=160.0, cap_thickness=26.0,
                web_height=150.0, web_thickness=76.0, fillet_radius=10.0, edge_radius=3.0,
                hole_count=2, hole_diameter=36.0, tolerance=ARC_TOLERANCE):
    """Section of a machined wing-rib butt profile: flange, web, cap, fillets, lightening holes.

    An I-type section (after the paper's figure 6): a bottom flange ``flange_width`` x
    ``flange_thickness``, a web ``web_thickness`` wide and ``web_height`` high, a top cap
    ``cap_width`` x ``cap_thickness``; fillets of ``fillet_radius`` where the web meets flange
    and cap (4 concave corners), edges rounded to ``edge_radius`` (8 convex corners);
    ``hole_count`` lightening holes of ``hole_diameter`` through the web, evenly spaced along its
    height (axes normal to the section plane). The web's centre is at the origin.

    Parameters
    ----------
    flange_width, flange_thickness, cap_width, cap_thickness, web_height, web_thickness : float
        mm.
    fillet_radius, edge_radius : float
        mm (0: sharp corner).
    hole_count : int
        Number of lightening holes (0: none).
    hole_diameter : float
        mm.
    tolerance : float
        Largest chord deviation of the arc polylines, mm.

    Returns
    -------
    list of Contour
        The outer contour (free outside), then the holes (free inside).

    Notes
    -----
    Solid area = W_f t_f + W_c t_c + t_w h_w + (4 - pi) r_f^2 - 2 (4 - pi) r_e^2 - n pi d^2 / 4;
    perimeter = 2 (W_f + W_c + t_f + t_c + h_w - t_w) - (4 - pi) (2 r_f + 4 r_e) + n pi d.
    """
    _positive(flange_width=flange_width, flange_thickness=flange_thickness, cap_width=cap_width,
              cap_thickness=cap_thickness, web_height=web_height, web_thickness=web_thickness)
    for name, value in (("fillet_radius", fillet_radius), ("edge_radius", edge_radius)):
        if not value >= 0:
            raise UserError(f"{name} = {value!r} mm; give a radius >= 0 mm")
    if web_thickness >= min(flange_width, cap_width):
        raise UserError(f"web_thickness = {web_thickness} mm is not below flange_width = "
                        f"{flange_width} and cap_width = {cap_width} mm; make the web thinner")
    hw, tw = 0.5 * web_height, 0.5 * web_thickness
    y0, y3 = -hw - flange_thickness, hw + cap_thickness
    fw, cw = 0.5 * flange_width, 0.5 * cap_width
    vertices = [(-fw, y0), (fw, y0), (fw, -hw), (tw, -hw), (tw, hw), (cw, hw), (cw, y3), (-cw, y3),
                (-cw, hw), (-tw, hw), (-tw, -hw), (-fw, -hw)]
    kinds = "eeeffeeeeffe"
    radii = [edge_radius if k == "e" else fillet_radius for k in kinds]
    names = ["edge_radius" if k == "e" else "fillet_radius" for k in kinds]
    outer = Contour(rounded_polyline(vertices, radii, True, tolerance, names), True, "outside",
                    "rib outer")
    contours = [outer]
    if hole_count:
        if int(hole_count) != hole_count or hole_count < 0:
            raise UserError(f"hole_count = {hole_count!r}; give a whole number >= 0")
        pitch = web_height / hole_count
        if not 0 < hole_diameter < min(web_thickness, pitch):
            raise UserError(f"hole_diameter = {hole_diameter!r} mm does not fit the web "
                            f"({web_thickness} mm thick, {pitch:.4g} mm per hole); use a diameter "
                            f"below {min(web_thickness, pitch):.4g} mm or fewer holes")
        for k in range(int(hole_count)):
            y = -hw + (k + 0.5) * pitch
            pts = arc((0.0, y), 0.5 * hole_diameter, 0.0, 2.0 * np.pi, tolerance)[:-1]
            contours.append(Contour(pts, True, "inside", f"rib hole {k}"))
    return contours


def u_trough(width=300.0, wall_height=400.0, tolerance=ARC_TOLERANCE):
    """Section of a U-shaped trough (a tub vibrator): a half-circle bottom and straight walls.

    The bottom is a half circle of diameter ``width`` centred at the origin; vertical walls rise
    from y = 0 to y = ``wall_height``; the top is open.

    Parameters
    ----------
    width : float
        Inner width, mm.
    wall_height : float
        Height of the straight walls above the centre of the bottom circle, mm (>= 0).

    Returns
    -------
    list of Contour
        One open contour, free inside. Length pi w / 2 + 2 h_w; area closed by the rim
        pi w^2 / 8 + w h_w.
    """
    _positive(width=width)
    if not wall_height >= 0:
        raise UserError(f"wall_height = {wall_height!r} mm; give a height >= 0 mm")
    r = 0.5 * width
    bottom = arc((0.0, 0.0), r, np.pi, np.pi, tolerance)
    pts = [bottom]
    if wall_height > 0:
        pts = [[(-r, wall_height)], bottom, [(r, wall_height)]]
    return [Contour(np.vstack(pts), False, "left", "trough")]


def rect_box(width=300.0, height=300.0, corner_radius=0.0, open_top=True,
             tolerance=ARC_TOLERANCE):
    """Section of a rectangular box container centred at the origin.

    Parameters
    ----------
    width, height : float
        Inner sizes, mm.
    corner_radius : float
        Inner fillet radius of the (bottom, or all when closed) corners, mm.
    open_top : bool
        True: an open contour (rim at y = height/2); False: a closed box.

    Returns
    -------
    list of Contour
        Free inside. Open: length w + 2 h - (4 - pi) r, area w h - (2 - pi/2) r^2; closed: length
        2 (w + h) - 2 (4 - pi) r, area w h - (4 - pi) r^2.
    """
    _positive(width=width, height=height)
    if not corner_radius >= 0:
        raise UserError(f"corner_radius = {corner_radius!r} mm; give a radius >= 0 mm")
    w, h = 0.5 * width, 0.5 * height
    if open_top:
        v = [(-w, h), (-w, -h), (w, -h), (w, h)]
        pts = rounded_polyline(v, [0, corner_radius, corner_radius, 0], False, tolerance,
                               ["rim", "corner_radius", "corner_radius", "rim"])
        return [Contour(pts, False, "left", "box")]
    v = [(-w, -h), (w, -h), (w, h), (-w, h)]
    pts = rounded_polyline(v, [corner_radius] * 4, True, tolerance, ["corner_radius"] * 4)
    return [Contour(pts, True, "inside", "box")]


def round_bowl(radius=160.0, opening_angle=0.0, tolerance=ARC_TOLERANCE):
    """Section of a round bowl or drum centred at the origin.

    Parameters
    ----------
    radius : float
        Inner radius, mm.
    opening_angle : float
        Angle of the opening at the top, rad, in [0, pi]; 0 gives a closed drum.

    Returns
    -------
    list of Contour
        Free inside. Length r (2 pi - a); area (closed by the chord) r^2 (theta - sin theta) / 2
        with theta = 2 pi - a.
    """
    _positive(radius=radius)
    if not 0.0 <= opening_angle <= np.pi:
        raise UserError(f"opening_angle = {opening_angle!r} rad; use a value in [0, pi]")
    if opening_angle == 0.0:
        pts = arc((0.0, 0.0), radius, 0.0, 2.0 * np.pi, tolerance)[:-1]
        return [Contour(pts, True, "inside", "bowl")]
    pts = arc((0.0, 0.0), radius, 0.5 * np.pi + 0.5 * opening_angle, 2 * np.pi - opening_angle,
              tolerance)
    return [Contour(pts, False, "left", "bowl")]
