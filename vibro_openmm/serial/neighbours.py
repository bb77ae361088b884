"""Candidate contact pairs with a skin (Verlet list), built with :class:`scipy.spatial.cKDTree`.

Media particles are at their centres, boundary pseudo-particles at their contour points P_j with
their arcs' reach as radius (docs/model.md 2a), so that |r_i - P_j| < R_i + reach_j + skin holds for
every ball that may touch arc j before the list is rebuilt. Media-media pairs come from one tree of
the media, media-boundary pairs from one tree of the boundary points. Boundary-boundary pairs never
interact and are never listed. Units: mm.
"""

import numpy as np
from scipy.spatial import cKDTree


class NeighbourList:
    """Pairs (i, j) that may touch until some particle has moved more than ``skin / 2``.

    Parameters
    ----------
    radius : ndarray (N+M,)
        Radii, mm (boundary rows: the arc's reach).
    n_media : int
        N; rows N.. are boundary pseudo-particles.
    skin : float
        Extra search distance, mm.

    Attributes
    ----------
    i, j : ndarray of int64
        Candidate pairs sorted by the key ``i * (N + M) + j``; i < j, and i is always the medium
        of a media-boundary pair.
    builds : int
        Number of rebuilds so far.
    """

    def __init__(self, radius, n_media, skin):
        self.radius = np.asarray(radius, dtype=float)
        self.n_media = int(n_media)
        self.skin = float(skin)
        self.i = np.empty(0, dtype=np.int64)
        self.j = np.empty(0, dtype=np.int64)
        self.reference = None
        self.builds = 0

    def update(self, positions):
        """Rebuild the list if needed for ``positions`` (N+M, 2, contact space); return (i, j)."""
        if self.reference is None:
            self.build(positions)
        else:
            moved = positions - self.reference
            if np.max(np.einsum("ij,ij->i", moved, moved), initial=0.0) > 0.25 * self.skin ** 2:
                self.build(positions)
        return self.i, self.j

    def build(self, positions):
        """Build the pair list from scratch at ``positions`` (N+M, 2)."""
        n = self.n_media
        r = self.radius
        media = positions[:n]
        pieces_i, pieces_j = [], []
        tree = cKDTree(media) if n else None
        if n >= 2:
            pairs = tree.query_pairs(2.0 * r[:n].max() + self.skin, output_type="ndarray")
            pieces_i.append(pairs[:, 0].astype(np.int64))
            pieces_j.append(pairs[:, 1].astype(np.int64))
        if n and len(r) > n:
            rows = np.arange(n, len(r))
            found = tree.sparse_distance_matrix(cKDTree(positions[n:]),
                                                r[:n].max() + r[n:].max() + self.skin,
                                                output_type="ndarray")
            pieces_i.append(found["i"].astype(np.int64))
            pieces_j.append(rows[found["j"]].astype(np.int64))
        if pieces_i:
            i, j = np.concatenate(pieces_i), np.concatenate(pieces_j)
            d = positions[i] - positions[j]
            reach = r[i] + r[j] + self.skin
            keep = np.einsum("ij,ij->i", d, d) < reach * reach
            i, j = i[keep], j[keep]
            order = np.argsort(i * len(r) + j, kind="stable")
            self.i, self.j = i[order], j[order]
        self.reference = np.array(positions, dtype=float)
        self.builds += 1

    def get_state(self):
        """Copy of the list and its reference positions (for an exact resume)."""
        return {"i": self.i.copy(), "j": self.j.copy(), "builds": self.builds,
                "reference": None if self.reference is None else self.reference.copy()}

    def set_state(self, state):
        """Restore a state from :meth:`get_state`."""
        self.i, self.j = state["i"].copy(), state["j"].copy()
        self.builds = state["builds"]
        self.reference = None if state["reference"] is None else state["reference"].copy()
