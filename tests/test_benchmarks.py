"""Smoke tests of the benchmark scripts (scripts/bench_*.py): each runs on a tiny size on the serial
engine or the CPU platform and writes valid JSON with the fields of benchmarks/README.md. No timing
assertions: the numbers depend on the machine."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIELDS = ("name", "device", "platform", "precision", "integrator", "n_particles", "n_boundary",
          "dt", "steps", "wall_s", "steps_per_s", "particle_steps_per_s")


def _plugin_loads():
    try:
        import vibro_openmm.plugin  # noqa: F401
    except ImportError:
        return False
    return True


needs_plugin = pytest.mark.skipif(not _plugin_loads(),
                                  reason="the DEMContactForce plugin is not built")


def run_script(name, tmp_path, *args):
    """Run scripts/<name>.py with --out tmp_path; return the parsed JSON of <stem>.json."""
    cmd = [sys.executable, os.path.join(ROOT, "scripts", f"{name}.py"), "--out", str(tmp_path),
           *args]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    stem = name.removeprefix("bench_")
    assert (tmp_path / f"{stem}.png").stat().st_size > 0
    with open(tmp_path / f"{stem}.json") as f:
        return json.load(f)


def check_record(rec, n_min=1):
    """The common fields are there, consistent and finite."""
    for key in FIELDS:
        assert key in rec, f"{rec.get('name')}: no {key}"
    assert rec["n_particles"] >= n_min and rec["steps"] > 0 and rec["wall_s"] > 0
    assert math.isclose(rec["steps_per_s"], rec["steps"] / rec["wall_s"], rel_tol=1e-9)
    assert math.isclose(rec["particle_steps_per_s"], rec["n_particles"] * rec["steps_per_s"],
                        rel_tol=1e-9)


@needs_plugin
def test_scaling_writes_records(tmp_path):
    out = run_script("bench_scaling", tmp_path, "--sizes", "40", "--engines", "serial",
                     "CPU:mixed", "--block-s", "0.01", "--max-steps", "4")
    # serial: full only; CPU: full and the stock ceiling
    assert sorted((r["platform"], r["model"]) for r in out) == [
        ("CPU", "full"), ("CPU", "stock_hertz"), ("serial", "full")]
    for rec in out:
        check_record(rec)
        assert rec["n_boundary"] > 0 if rec["model"] == "full" else rec["n_boundary"] == 0


def test_accuracy_writes_errors(tmp_path):
    out = run_script("bench_accuracy", tmp_path, "--engines", "serial", "--integrators", "verlet",
                     "abm4_pec", "--divisors", "10", "50", "--ref-divisor", "100", "--bed-size",
                     "20", "--bed-ms", "0.05", "--bed-ref-divisor", "50")
    ok = [r for r in out if r.get("status") == "ok"]
    # verlet at t_c/10 and t_c/50, abm4_pec at t_c/50 in both cases; abm4_pec at t_c/10 is past
    # STABILITY_LIMIT (0.039) and the serial engine refuses it
    assert len(ok) == 6
    runs = [r for r in out if r.get("role") != "reference"]
    assert [r["status"] for r in runs if r["status"] != "ok"] == ["refused", "refused"]
    for rec in ok:
        check_record(rec)
        keys = (("error_restitution", "error_contact_time") if rec["case"] == "binary"
                else ("error_vn_mean", "error_duration_mean", "ks_vn"))
        for key in keys:
            assert key in rec
    binary = {(r["integrator"], r["dt_over_tc"]): r for r in ok if r["case"] == "binary"}
    # a second-order scheme: the error falls when dt does (an independent check of the measure)
    assert (binary[("verlet", 1 / 50)]["error_contact_time"]
            < binary[("verlet", 1 / 10)]["error_contact_time"])
    assert 0.7 < binary[("verlet", 1 / 50)]["restitution"] < 0.9   # calibrated to e = 0.8


def test_stability_bisects(tmp_path):
    out = run_script("bench_stability", tmp_path, "--cases", "binary", "--laws", "hertz",
                     "--integrators", "verlet", "--tol", "0.3")
    [rec] = out["limits"]
    lo, hi = rec["bracket"]
    # velocity Verlet is neutrally stable up to omega dt = 2 on a linear spring: dt/t_c = 2/pi
    assert 0.1 < lo < hi < 1.0 and hi / lo <= 1.3
    stable = [t["dt_over_tc"] for t in rec["trials"] if t["stable"]]
    unstable = [t["dt_over_tc"] for t in rec["trials"] if not t["stable"]]
    assert max(stable) == lo and min(unstable) == hi
    refusals = [r for r in out["past_the_limit"] if r["integrator"] == "verlet"]
    assert all(r["answer"].startswith("UserError") for r in refusals)


@needs_plugin
def test_economy_reports_builder_choices(tmp_path):
    out = run_script("bench_economy", tmp_path, "--size", "40", "--engines", "CPU:mixed",
                     "--variants", "damping", "full", "--block-s", "0.01", "--max-steps", "4")
    by = {r["variant"]: r for r in out}
    for rec in out:
        check_record(rec)
        assert all(c["holds"] for c in rec["builder_checks"])
    assert by["damping"]["rotation"] is False and by["full"]["rotation"] is True
    assert not any("CustomNonbondedForce" in f for f in by["full"]["forces"])


def test_targets_from_scaling_records():
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    import bench_scaling

    def rec(model, platform, n, steps_per_s, precision="mixed"):
        return {"model": model, "platform": platform, "precision": precision,
                "integrator": "abm4_pece", "n_particles": n, "n_boundary": 7,
                "steps_per_s": steps_per_s, "particle_steps_per_s": n * steps_per_s}

    records = [rec("full", "CUDA", 1000, 600.0), rec("stock_hertz", "CUDA", 1000, 800.0),
               rec("full", "serial", 1000, 3.0, "double"), rec("full", "CUDA", 1000, 1.0, "single"),
               rec("scene:demo", "CUDA", 10000, 6000.0), rec("scene:demo", "serial", 10000, 30.0)]
    out = bench_scaling.targets(records)
    assert out["n_1000"] == {"particle_steps_per_s": 6e5, "steps_per_s": 600.0,
                             "fraction_of_ceiling": 0.75, "speedup_over_serial": 200.0}
    assert out["rib_steps_per_s"] == 6000.0 and out["rib_speedup_over_serial"] == 200.0


def test_census_summary_counts_steps_and_units(tmp_path):
    """scripts/device/census_summary.py on a hand-written ncu CSV: launches and time per step
    (steps counted by the predictor kernel), ncu's units converted to us."""
    sys.path.insert(0, os.path.join(ROOT, "scripts", "device"))
    import census_summary

    header = ('"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream",'
              '"Block Size","Grid Size","Device","CC","Section Name","Metric Name","Metric Unit",'
              '"Metric Value"')

    def row(k, name, unit, value):
        return (f'"{k}","1","python3","h","{name}","1","7","(128, 1, 1)","(9, 1, 1)","0","9.0",'
                f'"Command line profiler metrics","gpu__time_duration.sum","{unit}","{value}"')

    path = tmp_path / "census.csv"
    lines = ["==PROF== Connected to process 1", header,
             row(0, "adamsPredict", "ns", "2,000"), row(1, "computeDEMContacts(int)", "us", "60"),
             row(2, "computeDEMContacts(int)", "ns", "40,000"), row(3, "adamsPredict", "us", "4"),
             row(4, "computeDEMContacts(int)", "ms", "0.05")]
    path.write_text("\n".join(lines) + "\n")
    table, steps = census_summary.summarise(census_summary.read_census(str(path)))
    assert steps == 2
    assert table["adamsPredict"] == pytest.approx((1.0, 3.0, 3.0))
    assert table["computeDEMContacts"] == pytest.approx((1.5, 50.0, 75.0))
    with pytest.raises(ValueError, match="no launch of 'adamsPredict'"):
        census_summary.summarise([("computeDEMContacts", 1.0)])


