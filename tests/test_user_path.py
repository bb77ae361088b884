"""The user's path: progress of every long phase, honest records and labels, the headline numbers,
plots and docs a user reads first."""

import contextlib
import io
import json

import pytest

from vibro_openmm.cli import main

from test_job import BOX


@pytest.fixture(scope="module")
def settled_run(tmp_path_factory):
    """BOX settled (softened, then stiffened in stages) and vibrated 0.5 ms, --progress jsonl,
    a trajectory frame every 50 steps: (output directory, the JSON lines of stdout)."""
    tmp = tmp_path_factory.mktemp("settled")
    path = tmp / "box.toml"
    path.write_text(BOX.replace("settle = false", "settle = true"))
    out = tmp / "run"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(["run", str(path), "--platform", "CPU", "--out", str(out), "--duration",
                     "0.5ms", "--progress", "jsonl", "--trajectory", "50"])
    assert code == 0
    lines = [json.loads(x) for x in stdout.getvalue().splitlines() if x.startswith("{")]
    return out, lines


def test_settling_and_stiffening_report_progress_with_eta(settled_run):
    """jsonl: settling reports its kinetic energy against the rest criterion after each check,
    stiffening each stage of n, both with the time left."""
    _, lines = settled_run
    settle = [x for x in lines if x.get("progress") == "settle"]
    assert len(settle) >= 2
    for x in settle:
        assert {"kinetic_energy_mj", "rest_threshold_mj", "sim_time_ms", "max_ms", "eta_s"} <= set(x)
        assert x["unit"] == "ms" and x["total"] == x["max_ms"] and x["rest_threshold_mj"] > 0
    assert settle[-1]["kinetic_energy_mj"] < settle[-1]["rest_threshold_mj"]   # it settled
    stiffen = [x for x in lines if x.get("progress") == "stiffen"]
    n = next(x["stages"] for x in lines if x.get("phase") == "stiffen")
    assert [x["stage"] for x in stiffen] == list(range(1, n + 1))
    assert all(x["stages"] == n and x["total"] == n for x in stiffen)
    assert stiffen[-1]["eta_s"] == 0.0 and stiffen[-1]["modulus_factor"] == 1.0


