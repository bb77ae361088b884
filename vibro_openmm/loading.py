"""Loading (the paper's stage 4): fill the container around the part with media, then settle them.

* :func:`place_media` puts N media (one radius or a list of radii) in the free region -- inside every
  container, outside every part, clear of every boundary arc (docs/model.md 2a) --
  up to a count or a fill level, on a triangular lattice filled from the bottom (``"grid"``) or by
  random sequential addition with a cell index (``"random"``). Neither compares all pairs.
* :func:`build_system` assembles the :class:`~vibro_openmm.system.DEMSystem` of a container + part +
  media set-up (pair table by :func:`vibro_openmm.contact.build_pair_table`).
* :func:`settle` lets the media fall under gravity, the bodies held at rest, with any engine (an
  engine factory; default the serial engine) until the kinetic energy falls below a threshold, and
  reports the packing fraction, the fill height and the time taken (:func:`measure_bed`).

Units: mm, ms, g (N, mJ, m/s).
"""

import dataclasses
import time as _time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .contact import ContactModel, PairProperties, build_pair_table, sphere_mass
from .geometry.arcs import arc_geometry, arc_radius
from .errors import UserError
from .motion import MotionLaw
from .system import DEMSystem
from .units import STANDARD_GRAVITY

#: Default gap between lattice neighbours and to the boundary arcs, as a fraction of the
#: largest media diameter.
DEFAULT_GAP_FRACTION = 0.1
#: Settling threshold: rest when the media kinetic energy is below this fraction of
#: sum(m_i |g| R_i) (a mean speed of sqrt(2 f |g| R): 1.7 mm/s for 3 mm balls).
KE_FRACTION = 1e-4
#: Nominal mass of boundary pseudo-particles, g (infinite in every contact; docs/model.md 1).
BOUNDARY_MASS = 1.0


@dataclass
class Placement:
    """Media placed by :func:`place_media`.

    Attributes
    ----------
    positions : ndarray (N, 2)
        Centres, mm.
    radius : ndarray (N,)
        mm.
    method : str
    capacity : int
        How many media of the largest radius the method found room for (below the fill level).
    top : float
        Highest media top y + R, mm.
    wall_time : float
        Seconds taken.
    """

    positions: np.ndarray
    radius: np.ndarray
    method: str
    capacity: int
    top: float
    wall_time: float

    @property
    def count(self):
        """Number of media N."""
        return len(self.radius)


def free_mask(bodies, points):
    """True where points (Q, 2) lie in the free region of every body."""
    ok = np.ones(len(points), dtype=bool)
    for body in bodies:
        ok &= body.free_contains(points)
    return ok


def _owned_clearance(u, normal, curvature, start, end, r):
    """Smallest g - r of balls (radius r, (Q,)) over the arcs that own them, mm (inf where none
    does); u (Q, K, 2) = x - P_j and the arcs' normal (.., K, 2), curvature, start, end broadcast
    against it. A centre behind an arc's circle by less than r counts (see
    :func:`arc_clearance`)."""
    gap, owned, _, _ = arc_geometry(u[..., 0], u[..., 1], normal[..., 0], normal[..., 1],
                                    curvature, start, end)
    return np.where(owned & (gap > -r[:, None]), gap, np.inf).min(axis=1) - r


def arc_clearance(points, radius, segments, chunk=2048):
    """Smallest gap g - r from each point's ball to the boundary arcs that own it, mm (inf where
    none does; docs/model.md 2a). A centre behind an arc's circle by less than r counts (g < 0:
    on or just across the contour); one farther behind is in front of another face (the far side
    of a flange) and does not.

    Parameters
    ----------
    points : ndarray (Q, 2)
    radius : float or ndarray (Q,)
        Media radii, mm.
    segments : sequence of Segments
    """
    P, N, K, S, E = (np.concatenate(x) for x in zip(*[s.pseudo_particles[:5] for s in segments]))
    r = np.broadcast_to(np.asarray(radius, float), (len(points),))
    out = np.empty(len(points))
    for k in range(0, len(points), chunk):
        out[k:k + chunk] = _owned_clearance(points[k:k + chunk, None, :] - P[None, :, :], N, K, S,
                                            E, r[k:k + chunk])
    return out


