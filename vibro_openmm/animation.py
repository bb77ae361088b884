"""``vibro-openmm animate RUN_DIR``: an animation of a run's section from its trajectory.

Each frame shows the media as discs of their radius, coloured by speed (m/s), and the boundary
pseudo-particles of every body as the body's contour where it is at that moment, the part's
segments coloured by the impact intensity of the run (W/mm^2, ``intensity`` of results.h5, or the
segments' ``energy_flux`` when the technology models did not run); the frame's simulated time is
in its title. The trajectory (``trajectory.h5``, written by ``vibro-openmm run --trajectory K``)
holds positions (mm), velocities (m/s) and radii (mm) per frame (docs/results.md).

Output: a GIF (Pillow, which matplotlib requires), or an MP4 where ``ffmpeg`` is on the PATH;
written to a temporary file and renamed, so a killed run leaves no half-written animation.
"""

import os
import shutil
from pathlib import Path

import numpy as np

from .errors import UserError

#: Output formats: name -> file suffix.
FORMATS = {"gif": ".gif", "mp4": ".mp4"}


def read_frames(path):
    """The frames of a trajectory file.

    Parameters
    ----------
    path : str or os.PathLike
        An MDTraj HDF5 trajectory written by :class:`vibro_openmm.trajectory.TrajectoryWriter`.

    Returns
    -------
    dict
        ``time`` (F,) ms, ``xy`` (F, N+M, 2) mm, ``velocity`` (F, N, 2) m/s and ``speed`` (F, N)
        m/s of the media, ``angle`` (F, N) rad, ``spin`` (F, N) rad/ms (None in a trajectory
        without ``/angular_velocity``), ``radius`` (N,) mm, ``n_media``, and per boundary particle
        ``body`` and ``segment`` (M,) ids.

    Raises
    ------
    UserError
        No such file, or a file without the datasets of a vibro-openmm trajectory.
    """
    import tables
    from .trajectory import ANGLE_DATASET, RADIUS_DATASET, SPIN_DATASET, check_plain_attributes
    from mdtraj.formats import HDF5TrajectoryFile
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise UserError(f"no trajectory {path!r}: run the scene with --trajectory K (a frame every "
                        "K steps) to write one")
    check_plain_attributes(path)     # before PyTables reads (and would unpickle) them
    with HDF5TrajectoryFile(path, mode="r") as f:
        top = f.topology
    media = [a.index for a in top.atoms if a.residue.name == "MED"]
    bnd = [a for a in top.atoms if a.residue.name == "BND"]
    n = len(media)
    with tables.open_file(path, mode="r") as h:
        root = h.root
        for name in ("coordinates", "time", "velocities", RADIUS_DATASET, ANGLE_DATASET):
            if name not in root:
                raise UserError(f"trajectory {path!r} has no /{name} dataset: it was not written "
                                "by this version of vibro-openmm; run the scene again with "
                                "--trajectory K")
        xy = np.asarray(root.coordinates[:, :, :2], dtype=float)
        velocity = np.asarray(root.velocities[:, :n, :2], dtype=float)
        spin = getattr(root, SPIN_DATASET)[:] if SPIN_DATASET in root else None
        out = {"time": np.asarray(root.time[:], dtype=float), "xy": xy, "velocity": velocity,
               "speed": np.hypot(velocity[..., 0], velocity[..., 1]),
               "angle": np.asarray(getattr(root, ANGLE_DATASET)[:], dtype=float),
               "spin": None if spin is None else np.asarray(spin, dtype=float),
               "radius": np.asarray(getattr(root, RADIUS_DATASET)[:n], dtype=float)}
    # boundary atoms: chain "body<id>", residue number segment id + 1 (trajectory.section_topology)
    out.update(n_media=n,
               body=np.array([int(a.residue.chain.chain_id[len("body"):]) for a in bnd], int),
               segment=np.array([int(a.residue.resSeq) - 1 for a in bnd], int))
    return out


