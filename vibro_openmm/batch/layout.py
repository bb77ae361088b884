"""Where packed sections lie: :class:`SectionSlot` per section, :class:`BatchLayout` for the batch,
and :class:`PackedSystem`, the packed DEMSystem whose escape guard checks each section against its
own walls.

Units: mm.
"""

import dataclasses

import numpy as np

from ..system import DEMSystem
from .region import cell_region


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

    def state(self):
        """The slot as plain numbers (checkpoints): rebuild with :meth:`from_state`."""
        return {"media": [int(i) for i in self.media], "boundary": [int(i) for i in self.boundary],
                "body_offset": int(self.body_offset), "n_bodies": int(self.n_bodies),
                "segment_offset": int(self.segment_offset), "offset": np.array(self.offset),
                "type_offset": int(self.type_offset)}

    @classmethod
    def from_state(cls, state):
        """The slot of a :meth:`state`."""
        return cls(media=tuple(int(i) for i in state["media"]),
                   boundary=tuple(int(i) for i in state["boundary"]),
                   body_offset=int(state["body_offset"]), n_bodies=int(state["n_bodies"]),
                   segment_offset=int(state["segment_offset"]),
                   offset=np.array(state["offset"]), type_offset=int(state["type_offset"]))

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

    def state(self):
        """The layout as plain data (checkpoints): the systems' and slots' states, the grid, pitch
        and quantum; rebuild with :meth:`from_state`."""
        return {"systems": [s.state() for s in self.systems],
                "slots": [s.state() for s in self.slots],
                "grid": [int(g) for g in self.grid], "pitch": np.array(self.pitch),
                "quantum": float(self.quantum)}

    @classmethod
    def from_state(cls, state):
        """The layout of a :meth:`state`."""
        return cls(systems=[DEMSystem.from_state(s) for s in state["systems"]],
                   slots=[SectionSlot.from_state(s) for s in state["slots"]],
                   grid=tuple(int(g) for g in state["grid"]), pitch=np.array(state["pitch"]),
                   quantum=float(state["quantum"]))

    @property
    def n_sections(self):
        """Number of sections."""
        return len(self.slots)

    @property
    def max_coordinate(self):
        """Largest |coordinate| a packed section reaches while its guard holds, mm."""
        return float(max(np.max(np.abs(cell_region(s)[k] + slot.offset))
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

    def state(self):
        """The packed system as plain data (DEMSystem.state and the layout's state, or None)."""
        out = super().state()
        out["layout"] = None if self.layout is None else self.layout.state()
        return out

    @classmethod
    def from_state(cls, state):
        """The packed system of a :meth:`state`."""
        layout = None if state["layout"] is None else BatchLayout.from_state(state["layout"])
        return super().from_state(state, layout=layout)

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
