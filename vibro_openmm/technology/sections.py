"""Per-segment parameters of several sections interpolated onto the part's 3-D surface.

Each section is a plane of the part's 3-D frame (origin, two in-plane axes u, v; the plane a run
records, :func:`section_plane`) holding the part's contours as segment midpoints ordered by arc
length s. The 2-D scene places the part (``position_mm``, ``angle_deg``); :func:`part_contours`
undoes that placement, so that a midpoint (x, y) of the results file goes to the part-frame point
origin + u axis_x + v axis_y. A part has several contours (the outer one and each hole, their own s
starting again from 0): :func:`part_contours` splits them (the results file's ``contour`` column,
else where s drops), :func:`match_contours` pairs them across consecutive sections (the assignment
of least total distance between their centroids). Matched contours are sampled at common
normalised arc lengths u = s / L (L the contour length) by linear interpolation (periodic for
closed contours, whose starting points are aligned by the circular shift of least mean squared
distance to the previous section's samples: an STL cut starts its loops anywhere) and joined
between consecutive planes by linear interpolation in the plane index (:func:`interpolate_surface`):
a ruled surface whose values are linear between the planes. For a smooth field the error is
bounded by h_u^2 / 8 max|f_uu| + h_z^2 / 8 max|f_zz| (h_u the segment spacing, h_z the plane
spacing). :func:`surface_maps` does all of it for a list of results files. Units: mm.
"""

import math
import tomllib
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import UserError
from ..scene import SECTION_PLANE_KEYS


@dataclass
class SectionSurface:
    """The part's contour in one section plane and one parameter on it.

    Attributes
    ----------
    origin, axis_x, axis_y : ndarray (3,)
        The plane: a point and two orthonormal in-plane axes, part frame, mm.
    xy : ndarray (M, 2)
        Segment midpoints in the plane's coordinates, mm.
    s : ndarray (M,)
        Arc-length positions of the midpoints, mm, increasing.
    length : float
        Contour length L, mm.
    values : ndarray (M,)
        The parameter at each segment.
    closed : bool
        Whether the contour is closed.
    shift : float
        Start of a closed contour moved by this fraction of its length: :meth:`sample` at u
        gives the point at u + shift of the contour as given.
    """

    origin: np.ndarray
    axis_x: np.ndarray
    axis_y: np.ndarray
    xy: np.ndarray
    s: np.ndarray
    length: float
    values: np.ndarray
    closed: bool = True
    shift: float = 0.0

    def sample(self, u):
        """3-D points (len(u), 3) and values (len(u),) at normalised arc lengths u in [0, 1]."""
        su = np.asarray(self.s, dtype=float) / self.length
        if self.closed:
            su = np.mod(su - self.shift, 1.0)
        order = np.argsort(su)
        su, xy, val = su[order], np.asarray(self.xy, float)[order], np.asarray(self.values)[order]
        if self.closed:   # wrap one point each side so that interpolation is periodic
            su = np.concatenate([[su[-1] - 1.0], su, [su[0] + 1.0]])
            xy = np.concatenate([xy[-1:], xy, xy[:1]])
            val = np.concatenate([val[-1:], val, val[:1]])
        u = np.asarray(u, dtype=float)
        x = np.interp(u, su, xy[:, 0])
        y = np.interp(u, su, xy[:, 1])
        v = np.interp(u, su, val)
        plane = {"origin": self.origin, "axis_x": self.axis_x, "axis_y": self.axis_y}
        return to_plane(plane, np.column_stack([x, y])), v


def interpolate_surface(sections, n_u=200, n_between=8):
    """Interpolate a parameter over the surface between consecutive section planes.

    Parameters
    ----------
    sections : list of SectionSurface
        At least two, in order across the part.
    n_u : int
        Samples along the contour.
    n_between : int
        Sub-intervals between two consecutive planes (n_between - 1 interpolated rows each).

    Returns
    -------
    points : ndarray (K, n_u, 3)
        Surface points, mm; K = (len(sections) - 1) * n_between + 1 rows, row k * n_between
        on section k.
    values : ndarray (K, n_u)
        Row k * n_between is section k's values along its contour, whatever the neighbouring
        sections hold (a NaN there reaches only the rows between the planes).
    """
    if len(sections) < 2:
        raise UserError(f"3-D map: {len(sections)} section(s) given; it needs results of at least "
                        "two section planes")
    u = np.linspace(0.0, 1.0, n_u, endpoint=not sections[0].closed)
    samples = [sec.sample(u) for sec in sections]
    tau = np.arange(n_between) / n_between
    pts, vals = [], []
    for (p0, v0), (p1, v1) in zip(samples[:-1], samples[1:]):
        pts.append((1 - tau)[:, None, None] * p0[None] + tau[:, None, None] * p1[None])
        with np.errstate(invalid="ignore"):            # 0 * inf (time_to_coverage) is NaN
            rows = (1 - tau)[:, None] * v0[None] + tau[:, None] * v1[None]
        rows[0] = v0            # the section's own row: no NaN of the next section (0 * NaN)
        vals.append(rows)
    pts.append(samples[-1][0][None])
    vals.append(samples[-1][1][None])
    return np.concatenate(pts), np.concatenate(vals)