def _container_box(bodies):
    boxes = [b.bounds for b in bodies if b.encloses]
    if not boxes:
        raise UserError("no container: none of the bodies encloses a free region; add a container "
                        "(e.g. geometry.shapes.u_trough) whose contour has the free side inside")
    lo = np.max([b[0] for b in boxes], axis=0)
    hi = np.min([b[1] for b in boxes], axis=0)
    return lo, hi


class _ArcIndex:
    """The boundary arcs indexed by their points P_j (docs/model.md 2a).

    A ball of radius r in the free region that comes within ``gap`` of an arc has its centre within
    r + gap + the arc's reach of P_j: the k arcs nearest by P_j include every such arc.
    """

    def __init__(self, segments, k=48):
        self.point, self.normal, self.curvature, self.start, self.end = (
            np.concatenate(x) for x in zip(*[s.pseudo_particles[:5] for s in segments]))
        self.tree = cKDTree(self.point)
        self.k = min(k, len(self.point))

    def clearance(self, points, r):
        """Smallest g - r over the k arcs nearest by P_j that own the point, per point, mm (as
        :func:`arc_clearance`)."""
        _, idx = self.tree.query(points, k=self.k)
        idx = idx.reshape(len(points), -1)
        return _owned_clearance(points[:, None, :] - self.point[idx], self.normal[idx],
                                self.curvature[idx], self.start[idx], self.end[idx],
                                np.broadcast_to(np.asarray(r, float), (len(points),)))


def _candidates_ok(points, r, bodies, index, gap):
    ok = free_mask(bodies, points)
    idx = np.flatnonzero(ok)
    if idx.size:
        # a lattice row laid exactly at the clearance from a flat wall is clear (to rounding)
        ok[idx] = index.clearance(points[idx], r + gap) >= -1e-9 * r
    return ok


def _radii(radius, count):
    r = np.atleast_1d(np.asarray(radius, float))
    if r.size == 0 or not np.all(np.isfinite(r)) or r.min() <= 0:
        raise UserError(f"radius = {radius!r}; give a positive media radius in mm or a list of them")
    if r.size > 1 and count is not None and count > r.size:
        raise UserError(f"count = {count} but only {r.size} radii are given; give count <= "
                        f"{r.size} or more radii")
    return r


def place_media(bodies, segments, radius, count=None, fill_level=None, method="grid", gap=None,
                seed=0):
    """Place media in the free region without overlaps.

    Parameters
    ----------
    bodies : sequence of Body
        At least one container (enclosing body); parts inside it.
    segments : sequence of Segments
        The bodies' boundary pseudo-particles; media keep clear of their arcs.
    radius : float or array_like
        One media radius (mm), or the radii of the media to place in order (a size distribution
        drawn by the caller).
    count : int, optional
        Number of media; default all that fit below ``fill_level`` (at most the number of radii
        given), or all the radii given when there is no fill level.
    fill_level : float, optional
        Highest y (mm) a media top may reach; default the container's rim.
    method : {"grid", "random"}
        ``"grid"``: a triangular lattice of pitch 2 R_max + gap filled row by row from the bottom.
        ``"random"``: random sequential addition with a cell index (looser, disordered).
    gap : float, optional
        Smallest gap between media and to the boundary arcs, mm; default 0.1 of the largest
        diameter.
    seed : int
        Random seed of ``"random"``.

    Returns
    -------
    Placement

    Raises
    ------
    UserError
        When fewer than ``count`` media fit (the message says how many do).
    """
    t0 = _time.perf_counter()
    r = _radii(radius, count)
    if count is None and r.size > 1 and fill_level is None:
        count = r.size
    if count is not None and (int(count) != count or count < 1):
        raise UserError(f"count = {count!r}; give a whole number of media >= 1")
    if count is None and fill_level is None:
        raise UserError("neither a count nor a fill height is given; give media.count (the "
                        "number of media) or media.fill_height_mm (the y of the bed's top, mm)")
    rmax = float(r.max())
    gap = DEFAULT_GAP_FRACTION * 2.0 * rmax if gap is None else float(gap)
    lo, hi = _container_box(bodies)
    index = _ArcIndex(segments)
    top = hi[1] if fill_level is None else min(hi[1], float(fill_level))
    if method == "grid":
        pitch = 2.0 * rmax + gap
        rows = np.arange(lo[1] + rmax + 0.5 * gap, top - rmax + 1e-12, pitch * np.sqrt(3) / 2)
        cols = np.arange(lo[0] + rmax + 0.5 * gap, hi[0] - rmax + 1e-12, pitch)
        gx, gy = np.meshgrid(cols, rows)
        gx = gx + 0.5 * pitch * (np.arange(len(rows)) % 2)[:, None]
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        pts = pts[_candidates_ok(pts, rmax, bodies, index, 0.5 * gap)]
        pts = pts[np.lexsort((pts[:, 0], pts[:, 1]))]
        capacity = len(pts)
        n = (capacity if r.size == 1 else min(capacity, r.size)) if count is None else int(count)
        if n > capacity:
            _too_many(count, capacity, rmax, method, top)
        pos = pts[:n]
    elif method == "random":
        pos, capacity = _random_fill(bodies, index, r, count, lo, hi, top, gap, seed)
        n = len(pos)
    else:
        raise UserError(f"method = {method!r}; use 'grid' or 'random'")
    radii = np.resize(r, n) if r.size > 1 else np.full(n, rmax)
    return Placement(pos, radii, method, capacity, float((pos[:, 1] + radii).max()) if n else
                     float("nan"), _time.perf_counter() - t0)


