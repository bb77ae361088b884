"""Interruptions never corrupt a run: SIGINT and SIGTERM end it at a block boundary, and a run that
raises keeps its last good checkpoint.

A run interrupted by either signal exits with code 130 and a one-line message (no traceback), its
checkpoint written at the end of the block in progress with that block's step count; ``--resume``
then ends with results bit-identical to the uninterrupted run's (Reference platform, every column
of the segment table, the event log and the bins). A run whose block raises (a guard stop, a second
Ctrl-C) leaves the checkpoint of the last good block: ``run_blocks`` against a stand-in engine.
Temporary files of writers killed mid-write are removed; ``run demo`` settles within the demo's
cap.
"""

import os
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest

from vibro_openmm.job import run_blocks
from vibro_openmm.results import read_results

from test_job import BOX, after_blocks, signal_when

LONGER = BOX.replace("duration_ms = 8.0", "duration_ms = 12.0").replace(
    "[output]", "[output]\nevent_log = true")


def _run_cli(args):
    return subprocess.Popen([sys.executable, "-m", "vibro_openmm.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _datasets(path):
    """Every dataset of a results file, by name (the provenance's wall times aside)."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The uninterrupted run: its directory and the options every run here takes."""
    root = tmp_path_factory.mktemp("whole")
    scene = root / "box.toml"
    scene.write_text(LONGER)
    common = ["--platform", "Reference", "--progress", "jsonl"]
    p = _run_cli(["run", str(scene), "--out", str(root / "out"), *common])
    assert p.wait(timeout=600) == 0, p.stderr.read()
    return scene, root / "out", common


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_run_at_a_block_and_resume_is_exact(whole, tmp_path, signum):
    scene, whole_out, common = whole
    cut = tmp_path / "cut"
    p = _run_cli(["run", str(scene), "--out", str(cut), *common])
    signal_when(p, signum, after_blocks(3))
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and "--resume" in stderr
    assert signal.Signals(signum).name in stderr
    assert not (cut / "results.h5").exists() and (cut / "checkpoint.h5").exists()
    p = _run_cli(["run", str(scene), "--out", str(cut), "--resume", *common])
    assert p.wait(timeout=600) == 0, p.stderr.read()
    a, b = _datasets(whole_out / "results.h5"), _datasets(cut / "results.h5")
    assert sorted(a) == sorted(b)
    for name in a:
        if name != "scene":
            nan = np.asarray(a[name]).dtype.kind in "fc"      # NaN where a bin has no interval
            assert np.array_equal(a[name], b[name], equal_nan=nan), name
    assert len(read_results(cut / "results.h5").events) > 0


class _Engine:
    """Steps that count themselves; the third block raises, as a guard stop does."""

    time = 0.0

    def __init__(self):
        self.steps = 0

    def step(self, n):
        if self.steps >= 20:
            raise RuntimeError("guard stop")
        self.steps += n

    def drain_events(self):
        return []


class _Progress:
    def update(self, *args):
        pass

    def close(self):
        self.closed = True


def test_a_raising_block_keeps_the_last_good_checkpoint():
    engine, saved, progress = _Engine(), [], _Progress()
    with pytest.raises(RuntimeError, match="guard stop"):
        run_blocks(engine, 0, 100, [10], lambda done, ev: None,
                   lambda done: saved.append((done, engine.steps)), progress, interval=0.0)
    assert saved == [(10, 10), (20, 20)]       # each good block, with its own step count
    assert progress.closed


def test_stale_temporary_files_of_killed_writers_are_removed(tmp_path):
    """A writer killed mid-write leaves .NAME.PID.tmp; remove_stale deletes it where no process
    has that PID, and keeps the temporary file of a writer still running (this one)."""
    from vibro_openmm import atomic
    target = tmp_path / "checkpoint.h5"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".checkpoint.h5.{dead.pid}.tmp"
    live = tmp_path / f".checkpoint.h5.{os.getpid()}.tmp"
    stale.write_bytes(b"x" * 100)
    live.write_bytes(b"y")
    assert atomic.remove_stale(target) == [stale]
    assert not stale.exists() and live.exists()


def test_run_demo_settles_within_the_demo_cap(monkeypatch):
    """`vibro-openmm run demo` caps the settling as `vibro-openmm demo` does."""
    from vibro_openmm import job
    from vibro_openmm.cli import main
    seen = []

    def capture(scene, out_dir, opts=None):
        seen.append(scene.data["run"]["settle_max_ms"])
        raise SystemExit(0)
    monkeypatch.setattr(job, "run_job", capture)
    for argv in (["run", "demo", "--duration", "1ms", "--platform", "CPU"],
                 ["demo", "--platform", "CPU"]):
        with pytest.raises(SystemExit):
            main(argv)
    assert seen == [job.DEMO_SETTLE_MS["cpu"]] * 2


def test_resume_from_a_checkpoint_without_this_versions_state_is_a_clear_error(whole, tmp_path):
    """A checkpoint of an older version (no arc-bin state) is refused with exit 2, not a
    KeyError."""
    import shutil

    from vibro_openmm.checkpoint import read_checkpoint, write_checkpoint
    scene, whole_out, common = whole
    out = tmp_path / "old"
    shutil.copytree(whole_out, out)
    saved = read_checkpoint(out / "checkpoint.h5")
    del saved["bins"]
    write_checkpoint(out / "checkpoint.h5", saved)
    p = _run_cli(["run", str(scene), "--out", str(out), "--resume", *common])
    assert p.wait(timeout=120) == 2
    err = p.stderr.read()
    assert "run again without --resume" in err and "Traceback" not in err


def test_the_recorded_scene_reproduces_a_run_with_overrides(tmp_path):
    """scene.toml of a run with --duration and --trajectory holds them; run again as it stands, it
    gives the same results and trajectory."""
    import mdtraj
    import tomllib
    scene = tmp_path / "box.toml"
    scene.write_text(BOX)
    first, again = tmp_path / "first", tmp_path / "again"
    p = _run_cli(["run", str(scene), "--out", str(first), "--platform", "Reference",
                  "--progress", "quiet", "--duration", "3ms", "--trajectory", "200"])
    assert p.wait(timeout=600) == 0, p.stderr.read()
    recorded = tomllib.loads((first / "scene.toml").read_text())
    assert recorded["run"]["duration_ms"] == 3.0
    assert recorded["output"]["trajectory_interval_steps"] == 200
    p = _run_cli(["run", str(first / "scene.toml"), "--out", str(again), "--platform", "Reference",
                  "--progress", "quiet"])
    assert p.wait(timeout=600) == 0, p.stderr.read()
    a, b = _datasets(first / "results.h5"), _datasets(again / "results.h5")
    for name in a:
        nan = np.asarray(a[name]).dtype.kind in "fc"
        assert np.array_equal(a[name], b[name], equal_nan=nan), name
    ta, tb = mdtraj.load(str(first / "trajectory.h5")), mdtraj.load(str(again / "trajectory.h5"))
    assert ta.n_frames == tb.n_frames > 1
    np.testing.assert_array_equal(ta.xyz, tb.xyz)


def test_the_demo_runs_until_converged_on_a_gpu_and_for_a_fixed_time_on_a_cpu(monkeypatch):
    """`vibro-openmm demo` on a GPU runs until the part-level intervals converge, at most
    DEMO_DURATION_MS["gpu"]; on a CPU it runs the fixed DEMO_DURATION_MS["cpu"]; an explicit
    --duration is the maximum or the length."""
    from vibro_openmm import job
    from vibro_openmm.cli import main
    seen = []

    def capture(scene, out_dir, opts=None):
        seen.append((opts.until_converged, opts.duration, scene.data["run"]["convergence_level"]))
        raise SystemExit(0)
    monkeypatch.setattr(job, "run_job", capture)
    for device, argv in (("gpu", ["demo"]), ("cpu", ["demo", "--platform", "CPU"]),
                         ("gpu", ["demo", "--duration", "300ms"])):
        monkeypatch.setattr(job, "_demo_device", lambda args, device=device: device)
        with pytest.raises(SystemExit):
            main(argv)
    assert seen == [(True, job.DEMO_DURATION_MS["gpu"], "part"),
                    (None, job.DEMO_DURATION_MS["cpu"], "part"), (True, 300.0, "part")]
