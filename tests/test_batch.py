"""Batched sections: packing, the split back, refusals, and batched runs equal to single runs.

The reference for a batched section is the same section run alone (an independent engine and
Context): the sections do not interact, and the formulation is translation invariant, so the only
difference is the rounding of the translated coordinates (about 1e-14 mm at 100 mm in double),
which the chaotic dynamics of a few hundred steps grows to about 1e-11 mm (measured); the tests
allow 1e-9 relative. The GPU kernels (OpenCL here; ``VIBRO_GPU_PLATFORM=CUDA`` on a GPU) are
checked in mixed precision to 1e-6.
"""

import dataclasses
import json
import os
import tomllib

import numpy as np
import openmm
import pytest
from scipy.spatial import cKDTree

from test_job import BOX
from test_resume import contents, same
from vibro_openmm import __version__
from vibro_openmm.batch import (BATCH_CHECKPOINT, BATCH_MEMBER, check_precision, pack_sections,
                                position_resolution, run_batched, split_events, split_systems)
from vibro_openmm.checkpoint import read_checkpoint, write_checkpoint
from vibro_openmm.errors import UserError
from vibro_openmm.job import CHECKPOINT, JobOptions, run_job
from vibro_openmm.results import read_results
from vibro_openmm.scene import parse_scene
from vibro_openmm.section import build_section

#: (media count, seed, part x position mm): sections that differ in media and part placement.
SECTIONS = [(40, 3, 0.0), (30, 5, 3.0), (50, 7, -2.0)]
#: Relative agreement of batched and single runs (see the module docstring).
RTOL = 1e-9


def box_scene(count, seed, part_x=0.0, duration=2.0, edit=None):
    doc = tomllib.loads(BOX)
    doc["media"]["count"], doc["media"]["seed"] = count, seed
    doc["bodies"][1]["position_mm"] = [part_x, -12.0]
    doc["run"]["duration_ms"] = duration
    if edit is not None:
        edit(doc)
    return parse_scene(doc)


#: Materials of the moving sections: the second has more friction, the third a stiffer material
#: (their own pair tables), all one explicit time step (ms).
MATERIALS = [{}, {"friction": 0.5}, {"youngs_modulus_mpa": 80.0}]
TIME_STEP = 2e-3


def rocking(doc, k=0):
    """The box and part also rock by 3 degrees at 60 Hz about a centre off the origin (so the
    packing must move the centre of rotation with the section); MATERIALS[k], TIME_STEP."""
    motion = doc["bodies"][0]["motion"]
    motion["centre_mm"] = [4.0, 5.0]
    motion["rotation"] = [{"frequency_hz": 60.0, "amplitude_deg": 3.0, "phase_deg": 30.0}]
    change = MATERIALS[k]
    if "friction" in change:
        doc["contact"]["friction"] = change["friction"]
    if "youngs_modulus_mpa" in change:
        doc["materials"]["soft"]["youngs_modulus_mpa"] = change["youngs_modulus_mpa"]
    doc.setdefault("integrator", {})["time_step_ms"] = TIME_STEP


def moving_sections():
    """The SECTIONS, rocking, with their MATERIALS and random media velocities (0.5 m/s per
    component): impacts at once."""
    systems, dt = [], None
    for k, args in enumerate(SECTIONS):
        section = build_section(box_scene(*args, edit=lambda doc, k=k: rocking(doc, k)))
        s = section.system
        n = s.n_media
        s.velocities[:n] = np.random.default_rng(k).normal(0.0, 0.5, (n, 2))
        systems.append(s)
        dt = section.dt
    return systems, dt


