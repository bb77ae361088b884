"""Contours and bodies in a body frame: closed and open polylines whose free side is known.

Convention (used by every geometry module): a :class:`Contour` stores its points so that the free
space, where the media are, lies to the **left** of the direction of travel. The unit normal
n = z x t = (-t_y, t_x) of a contour then points into the free space. A closed contour whose free
space is outside (a part) runs clockwise; one whose free space is inside (a closed container, a
lightening hole) runs counter-clockwise. An open contour (a trough open at the top) is closed by the
chord between its end points wherever an inside is needed.

A :class:`Body` is a set of contours of one rigid body (a container, a part with its holes). Its free
region follows from the winding numbers of its contours (see :meth:`Body.free_contains`).

Units: mm.
"""

import json
from pathlib import Path

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial import cKDTree

from ..errors import UserError, read_user_text

FREE_SIDES = ("left", "right", "inside", "outside")
#: Farthest a contour point may lie from the origin, mm (10 km: beyond any machine; float32
#: positions and the geometry's tolerances would break down long before).
MAX_COORDINATE = 1e7


def _as_points(points, name):
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise UserError(f"contour {name!r}: points = {points!r:.80} are not numbers; "
                        "give a list of (x, y) pairs in mm") from exc
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise UserError(f"contour {name!r}: points have shape {pts.shape}; give (x, y) pairs, "
                        "shape (K, 2), in mm")
    if not np.all(np.isfinite(pts)):
        raise UserError(f"contour {name!r}: points contain nan or inf; remove them")
    if pts.size and np.abs(pts).max() > MAX_COORDINATE:
        raise UserError(f"contour {name!r}: a point lies {np.abs(pts).max():.4g} mm from the "
                        f"origin (at most {MAX_COORDINATE:g} mm); check the sizes, position_mm "
                        "and scale (mm, not um)")
    return pts


def _drop_duplicates(pts, closed, scale):
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12 * scale
    pts = pts[keep]
    if closed and len(pts) > 1 and np.linalg.norm(pts[0] - pts[-1]) <= 1e-12 * scale:
        pts = pts[:-1]
    return pts


