"""Studies: expansion into task scenes, a local dask cluster on the CPU platform, failures that stay
alone, restarts that skip finished tasks, (pretend) GPU placement, the merged study file."""

import json
import tomllib

import h5py
import numpy as np
import pytest
import trimesh

pytest.importorskip("distributed")

from vibro_openmm import study as study_mod  # noqa: E402
from vibro_openmm.cli import main  # noqa: E402
from vibro_openmm.job import JobOptions, run_job  # noqa: E402
from vibro_openmm.results import read_results  # noqa: E402
from vibro_openmm.scene import load_scene  # noqa: E402
from vibro_openmm.technology.sections import section_plane, surface_maps  # noqa: E402

#: A small closed box of soft balls around a part (as in test_job) that the STL sections replace.
BASE = """
[scene]
name = "soft box"

[materials.soft]
youngs_modulus_mpa = 50.0
poisson_ratio = 0.3
density_kg_m3 = 1000.0
yield_stress_mpa = 5.0
hardness_mpa = 20.0

[contact]
restitution = 0.7
friction = 0.3
reference_speed_m_s = 1.0

[media]
material = "soft"
diameter_mm = 4.0
# thrown at the part at 1 m/s from about 1 mm away: impacts within a millisecond
particles = [{x_mm = -3.0, y_mm = -6.7, vy_m_s = -1.0}, {x_mm = 3.0, y_mm = -6.7, vy_m_s = -1.0},
             {x_mm = -7.5, y_mm = -12.0, vx_m_s = 1.0}, {x_mm = 7.5, y_mm = -12.0, vx_m_s = -1.0},
             {x_mm = 0.0, y_mm = -17.2, vy_m_s = 1.0}, {x_mm = -12.0, y_mm = 5.0},
             {x_mm = 12.0, y_mm = 5.0, vx_m_s = 0.5}]

[[bodies]]
name = "box"
material = "soft"
shape = {type = "rect_box", width_mm = 50.0, height_mm = 50.0, corner_radius_mm = 5.0, open_top = false}
[bodies.motion]
harmonics = [{frequency_hz = 60.0, amplitude_mm = [1.5, 1.5], phase_deg = [90.0, 0.0]}]

[[bodies]]
name = "part"
material = "soft"
role = "part"
position_mm = [0.0, -12.0]
shape = {type = "rect_box", width_mm = 10.0, height_mm = 6.0, open_top = false}
[bodies.motion]
same_as = "box"

[run]
duration_ms = 1.5
settle = false

[technology]
target_coverage = 0.5
min_impact_speed_m_s = 0.0   # the soft material stays elastic below 11.6 m/s: count every contact
"""


