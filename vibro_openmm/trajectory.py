"""Trajectories in the MDTraj HDF5 format, so that MDTraj and VMD open them.

Every particle (media, then boundary pseudo-particles) is one atom of an OpenMM Topology: media are
residues ``MED`` of element Fe, boundary pseudo-particles residues ``BND`` of one chain per body.
Coordinates are written unchanged, so the file's "nm" are mm and its "ps" are ms (the labels of
docs/design.md section 2; MDTraj's ``units`` attributes keep its names, and each dataset's
``true_units`` attribute and the file's ``length_unit`` and ``time_unit`` say mm and ms); velocities go into MDTraj's ``/velocities`` dataset (mm/ms = m/s; boundary
rows: the body's velocity there). The media's rotation angles (rad) go into the extra dataset
``/rotation_angle`` (frames, N), their angular velocities (rad/ms) into ``/angular_velocity``
(frames, N), the particle radii (mm; boundary rows: the pseudo-particles'
sphere radii) into ``/radius`` (N+M,), written once. A resumed run continues the file of the
interrupted one.

PyTables (under MDTraj) unpickles an attribute that looks like a pickle (a byte string ending in
``.``) as soon as it reads the node: :func:`check_plain_attributes` reads every attribute with h5py
first and refuses such a file, so a crafted trajectory runs no code when it is resumed or animated.
"""

import os

import numpy as np
import openmm.app as app
from mdtraj.formats import HDF5TrajectoryFile
from mdtraj.core.topology import Topology

from .errors import UserError

#: Name of the extra dataset with the media rotation angles.
ANGLE_DATASET = "rotation_angle"
#: Name of the extra dataset with the media angular velocities.
SPIN_DATASET = "angular_velocity"
#: Name of the extra dataset with the particle radii.
RADIUS_DATASET = "radius"


def section_topology(system):
    """An MDTraj Topology with one atom per particle of ``system`` (a DEMSystem)."""
    top = app.Topology()
    media = top.addChain("media")
    fe = app.Element.getBySymbol("Fe")
    for i in range(system.n_media):
        top.addAtom("B", fe, top.addResidue("MED", media, id=str(i + 1)))
    c = app.Element.getBySymbol("C")
    chains = {}
    for k in range(system.n_media, system.n_particles):
        body = int(system.body[k])
        if body not in chains:
            chains[body] = top.addChain(f"body{body}")
        top.addAtom("S", c, top.addResidue("BND", chains[body], id=str(system.segment[k] + 1)))
    return Topology.from_openmm(top)


class TrajectoryWriter:
    """Collect frames of a section and append them to an MDTraj HDF5 file on :meth:`flush`.

    The file is open only while :meth:`flush` writes, so a run killed between flushes leaves it
    complete up to the last flush (the job flushes before every checkpoint).

    Parameters
    ----------
    path : str or os.PathLike
    system : DEMSystem
        Defines the topology (written when the file is created).
    keep_frames : int, optional
        Continue an existing file (a resumed run), dropping its frames after the first
        ``keep_frames`` (those the checkpoint knew of); None starts a new file.
    """

    def __init__(self, path, system, keep_frames=None):
        self.path = os.fspath(path)
        self.n_media = system.n_media
        self._radius = np.asarray(system.radius, dtype=np.float32)
        self._topology = section_topology(system)
        if keep_frames is not None and os.path.exists(self.path):
            _truncate(self.path, keep_frames)
            self.frames = int(keep_frames)
            self._created = True
        else:
            self.frames = 0
            self._created = False
        self._buffer = []

    def write(self, time, positions, angles, velocities, omega):
        """Add one frame: ``time`` (ms), ``positions`` (N+M, 2) mm, media ``angles`` (N,) rad,
        ``velocities`` (N+M, 2) m/s, media angular velocities ``omega`` (N,) rad/ms (longer
        arrays: their first N rows)."""
        xyz = np.zeros((2, len(positions), 3), dtype=np.float32)
        xyz[0, :, :2] = positions
        xyz[1, :, :2] = velocities
        self._buffer.append((float(time), xyz, np.asarray(angles, dtype=np.float32)[: self.n_media],
                             np.asarray(omega, dtype=np.float32)[: self.n_media]))
        self.frames += 1

    def flush(self):
        """Append the collected frames, rotation angles and angular velocities to the file."""
        if not self._buffer and self._created:
            return
        f = HDF5TrajectoryFile(self.path, mode="a" if self._created else "w")
        try:
            if not self._created:
                f.topology = self._topology
                f.title = "vibro-openmm section (coordinates in mm, time in ms)"
            if self._buffer:
                f.write(coordinates=np.stack([b[1][0] for b in self._buffer]),
                        time=np.array([b[0] for b in self._buffer], dtype=np.float32),
                        velocities=np.stack([b[1][1] for b in self._buffer]))
                handle = f._handle
                _label_true_units(handle)
                if RADIUS_DATASET not in handle.root:
                    node = handle.create_array("/", RADIUS_DATASET, obj=self._radius)
                    node.attrs.units = "millimetres"
                for name, k, unit in ((ANGLE_DATASET, 2, "radians"),
                                      (SPIN_DATASET, 3, "radians/millisecond")):
                    block = np.stack([b[k] for b in self._buffer])
                    if name in handle.root:
                        handle.get_node("/", name).append(block)
                    else:
                        node = handle.create_earray("/", name, obj=block)
                        node.attrs.units = unit
        finally:
            f.close()
        self._created = True
        self._buffer = []


