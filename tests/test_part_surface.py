"""The part's triangulated 3-D surface (technology.surface_mesh): the section maps lofted into a
mesh whose vertices are the maps' grid, whose values on each section plane are that section's own
per-segment values interpolated along its contour, written as .vtu and .ply that read back the
same; and a study's merge and the report writing part_surface files and their 3-D view."""

import math
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import h5py
import meshio
import numpy as np
import pytest

from vibro_openmm import report
from vibro_openmm.errors import UserError
from vibro_openmm.results import read_results
from vibro_openmm.technology.sections import surface_maps
from vibro_openmm.technology.surface_mesh import (GRID_FIELDS, grid_triangles, surface_columns,
                                                  surface_mesh, triangle_count, write_surface)

Z = (0.0, 6.0, 15.0)                     # section planes, mm
AXIS_X, AXIS_Y = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])   # normal +z
POSITION, ANGLE = np.array([3.0, -7.0]), 25.0
COLUMNS = ("coverage", "residual_stress", "mean_v_n")
N_U, N_BETWEEN = 60, 4


def polygon(vertices, closed):
    """Segments of a polyline: midpoints (M, 2), lengths, arc positions of the midpoints."""
    ends = np.vstack([vertices, vertices[:1]]) if closed else vertices
    length = np.linalg.norm(np.diff(ends, axis=0), axis=1)
    return 0.5 * (ends[1:] + ends[:-1]), length, np.cumsum(length) - 0.5 * length


def fake_section(k, rng):
    """Results of section k without a run: an ellipse (closed, its start turned from one section
    to the next) and an open arc, in the part's frame; the scene places the part shifted and
    turned. Returns the results and, per contour, the part-frame 3-D midpoints and each column."""
    z = Z[k]
    n = (40, 47, 53)[k]
    t = 2 * np.pi * np.arange(n) / n + 0.37 * k
    ellipse = np.column_stack([(9.0 - 0.2 * z) * np.cos(t), (5.0 - 0.1 * z) * np.sin(t)])
    x = np.linspace(-4.0, 4.0, 12 + 3 * k)
    arc = np.column_stack([x, 9.0 + 0.05 * x ** 2 + 0.02 * z])
    seg = {c: [] for c in ("segment", "body", "x", "y", "s", "length", "contour", "closed",
                           *COLUMNS)}
    truth = []
    rot = np.array([[math.cos(math.radians(ANGLE)), -math.sin(math.radians(ANGLE))],
                    [math.sin(math.radians(ANGLE)), math.cos(math.radians(ANGLE))]])
    seg["segment"].append(np.arange(4))           # the container's walls, body 0
    seg["body"].append(np.zeros(4, int))
    for c in ("x", "y", "s", "length", *COLUMNS):
        seg[c].append(rng.uniform(-50, 50, 4))
    seg["contour"].append(np.zeros(4, int))
    seg["closed"].append(np.ones(4, bool))
    first = 4
    for j, (verts, closed) in enumerate(((ellipse, True), (arc, False))):
        mid, length, s = polygon(verts, closed)
        m = len(mid)
        scene_xy = mid @ rot.T + POSITION
        values = {"coverage": rng.uniform(0.0, 1.0, m),
                  "residual_stress": -200.0 + 30.0 * np.sin(3 * s / s[-1]) + rng.normal(0, 5, m),
                  "mean_v_n": rng.uniform(0.1, 0.9, m)}
        values["mean_v_n"][m // 3] = np.nan                          # a segment without impacts
        seg["segment"].append(first + np.arange(m))
        seg["body"].append(np.ones(m, int))
        seg["x"].append(scene_xy[:, 0])
        seg["y"].append(scene_xy[:, 1])
        seg["s"].append(s)
        seg["length"].append(length)
        seg["contour"].append(np.full(m, j + 1))
        seg["closed"].append(np.full(m, closed))
        for c in COLUMNS:
            seg[c].append(values[c])
        first += m
        truth.append((np.array([0.0, 0.0, z]) + mid[:, :1] * AXIS_X + mid[:, 1:] * AXIS_Y,
                      values, closed))
    seg = {c: np.concatenate(v) for c, v in seg.items()}
    order = rng.permutation(len(seg["segment"]))                   # rows in any order
    seg = {c: v[order] for c, v in seg.items()}
    scene = (f'[[bodies]]\nname = "box"\n[[bodies]]\nname = "part"\nrole = "part"\n'
             f'position_mm = [{POSITION[0]}, {POSITION[1]}]\nangle_deg = {ANGLE}\n')
    res = SimpleNamespace(segments=seg, scene_toml=scene,
                          section={"origin": np.array([0.0, 0.0, z]), "axis_x": AXIS_X,
                                   "axis_y": AXIS_Y})
    return res, truth


@pytest.fixture(scope="module")
def lofted():
    rng = np.random.default_rng(7)
    sections = [fake_section(k, rng) for k in range(len(Z))]
    maps = surface_maps([r for r, _ in sections], 1, list(COLUMNS), N_U, N_BETWEEN)
    return sections, maps, surface_mesh(maps, N_BETWEEN)


def along_contour(points, mids, values, closed):
    """Each column at points lying on the polyline through the midpoints (in order of s, the
    last joined to the first when closed): linear between the two midpoints of the chord the
    point lies on. Returns the distance of each point from its chord and the values."""
    a = mids if closed else mids[:-1]
    b = np.roll(mids, -1, axis=0) if closed else mids[1:]
    ab = b - a
    t = np.clip(np.einsum("pcj,cj->pc", points[:, None] - a[None], ab) / (ab * ab).sum(-1), 0, 1)
    dist = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1)
    c = dist.argmin(axis=1)
    tc = t[np.arange(len(points)), c]
    out = {}
    for name, v in values.items():
        va, vb = (v if closed else v[:-1])[c], (np.roll(v, -1) if closed else v[1:])[c]
        out[name] = (1 - tc) * va + tc * vb
    return dist[np.arange(len(points)), c], out


