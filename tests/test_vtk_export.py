"""``vibro-openmm export RUN_DIR --vtk``: the ParaView time series holds the run's own arrays, read
back independently (trajectory.h5 with h5py and MDTraj, results.h5 with read_results, the
checkpoint's DEMSystem for the motion of the bodies, the .vtu files with meshio); bad input is
refused with exit code 2 and nothing written."""

import shutil
import xml.etree.ElementTree as ET

import h5py
import meshio
import mdtraj
import numpy as np
import pytest

from vibro_openmm.checkpoint import read_checkpoint
from vibro_openmm.cli import main
from vibro_openmm.results import read_results
from vibro_openmm.system import DEMSystem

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
    system = DEMSystem.from_state(read_checkpoint(run_dir / "checkpoint.h5")["system"])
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
        # each segment's arc-length bin: its estimates and 95% half-widths, read from /bins
        arc, row = res.bins["arc"], np.asarray(seg["bin"])
        for name in ("count", "rate_density", "mean_v_n", "energy_flux", "rate_density_hw",
                     "mean_v_n_hw", "energy_flux_hw"):
            np.testing.assert_array_equal(mesh.cell_data[f"bin_{name}"][1],
                                          np.asarray(arc[name])[row])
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


# ------------------------------------------------------------------------------------------------
# output.vtk_interval_steps: the series written during the run

VTK_EVERY = 50


def _with_output(**keys):
    lines = "".join(f"{k} = {v}\n" for k, v in keys.items())
    return BOX.replace("[output]\n", "[output]\n" + lines)


