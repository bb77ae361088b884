"""Placement: :func:`pack_sections` packs sections of one regime side by side into one
:class:`vibro_openmm.batch.layout.PackedSystem`, far enough apart never to interact.

Each section occupies a cell: its region (:func:`vibro_openmm.batch.region.cell_region`: its
walls' bounding box swept by the body motions, plus the escape guard's margin) plus the largest
cutoff of the contact search; cells touch, so two sections' particles are always more than a
cutoff apart while the guard holds. Cells lie on a grid centred on the origin, nearly square in
millimetres, so the coordinates stay as small as the batch allows; offsets are multiples of a power
of two (``BatchLayout.quantum``). The formulation is translation invariant (forces depend on
differences of positions; the motion laws are shifted with their centres), so a packed section
runs the same physics as alone, up to the rounding of the larger coordinates (docs/batch.md).

Units: mm.
"""

import dataclasses
import math

import numpy as np

from .compatibility import check_batchable
from .layout import BatchLayout, PackedSystem, SectionSlot
from .region import cell_region
from .tables import merge_tables

#: Cell sizes are rounded up to a multiple of 2^k with 2^k at most 1/QUANTUM_DIVISIONS of the cell.
QUANTUM_DIVISIONS = 16


def _search_reach(system, r_max):
    """Largest cutoff the contact search of ``system`` can use in a batch whose largest medium has
    radius ``r_max``, mm: the plugin's rule (:func:`vibro_openmm.plugin.default_cutoff`: 2 r_max or
    r_max plus the largest reach of the boundary arcs, docs/model.md 2a) for the system with every
    medium of radius r_max; without the plugin the same bound with a 5 % margin."""
    largest = dataclasses.replace(system, radius=np.where(system.is_boundary, system.radius,
                                                          r_max))
    try:
        from ..plugin import default_cutoff
    except ImportError:
        reach = float(largest.radius[largest.n_media:].max()) if largest.n_boundary else 0.0
        return 1.05 * max(2.0 * r_max, r_max + reach)
    return default_cutoff(largest)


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
    regions = [cell_region(s) for s in systems]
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
            ("normal_body", None, None), ("curvature", None, None), ("arc_start", None, None),
            ("arc_end", None, None)):
        arrays[name] = np.concatenate([stack("media", column(name, shift_media)),
                                       stack("boundary", column(name, shift_boundary))])
    motions = [dataclasses.replace(law, centre=tuple(np.asarray(law.centre, float) + slot.offset))
               for s, slot in zip(systems, slots) for law in s.motions]
    ref = systems[0]
    packed = PackedSystem(**arrays, motions=motions, table=table, gravity=ref.gravity,
                          drag_linear=ref.drag_linear, drag_angular=ref.drag_angular,
                          time=ref.time, layout=layout)
    return packed, layout
