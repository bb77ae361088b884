"""``vibro-openmm export RUN_DIR --vtk``: a finished run as a ParaView time series.

The run's trajectory (``trajectory.h5``, written by ``vibro-openmm run --trajectory K``) gives one
VTK unstructured grid (``.vtu``, written by meshio) per frame; a collection file (``.pvd``) lists
them with the frame's simulated time, so ParaView opens the whole run as one time series. Each
frame holds:

* the media, one vertex cell per ball at its centre (z = 0), with the point data ``radius`` (mm),
  ``velocity`` (m/s, a 3-vector with z = 0), ``speed`` (m/s), ``spin`` (the angular velocity about
  z, rad/ms), ``angle`` (the rotation angle, rad), ``material`` (the material index, see below) and
  ``body`` (-1);
* the boundaries, one line cell per segment of results.h5: the segment's straight line through
  its midpoint along the contour, of its length (the lines the report's section plots draw), moved
  to where the body's motion law (scene.toml) puts it at the frame's time. The segment's end points
  carry the point data ``velocity`` and ``speed`` of the body there, ``spin`` (the body's angular
  velocity), ``angle`` (the body's rotation angle), ``material`` (the body's) and ``body`` (its
  id), ``radius`` 0; the line cell carries every column of the per-segment table of results.h5
  (statistics and technology parameters, in the units of docs/results.md) and ``normal``, the
  segment's unit normal into the free space at that time (a 3-vector).

Cell data is defined on both kinds of cell: NaN (float columns) or -1 (integer columns) on the
media's vertex cells. ``material`` indexes the scene's materials: 0 the media's, then each body's
material in the order the bodies first name it. Lengths are mm and times ms throughout (the
``.pvd`` timesteps are the frames' simulated times, ms).

The frames are written into a temporary directory beside the output directory and renamed into
place when all are complete (:func:`vibro_openmm.atomic.directory`).

A run with ``output.vtk_interval_steps`` writes the same frames as it goes (:class:`VtkSeries`,
through :func:`vibro_openmm.job.run_vtk_series`), with the segment statistics so far on the line
cells (docs/results.md).
"""

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import UserError

#: Default output directory, in the run directory.
DEFAULT_DIR = "vtk"
#: Stem of the collection file and of the frame files (``section.pvd``, ``section_000000.vtu``).
STEM = "section"


@dataclass
class VtkExport:
    """What :func:`export_vtk` wrote.

    Attributes
    ----------
    directory : pathlib.Path
        The output directory.
    collection : pathlib.Path
        The ``.pvd`` file.
    frames : list of pathlib.Path
        The ``.vtu`` files, in time order.
    times : ndarray (F,)
        Their simulated times, ms.
    spin : bool
        Whether the media carry ``spin`` (a trajectory without ``/angular_velocity`` gives none).
    """

    directory: Path
    collection: Path
    frames: list
    times: np.ndarray
    spin: bool


def check_run_dir(run_dir):
    """The paths of a finished run's scene.toml, results.h5 and trajectory.h5.

    Raises
    ------
    UserError
        ``run_dir`` is not a run directory, the run has not finished, or it has no trajectory; the
        message names the missing file and how to get it.
    """
    run_dir = Path(run_dir)
    scene, results, trajectory = (run_dir / n for n in ("scene.toml", "results.h5",
                                                         "trajectory.h5"))
    if not run_dir.is_dir():
        raise UserError(f"run directory {str(run_dir)!r} "
                        f"{'is not a directory' if run_dir.exists() else 'does not exist'}; give "
                        "the --out directory of a finished vibro-openmm run")
    if not scene.is_file():
        raise UserError(f"{str(run_dir)!r} is not a run directory: it has no scene.toml; give the "
                        "--out directory of a finished vibro-openmm run")
    if not results.is_file():
        raise UserError(f"{str(run_dir)!r} has no results.h5: the run has not finished; finish it "
                        f"with vibro-openmm run {scene} --out {run_dir} --resume")
    if not trajectory.is_file():
        raise UserError(f"{str(run_dir)!r} has no trajectory.h5: the run wrote no trajectory; run "
                        "the scene again with --trajectory K (a frame every K steps)")
    return scene, results, trajectory


def boundary_materials(scene):
    """Material index of each body (``scene.material_names()`` order; the media are 0)."""
    names = scene.material_names()
    return np.array([names.index(b["material"]) for b in scene.data["bodies"]], dtype=np.int64)


