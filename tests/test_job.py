"""The main job end to end: results, plots, trajectory, clear errors, exact resume after SIGKILL."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import tomllib

import h5py
import mdtraj
from PIL import Image
import numpy as np
import pytest

from vibro_openmm.cli import main
from vibro_openmm.job import parse_duration
from vibro_openmm.results import read_results

#: A small vibrating box of soft balls around a part: impacts within a few ms, dt of microseconds.
BOX = """
[scene]
name = "soft box"

[materials.soft]
youngs_modulus_mpa = 50.0
poisson_ratio = 0.3
density_kg_m3 = 1000.0
yield_stress_mpa = 5.0
hardness_mpa = 20.0

[contact]
normal = "hertz_kuwabara_kono"
restitution = 0.7
friction = 0.3
reference_speed_m_s = 1.0

[media]
material = "soft"
diameter_mm = 4.0
count = 40
seed = 3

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
shape = {type = "rib_profile", flange_width_mm = 16.0, flange_thickness_mm = 3.0, cap_width_mm = 12.0, cap_thickness_mm = 3.0, web_height_mm = 6.0, web_thickness_mm = 5.0, fillet_radius_mm = 1.0, edge_radius_mm = 0.5, hole_count = 0}
[bodies.motion]
same_as = "box"

[run]
duration_ms = 8.0
settle = false
overlap_limit = 0.25   # the soft material presses 0.1-0.2 R deep (settling, stiffness_scale 0.1)

[output]
checkpoint_minutes = 1e-6