def segment_colouring(results_path):
    """Per segment id the value the contour is coloured by, and its label and unit.

    Returns
    -------
    values : dict of int -> float
    label : str
    """
    from .results import read_results
    res = read_results(results_path)
    seg = res.segments
    column = "intensity" if "intensity" in seg else "energy_flux"
    unit = res.units.get(column, "")
    values = dict(zip(seg["segment"].astype(int).tolist(), np.asarray(seg[column], float)))
    name = "impact intensity" if column == "intensity" else "impact energy flux"
    return values, f"{name}, {unit}"


def contour_links(points, body, segment):
    """Pairs of boundary pseudo-particles drawn as the contour's pieces.

    Consecutive pseudo-particles of one body with consecutive segment ids are joined, and a body's
    last to its first where they lie no farther apart than 1.5 of its median link (a closed
    contour).

    Parameters
    ----------
    points : ndarray (M, 2)
        Positions, mm.
    body, segment : ndarray (M,)
        Body and segment ids.

    Returns
    -------
    ndarray (L, 2) of int
        Index pairs into ``points``; the first of a pair names the segment's colour.
    """
    first = np.flatnonzero((body[1:] == body[:-1]) & (np.abs(np.diff(segment)) == 1))
    links = [np.column_stack([first, first + 1])]
    for b in np.unique(body):
        rows = np.flatnonzero(body == b)
        inner = first[np.isin(first, rows)]
        if len(rows) > 2 and inner.size:
            step = np.median(np.linalg.norm(points[inner + 1] - points[inner], axis=1))
            if np.linalg.norm(points[rows[-1]] - points[rows[0]]) <= 1.5 * step:
                links.append([[rows[-1], rows[0]]])
    return np.vstack(links).astype(int)


class SectionAnimator:
    """Draws the frames of one run onto a matplotlib figure.

    Parameters
    ----------
    frames : dict
        From :func:`read_frames`.
    segment_values : dict of int -> float
        Colour value of each boundary segment (e.g. :func:`segment_colouring`); segments it lacks
        are drawn grey.
    segment_label : str
        Colour-bar label of the contour.
    speed_max : float, optional
        Top of the speed colour scale, m/s (default: the 99th percentile over all frames).
    """

    def __init__(self, frames, segment_values, segment_label, speed_max=None):
        from matplotlib import colormaps
        from matplotlib.collections import EllipseCollection, LineCollection
        from matplotlib.colors import Normalize
        from matplotlib.figure import Figure
        self.frames = frames
        n = frames["n_media"]
        self.fig = Figure(figsize=(8, 6), dpi=100)
        self.ax = ax = self.fig.add_subplot()
        xy = frames["xy"]
        lo, hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
        pad = 0.03 * max(hi - lo)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x, mm")
        ax.set_ylabel("y, mm")
        top = speed_max or float(np.percentile(frames["speed"], 99)) or 1.0
        self.speed_norm = Normalize(0.0, top)
        d = 2.0 * frames["radius"]
        self.media = EllipseCollection(d, d, np.zeros(n), units="xy", offsets=xy[0, :n],
                                       offset_transform=ax.transData, cmap="plasma",
                                       norm=self.speed_norm, linewidths=0)
        self.media.set_array(frames["speed"][0])
        ax.add_collection(self.media)
        self.fig.colorbar(self.media, ax=ax, label="media speed, m/s", orientation="horizontal",
                          fraction=0.05, pad=0.1)
        self._links = contour_links(frames["xy"][0, n:], frames["body"], frames["segment"])
        value = np.array([segment_values.get(int(s), np.nan)
                          for s in frames["segment"][self._links[:, 0]]])
        finite = value[np.isfinite(value)]
        self.contour = LineCollection(self._segments(0), linewidths=3.0,
                                      cmap=colormaps["viridis"].with_extremes(bad="0.6"),
                                      norm=Normalize(*(finite.min(), finite.max())
                                                     if finite.size else (0.0, 1.0)))
        self.contour.set_array(np.ma.masked_invalid(value))
        ax.add_collection(self.contour)
        self.fig.colorbar(self.contour, ax=ax, label=segment_label, fraction=0.04, pad=0.01)
        self.title = ax.set_title("")

    def _segments(self, k):
        p = self.frames["xy"][k, self.frames["n_media"]:]
        return np.stack([p[self._links[:, 0]], p[self._links[:, 1]]], axis=1)

    def draw(self, k):
        """Set the figure to frame ``k``; return the artists that changed."""
        n = self.frames["n_media"]
        self.media.set_offsets(self.frames["xy"][k, :n])
        self.media.set_array(self.frames["speed"][k])
        self.contour.set_segments(self._segments(k))
        self.title.set_text(f"t = {self.frames['time'][k]:.2f} ms")
        return self.media, self.contour, self.title