def polygon_signed_area(points):
    """Signed area of the polygon through ``points`` (closed by its last edge), mm^2.

    Positive for counter-clockwise order (shoelace formula).
    """
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - \
        (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _edges_cross(a, b, c, d, eps):
    """True where the closed segments a-b and c-d share a point (arrays (P, 2))."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    s1, s2, s3, s4 = (np.where(np.abs(v) <= eps, 0.0, np.sign(v)) for v in (d1, d2, d3, d4))
    general = (s1 * s2 <= 0) & (s3 * s4 <= 0)
    collinear = (s1 == 0) & (s2 == 0) & (s3 == 0) & (s4 == 0)
    overlap = np.ones(len(a), dtype=bool)
    for k in range(2):
        overlap &= (np.maximum(a[:, k], b[:, k]) >= np.minimum(c[:, k], d[:, k])) & \
                   (np.maximum(c[:, k], d[:, k]) >= np.minimum(a[:, k], b[:, k]))
    return np.where(collinear, overlap, general)


def _edge_arrays(points, closed):
    a = points
    b = np.roll(points, -1, axis=0)
    if not closed:
        a, b = a[:-1], b[:-1]
    return a, b


def crossing_edges(a1, b1, a2, b2, same=None):
    """Pairs of edges of two edge sets that touch or cross.

    Parameters
    ----------
    a1, b1, a2, b2 : ndarray (E, 2)
        Start and end points of the edges of each set, mm.
    same : (int, bool), optional
        ``(E, closed)`` when both sets are the same polyline: neighbouring edges (which share a
        vertex) are then not reported.

    Returns
    -------
    ndarray (P, 2) of int
        Indices (i into set 1, j into set 2) of the crossing pairs.
    """
    m1, m2 = 0.5 * (a1 + b1), 0.5 * (a2 + b2)
    reach = 0.5 * (np.linalg.norm(b1 - a1, axis=1).max() + np.linalg.norm(b2 - a2, axis=1).max())
    scale = max(np.abs(np.concatenate([a1, a2])).max(), reach, 1.0)
    eps = 1e-12 * scale * scale
    t1, t2 = cKDTree(m1), cKDTree(m2)
    if same is None:
        pairs = t1.sparse_distance_matrix(t2, reach * (1 + 1e-9), output_type="ndarray")
        ij = np.column_stack([pairs["i"], pairs["j"]]).astype(np.int64)
    else:
        n_edges, closed = same
        ij = t1.query_pairs(reach * (1 + 1e-9), output_type="ndarray").astype(np.int64)
        gap = np.abs(ij[:, 0] - ij[:, 1])
        adjacent = (gap == 1) | (closed & (gap == n_edges - 1))
        ij = ij[~adjacent]
    if len(ij) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    hit = _edges_cross(a1[ij[:, 0]], b1[ij[:, 0]], a2[ij[:, 1]], b2[ij[:, 1]], eps)
    return ij[hit]


class Contour:
    """A closed or open polyline in a body frame with its free side.

    Parameters
    ----------
    points : array_like (K, 2)
        Vertices, mm. For a closed contour the first point is not repeated (a repeated last point
        is dropped).
    closed : bool
        True for a closed contour.
    free : {"left", "right", "inside", "outside"}
        Where the free space (the media) is: to the left or right of the direction of the given
        points, or inside/outside a closed contour. The points are reordered so that it lies to
        the left.
    name : str
        Label used in messages and reports.

    Raises
    ------
    UserError
        Too few points, a self-intersecting or folded polyline, or an unknown ``free``.
    """

    def __init__(self, points, closed, free="left", name="contour"):
        self.name = str(name)
        self.closed = bool(closed)
        pts = _as_points(points, self.name)
        scale = max(float(np.abs(pts).max()) if pts.size else 1.0, 1.0)
        pts = _drop_duplicates(pts, self.closed, scale)
        need = 3 if self.closed else 2
        if len(pts) < need:
            raise UserError(f"contour {self.name!r}: {len(pts)} distinct points; a "
                            f"{'closed' if self.closed else 'open'} contour needs at least {need}")
        if free not in FREE_SIDES:
            raise UserError(f"contour {self.name!r}: free = {free!r}; use one of {FREE_SIDES}")
        if free in ("inside", "outside") and not self.closed:
            raise UserError(f"contour {self.name!r}: free = {free!r} needs a closed contour; for an "
                            "open one use 'left' or 'right' of the direction of its points")
        self.points = pts
        self._check_simple()
        area = polygon_signed_area(pts)
        if self.closed and abs(area) <= 1e-12 * scale * scale:
            raise UserError(f"contour {self.name!r}: the closed contour has zero area")
        reverse = (free == "right" or (free == "inside" and area < 0)
                   or (free == "outside" and area > 0))
        self.points = pts[::-1].copy() if reverse else pts
        self.points.setflags(write=False)

    def _check_simple(self):
        a, b = self.edges
        d = b - a
        lens = np.linalg.norm(d, axis=1)
        u = d / lens[:, None]
        nxt = np.roll(u, -1, axis=0) if self.closed else u[1:]
        cur = u if self.closed else u[:-1]
        folded = np.flatnonzero(np.einsum("ij,ij->i", cur, nxt) < -1 + 1e-12)
        if folded.size:
            k = (folded[0] + 1) % len(self.points)
            raise UserError(f"contour {self.name!r} folds back on itself at point {k} "
                            f"{tuple(np.round(self.points[k], 6))}; remove the spike")
        hits = crossing_edges(a, b, a, b, same=(len(a), self.closed))
        if len(hits):
            i, j = hits[0]
            raise UserError(f"contour {self.name!r} intersects itself: edge {i} "
                            f"{tuple(np.round(a[i], 4))}-{tuple(np.round(b[i], 4))} crosses edge "
                            f"{j} {tuple(np.round(a[j], 4))}-{tuple(np.round(b[j], 4))}; "
                            "fix the point list (a contour must be a simple polyline)")

    @property
    def edges(self):
        """Start and end points of the edges, two arrays (E, 2), mm."""
        return _edge_arrays(self.points, self.closed)

    @property
    def ring(self):
        """The vertices with the first repeated at the end when closed, (K or K+1, 2), mm."""
        return np.vstack([self.points, self.points[:1]]) if self.closed else self.points

    @property
    def length(self):
        """Length of the polyline (the perimeter when closed), mm."""
        return float(np.linalg.norm(np.diff(self.ring, axis=0), axis=1).sum())

    @property
    def signed_area(self):
        """Signed area enclosed (an open contour closed by its chord), mm^2.

        Positive when the free space is inside (counter-clockwise), negative when outside.
        """
        return polygon_signed_area(self.points)

    @property
    def edge_normals(self):
        """Unit normals of the edges, pointing into the free space, (E, 2)."""
        a, b = self.edges
        t = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
        return np.column_stack([-t[:, 1], t[:, 0]])

    def winding(self, points):
        """Winding number (+1, -1 or 0) of the polygon (closed by its chord if open) about points.

        Points on the contour itself may count either way.
        """
        inside = MplPath(self.points).contains_points(np.asarray(points, float).reshape(-1, 2))
        return inside.astype(int) * (1 if self.signed_area > 0 else -1)

    def transformed(self, offset=(0.0, 0.0), angle=0.0, centre=(0.0, 0.0), name=None):
        """A copy rotated by ``angle`` (rad, counter-clockwise) about ``centre``, then shifted.

        Parameters
        ----------
        offset, centre : (float, float)
            mm.
        angle : float
            rad.
        """
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        pts = (self.points - np.asarray(centre)) @ rot.T + np.asarray(centre) + np.asarray(offset)
        return Contour(pts, self.closed, "left", self.name if name is None else name)

    def __repr__(self):
        kind = "closed" if self.closed else "open"
        return f"Contour({self.name!r}, {kind}, {len(self.points)} points, length {self.length:.3f} mm)"


class Body:
    """The contours of one rigid body (a container or a part) in its body frame.

    Parameters
    ----------
    contours : sequence of Contour
        Every contour with its free side set (:class:`Contour`). The contours of one body must not
        touch each other.
    name : str

    Notes
    -----
    With w(p) the sum of the winding numbers of the contours about p, a point is free (may hold
    media) where w(p) + w_inf >= 1, where w_inf = 0 for an *enclosing* body (total signed area > 0:
    a container, whose free region is bounded) and 1 otherwise (a part, free far away).
    """

    def __init__(self, contours, name="body"):
        self.name = str(name)
        self.contours = list(contours)
        if not self.contours:
            raise UserError(f"body {self.name!r}: no contours; give at least one")
        for c in self.contours:
            if not isinstance(c, Contour):
                raise UserError(f"body {self.name!r}: {c!r} is not a Contour")
        for i, ci in enumerate(self.contours):
            for cj in self.contours[i + 1:]:
                if len(crossing_edges(*ci.edges, *cj.edges)):
                    raise UserError(f"body {self.name!r}: contours {ci.name!r} and {cj.name!r} "
                                    "touch or cross; move them apart")
        self._check_sides()

    @property
    def encloses(self):
        """True when the free region is bounded (a container), False for a part."""
        return sum(c.signed_area for c in self.contours) > 0

    @property
    def length(self):
        """Total length of the contours, mm."""
        return sum(c.length for c in self.contours)

    @property
    def area(self):
        """Area of the solid for a part (> 0), or of the free region for a container, mm^2."""
        return abs(sum(c.signed_area for c in self.contours))

    @property
    def bounds(self):
        """((x_min, y_min), (x_max, y_max)) of the contour points, mm."""
        pts = np.vstack([c.points for c in self.contours])
        return pts.min(axis=0), pts.max(axis=0)

    def free_contains(self, points):
        """True where ``points`` (Q, 2) lie in this body's free region."""
        w = sum(c.winding(points) for c in self.contours)
        return w + (0 if self.encloses else 1) >= 1

    def _check_sides(self):
        for c in self.contours:
            a, b = c.edges
            lens = np.linalg.norm(b - a, axis=1)
            k = int(np.argmax(lens))
            mid = 0.5 * (a[k] + b[k])
            eps = 1e-6 * lens[k]
            n = c.edge_normals[k]
            free = self.free_contains(np.vstack([mid + eps * n, mid - eps * n]))
            if not (free[0] and not free[1]):
                raise UserError(f"body {self.name!r}: contour {c.name!r} has its free side "
                                "inconsistent with the other contours (e.g. a hole given "
                                "free='outside'); give each hole free='inside'")

    def sample(self, spacing):
        """Points along all contours no farther apart than ``spacing`` (mm), (Q, 2)."""
        out = []
        for c in self.contours:
            a, b = c.edges
            lens = np.linalg.norm(b - a, axis=1)
            n = np.maximum(1, np.ceil(lens / spacing).astype(int))
            t = np.concatenate([np.arange(k) / k for k in n])
            idx = np.repeat(np.arange(len(a)), n)
            out.append(a[idx] + t[:, None] * (b - a)[idx])
            if not c.closed:
                out.append(c.points[-1:])
        return np.vstack(out)

    def __repr__(self):
        kind = "container" if self.encloses else "part"
        return f"Body({self.name!r}, {kind}, {len(self.contours)} contours)"


def check_layout(bodies):
    """Refuse bodies that cross each other or a part that is not inside its container.

    For every pair of bodies A, B: no contour of A touches a contour of B, and every vertex of A
    lies in the free region of B (so a part is inside the container and outside the other parts).

    Raises
    ------
    UserError
    """
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            for ca in a.contours:
                for cb in b.contours:
                    if len(crossing_edges(*ca.edges, *cb.edges)):
                        raise UserError(f"bodies {a.name!r} and {b.name!r}: contours {ca.name!r} "
                                        f"and {cb.name!r} cross; move or resize the part so that "
                                        "it lies inside the container's free space")
            for x, y in ((a, b), (b, a)):
                pts = np.vstack([c.points for c in x.contours])
                bad = ~y.free_contains(pts)
                if bad.any():
                    p = tuple(np.round(pts[np.argmax(bad)], 3))
                    where = "inside" if y.encloses else "outside"
                    raise UserError(f"body {x.name!r} is not {where} body {y.name!r}: its point "
                                    f"{p} mm lies in the solid of {y.name!r}; move the part "
                                    "inside the container (offset) or enlarge the container")


def read_contours(path, closed=None, free=None, scale=1.0):
    """Read contours from a CSV or JSON point list.

    Parameters
    ----------
    path : str or Path
        ``.csv``: one contour, one ``x, y`` pair per line (a non-numeric header line and ``#``
        comments are skipped). ``.json``: a list of ``[x, y]`` pairs, or an object (or a list of
        objects) with keys ``points``, and optionally ``closed``, ``free``, ``name``.
    closed : bool, optional
        Overrides (CSV: required unless given in JSON) whether the contours are closed.
    free : str, optional
        Free side, see :class:`Contour`; default "outside" for closed, "left" for open.
    scale : float
        Factor from the file's length unit to mm (1000 for metres).

    Returns
    -------
    list of Contour
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"contour file {str(path)!r} does not exist; check the path")
    if not path.is_file():
        raise UserError(f"contour file {str(path)!r} is not a file (a directory?); give the path "
                        "of a .csv or .json point list")
    if closed is not None and not isinstance(closed, bool):
        raise UserError(f"{path}: closed = {closed!r}; give true or false")
    if not (isinstance(scale, (int, float)) and not isinstance(scale, bool)
            and np.isfinite(scale) and scale > 0):
        raise UserError(f"{path}: scale = {scale!r}; give a finite factor > 0 from the file's "
                        "unit to mm")
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".json"):
        raise UserError(f"contour file {str(path)!r}: suffix {suffix!r} is not supported; "
                        "use .csv or .json")
    text = read_user_text(path, "contour file", "give a text point list")
    if suffix == ".csv":
        rows = []
        for k, line in enumerate(text.splitlines()):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = [p for p in line.replace(";", ",").replace("\t", ",").split(",") if p.strip()]
            try:
                rows.append([float(parts[0]), float(parts[1])])
            except (ValueError, IndexError):
                if rows:
                    raise UserError(f"{path}: line {k + 1} {line!r:.80} is not an 'x, y' pair") \
                        from None
        if not rows:
            raise UserError(f"{path}: no 'x, y' lines; give one point per line")
        if closed is None:
            raise UserError(f"{path}: closed is not given; say whether the CSV contour is closed")
        specs = [dict(points=rows, name=path.stem)]
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise UserError(f"contour file {str(path)!r} is not valid JSON ({err}); give a list "
                            "of [x, y] pairs or objects with 'points'") from None
        except RecursionError:
            raise UserError(f"contour file {str(path)!r}: lists nested too deeply to read; give "
                            "a list of [x, y] pairs") from None
        if isinstance(data, dict):
            specs = [data]
        elif isinstance(data, list) and data and isinstance(data[0], dict):
            specs = data
        elif isinstance(data, list) and data:
            specs = [dict(points=data, name=path.stem)]
        else:
            raise UserError(f"{path}: the JSON is {type(data).__name__} {data!r:.60}; give a list "
                            "of [x, y] pairs, or an object (or list of objects) with 'points'")
    for k, spec in enumerate(specs):
        if not isinstance(spec, dict):
            raise UserError(f"{path}: contour {k} is {spec!r:.60}, not an object; give every "
                            "contour as {'points': [...], 'closed': ...}")
        bad = sorted(set(spec) - {"points", "closed", "free", "name"})
        if bad:
            raise UserError(f"{path}: contour {k} has the unknown key {bad[0]!r}; the keys are "
                            "points, closed, free, name")
        for key, ok, what in (("closed", lambda v: isinstance(v, bool), "true or false"),
                              ("free", lambda v: v in FREE_SIDES, "one of " + ", ".join(FREE_SIDES)),
                              ("name", lambda v: isinstance(v, str), "a string")):
            if key in spec and not (isinstance(spec[key], (bool, str)) and ok(spec[key])):
                raise UserError(f"{path}: contour {k}: {key} = {spec[key]!r:.60}; give {what}")
    out = []
    for k, spec in enumerate(specs):
        if "points" not in spec:
            raise UserError(f"{path}: contour {k} has no 'points' key; add the (x, y) list")
        c = spec.get("closed", closed) if closed is None else closed
        if c is None:
            raise UserError(f"{path}: contour {k} does not say whether it is closed; add "
                            "'closed': true or false")
        f = free or spec.get("free") or ("outside" if c else "left")
        name = spec.get("name", f"{path.stem}[{k}]")
        try:
            pts = _as_points(spec["points"], name) * scale
            out.append(Contour(pts, c, f, name))
        except UserError as err:
            raise UserError(f"{path}: {err}") from None
    return out