def test_vertices_are_the_maps_grid(lofted):
    _, maps, mesh = lofted
    rows = (len(Z) - 1) * N_BETWEEN + 1
    assert [m["points"].shape for m in maps] == [(rows, N_U, 3)] * 2
    assert len(mesh.points) == 2 * rows * N_U
    np.testing.assert_array_equal(mesh.points, np.concatenate([m["points"].reshape(-1, 3)
                                                               for m in maps]))
    for c in COLUMNS:
        np.testing.assert_array_equal(mesh.point_data[c],
                                      np.concatenate([m[c].ravel() for m in maps]))
    assert set(mesh.point_data) == {*COLUMNS, *GRID_FIELDS}
    np.testing.assert_array_equal(np.unique(mesh.point_data["contour"]), [0, 1])


def test_triangle_count_for_closed_and_open_contours(lofted):
    _, maps, mesh = lofted
    rows = (len(Z) - 1) * N_BETWEEN + 1
    assert [m["closed"] for m in maps] == [True, False]
    tri = mesh.cells_dict["triangle"]
    assert len(tri) == triangle_count(N_U, rows, True) + triangle_count(N_U, rows, False) == \
        2 * (rows - 1) * N_U + 2 * (rows - 1) * (N_U - 1)
    # the closed contour's loft is a tube (only its two end rows are boundary), the open one a
    # strip (boundary all round); no triangle joins two contours or repeats a vertex
    contour = mesh.point_data["contour"][tri]
    assert (contour == contour[:, :1]).all()
    assert (np.diff(np.sort(tri, axis=1), axis=1) > 0).all()
    for k, expected in ((0, 2 * N_U), (1, 2 * (N_U - 1) + 2 * (rows - 1))):
        t = tri[contour[:, 0] == k]
        edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        _, count = np.unique(edges, axis=0, return_counts=True)
        assert (count <= 2).all() and (count == 1).sum() == expected
    # every triangle of the closed loft has area; the open one's ends hold zero-area triangles
    # (its samples before the first and after the last midpoint all sit on that midpoint)
    p = mesh.points[tri]
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    assert (area[contour[:, 0] == 0] > 1e-9).all()
    assert (area[contour[:, 0] == 1] > 1e-9).mean() > 0.9
    assert triangle_count(5, 2, True) == len(grid_triangles(2, 5, True)) == 10
    assert triangle_count(5, 2, False) == len(grid_triangles(2, 5, False)) == 8
    with pytest.raises(UserError, match="no quad"):
        grid_triangles(1, 5, False)


