"""The engine-independent description of one DEM section: particles, bodies, laws.

Every engine (the serial NumPy engine, the OpenMM System builder) consumes a :class:`DEMSystem`.
Media particles come first (indices 0..N-1), boundary pseudo-particles after (N..N+M-1).
Boundary pseudo-particles are arcs of the contour: their point P_j, body-frame normal, curvature and
half-length (docs/model.md 2a).
Units: mm, ms, g; velocities m/s; angular velocities rad/ms.
"""

from dataclasses import dataclass, field

import numpy as np

from .contact import PairTable
from .geometry.arcs import arc_reach
from .motion import MotionLaw


@dataclass
class DEMSystem:
    """One section: arrays over all N + M particles, the bodies' motion laws and the pair table.

    Attributes
    ----------
    positions, velocities : ndarray (N+M, 2)
        mm and m/s; boundary rows hold P_j and the body velocity at P_j at ``time``.
    omega : ndarray (N+M,)
        Angular velocities, rad/ms (boundary: the body's theta').
    radius : ndarray (N+M,)
        Media radius, mm; boundary rows: the arc's reach (every ball touching arc j has its centre
        within R + reach of P_j; set from the arc by :func:`~vibro_openmm.geometry.arcs.arc_reach`,
        whatever is given).
    mass : ndarray (N+M,)
        g; for boundary pseudo-particles a nominal finite value, infinite in every contact.
    type : ndarray of int (N+M,)
        Material index into the pair table.
    is_boundary : ndarray of bool (N+M,)
    body, segment : ndarray of int (N+M,)
        Body id and global segment id of boundary particles, -1 for media.
    body_frame, normal_body : ndarray (N+M, 2)
        Body-frame P_j and unit normal n_j (into the free space) of boundary particles; zeros for media.
    curvature : ndarray (N+M,)
        Boundary arcs' kappa_j, 1/mm (> 0 concave); zeros for media.
    arc_start, arc_end : ndarray (N+M, 4)
        Boundary arcs' joint lines (t_J, h_J, c_J, s_J) in each arc's frame (mm, mm, unit tangent;
        :mod:`~vibro_openmm.geometry.arcs`); zeros for media.
    motions : list of MotionLaw
        Indexed by body id.
    table : PairTable
    gravity : ndarray (2,)
        mm/ms^2 (default (0, -9.80665e-3)).
    drag_linear, drag_angular : float
        c_v and c_w, 1/ms.
    time : float
        Time of the state, ms.
    """

    positions: np.ndarray
    velocities: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    type: np.ndarray
    is_boundary: np.ndarray
    body: np.ndarray
    segment: np.ndarray
    body_frame: np.ndarray
    normal_body: np.ndarray
    motions: list
    table: PairTable
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, -9.80665e-3]))
    drag_linear: float = 0.0
    drag_angular: float = 0.0
    time: float = 0.0
    curvature: np.ndarray = None
    arc_start: np.ndarray = None
    arc_end: np.ndarray = None

    def __post_init__(self):
        n = len(self.radius)
        for name in ("positions", "velocities", "body_frame", "normal_body"):
            setattr(self, name, np.array(getattr(self, name), dtype=float).reshape(n, 2))
        boundary = np.array(self.is_boundary, dtype=bool).reshape(n)
        for name, shape in (("curvature", (n,)), ("arc_start", (n, 4)), ("arc_end", (n, 4))):
            if getattr(self, name) is None:
                if boundary.any():
                    raise ValueError(f"boundary pseudo-particles need their arcs' {name}")
                setattr(self, name, np.zeros(shape))
            setattr(self, name, np.array(getattr(self, name), dtype=float).reshape(shape))
        for name in ("omega", "radius", "mass"):
            setattr(self, name, np.array(getattr(self, name), dtype=float).reshape(n))
        for name in ("type", "body", "segment"):
            setattr(self, name, np.array(getattr(self, name), dtype=np.int64).reshape(n))
        self.is_boundary = np.array(self.is_boundary, dtype=bool).reshape(n)
        self.gravity = np.asarray(self.gravity, dtype=float).reshape(2)
        if boundary.any() and (~boundary).any():
            self.radius[boundary] = arc_reach(self.arc_start[boundary], self.arc_end[boundary],
                                              self.curvature[boundary], self.radius[~boundary].max())
        boundary = np.flatnonzero(self.is_boundary)
        if boundary.size and boundary[0] != n - boundary.size:
            raise ValueError("media particles must come before boundary pseudo-particles")
        if boundary.size and (self.body[boundary].min() < 0
                              or self.body[boundary].max() >= len(self.motions)):
            raise ValueError("every boundary particle needs a body id with a motion law")

    _ARRAYS = ("positions", "velocities", "omega", "radius", "mass", "type", "is_boundary", "body",
               "segment", "body_frame", "normal_body", "gravity", "curvature", "arc_start",
               "arc_end")

    def state(self):
        """The system as plain data (checkpoints): its arrays (copies), the motion laws' and the
        pair table's states and the numbers; rebuild with :meth:`from_state`."""
        out = {k: np.array(getattr(self, k)) for k in self._ARRAYS}
        out.update(motions=[law.to_state() for law in self.motions], table=self.table.to_state(),
                   drag_linear=float(self.drag_linear), drag_angular=float(self.drag_angular),
                   time=float(self.time))
        return out

    @classmethod
    def from_state(cls, state, **extra):
        """The system of a :meth:`state` (``extra``: the fields a subclass adds)."""
        return cls(**{k: state[k] for k in cls._ARRAYS},
                   motions=[MotionLaw.from_state(law) for law in state["motions"]],
                   table=PairTable.from_state(state["table"]),
                   drag_linear=float(state["drag_linear"]),
                   drag_angular=float(state["drag_angular"]), time=float(state["time"]), **extra)

    @property
    def n_particles(self):
        """N + M."""
        return len(self.radius)

    @property
    def n_media(self):
        """N, the number of media particles."""
        return int(np.count_nonzero(~self.is_boundary))

    @property
    def n_boundary(self):
        """M, the number of boundary pseudo-particles."""
        return int(np.count_nonzero(self.is_boundary))

    @property
    def inertia(self):
        """Moments of inertia 2/5 m R^2, g mm^2."""
        return 0.4 * self.mass * self.radius ** 2

    @property
    def inv_mass(self):
        """1/m for media, 0 for boundary pseudo-particles, 1/g."""
        return np.where(self.is_boundary, 0.0, 1.0 / self.mass)

    def boundary_state(self, t):
        """Kinematic state of the boundary pseudo-particles at time ``t`` (ms).

        Returns
        -------
        positions, velocities : ndarray (M, 2)
            P_j(t) and the body velocity there, mm and m/s.
        omega : ndarray (M,)
            The body's angular velocity, rad/ms.
        normals : ndarray (M, 2)
            n_j(t), the body-frame normal rotated with the body.
        """
        start = self.n_media
        body = self.body[start:]
        pos = np.empty((len(body), 2))
        vel = np.empty_like(pos)
        nrm = np.empty_like(pos)
        omg = np.empty(len(body))
        for b in np.unique(body):
            rows = np.flatnonzero(body == b)
            law: MotionLaw = self.motions[b]
            X = self.body_frame[start + rows]
            pos[rows] = law.position(X, t)
            vel[rows] = law.velocity(X, t)
            nrm[rows] = law.rotate(self.normal_body[start + rows], t)
            omg[rows] = law.angular_velocity(t)
        return pos, vel, omg, nrm

    def escaped_media(self, media_positions, t):
        """Indices of media farther than half the boundary's bounding-box diagonal outside it.

        Media that leave through the walls (a run blown up by a time step too large for the
        stiffness) end up there within a few steps; a lively bed never does. No boundary: none.
        """
        if not self.n_boundary:
            return np.zeros(0, dtype=int)
        walls = self.boundary_state(t)[0]
        lo, hi = walls.min(axis=0), walls.max(axis=0)
        margin = 0.5 * float(np.linalg.norm(hi - lo)) + 2.0 * float(self.radius[:self.n_media].max())
        pos = np.asarray(media_positions, dtype=float)
        out = np.any((pos < lo - margin) | (pos > hi + margin), axis=1)
        return np.flatnonzero(out)
