"""Bad input never ends in a traceback: every broken scene, point list, mesh, command-line value or
checkpoint is a UserError (exit code 2) that names the key or file, before the output directory is
touched. (a) the cases a tester found, one by one, through the command line; (b) a deterministic
hypothesis fuzz of a small scene through parse_scene and the up-front part of a run (prepare_job:
the section built, nothing simulated, nothing written)."""

import copy
import json
import math
import os
import pickle
import tomllib

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vibro_openmm import job as job_mod
from vibro_openmm.cli import main
from vibro_openmm.errors import UserError
from vibro_openmm.job import JobOptions, prepare_job
from vibro_openmm.scene import dump_toml, parse_scene

from test_job import BOX

BASE = tomllib.loads(BOX)
SQUARE = [[-4.0, -4.0], [4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]]


def _doc(change=None):
    doc = copy.deepcopy(BASE)
    if change is not None:
        change(doc)
    return doc


def _part_shape(shape):
    return lambda d: d["bodies"][1].update(shape=shape)


def _stl(file, **keys):
    return {"type": "stl", "file": file, "origin_mm": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0],
            **keys}


def _set(*path_value):
    *path, value = path_value

    def change(d):
        t = d
        for k in path[:-1]:
            t = t[k]
        t[path[-1]] = value
    return change


def _harmonic(**keys):
    return lambda d: d["bodies"][0]["motion"]["harmonics"][0].update(keys)


def _files(tmp_path):
    """The files the cases point to, in the scene's folder."""
    (tmp_path / "square.json").write_text(json.dumps({"points": SQUARE, "closed": True}))
    (tmp_path / "binary.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01")
    (tmp_path / "binary.csv").write_bytes(b"\xff\xfe1,2\n\x00\x01")
    (tmp_path / "empty.json").write_text("")
    (tmp_path / "truncated.json").write_text('{"points": [[1, 2], [3')
    (tmp_path / "number.json").write_text("42")
    (tmp_path / "closed_text.json").write_text(json.dumps({"points": SQUARE, "closed": "no"}))
    (tmp_path / "ragged.json").write_text(json.dumps({"points": [[1, 2], [3]], "closed": True}))
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (tmp_path / "folder.csv").mkdir()
    (tmp_path / "empty.stl").write_bytes(b"")
    (tmp_path / "random.stl").write_bytes(np.random.default_rng(1).bytes(600))
    trimesh.creation.box(extents=(8.0, 8.0, 8.0)).export(tmp_path / "part.stl")


def _points(file, **keys):
    return _part_shape({"type": "points", "file": file, **keys})


