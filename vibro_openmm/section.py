"""From a checked scene to the section every engine runs: bodies, segments, media, DEMSystem.

:func:`build_section` turns a :class:`~vibro_openmm.scene.Scene` into a :class:`Section`: the
bodies' contours (built-in shapes, point files, STL sections or explicit walls, placed in the scene),
their boundary pseudo-particles (docs/model.md 2a), the media (explicit, or placed by
:mod:`vibro_openmm.loading`), the pair table calibrated at the scene's reference speed and the
time step. Units: mm, ms, g.
"""

import difflib
import inspect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import contact, loading, units
from .errors import UserError
from .geometry import Body, Contour, read_contours, segment_bodies, shapes
from .geometry.arcs import arc_geometry, arc_radius
from .geometry.contours import FREE_SIDES
from .geometry.stl import section_stl
from .system import DEMSystem

#: Built-in contour shapes by the ``type`` of a body's ``shape`` table.
SHAPES = {"rib_profile": shapes.rib_profile, "u_trough": shapes.u_trough,
          "rect_box": shapes.rect_box, "round_bowl": shapes.round_bowl}


@dataclass
class Section:
    """One section ready to run.

    Attributes
    ----------
    scene : Scene
    bodies : list of geometry.Body
        In scene order (body id = index).
    segments : list of geometry.Segments
        Boundary pseudo-particles of each body.
    placement : loading.Placement
        The media as placed (before any settling).
    system : DEMSystem
    dt : float
        Time step, ms.
    contact_time : float
        Shortest contact time of the pair table at the reference speed, ms.
    """

    scene: object
    bodies: list
    segments: list
    placement: object
    system: DEMSystem
    dt: float
    contact_time: float


#: Keys of the file shapes: key -> (kind, required, what is allowed). Kinds: "str", "bool",
#: "free" (a free side), "scale" (a finite factor > 0), "vector3" (three finite numbers).
FILE_SHAPE_KEYS = {
    "points": {"file": ("str", True, "the path of a .csv or .json point list (relative to the "
                                     "scene file)"),
               "closed": ("bool", False, "true or false: whether the contour is closed"),
               "free": ("free", False, "the free side: " + ", ".join(FREE_SIDES)),
               "scale": ("scale", False, "a finite factor > 0 from the file's unit to mm")},
    "stl": {"file": ("str", True, "the path of an STL mesh (relative to the scene file)"),
            "origin_mm": ("vector3", True, "a point of the cutting plane: 3 finite numbers, mm"),
            "normal": ("vector3", True, "the plane's normal: 3 finite numbers, not all zero"),
            "u_axis": ("vector3", False, "the section's x axis: 3 finite numbers"),
            "scale": ("scale", False, "a finite factor > 0 from the file's unit to mm")},
}


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def _shape_value_ok(kind, value):
    if kind == "str":
        return isinstance(value, str) and value != ""
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "free":
        return isinstance(value, str) and value in FREE_SIDES
    if kind == "scale":
        return _number(value) and value > 0
    if kind == "vector3":
        return isinstance(value, list) and len(value) == 3 and all(_number(v) for v in value)
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool) and value >= 0
    return _number(value)                               # "float"


def _unknown(where, key, kind, known):
    near = difflib.get_close_matches(key, known, n=1)
    raise UserError(f"{where}.shape.{key}: not a parameter of {kind}; known: {', '.join(known)}"
                    + (f"; did you mean {near[0]!r}?" if near else ""))


def builtin_parameters(kind):
    """The shape table's keys of a built-in shape: key -> (function parameter, kind, radians)."""
    out = {}
    for name, p in inspect.signature(SHAPES[kind]).parameters.items():
        default = p.default
        sort = "bool" if isinstance(default, bool) else (
            "int" if isinstance(default, int) and name != "tolerance" else "float")
        if sort != "float":
            out[name] = (name, sort, False)
        elif name.endswith("_angle"):
            out[name + "_deg"] = (name, sort, True)
            out[name] = (name, sort, False)                 # unitless spelling, rad
        else:
            out[name + "_mm"] = (name, sort, False)
            if name != "tolerance":
                out[name] = (name, sort, False)             # unitless spelling, mm
    return out


_SORT_TEXT = {"bool": "true or false", "int": "a whole number >= 0", "float": "a finite number"}


