"""The HDF5 results file of one section run (schema: docs/results.md).

Written atomically: the file is built under a temporary name in the same directory, flushed to disk
and renamed over the target with ``os.replace``, so a run killed while writing leaves the previous
results file intact (and at worst a stale ``.NAME.PID.tmp`` file beside it).
Units: mm, ms, g, N, mJ, MPa, m/s; each dataset carries a ``unit`` attribute.
"""

import platform as _platform
import sys
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .atomic import h5_file
from .errors import UserError

#: Value of the root attribute ``format``.
FORMAT = "vibro-openmm-results"
#: Schema version (root attribute ``format_version``).
FORMAT_VERSION = 1

#: Provenance entries every results file must have (units: dt, simulated_time ms; wall_time s).
REQUIRED_PROVENANCE = ("platform", "precision", "integrator", "dt", "simulated_time", "wall_time")


@dataclass
class Results:
    """Everything a results file holds.

    Attributes
    ----------
    scene_toml : str
        The checked scene as TOML text.
    provenance : dict
        At least :data:`REQUIRED_PROVENANCE`; program and library versions, host and creation time
        are added on writing.
    segments, bodies : dict of ndarray
        Per-segment and per-body tables (columns of equal length); geometry columns of segments:
        segment, body, x, y, nx, ny, s, length.
    units : dict of str
        Unit of each column of ``segments`` and ``bodies`` ("" for counts and ids).
    histograms : dict
        name -> {"edges": (B+1,), "counts": (M, B+2) per segment (underflow, bins, overflow),
        "unit": str, "log": bool}.
    time_series : dict of ndarray or None
        t (T,) ms, body (B,), count, rate (1/ms), energy_rate (W), each (B, T).
    fields : dict or None
        From :meth:`vibro_openmm.technology.fields.FieldAverager.result`.
    events : ndarray of EVENT_DTYPE or None
        The raw event log (when asked for).
    technology : dict
        Scalar inputs of the technology models and notes (strings, numbers).
    bins : dict or None
        Arc-length bins (docs/technology.md section 2.2): ``arc`` (per bin: body, contour, closed,
        s_lo, s_hi, length, count and the estimates rate, rate_density, mean_v_n, energy_flux with
        their 95% half-widths ``<name>_hw``), ``part`` (the same estimates per body), ``units``
        (of their columns) and ``attrs`` (bin_length, mm; period and t_start, ms;
        complete_batches; confidence, a fraction). The segment table's column ``bin`` is each segment's row
        in ``arc``.
    section : dict
        The section plane in the part's 3-D frame: origin (3,), axis_x (3,), axis_y (3,), mm; a
        part's segment midpoint (x, y), its scene placement undone, is at
        origin + x axis_x + y axis_y (:mod:`vibro_openmm.technology.sections`).
    """

    scene_toml: str
    provenance: dict
    segments: dict
    units: dict
    bodies: dict = field(default_factory=dict)
    histograms: dict = field(default_factory=dict)
    time_series: dict | None = None
    fields: dict | None = None
    events: np.ndarray | None = None
    technology: dict = field(default_factory=dict)
    bins: dict | None = None
    section: dict = field(default_factory=lambda: {
        "origin": np.zeros(3), "axis_x": np.array([1.0, 0.0, 0.0]),
        "axis_y": np.array([0.0, 1.0, 0.0])})