def _too_many(count, capacity, rmax, method, top):
    raise UserError(f"count = {count}: only {capacity} media of radius {rmax:.4g} mm fit in the "
                    f"free region below y = {top:.4g} mm (method {method!r}); lower the count, "
                    "raise media.fill_height_mm, use smaller media or a larger container")


def _random_fill(bodies, index, r, count, lo, hi, top, gap, seed, attempts=20, chunk=2048):
    """Random sequential addition, band by band from the bottom (bands 4 D_max high).

    Each band gets ``attempts`` uniformly random candidates per disc that fits in it (at the
    lattice density); those clear of the boundary are tried in random order, each against the
    media placed before its chunk (k-d tree) and those accepted earlier in the chunk.
    """
    rng = np.random.default_rng(seed)
    rmax = float(r.max())
    cell = 2.0 * rmax + gap
    pos = np.zeros((0, 2))
    rad = np.zeros(0)
    target = count if count is not None else (np.inf if r.size == 1 else r.size)
    y_lo = lo[1]
    while len(rad) < target:
        y_hi = min(y_lo + 4.0 * cell, top - rmax)
        if y_hi <= y_lo:
            break
        n_pool = int(attempts * (hi[0] - lo[0]) * (y_hi - y_lo) / cell ** 2) + 1
        pool = rng.uniform((lo[0], y_lo), (hi[0], y_hi), size=(n_pool, 2))
        pool = pool[_candidates_ok(pool, rmax, bodies, index, 0.5 * gap)]
        for start in range(0, len(pool), chunk):
            if len(rad) >= target:
                break
            cand = pool[start:start + chunk]
            k = min(12, len(rad))
            if k:
                d, j = cKDTree(pos).query(cand, k=k)
                d, j = d.reshape(len(cand), k), j.reshape(len(cand), k)
                keep = (d >= float(r.min()) + rad[j] + gap).all(axis=1)
                cand, d, j = cand[keep], d[keep], j[keep]
            new, new_r = [], []
            for i, x in enumerate(cand):
                if len(rad) + len(new) >= target:
                    break
                rx = r[(len(rad) + len(new)) % r.size]
                if k and np.any(d[i] < rx + rad[j[i]] + gap):
                    continue
                if new and np.any(np.sum((np.asarray(new) - x) ** 2, axis=1)
                                  < (rx + np.asarray(new_r) + gap) ** 2):
                    continue
                new.append(x)
                new_r.append(rx)
            if new:
                pos = np.vstack([pos, new])
                rad = np.concatenate([rad, new_r])
        if y_hi >= top - rmax:
            break
        y_lo = y_hi - 2.0 * cell
    if count is not None and len(rad) < count:
        _too_many(count, len(rad), rmax, "random", top)
    return pos, len(rad)