def test_kernel_sweep_configurations():
    """scripts/device/kernel_sweep.py reads NAME[:VIBRO_DEM_VAR=VALUE,...] and refuses other
    variables, naming the item and the configuration."""
    sys.path.insert(0, os.path.join(ROOT, "scripts", "device"))
    import kernel_sweep

    assert kernel_sweep.parse_config("auto") == ("auto", {})
    assert kernel_sweep.parse_config("t3:VIBRO_DEM_THREADS_PER_PARTICLE=3") == \
        ("t3", {"VIBRO_DEM_THREADS_PER_PARTICLE": "3"})
    with pytest.raises(SystemExit, match="'OMP_NUM_THREADS=2' in 'x:OMP_NUM_THREADS=2'"):
        kernel_sweep.parse_config("x:OMP_NUM_THREADS=2")
    with pytest.raises(SystemExit, match="'VIBRO_DEM_THREADS_PER_PARTICLE' in"):
        kernel_sweep.parse_config("x:VIBRO_DEM_THREADS_PER_PARTICLE")


def test_kernel_sweep_batch_size_packs_sections():
    """The size batchS is S benchmark beds of 10,000 media packed as bench_batch.py packs them."""
    sys.path[:0] = [os.path.join(ROOT, "scripts", "device"), os.path.join(ROOT, "scripts")]
    import bench_batch
    import kernel_sweep

    packed = kernel_sweep.system_for("batch2")
    beds = bench_batch.sections(2, 10000)
    assert packed.n_media == sum(b.n_media for b in beds)
    assert packed.n_boundary == sum(b.n_boundary for b in beds)