#: (id, the scene: a change of the BOX document or raw bytes, words the message must hold).
SCENE_CASES = [
    ("non-UTF-8 scene", b"[scene]\nname = '\xff\xfe'\n", ["box.toml", "UTF-8"]),
    ("binary scene", bytes(range(256)), ["box.toml", "UTF-8"]),
    ("nested 5000 deep", ("a = " + "[" * 5000 + "]" * 5000 + "\n").encode(),
     ["box.toml", "nested too deeply"]),
    ("binary JSON contour", _points("binary.json"), ["binary.json", "UTF-8"]),
    ("binary CSV contour", _points("binary.csv", closed=True), ["binary.csv", "UTF-8"]),
    ("empty JSON contour", _points("empty.json"), ["empty.json", "not valid JSON"]),
    ("truncated JSON contour", _points("truncated.json"), ["truncated.json", "not valid JSON"]),
    ("JSON contour a number", _points("number.json"), ["number.json", "a list of [x, y]"]),
    ("JSON closed a string", _points("closed_text.json"), ["closed_text.json", "closed = 'no'"]),
    ("JSON ragged points", _points("ragged.json"), ["ragged.json", "not numbers"]),
    ("JSON nested too deep", _points("deep.json", closed=True), ["deep.json", "nested too deeply"]),
    ("CSV path a directory", _points("folder.csv", closed=True), ["folder.csv", "not a file"]),
    ("empty STL", _part_shape(_stl("empty.stl")), ["empty.stl", "no usable triangle mesh"]),
    ("random STL", _part_shape(_stl("random.stl")), ["random.stl", "mesh"]),
    ("STL origin a 2-vector", _part_shape(_stl("part.stl", origin_mm=[0.0, 0.0])),
     ["shape.origin_mm = [0.0, 0.0]", "3 finite numbers"]),
    ("STL origin a string", _part_shape(_stl("part.stl", origin_mm="centre")),
     ["shape.origin_mm = 'centre'"]),
    ("STL unknown key", _part_shape(_stl("part.stl", offset_mm=[1.0, 2.0])),
     ["shape.offset_mm", "not a parameter of stl"]),
    ("points unknown key", _points("square.json", closd=True),
     ["shape.closd", "did you mean 'closed'"]),
    ("points scale -1", _points("square.json", scale=-1.0), ["shape.scale = -1.0", "> 0"]),
    ("points scale a string", _points("square.json", scale="mm"), ["shape.scale = 'mm'"]),
    ("width a string", lambda d: d["bodies"][0]["shape"].update(width_mm="ninety"),
     ["shape.width_mm = 'ninety'", "finite number"]),
    ("hole_count a string", lambda d: d["bodies"][1]["shape"].update(hole_count="two"),
     ["shape.hole_count = 'two'", "whole number"]),
    ("open_top a string", lambda d: d["bodies"][0]["shape"].update(open_top="no"),
     ["shape.open_top = 'no'", "true or false"]),
    ("shape type a list", lambda d: d["bodies"][0]["shape"].update(type=["rect_box"]),
     ["shape.type = ['rect_box']", "rect_box"]),
    ("density inf", _set("materials", "soft", "density_kg_m3", math.inf),
     ["materials.soft.density_kg_m3 = inf", "finite"]),
    ("modulus inf", _set("materials", "soft", "youngs_modulus_mpa", math.inf),
     ["youngs_modulus_mpa = inf", "finite"]),
    ("reference speed inf", _set("contact", "reference_speed_m_s", math.inf),
     ["contact.reference_speed_m_s = inf"]),
    ("duration inf", _set("run", "duration_ms", math.inf), ["run.duration_ms = inf"]),
    ("settle cap inf", _set("run", "settle_max_ms", math.inf), ["run.settle_max_ms = inf"]),
    ("field interval inf", _set("output", "field_interval_ms", math.inf),
     ["output.field_interval_ms = inf"]),
    ("processing time inf", _set("technology", "processing_time_min", math.inf),
     ["technology.processing_time_min = inf"]),
    ("processing time nan", _set("technology", "processing_time_min", math.nan),
     ["technology.processing_time_min = nan"]),
    ("frequency inf", _harmonic(frequency_hz=math.inf), ["frequency_hz = inf"]),
    ("amplitude nan", _harmonic(amplitude_mm=[math.nan, 1.0]),
     ["amplitude_mm = [nan, 1.0]", "finite numbers"]),
    ("phase inf", _harmonic(phase_deg=[math.inf, 0.0]), ["phase_deg = [inf, 0.0]"]),
    ("particle x nan", lambda d: d["media"].update(count=0, particles=[{"x_mm": math.nan,
                                                                        "y_mm": 0.0}]),
     ["media.particles[0].x_mm = nan"]),
    ("diameter 1e-9", _set("media", "diameter_mm", 1e-9),
     ["media.diameter_mm = 1e-09", "boundary segments"]),
    ("field grid 1e-6", _set("output", "field_grid_mm", 1e-6),
     ["output.field_grid_mm = 1e-06", "grid cells"]),
    ("count absurd", _set("media", "count", 10 ** 12), ["media.count = 1000000000000"]),
    ("arc tolerance absurd", lambda d: d["bodies"][0]["shape"].update(tolerance_mm=1e-300),
     ["tolerance", "points"]),
    ("fill height above the box", lambda d: d["media"].update(count=0, fill_height_mm=1e4),
     ["media.fill_height_mm = 10000.0", "container spans"]),
    ("fill height and count", _set("media", "fill_height_mm", 10.0),
     ["media.count = 40 and media.fill_height_mm = 10.0", "only one"]),
    ("no hardness", lambda d: d["materials"]["soft"].pop("hardness_mpa"),
     ["hardness_mpa", "[materials.soft]"]),
    ("modulus absurd", _set("materials", "soft", "youngs_modulus_mpa", 1e300),
     ["youngs_modulus_mpa = 1e+300", "1e7"]),
    ("reference speed absurd", _set("contact", "reference_speed_m_s", 1e300),
     ["contact.reference_speed_m_s = 1e+300", "m/s"]),
    ("motion absurd", lambda d: (d["contact"].pop("reference_speed_m_s"),
                                 _harmonic(amplitude_mm=[1e200, 1e200])(d)),
     ["motion reaches", "amplitudes in mm"]),
    ("shape absurd", lambda d: d["bodies"][0]["shape"].update(width_mm=1e300),
     ["contour 'box'", "mm from the origin"]),
    ("no media", _set("media", "count", 0), ["places no media"]),
    ("event_log a string", _set("output", "event_log", "yes"),
     ["output.event_log = 'yes'", "bool"]),
    ("trajectory -1", _set("output", "trajectory_interval_steps", -1),
     ["output.trajectory_interval_steps = -1"]),
]