def build_system(bodies, segments, media, materials, pair_properties=None, *, motions=None,
                 media_type=0, body_types=None, model=None, speed_ref=None,
                 gravity=(0.0, -STANDARD_GRAVITY), drag_linear=0.0, drag_angular=0.0,
                 velocities=None):
    """The DEMSystem of a container + part + media set-up.

    Parameters
    ----------
    bodies : sequence of Body
        Body id = index.
    segments : sequence of Segments
        Their pseudo-particles (``Segments.body`` indexes ``bodies``), e.g. from
        :func:`~vibro_openmm.geometry.segments.segment_bodies`.
    media : Placement
    materials : sequence of Material
        Material of each type index.
    pair_properties : PairProperties, mapping or callable, optional
        One for every pair, or per type pair as :func:`~vibro_openmm.contact.build_pair_table`
        takes them; default ``PairProperties()``.
    motions : sequence of MotionLaw, optional
        One per body; default every body at rest.
    media_type : int
        Material index of the media.
    body_types : sequence of int, optional
        Material index of each body; default ``media_type``.
    model : ContactModel, optional
    speed_ref : float, optional
        Reference impact speed of the calibration, m/s; default the fastest body's peak speed, or
        0.1 m/s when all are at rest.
    gravity : (float, float)
        mm/ms^2.
    drag_linear, drag_angular : float
        1/ms.
    velocities : ndarray (N, 2), optional
        Initial media velocities, m/s; default zero.

    Returns
    -------
    DEMSystem
        Media first, then the pseudo-particles of each body; boundary positions and velocities
        from the motion laws at t = 0, body-frame P_j and n_j in ``body_frame`` and ``normal_body``.
    """
    n_bodies = len(bodies)
    motions = [MotionLaw() for _ in bodies] if motions is None else list(motions)
    if len(motions) != n_bodies:
        raise UserError(f"motions: {len(motions)} motion laws for {n_bodies} bodies; give one each")
    body_types = [media_type] * n_bodies if body_types is None else list(body_types)
    if len(body_types) != n_bodies:
        raise UserError(f"body_types: {len(body_types)} types for {n_bodies} bodies; give one each")
    n_types = len(materials)
    for name, t in [("media_type", media_type)] + [(f"body_types[{k}]", t)
                                                   for k, t in enumerate(body_types)]:
        if not 0 <= t < n_types:
            raise UserError(f"{name} = {t} is not a material index; use 0..{n_types - 1}")
    if pair_properties is None:
        pair_properties = PairProperties()
    if isinstance(pair_properties, PairProperties):
        props = pair_properties
        pair_properties = lambda i, j: props  # noqa: E731
    model = ContactModel() if model is None else model
    n = media.count
    m_media = sphere_mass(media.radius, materials[media_type].density)
    seg_ids = np.concatenate([s.segment for s in segments]) if segments else np.zeros(0, int)
    if len(np.unique(seg_ids)) != len(seg_ids):
        raise UserError("segments: global segment ids repeat; build them with segment_bodies")
    # reference pair sizes for the calibration
    r_mean, m_mean = float(np.mean(media.radius)), float(np.mean(m_media))
    m_ref = np.full((n_types, n_types), np.nan)
    r_ref = np.full((n_types, n_types), np.nan)
    m_ref[media_type, media_type] = 0.5 * m_mean
    r_ref[media_type, media_type] = 0.5 * r_mean
    for t in set(body_types):
        if t == media_type:
            continue
        kappa = np.concatenate([s.curvature for s in segments if body_types[s.body] == t] or [[0.0]])
        m_ref[t, media_type] = m_ref[media_type, t] = m_mean
        r_ref[t, media_type] = r_ref[media_type, t] = float(arc_radius(r_mean, np.median(kappa)))
    if speed_ref is None:
        peak = max([m.peak_speed() for m in motions] + [0.0])
        speed_ref = peak if peak > 0 else 0.1
    table = build_pair_table(materials, pair_properties, model, m_ref, r_ref, speed_ref)
    arcs = [s.pseudo_particles for s in segments]
    P, nb, kappa, start, end, seg_ids = (
        (np.concatenate(x) for x in zip(*arcs)) if arcs else
        (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4)),
         np.zeros(0, int)))
    M = len(kappa)
    body = np.concatenate([np.full(len(a[2]), s.body) for s, a in zip(segments, arcs)]) if arcs \
        else np.zeros(0, int)
    btype = np.array([body_types[b] for b in body], int)
    pos_b, vel_b, omg_b = np.empty((M, 2)), np.empty((M, 2)), np.empty(M)
    for b in range(n_bodies):
        rows = body == b
        pos_b[rows] = motions[b].position(P[rows], 0.0)
        vel_b[rows] = motions[b].velocity(P[rows], 0.0)
        omg_b[rows] = motions[b].angular_velocity(0.0)
    v0 = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float).reshape(n, 2)
    zeros = np.zeros((n, 2))
    return DEMSystem(
        positions=np.vstack([media.positions, pos_b]),
        velocities=np.vstack([v0, vel_b]),
        omega=np.concatenate([np.zeros(n), omg_b]),
        radius=np.concatenate([media.radius, np.zeros(M)]),
        mass=np.concatenate([m_media, np.full(M, BOUNDARY_MASS)]),
        type=np.concatenate([np.full(n, media_type), btype]).astype(int),
        is_boundary=np.concatenate([np.zeros(n, bool), np.ones(M, bool)]),
        body=np.concatenate([np.full(n, -1), body]).astype(int),
        segment=np.concatenate([np.full(n, -1), seg_ids]).astype(int),
        body_frame=np.vstack([zeros, P]), normal_body=np.vstack([zeros, nb]),
        curvature=np.concatenate([np.zeros(n), kappa]),
        arc_start=np.vstack([np.zeros((n, 4)), start]), arc_end=np.vstack([np.zeros((n, 4)), end]),
        motions=motions, table=table, gravity=np.asarray(gravity, float),
        drag_linear=float(drag_linear), drag_angular=float(drag_angular))