class Boundaries:
    """The boundary segments of a section, moved by their bodies' motion laws: what every frame's
    line cells are made of.

    Parameters
    ----------
    segments : dict of ndarray
        A per-segment table with the geometry columns ``body``, ``x``, ``y``, ``nx``, ``ny`` and
        ``length`` in the section's frame at rest (results.h5's, :func:`~vibro_openmm.results.
        read_results`, or :meth:`~vibro_openmm.technology.stats.SegmentStatistics.segment_table`).
    motions : list of MotionLaw
        Per body id (``Scene.motion_laws``).
    body_material : ndarray of int
        Material index per body id (:func:`boundary_materials`).
    """

    def __init__(self, segments, motions, body_material):
        from .report import segment_lines
        self.body = np.asarray(segments["body"], dtype=np.int64)
        if len(self.body) and self.body.max() >= len(motions):
            raise UserError(f"the segment table names body {self.body.max()}, scene.toml has "
                            f"{len(motions)} bodies: the files come from different runs")
        m = len(self.body)
        self.motions = motions
        # body frame: the two end points of each segment (rows 2j, 2j + 1) and its normal
        self.ends = segment_lines(segments, np.arange(m)).reshape(2 * m, 2)
        self.normals = np.column_stack([segments["nx"], segments["ny"]]).astype(float)
        self.end_body = np.repeat(self.body, 2)
        self.end_material = np.asarray(body_material, dtype=np.int64)[self.end_body] if m else \
            np.zeros(0, np.int64)

    def __len__(self):
        return len(self.body)

    def state(self, t):
        """End points (2M, 2) mm, their velocities (2M, 2) m/s, the body's angular velocity and
        angle (2M,) rad/ms and rad, and the segment normals (M, 2) at time ``t`` (ms)."""
        pos, vel = np.empty_like(self.ends), np.empty_like(self.ends)
        omg, ang = np.empty(len(self.ends)), np.empty(len(self.ends))
        nrm = np.empty_like(self.normals)
        for b in np.unique(self.body):
            law = self.motions[b]
            ends, rows = self.end_body == b, self.body == b
            pos[ends] = law.position(self.ends[ends], t)
            vel[ends] = law.velocity(self.ends[ends], t)
            omg[ends] = law.angular_velocity(t)
            ang[ends] = law.angle(t)
            nrm[rows] = law.rotate(self.normals[rows], t)
        return pos, vel, omg, ang, nrm


#: Estimates of a segment's arc-length bin put on its line cell as ``bin_<name>`` (with
#: ``bin_<name>_hw``, the 95% half-width, where the bins have one).
BIN_COLUMNS = ("count", "rate_density", "mean_v_n", "energy_flux")


def bin_columns(res):
    """Per segment, its arc-length bin's estimates (docs/technology.md section 2.2):
    ``bin_<name>`` and ``bin_<name>_hw`` for the names of :data:`BIN_COLUMNS`, in the bins' units
    (count; 1/(ms mm); m/s; W/mm); empty where the results hold no bins.

    Parameters
    ----------
    res : vibro_openmm.results.Results

    Returns
    -------
    dict of ndarray (M,)
    """
    if not res.bins or "bin" not in res.segments:
        return {}
    arc, row = res.bins["arc"], np.asarray(res.segments["bin"], dtype=np.int64)
    out = {}
    for name in BIN_COLUMNS:
        for column in (name, f"{name}_hw"):
            if column in arc:
                out[f"bin_{column}"] = np.asarray(arc[column])[row]
    return out


