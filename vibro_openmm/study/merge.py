"""Merging a study's finished tasks into ``study.h5``: their tables, the 3-D maps, the comparison.

:func:`merge_study` writes ``study.h5`` atomically (layout in ``docs/study.md``): each task's
results, per regime the part's parameters interpolated across the section planes
(:func:`vibro_openmm.technology.sections.surface_maps`) and the regime comparison table
(:data:`COMPARISON_UNITS`), then per regime with a 3-D map the part's triangulated surface
(``part_surface_<regime>.vtu``, ``.ply`` and its 3-D view ``.png``,
:mod:`vibro_openmm.technology.surface_mesh`), the plots and ``summary.md``
(:mod:`vibro_openmm.study.summary`); :func:`read_study` reads the comparison and the task index
back. Units: mm, m/s, W/mm^2, MPa; times in s.
"""

import dataclasses
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import UserError
from .parsing import part_index
from .summary import plot_comparison, summary_markdown
from .tasks import study_regimes, slug
from ..atomic import h5_file, write_text


#: Segment columns interpolated onto the part's surface in study.h5 (those the results carry).
SURFACE_COLUMNS = ("rate_density", "mean_v_n", "energy_flux", "intensity", "coverage", "ra",
                   "residual_stress", "peak_residual_stress", "hardened_depth", "removal_depth")
#: Columns of the regime comparison table with their units.
COMPARISON_UNITS = {
    "regime": "", "tasks_done": "", "tasks_failed": "", "impacts": "",
    "mean_impact_speed": "m/s", "coverage_mean": "fraction", "coverage_min": "fraction",
    "intensity_mean": "W/mm^2", "residual_stress_mean": "MPa", "residual_stress_weakest": "MPa",
    "confirmed_segments": "", "problem_segments": "", "unconfirmed_problem_segments": "",
    "problem_fraction": "fraction"}
STUDY_FORMAT = "vibro-openmm-study"
STUDY_FORMAT_VERSION = 1


@dataclasses.dataclass
class StudySummary:
    """What a finished study reports.

    Attributes
    ----------
    out_dir, study_h5, summary : Path
    records : list of dict
        One per task, in task order (see :func:`~vibro_openmm.study.run_task`; status "skipped"
        for tasks found finished).
    comparison : dict of ndarray
        The regime comparison table (:data:`COMPARISON_UNITS`).
    plots : list of Path
    wall_time : float
        s.
    surfaces : list of Path
        The part's surface meshes, ``part_surface_<regime>.vtu`` and ``.ply`` of each regime
        with a 3-D map.
    """

    out_dir: Path
    study_h5: Path
    summary: Path
    records: list
    comparison: dict
    plots: list
    wall_time: float
    surfaces: list = dataclasses.field(default_factory=list)

    @property
    def failed(self):
        """Records of the failed tasks."""
        return [r for r in self.records if r["status"] == "failed"]


def _part_rows(res, body):
    seg = res.segments
    rows = np.flatnonzero(seg["body"] == body)
    return rows[np.argsort(seg["segment"][rows])]