def _auto_provenance():
    try:
        import openmm
        omm = openmm.__version__
    except ImportError:
        omm = "not installed"
    return {"program": "vibro-openmm", "program_version": __version__,
            "python": sys.version.split()[0], "numpy": np.__version__, "h5py": h5py.__version__,
            "openmm": omm, "host": _platform.node(), "os": _platform.platform(),
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def _write_table(group, table, units):
    for name, values in table.items():
        ds = group.create_dataset(name, data=np.asarray(values))
        ds.attrs["unit"] = units.get(name, "")


def _write_attrs(obj, values):
    for key, value in values.items():
        obj.attrs[key] = "" if value is None else value


def _write(f, res):
    missing = [k for k in REQUIRED_PROVENANCE if k not in res.provenance]
    if missing:
        raise ValueError(f"results provenance lacks {missing}")
    f.attrs["format"] = FORMAT
    f.attrs["format_version"] = FORMAT_VERSION
    f.create_dataset("scene", data=res.scene_toml, dtype=h5py.string_dtype())
    _write_attrs(f.create_group("provenance"), {**_auto_provenance(), **res.provenance})
    _write_attrs(f.create_group("section"), res.section)
    _write_table(f.create_group("segments"), res.segments, res.units)
    _write_table(f.create_group("bodies"), res.bodies, res.units)
    hist = f.create_group("histograms")
    for name, h in res.histograms.items():
        g = hist.create_group(name)
        g.create_dataset("edges", data=np.asarray(h["edges"]))
        g.create_dataset("counts", data=np.asarray(h["counts"]), compression="gzip")
        g.attrs["unit"], g.attrs["log"] = h["unit"], bool(h["log"])
    if res.time_series is not None:
        _write_table(f.create_group("time_series"), res.time_series,
                     {"t": "ms", "rate": "1/ms", "energy_rate": "W"})
    if res.fields is not None:
        g = f.create_group("fields")
        arrays = {k: v for k, v in res.fields.items() if np.ndim(v) > 0}
        _write_table(g, arrays, {"x": "mm", "y": "mm", "density": "g/mm^2", "velocity": "m/s",
                                 "temperature": "(m/s)^2", "packing_fraction": ""})
        _write_attrs(g, {k: v for k, v in res.fields.items() if np.ndim(v) == 0})
    if res.events is not None:
        f.create_dataset("events", data=res.events, compression="gzip", chunks=True)
    _write_attrs(f.create_group("technology"), res.technology)
    if res.bins is not None:
        g = f.create_group("bins")
        _write_attrs(g, res.bins["attrs"])
        _write_table(g.create_group("arc"), res.bins["arc"], res.bins["units"])
        _write_table(g.create_group("part"), res.bins["part"], res.bins["units"])


def write_results(path, results):
    """Write ``results`` to ``path`` atomically (temporary file, fsync, ``os.replace``).

    Parameters
    ----------
    path : str or Path
    results : Results
    """
    with h5_file(path) as f:
        _write(f, results)


def _str(value):
    return value.decode() if isinstance(value, bytes) else value


def _read_attrs(obj):
    return {k: (_str(v) if not isinstance(v, np.ndarray) else v) for k, v in obj.attrs.items()}


def _read_table(group):
    return {k: group[k][()] for k in group}, {k: _unit(group[k]) for k in group}


def _unit(obj):
    """The ``unit`` attribute of a dataset or group (``units`` in files of other writers)."""
    return _str(obj.attrs.get("unit", obj.attrs.get("units", "")))


def read_results(path):
    """Read a results file.

    Raises
    ------
    UserError
        If the file is missing or not a vibro-openmm results file of a known version.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"results file {str(path)!r} does not exist: give the path of a .h5 file "
                        "written by a run")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"results file {str(path)!r} is not an HDF5 file ({exc}); give a results "
                        "file written by vibro-openmm") from None
    with f:
        if _str(f.attrs.get("format")) != FORMAT:
            raise UserError(f"results file {str(path)!r}: format = {f.attrs.get('format')!r}, "
                            f"expected {FORMAT!r}; give a results file written by vibro-openmm")
        version = int(f.attrs["format_version"])
        if version > FORMAT_VERSION:
            raise UserError(f"results file {str(path)!r}: format_version = {version} is newer "
                            f"than this program's {FORMAT_VERSION}; update vibro-openmm")
        segments, units = _read_table(f["segments"])
        bodies, body_units = _read_table(f["bodies"])
        units.update(body_units)
        histograms = {name: {"edges": g["edges"][()], "counts": g["counts"][()],
                             "unit": _unit(g), "log": bool(g.attrs["log"])}
                      for name, g in f["histograms"].items()}
        series = _read_table(f["time_series"])[0] if "time_series" in f else None
        bins = None
        if "bins" in f:
            arc, units_bins = _read_table(f["bins/arc"])
            part, part_units = _read_table(f["bins/part"])
            bins = {"arc": arc, "part": part, "units": {**units_bins, **part_units},
                    "attrs": _read_attrs(f["bins"])}
        fields = None
        if "fields" in f:
            fields = {**_read_table(f["fields"])[0], **_read_attrs(f["fields"])}
        return Results(
            scene_toml=_str(f["scene"][()]), provenance=_read_attrs(f["provenance"]),
            segments=segments, units=units, bodies=bodies, histograms=histograms,
            time_series=series, fields=fields,
            events=f["events"][()] if "events" in f else None,
            technology=_read_attrs(f["technology"]), bins=bins, section=_read_attrs(f["section"]))


def from_statistics(stats, scene_toml, provenance, technology=None, technology_inputs=None,
                    fields=None, events=None, section=None, bins=None):
    """Assemble :class:`Results` from streamed statistics and technology columns.

    Parameters
    ----------
    stats : vibro_openmm.technology.stats.SegmentStatistics
    scene_toml : str
    provenance : dict
        See :data:`REQUIRED_PROVENANCE`.
    technology : dict of ndarray or None
        Per-segment output of :func:`vibro_openmm.technology.models.evaluate` (added to the
        segment table).
    technology_inputs : TechnologyInputs or None
        Recorded (scalars) in the ``technology`` group with the extrapolation note.
    fields, events, section : optional
        See :class:`Results`.
    bins : vibro_openmm.technology.batchmeans.BinStatistics or None
        The arc-length bins of the same stream (the ``bins`` of :class:`Results`).
    """
    from .technology.models import TECHNOLOGY_UNITS
    from .technology.stats import column_units

    segments = stats.segment_table()
    units = {k: column_units(k) for k in segments}
    if technology is not None:
        segments.update(technology)
        units.update({k: TECHNOLOGY_UNITS[k] for k in technology})
    tech = {"observed_time": stats.duration, "observation_start": stats.t_start,
            "min_speed": stats.min_speed, "dent_energy": stats.dent_energy,
            "finnie_k": stats.finnie_k}
    if technology_inputs is not None:
        ti = technology_inputs
        tech.update({
            "part_material": ti.part.name, "media_material": ti.media.name,
            "media_radius": ti.media_radius, "section_thickness": ti.thickness,
            "processing_time": ti.processing_time, "initial_ra": ti.initial_ra,
            "dynamic_hardness": ti.hd, "flow_pressure": ti.flow_pressure or ti.part.hardness,
            "wear_coefficient": ti.wear_coefficient, "cutting_fraction": ti.cutting_fraction,
            "friction": ti.friction,
            "yield_stress": ti.part.yield_stress, "hardness": ti.part.hardness,
            "target_coverage": ti.target_coverage, "target_intensity": ti.target_intensity,
            "target_residual_stress": ti.target_residual_stress, "min_impacts": ti.min_impacts,
            "note": (f"coverage, ra and removal_depth are extrapolated from {stats.duration:g} ms "
                     f"of simulated time to {ti.processing_time:g} ms of processing with constant "
                     "rates")})
    hist = {name: {"edges": q.edges, "counts": stats.histograms[name], "unit": q.unit, "log": q.log}
            for name, q in stats.quantities.items()}
    res = Results(scene_toml=scene_toml, provenance=dict(provenance), segments=segments,
                  units=units, bodies=stats.body_table(), histograms=hist,
                  time_series=stats.time_series() if stats.series_dt is not None else None,
                  fields=fields, events=events, technology=tech)
    res.units.update({k: column_units(k) for k in res.bodies})
    if section is not None:
        res.section = dict(section)
    if bins is not None:
        from .technology.batchmeans import CONFIDENCE, bin_units
        arc, part = bins.bin_table(), bins.body_table()
        res.segments["bin"] = bins.bins.of_segment
        res.units["bin"] = ""
        res.bins = {"arc": arc, "part": part,
                    "units": {k: bin_units(k) for k in (*arc, *part)},
                    "attrs": {"bin_length": bins.bins.target, "period": bins.period,
                              "t_start": bins.t_start, "complete_batches": bins.complete_batches,
                              "confidence": CONFIDENCE}}
    return res
