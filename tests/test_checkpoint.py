"""Checkpoints are plain data in HDF5 (vibro_openmm.checkpoint): a run's checkpoint reads back leaf
for leaf; a crafted file (a pickle payload, an opaque dataset, a link) is refused with a UserError
and runs nothing; empty, random, truncated and foreign files are UserErrors; a trajectory whose
attributes PyTables would unpickle is refused. The exact resume after SIGKILL and SIGINT is tested
in test_job, test_convergence, test_interrupts and test_batch."""

import pathlib
import pickle

import h5py
import numpy as np
import pytest

import vibro_openmm
from vibro_openmm import job as job_mod
from vibro_openmm.checkpoint import FORMAT, FORMAT_VERSION, read_checkpoint, write_checkpoint
from vibro_openmm.cli import main
from vibro_openmm.errors import UserError
from vibro_openmm.system import DEMSystem

from test_job import BOX


class _Payload:
    """Unpickled, it creates the file ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def _payload(marker):
    return pickle.dumps({"fingerprint": _Payload(marker)})


def _equal(a, b, where="/"):
    """Assert that two trees are equal leaf by leaf (type, and arrays by dtype and values)."""
    assert type(a) is type(b), (where, type(a), type(b))
    if isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _equal(a[k], b[k], f"{where}{k}/")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _equal(x, y, f"{where}{i}/")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        if a.dtype.names:
            for name in a.dtype.names:
                assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), where
        else:
            assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), where
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, where


def _leaves(tree):
    if isinstance(tree, dict):
        return sum(_leaves(v) for v in tree.values())
    if isinstance(tree, (list, tuple)):
        return sum(_leaves(v) for v in tree)
    return 1


def _scene(tmp_path):
    path = tmp_path / "box.toml"
    path.write_text(BOX)
    return path


@pytest.fixture(params=["serial", "openmm"])
def written(request, tmp_path, monkeypatch):
    """A short run's last checkpoint: the tree the run wrote and the file's path."""
    trees = []
    real = job_mod.write_checkpoint

    def keep(path, tree):
        trees.append(tree)
        real(path, tree)

    monkeypatch.setattr(job_mod, "write_checkpoint", keep)
    engine = ["--engine", "serial"] if request.param == "serial" else ["--platform", "Reference"]
    out = tmp_path / "out"
    assert main(["run", str(_scene(tmp_path)), "--out", str(out), *engine, "--progress", "quiet",
                 "--duration", "0.3ms"]) == 0
    assert trees
    return trees[-1], out / "checkpoint.h5"


def test_a_runs_checkpoint_reads_back_leaf_for_leaf(written):
    tree, path = written
    back = read_checkpoint(path)
    _equal(tree, back)
    assert _leaves(back) > 50
    assert back["version"] == vibro_openmm.__version__ and isinstance(back["fingerprint"], str)
    # the objects rebuild from their states and give the same states again
    _equal(DEMSystem.from_state(back["system"]).state(), tree["system"])
    # the comparison sees a changed leaf
    back["system"]["positions"][0, 0] += 1e-12
    with pytest.raises(AssertionError):
        _equal(tree, back)


def test_the_file_holds_no_opaque_or_object_data(written):
    _, path = written
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == FORMAT and f.attrs["format_version"] == FORMAT_VERSION
        kinds = []
        f.visititems(lambda name, obj: kinds.append(obj.dtype.kind)
                     if isinstance(obj, h5py.Dataset) and obj.attrs["type"] != "str" and
                     obj.attrs["type"] != "json" else None)
    assert kinds and set(kinds) <= set("biufcV")


def test_a_pickle_payload_as_checkpoint_is_refused_and_runs_nothing(tmp_path, capsys):
    marker = tmp_path / "marker"
    payload = _payload(marker)
    pickle.loads(payload)            # the payload is live: unpickled, it makes the marker
    assert marker.exists()
    marker.unlink()
    out = tmp_path / "out"
    out.mkdir()
    (out / "checkpoint.h5").write_bytes(payload)
    code = main(["run", str(_scene(tmp_path)), "--out", str(out), "--resume", "--engine",
                 "serial", "--progress", "quiet", "--duration", "0.05ms"])
    err = capsys.readouterr().err
    assert code == 2 and "--resume" in err and "checkpoint.h5" in err and "Traceback" not in err
    assert not marker.exists()
    with pytest.raises(UserError):
        read_checkpoint(out / "checkpoint.h5")
    assert not marker.exists()


def _crafted(path, build):
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["type"] = "dict"
        build(f)


def _opaque(f, payload, kind):
    f.attrs["keys"] = '["fingerprint"]'
    ds = f.create_dataset("fingerprint", data=np.void(payload))
    ds.attrs["type"] = kind


def _string_array(f, payload):
    f.attrs["keys"] = '["fingerprint"]'
    ds = f.create_dataset("fingerprint", data=np.array([payload]))    # fixed-length bytes
    ds.attrs["type"] = "array"


def _vlen_bytes(f, payload):
    f.attrs["keys"] = '["fingerprint"]'
    ds = f.create_dataset("fingerprint", (1,), dtype=h5py.vlen_dtype(np.uint8))
    ds[0] = np.frombuffer(payload, dtype=np.uint8)
    ds.attrs["type"] = "array"


def _group_claimed_array(f, payload):
    f.attrs["keys"] = '["system"]'
    g = f.create_group("system")
    g.attrs["type"] = "array"
    g.create_dataset("x", data=np.void(payload))


def _external_link(f, payload):
    f.attrs["keys"] = '["system"]'
    f["system"] = h5py.ExternalLink("elsewhere.h5", "/")


def _unknown_type(f, payload):
    f.attrs["keys"] = '["system"]'
    ds = f.create_dataset("system", data=np.frombuffer(payload, dtype=np.uint8))
    ds.attrs["type"] = "pickle"


def _keys_mismatch(f, payload):
    f.attrs["keys"] = '["a"]'
    ds = f.create_dataset("b", data=1.0)
    ds.attrs["type"] = "float"


@pytest.mark.parametrize("build", [
    lambda f, p: _opaque(f, p, "array"), lambda f, p: _opaque(f, p, "bytes"),
    lambda f, p: _opaque(f, p, "dict"), _string_array, _vlen_bytes, _group_claimed_array, _external_link,
    _unknown_type, _keys_mismatch],
    ids=["opaque array", "opaque bytes", "opaque dict", "string array", "vlen bytes", "group as array",
         "external link", "unknown type", "keys mismatch"])
def test_a_crafted_hdf5_checkpoint_is_refused_and_runs_nothing(tmp_path, build):
    marker = tmp_path / "marker"
    path = tmp_path / "checkpoint.h5"
    _crafted(path, lambda f: build(f, _payload(marker)))
    with pytest.raises(UserError, match="checkpoint"):
        read_checkpoint(path)
    assert not marker.exists()


def test_the_writer_refuses_objects(tmp_path):
    for value in (_Payload(tmp_path / "m"), np.array([object()]), {1: 2}, np.array(["a"])):
        with pytest.raises(TypeError):
            write_checkpoint(tmp_path / "c.h5", {"x": value})
    assert not (tmp_path / "c.h5").exists()


@pytest.mark.parametrize("damage", ["empty", "random", "truncated", "version", "format", "tail"])
def test_damaged_and_foreign_files_are_user_errors(tmp_path, damage):
    path = tmp_path / "checkpoint.h5"
    write_checkpoint(path, {"fingerprint": "f", "a": np.arange(50000.0), "b": {"c": [1, 2]}})
    data = path.read_bytes()
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "random":
        path.write_bytes(np.random.default_rng(1).bytes(4000))
    elif damage == "truncated":
        path.write_bytes(data[:len(data) // 2])
    elif damage == "tail":
        path.write_bytes(data[:-1000])
    else:
        with h5py.File(path, "a") as f:
            if damage == "version":
                f.attrs["format_version"] = FORMAT_VERSION + 1
            else:
                f.attrs["format"] = "vibro-openmm results"
    with pytest.raises(UserError, match="checkpoint"):
        read_checkpoint(path)


def test_a_trajectory_with_a_pickled_attribute_is_refused_and_runs_nothing(tmp_path, capsys):
    """PyTables unpickles a byte-string attribute ending in '.' when it reads a node: the
    animation (and a resume's truncation) checks the attributes with h5py first."""
    from vibro_openmm.animation import read_frames
    from vibro_openmm.trajectory import TrajectoryWriter, check_plain_attributes
    out = tmp_path / "out"
    assert main(["run", str(_scene(tmp_path)), "--out", str(out), "--engine", "serial",
                 "--progress", "quiet", "--duration", "0.05ms", "--trajectory", "10"]) == 0
    traj = out / "trajectory.h5"
    check_plain_attributes(traj)                      # the run's own file passes
    assert read_frames(traj)["xy"].shape[0] >= 1
    marker = tmp_path / "marker"
    with h5py.File(traj, "a") as f:
        f["coordinates"].attrs["note"] = np.bytes_(pickle.dumps(_Payload(marker), protocol=0))
    with pytest.raises(UserError, match="unpickle"):
        read_frames(traj)
    system = DEMSystem.from_state(read_checkpoint(out / "checkpoint.h5")["system"])
    with pytest.raises(UserError, match="unpickle"):
        TrajectoryWriter(traj, system, keep_frames=1)     # a resume continuing the file
    assert not marker.exists()


def test_no_pickle_in_the_package():
    root = pathlib.Path(vibro_openmm.__file__).parent
    for path in root.rglob("*.py"):
        text = path.read_text()
        assert "import pickle" not in text and "pickle.load" not in text, path
