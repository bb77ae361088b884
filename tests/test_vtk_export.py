"""``vibro-openmm export RUN_DIR --vtk``: the ParaView time series holds the run's own arrays, read
back independently (trajectory.h5 with h5py and MDTraj, results.h5 with read_results, the
checkpoint's DEMSystem for the motion of the bodies, the .vtu files with meshio); bad input is
refused with exit code 2 and nothing written."""

import pickle
import shutil
import xml.etree.ElementTree as ET

import h5py
import meshio
import mdtraj
import numpy as np
import pytest

from vibro_openmm.cli import main
from vibro_openmm.results import read_results

from test_job import BOX

N_MEDIA = 40


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A short run of the test box with a trajectory frame every 200 steps."""
    d = tmp_path_factory.mktemp("vtk")
    (d / "box.toml").write_text(BOX)
    out = d / "run"
    assert main(["run", str(d / "box.toml"), "--platform", "CPU", "--out", str(out), "--duration",
                 "2ms", "--trajectory", "200", "--progress", "quiet"]) == 0
    return out


def _collection(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def _leftovers(parent):
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(".") or p.name == "vtk")


def test_the_series_holds_the_runs_arrays(run_dir, capsys):
    assert main(["export", str(run_dir), "--vtk", "--quiet"]) == 0
    assert "section.pvd" in capsys.readouterr().out
    out = run_dir / "vtk"
    traj = mdtraj.load(str(run_dir / "trajectory.h5"))
    res = read_results(run_dir / "results.h5")
    seg = res.segments
    system = pickle.load(open(run_dir / "checkpoint.pkl", "rb"))["system"]
    entries = _collection(out / "section.pvd")
    # one entry per trajectory frame, at the frame's time (ms)
    assert traj.n_frames >= 3 and len(entries) == traj.n_frames
    np.testing.assert_array_equal([t for t, _ in entries], traj.time.astype(float))
    assert sorted(p.name for p in out.glob("*.vtu")) == [f for _, f in entries]
    m = len(seg["segment"])
    with h5py.File(run_dir / "trajectory.h5") as h:
        radius, velocities = h["radius"][:N_MEDIA], h["velocities"][:]
        spin, angle = h["angular_velocity"][:], h["rotation_angle"][:]
    for k, (t, name) in enumerate(entries):
        mesh = meshio.read(out / name)
        cells = mesh.cells_dict
        assert set(cells) == {"vertex", "line"}
        media = cells["vertex"][:, 0]
        assert len(media) == N_MEDIA and cells["line"].shape == (m, 2)
        # media: positions (mm), radii, velocities (z = 0), spin and angle of the frame
        np.testing.assert_array_equal(mesh.points[media, :2], traj.xyz[k, :N_MEDIA, :2])
        assert not mesh.points[:, 2].any()
        pd = mesh.point_data
        np.testing.assert_array_equal(pd["radius"][media], radius)
        np.testing.assert_array_equal(pd["velocity"][media], velocities[k, :N_MEDIA])
        np.testing.assert_allclose(pd["speed"][media],
                                   np.linalg.norm(velocities[k, :N_MEDIA, :2], axis=1), rtol=1e-6)
        np.testing.assert_array_equal(pd["spin"][media], spin[k])
        np.testing.assert_array_equal(pd["angle"][media], angle[k])
        assert (pd["material"][media] == 0).all() and (pd["body"][media] == -1).all()
        # per-segment statistics and technology on the line cells, NaN / -1 on the media's
        for column, values in seg.items():
            vertex_block, line_block = mesh.cell_data[column]
            np.testing.assert_array_equal(line_block, np.asarray(values).astype(line_block.dtype))
            assert (np.isnan(vertex_block).all() if vertex_block.dtype.kind == "f"
                    else (vertex_block == -1).all())
        # boundaries: each line is its segment (length, normal) where the motion law puts the
        # body at the frame's time: its midpoint is the boundary's P_j(t)
        ends = mesh.points[cells["line"], :2]
        mid = ends.mean(axis=1)
        np.testing.assert_allclose(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1), seg["length"],
                                   rtol=1e-9)
        p_t = system.boundary_state(t)[0]
        np.testing.assert_allclose(mid, p_t, atol=1e-9)
        np.testing.assert_allclose(mid, traj.xyz[k, N_MEDIA:, :2], atol=1e-4)
        normal = mesh.cell_data["normal"][1][:, :2]
        np.testing.assert_allclose(normal, system.boundary_state(t)[3], atol=1e-12)
        np.testing.assert_allclose(np.einsum("ij,ij->i", normal, ends[:, 1] - ends[:, 0]), 0,
                                   atol=1e-9)
    assert abs(mid - p_t).max() < 1e-9 and np.ptp(traj.xyz[:, N_MEDIA:, 0], axis=0).max() > 0.1
    # a second export with --every 2 replaces the first whole
    assert main(["export", str(run_dir), "--vtk", "--every", "2", "--quiet"]) == 0
    again = _collection(out / "section.pvd")
    assert [t for t, _ in again] == [t for t, _ in entries][::2]
    assert len(list(out.glob("*.vtu"))) == len(again)
    assert _leftovers(run_dir) == ["vtk"]


def test_a_failed_export_writes_nothing(run_dir, tmp_path, monkeypatch):
    calls = []

    def failing(path, mesh, **kw):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        real(path, mesh, **kw)

    real = meshio.write
    monkeypatch.setattr(meshio, "write", failing)
    with pytest.raises(OSError, match="disk full"):
        main(["export", str(run_dir), "--vtk", "--quiet", "--out", str(tmp_path / "series")])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("remove, message", [
    ("everything", "is not a run directory: it has no scene.toml"),
    ("results.h5", "has no results.h5: the run has not finished"),
    ("trajectory.h5", "has no trajectory.h5: the run wrote no trajectory; run the scene again "
                      "with --trajectory K"),
])
def test_bad_input_exits_2_and_writes_nothing(run_dir, tmp_path, capsys, remove, message):
    d = tmp_path / "copy"
    if remove == "everything":
        d.mkdir()
    else:
        shutil.copytree(run_dir, d, ignore=shutil.ignore_patterns(remove, "vtk"))
    before = sorted(p.name for p in d.iterdir())
    assert main(["export", str(d), "--vtk"]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in d.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]


def test_export_needs_a_format_and_a_free_directory(run_dir, tmp_path, capsys):
    assert main(["export", str(run_dir)]) == 2
    assert "choose a format: --vtk" in capsys.readouterr().err
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["export", str(run_dir), "--vtk", "--out", str(busy)]) == 2
    assert "holds no earlier export" in capsys.readouterr().err
    assert [p.name for p in busy.iterdir()] == ["notes.txt"]