def _write_scene(tmp_path, scene):
    path = tmp_path / "box.toml"
    if isinstance(scene, bytes):
        path.write_bytes(scene)
    else:
        path.write_text(dump_toml(_doc(scene)))
    return path


def _run(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def _assert_user_error(code, err, words):
    assert code == 2, err
    assert "Traceback" not in err and "vibro-openmm: error: " in err, err
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"


@pytest.mark.parametrize("name, scene, words", SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_bad_scene_exits_2_names_it_and_writes_nothing(tmp_path, capsys, name, scene, words):
    _files(tmp_path)
    path = _write_scene(tmp_path, scene)
    out = tmp_path / "out"
    code, err = _run(["run", str(path), "--out", str(out), "--engine", "serial",
                      "--progress", "quiet", "--duration", "0.05ms"], capsys)
    _assert_user_error(code, err, words)
    assert not out.exists()


def test_contour_files_are_found_next_to_the_scene_file(tmp_path, monkeypatch):
    """A relative shape file is taken from the scene file's folder, not the working directory."""
    from vibro_openmm.scene import load_scene
    from vibro_openmm.section import scene_bodies
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "square.json").write_text(json.dumps({"points": SQUARE,
                                                                  "closed": True}))
    path = tmp_path / "scenes" / "box.toml"
    path.write_text(dump_toml(_doc(_points("square.json"))))
    monkeypatch.chdir(tmp_path)
    scene = load_scene("scenes/box.toml")
    assert scene.data["bodies"][1]["shape"]["file"] == str(tmp_path / "scenes" / "square.json")
    assert scene_bodies(scene)[1].area == pytest.approx(64.0)


def test_bad_trajectory_flag_exits_2(tmp_path, capsys):
    path = _write_scene(tmp_path, None)
    out = tmp_path / "out"
    code, err = _run(["run", str(path), "--out", str(out), "--engine", "serial", "--progress",
                      "quiet", "--duration", "0.05ms", "--trajectory", "-5"], capsys)
    _assert_user_error(code, err, ["--trajectory -5"])
    assert not out.exists()


def test_out_that_is_a_file_exits_2(tmp_path, capsys):
    path = _write_scene(tmp_path, None)
    for out, words in ((tmp_path / "taken", ["is a file"]),
                       (tmp_path / "taken" / "below", ["on its path is a file"])):
        (tmp_path / "taken").write_text("mine")
        code, err = _run(["run", str(path), "--out", str(out), "--engine", "serial",
                          "--progress", "quiet", "--duration", "0.05ms"], capsys)
        _assert_user_error(code, err, [str(out)] + words)
        assert (tmp_path / "taken").read_text() == "mine"


def test_read_only_out_exits_2(tmp_path, capsys, monkeypatch):
    path = _write_scene(tmp_path, None)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.geteuid() == 0:              # root writes anywhere: stand in for a read-only directory
        real = os.access
        monkeypatch.setattr(job_mod.os, "access", lambda p, mode: False if os.path.samefile(
            p, locked) else real(p, mode))
    try:
        code, err = _run(["run", str(path), "--out", str(locked / "out"), "--engine", "serial",
                          "--progress", "quiet", "--duration", "0.05ms"], capsys)
    finally:
        locked.chmod(0o700)
    _assert_user_error(code, err, ["not writable", str(locked)])
    assert not (locked / "out").exists()


@pytest.mark.parametrize("content", [b"", pickle.dumps({"fingerprint": "x" * 50})[:20],
                                     np.random.default_rng(2).bytes(400), pickle.dumps([1, 2])],
                         ids=["empty", "truncated", "random", "not a dict"])
def test_damaged_checkpoint_on_resume_exits_2(tmp_path, capsys, content):
    path = _write_scene(tmp_path, None)
    out = tmp_path / "out"
    out.mkdir()
    (out / "checkpoint.h5").write_bytes(content)
    code, err = _run(["run", str(path), "--out", str(out), "--resume", "--engine", "serial",
                      "--progress", "quiet", "--duration", "0.05ms"], capsys)
    _assert_user_error(code, err, ["--resume", "checkpoint.h5"])
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.h5"]


# ------------------------------------------------------------------------------------- fuzzing

#: Values a mutation puts in place of a key's value.
BAD_VALUES = ["ninety", "", math.inf, -math.inf, math.nan, -1, -1.5, 0, 0.0, 1e300, 1e-300,
              2 ** 63 - 1, -(2 ** 63), True, False, [], [1, "a"], [math.nan, 1.0], [1e300, 1e300],
              [0.0, 0.0, 0.0], {}, {"deep": {"er": [1]}}, [[1, 2], [3, 4]], [{"a": 1}], 3, 0.5]


def _paths(doc, prefix=()):
    """Every key path of a document (into tables, arrays of tables and the shape tables)."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        yield prefix + (k,)
        if isinstance(v, dict) or (isinstance(v, list) and v and isinstance(v[0], dict)):
            yield from _paths(v, prefix + (k,))


def _mutate(doc, path, action, value):
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    if action == "delete":
        del parent[key]
    elif action == "unknown" and isinstance(parent, dict):
        parent["unknown_key_" + str(key)] = value
    elif action == "unknown" and isinstance(parent[key], dict):
        parent[key]["surplus"] = value
    else:
        parent[key] = value


MUTATION = st.tuples(st.integers(0, 10 ** 6), st.sampled_from(["replace", "replace", "delete",
                                                                "unknown"]),
                     st.sampled_from(BAD_VALUES))


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(MUTATION, min_size=1, max_size=3))
def test_fuzzed_scenes_fail_only_with_a_user_error(tmp_path_factory, mutations):
    doc = _doc()
    for pick, action, value in mutations:
        paths = list(_paths(doc))
        if not paths:
            break
        _mutate(doc, paths[pick % len(paths)], action, copy.deepcopy(value))
    out = tmp_path_factory.mktemp("fuzz") / "out"
    try:
        scene = parse_scene(doc)
        prepare_job(scene, out, JobOptions(engine="serial", duration=0.05, progress="quiet"))
    except UserError as err:
        assert str(err)
    assert not out.exists()