def check_shape(spec, where):
    """Check a body's ``shape`` table before any geometry is built: a known type, only the keys
    of that type, each of its kind (numbers finite, booleans real booleans, counts whole).

    Raises
    ------
    UserError
        Naming ``<where>.shape.<key>``, the value and what to give.
    """
    if not isinstance(spec, dict):
        raise UserError(f"{where}.shape = {spec!r:.80}: give a table {{type = ..., ...}}")
    kind = spec.get("type")
    types = list(SHAPES) + list(FILE_SHAPE_KEYS)
    if not isinstance(kind, str) or kind not in types:
        near = difflib.get_close_matches(str(kind), types, n=1) if isinstance(kind, str) else []
        raise UserError(f"{where}.shape.type = {kind!r:.80}: use one of {', '.join(types)}"
                        + (f"; did you mean {near[0]!r}?" if near else ""))
    if kind in FILE_SHAPE_KEYS:
        keys = FILE_SHAPE_KEYS[kind]
        for key, value in spec.items():
            if key == "type":
                continue
            if key not in keys:
                _unknown(where, key, kind, list(keys))
            sort, _, allowed = keys[key]
            if not _shape_value_ok(sort, value):
                raise UserError(f"{where}.shape.{key} = {value!r:.80}: give {allowed}")
        for key, (_, required, allowed) in keys.items():
            if required and key not in spec:
                raise UserError(f"{where}.shape: type {kind!r} needs {key} ({allowed})")
        if kind == "stl" and not any(spec["normal"]):
            raise UserError(f"{where}.shape.normal = {spec['normal']!r}: give a non-zero 3-vector")
        return
    params = builtin_parameters(kind)
    seen = {}
    for key, value in spec.items():
        if key == "type":
            continue
        if key not in params or key == "tolerance":
            _unknown(where, key, kind, [k for k, (n, _, _) in params.items()
                                        if k.endswith(("_mm", "_deg")) or n == k])
        name, sort, _ = params[key]
        if name in seen:
            raise UserError(f"{where}.shape: {seen[name]} and {key} give the same parameter; "
                            "give one")
        seen[name] = key
        if not _shape_value_ok(sort, value):
            raise UserError(f"{where}.shape.{key} = {value!r:.80}: give {_SORT_TEXT[sort]}")


def resolve_shape_files(bodies, root):
    """Make the relative ``file`` of each body's shape table relative to ``root`` (the scene
    file's folder), in place: a scene means the same files from any working directory."""
    for b in bodies:
        shape = b.get("shape")
        if isinstance(shape, dict) and isinstance(shape.get("file"), str) and shape["file"] and \
                not Path(shape["file"]).is_absolute():
            shape["file"] = str((Path(root) / shape["file"]).resolve())


def _shape_contours(spec, where):
    check_shape(spec, where)
    spec = dict(spec)
    kind = spec.pop("type")
    if kind == "points":
        return read_contours(spec["file"], closed=spec.get("closed"), free=spec.get("free"),
                             scale=float(spec.get("scale", 1.0)))
    if kind == "stl":
        return section_stl(spec["file"], spec["origin_mm"], spec["normal"], spec.get("u_axis"),
                           float(spec.get("scale", 1.0)))
    params = builtin_parameters(kind)
    kwargs = {}
    for key, value in spec.items():
        name, _, degrees = params[key]
        kwargs[name] = math.radians(value) if degrees else value
    return SHAPES[kind](**kwargs)


def _wall_contours(walls, where):
    return [Contour([w["start_mm"], w["end_mm"]], False, "left", f"{where}.walls[{k}]")
            for k, w in enumerate(walls)]


def scene_bodies(scene):
    """The scene's bodies as :class:`~vibro_openmm.geometry.Body` objects in the scene frame."""
    bodies = []
    for k, b in enumerate(scene.data["bodies"]):
        where = f"bodies[{k}] ({b['name']})"
        contours = _wall_contours(b["walls"], where)
        if b["shape"] is not None:
            contours += _shape_contours(b["shape"], where)
        angle = math.radians(b["angle_deg"])
        contours = [c.transformed(offset=tuple(b["position_mm"]), angle=angle) for c in contours]
        bodies.append(Body(contours, b["name"]))
    return bodies


def _media_radii(scene, count):
    m = scene.data["media"]
    r = 0.5 * m["diameter_mm"]
    if m["diameter_spread"] == 0.0:
        return r
    rng = np.random.default_rng(m["seed"])
    return r * (1.0 + m["diameter_spread"] * rng.uniform(-1.0, 1.0, count))


def _explicit_placement(scene):
    m = scene.data["media"]
    parts = m["particles"]
    pos = np.array([[p["x_mm"], p["y_mm"]] for p in parts], float).reshape(-1, 2)
    radius = np.array([0.5 * (p["diameter_mm"] or m["diameter_mm"]) for p in parts], float)
    vel = np.array([[p["vx_m_s"], p["vy_m_s"]] for p in parts], float).reshape(-1, 2)
    omega = np.array([p["omega_rad_s"] / units.S for p in parts], float)
    top = float((pos[:, 1] + radius).max()) if len(parts) else float("nan")
    return loading.Placement(pos, radius, "explicit", len(parts), top, 0.0), vel, omega