def test_values_on_each_section_plane_are_that_sections_results_along_its_contour(lofted):
    """Independently of the interpolation code: a vertex on section plane k lies on the chord
    between two consecutive segment midpoints of that section's contour (placed in the part's
    frame here, from the fake section's own geometry) and carries their values linearly."""
    sections, maps, mesh = lofted
    pd = mesh.point_data
    for k, (_, truth) in enumerate(sections):
        for c, (mids, values, closed) in enumerate(truth):
            on = (pd["section_index"] == k) & (pd["contour"] == c)
            assert on.sum() == N_U
            pts = mesh.points[on]
            np.testing.assert_allclose(pts[:, 2], Z[k], atol=1e-12)
            dist, expected = along_contour(pts, mids, values, closed)
            assert dist.max() < 1e-9
            for name in COLUMNS:
                np.testing.assert_allclose(pd[name][on], expected[name], rtol=1e-12,
                                           atol=1e-12, err_msg=f"{name}, section {k}, contour {c}")
                # and the same as the maps' row of that section
                np.testing.assert_array_equal(pd[name][on], maps[c][name][k * N_BETWEEN])
            assert np.isnan(pd["mean_v_n"][on]).any()        # the segment without impacts
    # between the planes the values are not any section's: the loft mixes them
    mid = (pd["section_index"] == 0.5) & (pd["contour"] == 0)
    assert mid.sum() == N_U and 0 < mesh.points[mid, 2].min() < Z[1]


