"""Batched sections: several sections of one regime packed into one DEMSystem, one OpenMM Context.

A GPU runs one section of 10,000 balls far below its capacity: the step costs about the same for
many more particles. :func:`pack_sections` places several sections side by side on a 2-D grid, far
enough apart that no pair of particles of two sections can ever come within the contact search's
cutoff, and renumbers their particles, bodies, segments and material types (each section keeps
its own pair table, :func:`merge_tables`) into one :class:`PackedSystem`;
:class:`BatchLayout` maps back (:func:`split_events`, :func:`split_systems`,
:meth:`BatchLayout.section_positions`). :func:`run_batched` settles each section as
:func:`vibro_openmm.job.run_job` does (or all together, :func:`settle_packed`), vibrates them
together in one engine and writes each section's output directory exactly as ``run_job`` would
(``scene.toml``, ``results.h5``, plots, ``summary.md``, a trajectory when asked), plus the
provenance of the batch.

Placement. Each section occupies a cell: its walls' bounding box swept by the body motions, plus the
margin within which the runner's escape guard lets media stray outside the walls (half the box
diagonal plus two media radii, :meth:`vibro_openmm.system.DEMSystem.escaped_media`), plus the
largest cutoff of the contact search; cells touch, so two sections' particles are always more than
a cutoff apart while the guard holds. Cells lie on a grid centred on the origin, nearly square in
millimetres, so the coordinates stay as small as the batch allows; offsets are multiples of a power
of two (``BatchLayout.quantum``). The formulation is translation invariant (forces depend on
differences of positions; the motion laws are shifted with their centres), so a packed section
runs the same physics as alone, up to the rounding of the larger coordinates (docs/batch.md).

Units: mm, ms, g; m/s; rad/ms.
"""

import dataclasses
import hashlib
import json
import math
import time as _time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import UserError
from .system import DEMSystem

#: Batch checkpoint, in the first member's output directory.
BATCH_CHECKPOINT = "batch_checkpoint.pkl"
#: Every member's record of its batch (members, index, checkpoint), written at the start.
BATCH_MEMBER = "batch.json"
#: Pair-table arrays (per type pair).
TABLE_FIELDS = ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r", "contact_time")
#: Relative tolerance of the time steps of a batch: default time steps of the same materials differ
#: in the last bits (the calibration takes a mean media mass over another count, a median sphere
#: radius of a moved contour); the batch runs with the first section's time step.
TOLERANCE = 1e-9
#: Cell sizes are rounded up to a multiple of 2^k with 2^k at most 1/QUANTUM_DIVISIONS of the cell.
QUANTUM_DIVISIONS = 16
#: Single precision: refuse a batch whose position resolution exceeds this fraction of the overlap
#: of a head-on impact at the design speed.
SINGLE_RESOLUTION_LIMIT = 0.01


@dataclasses.dataclass
class SectionSlot:
    """Where one section lies in a packed system.

    Attributes
    ----------
    media, boundary : (int, int)
        Row ranges [start, stop) of the section's media and boundary pseudo-particles.
    body_offset, n_bodies : int
        Packed body id = section body id + body_offset.
    segment_offset : int
        Packed segment id = section segment id + segment_offset.
    offset : ndarray (2,)
        Translation of the section, mm (packed position = section position + offset).
    type_offset : int
        Packed material type = section type + type_offset (:func:`merge_tables`).
    """

    media: tuple
    boundary: tuple
    body_offset: int
    n_bodies: int
    segment_offset: int
    offset: np.ndarray
    type_offset: int = 0

    @property
    def rows(self):
        """Packed rows of the section in its own order (media, then boundary)."""
        return np.concatenate([np.arange(*self.media), np.arange(*self.boundary)])


@dataclasses.dataclass
class BatchLayout:
    """How sections were packed: the original systems and where each went.

    Attributes
    ----------
    systems : list of DEMSystem
        The sections as given (their own frames and numbering).
    slots : list of SectionSlot
    grid : (int, int)
        Cells along x and y.
    pitch : ndarray (2,)
        Cell size, mm.
    quantum : float
        Power of two (mm) that every offset is a multiple of.
    """

    systems: list
    slots: list
    grid: tuple
    pitch: np.ndarray
    quantum: float

    @property
    def n_sections(self):
        """Number of sections."""
        return len(self.slots)

    @property
    def max_coordinate(self):
        """Largest |coordinate| a packed section reaches while its guard holds, mm."""
        return float(max(np.max(np.abs(_cell_region(s)[k] + slot.offset))
                         for s, slot in zip(self.systems, self.slots) for k in (0, 1)))

    def section_of_media(self, particle):
        """Section index of packed media indices (array)."""
        starts = np.array([slot.media[0] for slot in self.slots])
        return np.searchsorted(starts, np.asarray(particle), side="right") - 1

    def section_positions(self, k, positions):
        """Rows of section ``k`` of packed positions (N+M, 2), back in the section's frame, mm."""
        return np.asarray(positions)[self.slots[k].rows] - self.slots[k].offset

    def section_rows(self, k, values):
        """Rows of section ``k`` of a packed per-particle array (no translation)."""
        return np.asarray(values)[self.slots[k].rows]