def default_plane():
    """The plane of a section without one of its own (no STL cut, no ``section_*`` body keys):
    z = 0 of the part frame, axes x and y."""
    return {"origin": np.zeros(3), "axis_x": np.array([1.0, 0.0, 0.0]),
            "axis_y": np.array([0.0, 1.0, 0.0])}


def _scene_data(scene):
    if isinstance(scene, str):
        return tomllib.loads(scene)
    return getattr(scene, "data", scene)


def part_body(scene):
    """Index of the scene's part body: the first with role "part", else the first body whose
    shape is an STL section or that has ``section_*`` keys, else None.

    Parameters
    ----------
    scene : Scene, dict or str
        A :class:`~vibro_openmm.scene.Scene`, its data (a parsed scene document) or TOML text.
    """
    bodies = _scene_data(scene).get("bodies", [])
    parts = [k for k, b in enumerate(bodies) if b.get("role") == "part"]
    planar = [k for k, b in enumerate(bodies) if (b.get("shape") or {}).get("type") == "stl"
              or any(b.get(key) is not None for key in SECTION_PLANE_KEYS)]
    return (parts or planar or [None])[0]


def section_plane(scene, body=None):
    """The section plane of a scene in the part's 3-D frame.

    A part whose shape is an STL section (``type = "stl"``) lies in its cutting plane: the origin
    is the shape's ``origin_mm`` (mm, after ``scale``) and the axes are those of the cut,
    :func:`~vibro_openmm.geometry.stl.plane_axes` of its ``normal`` and ``u_axis``; the contour's
    (u, v) are the coordinates along them. Any other shape (built-in, points) lies in the plane its
    body's ``section_origin_mm``, ``section_normal`` and ``section_u_axis`` give (defaults
    [0, 0, 0], [0, 0, 1] and plane_axes' choice), the body frame's (x, y) along its axes; without
    any of the three, :func:`default_plane`.

    Parameters
    ----------
    scene : Scene, dict or str
        A scene, its data or its TOML text.
    body : int, optional
        The part's body index (default :func:`part_body`).

    Returns
    -------
    dict
        origin (3,) mm, axis_x (3,), axis_y (3,) (orthonormal, axis_x x axis_y = the normal).
    """
    from ..geometry.stl import plane_axes
    bodies = _scene_data(scene).get("bodies", [])
    body = part_body(scene) if body is None else body
    b = bodies[body] if body is not None else {}
    shape = b.get("shape") or {}
    if shape.get("type") == "stl":
        u, v = plane_axes(shape["normal"], shape.get("u_axis"))
        return {"origin": np.asarray(shape["origin_mm"], float), "axis_x": u, "axis_y": v}
    if all(b.get(key) is None for key in SECTION_PLANE_KEYS):
        return default_plane()
    normal = b.get("section_normal")
    u, v = plane_axes([0.0, 0.0, 1.0] if normal is None else normal, b.get("section_u_axis"))
    origin = b.get("section_origin_mm")
    return {"origin": np.asarray([0.0, 0.0, 0.0] if origin is None else origin, float),
            "axis_x": u, "axis_y": v}


def body_placement(scene, body):
    """Where the 2-D scene puts a body: its ``position_mm`` (2,) mm and ``angle_deg`` in rad.

    A body-frame point p is at R(angle) p + position in the scene (Contour.transformed).
    """
    b = _scene_data(scene)["bodies"][body]
    return (np.asarray(b.get("position_mm", [0.0, 0.0]), float),
            math.radians(float(b.get("angle_deg", 0.0))))