def test_packing_renumbers_and_maps_back():
    systems, _ = moving_sections()
    packed, layout = pack_sections(systems)
    assert packed.n_media == sum(s.n_media for s in systems)
    assert packed.n_boundary == sum(s.n_boundary for s in systems)
    assert len(packed.motions) == sum(len(s.motions) for s in systems)
    n = packed.n_media
    seg = packed.segment[n:]
    # segment ids unique over the batch: each section's ids are its own
    ids = [set(packed.segment[slot.rows[s.n_media:]]) for s, slot in zip(systems, layout.slots)]
    assert sum(len(i) for i in ids) == len(set(seg)) == sum(len(set(s.segment[s.n_media:]))
                                                             for s in systems)
    # three tables: three blocks of one type; each section's own table in its block
    assert packed.table.n_types == 3
    for k, (s, slot) in enumerate(zip(systems, layout.slots)):
        t = slot.type_offset
        np.testing.assert_array_equal(packed.table.e_star[t, t], s.table.e_star[0, 0])
        np.testing.assert_array_equal(packed.table.mu[t, t], s.table.mu[0, 0])
        np.testing.assert_array_equal(packed.type[slot.rows], s.type + t)
        # offsets are multiples of a power of two
        assert np.all(np.mod(slot.offset, layout.quantum) == 0)
        assert np.log2(layout.quantum) == int(np.log2(layout.quantum))
        rows = slot.rows
        np.testing.assert_array_equal(packed.body[rows[s.n_media:]] - slot.body_offset,
                                      s.body[s.n_media:])
        np.testing.assert_array_equal(packed.segment[rows[s.n_media:]] - slot.segment_offset,
                                      s.segment[s.n_media:])
        np.testing.assert_allclose(layout.section_positions(k, packed.positions), s.positions,
                                   rtol=0, atol=1e-12)
        # the moved motion law moves the moved body frame to the moved place
        p_packed = packed.boundary_state(0.7)[0][rows[s.n_media:] - n]
        np.testing.assert_allclose(p_packed - slot.offset, s.boundary_state(0.7)[0], atol=1e-12)
    # the boxes the sections' particles stay in while the escape guard holds are farther apart
    # than the contact search's cutoff (any direction: the larger of the x and y gaps)
    from vibro_openmm.batch.region import cell_region
    from vibro_openmm.plugin import default_cutoff
    cutoff = default_cutoff(packed)
    boxes = [(lo + slot.offset, hi + slot.offset) for (lo, hi), slot in
             zip(map(cell_region, systems), layout.slots)]
    for a in range(len(boxes)):
        for b in range(a + 1, len(boxes)):
            gap = np.maximum(boxes[b][0] - boxes[a][1], boxes[a][0] - boxes[b][1])
            assert gap.max() > cutoff
    back = split_systems(layout, packed.positions, packed.velocities, packed.omega, 0.0)
    for s, b in zip(systems, back):
        np.testing.assert_allclose(b.positions, s.positions, atol=1e-12)
        np.testing.assert_array_equal(b.velocities, s.velocities)


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_batched_trajectories_equal_single_runs_in_double(platform):
    """Reference and CPU (the plugin's kernels and the native integrator in double): positions,
    velocities and events of each packed section equal those of its own run to 1e-9 relative over
    400 steps; no pair of particles of two sections comes within the contact search's cutoff."""
    from vibro_openmm.engine.runner import OpenMMEngine
    systems, dt = moving_sections()
    packed, layout = pack_sections(systems)
    engine = OpenMMEngine(packed, "abm4_pece", dt, platform=platform)
    cutoff = engine.force.getCutoffDistance()
    steps, block = 400, 100
    events = []
    for _ in range(steps // block):
        engine.step(block)
        events.append(engine.drain_events())
        x = engine.positions
        which = np.concatenate([np.full(len(slot.rows), k) for k, slot in enumerate(layout.slots)])
        order = np.concatenate([slot.rows for slot in layout.slots])
        pairs = cKDTree(x[order]).query_pairs(cutoff, output_type="ndarray")
        assert len(pairs) and np.all(which[pairs[:, 0]] == which[pairs[:, 1]])
    per_section = split_events(np.concatenate(events), layout)
    for k, s in enumerate(systems):
        alone = OpenMMEngine(s, "abm4_pece", dt, platform=platform)
        alone.step(steps)
        scale = np.abs(s.positions).max()
        np.testing.assert_allclose(layout.section_positions(k, engine.positions), alone.positions,
                                   rtol=0, atol=RTOL * scale)
        v = alone.velocities
        np.testing.assert_allclose(layout.section_rows(k, engine.velocities), v, rtol=0,
                                   atol=RTOL * np.abs(v).max())
        a = np.sort(alone.drain_events(), order=["particle", "t_start"])
        b = np.sort(per_section[k], order=["particle", "t_start"])
        assert len(a) > 5 and len(a) == len(b)
        for name in ("particle", "segment", "body"):
            np.testing.assert_array_equal(a[name], b[name])
        np.testing.assert_allclose(b["v_n"], a["v_n"], rtol=0, atol=RTOL * np.abs(a["v_n"]).max())


#: Platform of the GPU-kernel test (OpenCL on PoCL in CI; VIBRO_GPU_PLATFORM=CUDA on a GPU).
GPU = os.environ.get("VIBRO_GPU_PLATFORM", "OpenCL")
#: Mixed precision: float positions plus their correction, forces in 64-bit fixed point; measured
#: agreement on PoCL after 300 steps 1e-9 mm in position, 6e-9 relative in velocity.
GPU_RTOL = 1e-6


@pytest.mark.skipif(GPU not in [openmm.Platform.getPlatform(k).getName()
                                for k in range(openmm.Platform.getNumPlatforms())],
                    reason=f"no {GPU} platform")
def test_batched_trajectories_equal_single_runs_on_the_gpu_kernels():
    """The common CUDA/OpenCL kernels in mixed precision: each packed section's positions,
    velocities and events equal its own run's over 400 steps (to GPU_RTOL)."""
    from vibro_openmm.engine.runner import OpenMMEngine
    systems, dt = moving_sections()
    packed, layout = pack_sections(systems)
    engine = OpenMMEngine(packed, "abm4_pece", dt, platform=GPU, precision="mixed")
    engine.step(400)
    per_section = split_events(engine.drain_events(), layout)
    for k, s in enumerate(systems):
        alone = OpenMMEngine(s, "abm4_pece", dt, platform=GPU, precision="mixed")
        alone.step(400)
        np.testing.assert_allclose(layout.section_positions(k, engine.positions), alone.positions,
                                   rtol=0, atol=GPU_RTOL * np.abs(s.positions).max())
        v = alone.velocities
        np.testing.assert_allclose(layout.section_rows(k, engine.velocities), v, rtol=0,
                                   atol=GPU_RTOL * np.abs(v).max())
        a = np.sort(alone.drain_events(), order=["particle", "t_start"])
        b = np.sort(per_section[k], order=["particle", "t_start"])
        assert len(a) > 5 and len(a) == len(b)
        np.testing.assert_array_equal(a["segment"], b["segment"])
        np.testing.assert_allclose(b["v_n"], a["v_n"], rtol=0,
                                   atol=GPU_RTOL * np.abs(a["v_n"]).max())


def test_run_batched_gives_the_statistics_of_single_runs(tmp_path):
    """Each batched section's results.h5 holds the impact counts of its own run, per segment and
    per body, and the mean impact speed to 1e-9; the directory has the same files (batch.json and
    the batch checkpoint for checkpoint.h5) and the batch's provenance. The second section's
    statistics start at its technology.observe_from_ms; the others' default window falls back to
    the whole (short) run."""
    import h5py
    scenes = [box_scene(*args) for args in SECTIONS]
    scenes[1] = box_scene(*SECTIONS[1],
                          edit=lambda doc: doc["technology"].update(observe_from_ms=0.25))
    opts = JobOptions(platform="Reference", progress="quiet", trajectory_interval=250)
    batch_dirs = [tmp_path / f"batch{k}" for k in range(len(scenes))]
    batched = run_batched(scenes, batch_dirs, opts)
    for k, scene in enumerate(scenes):
        single = run_job(scene, tmp_path / f"single{k}", opts)
        a, b = read_results(single.results), read_results(batched[k].results)
        np.testing.assert_array_equal(a.segments["segment"], b.segments["segment"])
        np.testing.assert_array_equal(a.segments["count"], b.segments["count"])
        np.testing.assert_array_equal(a.bodies["count"], b.bodies["count"])
        assert single.events == batched[k].events > 0
        hit = a.segments["count"] > 0
        np.testing.assert_allclose(b.segments["mean_v_n"][hit], a.segments["mean_v_n"][hit],
                                   rtol=RTOL)
        one, many = single.headline, batched[k].headline
        assert one["impacts_on_parts"] == many["impacts_on_parts"]
        if one["impacts_on_parts"]:
            assert many["mean_impact_speed_m_s"] == pytest.approx(one["mean_impact_speed_m_s"],
                                                                  rel=RTOL)
        for name in ("density", "velocity"):  # coarse-grained fields, sampled in each frame
            np.testing.assert_allclose(b.fields[name], a.fields[name], rtol=RTOL, atol=1e-12)
        with h5py.File(single.out_dir / "trajectory.h5") as f, \
                h5py.File(batch_dirs[k] / "trajectory.h5") as g:
            assert f["coordinates"].shape == g["coordinates"].shape
            assert f["coordinates"].shape[0] > 2  # float32 frames in the section's own frame
            np.testing.assert_allclose(g["coordinates"][()], f["coordinates"][()], atol=1e-5)
            np.testing.assert_array_equal(g["time"][()], f["time"][()])
        files_one = {p.name for p in single.out_dir.iterdir()} - {CHECKPOINT}
        files_many = {p.name for p in batch_dirs[k].iterdir()} - {BATCH_MEMBER, BATCH_CHECKPOINT}
        assert files_one == files_many
        prov = b.provenance
        assert prov["batch_size"] == 3 and prov["batch_index"] == k
        assert prov["batch_members"].split(";") == [str(d) for d in batch_dirs]
        assert "batch_size" not in a.provenance
        assert b.technology["observation_start"] == (0.25 if k == 1 else 0.0)
        assert prov["observation_rule"] == ("observe_from_ms" if k == 1 else "default (whole run)")
    assert (batch_dirs[0] / BATCH_CHECKPOINT).is_file()


def no_plots(monkeypatch):
    """Skip the plots (seconds per directory; the statistics test checks them)."""
    from vibro_openmm import report
    monkeypatch.setattr(report, "make_report", lambda paths, out: [])


def test_resume_of_an_interrupted_batch_equals_the_uninterrupted_one(tmp_path, monkeypatch):
    """Interrupted in its third block and resumed, a batch with event logs and trajectories ends
    with each section's results.h5 and trajectory.h5 those of the uninterrupted batch, every
    dataset and attribute bit for bit (the provenance's wall times and directories aside)."""
    from vibro_openmm.engine.runner import OpenMMEngine
    no_plots(monkeypatch)

    def output(doc):
        doc["output"].update(field_interval_ms=0.25, event_log=True)
    scenes = [box_scene(*args, duration=1.0, edit=output) for args in SECTIONS[:2]]  # 4+ blocks
    opts = JobOptions(platform="Reference", progress="quiet", trajectory_interval=50)
    whole = run_batched(scenes, [tmp_path / f"whole{k}" for k in range(2)], opts)
    step = OpenMMEngine.step
    calls = {"n": 0}

    def interrupted(self, n=1):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        step(self, n)

    monkeypatch.setattr(OpenMMEngine, "step", interrupted)
    dirs = [tmp_path / f"part{k}" for k in range(2)]
    with pytest.raises(KeyboardInterrupt):
        run_batched(scenes, dirs, opts)
    monkeypatch.setattr(OpenMMEngine, "step", step)
    with pytest.raises(UserError, match="not empty"):
        run_batched(scenes, dirs, opts)
    resumed = run_batched(scenes, dirs, dataclasses.replace(opts, resume=True))
    for a, b in zip(whole, resumed):   # every dataset and attribute, the trajectory's too
        assert a.steps == b.steps
        for name in ("results.h5", "trajectory.h5"):
            ca, cb = contents(a.out_dir / name), contents(b.out_dir / name)
            assert sorted(ca) == sorted(cb)
            assert name == "trajectory.h5" or len(ca["events"]) > 0
            for key in ca:
                if key != "provenance@batch_members":      # the directories
                    assert same(ca[key], cb[key]), (name, key)
    with pytest.raises(UserError, match="another batch"):
        run_batched(scenes[::-1], dirs, dataclasses.replace(opts, resume=True))


def test_a_batch_resume_refuses_another_version_or_another_scene(tmp_path, monkeypatch):
    """A batch checkpoint or batch.json written by another vibro-openmm version, or by a batch whose
    second scene differs or that ran another number of sections, is refused with a UserError (exit
    code 2 on the command line) naming the file, what differs and what to do; the batch's own files
    resume."""
    no_plots(monkeypatch)
    scenes = [box_scene(*args, duration=0.2) for args in SECTIONS[:2]]
    dirs = [tmp_path / f"batch{k}" for k in range(2)]
    opts = JobOptions(platform="Reference", progress="quiet")
    done = run_batched(scenes, dirs, opts)
    resume = dataclasses.replace(opts, resume=True)

    def refused(*words, scenes=scenes, dirs=dirs):
        with pytest.raises(UserError) as err:
            run_batched(scenes, dirs, resume)
        for word in words:
            assert word in str(err.value), (word, str(err.value))

    checkpoint = dirs[0] / BATCH_CHECKPOINT
    saved = read_checkpoint(checkpoint)
    write_checkpoint(checkpoint, {**saved, "version": "0.0.1"})
    refused(str(checkpoint), "vibro-openmm 0.0.1", f"this version ({__version__})",
            "without --resume in new directories")
    other = [saved["member_fingerprints"][0], "another scene"]
    write_checkpoint(checkpoint, {**saved, "fingerprint": "another batch",
                                  "member_fingerprints": other})
    refused(str(checkpoint), "another batch: scene 1 ('soft box') differs", "without --resume")
    write_checkpoint(checkpoint, saved)

    member = dirs[1] / BATCH_MEMBER
    record = member.read_text()
    member.write_text(json.dumps({**json.loads(record), "version": "0.0.1"}))
    refused(str(member), "vibro-openmm 0.0.1")
    member.write_text("{not json")
    refused(str(member), "is not a batch record")
    member.write_text(record)

    changed = [scenes[0], box_scene(SECTIONS[1][0] + 1, *SECTIONS[1][1:], duration=0.2)]
    refused(str(dirs[0] / BATCH_MEMBER), "scene 1 ('soft box') differs", "in its order",
            scenes=changed)
    refused("it ran 2 sections, not 1", scenes=scenes[:1], dirs=dirs[:1])
    again = run_batched(scenes, dirs, resume)
    assert [s.steps for s in again] == [s.steps for s in done]


def settling(doc):
    """Settle 10 ms with moduli x 0.1 (the soft material's default x 1e-3 overlaps too much)."""
    doc["run"].update(settle=True, settle_max_ms=10.0, settle_softening=0.1)


def test_packed_settling_gives_each_section_its_own_settled_state(tmp_path, monkeypatch):
    """Settled together, each section reaches the state it reaches settled alone (same checks:
    same bed height; here both stop at settle_max_ms) to 1e-9; run_batched(settle="packed")
    records it."""
    from vibro_openmm.batch import settle_packed
    from vibro_openmm.job import settle_section
    no_plots(monkeypatch)
    scenes = [box_scene(40, 3, 0.0, duration=0.2, edit=settling),
              box_scene(40, 5, 3.0, duration=0.2, edit=settling)]
    opts = JobOptions(platform="Reference", progress="quiet")
    sections = [build_section(scene) for scene in scenes]
    together = settle_packed(sections, opts, "abm4_pece", sections[0].dt)
    for section, (system, record) in zip(sections, together):
        alone, alone_record = settle_section(section, opts, "abm4_pece", section.dt)
        scale = np.abs(alone.positions).max()
        np.testing.assert_allclose(system.positions, alone.positions, rtol=0, atol=RTOL * scale)
        assert record["settle_time_ms"] == pytest.approx(alone_record["settle_time_ms"])
        assert record["packing_fraction"] == pytest.approx(alone_record["packing_fraction"])
        assert record["settle_batched"] and system.time == 0.0
    summaries = run_batched(scenes, [tmp_path / "a", tmp_path / "b"], opts, settle="packed")
    prov = read_results(summaries[1].results).provenance
    assert prov["settle_batched"] and prov["settle_time_ms"] == pytest.approx(10.0, abs=0.1)


def _edit(path, value):
    def edit(doc):
        *keys, last = path
        d = doc
        for key in keys:
            d = d[key] if isinstance(key, int) else d.setdefault(key, {})
        d[last] = value
    return edit


@pytest.mark.parametrize("edit, message", [
    (_edit(["bodies", 0, "motion", "harmonics"],
           [{"frequency_hz": 50.0, "amplitude_mm": [1.5, 1.5], "phase_deg": [90.0, 0.0]}]),
     "body motions"),
    (_edit(["materials", "soft", "youngs_modulus_mpa"], 80.0), "time step dt.*time_step_ms"),
    (_edit(["integrator", "time_step_ms"], 1e-3), "time step dt"),
    (_edit(["contact", "normal"], "hertz_tsuji"), "contact model"),
    (_edit(["integrator", "scheme"], "abm4_pec"), "integrator scheme"),
    (_edit(["run", "duration_ms"], 3.0), "run.duration_ms"),
    (_edit(["run", "overlap_limit"], 0.2), "run.overlap_limit"),
    (_edit(["environment", "gravity_m_s2"], [0.0, -5.0]), "gravity"),
])
def test_sections_of_different_regimes_are_refused(tmp_path, edit, message):
    scenes = [box_scene(40, 3), box_scene(30, 5, edit=edit)]
    dirs = [tmp_path / "a", tmp_path / "b"]
    with pytest.raises(UserError, match=message) as err:
        run_batched(scenes, dirs, JobOptions(platform="Reference", progress="quiet"))
    assert "scene 1" in str(err.value)
    assert not any(d.exists() for d in dirs)


def test_a_section_without_walls_is_refused():
    systems, _ = moving_sections()
    s = systems[1]
    n = s.n_media
    from dataclasses import replace
    bare = replace(s, **{name: getattr(s, name)[:n] for name in (
        "positions", "velocities", "omega", "radius", "mass", "type", "is_boundary", "body",
        "segment", "body_frame", "normal_body", "curvature", "arc_start", "arc_end")})
    with pytest.raises(UserError, match=r"sections\[1\]: no boundary"):
        pack_sections([systems[0], bare])


def test_single_precision_far_from_the_origin_is_refused():
    # half a float32 ulp at 1000 mm: 2^9 <= 1000 < 2^10, ulp 2^(9-23)
    assert position_resolution(1000.0, "single") == 2.0 ** -15
    assert position_resolution(1000.0, "mixed") == 2.0 ** -39
    assert position_resolution(1000.0, "double") == 2.0 ** -44
    systems, _ = moving_sections()
    packed, layout = pack_sections(systems)
    coordinate, resolution = check_precision(packed, layout, "single")
    assert coordinate == pytest.approx(layout.max_coordinate)
    layout.slots[2].offset = np.array([0.0, 2.0 ** 20])  # a section 1 km away
    with pytest.raises(UserError, match="--precision mixed"):
        check_precision(packed, layout, "single")
    check_precision(packed, layout, "mixed")


def test_bench_batch_writes_records(tmp_path):
    """scripts/bench_batch.py on a tiny size: JSON records of single and batched Contexts (both
    timing modes) with consistent throughputs, and the chart."""
    import json
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, str(root / "scripts" / "bench_batch.py"), "--sections", "2",
           "--particles", "60", "--sequential", "1", "--steps", "3", "--platform", "Reference",
           "--out", str(tmp_path)]
    done = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    records = json.loads((tmp_path / "batch.json").read_text())
    assert (tmp_path / "batch.png").stat().st_size > 0
    assert sorted((r["name"], r["mode"], r["sections"]) for r in records) == [
        ("batched", "integrator", 2), ("batched", "loop", 2), ("single", "integrator", 1),
        ("single", "loop", 1)]
    for r in records:
        assert r["section_steps_per_s"] == pytest.approx(r["sections"] * r["steps"] / r["wall_s"])
        assert r["n_particles"] == pytest.approx(r["sections"] * 60, rel=0.2)