def frustum_stl(path, half0=(6.0, 3.0), half1=(4.0, 2.0), height=20.0):
    """A watertight rectangular frustum along z: half-widths half0 at z = 0, half1 at z = height."""
    (a0, b0), (a1, b1) = half0, half1
    v = np.array([[-a0, -b0, 0], [a0, -b0, 0], [a0, b0, 0], [-a0, b0, 0],
                  [-a1, -b1, height], [a1, -b1, height], [a1, b1, height], [-a1, b1, height]],
                 float)
    f = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
         [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
    mesh = trimesh.Trimesh(v, f, process=True)
    mesh.fix_normals()
    assert mesh.is_watertight
    mesh.export(path)
    return path


def write_study(tmp_path, sections, regimes, extra=""):
    (tmp_path / "base.toml").write_text(BASE)
    frustum_stl(tmp_path / "part.stl")
    text = f"""
[study]
name = "test study"
base_scene = "base.toml"

[part]
stl = "part.stl"

{sections}

[regimes]
{regimes}

[execution]
platform = "CPU"
{extra}
"""
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


TWO_SECTIONS = """
[[sections]]
name = "z5"
origin_mm = [0.0, 0.0, 5.0]
[[sections]]
name = "z15"
origin_mm = [0.0, 0.0, 15.0]
"""


def test_expansion_builds_one_runnable_scene_per_section_and_regime(tmp_path):
    path = write_study(tmp_path, TWO_SECTIONS, 'frequency_hz = [40.0, 80.0]\n'
                       'trajectory = ["circular", "linear_y"]\namplitude_mm = [2.0]')
    study = study_mod.load_study(path)
    tasks = study_mod.expand_study(study)
    assert len(tasks) == 8 and len({t.id for t in tasks}) == 8
    assert [t.id for t in study_mod.expand_study(study_mod.load_study(path))] == \
        [t.id for t in tasks]                                    # ids are stable
    by = {(t.section, t.regime): tomllib.loads(t.scene_toml) for t in tasks}
    box = by[("z5", "80hz_2mm_linear_y")]["bodies"][0]["motion"]["harmonics"]
    assert box == [{"frequency_hz": 80.0, "amplitude_mm": [0.0, 2.0], "phase_deg": [0.0, 0.0]}]
    circ = by[("z15", "40hz_2mm_circular")]["bodies"][0]["motion"]["harmonics"][0]
    assert circ["amplitude_mm"] == [2.0, 2.0] and circ["phase_deg"] == [90.0, 0.0]
    shape = by[("z15", "40hz_2mm_circular")]["bodies"][1]["shape"]
    assert shape["type"] == "stl" and shape["origin_mm"] == [0.0, 0.0, 15.0]
    # the z = 15 mm cut of the frustum is 2 x (6 - 2 * 15/20) = 9 mm wide
    scene_file = tmp_path / "task.toml"
    scene_file.write_text(tasks[-1].scene_toml)
    from vibro_openmm.section import scene_bodies
    part = scene_bodies(load_scene(scene_file))[1]
    xs = np.concatenate([c.points[:, 0] for c in part.contours])
    assert np.ptp(xs) == pytest.approx(9.0)


@pytest.mark.parametrize("edit, message", [
    ('[regimes]\ntrajectory = ["square"]', "regimes.trajectory"),
    ('[study]\npart_body = "rib"', "study.part_body = 'rib'"),
    ('[regimes]\nfrequency_hz = [30.0, 30.0]', "both labelled '30hz'"),
])
def test_study_user_errors_name_the_key(tmp_path, edit, message):
    path = write_study(tmp_path, TWO_SECTIONS, "")
    doc = tomllib.loads(path.read_text())
    for k, v in tomllib.loads(edit).items():
        doc[k].update(v)
    with pytest.raises(study_mod.UserError, match=message):
        study_mod.expand_study(study_mod.parse_study(doc, root=tmp_path))


def test_device_discovery_follows_cuda_visible_devices(monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,5,7")
    assert study_mod.discover_devices("CUDA") == [0, 1, 2]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert study_mod.discover_devices("CUDA") == []
    assert study_mod.discover_devices("CPU") == []


def _single_run(task, out):
    """The task's scene run alone by the main job, as `vibro-openmm run` would."""
    path = out / "scene.toml"
    out.mkdir(parents=True)
    path.write_text(task.scene_toml)
    run_job(load_scene(path), out / "run", JobOptions(platform="CPU", progress="quiet"))
    return read_results(out / "run" / "results.h5")


def test_four_task_study_on_two_workers_merges_single_runs_and_restarts(tmp_path):
    path = write_study(tmp_path, TWO_SECTIONS, "frequency_hz = [50.0, 70.0]")
    out = tmp_path / "out"
    code = main(["study", str(path), "--out", str(out), "--workers", "2", "--progress", "quiet"])
    assert code == 0
    study = study_mod.load_study(path)
    tasks = study_mod.expand_study(study)
    assert len(tasks) == 4
    records = [json.loads((out / "tasks" / t.id / "task.json").read_text()) for t in tasks]
    assert {r["status"] for r in records} == {"done"}
    assert len({r["worker"] for r in records}) == 2              # both workers took tasks
    singles = {t.id: _single_run(t, tmp_path / "single" / t.id) for t in tasks}
    with h5py.File(out / "study.h5") as f:
        assert f.attrs["format"] == "vibro-openmm-study"
        for t in tasks:
            merged = f["tasks"][t.id]
            ref = singles[t.id]
            # one plane: the study's (its 3-D maps) is the one run_job wrote from the STL cut
            for key in ("origin", "axis_x", "axis_y"):
                np.testing.assert_allclose(merged["section"].attrs[key], t.plane[key])
                np.testing.assert_allclose(ref.section[key], t.plane[key])
            np.testing.assert_allclose(t.plane["origin"], [0.0, 0.0, float(t.section[1:])])
            for col, values in ref.segments.items():
                np.testing.assert_array_equal(merged["segments"][col][()], values, err_msg=col)
            for col, values in ref.bodies.items():
                np.testing.assert_array_equal(merged["bodies"][col][()], values, err_msg=col)
        # the regime comparison from the single runs, independently
        comp = {k: f["comparison"][k][()] for k in f["comparison"]}
        for k, label in enumerate(comp["regime"].astype(str)):
            segs = [singles[t.id].segments for t in tasks if t.regime == label]
            part = [s["body"] == 1 for s in segs]
            w = np.concatenate([s["length"][p] for s, p in zip(segs, part)])
            cov = np.concatenate([s["coverage"][p] for s, p in zip(segs, part)])
            rs = np.concatenate([s["residual_stress"][p] for s, p in zip(segs, part)])
            count = sum(int(s["count"][p].sum()) for s, p in zip(segs, part))
            assert comp["impacts"][k] == count > 0
            ok = np.concatenate([s["count"][p] >= 30 for s, p in zip(segs, part)])  # default
            assert comp["confirmed_segments"][k] == ok.sum()
            np.testing.assert_equal(comp["coverage_min"][k], cov[ok].min() if ok.any() else np.nan)
            np.testing.assert_equal(comp["residual_stress_weakest"][k],
                                    rs[ok].max() if ok.any() else np.nan)
            assert comp["coverage_mean"][k] == pytest.approx(np.sum(w * cov) / w.sum())
            assert comp["residual_stress_mean"][k] == pytest.approx(np.sum(w * rs) / w.sum())
            flagged = np.concatenate([s["problem"][p] != 0 for s, p in zip(segs, part)])
            assert comp["problem_segments"][k] == np.count_nonzero(flagged & ok)
            assert comp["unconfirmed_problem_segments"][k] == np.count_nonzero(flagged & ~ok)
        # the 3-D map lies on the frustum: at z = 5 mm its half-width is 6 - 2 * 5 / 20 = 5.5 mm
        # (the map joins the segments' midpoints, 200 samples along it: the one midpoint of each
        # 5.5 mm end face is found to within a sample's spacing times the corner chord's slope)
        for label in ("50hz", "70hz"):
            assert list(f["regimes"][label]["surface"]) == ["0"]       # one contour
            assert f["regimes"][label]["surface"]["0"].attrs["closed"]
            pts = f["regimes"][label]["surface"]["0"]["points"][()]
            assert pts.shape == (9, 200, 3)
            np.testing.assert_allclose(pts[0, :, 2], 5.0, atol=1e-9)
            np.testing.assert_allclose(pts[-1, :, 2], 15.0, atol=1e-9)
            assert np.abs(pts[0, :, 0]).max() == pytest.approx(5.5, abs=0.05)
            assert np.abs(pts[-1, :, 0]).max() == pytest.approx(4.5, abs=0.05)
    assert (out / "comparison.png").is_file() and "50hz" in (out / "summary.md").read_text()
    # a restart runs nothing again
    stamps = {t.id: (out / "tasks" / t.id / "results.h5").stat().st_mtime_ns for t in tasks}
    summary = study_mod.run_study(study, out, workers=2, progress="quiet")
    assert [r["status"] for r in summary.records] == ["skipped"] * 4
    assert stamps == {t.id: (out / "tasks" / t.id / "results.h5").stat().st_mtime_ns
                      for t in tasks}
    with h5py.File(out / "study.h5") as f:
        np.testing.assert_array_equal(f["tasks"][tasks[0].id]["segments"]["count"][()],
                                      singles[tasks[0].id].segments["count"])


def test_broken_task_fails_alone_and_gpu_placement_one_worker_per_device(tmp_path):
    sections = TWO_SECTIONS + """
[[sections]]
name = "outside"
origin_mm = [0.0, 0.0, 50.0]
"""
    path = write_study(tmp_path, sections, "duration_ms = [0.5]")
    study = study_mod.load_study(path)
    out = tmp_path / "out"
    devices = [3, 5]                                   # pretend GPUs 3 and 5, on the CPU platform
    summary = study_mod.run_study(study, out, devices=devices, progress="quiet")
    tasks = study_mod.expand_study(study)
    status = {t.section: r["status"] for t, r in zip(tasks, summary.records)}
    assert status == {"z5": "done", "z15": "done", "outside": "failed"}
    bad = next(t for t in tasks if t.section == "outside")
    message = "misses the mesh"
    assert message in (out / "tasks" / bad.id / "error.txt").read_text()
    assert message in (out / "study.log").read_text()
    summary_md = (out / "summary.md").read_text()
    assert bad.id in summary_md and message in summary_md
    # each task ran with its worker's device, each device on one worker only
    worker_of = {}
    for t, r in zip(tasks, summary.records):
        assert r["device_index"] in devices
        worker_of.setdefault(r["device_index"], set()).add(r["worker"])
        if r["status"] == "done":
            reasons = read_results(out / "tasks" / t.id / "results.h5").provenance["reasons"]
            assert f"device index {r['device_index']} ignored: the CPU platform" in reasons
    assert all(len(w) == 1 for w in worker_of.values())
    workers = [next(iter(w)) for w in worker_of.values()]
    assert len(set(workers)) == len(workers)
    with h5py.File(out / "study.h5") as f:
        assert bad.id not in f["tasks"] and len(f["tasks"]) == 2
        assert "surface" not in f["regimes"]["0.5ms"]        # a section is missing
    assert "no 3-D map, 1 of its sections failed" in (out / "summary.md").read_text()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")         # no media: empty statistics
def test_example_rib_study_expands_and_maps_every_contour_of_the_rib(tmp_path):
    """The shipped example: 5 sections x 8 regimes; a rib with two holes gives three surfaces,
    each in the section planes, the outer one as wide as the flange (200 mm)."""
    from pathlib import Path
    from types import SimpleNamespace

    from vibro_openmm.scene import parse_scene
    from vibro_openmm.section import build_section
    path = Path(__file__).resolve().parents[1] / "scenes" / "rib_study.toml"
    study = study_mod.load_study(path)
    tasks = study_mod.expand_study(study)
    assert len(tasks) == 40 and len({t.id for t in tasks}) == 40
    pair = [t for t in tasks if t.regime == tasks[0].regime][:2]       # root and span100
    results = {}
    for t in pair:
        doc = tomllib.loads(t.scene_toml)
        doc["media"]["count"] = 0                                     # geometry only
        sec = build_section(parse_scene(doc))
        seg = sec.segments[1]
        # the plane run_job records: the task scene's own (the part body's section_* keys)
        for key, value in section_plane(t.scene_toml).items():
            np.testing.assert_array_equal(value, t.plane[key])
        results[t.id] = SimpleNamespace(scene_toml=t.scene_toml, section=t.plane, segments={
            "body": np.full(seg.count, 1), "segment": seg.segment, "x": seg.midpoint[:, 0],
            "y": seg.midpoint[:, 1], "s": seg.arc_position, "length": seg.length,
            "contour": seg.contour, "closed": np.asarray(seg.closed)[seg.contour],
            "coverage": seg.midpoint[:, 1] - 40.0})                   # y in the part's frame
    maps = surface_maps([results[t.id] for t in pair], 1, ["coverage"], 100, 4)
    assert len(maps) == 3 and all(m["closed"] for m in maps)
    for m in maps:
        np.testing.assert_allclose(m["points"][0, :, 2], 0.0)
        np.testing.assert_allclose(m["points"][-1, :, 2], 100.0)
        # the value (the plane's y) follows the points wherever they are on the ruled surface
        np.testing.assert_allclose(m["coverage"], m["points"][..., 1], atol=1e-9)
    outer = max(maps, key=lambda m: np.ptp(m["points"][0, :, 0]))
    assert np.ptp(outer["points"][0, :, 0]) == pytest.approx(200.0, abs=2.0)


def test_docs_study_reference_is_generated_from_the_schema():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "study.md").read_text()
    assert text.endswith(study_mod.study_reference()), \
        "regenerate the reference part of docs/study.md from study_reference()"


def test_batched_sections_run_together_and_give_single_run_statistics(tmp_path):
    """execution.batch_sections: one regime's two sections in one engine (run_batched) on one
    worker; each task's results have the counts of its own single run and the speeds to 1e-9
    (Reference platform: double precision, so the packed coordinates change nothing)."""
    path = write_study(tmp_path, TWO_SECTIONS, "frequency_hz = [60.0]",
                       extra="batch_sections = true")
    path.write_text(path.read_text().replace('platform = "CPU"', 'platform = "Reference"'))
    study = study_mod.load_study(path)
    out = tmp_path / "out"
    summary = study_mod.run_study(study, out, workers=1, progress="quiet")
    tasks = study_mod.expand_study(study)
    assert [r["status"] for r in summary.records] == ["done", "done"]
    assert all(r["batch"] == [t.id for t in tasks] for r in summary.records)
    for t in tasks:
        res = read_results(out / "tasks" / t.id / "results.h5")
        assert int(res.provenance["batch_size"]) == 2
        path = tmp_path / "single" / t.id / "scene.toml"
        path.parent.mkdir(parents=True)
        path.write_text(t.scene_toml)
        run_job(load_scene(path), path.parent / "run", JobOptions(platform="Reference",
                                                                  progress="quiet"))
        one = read_results(path.parent / "run" / "results.h5")
        np.testing.assert_array_equal(res.segments["count"], one.segments["count"])
        hit = one.segments["count"] > 0
        assert hit.any()
        np.testing.assert_allclose(res.segments["mean_v_n"][hit], one.segments["mean_v_n"][hit],
                                   rtol=1e-9)


def test_comparison_extremes_only_over_confirmed_segments():
    """coverage_min and residual_stress_weakest over the part segments with at least
    technology.min_impacts impacts, as in the run summary; the means over every segment."""
    from types import SimpleNamespace
    from vibro_openmm.study.merge import _comparison

    def res(count, cov, rs, min_impacts):
        n = len(count)
        seg = {"segment": np.arange(n + 1), "body": np.array([0] + [1] * n),
               "length": np.ones(n + 1), "count": np.array([500] + count),
               "coverage": np.array([0.0] + cov), "intensity": np.ones(n + 1),
               "residual_stress": np.array([0.0] + rs), "mean_v_n": np.full(n + 1, 0.1),
               "problem": np.array([0] + [1] * n)}     # every part segment misses a target
        return SimpleNamespace(segments=seg, technology={"min_impacts": min_impacts})

    tasks = [SimpleNamespace(id="a", regime="r1"), SimpleNamespace(id="b", regime="r1"),
             SimpleNamespace(id="c", regime="r2")]
    records = [{"status": "done"}] * 3
    results = {"a": res([40, 3], [0.9, 0.1], [-50.0, -1.0], 30),     # 3 impacts: unconfirmed
               "b": res([12, 8], [0.7, 0.2], [-20.0, -5.0], 10),     # its own min_impacts: 10
               "c": res([2, 5], [0.5, 0.4], [-9.0, -8.0], 30)}       # none confirmed
    comp = _comparison(["r1", "r2"], tasks, records, results, body=1)
    assert list(comp["confirmed_segments"]) == [2, 0]
    assert comp["coverage_min"][0] == 0.7 and comp["residual_stress_weakest"][0] == -20.0
    assert np.isnan(comp["coverage_min"][1]) and np.isnan(comp["residual_stress_weakest"][1])
    assert comp["coverage_mean"][0] == pytest.approx((0.9 + 0.1 + 0.7 + 0.2) / 4)
    assert comp["residual_stress_mean"][1] == pytest.approx(-8.5)
    assert list(comp["impacts"]) == [63, 7]
    # problem areas as in the run summary: confirmed ones apart from the unconfirmed
    assert list(comp["problem_segments"]) == [2, 0]
    assert list(comp["unconfirmed_problem_segments"]) == [2, 2]
    assert list(comp["problem_fraction"]) == [pytest.approx(0.5), 0.0]