@dataclass
class PartContour:
    """One contour of a body in a results file, in the body's own frame (its section plane).

    Attributes
    ----------
    rows : ndarray of int (M,)
        Rows of the results' segment table, in order along the contour.
    xy : ndarray (M, 2)
        Segment midpoints with the scene's placement undone: plane coordinates (u, v), mm.
    s : ndarray (M,)
        Arc-length positions of the midpoints along the contour, mm.
    length : float
        Contour length L (sum of its segment lengths), mm.
    closed : bool
    """

    rows: np.ndarray
    xy: np.ndarray
    s: np.ndarray
    length: float
    closed: bool


def _looks_closed(xy, seg_length):
    """A contour of a file without a ``closed`` column is closed where its last midpoint lies
    within twice the arc (l_first + l_last) / 2 of its first one."""
    gap = float(np.linalg.norm(xy[-1] - xy[0]))
    return len(xy) > 2 and gap <= seg_length[0] + seg_length[-1]


def part_contours(res, body):
    """The contours of one body of a results file, in its section plane's coordinates.

    Contours are told apart by the segment table's ``contour`` column, or, in files without it,
    by the drop of s where the next contour starts; closed ones by the ``closed`` column, else by
    the gap between their first and last midpoints (at most l_first + l_last). The scene's
    placement of the body (``position_mm``, ``angle_deg`` of ``res.scene_toml``) is undone.

    Parameters
    ----------
    res : Results
        Needs ``segments`` (segment, body, x, y, s, length) and ``scene_toml``.
    body : int

    Returns
    -------
    list of PartContour
        In the order of the body's contours.

    Raises
    ------
    UserError
        When the results have no segment of ``body``.
    """
    seg = res.segments
    rows = np.flatnonzero(np.asarray(seg["body"]) == body)
    if rows.size == 0:
        raise UserError(f"results: no segment belongs to body {body}; give the index of a body "
                        f"of the scene (bodies in the file: {sorted(set(seg['body'].tolist()))})")
    rows = rows[np.argsort(seg["segment"][rows], kind="stable")]
    if "contour" in seg:
        ids = np.asarray(seg["contour"])[rows]
        groups = [rows[ids == c] for c in dict.fromkeys(ids.tolist())]
    else:
        groups = np.split(rows, np.flatnonzero(np.diff(seg["s"][rows]) < 0) + 1)
    pos, angle = body_placement(res.scene_toml, body)
    c, s = math.cos(-angle), math.sin(-angle)
    rot = np.array([[c, -s], [s, c]])
    out = []
    for g in groups:
        xy = (np.column_stack([seg["x"][g], seg["y"][g]]) - pos) @ rot.T
        length = np.asarray(seg["length"], float)[g]
        closed = bool(seg["closed"][g[0]]) if "closed" in seg else _looks_closed(xy, length)
        out.append(PartContour(g, xy, np.asarray(seg["s"], float)[g], float(length.sum()),
                               closed))
    return out


def to_plane(plane, xy):
    """Part-frame points (M, 3) of plane coordinates xy (M, 2): origin + u axis_x + v axis_y."""
    xy = np.asarray(xy, float)
    origin, ax, ay = (np.asarray(plane[k], float) for k in ("origin", "axis_x", "axis_y"))
    return origin[None] + xy[:, :1] * ax + xy[:, 1:2] * ay


def match_contours(sections, planes):
    """Order each section's contours as the first section's: contour k of every section is one
    surface of the part.

    Consecutive sections are paired by the assignment of least total distance between the
    contours' 3-D centroids (scipy's linear_sum_assignment), each section against the previous
    one as ordered.

    Parameters
    ----------
    sections : list of list of PartContour
        Per section, its contours (:func:`part_contours`).
    planes : list of dict
        Per section, its plane (origin, axis_x, axis_y).

    Returns
    -------
    list of list of PartContour
        Per section, its contours in the first section's order.

    Raises
    ------
    UserError
        When the sections have different numbers of contours, or matched contours are closed in
        one section and open in another.
    """
    counts = [len(c) for c in sections]
    if len(set(counts)) != 1:
        raise UserError(f"the sections cut the part into different numbers of contours "
                        f"({', '.join(map(str, counts))}); a 3-D map needs the same contours "
                        "(the outer one and each hole) in every section")
    out = [list(sections[0])]
    prev = np.array([to_plane(planes[0], c.xy).mean(axis=0) for c in out[0]])
    for k in range(1, len(sections)):
        centres = np.array([to_plane(planes[k], c.xy).mean(axis=0) for c in sections[k]])
        cost = np.linalg.norm(prev[:, None] - centres[None], axis=-1)
        _, order = linear_sum_assignment(cost)
        out.append([sections[k][j] for j in order])
        prev = centres[order]
        for j, (a, b) in enumerate(zip(out[k - 1], out[k])):
            if a.closed != b.closed:
                raise UserError(f"contour {j} of the part is {'closed' if a.closed else 'open'} "
                                f"in section {k - 1} and {'closed' if b.closed else 'open'} in "
                                f"section {k}; a 3-D map needs matching contours")
    return out


