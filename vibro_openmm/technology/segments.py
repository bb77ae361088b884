"""Per-segment geometry of the boundary, as the technology statistics and the results file need it.

Units: mm. Produced from the geometry module's segments (or any arrays of the same meaning).
"""

from dataclasses import dataclass

import numpy as np

from ..errors import UserError


@dataclass
class SegmentTable:
    """Geometry of M boundary segments, one row per segment.

    Attributes
    ----------
    segment : ndarray of int (M,)
        Global segment id (the ``segment`` field of the contact events), unique.
    body : ndarray of int (M,)
        Body id of each segment.
    midpoint : ndarray (M, 2)
        Segment midpoint in the section plane (body frame at t = 0), mm.
    normal : ndarray (M, 2)
        Unit normal at the midpoint, pointing into the free space (towards the media).
    s : ndarray (M,)
        Arc-length position of the midpoint along its body's contour, mm.
    length : ndarray (M,)
        Segment length, mm (> 0).
    contour : ndarray of int (M,) or None
        Index of the segment's contour within its body (a part's outer contour and each hole);
        None where unknown.
    closed : ndarray of bool (M,) or None
        Whether the segment's contour is closed; None where unknown.
    """

    segment: np.ndarray
    body: np.ndarray
    midpoint: np.ndarray
    normal: np.ndarray
    s: np.ndarray
    length: np.ndarray
    contour: np.ndarray | None = None
    closed: np.ndarray | None = None

    def __post_init__(self):
        self.segment = np.asarray(self.segment, dtype=np.int64).reshape(-1)
        m = len(self.segment)
        self.body = np.asarray(self.body, dtype=np.int64).reshape(m)
        self.midpoint = np.asarray(self.midpoint, dtype=float).reshape(m, 2)
        self.normal = np.asarray(self.normal, dtype=float).reshape(m, 2)
        self.s = np.asarray(self.s, dtype=float).reshape(m)
        self.length = np.asarray(self.length, dtype=float).reshape(m)
        if self.contour is not None:
            self.contour = np.asarray(self.contour, dtype=np.int64).reshape(m)
        if self.closed is not None:
            self.closed = np.asarray(self.closed, dtype=bool).reshape(m)
        if len(np.unique(self.segment)) != m:
            raise UserError("segments: segment ids are not unique; give each segment its own id")
        if m and not np.all(self.length > 0):
            bad = float(self.length[~(self.length > 0)][0])
            raise UserError(f"segments: length = {bad} mm; every segment needs a positive length")

    @classmethod
    def from_segments(cls, segments):
        """Build the table from the geometry module's per-body ``Segments`` objects.

        Parameters
        ----------
        segments : iterable of vibro_openmm.geometry.segments.Segments
            Uses their body, contour, closed, segment, midpoint, normal, arc_position and length.
        """
        segments = list(segments)
        return cls(
            segment=np.concatenate([g.segment for g in segments]),
            body=np.concatenate([np.full(len(g.segment), g.body) for g in segments]),
            midpoint=np.concatenate([g.midpoint for g in segments]),
            normal=np.concatenate([g.normal for g in segments]),
            s=np.concatenate([g.arc_position for g in segments]),
            length=np.concatenate([g.length for g in segments]),
            contour=np.concatenate([g.contour for g in segments]),
            closed=np.concatenate([np.asarray(g.closed, bool)[g.contour] for g in segments]))

    def __len__(self):
        return len(self.segment)

    @property
    def bodies(self):
        """Sorted unique body ids."""
        return np.unique(self.body)

    def rows_of(self, segment_ids):
        """Row index of each global segment id.

        Raises
        ------
        ValueError
            If an id is not in the table.
        """
        order = np.argsort(self.segment, kind="stable")
        ids = np.asarray(segment_ids, dtype=np.int64)
        pos = np.searchsorted(self.segment[order], ids)
        pos = np.minimum(pos, max(len(order) - 1, 0))
        if len(order) == 0 or np.any(self.segment[order][pos] != ids):
            missing = ids[(len(order) == 0) | (self.segment[order][pos] != ids)]
            raise ValueError(f"events name segment ids not in the segment table: {missing[:5]}")
        return order[pos]
