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

The writer keeps the file open with HDF5 file locking off (:class:`TrajectoryWriter`), so a reader
holding it open never stops the run; such a reader opens it with
``h5py.File(path, "r", locking=False)`` (required in the run's own process) and opens it again to
see the frames of later flushes.

PyTables (under MDTraj) unpickles an attribute that looks like a pickle (a byte string ending in
``.``) as soon as it reads the node: :func:`check_plain_attributes` reads every attribute with h5py
first and refuses such a file, so a crafted trajectory runs no code when it is animated; a resume
checks the file it continues the same way.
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

    The first :meth:`flush` creates the file with MDTraj (topology, title, the first frames, the
    extra datasets) and opens it again with h5py, HDF5 file locking off, for the writer's life:
    later flushes append to that handle and flush it to disk. Frames reach the file only at a
    flush (the job flushes before every checkpoint), so between flushes the file on disk is
    complete up to the last flush, and a run killed there leaves it so. With locking off, a reader
    holding the file open in another process, or in this one with ``locking=False``, never stops
    a flush (docs/results.md, "Reading a running trajectory"). :meth:`close` closes the file.

    Parameters
    ----------
    path : str or os.PathLike
    system : DEMSystem
        Defines the topology (written when the file is created).
    keep_frames : int, optional
        Continue an existing file (a resumed run), dropping its frames after the first
        ``keep_frames`` (those the checkpoint knew of); None starts a new file.

    Raises
    ------
    UserError
        ``keep_frames`` given and the existing file holds attributes that are not plain data
        (:func:`check_plain_attributes`), or cannot be opened for writing (not HDF5, or held
        open read-only by h5py in this process).
    """

    def __init__(self, path, system, keep_frames=None):
        self.path = os.fspath(path)
        self.n_media = system.n_media
        self._radius = np.asarray(system.radius, dtype=np.float32)
        self._topology = section_topology(system)
        self._file = None
        if keep_frames is not None and os.path.exists(self.path):
            self._file = _open_for_append(self.path)
            try:
                _refuse_unplain(self.path, self._file)
                _truncate(self._file, keep_frames)
            except BaseException:
                self.close()
                raise
            self.frames = int(keep_frames)
        else:
            self.frames = 0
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
        """Append the collected frames, rotation angles and angular velocities to the file (the
        first call creates it) and flush the file to disk."""
        if self._file is None:
            self._create()
            self._file = _open_for_append(self.path)
        elif self._buffer:
            for name, block in self._blocks().items():
                ds = self._file[name]
                start = ds.shape[0]
                ds.resize(start + len(block), axis=0)
                ds[start:] = block
            self._file.flush()
        self._buffer = []

    def close(self):
        """Close the file; frames written since the last :meth:`flush` are dropped, so the file
        ends at the last flush (the state the last checkpoint knows of)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def _blocks(self):
        """The collected frames as one block per dataset (zero frames where none)."""
        n, b = len(self._radius), self._buffer
        xyz = np.stack([f[1] for f in b]) if b else np.zeros((0, 2, n, 3), dtype=np.float32)
        return {"coordinates": xyz[:, 0], "time": np.array([f[0] for f in b], dtype=np.float32),
                "velocities": xyz[:, 1],
                ANGLE_DATASET: np.array([f[2] for f in b], dtype=np.float32).reshape(
                    len(b), self.n_media),
                SPIN_DATASET: np.array([f[3] for f in b], dtype=np.float32).reshape(
                    len(b), self.n_media)}

    def _create(self):
        blocks = self._blocks()
        f = HDF5TrajectoryFile(self.path, mode="w")
        try:
            f.topology = self._topology
            f.title = "vibro-openmm section (coordinates in mm, time in ms)"
            f.write(coordinates=blocks["coordinates"], time=blocks["time"],
                    velocities=blocks["velocities"])
            handle = f._handle
            _label_true_units(handle)
            node = handle.create_array("/", RADIUS_DATASET, obj=self._radius)
            node.attrs.units = "millimetres"
            for name, unit in ((ANGLE_DATASET, "radians"), (SPIN_DATASET, "radians/millisecond")):
                node = handle.create_earray("/", name, obj=blocks[name])
                node.attrs.units = unit
        finally:
            f.close()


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
    never unpickles, with HDF5 file locking off (as a reader of a running file opens it)."""
    import h5py
    try:
        with h5py.File(path, "r", locking=False) as f:
            _refuse_unplain(path, f)
    except OSError as err:
        raise UserError(f"{os.fspath(path)!r} is not a readable HDF5 file ({err})") from None


def _refuse_unplain(path, f):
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

    check("/", f)
    f.visititems(check)
    if bad:
        where = ", ".join(f"{n.rstrip('/')}/@{k}" for n, k in bad[:3])
        raise UserError(f"{os.fspath(path)!r} holds attributes that are not plain data ({where}: "
                        "PyTables would unpickle them); it was not written by vibro-openmm: "
                        "refused")


def _open_for_append(path):
    """The trajectory ``path`` open for writing with h5py, HDF5 file locking off."""
    import h5py
    try:
        return h5py.File(path, "r+", locking=False)
    except OSError as err:
        raise UserError(f"trajectory {os.fspath(path)!r} cannot be opened for writing ({err}); "
                        "it is not an HDF5 file, or h5py holds it open read-only in this process: "
                        "close it there before the run continues the file") from None


def _truncate(f, frames):
    for name in ("coordinates", "time", "velocities", ANGLE_DATASET, SPIN_DATASET):
        if name in f and f[name].shape[0] > frames:
            f[name].resize(frames, axis=0)
