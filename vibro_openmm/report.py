"""Plots and a markdown summary of results files; the ``vibro-openmm report`` subcommand.

``vibro-openmm report RESULTS.h5 [MORE.h5 ...] [--out DIR]`` writes PNG plots (circulation field,
the section with the part's contour coloured by each parameter, parameters along the arc length,
histograms, time series of rates; with two or more section files, each parameter interpolated onto
the part's 3-D surface between the section planes, and that surface triangulated with every
parameter as point data: ``part_surface.vtu``, ``part_surface.ply`` and its 3-D view
``part_surface.png``, :func:`part_surface_files`), ``summary.md`` with the problem areas, and
``report.html``: the same tables and text with every plot embedded (base64 data URIs), one page a
browser opens without a server. Both are written from one list of blocks (:func:`summary_blocks`).
Values are shown in display units (1/s, micrometres, minutes; see :data:`DISPLAY`). The 3-D maps
cover every contour of the part (outer and holes) in the files' section planes
(:func:`vibro_openmm.technology.sections.surface_maps`).
"""

import base64
import html
import mimetypes
import tomllib
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from . import atomic
from .errors import UserError
from .results import read_results
from .technology.batchmeans import ESTIMATES
from .technology.convergence import summary_line, widest_rows
from .technology.models import PROBLEM_BITS
from .technology.sections import surface_maps

#: column -> (label, factor from the stored unit, display unit).
DISPLAY = {
    "rate": ("impact rate", 1e3, "1/s"),
    "rate_density": ("impact rate per length", 1e3, "1/(s mm)"),
    "mean_v_n": ("mean normal impact speed", 1.0, "m/s"),
    "p90_v_n": ("90th percentile normal impact speed", 1.0, "m/s"),
    "mean_v_t": ("mean tangential impact speed", 1.0, "m/s"),
    "mean_angle": ("mean impact angle", 1.0, "deg"),
    "mean_f_max": ("mean peak force", 1.0, "N"),
    "mean_duration": ("mean contact duration", 1e3, "us"),
    "mean_energy": ("mean impact energy", 1.0, "mJ"),
    "energy_flux": ("impact energy flux", 1.0, "W/mm"),
    "slip_power_density": ("slip power", 1.0, "W/mm"),
    "coverage": ("coverage", 100.0, "%"),
    "time_to_coverage": ("time to full coverage", 1.0 / 6e4, "min"),
    "dent_depth": ("mean dent depth", 1e3, "um"),
    "dent_diameter": ("mean dent diameter", 1.0, "mm"),
    "ra": ("roughness Ra", 1e3, "um"),
    "residual_stress": ("surface residual stress", 1.0, "MPa"),
    "peak_residual_stress": ("peak residual stress", 1.0, "MPa"),
    "peak_residual_stress_depth": ("depth of the peak residual stress", 1.0, "mm"),
    "hardened_depth": ("hardened depth", 1.0, "mm"),
    "intensity": ("impact intensity", 1.0, "W/mm^2"),
    "removal_depth": ("metal removal", 1e3, "um"),
}

#: Columns plotted on the section, along the arc length and in 3-D (those present in the file).
PLOTTED = ("rate_density", "mean_v_n", "energy_flux", "coverage", "ra", "residual_stress",
           "hardened_depth", "removal_depth")

_HIST_LABELS = {"v_n": "normal impact speed", "v_t": "tangential impact speed",
                "angle": "impact angle", "f_max": "peak force", "duration": "contact duration",
                "energy": "impact energy"}


def _display_scale(res, column):
    """Label, factor to the displayed unit and displayed unit of a column."""
    return DISPLAY.get(column, (column, 1.0, res.units.get(column, "")))


def _display(res, column):
    label, factor, unit = _display_scale(res, column)
    return label, factor * np.asarray(res.segments[column], dtype=float), unit


def part_bodies(res):
    """Body ids whose role is "part" in the scene (all bodies if the scene names none)."""
    bodies = np.unique(res.segments["body"])
    try:
        doc = tomllib.loads(res.scene_toml)
    except tomllib.TOMLDecodeError:
        return bodies
    roles = [b.get("role") for b in doc.get("bodies", [])]
    parts = [i for i, role in enumerate(roles) if role == "part"]
    return np.array(parts) if parts else bodies


def body_name(res, body):
    """The scene's name of body ``body`` (its index), or "body N" where the scene gives none."""
    try:
        bodies = tomllib.loads(res.scene_toml).get("bodies", [])
    except tomllib.TOMLDecodeError:
        bodies = []
    name = bodies[int(body)].get("name") if 0 <= int(body) < len(bodies) else None
    return str(name) if name else f"body {int(body)}"


def _part_mask(res):
    return np.isin(res.segments["body"], part_bodies(res))


def peak_compressive(res, columns=None):
    """The most compressive peak residual stress below the surface over the confirmed part
    segments (at least :func:`min_impacts` impacts): ``{"stress": MPa, "depth": mm, "body": name,
    "segment": row}``, NaN and None where no confirmed segment has one. ``columns``: the
    technology columns (default those of ``res.segments``)."""
    segs = res.segments
    columns = segs if columns is None else columns
    confirmed = _part_mask(res) & (segs["count"] >= min_impacts(res))
    if "peak_residual_stress" not in columns:
        peak = np.full(len(segs["body"]), np.nan)
    else:
        peak = np.where(confirmed, np.asarray(columns["peak_residual_stress"], float), np.nan)
    if not np.isfinite(peak).any():
        return {"stress": float("nan"), "depth": float("nan"), "body": None, "segment": None}
    k = int(np.nanargmin(peak))
    return {"stress": float(peak[k]), "depth": float(columns["peak_residual_stress_depth"][k]),
            "body": str(segs["body"][k]), "segment": k}