#: The units of MDTraj's datasets as written: MDTraj's own ``units`` attributes must stay
#: nanometers and picoseconds (MDTraj converts from them on reading), so the true ones go into
#: a ``true_units`` attribute of each dataset, and ``length_unit`` / ``time_unit`` of the file.
TRUE_UNITS = {"coordinates": "millimeters", "time": "milliseconds",
              "velocities": "millimeters/millisecond", "cell_lengths": "millimeters"}


def _label_true_units(handle):
    root = handle.root
    root._v_attrs.length_unit, root._v_attrs.time_unit = "mm", "ms"
    for name, unit in TRUE_UNITS.items():
        if name in root:
            handle.get_node("/", name).attrs.true_units = unit


def check_plain_attributes(path):
    """Refuse (UserError) an HDF5 file with an attribute PyTables would unpickle or could not
    read as plain data: a byte string ending in ``.`` (a pickle's last opcode), an object,
    opaque or variable-length byte value; numbers and other strings pass. Read with h5py, which
    never unpickles."""
    import h5py
    bad = []

    def check(name, obj):
        for key in obj.attrs:
            try:
                value = obj.attrs[key]
            except Exception:  # noqa: BLE001 - an attribute h5py cannot read is not plain
                bad.append((name, key))
                continue
            if isinstance(value, h5py.Empty):    # an empty string (PyTables' TITLE)
                continue
            values = value.ravel() if isinstance(value, np.ndarray) else [value]
            if isinstance(value, np.ndarray) and value.dtype.kind not in "biufcSU":
                bad.append((name, key))
                continue
            for v in values:
                if isinstance(v, (bytes, np.bytes_)) and bytes(v).rstrip(b"\0").endswith(b"."):
                    bad.append((name, key))
                elif not isinstance(v, (bytes, str, np.generic, int, float)) or \
                        isinstance(v, np.void):
                    bad.append((name, key))

    try:
        with h5py.File(path, "r") as f:
            check("/", f)
            f.visititems(check)
    except OSError as err:
        raise UserError(f"{os.fspath(path)!r} is not a readable HDF5 file ({err})") from None
    if bad:
        where = ", ".join(f"{n.rstrip('/')}/@{k}" for n, k in bad[:3])
        raise UserError(f"{os.fspath(path)!r} holds attributes that are not plain data ({where}: "
                        "PyTables would unpickle them); it was not written by vibro-openmm: "
                        "refused")


def _truncate(path, frames):
    import tables
    check_plain_attributes(path)
    with tables.open_file(path, mode="a") as handle:
        for name in ("coordinates", "time", "velocities", ANGLE_DATASET, SPIN_DATASET):
            if name in handle.root:
                node = handle.get_node("/", name)
                if node.nrows > frames:
                    node.truncate(frames)
