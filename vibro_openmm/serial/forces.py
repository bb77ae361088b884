"""Force assembly of the serial engine: contact law per pair, scatter, body forces.

Every contact force comes from :func:`vibro_openmm.contact.pair_forces` (media pairs) and
:func:`vibro_openmm.contact.arc_pair_forces` (media on boundary arcs, docs/model.md 2a), the single
definition of the law (docs/model.md sections 2-5); this module only finds the candidate pairs and
sums. Units: mm, ms, g; N, N mm.
"""

from dataclasses import dataclass, fields

import numpy as np

from ..contact import PairForces, arc_pair_forces, pair_forces
from ..geometry.arcs import arc_contact
from .neighbours import NeighbourList

#: Default skin of the neighbour list as a fraction of the smallest media radius.
SKIN_FRACTION = 0.2


@dataclass
class Evaluation:
    """Forces of one configuration and the touching pairs behind them.

    Attributes
    ----------
    forces : ndarray (N+M, 2)
        N; media rows include gravity and drag, boundary rows only the contact reaction.
    torques : ndarray (N+M,)
        z torques, N mm.
    i, j : ndarray of int64
        Touching pairs (delta > 0), sorted by i * (N + M) + j (the neighbour list's order).
    pair : PairForces
        The law's output for those pairs.
    """

    forces: np.ndarray
    torques: np.ndarray
    i: np.ndarray
    j: np.ndarray
    pair: object