def build_section(scene):
    """Build the :class:`Section` of a checked scene (media placed, not yet settled)."""
    data = scene.data
    media = data["media"]
    bodies = scene_bodies(scene)
    explicit, vel, omega = _explicit_placement(scene)
    r_min = 0.5 * media["diameter_mm"] * (1.0 - media["diameter_spread"])
    if explicit.count:
        r_min = min(r_min, float(explicit.radius.min()))
    _check_sizes(scene, bodies, r_min)
    segments = []
    first = 0
    for k, (body, b) in enumerate(zip(bodies, data["bodies"])):
        [seg] = segment_bodies([body], r_min, b["segment_length_mm"])
        seg = _renumber(seg, k, first)
        segments.append(seg)
        first += seg.count
    if media["count"] or media["fill_height_mm"] is not None:
        if explicit.count:
            raise UserError("media: give either explicit [[media.particles]] or count / "
                            "fill_height_mm, not both")
        _check_fill_height(media["fill_height_mm"], bodies)
        count = media["count"] or None
        placement = loading.place_media(bodies, segments, _media_radii(scene, media["count"] or 1)
                                        if count else 0.5 * media["diameter_mm"], count=count,
                                        fill_level=media["fill_height_mm"], seed=media["seed"])
        vel, omega = np.zeros((placement.count, 2)), np.zeros(placement.count)
    else:
        placement = explicit
    names = scene.material_names()
    materials = [scene.material(n) for n in names]
    body_types = [names.index(b["material"]) for b in data["bodies"]]
    env = data["environment"]
    c = data["contact"]
    system = loading.build_system(
        bodies, segments, placement, materials,
        lambda i, j: scene.pair_properties(names[i], names[j]),
        motions=scene.motion_laws(), media_type=0, body_types=body_types,
        model=scene.contact_model(), speed_ref=scene.reference_speed(),
        gravity=np.asarray(env["gravity_m_s2"]) * units.M_PER_S2,
        drag_linear=env["drag_linear_per_s"] / units.S,
        drag_angular=env["drag_angular_per_s"] / units.S, velocities=vel)
    if c["linear_contact_time_ms"] is not None or c["friction_regularisation_per_ms"] is not None:
        system.table = _recalibrated_table(scene, system, materials)
    if c["stiffness_scale"] != 1.0:
        system.table = contact.softened_table(system.table, c["stiffness_scale"])
    system.omega[:placement.count] = omega
    t_c = float(np.nanmin(system.table.contact_time))
    dt = data["integrator"]["time_step_ms"] or contact.default_time_step(
        t_c, data["integrator"]["time_step_fraction"])
    return Section(scene, bodies, segments, placement, system, dt, t_c)


#: Most boundary pseudo-particles, and most media, a scene may ask for (far above what a run on one
#: GPU can simulate; beyond it the arrays alone would need gigabytes).
MAX_PARTICLES = 2_000_000


def _check_sizes(scene, bodies, r_min):
    """Refuse a scene whose segments or media would number in the millions (a diameter or segment
    length in um given as mm, say) before any array is made."""
    data = scene.data
    media = data["media"]
    total = 0.0
    for body, b in zip(bodies, data["bodies"]):
        total += body.length / (b["segment_length_mm"] or 2.0 * r_min)
    if total > MAX_PARTICLES:
        key = "bodies[].segment_length_mm" if all(b["segment_length_mm"] for b in data["bodies"]) \
            else f"media.diameter_mm = {media['diameter_mm']!r}"
        raise UserError(f"{key}: the bodies' {sum(b.length for b in bodies):.4g} mm of contour "
                        f"would be cut into about {total:.3g} boundary segments (at most "
                        f"{MAX_PARTICLES:,}); give the sizes in mm, larger media or a longer "
                        "segment_length_mm")
    if media["count"] > MAX_PARTICLES:
        raise UserError(f"media.count = {media['count']}: more than {MAX_PARTICLES:,} media; "
                        "lower the count")
    if media["fill_height_mm"] is not None or media["count"]:
        boxes = [b.bounds for b in bodies if b.encloses]
        if boxes:
            lo = np.max([b[0] for b in boxes], axis=0)
            hi = np.min([b[1] for b in boxes], axis=0)
            pitch = 2.0 * 0.5 * media["diameter_mm"] * (1.0 + media["diameter_spread"])
            sites = float(np.prod(np.maximum(hi - lo, 0.0))) / (pitch * pitch * np.sqrt(3) / 2)
            if sites > 4 * MAX_PARTICLES:
                raise UserError(f"media.diameter_mm = {media['diameter_mm']!r}: the container's "
                                f"box holds about {sites:.3g} media of that size (at most "
                                f"{MAX_PARTICLES:,} are placed); give the diameter in mm or a "
                                "count with larger media")