def frame_mesh(boundaries, time, positions, velocities, angle, radius, spin=None, segments=None):
    """The meshio.Mesh of one frame of a section (the cells and data of the module's docstring).

    Parameters
    ----------
    boundaries : Boundaries
    time : float
        Simulated time, ms: where the bodies are.
    positions, velocities : array (N, 2)
        Media centres (mm) and velocities (m/s); longer arrays: their first N rows, N =
        ``len(radius)``.
    angle, radius : array (N,)
        Media rotation angles (rad) and radii (mm).
    spin : array (N,), optional
        Media angular velocities (rad/ms); None: no ``spin`` point data.
    segments : dict of ndarray, optional
        Columns put on the line cells, one value per row of ``boundaries`` (booleans as 0/1;
        NaN or -1 on the media's vertex cells); None: only ``normal``.
    """
    import meshio
    radius = np.asarray(radius, dtype=float)
    n = len(radius)
    pos, vel, omg, ang, nrm = boundaries.state(float(time))
    zeros = np.zeros((n + len(pos), 1))
    points = np.hstack([np.vstack([np.asarray(positions, dtype=float)[:n], pos]), zeros])
    velocity = np.hstack([np.vstack([np.asarray(velocities, dtype=float)[:n], vel]), zeros])
    point_data = {
        "radius": np.r_[radius, np.zeros(len(pos))],
        "velocity": velocity,
        "speed": np.hypot(velocity[:, 0], velocity[:, 1]),
        "angle": np.r_[np.asarray(angle, dtype=float)[:n], ang],
        "material": np.r_[np.zeros(n, np.int64), boundaries.end_material],
        "body": np.r_[np.full(n, -1, np.int64), boundaries.end_body]}
    if spin is not None:
        point_data["spin"] = np.r_[np.asarray(spin, dtype=float)[:n], omg]
    cell_data = {}
    for name, column in (segments or {}).items():
        column = np.asarray(column)
        if column.dtype == bool:
            column = column.astype(np.int8)
        if np.issubdtype(column.dtype, np.integer):
            fill = np.full(n, -1, dtype=column.dtype)
        else:
            column = column.astype(float)
            fill = np.full(n, np.nan)
        cell_data[name] = [fill, column]
    cell_data["normal"] = [np.full((n, 3), np.nan), np.hstack([nrm, np.zeros((len(nrm), 1))])]
    lines = n + np.arange(2 * len(boundaries), dtype=np.int64).reshape(-1, 2)
    cells = [("vertex", np.arange(n, dtype=np.int64)[:, None]), ("line", lines)]
    return meshio.Mesh(points, cells, point_data=point_data, cell_data=cell_data)