@dataclasses.dataclass
class PackedSystem(DEMSystem):
    """A DEMSystem of several packed sections; :meth:`escaped_media` checks each section against its
    own walls (as the section's own run would), not the batch's bounding box.

    Attributes
    ----------
    layout : BatchLayout or None
    """

    layout: object = None

    def escaped_media(self, media_positions, t):
        """Packed indices of media outside their own section's guard box (see DEMSystem)."""
        if self.layout is None:
            return super().escaped_media(media_positions, t)
        pos = np.asarray(media_positions, dtype=float)
        walls = self.boundary_state(t)[0]
        n = self.n_media
        out = []
        for slot in self.layout.slots:
            if slot.boundary[1] == slot.boundary[0] or slot.media[1] == slot.media[0]:
                continue
            w = walls[slot.boundary[0] - n:slot.boundary[1] - n]
            lo, hi = w.min(axis=0), w.max(axis=0)
            r = self.radius[slot.media[0]:slot.media[1]]
            margin = 0.5 * float(np.linalg.norm(hi - lo)) + 2.0 * float(r.max())
            p = pos[slot.media[0]:slot.media[1]]
            bad = np.any((p < lo - margin) | (p > hi + margin), axis=1)
            out.append(slot.media[0] + np.flatnonzero(bad))
        return np.concatenate(out) if out else np.zeros(0, dtype=int)


# ------------------------------------------------------------------------------------------------
# checks and placement

def _law_key(law):
    """A motion law without its centre: what a regime fixes."""
    return (tuple((float(h.frequency), tuple(float(a) for a in h.amplitude),
                   tuple(float(p) for p in h.phase)) for h in law.translation),
            tuple((float(h.frequency), float(h.amplitude), float(h.phase)) for h in law.rotation))


def _describe_motions(keys):
    """Motion keys (:func:`_law_key`) in the scene's units: Hz, mm, degrees."""
    def one(key):
        move, turn = key
        parts = [f"{f * 1e3:g} Hz ({a[0]:g}, {a[1]:g}) mm phase ({math.degrees(p[0]):g}, "
                 f"{math.degrees(p[1]):g}) deg" for f, a, p in move]
        parts += [f"rotation {f * 1e3:g} Hz {math.degrees(a):g} deg phase {math.degrees(p):g} deg"
                  for f, a, p in turn]
        return " + ".join(parts) or "at rest"
    return "[" + "; ".join(one(k) for k in keys) + "]"


def check_batchable(systems, dt=None, scheme=None, names=None):
    """Refuse sections that cannot share one engine, naming the field that differs.

    Parameters
    ----------
    systems : sequence of DEMSystem
    dt : sequence of float, optional
        Each section's time step, ms: must be equal.
    scheme : sequence of str, optional
        Each section's integrator scheme: must be equal.
    names : sequence of str, optional
        Section names for the messages (default ``sections[k]``).

    Raises
    ------
    UserError
        No sections; a section without boundary pseudo-particles (nothing keeps its media apart
        from the others) or without media; a different contact model (the laws), gravity,
        drag, start time, set of body motions, time step or integrator scheme. Pair tables
        (materials, restitution, friction, media size) may differ: each section keeps its own
        (:func:`merge_tables`).
    """
    systems = list(systems)
    if not systems:
        raise UserError("sections: give at least one section to batch")
    names = list(names) if names is not None else [f"sections[{k}]" for k in range(len(systems))]
    ref, first = systems[0], names[0]

    def refuse(k, field, mine, theirs, fix="batch only sections of one regime"):
        raise UserError(f"{names[k]}: {field} = {mine} differs from {first}'s {theirs}; {fix}")

    for k, s in enumerate(systems):
        if s.n_boundary == 0:
            raise UserError(f"{names[k]}: no boundary pseudo-particles; a batch needs walls that "
                            "keep each section's media apart from the others")
        if s.n_media == 0:
            raise UserError(f"{names[k]}: n_media = 0; add media to the section")
        if s.table.model != ref.table.model:
            refuse(k, "contact model", s.table.model, ref.table.model,
                   "one force computes every section with one set of laws: batch only sections "
                   "of one contact model")
        if not np.array_equal(s.gravity, ref.gravity):
            refuse(k, "gravity (mm/ms^2)", s.gravity.tolist(), ref.gravity.tolist())
        for field in ("drag_linear", "drag_angular", "time"):
            if getattr(s, field) != getattr(ref, field):
                refuse(k, field, getattr(s, field), getattr(ref, field))
        mine = sorted(set(_law_key(m) for m in s.motions))
        theirs = sorted(set(_law_key(m) for m in ref.motions))
        if mine != theirs:
            refuse(k, "body motions", _describe_motions(mine), _describe_motions(theirs),
                   "batch only sections vibrated by the same regime")
    for field, values in (("time step dt (ms)", dt), ("integrator scheme", scheme)):
        if values is None:
            continue
        values = list(values)
        if len(values) != len(systems):
            raise ValueError(f"{field}: {len(values)} values for {len(systems)} sections")
        for k, v in enumerate(values):
            if v != values[0] if isinstance(v, str) else \
                    not math.isclose(v, values[0], rel_tol=TOLERANCE, abs_tol=0.0):
                mine, theirs = (v, values[0]) if isinstance(v, str) else \
                    (f"{v:.6g}", f"{values[0]:.6g}")
                refuse(k, field, mine, theirs, "one integrator steps every section: give every "
                       "scene the same integrator.time_step_ms (and scheme)")