@needs_plugin
def test_step_cost_probe_times_blocks_in_order(tmp_path):
    """scripts/device/step_cost_probe.py --blocks: the fastest wall time of each block length, in
    the order given (a length may repeat), beside the step cost by difference."""
    sys.path.insert(0, os.path.join(ROOT, "scripts", "device"))
    import step_cost_probe
    out = tmp_path / "blocks.json"
    step_cost_probe.main(["--platform", "CPU", "--precision", "mixed", "--sizes", "60",
                          "--variants", "full", "--block-s", "0.02", "--blocks", "1", "4", "1",
                          "--output", str(out)])
    rec, = json.loads(out.read_text())
    assert [k for k, _ in rec["blocks"]] == [1, 4, 1]
    assert all(wall > 0 for _, wall in rec["blocks"])
    assert 5 <= rec["k1"] and rec["k2"] == 4 * rec["k1"] and rec["t2_s"] > 0


@needs_plugin
def test_step_cost_probe_interleaves_the_variants(tmp_path):
    """--interleave: one record per variant of the size, each the fastest of its blocks a step."""
    sys.path.insert(0, os.path.join(ROOT, "scripts", "device"))
    import step_cost_probe
    out = tmp_path / "interleaved.json"
    step_cost_probe.main(["--platform", "CPU", "--precision", "mixed", "--sizes", "60",
                          "--variants", "full", "full_no_events", "--interleave", "2", "5",
                          "--output", str(out)])
    records = json.loads(out.read_text())
    assert [r["variant"] for r in records] == ["full", "full_no_events"]
    assert all(r["interleaved_us"] > 0 and r["rounds"] == 2 and r["steps"] == 5 for r in records)


def test_shuffled_bed_is_the_same_bed_renumbered():
    """benchlib.bed(shuffle=True) (step_cost_probe's ``full_shuffled``): the same media, positions
    and velocities in another order, the walls where they were."""
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    import numpy as np
    import benchlib
    rows, mixed = benchlib.bed(500), benchlib.bed(500, shuffle=True)
    media = ~rows.is_boundary
    assert np.array_equal(media, ~mixed.is_boundary)
    state = lambda s: np.hstack([s.positions, s.velocities])[~s.is_boundary]  # noqa: E731
    order = np.lexsort(state(rows).T)
    assert np.array_equal(state(rows)[order], state(mixed)[np.lexsort(state(mixed).T)])
    assert not np.array_equal(state(rows), state(mixed))
    assert np.array_equal(rows.positions[~media], mixed.positions[~media])


@needs_plugin
def test_sort_probe_measures_both_sides_of_the_first_sort(tmp_path, monkeypatch):
    """scripts/device/sort_probe.py on PoCL: the step cost before the first spatial sort and
    after it, both between two sorts, and the block that holds the sort."""
    from vibro_openmm.engine.platforms import available_platforms
    if "OpenCL" not in available_platforms():
        pytest.skip("no OpenCL platform (install pocl-opencl-icd)")
    sys.path.insert(0, os.path.join(ROOT, "scripts", "device"))
    import sort_probe
    monkeypatch.setenv("VIBRO_DEM_SORT_INTERVAL", "0")  # undone after the test, as the probe's own
    out = tmp_path / "sort.json"
    sort_probe.main(["--platform", "OpenCL", "--media", "400", "--interval", "300", "--k1", "5",
                     "--output", str(out)])
    rec = json.loads(out.read_text())
    assert rec["interval"] == 300 and rec["sort_block_steps"] > 0
    assert rec["before"]["step_cost_us"] > 0 and rec["after"]["step_cost_us"] > 0
    assert rec["before"]["k1"] == rec["after"]["k1"] == 5


@needs_plugin
def test_discretisation_compares_the_cuts(tmp_path):
    """scripts/bench_discretisation.py on short runs: a row per body, quantity and cut, the
    reference's ratio 1, finite values and half-widths, and the chart."""
    rec = run_script("bench_discretisation", tmp_path, "--duration-ms", "400")
    rows = rec["rows"]
    assert len(rows) == 2 * 4 * 4  # three cuts and the reference cut from another start
    assert all(r["ratio_to_reference"] == 1.0 for r in rows if r["cut_R"] == 2.0)
    # a flat wall of arcs is flat: a ball dropped over a segment's middle or over a joint, on any
    # cut, has one contact of one duration and one peak force (to rounding)
    single = [r for rows_ in rec["single"].values() for r in rows_]
    assert len(single) == 3 * 6
    assert np.ptp([r["duration"] for r in single]) == 0.0
    assert np.ptp([r["f_max"] for r in single]) <= 1e-9 * single[0]["f_max"]
    assert all(np.isfinite(r["value"]) and r["value"] > 0 and np.isfinite(r["half_width_95"])
               for r in rows)