def _normal(plane):
    return np.cross(np.asarray(plane["axis_x"], float), np.asarray(plane["axis_y"], float))


def _check_planes(planes):
    for k in range(1, len(planes)):
        a, b = planes[k - 1], planes[k]
        if np.dot(_normal(a), _normal(b)) <= 0:
            raise UserError(f"section planes {k - 1} and {k} face opposite ways (normals "
                            f"{np.round(_normal(a), 4).tolist()} and "
                            f"{np.round(_normal(b), 4).tolist()}); give the sections of one part "
                            "normals of one sense")
        same = all(np.allclose(np.asarray(a[key], float), np.asarray(b[key], float), atol=1e-9)
                   for key in ("origin", "axis_x", "axis_y"))
        if same:
            raise UserError(f"sections {k - 1} and {k} lie in the same plane (origin "
                            f"{np.round(np.asarray(a['origin'], float), 4).tolist()} mm): a "
                            "scene whose part is not an STL section records the default plane "
                            "z = 0; give each scene's part body its plane (section_origin_mm, "
                            "e.g. [0, 0, 100], docs/scene.md; a study sets it from its "
                            "sections' origin_mm)")


def _aligned_shift(prev, cur, n):
    """The shift of closed ``cur`` that puts its samples nearest ``prev``'s (least mean squared
    distance over circular shifts of n samples, refined by a parabola through the minimum)."""
    u = np.arange(n) / n
    p, _ = prev.sample(u)
    q, _ = cur.sample(u)
    corr = sum(np.fft.ifft(np.conj(np.fft.fft(p[:, d])) * np.fft.fft(q[:, d])).real
               for d in range(3))
    j = int(np.argmax(corr))
    lo, mid, hi = corr[j - 1], corr[j], corr[(j + 1) % n]
    curv = lo - 2.0 * mid + hi
    frac = 0.5 * (lo - hi) / curv if curv < 0 else 0.0
    return (j + frac) / n


#: Samples along a closed contour for the alignment of its start across sections.
ALIGN_SAMPLES = 512


def surface_maps(results, body, columns, n_u=200, n_between=8):
    """Per-segment columns of several sections on the part's 3-D surface, every contour.

    Parameters
    ----------
    results : list of Results
        The sections of one part, in order across it (each needs ``segments``, ``scene_toml``
        and ``section``, the plane :func:`section_plane` of its scene).
    body : int
        The part's body index.
    columns : list of str
        Segment columns to map (stored units).
    n_u : int
        Samples along each contour.
    n_between : int
        Rows between two consecutive planes.

    Returns
    -------
    list of dict
        Per part contour (in the first section's contour order): ``points`` (K, n_u, 3) mm,
        each column (K, n_u) and ``closed`` (bool); K = (len(results) - 1) n_between + 1, row
        k n_between in section k.

    Raises
    ------
    UserError
        Fewer than two sections, contours that do not match (:func:`match_contours`), planes
        facing opposite ways, or two consecutive sections in one plane.
    """
    if len(results) < 2:
        raise UserError(f"3-D map: {len(results)} section(s) given; it needs results of at "
                        "least two section planes")
    planes = [r.section for r in results]
    _check_planes(planes)
    matched = match_contours([part_contours(r, body) for r in results], planes)
    maps = []
    for k in range(len(matched[0])):
        chain = [contours[k] for contours in matched]
        geo = [SectionSurface(p["origin"], p["axis_x"], p["axis_y"], c.xy, c.s, c.length,
                              np.zeros(len(c.s)), c.closed) for p, c in zip(planes, chain)]
        if chain[0].closed:
            for a, b in zip(geo[:-1], geo[1:]):
                b.shift = _aligned_shift(a, b, ALIGN_SAMPLES)
        out = {"closed": chain[0].closed}
        out["points"], _ = interpolate_surface(geo, n_u, n_between)
        for col in columns:
            sections = [SectionSurface(g.origin, g.axis_x, g.axis_y, g.xy, g.s, g.length,
                                       np.asarray(r.segments[col], float)[c.rows], g.closed,
                                       g.shift) for g, r, c in zip(geo, results, chain)]
            out[col] = interpolate_surface(sections, n_u, n_between)[1]
        maps.append(out)
    return maps