class ForceField:
    """Evaluates the forces of a :class:`~vibro_openmm.system.DEMSystem` at given states.

    Parameters
    ----------
    system : DEMSystem
    skin : float, optional
        Neighbour-list skin, mm; default ``SKIN_FRACTION`` times the smallest media radius.
    """

    def __init__(self, system, skin=None):
        self.system = system
        self.n_media = system.n_media
        self.n_total = system.n_particles
        n = self.n_media
        self.radius = system.radius
        self.type = system.type
        self.inv_mass = system.inv_mass
        self.mass = system.mass[:n]
        self.inertia = system.inertia[:n]
        self.gravity = system.gravity
        if skin is None:
            skin = SKIN_FRACTION * (self.radius[:n].min() if n else 1.0)
        self.neighbours = NeighbourList(self.radius, n, skin)
        self._static_for = None
        self.normals = np.zeros((self.n_total - n, 2))

    def contact_space(self, media_x, media_v, media_omega, boundary):
        """Positions, velocities and angular velocities (N+M) of a state, boundary rows at P_j.

        Parameters
        ----------
        media_x, media_v : ndarray (N, 2)
        media_omega : ndarray (N,)
        boundary : tuple
            (positions P_j, velocities, omega, normals) of the boundary rows, as
            :meth:`DEMSystem.boundary_state` returns them; the normals are kept for the next
            :meth:`evaluate`.
        """
        n = self.n_media
        x = np.empty((self.n_total, 2))
        v = np.empty((self.n_total, 2))
        w = np.empty(self.n_total)
        x[:n], v[:n], w[:n] = media_x, media_v, media_omega
        if self.n_total > n:
            p, vp, wb, self.normals = boundary
            x[n:], v[n:], w[n:] = p, vp, wb
        return x, v, w

    def _pair_constants(self, i, j):
        """Per-pair constants of the current candidate list (cached until the list is rebuilt)."""
        if self._static_for is not self.neighbours.i:
            r, inv_m, typ = self.radius, self.inv_mass, self.type
            media = j < self.n_media
            reach = r[i] + r[j]
            self._static_values = (np.flatnonzero(media), np.flatnonzero(~media), reach * reach,
                                   r[i], r[j], inv_m[i], inv_m[j], typ[i], typ[j])
            self._static_for = self.neighbours.i
        return self._static_values

    def evaluate(self, x, v, w, with_body_forces=True):
        """Forces and torques at a state of :meth:`contact_space`.

        Parameters
        ----------
        x, v : ndarray (N+M, 2)
        w : ndarray (N+M,)
        with_body_forces : bool
            Add gravity and drag to the media rows.

        Returns
        -------
        Evaluation
        """
        i, j = self.neighbours.update(x)
        media, arcs, reach2, r_i, r_j, im_i, im_j, t_i, t_j = self._pair_constants(i, j)
        d = x[i] - x[j]
        near = np.einsum("ij,ij->i", d, d) < reach2
        mm, mb = media[near[media]], arcs[near[arcs]]
        pm = pair_forces(self.system.table, d[mm, 0], d[mm, 1], v[i[mm], 0] - v[j[mm], 0],
                         v[i[mm], 1] - v[j[mm], 1], w[i[mm]], w[j[mm]], r_i[mm], r_j[mm],
                         im_i[mm], im_j[mm], t_i[mm], t_j[mm])
        s, n = self.system, self.n_media
        jb = j[mb]
        # the law only for the arcs that touch their ball
        touch = arc_contact(d[mb, 0], d[mb, 1], self.normals[jb - n, 0], self.normals[jb - n, 1],
                            s.curvature[jb], s.arc_start[jb], s.arc_end[jb], r_i[mb])[0]
        mb, jb = mb[touch], jb[touch]
        pb = arc_pair_forces(s.table, d[mb, 0], d[mb, 1], v[i[mb]], w[i[mb]], v[jb], w[jb],
                             self.normals[jb - n], s.curvature[jb], s.arc_start[jb], s.arc_end[jb],
                             r_i[mb],
                             im_i[mb], t_i[mb], t_j[mb])
        keep_m, keep_b = pm.delta > 0.0, pb.delta > 0.0
        rows = np.concatenate([mm[keep_m], mb[keep_b]])
        order = np.argsort(rows, kind="stable")
        pf = PairForces(**{f.name: np.concatenate([getattr(pm, f.name)[keep_m],
                                                   getattr(pb, f.name)[keep_b]])[order]
                           for f in fields(PairForces)})
        i, j = i[rows[order]], j[rows[order]]
        both = np.concatenate([i, j])
        size = self.n_total
        forces = np.zeros((size, 2))
        torques = np.zeros(size)
        if len(both):
            forces[:, 0] = np.bincount(both, np.concatenate([pf.fx, -pf.fx]), minlength=size)
            forces[:, 1] = np.bincount(both, np.concatenate([pf.fy, -pf.fy]), minlength=size)
            torques[:] = np.bincount(both, np.concatenate([pf.torque_i, pf.torque_j]), minlength=size)
        if with_body_forces:
            forces[:n] += self.mass[:, None] * (self.gravity - s.drag_linear * v[:n])
            if s.drag_angular:
                torques[:n] -= s.drag_angular * self.inertia * w[:n]
        return Evaluation(forces, torques, i, j, pf)


def compute_forces(system, positions, velocities, omega, t=0.0):
    """Full force and torque vector of one configuration (the reference for the other engines).

    Parameters
    ----------
    system : DEMSystem
    positions, velocities : array_like (N+M, 2)
        mm and m/s. Boundary rows hold the contour points P_j and the body velocity there, as
        stored by every engine; their normals are those at ``t``.
    omega : array_like (N+M,)
        rad/ms (boundary rows: the body's angular velocity).
    t : float
        Time, ms: sets the boundary normals n_j(t) = Rot(theta(t)) n_j^body.

    Returns
    -------
    forces : ndarray (N+M, 2)
        N: contact forces plus gravity and drag on media; boundary rows the contact reaction only.
    torques : ndarray (N+M,)
        z torques, N mm.
    """
    n = system.n_media
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 2)
    omega = np.asarray(omega, dtype=float).reshape(-1)
    field = ForceField(system)
    normals = system.boundary_state(t)[3] if system.n_boundary else None
    boundary = (positions[n:], velocities[n:], omega[n:], normals)
    x, v, w = field.contact_space(positions[:n], velocities[:n], omega[:n], boundary)
    ev = field.evaluate(x, v, w)
    return ev.forces, ev.torques