[technology]
min_impact_speed_m_s = 0.0   # the soft material stays elastic below 11.6 m/s: count every contact
"""


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "box.toml"
    path.write_text(BOX)
    return path


def test_durations_carry_their_unit():
    assert parse_duration("50ms") == 50.0
    assert parse_duration("0.5s") == 500.0
    assert parse_duration("200us") == pytest.approx(0.2)


def test_run_end_to_end_on_cpu(scene_file, tmp_path):
    out = tmp_path / "run"
    code = main(["run", str(scene_file), "--platform", "CPU", "--out", str(out), "--duration",
                 "4ms", "--trajectory", "200", "--progress", "quiet"])
    assert code == 0
    res = read_results(out / "results.h5")
    assert res.provenance["platform"] == "CPU"
    assert res.segments["count"].sum() > 0
    assert (out / "summary.md").read_text().strip()
    assert len(list(out.glob("*.png"))) >= 5
    traj = mdtraj.load(str(out / "trajectory.h5"))
    n_atoms = 40 + len(res.segments["segment"])
    steps = res.provenance["steps"]
    assert traj.n_atoms == n_atoms and traj.n_frames == steps // 200 + 1
    with h5py.File(out / "trajectory.h5") as f:
        assert f["rotation_angle"].shape == (traj.n_frames, 40)
        assert f["velocities"].shape == (traj.n_frames, n_atoms, 3)
        assert f["radius"].shape == (n_atoms,)
    # the animation of the run: one GIF frame per trajectory frame, through the command line
    assert main(["animate", str(out), "--format", "gif", "--quiet"]) == 0
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == traj.n_frames and gif.size == (800, 600)


@pytest.mark.parametrize("edit, args, message", [
    ({"media": {"diamter_mm": 4.0}}, [], "did you mean 'diameter_mm'"),
    ({"media": {"count": -3}}, [], "media.count = -3"),
    ({}, ["--duration", "50"], "give a number with its unit"),
    ({}, ["--platform", "NoSuchPlatform"], "NoSuchPlatform"),
    ({"integrator": {"time_step_ms": 0.05}}, [], "past the stability limit"),
    ({"media": {"count": 0, "particles": [{"x_mm": 0.0, "y_mm": -10.0},
                                          {"x_mm": 1.0, "y_mm": -10.0}]}}, [], "overlapping start"),
    ({"technology": {"observe_from_ms": 5.0}}, ["--duration", "4ms"],
     "technology.observe_from_ms = 5.0 ms starts the observation window at 5 ms, at or after the "
     "end of the 4 ms vibration run"),
    ({"technology": {"observe_from_periods": 0.5}}, [],
     "technology.observe_from_periods = 0.5 periods of 16.67 ms starts the observation window at "
     "8.333 ms, at or after the end of the 8 ms vibration run"),
    ({"technology": {"observe_from_ms": 1.0, "observe_from_periods": 0.1}}, [],
     "technology.observe_from_ms = 1.0 and technology.observe_from_periods = 0.1"),
    ({}, ["--trajectory", "-5"], "--trajectory -5: give a number of steps >= 0"),
])
def test_user_errors_exit_2_and_write_nothing(tmp_path, capsys, edit, args, message):
    doc = tomllib.loads(BOX)
    for section, values in edit.items():
        doc.setdefault(section, {}).update(values)
    from vibro_openmm.scene import dump_toml
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(doc))
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--platform", "CPU", "--progress", "quiet",
                 *args])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def _run_cli(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "vibro_openmm.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def signal_when(p, signum, ready):
    """Send ``signum`` to the run ``p`` (``--progress jsonl``) once ``ready(records)`` holds for
    the progress records it has printed so far."""
    records = []
    for line in p.stdout:
        records.append(json.loads(line))
        if ready(records):
            os.kill(p.pid, signum)
            return


def after_blocks(n):
    """A ``ready`` for :func:`signal_when`: ``n`` blocks of steps reported."""
    return lambda records: sum(r.get("steps", 0) > 0 for r in records) >= n


def test_sigkill_and_resume_equals_uninterrupted_run(scene_file, tmp_path):
    common = ["--platform", "Reference", "--progress", "jsonl", "--trajectory", "500"]
    whole = tmp_path / "whole"
    p = _run_cli(["run", str(scene_file), "--out", str(whole), *common])
    assert p.wait(timeout=600) == 0, p.stderr.read()

    cut = tmp_path / "cut"
    p = _run_cli(["run", str(scene_file), "--out", str(cut), *common])
    signal_when(p, signal.SIGKILL, after_blocks(3))
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert not (cut / "results.h5").exists()
    p = _run_cli(["run", str(scene_file), "--out", str(cut), "--resume", *common])
    assert p.wait(timeout=600) == 0, p.stderr.read()

    a, b = read_results(whole / "results.h5"), read_results(cut / "results.h5")
    for name, column in a.segments.items():
        np.testing.assert_array_equal(column, b.segments[name], err_msg=name)
    ta, tb = mdtraj.load(str(whole / "trajectory.h5")), mdtraj.load(str(cut / "trajectory.h5"))
    assert ta.n_frames == tb.n_frames
    np.testing.assert_array_equal(ta.xyz, tb.xyz)


def test_settle_softening_keeps_the_overlap_of_soft_media_small(tmp_path):
    """The softened Hertz law (through contact.pair_forces) carries the settling load estimate
    m g H / R at an overlap of 1% R once the softening is raised; steel keeps 1e-3."""
    from vibro_openmm.contact import pair_forces
    from vibro_openmm.contact import softened_table
    from vibro_openmm.job import SETTLE_OVERLAP, settle_softening
    from vibro_openmm.scene import load_scene
    from vibro_openmm.section import build_section
    path = tmp_path / "box.toml"
    path.write_text(BOX)
    system = build_section(load_scene(path)).system
    factor = settle_softening(system, 1e-3)
    assert 1e-3 < factor < 1.0                      # 50 MPa media: softened less than asked
    n = system.n_media
    r, m = system.radius[:n].mean(), system.mass[:n].mean()
    load = m * np.linalg.norm(system.gravity) * (np.ptp(system.positions[:n, 1]) + 2 * r) / r
    soft = softened_table(system.table, factor)
    gap = 2 * r - SETTLE_OVERLAP * r                # two media at the allowed overlap, at rest
    p = pair_forces(soft, [gap], [0.0], [0.0], [0.0], [0.0], [0.0], [r], [r], [1 / m], [1 / m],
                    [0], [0])
    assert p.fn[0] == pytest.approx(load, rel=1e-9)
    steel = dataclasses.replace(system, table=dataclasses.replace(
        system.table, e_star=system.table.e_star * 4e3))
    assert settle_softening(steel, 1e-3) == 1e-3


def test_stiffening_starts_the_settled_bed_at_rest(tmp_path, monkeypatch):
    """A bed settled with softened moduli carries its weight at (1/softening)^(2/3) times the
    overlaps of the real ones: handed to the real moduli at once it pops (held bodies, 30 contact
    times: a kinetic energy hundreds of times loading.settle's rest threshold). Stiffened in
    stages (job.stiffen) it starts at rest: the same run stays far below the threshold."""
    from vibro_openmm import job, loading
    from vibro_openmm.engine.runner import OpenMMEngine
    from vibro_openmm.scene import load_scene
    from vibro_openmm.section import build_section
    path = tmp_path / "box.toml"
    path.write_text(BOX.replace("settle = false", "settle = true"))
    scene = load_scene(path)
    section = build_section(scene)
    opts = job.JobOptions(platform="CPU", progress="quiet")
    with monkeypatch.context() as patch:  # the settled state as the soft run leaves it
        patch.setattr(job, "stiffen", lambda system, *args: (system, {"stiffen_stages": 0}))
        soft, record = job.settle_section(section, opts, "abm4_pece", section.dt)
    assert record["settled"]
    factor = job.settle_softening(section.system, scene.data["run"]["settle_softening"])
    stiff, stiffened = job.stiffen(soft, factor, "abm4_pece", section.dt, opts)
    assert stiffened["stiffen_stages"] == len(job.stiffening_factors(factor)) > 1
    n = soft.n_media
    threshold = loading.KE_FRACTION * float(
        np.sum(soft.mass[:n] * np.linalg.norm(soft.gravity) * soft.radius[:n]))

    def held_kinetic_energy(system):
        engine = OpenMMEngine(loading.hold_bodies(system), "abm4_pece", section.dt, platform="CPU")
        engine.run(30.0 * float(np.nanmin(system.table.contact_time)))
        return float(engine.kinetic_energy())

    assert held_kinetic_energy(soft) > 30.0 * threshold
    assert held_kinetic_energy(stiff) < 0.03 * threshold
    assert not stiff.velocities[:n].any() and not stiff.omega[:n].any()


def test_custom_integrator_on_request(scene_file, tmp_path):
    """--integrator-impl custom runs the CustomIntegrator (the default is the native one), and
    the two give the same impacts on the same scene."""
    counts = {}
    for impl in ("native", "custom"):
        out = tmp_path / impl
        assert main(["run", str(scene_file), "--platform", "CPU", "--out", str(out), "--duration",
                     "2ms", "--progress", "quiet", "--integrator-impl", impl]) == 0
        res = read_results(out / "results.h5")
        assert bool(res.provenance["native_integrator"]) == (impl == "native")
        counts[impl] = res.segments["count"]
    np.testing.assert_allclose(counts["custom"].sum(), counts["native"].sum(), rtol=0.1)


def test_json_lines_are_strict_json():
    """jsonl and quiet output parse with a strict parser: undefined numbers are null."""
    from vibro_openmm.job import json_line

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))

    assert strict(json_line({"packing_fraction": float("nan"), "eta_s": float("inf"),
                             "steps": 3})) == {"packing_fraction": None, "eta_s": None, "steps": 3}


def test_pec_run_warns_about_dense_beds(scene_file, tmp_path, capsys):
    """A run with ABM4 PEC says, before it starts, that PEC over-counts wall events on dense beds
    (vibro_openmm.timestep.ACCURACY_WARNINGS); the default PECE run says nothing of the kind."""
    pec = tmp_path / "pec.toml"
    pec.write_text(BOX + '\n[integrator]\nscheme = "abm4_pec"\n')
    for path, warned in ((pec, True), (scene_file, False)):
        out = tmp_path / f"out_{path.stem}"
        assert main(["run", str(path), "--platform", "CPU", "--out", str(out), "--duration",
                     "0.2ms", "--progress", "jsonl"]) == 0
        lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
        warnings = [x["warning"] for x in lines
                    if x.get("phase") == "warning" and "abm4_pec" in x["warning"]]
        assert bool(warnings) == warned
        if warned:
            assert "abm4_pec" in warnings[0] and "abm4_pece" in warnings[0]


def test_the_summary_rate_is_that_of_the_vibration_run():
    """steps/s of the printed summary leaves the settling's wall time out."""
    from vibro_openmm.job import JobSummary
    summary = JobSummary(None, None, [], 1.0, wall_time=10.0, steps=400, events=0, headline={},
                         settle_wall_time=6.0)
    assert summary.steps_per_s == pytest.approx(100.0)


def test_an_impact_threshold_above_the_container_speed_is_warned(tmp_path):
    """The box moves at 2 pi 60 Hz x 1.5 mm x sqrt(2) = 0.80 m/s at most: a threshold of 1 m/s is
    warned about, one of 0.5 m/s is not."""
    from vibro_openmm.job import impact_threshold_warning
    from vibro_openmm.scene import load_scene
    for threshold, warned in ((1.0, True), (0.5, False)):
        path = tmp_path / f"box{threshold}.toml"
        path.write_text(BOX.replace("min_impact_speed_m_s = 0.0", f"min_impact_speed_m_s = {threshold}"))
        text = impact_threshold_warning(load_scene(path))
        assert (text is not None) == warned
        if warned:
            assert "0.8 m/s" in text and "technology.min_impact_speed_m_s" in text


def test_a_scene_without_a_part_says_so_in_the_summary(tmp_path, capsys):
    """No body of role "part": the summary speaks of the bodies and says the scene names no part."""
    start = BOX.index('[[bodies]]\nname = "part"')
    end = BOX.index("[run]")
    path = tmp_path / "nopart.toml"
    path.write_text(BOX[:start] + BOX[end:])
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--platform", "CPU",
                 "--duration", "2ms"])
    assert code == 0
    out = capsys.readouterr().out
    assert "the scene names no part" in out and "on the part" not in out