def choose_format(fmt, out):
    """The output format: ``fmt`` if given, else the suffix of ``out``, else mp4 where ffmpeg
    is found, else gif."""
    if fmt is None and out is not None and Path(out).suffix.lower() in (".gif", ".mp4"):
        fmt = Path(out).suffix.lower()[1:]
    if fmt is None:
        fmt = "mp4" if shutil.which("ffmpeg") else "gif"
    if fmt not in FORMATS:
        raise UserError(f"--format {fmt!r} is not known; use one of {', '.join(FORMATS)}")
    if fmt == "mp4" and not shutil.which("ffmpeg"):
        raise UserError("--format mp4 needs ffmpeg on the PATH; install it or use --format gif")
    return fmt


def animate(run_dir, out=None, fmt=None, fps=15, every=1, progress=True):
    """Write the animation of a run directory.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A directory of ``vibro-openmm run`` with ``trajectory.h5`` and ``results.h5``.
    out : str or os.PathLike, optional
        Output file (default ``RUN_DIR/animation.gif`` or ``.mp4``).
    fmt : {"gif", "mp4"}, optional
        Default: from ``out``'s suffix, else mp4 where ffmpeg is found, else gif.
    fps : float
        Frames per second of the animation.
    every : int
        Use every ``every``-th trajectory frame.
    progress : bool
        A progress bar (tqdm) over the frames.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from tqdm import tqdm
    run_dir = Path(run_dir)
    if not fps > 0:
        raise UserError(f"--fps {fps!r}: give a positive number of frames per second")
    if int(every) < 1:
        raise UserError(f"--every {every!r}: give a positive integer")
    fmt = choose_format(fmt, out)
    out = Path(out) if out is not None else run_dir / f"animation{FORMATS[fmt]}"
    frames = read_frames(run_dir / "trajectory.h5")
    results = run_dir / "results.h5"
    values, label = segment_colouring(results) if results.is_file() else \
        ({}, "impact intensity (no results.h5 yet)")
    keep = np.arange(0, len(frames["time"]), int(every))
    frames = dict(frames, time=frames["time"][keep], xy=frames["xy"][keep],
                  speed=frames["speed"][keep])
    anim = SectionAnimator(frames, values, label)
    writer = FFMpegWriter(fps=fps) if fmt == "mp4" else PillowWriter(fps=fps)
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with writer.saving(anim.fig, str(tmp), dpi=anim.fig.dpi):
            for k in tqdm(range(len(keep)), desc="frames", unit="frame", disable=not progress):
                anim.draw(k)
                writer.grab_frame()
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def register(subparsers):
    """Add the ``animate`` subcommand."""
    p = subparsers.add_parser("animate", help="animate a run's section from its trajectory",
                              description="an animation of a run's section from its trajectory")
    p.add_argument("run_dir", help="run directory with trajectory.h5 (run with --trajectory K)")
    p.add_argument("--out", help="output file (default RUN_DIR/animation.gif or .mp4)")
    p.add_argument("--format", choices=sorted(FORMATS), default=None,
                   help="gif or mp4 (default: from --out, else mp4 where ffmpeg is found)")
    p.add_argument("--fps", type=float, default=15.0, help="frames per second (default 15)")
    p.add_argument("--every", type=int, default=1, help="use every K-th trajectory frame")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_main)


def _main(args):
    path = animate(args.run_dir, args.out, args.format, args.fps, args.every,
                   progress=not args.quiet)
    print(f"animation: {path}")
    return 0