@dataclass
class BedMeasure:
    """Result of :func:`measure_bed`.

    Attributes
    ----------
    packing_fraction : float
        Bulk area fraction of the media (2-D discs), away from the walls and the free surface.
    fill_fraction : float
        Media area over the free area below the fill height (walls included).
    fill_height : float
        y of the free surface, mm: the median over columns 2 D_max wide of the highest media top.
    """

    packing_fraction: float
    fill_fraction: float
    fill_height: float


def measure_bed(bodies, positions, radius, clearance=None, spacing=None):
    """Packing fraction and fill height of a bed of discs.

    Parameters
    ----------
    bodies : sequence of Body
    positions : ndarray (N, 2)
        Media centres, mm.
    radius : ndarray (N,)
        mm.
    clearance : float, optional
        Distance kept from the contours and below the free surface for the bulk fraction, mm;
        default 2 D_max.
    spacing : float, optional
        Sampling grid spacing, mm; default R_min / 2.

    Returns
    -------
    BedMeasure
    """
    pos = np.asarray(positions, float)
    r = np.broadcast_to(np.asarray(radius, float), (len(pos),))
    dmax = 2.0 * float(r.max())
    clearance = 2.0 * dmax if clearance is None else float(clearance)
    spacing = 0.5 * float(r.min()) if spacing is None else float(spacing)
    x0, x1 = pos[:, 0].min() - dmax, pos[:, 0].max() + dmax
    edges = np.arange(x0, x1 + 2 * dmax, 2 * dmax)
    col = np.digitize(pos[:, 0], edges)
    tops = pos[:, 1] + r
    fill = float(np.median([tops[col == c].max() for c in np.unique(col)]))
    lo, _ = _container_box(bodies)
    gx = np.arange(x0, x1, spacing)
    gy = np.arange(lo[1], fill, spacing)
    X, Y = np.meshgrid(gx, gy)
    samples = np.column_stack([X.ravel(), Y.ravel()])
    samples = samples[free_mask(bodies, samples)]
    d, k = cKDTree(pos).query(samples, k=min(6, len(pos)))
    d, k = d.reshape(len(samples), -1), k.reshape(len(samples), -1)
    covered = (d < r[k]).any(axis=1)
    wall = np.vstack([b.sample(0.5 * spacing) for b in bodies])
    dist, _ = cKDTree(wall).query(samples)
    bulk = (dist >= clearance) & (samples[:, 1] <= fill - clearance)
    phi = float(covered[bulk].mean()) if bulk.any() else float("nan")
    return BedMeasure(phi, float(covered.mean()), fill)


@dataclass
class SettleResult:
    """Result of :func:`settle`.

    Attributes
    ----------
    positions, velocities : ndarray (N, 2)
        Media state at the end, mm and m/s.
    omega : ndarray (N,)
        rad/ms.
    settled : bool
        True when the kinetic energy fell below the threshold.
    time : float
        Simulated time, ms.
    wall_time : float
        Seconds taken.
    kinetic_energy, threshold : float
        Final media kinetic energy and the threshold, mJ.
    history : ndarray (K, 2)
        (time ms, kinetic energy mJ) at each check.
    bed : BedMeasure
        Packing fraction and fill height of the settled bed.
    """

    positions: np.ndarray
    velocities: np.ndarray
    omega: np.ndarray
    settled: bool
    time: float
    wall_time: float
    kinetic_energy: float
    threshold: float
    history: np.ndarray
    bed: BedMeasure