def write_collection(path, entries):
    """Write a ParaView collection (``.pvd``) of ``entries``: (time, file name) pairs."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    collection = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(collection, "DataSet", timestep=repr(float(t)), group="", part="0",
                      file=str(name))
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def read_collection(path):
    """The (time, file name) entries of a ``.pvd`` collection, in file order."""
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def frame_name(index):
    """The file name of frame ``index`` of a series (``section_000000.vtu``)."""
    return f"{STEM}_{int(index):06d}.vtu"


class VtkSeries:
    """The ParaView time series a run writes while it goes on (``output.vtk_interval_steps``).

    Each :meth:`write` writes one frame (``section_NNNNNN.vtu``) and then rewrites the collection
    ``section.pvd`` over every frame so far, each file atomically (:func:`vibro_openmm.atomic.
    replacing`), so the directory holds a valid series at every moment: a run killed or
    interrupted leaves the frames up to the last one written.

    Parameters
    ----------
    directory : str or os.PathLike
        Made if missing.
    boundaries : Boundaries
    radius : array (N,)
        Media radii, mm.
    keep_frames : int, optional
        Continue the series of an interrupted run (``--resume``): keep its first ``keep_frames``
        entries (those its checkpoint knew of) and delete the frames written after them, which the
        resumed run writes again; None starts a new series (frames of an earlier one are
        deleted).
    """

    def __init__(self, directory, boundaries, radius, keep_frames=None):
        from . import atomic
        self.directory = Path(directory)
        self.collection = self.directory / f"{STEM}.pvd"
        self.boundaries, self.radius = boundaries, np.asarray(radius, dtype=float)
        self.directory.mkdir(parents=True, exist_ok=True)
        for tmp in self.directory.glob(".*.tmp"):          # left by a run killed mid-write
            atomic.remove_stale(self.directory / tmp.name[1:].rsplit(".", 2)[0])
        self.entries = []
        if keep_frames is not None and self.collection.is_file():
            self.entries = read_collection(self.collection)[:int(keep_frames)]
        kept = {name for _, name in self.entries}
        for old in self.directory.glob(f"{STEM}_*.vtu"):
            if old.name not in kept:
                old.unlink()
        self._write_collection()

    @property
    def frames(self):
        """The number of frames in the series."""
        return len(self.entries)

    def _write_collection(self):
        from . import atomic
        with atomic.replacing(self.collection) as tmp:
            write_collection(tmp, self.entries)

    def write(self, time, positions, velocities, angle, spin=None, segments=None):
        """Add the frame at ``time`` (ms) of :func:`frame_mesh` (media arrays: their first N rows
        are taken) with the per-segment columns ``segments``, then rewrite the collection."""
        import meshio
        from . import atomic
        mesh = frame_mesh(self.boundaries, time, positions, velocities, angle, self.radius, spin,
                          segments)
        name = frame_name(len(self.entries))
        with atomic.replacing(self.directory / name) as tmp:
            meshio.write(os.fspath(tmp), mesh, file_format="vtu")
        self.entries.append((float(time), name))
        self._write_collection()


def export_vtk(run_dir, out=None, every=1, progress=True):
    """Write the ParaView time series of a finished run.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A directory of ``vibro-openmm run`` with scene.toml, results.h5 and trajectory.h5.
    out : str or os.PathLike, optional
        Output directory (default ``RUN_DIR/vtk``); an existing one is replaced whole if it holds
        an earlier export (a ``section.pvd``) and refused otherwise.
    every : int
        Export every ``every``-th trajectory frame.
    progress : bool
        A progress bar (tqdm, on stderr) over the frames.

    Returns
    -------
    VtkExport

    Raises
    ------
    UserError
        Not a finished run with a trajectory, or an output directory that holds other files;
        nothing is written.
    """
    import meshio
    from tqdm import tqdm
    from . import atomic
    from .animation import read_frames
    from .results import read_results
    from .scene import load_scene
    if int(every) != every or int(every) < 1:
        raise UserError(f"--every {every!r}: give a positive integer")
    scene_path, results_path, trajectory_path = check_run_dir(run_dir)
    out = Path(out) if out is not None else Path(run_dir) / DEFAULT_DIR
    if out.exists() and (not out.is_dir() or
                         (any(out.iterdir()) and not (out / f"{STEM}.pvd").is_file())):
        raise UserError(f"--out {str(out)!r} exists and holds no earlier export ({STEM}.pvd); "
                        "choose a new directory")
    scene = load_scene(scene_path)
    frames = read_frames(trajectory_path)
    res = read_results(results_path)
    if not np.array_equal(np.sort(np.asarray(res.segments["segment"], dtype=np.int64)),
                          np.sort(frames["segment"])):
        raise UserError("trajectory.h5 and results.h5 describe different boundary segments: "
                        "they come from different runs; export a directory that one run wrote")
    boundaries = Boundaries(res.segments, scene.motion_laws(), boundary_materials(scene))
    bins = bin_columns(res)
    keep = np.arange(0, len(frames["time"]), int(every))
    names = [frame_name(j) for j in range(len(keep))]
    with atomic.directory(out) as tmp:
        for j in tqdm(range(len(keep)), desc="vtk frames", unit="frame", disable=not progress):
            k = keep[j]
            mesh = frame_mesh(boundaries, frames["time"][k], frames["xy"][k], frames["velocity"][k],
                              frames["angle"][k], frames["radius"],
                              None if frames["spin"] is None else frames["spin"][k],
                              {**res.segments, **bins})
            meshio.write(os.fspath(tmp / names[j]), mesh, file_format="vtu")
        write_collection(tmp / f"{STEM}.pvd", zip(frames["time"][keep], names))
    return VtkExport(out, out / f"{STEM}.pvd", [out / name for name in names],
                     frames["time"][keep], frames["spin"] is not None)


def register(subparsers):
    """Add the ``export`` subcommand."""
    p = subparsers.add_parser("export", help="export a finished run for other programs "
                                             "(--vtk: a ParaView time series)",
                              description="a finished run as a ParaView time series")
    p.add_argument("run_dir", help="run directory with trajectory.h5 (run with --trajectory K)")
    p.add_argument("--vtk", action="store_true",
                   help="write a ParaView time series: OUT/section.pvd over one .vtu per frame")
    p.add_argument("--out", help=f"output directory (default RUN_DIR/{DEFAULT_DIR})")
    p.add_argument("--every", type=int, default=1, help="export every K-th trajectory frame")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_main)


def _main(args):
    if not args.vtk:
        raise UserError("export: choose a format: --vtk (a ParaView time series)")
    done = export_vtk(args.run_dir, args.out, args.every, progress=not args.quiet)
    print(f"vtk: {done.collection} ({len(done.frames)} frames, "
          f"t = {done.times[0]:.4g} to {done.times[-1]:.4g} ms)" if len(done.frames) else
          f"vtk: {done.collection} (no frames)")
    if not done.spin:
        print("note: the trajectory has no /angular_velocity: the media carry no spin; run the "
              "scene again with --trajectory K to record it")
    return 0