def _check_fill_height(fill, bodies):
    """A fill height inside the container's box (above it, the media would be clamped to the
    rim without a word)."""
    if fill is None:
        return
    boxes = [b.bounds for b in bodies if b.encloses]
    if not boxes:
        return
    lo = max(float(b[0][1]) for b in boxes)
    hi = min(float(b[1][1]) for b in boxes)
    if not lo < fill <= hi:
        raise UserError(f"media.fill_height_mm = {fill!r}: the container spans y = {lo:.4g} to "
                        f"{hi:.4g} mm (scene frame); give a fill height above {lo:.4g} and at most "
                        f"{hi:.4g} mm, or a media.count")


def _renumber(seg, body_id, first):
    """Give a body's segments their body id and global ids."""
    from dataclasses import replace
    return replace(seg, body=body_id, segment=first + np.arange(seg.count))


def _recalibrated_table(scene, system, materials):
    c = scene.data["contact"]
    names = scene.material_names()
    t = system.table
    n = t.n_types
    m_ref, r_ref = np.full((n, n), np.nan), np.full((n, n), np.nan)
    media = ~system.is_boundary
    m_mean, r_mean = system.mass[media].mean(), system.radius[media].mean()
    for j in range(n):
        kappa = system.curvature[system.is_boundary & (system.type == j)]
        m_ref[0, j] = m_ref[j, 0] = 0.5 * m_mean if j == 0 else m_mean
        r_ref[0, j] = r_ref[j, 0] = 0.5 * r_mean if j == 0 else \
            float(arc_radius(r_mean, np.median(kappa) if kappa.size else 0.0))
    return contact.build_pair_table(
        materials, lambda i, j: scene.pair_properties(names[i], names[j]), t.model, m_ref, r_ref,
        scene.reference_speed(), c["linear_contact_time_ms"], c["friction_regularisation_per_ms"])


def initial_overlaps(system, limit=0.0):
    """Contacts of the starting configuration that overlap by more than ``limit`` (mm).

    Media-media pairs by their centres, media-boundary pairs by the arcs (docs/model.md 2a; a
    ball touching arc j has its centre within R + reach_j of P_j).

    Returns
    -------
    list of (int, int, float)
        (i, j, overlap mm), the worst first.
    """
    from scipy.spatial import cKDTree

    n = system.n_media
    pos, r = system.positions[:n], system.radius[:n]
    found = []
    if n > 1:
        pairs = cKDTree(pos).query_pairs(2.0 * r.max(), output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            ov = r[i] + r[j] - np.linalg.norm(pos[i] - pos[j], axis=1)
            found += [(int(a), int(b), float(o)) for a, b, o in zip(i, j, ov) if o > limit]
    if n and system.n_boundary:
        bpos, _, _, normals = system.boundary_state(system.time)
        reach = r.max() + system.radius[n:].max()
        for k, js in enumerate(cKDTree(bpos).query_ball_point(pos, reach)):
            if js:
                js = np.asarray(js)
                u = pos[k] - bpos[js]
                gap, owned, _, _ = arc_geometry(u[:, 0], u[:, 1], normals[js, 0],
                                                normals[js, 1], system.curvature[n + js],
                                                system.arc_start[n + js], system.arc_end[n + js])
                # a centre on or just behind an arc's circle (by less than r) overlaps it by more
                # than r; farther behind it lies in front of another face
                found += [(k, n + int(j), float(r[k] - g)) for j, g, o in zip(js, gap, owned)
                          if o and g > -r[k] and r[k] - g > limit]
    return sorted(found, key=lambda x: -x[2])


def check_start(system):
    """Refuse a start with overlapping particles (a user error: the first step would explode)."""
    bad = initial_overlaps(system)
    if bad:
        i, j, ov = bad[0]
        kind = "boundary pseudo-particle" if system.is_boundary[j] else "medium"
        raise UserError(f"overlapping start: {len(bad)} contacts overlap at t = 0, the worst medium "
                        f"{i} with {kind} {j} by {ov:.4g} mm; move the particles apart (explicit "
                        "[[media.particles]]) or place the media with media.count")