def test_the_run_writes_the_series_as_it_goes_and_a_resume_continues_it(tmp_path, monkeypatch):
    """A run with vtk_interval_steps and a trajectory at the same interval, cut after its fourth
    frame (a checkpoint behind the series, as after a SIGKILL) and resumed: one frame per interval
    at its time, no duplicates, the trajectory's media in every frame, and the last frame the one
    `export --vtk` makes of the finished run."""
    from vibro_openmm import vtk_export
    from vibro_openmm.job import JobOptions, run_job
    from vibro_openmm.scene import load_scene
    from vibro_openmm.section import build_section
    (tmp_path / "box.toml").write_text(_with_output(vtk_interval_steps=VTK_EVERY))
    # six intervals: the series' last frame is the run's last step
    duration = 6 * VTK_EVERY * build_section(load_scene(tmp_path / "box.toml")).dt
    out = tmp_path / "run"
    series = out / "vtk"
    real = vtk_export.VtkSeries.write

    def cut(self, *args, **kw):
        real(self, *args, **kw)
        if self.frames == 4:
            raise RuntimeError("killed")

    monkeypatch.setattr(vtk_export.VtkSeries, "write", cut)
    opts = JobOptions(platform="CPU", duration=duration, progress="quiet",
                      trajectory_interval=VTK_EVERY)
    with pytest.raises(RuntimeError, match="killed"):
        run_job(load_scene(tmp_path / "box.toml"), out, opts)
    # the interrupted run left a valid series of its four frames
    entries = _collection(series / "section.pvd")
    assert [f for _, f in entries] == [f"section_{k:06d}.vtu" for k in range(4)]
    assert sorted(p.name for p in series.iterdir()) == ["section.pvd"] + [f for _, f in entries]
    for _, name in entries:
        assert len(meshio.read(series / name).cells_dict["vertex"]) == N_MEDIA
    assert read_checkpoint(out / "checkpoint.h5")["vtk_frames"] == 3
    monkeypatch.setattr(vtk_export.VtkSeries, "write", real)
    assert main(["run", str(tmp_path / "box.toml"), "--platform", "CPU", "--out", str(out),
                 "--duration", f"{duration!r}ms", "--trajectory", str(VTK_EVERY), "--progress",
                 "quiet",
                 "--resume"]) == 0

    res = read_results(out / "results.h5")
    steps, dt = res.provenance["steps"], res.provenance["dt"]
    entries = _collection(series / "section.pvd")
    assert steps == 6 * VTK_EVERY and len(entries) == 7
    assert [f for _, f in entries] == [f"section_{k:06d}.vtu" for k in range(len(entries))]
    assert sorted(p.name for p in series.iterdir()) == ["section.pvd"] + [f for _, f in entries]
    np.testing.assert_allclose([t for t, _ in entries], np.arange(len(entries)) * VTK_EVERY * dt,
                               rtol=1e-12, atol=1e-12)
    traj = mdtraj.load(str(out / "trajectory.h5"))
    assert traj.n_frames == len(entries)
    np.testing.assert_allclose([t for t, _ in entries], traj.time, rtol=1e-6)
    with h5py.File(out / "trajectory.h5") as h:
        velocities, spin = h["velocities"][:], h["angular_velocity"][:]
    run_meshes = [meshio.read(series / name) for _, name in entries]
    for k, mesh in enumerate(run_meshes):
        media = mesh.cells_dict["vertex"][:, 0]
        np.testing.assert_allclose(mesh.points[media, :2], traj.xyz[k, :N_MEDIA, :2], rtol=1e-6,
                                   atol=1e-5)
        np.testing.assert_allclose(mesh.point_data["velocity"][media, :2],
                                   velocities[k, :N_MEDIA, :2], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(mesh.point_data["spin"][media], spin[k], rtol=1e-6, atol=1e-7)
    # the first frame, before any time is observed, carries the geometry columns only
    assert "count" not in run_meshes[0].cell_data and "bin" in run_meshes[0].cell_data
    assert "count" in run_meshes[-1].cell_data

    # export --vtk of the finished run: the same frames, the last one with the same statistics
    assert main(["export", str(out), "--vtk", "--quiet", "--out", str(tmp_path / "exported")]) == 0
    exported = _collection(tmp_path / "exported" / "section.pvd")
    assert [f for _, f in exported] == [f for _, f in entries]
    np.testing.assert_allclose([t for t, _ in exported], [t for t, _ in entries], rtol=1e-6)
    for k, (_, name) in enumerate(exported):
        a, b = meshio.read(tmp_path / "exported" / name), run_meshes[k]
        np.testing.assert_array_equal(a.cells_dict["line"], b.cells_dict["line"])
        np.testing.assert_allclose(a.points, b.points, rtol=1e-6, atol=1e-5)
        assert set(a.point_data) == set(b.point_data)
        for key in a.point_data:
            np.testing.assert_allclose(a.point_data[key], b.point_data[key], rtol=1e-6, atol=1e-5,
                                       err_msg=key)
    last_a = meshio.read(tmp_path / "exported" / exported[-1][1])
    # the export adds the bins' estimates (bin_*), which the series of the run leaves out
    assert set(last_a.cell_data) - set(run_meshes[-1].cell_data) == \
        {k for k in last_a.cell_data if k.startswith("bin_")}
    assert set(run_meshes[-1].cell_data) <= set(last_a.cell_data)
    for key, blocks in run_meshes[-1].cell_data.items():
        for x, y in zip(last_a.cell_data[key], blocks):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0, equal_nan=True, err_msg=key)


@pytest.mark.parametrize("value", ["-1", "1.5", '"x"'])
def test_a_bad_vtk_interval_exits_2_naming_the_key(tmp_path, capsys, value):
    (tmp_path / "box.toml").write_text(_with_output(vtk_interval_steps=value))
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "box.toml"), "--platform", "CPU", "--out", str(out),
                 "--progress", "quiet"]) == 2
    err = capsys.readouterr().err
    assert "output.vtk_interval_steps" in err and "Traceback" not in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["box.toml"]


def test_a_batch_refuses_the_vtk_interval(tmp_path):
    from vibro_openmm.batch import run_batched
    from vibro_openmm.errors import UserError
    from vibro_openmm.job import JobOptions
    from vibro_openmm.scene import load_scene
    (tmp_path / "box.toml").write_text(_with_output(vtk_interval_steps=VTK_EVERY))
    scenes = [load_scene(tmp_path / "box.toml")] * 2
    with pytest.raises(UserError, match="output.vtk_interval_steps = 50: a batched run writes no "
                                        "ParaView series"):
        run_batched(scenes, [tmp_path / "a", tmp_path / "b"], JobOptions(platform="CPU"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.toml"]