def _comparison(labels, tasks, records, results, body):
    """The regime comparison table (:data:`COMPARISON_UNITS`), one row per regime label.

    Means are length-weighted over the part's segments of every finished section of the regime;
    the extremes ``coverage_min`` and ``residual_stress_weakest`` are taken over the confirmed
    segments only, those with at least ``technology.min_impacts`` impacts
    (:func:`vibro_openmm.report.min_impacts` of each results file, the run summary's rule;
    ``confirmed_segments`` of them, NaN where there is none): a segment with a few impacts
    extrapolates from a handful of events and scatters by about 1/sqrt(count) or more.
    Problem areas likewise: ``problem_segments`` and ``problem_fraction`` (of the part's length)
    count the confirmed segments that miss a target, ``unconfirmed_problem_segments`` the others.
    """
    from ..report import min_impacts
    rows = {k: [] for k in COMPARISON_UNITS}
    for label in labels:
        mine = [(t, r) for t, r in zip(tasks, records) if t.regime == label]
        done = [results[t.id] for t, r in mine if t.id in results]
        length, cov, inten, rs, count, vn, prob, sure = [], [], [], [], [], [], [], []
        for res in done:
            seg, part = res.segments, _part_rows(res, body)
            sure.append(seg["count"][part] >= min_impacts(res))
            length.append(seg["length"][part])
            cov.append(seg["coverage"][part])
            inten.append(seg["intensity"][part])
            rs.append(seg["residual_stress"][part])
            count.append(seg["count"][part])
            vn.append(seg["mean_v_n"][part])
            prob.append(seg["problem"][part] != 0 if "problem" in seg else
                        np.zeros(len(part), bool))
        rows["regime"].append(label)
        rows["tasks_done"].append(len(done))
        rows["tasks_failed"].append(sum(r["status"] == "failed" for _, r in mine))
        if not done:
            for k in list(COMPARISON_UNITS)[3:]:
                rows[k].append(0 if k in ("impacts", "confirmed_segments", "problem_segments",
                                          "unconfirmed_problem_segments") else float("nan"))
            continue
        w, cnt = np.concatenate(length), np.concatenate(count)
        c, i, s = np.concatenate(cov), np.concatenate(inten), np.concatenate(rs)
        v, p, ok = np.concatenate(vn), np.concatenate(prob), np.concatenate(sure)
        hit = cnt > 0
        rows["impacts"].append(int(cnt.sum()))
        rows["mean_impact_speed"].append(float(np.sum(v[hit] * cnt[hit]) / cnt.sum())
                                         if cnt.sum() else float("nan"))
        rows["coverage_mean"].append(float(np.sum(w * c) / w.sum()))
        rows["coverage_min"].append(float(c[ok].min()) if ok.any() else float("nan"))
        rows["intensity_mean"].append(float(np.sum(w * i) / w.sum()))
        rows["residual_stress_mean"].append(float(np.sum(w * s) / w.sum()))
        rows["residual_stress_weakest"].append(float(s[ok].max()) if ok.any() else float("nan"))
        rows["confirmed_segments"].append(int(ok.sum()))
        rows["problem_segments"].append(int((p & ok).sum()))
        rows["unconfirmed_problem_segments"].append(int((p & ~ok).sum()))
        rows["problem_fraction"].append(float(w[p & ok].sum() / w.sum()))
    return {k: np.asarray(v) for k, v in rows.items()}


def _write_table(group, table, units):
    import h5py
    for name, values in table.items():
        values = np.asarray(values)
        if values.dtype.kind == "U":
            ds = group.create_dataset(name, data=values.astype(object), dtype=h5py.string_dtype())
        else:
            ds = group.create_dataset(name, data=values)
        ds.attrs["unit"] = units.get(name, "")