def _serial_factory(system):
    from .serial import SerialEngine
    return SerialEngine(system, integrator="verlet")


def hold_bodies(system):
    """``system`` with every body held at rest in its body frame, at time 0.

    Motion laws replaced by ``MotionLaw()``, boundary pseudo-particles at their body-frame points
    with zero velocities and spins; the media keep their state. The state of :func:`settle` and of
    the stiffening that follows it (``job.stiffen``).
    """
    n = system.n_media
    return dataclasses.replace(
        system, motions=[MotionLaw() for _ in system.motions],
        positions=np.vstack([system.positions[:n], system.body_frame[n:]]),
        velocities=np.vstack([system.velocities[:n], np.zeros((system.n_boundary, 2))]),
        omega=np.concatenate([system.omega[:n], np.zeros(system.n_boundary)]), time=0.0)


def settle(system, bodies, engine_factory=None, *, ke_fraction=KE_FRACTION, check_interval=None,
           max_time=None, on_check=None):
    """Let the media settle under gravity with the bodies held at rest.

    The run starts from ``system`` with every motion law replaced by a body at rest. It stops at
    rest -- the media kinetic energy below ``ke_fraction * sum(m_i |g| R_i)`` at two consecutive
    checks, and not before the free-fall time over the bed height sqrt(2 H / |g|) -- or at
    ``max_time``.

    Parameters
    ----------
    system : DEMSystem
    bodies : sequence of Body
        For the bed measures.
    engine_factory : callable, optional
        ``engine_factory(system)`` -> an engine with ``run(duration)``, ``dt``, ``time``, ``positions``,
        ``velocities``, ``omega`` and ``kinetic_energy()`` (docs/interfaces.md); default the serial
        engine with velocity Verlet.
    ke_fraction : float
        Threshold fraction (default :data:`KE_FRACTION`).
    check_interval : float, optional
        Simulated time between checks, ms; default a twentieth of the free-fall time.
    max_time : float, optional
        Longest simulated time, ms; default 30 free-fall times.
    on_check : callable, optional
        Called after each check as ``on_check(time, max_time, kinetic_energy, threshold,
        t_fall)`` (ms, ms, mJ, mJ, ms): the progress of settling against its rest criterion.

    Returns
    -------
    SettleResult
        ``settled`` is False when ``max_time`` came first.
    """
    t0 = _time.perf_counter()
    n = system.n_media
    g = float(np.linalg.norm(system.gravity))
    if not g > 0:
        raise UserError("gravity is zero; settling needs gravity (default (0, -9.81e-3) mm/ms^2)")
    rest = hold_bodies(system)
    r = system.radius[:n]
    threshold = ke_fraction * float(np.sum(system.mass[:n] * g * r))
    height = float(np.ptp(system.positions[:n, 1]) + 2.0 * r.max())
    t_fall = np.sqrt(2.0 * height / g)
    check_interval = t_fall / 20.0 if check_interval is None else float(check_interval)
    max_time = 30.0 * t_fall if max_time is None else float(max_time)
    if not (check_interval > 0 and max_time > 0):
        raise UserError(f"check_interval = {check_interval!r} ms and max_time = {max_time!r} ms; "
                        "give positive times in ms")
    engine = (engine_factory or _serial_factory)(rest)
    history, below = [], 0
    while max_time - engine.time > 0.5 * engine.dt:  # run() rounds to whole steps
        engine.run(min(check_interval, max_time - engine.time))
        ke = float(engine.kinetic_energy())
        history.append((engine.time, ke))
        below = below + 1 if ke < threshold else 0
        if on_check is not None:
            on_check(float(engine.time), max_time, ke, threshold, float(t_fall))
        if below >= 2 and engine.time >= t_fall:
            break
    pos = np.asarray(engine.positions)[:n]
    return SettleResult(
        positions=pos, velocities=np.asarray(engine.velocities)[:n],
        omega=np.asarray(engine.omega)[:n], settled=below >= 2, time=float(engine.time),
        wall_time=_time.perf_counter() - t0, kinetic_energy=history[-1][1], threshold=threshold,
        history=np.array(history), bed=measure_bed(bodies, pos, r))