def _target(res, name):
    value = res.technology.get(name, "")
    return None if value is None or value == "" else float(value)


#: Impacts from which a missed target is a confirmed problem, where a results file names none.
MIN_IMPACTS = 30


def min_impacts(res):
    """The impact count from which a segment's missed target is confirmed (technology attrs)."""
    value = res.technology.get("min_impacts", "")
    return MIN_IMPACTS if value == "" else int(value)


def problem_areas(res, confirmed=True):
    """Part segments that miss a target (coverage, intensity, residual stress).

    Parameters
    ----------
    res : Results
    confirmed : bool or None
        True: only segments with at least :func:`min_impacts` impacts (their estimates scatter
        by less than about 1/sqrt(count)); False: only those with fewer (unconfirmed: run
        longer); None: both.

    Returns
    -------
    list of dict
        segment, body, x, y, s (mm), count (impacts), missed (names) and the values of coverage,
        intensity and residual stress.
    """
    seg = res.segments
    if "problem" not in seg:
        return []
    rows = (seg["problem"] != 0) & _part_mask(res)
    if confirmed is not None:
        rows &= (seg["count"] >= min_impacts(res)) == confirmed
    rows = np.flatnonzero(rows)
    out = []
    for r in rows:
        missed = [name for bit, name in PROBLEM_BITS.items() if seg["problem"][r] & bit]
        out.append({"segment": int(seg["segment"][r]), "body": int(seg["body"][r]),
                    "x": float(seg["x"][r]), "y": float(seg["y"][r]), "s": float(seg["s"][r]),
                    "count": int(seg["count"][r]), "missed": missed, "coverage": float(seg["coverage"][r]),
                    "intensity": float(seg["intensity"][r]),
                    "residual_stress": float(seg["residual_stress"][r])})
    return out


def bin_values(res, column):
    """A column per arc-length bin of ``res.bins``, with its 95% interval where one is known.

    The batch-means estimates (rate, rate_density, mean_v_n, energy_flux) carry their own
    intervals; intensity is the energy flux over the section thickness, and coverage
    1 - exp(-J t_p) with J the bin's length-weighted dent-area flux, its interval from J scaled by
    the impact rate's relative interval (the dent area per impact taken as known). Any other
    column is the length-weighted mean of the bin's segments, without an interval.

    Returns
    -------
    value, low, high : ndarray (K,)
        In the column's stored unit; low and high NaN where no interval is known.
    """
    arc = res.bins["arc"]
    # every estimate is >= 0: the interval of a bin without impacts is [0, its Poisson bound]
    if column in ESTIMATES:
        v, hw = arc[column], arc[f"{column}_hw"]
        return v, np.maximum(v - hw, 0.0), v + hw
    if column == "intensity" and "section_thickness" in res.technology:
        b = float(res.technology["section_thickness"])
        v, hw = arc["energy_flux"] / b, arc["energy_flux_hw"] / b
        return v, np.maximum(v - hw, 0.0), v + hw
    seg = res.segments
    length = np.bincount(seg["bin"], weights=seg["length"], minlength=len(arc["body"]))

    def weighted(x):
        ok = np.isfinite(x)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.bincount(seg["bin"][ok], weights=(x * seg["length"])[ok],
                               minlength=len(length)) / np.bincount(
                seg["bin"][ok], weights=seg["length"][ok], minlength=len(length))

    if column == "coverage" and "dent_area_flux" in seg:
        t_p = float(res.technology["processing_time"])
        j = weighted(np.asarray(seg["dent_area_flux"], float))
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = arc["rate_hw"] / arc["rate"]
            cov = -np.expm1(-j * t_p)
            return (cov, -np.expm1(-np.maximum(j * (1 - rel), 0.0) * t_p),
                    -np.expm1(-j * (1 + rel) * t_p))
    v = weighted(np.asarray(seg[column], float))
    return v, np.full(len(v), np.nan), np.full(len(v), np.nan)


def bin_problem_areas(res):
    """Part bins whose 95% interval lies wholly below a target (coverage, intensity).

    A bin is flagged only where the upper end of its interval misses the target; a bin without an
    interval (fewer than two complete batches) is never flagged.

    Returns
    -------
    list of dict
        bin (row of ``res.bins["arc"]``), body, contour, s_lo, s_hi (mm), count (impacts), missed
        (names) and each missed column's value and upper bound (stored units).
    """
    if res.bins is None:
        return []
    arc = res.bins["arc"]
    part = np.isin(arc["body"], part_bodies(res))
    found = {}
    for name, column in (("coverage", "coverage"), ("intensity", "intensity")):
        target = _target(res, f"target_{name}")
        known = column in res.segments or (column == "intensity"
                                           and "section_thickness" in res.technology)
        if target is None or not known:
            continue
        value, _, high = bin_values(res, column)
        for k in np.flatnonzero(part & (high < target)):
            row = found.setdefault(int(k), {
                "bin": int(k), "body": int(arc["body"][k]), "contour": int(arc["contour"][k]),
                "s_lo": float(arc["s_lo"][k]), "s_hi": float(arc["s_hi"][k]),
                "count": int(arc["count"][k]), "missed": []})
            row["missed"].append(name)
            row[name], row[f"{name}_high"] = float(value[k]), float(high[k])
    return [found[k] for k in sorted(found)]