def merge_study(study, tasks, records, out_dir, wall_time=0.0):
    """Merge the finished tasks into ``study.h5``, the comparison plots and ``summary.md``.

    Parameters
    ----------
    study : Study
    tasks : list of Task
    records : list of dict
        One per task (:func:`~vibro_openmm.study.run_task`), in task order.
    out_dir : Path
    wall_time : float
        Wall time of the run, s.
    """
    import h5py
    from ..report import part_surface_files, plot_surface_3d
    from ..results import read_results
    from ..technology.sections import surface_maps
    from ..technology.surface_mesh import surface_columns
    out = Path(out_dir)
    body = part_index(study)
    results = {t.id: read_results(out / "tasks" / t.id / "results.h5")
               for t, r in zip(tasks, records) if r["status"] in ("done", "skipped")}
    labels = list(dict.fromkeys(t.regime for t in tasks))
    comparison = _comparison(labels, tasks, records, results, body)
    ex = study.data["execution"]
    surfaces, notes = {}, []
    for label in labels:
        mine = [t for t in tasks if t.regime == label]
        done = [t for t in mine if t.id in results]
        if len(mine) < 2:
            continue
        if len(done) < len(mine):
            notes.append(f"regime {label}: no 3-D map, {len(mine) - len(done)} of its sections "
                         "failed")
            continue
        # the study.h5 maps (SURFACE_COLUMNS) and every column of the surface mesh
        wanted = dict.fromkeys([*SURFACE_COLUMNS, *surface_columns(results[done[0].id].segments)])
        cols = [c for c in wanted if all(c in results[t.id].segments for t in done)]
        try:
            surfaces[label] = surface_maps([results[t.id] for t in done], body, cols,
                                           ex["surface_samples"], ex["surface_rows"])
        except UserError as err:
            notes.append(f"regime {label}: no 3-D map, {err}")
    path = out / "study.h5"
    with h5_file(path) as f:
        f.attrs["format"], f.attrs["format_version"] = STUDY_FORMAT, STUDY_FORMAT_VERSION
        f.attrs["name"] = study.data["study"]["name"]
        f.attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        f.attrs["wall_time"] = float(wall_time)
        if study.source != "<dict>" and Path(study.source).is_file():
            f.create_dataset("study", data=Path(study.source).read_text(),
                             dtype=h5py.string_dtype())
        index = {"id": [t.id for t in tasks], "section": [t.section for t in tasks],
                 "regime": [t.regime for t in tasks],
                 "status": [r["status"] for r in records],
                 "error": [r.get("error", "") for r in records],
                 "wall_time": [float(r.get("wall_time", 0.0)) for r in records],
                 "device_index": [-1 if r.get("device_index") is None else
                                  int(r["device_index"]) for r in records],
                 "worker": [str(r.get("worker")) for r in records],
                 "origin": [t.plane["origin"] for t in tasks],
                 "axis_x": [t.plane["axis_x"] for t in tasks],
                 "axis_y": [t.plane["axis_y"] for t in tasks]}
        _write_table(f.create_group("task_index"), index,
                     {"wall_time": "s", "origin": "mm", "axis_x": "", "axis_y": ""})
        g = f.create_group("tasks")
        for t in tasks:
            if t.id not in results:
                continue
            dst = g.create_group(t.id)
            dst.attrs["section"], dst.attrs["regime"] = t.section, t.regime
            with h5py.File(out / "tasks" / t.id / "results.h5", "r") as src:
                for name in src:
                    src.copy(src[name], dst, name=name)
                for key, value in src.attrs.items():
                    dst.attrs[key] = value
        reg = f.create_group("regimes")
        for label, values in [(lbl, v) for lbl, v in study_regimes(study) if lbl in labels]:
            r = reg.create_group(label)
            for key, value in values.items():
                r.attrs[key] = value
            r.attrs["tasks"] = [t.id for t in tasks if t.regime == label]
            for k, maps in enumerate(surfaces.get(label, [])):
                g_map = r.create_group(f"surface/{k}")
                g_map.attrs["closed"] = maps["closed"]
                for name, arr in maps.items():
                    if name != "points" and name not in SURFACE_COLUMNS:
                        continue
                    ds = g_map.create_dataset(name, data=arr, compression="gzip")
                    ds.attrs["unit"] = "mm" if name == "points" else \
                        results[next(iter(results))].units.get(name, "")
        _write_table(f.create_group("comparison"), comparison, COMPARISON_UNITS)
    plots = plot_comparison(comparison, out / "comparison.png") if results else []
    meshes = []
    for label, maps in surfaces.items():
        for c in ("coverage", "intensity", "residual_stress"):
            if c in maps[0]:
                plots.append(plot_surface_3d(maps, c, out / f"surface_{slug(label)}_{c}.png",
                                             f"regime {label}"))
        files, view = part_surface_files(maps, ex["surface_rows"],
                                         out / f"part_surface_{slug(label)}", f"regime {label}")
        meshes += files
        plots += [view] if view is not None else []
    summary = out / "summary.md"
    write_text(summary, summary_markdown(study, tasks, records, comparison, plots, notes,
                                           wall_time, meshes))
    return StudySummary(out, path, summary, records, comparison, plots, wall_time, meshes)


def read_study(path):
    """The comparison table and task index of a ``study.h5`` (dicts of arrays)."""
    import h5py
    path = Path(path)
    if not path.is_file():
        raise UserError(f"study file {str(path)!r} does not exist; give the study.h5 of a "
                        "finished study")
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != STUDY_FORMAT:
            raise UserError(f"{path}: not a vibro-openmm study file")

        def table(g):
            return {k: (g[k].asstr()[()] if g[k].dtype.kind == "O" else g[k][()]) for k in g}
        return {"comparison": table(f["comparison"]), "task_index": table(f["task_index"])}