def test_validate_reports_progress_case_by_case(capsys):
    assert main(["validate", "--case", "hertz_impact", "--case", "restitution",
                 "--progress", "jsonl"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    assert [(x["progress"], x["case"], x["done"], x["total"]) for x in lines] == \
        [("validate", "hertz_impact", 1.0, 2.0), ("validate", "restitution", 2.0, 2.0)]
    assert lines[0]["eta_s"] >= 0 and lines[-1]["eta_s"] == 0.0 and lines[0]["failed"] == 0


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """test_report's synthetic run (an aluminium part hit from above): (path, technology)."""
    from test_report import _run_file
    path = tmp_path_factory.mktemp("synthetic") / "results.h5"
    return path, _run_file(path, 0.0, 0)


def test_the_headline_is_the_peak_compressive_residual_stress(synthetic, tmp_path, capsys):
    """headline_numbers, the printed summary and summary.md lead with the most compressive peak
    residual stress below the surface over the confirmed part segments, and its depth."""
    import numpy as np
    from vibro_openmm import job, report
    path, tech = synthetic
    res = report.read_results(path)
    h = job.headline_numbers(res, tech)
    part = (res.segments["body"] == 1) & (res.segments["count"] >= report.min_impacts(res))
    k = np.flatnonzero(part)[np.nanargmin(tech["peak_residual_stress"][part])]
    assert h["peak_residual_stress_mpa"] == tech["peak_residual_stress"][k] < 0
    assert h["peak_residual_stress_depth_mm"] == tech["peak_residual_stress_depth"][k] > 0
    summary = job.JobSummary(tmp_path, path, [], 100.0, 3.0, 1000, 10, h)
    job._print_summary(summary, quiet=False)
    printed = capsys.readouterr().out
    assert (f"peak compressive residual stress: {h['peak_residual_stress_mpa']:.4g} MPa at "
            f"{h['peak_residual_stress_depth_mm']:.3g} mm below the surface") in printed
    assert "surface residual stress" in printed
    report.make_report([path], tmp_path)
    text = (tmp_path / "summary.md").read_text()
    assert f"Peak compressive residual stress:** {h['peak_residual_stress_mpa']:.4g} MPa" in text
    assert text.index("Peak compressive") < text.index("Impacts per body")


def test_a_study_is_shortened_from_the_command_line(tmp_path, monkeypatch, capsys):
    """--sections, --regimes (with or without the duration) and --duration pick the tasks that
    run_study expands; an unknown name is a user error naming the choices."""
    pytest.importorskip("distributed")
    import tomllib
    from vibro_openmm import study as study_mod
    from vibro_openmm.study import cli as study_cli
    from test_study import TWO_SECTIONS, write_study
    path = write_study(tmp_path, TWO_SECTIONS, 'frequency_hz = [40.0, 80.0]\n'
                       'trajectory = ["circular", "linear_y"]\namplitude_mm = [2.0]\n'
                       'duration_ms = [50.0]')
    seen = {}

    def fake_run_study(study, out, **kw):
        seen["tasks"] = study_mod.expand_study(study)
        raise KeyboardInterrupt
    monkeypatch.setattr(study_cli, "run_study", fake_run_study)
    code = main(["study", str(path), "--out", str(tmp_path / "out"), "--sections", "z15",
                 "--regimes", "40hz_2mm_circular_50ms,80hz_2mm_linear_y", "--duration", "5ms"])
    tasks = seen["tasks"]
    assert [(t.section, t.regime) for t in tasks] == \
        [("z15", "40hz_2mm_circular_5ms"), ("z15", "80hz_2mm_linear_y_5ms")]
    assert all(tomllib.loads(t.scene_toml)["run"]["duration_ms"] == 5.0 for t in tasks)
    # Ctrl-C: a message without a traceback, exit code 130
    err = capsys.readouterr().err
    assert code == 130 and "study interrupted" in err and "Traceback" not in err
    assert "run the same command again" in err
    study = study_mod.restrict_study(study_mod.load_study(path), regimes=["80hz_2mm_circular"])
    assert [t.regime for t in study_mod.expand_study(study)] == ["80hz_2mm_circular_50ms"] * 2
    for args, message in ((["--sections", "tip"], "'tip' is not a section of the study"),
                          (["--regimes", "99hz"], "'99hz' is not a regime of the study")):
        assert main(["study", str(path), *args]) == 2
        assert message in capsys.readouterr().err


def test_the_trajectory_says_its_true_units(settled_run):
    """MDTraj's unit labels stay (mdtraj.load reads the values unchanged), and the datasets and
    the file carry the true units, mm and ms."""
    import h5py
    import mdtraj
    import numpy as np
    out, _ = settled_run
    def text(value):
        return value.decode() if isinstance(value, bytes) else str(value)
    with h5py.File(out / "trajectory.h5") as f:
        assert (text(f.attrs["length_unit"]), text(f.attrs["time_unit"])) == ("mm", "ms")
        assert {k: text(f[k].attrs["true_units"]) for k in ("coordinates", "time", "velocities")} \
            == {"coordinates": "millimeters", "time": "milliseconds",
                "velocities": "millimeters/millisecond"}
        assert text(f["coordinates"].attrs["units"]) == "nanometers"     # MDTraj's, kept
        xyz = f["coordinates"][()]
    np.testing.assert_array_equal(mdtraj.load(str(out / "trajectory.h5")).xyz, xyz)


def test_results_reader_takes_unit_and_units(synthetic, tmp_path):
    """results.h5 names every unit attribute `unit`, the histograms' too; a file that says
    `units` (another writer) reads the same."""
    import shutil
    import h5py
    from vibro_openmm.results import read_results
    path, _ = synthetic
    names = set()
    with h5py.File(path) as f:
        f.visititems(lambda n, o: names.update(k for k in o.attrs if k.startswith("unit")))
    assert names == {"unit"}
    other = tmp_path / "units.h5"
    shutil.copy(path, other)
    with h5py.File(other, "a") as f:
        for group in (f["histograms"], f["segments"]):
            for obj in group.values():
                obj.attrs["units"] = obj.attrs["unit"]
                del obj.attrs["unit"]
    a, b = read_results(path), read_results(other)
    assert a.units == b.units and a.units["mean_v_n"] == "m/s"
    assert {k: h["unit"] for k, h in a.histograms.items()} == \
        {k: h["unit"] for k, h in b.histograms.items()} and any(
            h["unit"] for h in a.histograms.values())


def test_scenes_can_be_written_from_the_docs_alone():
    """docs/scene.md (generated) lists every shape type's keys, the point file's among them, and
    says fill_height_mm is the y of the bed's top; geometry.md gives the scene's key names; the
    placement's errors name the scene's keys, not place_media's arguments."""
    from pathlib import Path
    import numpy as np
    from vibro_openmm import loading
    from vibro_openmm.errors import UserError
    from vibro_openmm.scene import scene_reference
    docs = Path(__file__).resolve().parent.parent / "docs"
    text = (docs / "scene.md").read_text()
    assert text == scene_reference()
    row = next(line for line in text.splitlines() if line.startswith("| `points` |"))
    assert all(f"`{k}`" in row for k in ("file", "closed", "free", "scale"))
    assert "`width_mm`" in next(line for line in text.splitlines()
                                if line.startswith("| `u_trough` |"))
    assert "y coordinate" in next(line for line in text.splitlines()
                                  if line.startswith("| `fill_height_mm` |"))
    assert "width_mm = 300.0" in (docs / "geometry.md").read_text()
    with pytest.raises(UserError) as err:
        loading.place_media([], None, np.array([1.0, 2.0])[:1])
    assert "fill_level" not in str(err.value) and "media.fill_height_mm" in str(err.value)