def _same_table(a, b):
    if a.model != b.model or a.n_types != b.n_types:
        return False
    for field in TABLE_FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        if (x is None) != (y is None) or x is not None and not np.array_equal(x, y,
                                                                               equal_nan=True):
            return False
    return True


def merge_tables(tables):
    """One pair table for sections with their own tables: a block of types per distinct table.

    Sections with equal tables share a block. A pair of types of two blocks never meets (the
    sections do not interact); its entries repeat a pair of the lower block's own table (the row
    type with the column type clipped to the block), so that every entry is a valid parameter set
    and the table's ranges (shortest contact time, softest pair) are those of the sections.

    Parameters
    ----------
    tables : sequence of PairTable
        One per section, all of one contact model.

    Returns
    -------
    table : PairTable
    type_offsets : list of int
        Packed type = section type + type_offsets[k].
    """
    blocks, starts, type_offsets = [], [], []
    total = 0
    for t in tables:
        for block, start in zip(blocks, starts):
            if _same_table(t, block):
                type_offsets.append(start)
                break
        else:
            blocks.append(t)
            starts.append(total)
            type_offsets.append(total)
            total += t.n_types
    if len(blocks) == 1:
        return blocks[0], type_offsets
    merged = {}
    for field in TABLE_FIELDS:
        if any(getattr(b, field) is None for b in blocks):
            merged[field] = None
            continue
        out = np.empty((total, total))
        for i, (bi, si) in enumerate(zip(blocks, starts)):
            vi = np.asarray(getattr(bi, field), dtype=float)
            for j, (bj, sj) in enumerate(zip(blocks, starts)):
                if j < i:
                    continue
                cols = np.minimum(np.arange(bj.n_types), bi.n_types - 1)
                block = vi if i == j else vi[:, cols]
                out[si:si + bi.n_types, sj:sj + bj.n_types] = block
                out[sj:sj + bj.n_types, si:si + bi.n_types] = block.T
        merged[field] = out
    return dataclasses.replace(blocks[0], **merged), type_offsets


def _walls_box(system):
    """Bounding box of a section's boundary pseudo-particles over the whole motion, mm."""
    n = system.n_media
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for b in np.unique(system.body[n:]):
        law = system.motions[b]
        X = system.body_frame[n:][system.body[n:] == b]
        if law.rotates:
            c = np.asarray(law.centre, dtype=float)
            rho = float(np.max(np.linalg.norm(X - c, axis=1)))
            blo, bhi = c - rho, c + rho
        else:
            blo, bhi = X.min(axis=0), X.max(axis=0)
        # d(t) - d(0) of a harmonic of amplitude a spans [-2a, 2a]
        sweep = 2.0 * sum((np.abs(np.asarray(h.amplitude, dtype=float)) for h in law.translation),
                          np.zeros(2))
        lo, hi = np.minimum(lo, blo - sweep), np.maximum(hi, bhi + sweep)
    return lo, hi


def _cell_region(system):
    """Box a section's particles stay in while the escape guard holds, mm: (lo, hi)."""
    n = system.n_media
    lo, hi = _walls_box(system)
    r = system.radius[:n]
    margin = 0.5 * float(np.linalg.norm(hi - lo)) + 2.0 * float(r.max())
    media_lo = (system.positions[:n] - r[:, None]).min(axis=0)
    media_hi = (system.positions[:n] + r[:, None]).max(axis=0)
    return np.minimum(lo - margin, media_lo), np.maximum(hi + margin, media_hi)


def _search_reach(system, r_max):
    """Largest cutoff the contact search of ``system`` can use in a batch whose largest medium has
    radius ``r_max``, mm: the plugin's rule (:func:`vibro_openmm.plugin.default_cutoff`, which
    probes the contours with the batch's largest ball) at the largest design overlap; without the
    plugin a bound from the sphere radii, r + 2 R_b."""
    from .engine.builder import OVERLAP_BOUNDS
    try:
        from .plugin import default_cutoff
    except ImportError:
        rb = float(system.radius[system.n_media:].max())
        return 2.0 * r_max + 2.0 * rb
    largest = dataclasses.replace(system, radius=np.where(system.is_boundary, system.radius,
                                                          r_max))
    return max(2.0 * r_max, default_cutoff(largest, 0.999 * OVERLAP_BOUNDS[1] * r_max))


