"""A reader holding a run's files open never stops the run.

The trajectory writer keeps ``trajectory.h5`` open with HDF5 file locking off, so a reader in
another process (h5py with its default locking, which takes a shared lock) or in the run's own
process (h5py with ``locking=False``) can hold the file while the run appends frames, truncates it
on a resume and flushes; results.h5 and the checkpoint are written under a temporary name and
renamed, so a reader of the old file never meets the writer. The files read back whole.
"""

import subprocess
import sys
import tomllib

import h5py
import mdtraj
import numpy as np
import pytest

from test_job import BOX
from vibro_openmm.errors import UserError
from vibro_openmm.job import JobOptions, run_job
from vibro_openmm.results import read_results
from vibro_openmm.scene import parse_scene
from vibro_openmm.section import build_section
from vibro_openmm.trajectory import TrajectoryWriter

#: A reader in another process: reads a line of tab-separated paths on stdin, opens them with
#: h5py's default locking (a shared lock), says "open" and holds them until its stdin closes.
HOLD = ("import sys, h5py\n"
        "files = [h5py.File(p, 'r') for p in sys.stdin.readline().rstrip('\\n').split('\\t')]\n"
        "print('open', flush=True)\n"
        "sys.stdin.read()\n")


class Reader:
    """A subprocess (:data:`HOLD`), started ahead so that :meth:`hold` opens the files at once."""

    def __init__(self):
        self.p = subprocess.Popen([sys.executable, "-c", HOLD], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True)

    def hold(self, *paths):
        self.p.stdin.write("\t".join(map(str, paths)) + "\n")
        self.p.stdin.flush()
        assert self.p.stdout.readline().strip() == "open"
        return self

    def release(self):
        self.p.stdin.close()
        assert self.p.wait(timeout=30) == 0


def hold(*paths):
    """A subprocess holding ``paths`` open."""
    return Reader().hold(*paths)


@pytest.fixture(scope="module")
def system():
    return build_section(parse_scene(tomllib.loads(BOX))).system


def frame(system, k):
    """Frame k: every coordinate k + its row / 1000 mm, velocities and spins from it."""
    n = system.n_particles
    pos = k + np.arange(2 * n).reshape(n, 2) / 1000.0
    return 0.5 * k, pos, np.full(system.n_media, 0.1 * k), -pos, np.full(system.n_media, 0.01 * k)


def test_the_writer_flushes_while_readers_hold_the_file(tmp_path, system):
    path = tmp_path / "trajectory.h5"
    writer = TrajectoryWriter(path, system)
    writer.write(*frame(system, 0))
    writer.flush()
    other = hold(path)                                  # another process, default locking
    same = h5py.File(path, "r", locking=False)          # this process
    for k in range(1, 4):
        writer.write(*frame(system, k))
        writer.flush()
        assert same["coordinates"].shape[0] == k + 1    # this process sees each flush
    writer.write(*frame(system, 4))                     # not flushed: dropped by close
    writer.close()
    same.close()
    other.release()
    traj = mdtraj.load(str(path))
    assert traj.n_frames == 4 and traj.n_atoms == system.n_particles
    for k in range(4):
        t, pos, angle, vel, omega = frame(system, k)
        np.testing.assert_array_equal(traj.xyz[k, :, :2], pos.astype(np.float32))
        assert traj.time[k] == np.float32(t)
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["velocities"][2, :, :2], (-frame(system, 2)[1]).astype(
            np.float32))
        np.testing.assert_array_equal(f["rotation_angle"][:, 0],
                                      np.float32([0.0, 0.1, 0.2, 0.3]))
        np.testing.assert_array_equal(f["angular_velocity"][3], np.full(system.n_media,
                                                                        np.float32(0.03)))
        assert f["radius"].shape == (system.n_particles,)


def test_a_resume_truncates_and_continues_the_file_a_reader_holds(tmp_path, system):
    path = tmp_path / "trajectory.h5"
    writer = TrajectoryWriter(path, system)
    for k in range(3):
        writer.write(*frame(system, k))
    writer.flush()
    writer.close()
    other = hold(path)
    writer = TrajectoryWriter(path, system, keep_frames=2)    # the checkpoint knew of 2 frames
    writer.write(*frame(system, 5))
    writer.flush()
    writer.close()
    other.release()
    traj = mdtraj.load(str(path))
    assert traj.n_frames == 3
    np.testing.assert_array_equal(traj.time, np.float32([0.0, 0.5, 2.5]))
    with h5py.File(path, "r") as f:
        assert {f[name].shape[0] for name in ("coordinates", "time", "velocities",
                                              "rotation_angle", "angular_velocity")} == {3}


def test_a_resume_refuses_a_file_h5py_holds_read_only_in_this_process(tmp_path, system):
    """h5py's library cannot reopen for writing a file this process holds open read-only (with
    either locking setting): a clear error saying to close it, not an HDF5 traceback."""
    path = tmp_path / "trajectory.h5"
    writer = TrajectoryWriter(path, system)
    writer.write(*frame(system, 0))
    writer.flush()
    writer.close()
    for locking in (True, False):
        with h5py.File(path, "r", locking=locking), pytest.raises(UserError, match="close it"):
            TrajectoryWriter(path, system, keep_frames=1)


def test_a_run_and_its_resume_go_on_while_a_reader_holds_its_files(tmp_path, monkeypatch):
    """A reader in another process holds trajectory.h5 from the run's first flush to its end;
    another holds trajectory.h5, checkpoint.h5 and results.h5 while the finished run is resumed
    (it rewrites results.h5 and the checkpoint and truncates and continues the trajectory): both
    runs end, and the files read back whole."""
    from vibro_openmm import report
    monkeypatch.setattr(report, "make_report", lambda paths, out: [])   # plots: test_job's
    out = tmp_path / "out"
    opts = dict(platform="Reference", progress="quiet", duration=0.6, trajectory_interval=20)
    reader, flushes = Reader(), []
    flush = TrajectoryWriter.flush

    def held_flush(self):
        flush(self)
        if not flushes:
            reader.hold(self.path)      # from the first flush on
        flushes.append(self.frames)
    monkeypatch.setattr(TrajectoryWriter, "flush", held_flush)
    summary = run_job(parse_scene(tomllib.loads(BOX)), out, JobOptions(**opts))
    reader.release()
    counts = read_results(summary.results).segments["count"]
    assert len(flushes) > 2                        # the run flushed while the reader held the file
    assert mdtraj.load(str(out / "trajectory.h5")).n_frames == summary.steps // 20 + 1
    reader = hold(out / "trajectory.h5", out / "checkpoint.h5", out / "results.h5")
    again = run_job(parse_scene(tomllib.loads(BOX)), out, JobOptions(**opts, resume=True))
    reader.release()
    assert again.steps == summary.steps
    np.testing.assert_array_equal(read_results(out / "results.h5").segments["count"], counts)
    assert mdtraj.load(str(out / "trajectory.h5")).n_frames == summary.steps // 20 + 1