def test_vtu_and_ply_read_back_the_same(lofted, tmp_path):
    _, _, mesh = lofted
    files = write_surface(mesh, tmp_path / "part_surface")
    assert files == [tmp_path / "part_surface.vtu", tmp_path / "part_surface.ply"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part_surface.ply", "part_surface.vtu"]
    for path in files:
        back = meshio.read(path)
        np.testing.assert_array_equal(back.points, mesh.points, err_msg=path.name)
        np.testing.assert_array_equal(back.cells_dict["triangle"], mesh.cells_dict["triangle"])
        assert set(back.point_data) == set(mesh.point_data), path.name
        for name, values in mesh.point_data.items():
            np.testing.assert_array_equal(back.point_data[name], values,
                                          err_msg=f"{path.name}: {name}")


def test_surface_columns_are_the_statistics_and_every_technology_column():
    seg = {c: None for c in ("segment", "count", "rate_density", "coverage", "ra", "problem",
                             "p0", "removal_depth", "x")}
    assert surface_columns(seg) == ["rate_density", "coverage", "ra", "p0", "removal_depth"]


# ------------------------------------------------------------------------------------------------
# a study's merge and the report write the files: two short real sections of the frustum

def test_study_merge_and_report_write_the_part_surface(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_study import TWO_SECTIONS, write_study
    from vibro_openmm import study as study_mod
    from vibro_openmm.job import JobOptions, run_job
    from vibro_openmm.scene import load_scene
    from vibro_openmm.study.merge import merge_study
    path = write_study(tmp_path, TWO_SECTIONS, "frequency_hz = [60.0]\nduration_ms = [0.2]")
    study = study_mod.load_study(path)
    tasks = study_mod.expand_study(study)
    out = tmp_path / "out"
    records = []
    for t in tasks:                 # each task run alone where the study puts it, no cluster
        d = out / "tasks" / t.id
        d.mkdir(parents=True)
        (d / "scene.toml").write_text(t.scene_toml)
        with monkeypatch.context() as m:            # the run's own report is not tested here
            m.setattr(report, "make_report", lambda paths, out: [])
            run_job(load_scene(d / "scene.toml"), d / "run", JobOptions(platform="CPU",
                                                                        progress="quiet"))
        (d / "run" / "results.h5").rename(d / "results.h5")
        records.append({"id": t.id, "status": "done", "error": "", "wall_time": 0.0})
    summary = merge_study(study, tasks, records, out)
    label = tasks[0].regime
    vtu_path, ply_path, png_path = (out / f"part_surface_{label}.{x}"
                                    for x in ("vtu", "ply", "png"))
    assert summary.surfaces == [vtu_path, ply_path] and png_path in summary.plots
    text = (out / "summary.md").read_text()
    assert f"part_surface_{label}.vtu" in text and f"part_surface_{label}.png" in text
    results = [read_results(out / "tasks" / t.id / "results.h5") for t in tasks]
    rows = study.data["execution"]["surface_rows"]
    with h5py.File(out / "study.h5") as f:
        g = f["regimes"][label]["surface"]["0"]
        grid = g["points"][()]
        stored = {c: g[c][()] for c in g if c != "points"}
    vtu, ply = meshio.read(vtu_path), meshio.read(ply_path)
    assert len(vtu.points) == grid.shape[0] * grid.shape[1]
    assert len(vtu.cells_dict["triangle"]) == triangle_count(grid.shape[1], grid.shape[0], True)
    np.testing.assert_array_equal(vtu.points, grid.reshape(-1, 3))
    # every technology column on the surface, the study.h5 maps among them
    assert set(surface_columns(results[0].segments)) <= set(vtu.point_data)
    assert "peak_residual_stress_depth" in vtu.point_data and "problem" not in vtu.point_data
    for c, values in stored.items():
        np.testing.assert_array_equal(vtu.point_data[c], values.ravel(), err_msg=c)
    for name, values in vtu.point_data.items():
        np.testing.assert_array_equal(ply.point_data[name], values, err_msg=name)
    np.testing.assert_array_equal(ply.points, vtu.points)
    # on each section plane: the section's own results along its contour (results.h5 read back;
    # the scene's placement of the part, position_mm and angle_deg, undone here)
    for k, (t, res) in enumerate(zip(tasks, results)):
        part = tomllib.loads(t.scene_toml)["bodies"][1]
        seg = res.segments
        r = np.flatnonzero(seg["body"] == 1)
        r = r[np.argsort(seg["segment"][r])]
        a = math.radians(part.get("angle_deg", 0.0))
        xy = (np.column_stack([seg["x"][r], seg["y"][r]]) - part.get("position_mm", [0, 0])) @ \
            np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]]).T
        mids = res.section["origin"] + xy[:, :1] * res.section["axis_x"] + \
            xy[:, 1:] * res.section["axis_y"]
        on = vtu.point_data["section_index"] == k
        cols = ["coverage", "residual_stress", "intensity", "ra"]
        dist, expected = along_contour(vtu.points[on], mids, {c: seg[c][r] for c in cols}, True)
        assert on.sum() == grid.shape[1] and dist.max() < 1e-9
        for c in cols:
            np.testing.assert_allclose(vtu.point_data[c][on], expected[c], rtol=1e-12, atol=1e-12,
                                       err_msg=c)
    assert np.all(np.diff(np.unique(vtu.point_data["section_index"])) == pytest.approx(1 / rows))
    # the report on the two files writes part_surface.vtu, .ply and the 3-D view, with every
    # surface column, not only those it plots (one here, to keep the test short)
    monkeypatch.setattr(report, "PLOTTED", ("residual_stress",))
    written = report.make_report([out / "tasks" / t.id / "results.h5" for t in tasks],
                                 tmp_path / "report")
    for name in ("part_surface.vtu", "part_surface.ply", "part_surface.png"):
        assert tmp_path / "report" / name in written
    again = meshio.read(tmp_path / "report" / "part_surface.vtu")
    assert len(again.points) == report.SURFACE_SAMPLES * (report.SURFACE_ROWS + 1)
    assert set(surface_columns(results[0].segments)) <= set(again.point_data)
    assert "part_surface.png" in (tmp_path / "report" / "summary.md").read_text()