#: Legend text of the bins flagged as problem areas.
PROBLEM_LABEL = "problem area: 95% interval below the target"


def segment_lines(seg, rows):
    """The straight line of each segment: through its midpoint (x, y) along the tangent
    (-ny, nx), of its length; ``seg`` a segment table (mm), ``rows`` the rows to take.

    Returns
    -------
    ndarray (len(rows), 2, 2)
        Start and end point of each segment, mm, in the frame of ``seg``'s x and y.
    """
    mid = np.column_stack([seg["x"][rows], seg["y"][rows]])
    tangent = np.column_stack([-seg["ny"][rows], seg["nx"][rows]]) * 0.5 * seg["length"][rows, None]
    return np.stack([mid - tangent, mid + tangent], axis=1)


def _draw_boundary(ax, res, colour="0.4"):
    seg = res.segments
    ax.add_collection(LineCollection(segment_lines(seg, np.arange(len(seg["x"]))), colors=colour,
                                     linewidths=1.0))


def _frame(ax, res):
    seg = res.segments
    pad = 0.05 * max(np.ptp(seg["x"]), np.ptp(seg["y"]), 1.0)
    ax.set_xlim(seg["x"].min() - pad, seg["x"].max() + pad)
    ax.set_ylim(seg["y"].min() - pad, seg["y"].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")


#: Percentiles of the finite values that bound a section map's colour scale: one fast segment
#: or bin does not turn the rest into one colour; values outside take the end colours.
COLOUR_PERCENTILES = (1.0, 99.0)


def colour_norm(values):
    """The colour scale of a section map: the :data:`COLOUR_PERCENTILES` of the finite
    ``values`` ((0, 1) where none is finite), and the colour bar's note of it."""
    finite = np.asarray(values, float)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return Normalize(0, 1), ""
    lo, hi = np.percentile(finite, COLOUR_PERCENTILES)
    if hi <= lo:
        lo, hi = finite.min(), finite.max()
    clipped = finite.min() < lo or finite.max() > hi
    note = (f" (scale: {COLOUR_PERCENTILES[0]:g}th-{COLOUR_PERCENTILES[1]:g}th percentile)"
            if clipped else "")
    return Normalize(lo, hi), note


def contour_runs(seg, body):
    """The rows of body ``body``'s segments, one array per contour, each in order of s."""
    rows = np.flatnonzero(seg["body"] == body)
    contours = seg["contour"][rows] if "contour" in seg else np.zeros(len(rows), int)
    return [rows[contours == c][np.argsort(seg["s"][rows[contours == c]])]
            for c in np.unique(contours)]


def plot_section(res, column, path):
    """The section: the part's contour coloured by ``column`` (colour bar, units), problems marked.

    With arc-length bins the contour is a continuous band coloured by each bin's value
    (:func:`bin_values`) and the bins of :func:`bin_problem_areas` are outlined in red; without,
    each segment has its own colour and the confirmed problem segments are crossed.
    """
    if res.bins is not None:
        return _plot_section_bins(res, column, path)
    seg = res.segments
    label, value, unit = _display(res, column)
    part = np.flatnonzero(_part_mask(res))
    fig = Figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot()
    _draw_boundary(ax, res, "0.75")
    norm, note = colour_norm(value[part])
    lines = LineCollection(segment_lines(seg, part), array=value[part], cmap="viridis", norm=norm,
                           linewidths=4.0)
    ax.add_collection(lines)
    fig.colorbar(lines, ax=ax, label=f"{label}, {unit}{note}", extend="both" if note else "neither")
    probs = problem_areas(res)
    if probs:
        # small, thin marks: the colour of the contour under them must stay readable
        ax.plot([p["x"] for p in probs], [p["y"] for p in probs], "x", color="red", ms=3,
                mew=0.6, alpha=0.7, label="problem area")
        ax.legend(loc="best")
    _frame(ax, res)
    ax.set_title(label)
    fig.savefig(path, dpi=fig.dpi)
    return path


def _plot_section_bins(res, column, path):
    seg = res.segments
    label, factor, unit = _display_scale(res, column)
    value = factor * bin_values(res, column)[0]
    part = np.flatnonzero(_part_mask(res))
    fig = Figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot()
    _draw_boundary(ax, res, "0.75")
    bad = [p["bin"] for p in bin_problem_areas(res)]
    marked = part[np.isin(seg["bin"][part], bad)]
    if marked.size:
        ax.add_collection(LineCollection(segment_lines(seg, marked), colors="red",
                                         linewidths=9.0, label=PROBLEM_LABEL))
    shown = value[seg["bin"][part]]
    norm, note = colour_norm(shown)
    band = LineCollection(segment_lines(seg, part), array=shown,
                          cmap=colormaps["viridis"].with_extremes(bad="0.6"), norm=norm,
                          linewidths=5.0, capstyle="round")
    ax.add_collection(band)
    fig.colorbar(band, ax=ax, label=f"{label}, {unit}{note}", extend="both" if note else "neither")
    if marked.size:
        ax.legend(loc="best")
    _frame(ax, res)
    length = float(res.bins["attrs"]["bin_length"])
    ax.set_title(f"{label} (bins of {length:.3g} mm)")
    fig.savefig(path, dpi=fig.dpi)
    return path


def plot_along_arc(res, column, path):
    """``column`` against the arc length s, one line per part contour, problem areas marked.

    With arc-length bins: each bin's value (:func:`bin_values`) over its stretch of s and its 95%
    interval as a band, the bins of :func:`bin_problem_areas` shaded red; without, the
    per-segment values.
    """
    if res.bins is not None:
        return _plot_arc_bins(res, column, path)
    seg = res.segments
    label, value, unit = _display(res, column)
    fig = Figure(figsize=(8, 4), dpi=100)
    ax = fig.add_subplot()
    flagged = False
    for b in part_bodies(res):
        runs = contour_runs(seg, b)
        for c, rows in enumerate(runs):
            ax.plot(seg["s"][rows], value[rows], "-", label=body_name(res, b) +
                    (f", contour {c}" if len(runs) > 1 else ""))
            bad = rows[seg["problem"][rows] != 0] if "problem" in seg else rows[:0]
            if bad.size:
                ax.plot(seg["s"][bad], value[bad], "x", color="red",
                        label=None if flagged else "problem area")
                flagged = True
    ax.set_xlabel("arc length s, mm")
    ax.set_ylabel(f"{label}, {unit}")
    ax.legend()
    fig.savefig(path, dpi=fig.dpi)
    return path


def _plot_arc_bins(res, column, path):
    arc = res.bins["arc"]
    label, factor, unit = _display_scale(res, column)
    value, low, high = (factor * x for x in bin_values(res, column))
    bad = {p["bin"] for p in bin_problem_areas(res)}
    fig = Figure(figsize=(9, 4.5), dpi=100)
    ax = fig.add_subplot()
    flagged = False
    for b in part_bodies(res):
        for c in np.unique(arc["contour"][arc["body"] == b]):
            rows = np.flatnonzero((arc["body"] == b) & (arc["contour"] == c))
            rows = rows[np.argsort(arc["s_lo"][rows])]
            edges = np.append(arc["s_lo"][rows], arc["s_hi"][rows[-1]])
            line = ax.stairs(value[rows], edges, baseline=None, lw=1.5,
                             label=f"{body_name(res, b)}, contour {c}")
            if np.any(np.isfinite(low[rows])):
                ax.stairs(high[rows], edges, baseline=low[rows], fill=True, alpha=0.25,
                          color=line.get_edgecolor())
            for k in rows:
                if k in bad:
                    ax.axvspan(arc["s_lo"][k], arc["s_hi"][k], color="red", alpha=0.15,
                               lw=0, label=None if flagged else PROBLEM_LABEL)
                    flagged = True
    length = float(res.bins["attrs"]["bin_length"])
    batches = int(res.bins["attrs"]["complete_batches"])
    ax.set_title(f"{label}: bins of {length:.3g} mm, band: 95% interval from {batches} "
                 "vibration periods", fontsize=10)
    ax.set_xlabel("arc length s along the contour, mm")
    ax.set_ylabel(f"{label}, {unit}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)
    return path


def plot_fields(res, path):
    """Circulation field: mean media velocity (streamlines) over the packing fraction, in the
    frame the fields were averaged in (results files without a ``frame``: the lab's)."""
    f = res.fields
    fig = Figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot()
    x, y = f["x"], f["y"]
    im = ax.pcolormesh(x, y, f["packing_fraction"], cmap="Greys", shading="nearest")
    fig.colorbar(im, ax=ax, label="packing fraction")
    vel = np.ma.masked_invalid(f["velocity"])
    speed = np.ma.hypot(vel[..., 0], vel[..., 1])
    if speed.count() and speed.max() > 0:
        lines = ax.streamplot(x, y, vel[..., 0], vel[..., 1], color=speed, cmap="plasma",
                              density=1.2).lines
        fig.colorbar(lines, ax=ax, label="mean media speed, m/s")
    _draw_boundary(ax, res, "tab:blue")
    ax.set_aspect("equal")
    ax.set_title(f"media circulation, {f.get('frame', 'lab')} frame (Gaussian width "
                 f"{float(f['width']):g} mm)")
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")
    fig.savefig(path, dpi=fig.dpi)
    return path


def plot_histograms(res, path):
    """Distributions over the part's segments of the histogrammed impact quantities."""
    part = _part_mask(res)
    names = list(res.histograms)
    fig = Figure(figsize=(12, 7), dpi=100)
    for k, name in enumerate(names):
        h = res.histograms[name]
        ax = fig.add_subplot(2, (len(names) + 1) // 2, k + 1)
        counts = h["counts"][part].sum(axis=0)[1:-1]
        edges = h["edges"]
        ax.stairs(counts, edges, fill=True)
        if h["log"]:
            ax.set_xscale("log")
        nz = np.flatnonzero(counts)
        if nz.size:
            ax.set_xlim(edges[nz[0]], edges[nz[-1] + 1])
        ax.set_xlabel(f"{_HIST_LABELS.get(name, name)}, {h['unit']}")
        ax.set_ylabel("impacts")
    fig.suptitle("impacts on " + ", ".join(body_name(res, b) for b in part_bodies(res)))
    fig.tight_layout()
    fig.savefig(path, dpi=fig.dpi)
    return path


def plot_time_series(res, path):
    """Impact rate of each body against time."""
    ts = res.time_series
    fig = Figure(figsize=(8, 4), dpi=100)
    ax = fig.add_subplot()
    for b, rate in zip(ts["body"], ts["rate"]):
        ax.step(ts["t"], rate * 1e3, where="post", label=body_name(res, b))
    ax.set_xlabel("t, ms")
    ax.set_ylabel("impact rate, 1/s")
    ax.set_title("impact rate of each body")
    ax.legend()
    fig.savefig(path, dpi=fig.dpi)
    return path


def _full_range(values):
    """A colour scale over the whole range of the finite ``values`` ((0, 1) where none is)."""
    finite = np.asarray(values, float)
    finite = finite[np.isfinite(finite)]
    return Normalize(*(finite.min(), finite.max()) if finite.size else (0, 1))


def _finish_3d(fig, ax, span, norm, cmap, bar_label):
    """The part's true proportions (``span``: its extent in x, y, z, mm), the colour bar and
    the axis labels of a 3-D view."""
    ax.set_box_aspect(np.maximum(span, 0.05 * span.max()))
    fig.colorbar(ScalarMappable(norm, cmap), ax=ax, label=bar_label, shrink=0.7, pad=0.12)
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")
    ax.set_zlabel("z, mm")


def plot_surface_3d(maps, column, path, title):
    """``column`` on the part's surface between the section planes, every contour in one axes.

    Parameters
    ----------
    maps : list of dict
        Per part contour (the outer one and each hole), from
        :func:`~vibro_openmm.technology.sections.surface_maps`: ``points`` (K, n_u, 3) mm,
        ``column`` (K, n_u) in stored units, ``closed``.
    column : str
    path : str or Path
    title : str
        Title after the column's label.

    Returns
    -------
    path
    """
    label, factor, unit = DISPLAY.get(column, (column, 1.0, ""))
    norm = _full_range(np.concatenate([factor * np.ravel(m[column]) for m in maps]))
    cmap = colormaps["viridis"]
    fig = Figure(figsize=(8, 7), dpi=100)
    ax = fig.add_subplot(projection="3d")
    alpha = 0.6 if len(maps) > 1 else 1.0              # holes show through the outer surface
    for m in maps:
        pts, val = m["points"], factor * np.asarray(m[column], float)
        if m["closed"]:                                       # close the loop
            pts = np.concatenate([pts, pts[:, :1]], axis=1)
            val = np.concatenate([val, val[:, :1]], axis=1)
        face = 0.25 * (val[1:, 1:] + val[:-1, 1:] + val[1:, :-1] + val[:-1, :-1])
        ax.plot_surface(pts[..., 0], pts[..., 1], pts[..., 2],
                        facecolors=cmap(norm(face), alpha=alpha), shade=False, rstride=1,
                        cstride=1, linewidth=0)
    _finish_3d(fig, ax, np.ptp(np.concatenate([m["points"].reshape(-1, 3) for m in maps]), axis=0),
               norm, cmap, f"{label}, {unit}")
    ax.set_title(f"{label}, {title}")
    fig.savefig(path, dpi=fig.dpi)
    return path


def plot_part_surface(mesh, column, path, title):
    """A 3-D view of the part's triangulated surface (``part_surface.vtu``), each triangle
    coloured by the mean of ``column`` at its three vertices (grey where NaN), drawn off-screen
    (matplotlib's Agg canvas, 3-D axes) and written atomically as PNG.

    Parameters
    ----------
    mesh : meshio.Mesh
        From :func:`~vibro_openmm.technology.surface_mesh.surface_mesh`: points mm, one triangle
        block, ``column`` as point data in its stored unit.
    column : str
        Shown in display units (:data:`DISPLAY`).
    path : str or Path
    title : str
        Title after the column's label.

    Returns
    -------
    Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    label, factor, unit = DISPLAY.get(column, (column, 1.0, ""))
    tri = mesh.cells_dict["triangle"]
    val = factor * np.asarray(mesh.point_data[column], float)
    face = val[tri].mean(axis=1)
    norm = _full_range(face)
    cmap = colormaps["viridis"].with_extremes(bad="0.75")
    fig = Figure(figsize=(8, 7), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    pts = np.asarray(mesh.points, float)
    ax.add_collection3d(Poly3DCollection(pts[tri], facecolors=cmap(norm(face)), linewidths=0))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    _finish_3d(fig, ax, hi - lo, norm, cmap, f"{label}, {unit}")
    ax.set_title(f"{label} on the part's surface, {title}\n"
                 f"{len(pts)} vertices, {len(tri)} triangles")
    return atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=fig.dpi, format="png"))


def part_surface_files(maps, n_between, stem, title):
    """Write the part's surface of section maps: ``STEM.vtu``, ``STEM.ply``
    (:func:`~vibro_openmm.technology.surface_mesh.write_surface`) and ``STEM.png``, its 3-D view
    coloured by :func:`~vibro_openmm.technology.surface_mesh.plot_column`.

    Returns
    -------
    files : list of Path
        The ``.vtu`` and ``.ply``.
    view : Path or None
        The plot (None when the mesh has no parameter to colour by).
    """
    from .technology.surface_mesh import plot_column, surface_mesh, write_surface
    mesh = surface_mesh(maps, n_between)
    files = write_surface(mesh, stem)
    column = plot_column(mesh)
    if column is None:
        return files, None
    stem = Path(stem)
    return files, plot_part_surface(mesh, column, stem.with_name(f"{stem.name}.png"), title)


#: Samples along each contour and rows between two planes of the report's 3-D maps.
SURFACE_SAMPLES, SURFACE_ROWS = 200, 8


def _fmt(v, f="{:.4g}"):
    if v is None or not np.isfinite(v):
        return "-"
    return f.format(v + 0.0)          # + 0.0 turns -0 into 0


# The summary is a list of blocks, written as Markdown (summary.md, :func:`markdown_lines`) and as
# one self-contained HTML page (report.html, :func:`summary_html`):
#   ("h1", text), ("h2", text), ("p", text), ("table", header, rows), ("list", texts),
#   ("plots", paths)
# where a text is a str or a tuple of runs, each a str or ("code", str) or ("strong", str), and
# header and rows are lists of cell strings.


def technology_blocks(res):
    """The summary's table of technology parameters over the part's segments (summary blocks).

    Min, mean and max are over the *confirmed* part segments, those with at least
    :func:`min_impacts` impacts: a segment with a few impacts extrapolates to the processing time
    from a handful of events and scatters by about 1/sqrt(count) or more (docs/technology.md
    section 4.7), so its value is no extreme of the part. The extremes over all part segments
    are given beside them, labelled as such.
    """
    part = _part_mask(res)
    confirmed = part & (res.segments["count"] >= min_impacts(res))
    present = [c for c in DISPLAY if c in res.segments and c in
               ("coverage", "time_to_coverage", "ra", "residual_stress", "peak_residual_stress",
                "peak_residual_stress_depth", "hardened_depth", "removal_depth", "intensity")]
    if not present:
        return []
    rows = []
    for c in present:
        label, v, unit = _display(res, c)
        every = v[part][np.isfinite(v[part])]
        good = v[confirmed][np.isfinite(v[confirmed])]
        if every.size:
            ext = [_fmt(f(good)) if good.size else "-" for f in (np.min, np.mean, np.max)]
            rows.append([f"{label}, {unit}", *ext, _fmt(every.min()), _fmt(every.max())])
    return [("h2", "Technology over the part's segments"),
            ("p", f"Min, mean and max over the {int(confirmed.sum())} of {int(part.sum())} part "
                  f"segments with at least {min_impacts(res)} impacts (technology.min_impacts; "
                  "fewer impacts scatter too much to give an extreme); the last two columns take "
                  "every part segment."),
            ("table", ["parameter", "min", "mean", "max", "min, all segments",
                       "max, all segments"], rows)]


def technology_rows(res):
    """:func:`technology_blocks` as Markdown lines."""
    blocks = technology_blocks(res)
    return [""] + markdown_lines(blocks) if blocks else []


def bin_blocks(res):
    """The summary's part-level intervals and problem areas from the arc-length bins (summary
    blocks)."""
    attrs, part = res.bins["attrs"], res.bins["part"]
    batches = int(attrs["complete_batches"])
    rows = []
    for k in range(len(part["body"])):
        cells = [f"{_fmt(part[c][k] * f)} ± {_fmt(part[c + '_hw'][k] * f, '{:.2g}')}"
                 for c, f in (("rate", 1e3), ("mean_v_n", 1.0), ("energy_flux", 1.0))]
        rows.append([str(part["body"][k]), str(part["count"][k]), *cells])
    probs = bin_problem_areas(res)
    targets = {k: _target(res, f"target_{k}") for k in ("coverage", "intensity")}
    blocks = [("h2", "Part level, 95% intervals"),
              ("p", f"Batch means over {batches} complete vibration periods of "
                    f"{float(attrs['period']):.4g} ms from t = {float(attrs['t_start']):.4g} ms "
                    "(docs/technology.md section 2.2; '-': fewer than two periods)."),
              ("table", ["body", "impacts", "rate, 1/s", "mean v_n, m/s", "energy flux, W/mm"],
               rows),
              ("h2", "Problem areas"),
              ("p", "Targets: " + ", ".join(f"{k} {_fmt(v)}" for k, v in targets.items()) +
                    f" (coverage fraction, intensity W/mm^2). A bin of "
                    f"{float(attrs['bin_length']):.3g} mm of the part's contour is a problem area "
                    "where the upper end of its 95% interval is below the target; the residual "
                    "stress has no interval and flags no bin.")]
    if not probs:
        return blocks + [("p", "No part bin misses a target beyond its 95% interval.")]
    rows = []
    for q in probs:
        cov = f"{_fmt(100 * q['coverage'])} ({_fmt(100 * q['coverage_high'])})" \
            if "coverage" in q else "-"
        inten = f"{_fmt(q['intensity'])} ({_fmt(q['intensity_high'])})" if "intensity" in q else "-"
        rows.append([str(q["body"]), str(q["contour"]), f"{q['s_lo']:.1f} to {q['s_hi']:.1f}",
                     str(q["count"]), ", ".join(q["missed"]), cov, inten])
    return blocks + [("p", f"{len(probs)} part bins miss a target:"),
                     ("table", ["body", "contour", "s, mm", "impacts", "misses",
                                "coverage, % (upper)", "intensity, W/mm^2 (upper)"], rows)]


def bin_rows(res):
    """:func:`bin_blocks` as Markdown lines."""
    return [""] + markdown_lines(bin_blocks(res))


def convergence_blocks(provenance):
    """The summary's blocks on a run until converged: the stop, and per level and quantity the
    widest relative 95% half-width against the target."""
    rows = [[level, q, _fmt(100 * value, "{:.3g}"), "yes" if ok else "no"]
            for level, q, value, ok in widest_rows(provenance)]
    blocks = [("h2", "Convergence"),
              ("p", summary_line(provenance) + " (docs/technology.md section 8)."),
              ("table", ["level", "quantity", "widest 95% half-width, %", "converged"], rows)]
    unhit = int(provenance.get("unhit_part_bins", 0))
    if provenance["convergence_level"] == "bins" and unhit:
        blocks.append(("p", f"{unhit} part bins without an impact in the complete periods are "
                            "not checked."))
    return blocks


def convergence_rows(provenance):
    """:func:`convergence_blocks` as Markdown lines."""
    return markdown_lines(convergence_blocks(provenance))


def summary_blocks(results, paths, plots, notes=()):
    """The summary as blocks: provenance, per-body statistics, technology, problem areas, notes
    (such as why there is no 3-D map) and the plots."""
    blocks = []
    for res, path in zip(results, paths):
        path = Path(path)
        try:
            name = tomllib.loads(res.scene_toml).get("scene", {}).get("name", path.stem)
        except tomllib.TOMLDecodeError:
            name = path.stem
        p = res.provenance
        blocks += [("h1", (f"vibro-openmm report: {name} (", ("code", path.name), ")")),
                   ("table", ["program", "platform", "precision", "integrator", "dt, ms",
                              "simulated, ms", "wall, s"],
                    [[str(p.get("program_version", "?")), str(p["platform"]), str(p["precision"]),
                      str(p["integrator"]), _fmt(float(p["dt"])),
                      _fmt(float(p["simulated_time"])), _fmt(float(p["wall_time"]))]])]
        head = len(blocks)          # the headline goes right below the provenance
        if "convergence_target" in p:
            blocks += convergence_blocks(p)
        if "note" in res.technology:
            blocks.append(("p", (("strong", "Processing time is extrapolated:"),
                                 f" {res.technology['note']}.")))
        b = res.bodies
        carried = b.get("carried_contacts", np.zeros(len(b["body"]), int))
        speed = res.technology.get("min_speed", "")
        rows = [[str(b["body"][k]), str(b["count"][k]), str(carried[k]),
                 _fmt(b["rate"][k] * 1e3), _fmt(b["rate_density"][k] * 1e3),
                 _fmt(b["mean_v_n"][k]), _fmt(b["p90_v_n"][k]), _fmt(b["mean_energy"][k]),
                 _fmt(b["energy_flux"][k])] for k in range(len(b["body"]))]
        blocks += [("h2", "Impacts per body"),
                   ("p", "Impacts: contacts approaching at v_n >= "
                         f"{_fmt(float(speed)) if speed != '' else '?'} m/s "
                         "(technology.min_impact_speed_m_s). Carried: contacts already open when "
                         "the recording started (from settling; their approach was not seen), "
                         "counted apart, not as impacts."),
                   ("table", ["body", "impacts", "carried", "rate, 1/s", "rate, 1/(s mm)",
                              "mean v_n, m/s", "p90 v_n, m/s", "mean energy, mJ",
                              "energy flux, W/mm"], rows)]
        peak = peak_compressive(res)
        if peak["body"] is not None:
            blocks.insert(head, ("p", (("strong", "Peak compressive residual stress:"),
                                    f" {_fmt(peak['stress'])} MPa at {_fmt(peak['depth'], '{:.3g}')}"
                                    f" mm below the surface of {peak['body']} (the most "
                                    "compressive over the part segments with at least "
                                    f"{min_impacts(res)} impacts).")))
        blocks += technology_blocks(res)
        if res.bins is not None:
            blocks += bin_blocks(res)
            continue
        probs = problem_areas(res)
        unconfirmed = problem_areas(res, confirmed=False)
        targets = {k: _target(res, f"target_{k}") for k in ("coverage", "intensity",
                                                             "residual_stress")}
        blocks += [("h2", "Problem areas"),
                   ("p", "Targets: " + ", ".join(f"{k} {_fmt(v)}" for k, v in targets.items()) +
                         " (coverage fraction, intensity W/mm^2, compressive residual stress "
                         "MPa).")]
        if probs:
            rows = [[str(q["segment"]), str(q["body"]), f"{q['x']:.2f}", f"{q['y']:.2f}",
                     f"{q['s']:.2f}", str(q["count"]), ", ".join(q["missed"]),
                     _fmt(100 * q["coverage"]), _fmt(q["intensity"]), _fmt(q["residual_stress"])]
                    for q in probs]
            blocks += [("p", f"{len(probs)} part segments miss a target (each with at least "
                             f"{min_impacts(res)} impacts):"),
                       ("table", ["segment", "body", "x, mm", "y, mm", "s, mm", "impacts",
                                  "misses", "coverage, %", "intensity, W/mm^2",
                                  "residual stress, MPa"], rows)]
        else:
            blocks.append(("p", f"No part segment with at least {min_impacts(res)} impacts "
                                "misses a target."))
        if unconfirmed:
            blocks.append(("p", f"{len(unconfirmed)} more part segments miss a target on fewer "
                                f"than {min_impacts(res)} impacts (unconfirmed: their estimates "
                                "scatter by about 1/sqrt(impacts); a longer run confirms or "
                                "clears them)."))
    if notes:
        blocks += [("h2", "Notes"), ("list", list(notes))]
    return blocks + [("h2", "Plots"), ("plots", [Path(p) for p in plots])]


def _runs(text):
    return (text,) if isinstance(text, str) else tuple(text)


def _markdown_text(text):
    marks = {"code": "`{}`", "strong": "**{}**"}
    return "".join(r if isinstance(r, str) else marks[r[0]].format(r[1]) for r in _runs(text))


def _plain_text(text):
    return "".join(r if isinstance(r, str) else r[1] for r in _runs(text))


def markdown_lines(blocks):
    """Summary blocks as Markdown lines, each block followed by an empty line."""
    lines = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2"):
            lines.append(("# " if kind == "h1" else "## ") + _markdown_text(block[1]))
        elif kind == "p":
            lines.append(_markdown_text(block[1]))
        elif kind == "table":
            header, rows = block[1], block[2]
            lines += [f"| {' | '.join(header)} |", "| --- " * len(header) + "|"]
            lines += [f"| {' | '.join(row)} |" for row in rows]
        elif kind == "list":
            lines += [f"- {_markdown_text(t)}" for t in block[1]]
        elif kind == "plots":
            lines += [f"- [{p.name}]({p.name})" for p in block[1]]
        lines.append("")
    return lines


def summary_markdown(results, paths, plots, notes=()):
    """The markdown summary (summary.md) of :func:`summary_blocks`."""
    return "\n".join(markdown_lines(summary_blocks(results, paths, plots, notes)))


#: Style sheet of report.html.
HTML_STYLE = """body { font-family: sans-serif; max-width: 75em; margin: 1em auto; padding: 0 1em;
       color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.6em; text-align: right; }
th { background: #eee; }
td:first-child, th:first-child { text-align: left; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 100%; }
figcaption { font-size: 0.9em; color: #555; }"""


def _html_text(text):
    tags = {"code": "code", "strong": "strong"}
    return "".join(html.escape(r) if isinstance(r, str) else
                   f"<{tags[r[0]]}>{html.escape(r[1])}</{tags[r[0]]}>" for r in _runs(text))


def data_uri(path):
    """The file at ``path`` as a ``data:`` URI (base64; the MIME type from its suffix)."""
    mime = mimetypes.guess_type(str(path))[0] or "application/octet-stream"
    return f"data:{mime};base64,{base64.b64encode(Path(path).read_bytes()).decode('ascii')}"


def html_page(blocks):
    """Summary blocks as one self-contained HTML page: every picture embedded as a data URI, the
    style sheet inline, no script and no link to another file."""
    title = next((_plain_text(b[1]) for b in blocks if b[0] == "h1"), "vibro-openmm report")
    body = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "p"):
            body.append(f"<{kind}>{_html_text(block[1])}</{kind}>")
        elif kind == "table":
            head = "".join(f"<th>{html.escape(c)}</th>" for c in block[1])
            rows = "\n".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) +
                             "</tr>" for row in block[2])
            body.append(f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{rows}\n</tbody>\n"
                        "</table>")
        elif kind == "list":
            body.append("<ul>\n" + "\n".join(f"<li>{_html_text(t)}</li>" for t in block[1]) +
                        "\n</ul>")
        elif kind == "plots":
            body += [f'<figure><img src="{data_uri(p)}" alt="{html.escape(p.name)}">'
                     f"<figcaption>{html.escape(p.name)}</figcaption></figure>" for p in block[1]]
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{HTML_STYLE}\n</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def summary_html(results, paths, plots, notes=()):
    """The HTML report (report.html) of :func:`summary_blocks`: the tables and text of
    summary.md and every plot embedded."""
    return html_page(summary_blocks(results, paths, plots, notes))


def make_report(paths, out):
    """Write the plots, ``summary.md`` and ``report.html`` (the summary with every plot embedded)
    for one or more results files.

    Parameters
    ----------
    paths : list of str or Path
        Results files; two or more (sections of one part, in order) add the 3-D maps.
    out : str or Path
        Output directory (created).

    Returns
    -------
    list of Path
        The files written.
    """
    paths = [Path(p) for p in paths]
    results = [read_results(p) for p in paths]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plots = []
    for res, path in zip(results, paths):
        stem = path.stem if len(paths) > 1 else ""
        pre = f"{stem}_" if stem else ""
        if res.fields is not None:
            plots.append(plot_fields(res, out / f"{pre}circulation.png"))
        for c in PLOTTED:
            if c in res.segments:
                plots.append(plot_section(res, c, out / f"{pre}section_{c}.png"))
                plots.append(plot_along_arc(res, c, out / f"{pre}arc_{c}.png"))
        plots.append(plot_histograms(res, out / f"{pre}histograms.png"))
        if res.time_series is not None:
            plots.append(plot_time_series(res, out / f"{pre}rates.png"))
    notes = []
    meshes = []
    if len(results) > 1:
        from .technology.surface_mesh import surface_columns
        shown = [c for c in PLOTTED if all(c in r.segments for r in results)]
        cols = list(dict.fromkeys(shown + [c for c in surface_columns(results[0].segments)
                                           if all(c in r.segments for r in results)]))
        body = int(part_bodies(results[0])[0])
        try:
            maps = surface_maps(results, body, cols, SURFACE_SAMPLES, SURFACE_ROWS)
        except UserError as err:
            maps = None
            notes.append(f"no 3-D maps of body {body}: {err}")
        title = f"body {body} between {len(results)} sections"
        for c in shown if maps else []:
            plots.append(plot_surface_3d(maps, c, out / f"surface_{c}.png", title))
        if maps:
            meshes, view = part_surface_files(maps, SURFACE_ROWS, out / "part_surface", title)
            plots += [view] if view is not None else []
    summary, page = out / "summary.md", out / "report.html"
    atomic.write_text(summary, summary_markdown(results, paths, plots, notes))
    atomic.write_text(page, summary_html(results, paths, plots, notes))
    return [*plots, *meshes, summary, page]


def _run(args):
    out = args.out if args.out is not None else Path(args.results[0]).with_suffix("")
    files = make_report(args.results, out)
    print(f"wrote {len(files)} files to {out}")
    return 0


def register(subparsers):
    """Add the ``report`` subcommand."""
    p = subparsers.add_parser("report", help="plots, a markdown summary and an HTML page of "
                                             "results files",
                              description="plots, a Markdown summary and an HTML page of "
                                          "results files")
    p.add_argument("results", nargs="+", help="results files (.h5); several sections of one part "
                                              "in order give the 3-D maps")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: the first file's name without .h5)")
    p.set_defaults(func=_run)
