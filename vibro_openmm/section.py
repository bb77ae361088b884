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

import numpy as np

from . import contact, loading, units
from .errors import UserError
from .geometry import Body, Contour, read_contours, segment_bodies, shapes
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


def _shape_contours(spec, where):
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind == "points":
        path = spec.pop("file", None)
        if path is None:
            raise UserError(f"{where}.shape: type 'points' needs file = 'PATH.csv' or '.json'")
        return read_contours(path, closed=spec.pop("closed", None), free=spec.pop("free", None),
                             scale=float(spec.pop("scale", 1.0)))
    if kind == "stl":
        try:
            return section_stl(spec.pop("file"), spec.pop("origin_mm"), spec.pop("normal"),
                               spec.pop("u_axis", None), float(spec.pop("scale", 1.0)))
        except KeyError as err:
            raise UserError(f"{where}.shape: type 'stl' needs file, origin_mm and normal (missing "
                            f"{err.args[0]})") from None
    if kind not in SHAPES:
        near = difflib.get_close_matches(str(kind), list(SHAPES) + ["points", "stl"], n=1)
        raise UserError(f"{where}.shape.type = {kind!r}: use one of "
                        f"{', '.join(list(SHAPES) + ['points', 'stl'])}"
                        + (f"; did you mean {near[0]!r}?" if near else ""))
    function = SHAPES[kind]
    params = inspect.signature(function).parameters
    kwargs = {}
    for key, value in spec.items():
        name = key[:-3] if key.endswith("_mm") else key
        if name.endswith("_deg"):
            name, value = name[:-4], math.radians(value)
        if name not in params or name == "tolerance" and not key.endswith("_mm"):
            known = [f"{p}_mm" if p not in ("hole_count", "open_top") else p for p in params]
            near = difflib.get_close_matches(key, known, n=1)
            raise UserError(f"{where}.shape.{key}: not a parameter of {kind}; known: "
                            f"{', '.join(known)}" + (f"; did you mean {near[0]!r}?" if near else ""))
        kwargs[name] = value
    return function(**kwargs)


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
    segments = []
    first = 0
    for k, (body, b) in enumerate(zip(bodies, data["bodies"])):
        [seg] = segment_bodies([body], r_min, b["segment_length_mm"])
        seg = _renumber(seg, k, first, b["pseudo_radius_mm"])
        segments.append(seg)
        first += seg.count
    if media["count"] or media["fill_height_mm"] is not None:
        if explicit.count:
            raise UserError("media: give either explicit [[media.particles]] or count / "
                            "fill_height_mm, not both")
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


def _renumber(seg, body_id, first, pseudo_radius):
    """Give a body's segments their body id and global ids; apply a user's sphere radius.

    A user radius (``pseudo_radius_mm``) replaces the geometry module's rule, so the bump height is
    recomputed (flat-contour formula) and its caps (inscribed sphere, single contact) no longer
    apply: the user owns that choice.
    """
    from dataclasses import replace
    from .geometry.segments import bump_height
    ids = first + np.arange(seg.count)
    if pseudo_radius is None:
        return replace(seg, body=body_id, segment=ids)
    radius = np.full(seg.count, float(pseudo_radius))
    return replace(seg, body=body_id, segment=ids, radius=radius,
                   bump=bump_height(seg.length, seg.media_radius, radius))


def _recalibrated_table(scene, system, materials):
    c = scene.data["contact"]
    names = scene.material_names()
    t = system.table
    n = t.n_types
    m_ref, r_ref = np.full((n, n), np.nan), np.full((n, n), np.nan)
    media = ~system.is_boundary
    m_mean, r_mean = system.mass[media].mean(), system.radius[media].mean()
    for j in range(n):
        rb = system.radius[system.is_boundary & (system.type == j)]
        r_b = float(np.median(rb)) if rb.size else np.inf
        m_ref[0, j] = m_ref[j, 0] = 0.5 * m_mean if j == 0 else m_mean
        r_ref[0, j] = r_ref[j, 0] = 0.5 * r_mean if j == 0 else r_mean * r_b / (r_mean + r_b)
    return contact.build_pair_table(
        materials, lambda i, j: scene.pair_properties(names[i], names[j]), t.model, m_ref, r_ref,
        scene.reference_speed(), c["linear_contact_time_ms"], c["friction_regularisation_per_ms"])


def initial_overlaps(system, limit=0.0):
    """Contacts of the starting configuration that overlap by more than ``limit`` (mm).

    Media-media pairs by their centres, media-boundary pairs by the pseudo-particle spheres
    (docs/model.md 2a; a ball touching a segment lies within R + s of its contour point P_j).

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
        rb = system.radius[n:]
        centres = bpos - rb[:, None] * normals
        seg_reach = 2.0 * r.max() + 2.0 * np.sqrt(2.0 * rb.max() * r.max())
        for k, js in enumerate(cKDTree(bpos).query_ball_point(pos, seg_reach)):
            if js:
                js = np.asarray(js)
                ov = r[k] + rb[js] - np.linalg.norm(centres[js] - pos[k], axis=1)
                found += [(k, n + int(j), float(o)) for j, o in zip(js, ov) if o > limit]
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