def _grid_shape(n, pitch):
    """Cells (nx, ny) for n sections that keep the grid's larger half-extent smallest."""
    best = None
    for nx in range(1, n + 1):
        ny = -(-n // nx)
        extent = max(nx * pitch[0], ny * pitch[1])
        if best is None or extent < best[0]:
            best = (extent, nx, ny)
    return best[1], best[2]


def pack_sections(systems, *, dt=None, scheme=None, names=None):
    """Pack sections of one regime into one system, far enough apart never to interact.

    Parameters
    ----------
    systems : sequence of DEMSystem
        Sections of one regime (same contact model, motion harmonics, gravity, drag, start
        time); each keeps its own pair table (:func:`merge_tables`).
    dt, scheme, names : optional
        Per-section time steps (ms) and integrator schemes to check, names for messages
        (:func:`check_batchable`).

    Returns
    -------
    packed : PackedSystem
        Media of every section first (in section order), then their boundary pseudo-particles;
        body and segment ids renumbered, positions, body frames and motion-law centres translated.
    layout : BatchLayout
    """
    systems = list(systems)
    check_batchable(systems, dt, scheme, names)
    r_max = max(float(s.radius[:s.n_media].max()) for s in systems)
    reach = max(_search_reach(s, r_max) for s in systems)
    regions = [_cell_region(s) for s in systems]
    size = np.max([hi - lo for lo, hi in regions], axis=0) + reach
    quantum = 2.0 ** math.floor(math.log2(float(size.max()) / QUANTUM_DIVISIONS))
    # a region's centre is rounded to the quantum: up to half a quantum off its cell's centre
    pitch = np.ceil((size + quantum) / (2.0 * quantum)) * 2.0 * quantum
    nx, ny = _grid_shape(len(systems), pitch)
    slots = []
    media_start = 0
    boundary_start = sum(s.n_media for s in systems)
    body_offset = segment_offset = 0
    for k, (s, (lo, hi)) in enumerate(zip(systems, regions)):
        i, j = k % nx, k // nx
        cell = np.array([(i - 0.5 * (nx - 1)) * pitch[0], (0.5 * (ny - 1) - j) * pitch[1]])
        centre = np.round(0.5 * (lo + hi) / quantum) * quantum
        offset = cell - centre
        slots.append(SectionSlot((media_start, media_start + s.n_media),
                                 (boundary_start, boundary_start + s.n_boundary),
                                 body_offset, len(s.motions), segment_offset, offset))
        media_start += s.n_media
        boundary_start += s.n_boundary
        body_offset += len(s.motions)
        segment_offset += int(s.segment[s.n_media:].max()) + 1
    layout = BatchLayout(systems, slots, (nx, ny), pitch, quantum)
    table, type_offsets = merge_tables([s.table for s in systems])
    for slot, t in zip(slots, type_offsets):
        slot.type_offset = t

    def stack(part, fn):
        return np.concatenate([fn(s, slot, np.arange(s.n_media) if part == "media" else
                                  np.arange(s.n_media, s.n_particles))
                               for s, slot in zip(systems, slots)])

    def column(name, shift=None):
        def get(s, slot, rows):
            value = getattr(s, name)[rows]
            return value if shift is None else value + shift(slot)
        return get

    offset = lambda slot: slot.offset  # noqa: E731
    arrays = {}
    for name, shift_media, shift_boundary in (
            ("positions", offset, offset), ("velocities", None, None), ("omega", None, None),
            ("radius", None, None), ("mass", None, None),
            ("type", lambda slot: slot.type_offset, lambda slot: slot.type_offset),
            ("is_boundary", None, None), ("body", None, lambda slot: slot.body_offset),
            ("segment", None, lambda slot: slot.segment_offset), ("body_frame", None, offset),
            ("normal_body", None, None)):
        arrays[name] = np.concatenate([stack("media", column(name, shift_media)),
                                       stack("boundary", column(name, shift_boundary))])
    motions = [dataclasses.replace(law, centre=tuple(np.asarray(law.centre, float) + slot.offset))
               for s, slot in zip(systems, slots) for law in s.motions]
    ref = systems[0]
    packed = PackedSystem(**arrays, motions=motions, table=table, gravity=ref.gravity,
                          drag_linear=ref.drag_linear, drag_angular=ref.drag_angular,
                          time=ref.time, layout=layout)
    return packed, layout


def split_events(events, layout):
    """Split a packed engine's contact events into each section's own numbering.

    Parameters
    ----------
    events : ndarray of EVENT_DTYPE
    layout : BatchLayout

    Returns
    -------
    list of ndarray of EVENT_DTYPE
        One per section, particle, body and segment ids of the section alone, in the given order.

    Raises
    ------
    ValueError
        An event whose body is not in its medium's section (two sections interacted: a bug).
    """
    events = np.asarray(events)
    which = layout.section_of_media(events["particle"]) if len(events) else np.zeros(0, int)
    out = []
    for k, slot in enumerate(layout.slots):
        ev = events[which == k].copy()
        local_body = ev["body"] - slot.body_offset
        if np.any((local_body < 0) | (local_body >= slot.n_bodies)):
            bad = ev[(local_body < 0) | (local_body >= slot.n_bodies)][0]
            raise ValueError(f"packed medium {int(bad['particle'])} of section {k} touched body "
                             f"{int(bad['body'])} of another section: the sections interacted")
        ev["particle"] -= slot.media[0]
        ev["body"] = local_body
        ev["segment"] -= slot.segment_offset
        out.append(ev)
    return out


def split_systems(layout, positions, velocities, omega, time):
    """The sections' own systems at a packed state.

    Parameters
    ----------
    layout : BatchLayout
    positions, velocities : ndarray (N+M, 2)
        Packed state, mm and m/s.
    omega : ndarray (N+M,)
        rad/ms.
    time : float
        ms.

    Returns
    -------
    list of DEMSystem
        Each section's system (as given to :func:`pack_sections`) with its media at the packed
        state moved back to its own frame and its boundary rows at ``time``.
    """
    out = []
    for k, (s, slot) in enumerate(zip(layout.systems, layout.slots)):
        n = s.n_media
        pos = layout.section_positions(k, positions)
        vel = layout.section_rows(k, velocities)
        omg = layout.section_rows(k, omega)
        p, v, w, _ = s.boundary_state(time)
        pos[n:], vel[n:], omg[n:] = p, v, w
        out.append(dataclasses.replace(s, positions=pos, velocities=vel, omega=omg,
                                       time=float(time)))
    return out


#: Significant bits of a stored position as the contact geometry sees it: float32 in single,
#: float32 plus OpenMM's float32 position correction in mixed (the plugin reads both, docs/gpu.md),
#: float64 in double (and on the Reference and CPU platforms).
POSITION_BITS = {"single": 24, "mixed": 48, "double": 53}


def position_resolution(coordinate, precision):
    """Rounding of a stored position of magnitude ``coordinate`` (mm): half its last place in
    ``precision`` (:data:`POSITION_BITS`), mm."""
    bits = POSITION_BITS.get(precision, 53)
    return 0.5 * 2.0 ** (math.floor(math.log2(max(coordinate, 1e-300))) + 1 - bits)


def check_precision(packed, layout, precision):
    """Refuse single precision where the batch's coordinates round positions by more than
    ``SINGLE_RESOLUTION_LIMIT`` of a head-on impact's overlap at the design speed.

    Returns
    -------
    (float, float)
        The largest coordinate and its resolution, mm.
    """
    from .engine.builder import OVERLAP_SAFETY, design_overlap
    coordinate = layout.max_coordinate
    resolution = position_resolution(coordinate, precision)
    overlap = design_overlap(packed) / OVERLAP_SAFETY
    if precision == "single" and resolution > SINGLE_RESOLUTION_LIMIT * overlap:
        raise UserError(f"--precision single: the batch's coordinates reach {coordinate:.4g} mm, "
                        f"where a float rounds positions by {resolution:.3g} mm, "
                        f"{resolution / overlap:.2%} of a typical impact overlap "
                        f"({overlap:.3g} mm; limit {SINGLE_RESOLUTION_LIMIT:.0%}); use "
                        "--precision mixed, or batch fewer or smaller sections")
    return coordinate, resolution


# ------------------------------------------------------------------------------------------------
# settling

def _needs_settling(section):
    run = section.scene.data["run"]
    return bool(run["settle"]) and section.placement.method != "explicit" and \
        section.system.n_media > 0


def settle_packed(sections, opts, scheme, dt, names=None):
    """Settle sections together in one engine, each stopped by its own rest criterion.

    The settling of :func:`vibro_openmm.job.run_job` (``job._settle``: moduli softened by
    ``run.settle_softening``, the time step scaled with the contact time, bodies at rest, media
    under gravity; :func:`vibro_openmm.loading.settle`'s criterion) for packed sections: the checks
    come every twentieth of the shortest free-fall time over the beds; a section is settled, and
    its state taken, when its media kinetic energy was below ``KE_FRACTION`` sum(m |g| R) at two
    consecutive checks and its own free-fall time has passed, or at its ``run.settle_max_ms``
    (default 30 free-fall times). Sections that do not settle (``run.settle`` false, explicit
    media) are returned as they are.

    Parameters
    ----------
    sections : sequence of Section
    opts : JobOptions
    scheme : str
    dt : float
        Vibration time step, ms.
    names : sequence of str, optional
        Section names for the messages.

    Returns
    -------
    list of (DEMSystem, dict or None)
        Each section's settled system (time 0) and its settle record, as ``job._settle`` returns.
    """
    from . import job as J
    from .loading import KE_FRACTION, measure_bed
    from .motion import MotionLaw

    sections = list(sections)
    names = list(names) if names is not None else [f"sections[{k}]" for k in range(len(sections))]
    out = [(s.system, None) for s in sections]
    todo = [k for k, s in enumerate(sections) if _needs_settling(s)]
    if not todo:
        return out
    runs = [sections[k].scene.data["run"] for k in todo]
    for k, run in zip(todo, runs):
        if run["settle_softening"] != runs[0]["settle_softening"]:
            raise UserError(f"{names[k]}: run.settle_softening = {run['settle_softening']} differs "
                            f"from {names[todo[0]]}'s {runs[0]['settle_softening']}; settle the "
                            "sections one by one (settle='each') or give them one softening")
    start = _time.perf_counter()
    systems = [sections[k].system for k in todo]
    packed, layout = pack_sections(systems, names=[names[k] for k in todo])
    softening = max(J.settle_softening(s, runs[0]["settle_softening"]) for s in systems)
    table = J.softened_table(packed.table, softening)
    soft_dt = dt * np.nanmin(table.contact_time) / np.nanmin(packed.table.contact_time)
    n = packed.n_media
    rest = dataclasses.replace(
        packed, table=table, motions=[MotionLaw() for _ in packed.motions],
        positions=np.vstack([packed.positions[:n], packed.body_frame[n:]]),
        velocities=np.vstack([packed.velocities[:n], np.zeros((packed.n_boundary, 2))]),
        omega=np.concatenate([packed.omega[:n], np.zeros(packed.n_boundary)]), time=0.0)
    g = float(np.linalg.norm(packed.gravity))
    if not g > 0:
        raise UserError("gravity is zero; settling needs gravity (default (0, -9.81e-3) mm/ms^2)")
    threshold, t_fall, max_time = [], [], []
    for s, run in zip(systems, runs):
        r = s.radius[:s.n_media]
        threshold.append(KE_FRACTION * float(np.sum(s.mass[:s.n_media] * g * r)))
        t_fall.append(float(np.sqrt(2.0 * (np.ptp(s.positions[:s.n_media, 1]) + 2.0 * r.max())
                                    / g)))
        max_time.append(30.0 * t_fall[-1] if run["settle_max_ms"] is None
                        else float(run["settle_max_ms"]))
    check = min(t_fall) / 20.0
    J._say(opts, {"phase": "settle", "sections": len(todo), "softening": softening,
                  "dt_ms": soft_dt, "max_ms": max(max_time)},
           f"settling {len(todo)} sections together ({n} media under gravity, bodies at rest, "
           f"moduli x {softening:g}, dt {soft_dt * 1e3:.3g} us)...")
    engine = J._make_engine(rest, scheme, soft_dt, opts)
    below = [0] * len(todo)
    taken = [None] * len(todo)
    while any(t is None for t in taken):
        left = max(m for m, t in zip(max_time, taken) if t is None) - engine.time
        if left <= 0.5 * engine.dt:  # run() rounds to whole steps
            break
        engine.run(min(check, left))
        x, v, w = engine.positions, engine.velocities, engine.omega
        for i, (s, slot) in enumerate(zip(systems, layout.slots)):
            if taken[i] is not None:
                continue
            rows = np.arange(*slot.media)
            m = s.mass[:s.n_media]
            ke = 0.5 * float(np.sum(m * np.sum(v[rows] ** 2, axis=1))) + \
                0.5 * float(np.sum(s.inertia[:s.n_media] * w[rows] ** 2))
            below[i] = below[i] + 1 if ke < threshold[i] else 0
            if below[i] >= 2 and engine.time >= t_fall[i] or \
                    max_time[i] - engine.time <= 0.5 * engine.dt:
                taken[i] = (x[rows] - slot.offset, v[rows].copy(), w[rows].copy(),
                            float(engine.time), below[i] >= 2)
    wall = _time.perf_counter() - start
    for i, k in enumerate(todo):
        s = systems[i]
        pos, vel, omg, t, settled = taken[i] if taken[i] is not None else (
            engine.positions[np.arange(*layout.slots[i].media)] - layout.slots[i].offset,
            engine.velocities[np.arange(*layout.slots[i].media)],
            engine.omega[np.arange(*layout.slots[i].media)], float(engine.time), False)
        nk = s.n_media
        bed = measure_bed(sections[k].bodies, pos, s.radius[:nk])
        system = dataclasses.replace(
            s, positions=np.vstack([pos, s.positions[nk:]]),
            velocities=np.vstack([vel, s.velocities[nk:]]),
            omega=np.concatenate([omg, s.omega[nk:]]), time=0.0)
        record = {"settled": bool(settled), "settle_time_ms": t, "settle_wall_s": float(wall),
                  "packing_fraction": float(bed.packing_fraction),
                  "fill_height_mm": float(bed.fill_height), "settle_batched": True}
        out[k] = (system, record)
    J._say(opts, {"phase": "settled", "sections": len(todo), "wall_s": wall,
                  "settled": [out[k][1]["settled"] for k in todo],
                  "time_ms": [out[k][1]["settle_time_ms"] for k in todo]},
           f"settled {len(todo)} sections in {wall:.0f} s: "
           + ", ".join(f"{out[k][1]['settle_time_ms']:.3g} ms"
                       + ("" if out[k][1]["settled"] else " (not at rest)") for k in todo))
    return out


# ------------------------------------------------------------------------------------------------
# the batched job

def _member_record(out_dirs, k, fingerprint, checkpoint):
    return {"members": [str(d) for d in out_dirs], "index": k, "fingerprint": fingerprint,
            "checkpoint": str(checkpoint), "version": __version__}


#: How :func:`run_batched` settles: each section alone (as its own run), or packed together.
SETTLE_MODES = ("each", "packed")


def run_batched(scenes, out_dirs, opts=None, *, settle="each"):
    """Run sections of one regime together in one engine; write each one's output directory.

    Each scene is checked and built as :func:`vibro_openmm.job.run_job` does (``prepare_job``) and
    settled alone (``settle="each"``: the same settled state as its own run) or together
    (``settle="packed"``, :func:`settle_packed`: one engine, each section stopped by its own rest
    criterion; statistically the same state, not the same numbers); then the settled sections are
    packed (:func:`pack_sections`) and vibrated together for the common duration in blocks (the same
    blocks as ``run_job`` where the scenes' output intervals agree); every block's events are
    split back to the sections' statistics. Each output directory gets what ``run_job`` writes
    (``scene.toml``, ``results.h5``, plots, ``summary.md``, ``trajectory.h5`` when asked) with
    the provenance attributes ``batch_size``, ``batch_index``, ``batch_members`` (the output
    directories, ``;``-separated), ``batch_offset_mm``, ``batch_max_coordinate_mm`` and
    ``batch_position_resolution_mm``; ``wall_time`` is the batch's. Instead of ``checkpoint.pkl``
    each directory holds ``batch.json`` (the batch's members) and the first one the batch
    checkpoint ``batch_checkpoint.pkl``: ``opts.resume`` continues the whole batch.

    Parameters
    ----------
    scenes : sequence of Scene
    out_dirs : sequence of str or Path
        One new (or empty) directory per scene; with ``opts.resume`` the batch's directories.
    opts : JobOptions, optional
        As for ``run_job``; ``opts.duration`` (or the scenes' common run.duration_ms) applies to
        all.
    settle : {"each", "packed"}
        Settle the sections one by one (default) or packed in one engine.

    Returns
    -------
    list of JobSummary
        In scene order.

    Raises
    ------
    UserError
        Anything ``run_job`` refuses, and sections that cannot be batched (:func:`check_batchable`:
        the field is named) or durations that differ.
    """
    from . import job as J
    from .engine.runner import GuardError
    from .trajectory import TrajectoryWriter

    opts = opts or J.JobOptions()
    if settle not in SETTLE_MODES:
        raise UserError(f"run_batched: settle = {settle!r}; use one of {', '.join(SETTLE_MODES)}")
    scenes, out_dirs = list(scenes), [Path(d) for d in out_dirs]
    if len(scenes) != len(out_dirs):
        raise UserError(f"run_batched: {len(scenes)} scenes but {len(out_dirs)} output "
                        "directories; give one directory per scene")
    if not scenes:
        raise UserError("run_batched: no scenes; give at least one scene to run")
    if len({d.resolve() for d in out_dirs}) != len(out_dirs):
        raise UserError("run_batched: output directories repeat; give each scene its own")
    jobs = [J.prepare_job(scene, d, opts, checkpoint_name=BATCH_MEMBER)
            for scene, d in zip(scenes, out_dirs)]
    names = [f"scene {k} ({scene.data['scene']['name']!r})" for k, scene in enumerate(scenes)]
    check_batchable([j["section"].system for j in jobs], dt=[j["dt"] for j in jobs],
                    scheme=[j["scheme"] for j in jobs], names=names)
    for k, j in enumerate(jobs):
        if j["duration"] != jobs[0]["duration"] or j["total_steps"] != jobs[0]["total_steps"]:
            raise UserError(f"{names[k]}: run.duration_ms = {j['duration']} ms differs from "
                            f"{names[0]}'s {jobs[0]['duration']} ms; batch only runs of one "
                            "duration (or give --duration)")
    scheme, dt, total = jobs[0]["scheme"], jobs[0]["dt"], jobs[0]["total_steps"]
    if opts.engine == "serial":
        precision = "double"
    else:
        from .engine.platforms import choose_platform
        precision = choose_platform(opts.platform, opts.precision)[2]
    fingerprint = hashlib.sha256(json.dumps([j["fingerprint"] for j in jobs]).encode()).hexdigest()
    ckpt_path = out_dirs[0] / BATCH_CHECKPOINT
    traj_every = [opts.trajectory_interval if opts.trajectory_interval is not None else
                  s.data["output"]["trajectory_interval_steps"] for s in scenes]
    field_every = [max(1, int(round(s.data["output"]["field_interval_ms"] / dt))) for s in scenes]
    keep_log = [s.data["output"]["event_log"] for s in scenes]
    interval = min(s.data["output"]["checkpoint_minutes"] for s in scenes) * 60.0
    wall_start = _time.perf_counter()

    if opts.resume:
        for k, d in enumerate(out_dirs):
            record = json.loads((d / BATCH_MEMBER).read_text())
            if record["fingerprint"] != fingerprint or record["index"] != k:
                raise UserError(f"--resume: {d / BATCH_MEMBER} belongs to another batch (other "
                                "scenes, their order or options); resume with the same ones")
        if not ckpt_path.is_file():
            raise UserError(f"--resume: no {BATCH_CHECKPOINT} in {str(out_dirs[0])!r}; the batch "
                            "stopped before its first checkpoint: run it again without --resume "
                            "in new directories")
        import pickle
        with open(ckpt_path, "rb") as handle:
            saved = pickle.load(handle)
        if saved["fingerprint"] != fingerprint:
            raise UserError(f"--resume: {ckpt_path} belongs to another batch; resume with the same "
                            "scenes, order and options")
        packed, layout = saved["system"], saved["system"].layout
        engine = J._make_engine(packed, scheme, dt, opts)
        engine.set_state(saved["engine"])
        members, done, wall_before = saved["sections"], saved["steps"], saved["wall_time"]
    else:
        # single precision far from the origin is refused before the settling, not after
        placed, placed_layout = pack_sections([j["section"].system for j in jobs], names=names)
        check_precision(placed, placed_layout, precision)
        if settle == "packed":
            settled = settle_packed([j["section"] for j in jobs], opts, scheme, dt, names)
        else:
            settled = [J._settle(j["section"], opts, scheme, dt) for j in jobs]
        packed, layout = pack_sections([s for s, _ in settled], dt=[dt] * len(jobs),
                                       scheme=[scheme] * len(jobs), names=names)
        engine = J._make_engine(packed, scheme, dt, opts)
        members = []
        for j, (system, settle_record) in zip(jobs, settled):
            stats, fields = J.job_statistics(j["section"], system, total, dt)
            members.append({"stats": stats, "fields": fields, "settle": settle_record,
                            "events": [], "trajectory_frames": 0})
        done, wall_before = 0, 0.0
    coordinate, resolution = check_precision(packed, layout, precision)
    if not opts.resume:
        for k, (scene, d) in enumerate(zip(scenes, out_dirs)):
            d.mkdir(parents=True, exist_ok=True)
            J._atomic_text(d / "scene.toml", scene.to_toml())
            J._atomic_text(d / BATCH_MEMBER,
                           json.dumps(_member_record(out_dirs, k, fingerprint, ckpt_path),
                                      indent=2))
    J._say(opts, {"phase": "batch", "sections": layout.n_sections, "grid": list(layout.grid),
                  "pitch_mm": layout.pitch.tolist(), "max_coordinate_mm": coordinate,
                  "position_resolution_mm": resolution},
           f"batch of {layout.n_sections} sections in one engine: grid {layout.grid[0]} x "
           f"{layout.grid[1]}, cells {layout.pitch[0]:g} x {layout.pitch[1]:g} mm, coordinates "
           f"up to {coordinate:.4g} mm (position resolution {resolution:.2g} mm)")
    systems = layout.systems
    trajs = []
    for k, (d, every) in enumerate(zip(out_dirs, traj_every)):
        trajs.append(TrajectoryWriter(d / "trajectory.h5", systems[k],
                                      keep_frames=members[k]["trajectory_frames"]
                                      if opts.resume else None) if every else None)
    last_ckpt = _time.perf_counter()
    progress = J._Progress(opts.progress, total, dt, done)

    def save():
        for m, traj in zip(members, trajs):
            if traj is not None:
                traj.flush()
                m["trajectory_frames"] = traj.frames
        J._atomic_pickle(ckpt_path, {
            "fingerprint": fingerprint, "system": packed, "engine": engine.get_state(),
            "sections": members, "steps": done,
            "wall_time": wall_before + _time.perf_counter() - wall_start, "version": __version__})

    def write_frames(every_ok):
        positions, angle, velocities = engine.positions, engine.angle, engine.velocities
        for k, traj in enumerate(trajs):
            if traj is not None and every_ok(k):
                traj.write(engine.time, layout.section_positions(k, positions),
                           layout.section_rows(k, angle)[:systems[k].n_media],
                           layout.section_rows(k, velocities))

    try:
        if done == 0:
            write_frames(lambda k: True)
        while done < total:
            stops = [total, done + J.MAX_BLOCK_STEPS]
            stops += [(done // f + 1) * f for f in field_every]
            stops += [(done // t + 1) * t for t in traj_every if t]
            steps = min(stops) - done
            try:
                engine.step(steps)
            except GuardError as error:
                ranges = ", ".join(f"{names[k]}: {s.media[0]}-{s.media[1] - 1}"
                                   for k, s in enumerate(layout.slots))
                raise GuardError(f"{error} (batched run; packed media of the sections: "
                                 f"{ranges})") from error
            done += steps
            events = engine.drain_events()
            per_section = split_events(events, layout)
            field_due = [done % f == 0 for f in field_every]
            if any(field_due):
                positions, velocities = engine.positions, engine.velocities
            for k, (m, ev) in enumerate(zip(members, per_section)):
                m["stats"].update(ev, engine.time)
                if keep_log[k] and len(ev):
                    m["events"].append(ev)
                if field_due[k]:
                    s, n = systems[k], systems[k].n_media
                    m["fields"].add(layout.section_positions(k, positions)[:n],
                                    layout.section_rows(k, velocities)[:n], s.mass[:n],
                                    s.radius[:n])
            if any(t and done % t == 0 for t in traj_every):
                write_frames(lambda k: traj_every[k] and done % traj_every[k] == 0)
            progress.update(done, len(events), engine.time)
            if _time.perf_counter() - last_ckpt > interval:
                save()
                last_ckpt = _time.perf_counter()
    finally:
        progress.close()
        save()

    wall = wall_before + _time.perf_counter() - wall_start
    from .events import concatenate_events
    summaries = []
    for k, (scene, d, m) in enumerate(zip(scenes, out_dirs, members)):
        provenance = J.engine_provenance(engine, opts, scheme, dt, done, wall, m["settle"])
        provenance.update({
            "batch_size": layout.n_sections, "batch_index": k,
            "batch_members": ";".join(str(x) for x in out_dirs),
            "batch_offset_mm": layout.slots[k].offset.tolist(),
            "batch_max_coordinate_mm": coordinate, "batch_position_resolution_mm": resolution})
        summaries.append(J.write_job_outputs(
            scene, d, systems[k], m["stats"], m["fields"],
            concatenate_events(m["events"]) if keep_log[k] else None, provenance))
    return summaries
