"""Checkpoint files: a tree of plain data in HDF5, read back without running any code.

A checkpoint (``checkpoint.h5`` of a run, ``batch_checkpoint.h5`` of a batch, an engine state of
:func:`vibro_openmm.engine.save_checkpoint`) is a nested ``dict`` whose leaves are plain data:

* numpy arrays of booleans, integers, floats or complex numbers, and structured arrays whose
  fields are such numbers (the event logs: HDF5 compound datasets);
* numpy scalars of those types, Python ``int``, ``float``, ``bool``, ``str``, ``bytes`` and None;
* lists and tuples of any of these, and nested dicts with ``str`` keys.

:func:`write_checkpoint` stores it atomically (:mod:`vibro_openmm.atomic`: a temporary file
renamed over the target). Every HDF5 object carries an attribute ``type`` naming what it holds:
a group is a ``dict`` (attribute ``keys``: the keys in order, as a JSON list; a member per key,
named by it), a ``list`` or ``tuple`` (members ``0``, ``1``...); a dataset is an ``array``, a
numpy ``scalar``, an ``int``, ``float``, ``bool``, ``str``, ``bytes`` (a uint8 array), ``none``,
or ``json`` (a list of plain Python numbers, strings, booleans and None, written as one JSON
string). The root group's attributes ``format`` (:data:`FORMAT`) and ``format_version``
(:data:`FORMAT_VERSION`) mark the file.

:func:`read_checkpoint` rebuilds the tree from these types only: nothing in the file is
unpickled or evaluated (bytes come back as bytes, text as text), and anything else (a file that
is not HDF5, a truncated one, another format or version, an object without a known ``type``, a
dataset of opaque, variable-length or object type, a link to another object or file, a filtered
dataset) is a :class:`~vibro_openmm.errors.UserError` naming the file.
"""

import json

import numpy as np

from . import atomic
from .errors import UserError

#: The root attribute ``format`` of a checkpoint file.
FORMAT = "vibro-openmm checkpoint"
#: The root attribute ``format_version``: the layout described in the module docstring.
FORMAT_VERSION = 1

_GROUP_TYPES = ("dict", "list", "tuple")
_DATASET_TYPES = ("array", "scalar", "int", "float", "bool", "str", "bytes", "none", "json")
#: numpy dtype kinds of arrays and scalars (bool, signed, unsigned, float, complex).
_NUMERIC_KINDS = "biufc"
_PLAIN = (str, int, float, bool, type(None))


class CheckpointError(UserError):
    """A file that is not a valid checkpoint (the message names the file and the object)."""


def write_checkpoint(path, tree):
    """Write the dict ``tree`` (module docstring: the types it may hold) to ``path`` atomically.

    Raises
    ------
    TypeError
        A value of another type (an object, an array of objects or strings, a non-str key).
    """
    if not isinstance(tree, dict):
        raise TypeError(f"a checkpoint is a dict, not {type(tree).__name__}")
    with atomic.h5_file(path) as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        _write_group(f, tree, "")


def read_checkpoint(path):
    """The dict tree written by :func:`write_checkpoint` to ``path``.

    Raises
    ------
    CheckpointError (a UserError)
        The file is missing, empty, truncated, not HDF5, of another format or version, or holds
        an object that is not one of the plain types.
    """
    import h5py
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as err:
        raise CheckpointError(f"{path} is damaged or not a vibro-openmm checkpoint (not a "
                              f"readable HDF5 file: {str(err)[:120]})") from None
    try:
        with f:
            fmt, version = f.attrs.get("format"), f.attrs.get("format_version")
            if _text(fmt) != FORMAT:
                raise CheckpointError(f"{path} is not a vibro-openmm checkpoint (no format "
                                      f"attribute {FORMAT!r})")
            if not isinstance(version, (int, np.integer)) or int(version) != FORMAT_VERSION:
                raise CheckpointError(f"{path} is a vibro-openmm checkpoint of format version "
                                      f"{version!r}, not {FORMAT_VERSION}")
            tree = _read(f, "/", path)
            if not isinstance(tree, dict):
                raise CheckpointError(f"{path}: the root is not a dict")
            return tree
    except CheckpointError:
        raise
    except Exception as err:  # noqa: BLE001 - a damaged HDF5 file fails in many ways
        raise CheckpointError(f"{path} is damaged or not a vibro-openmm checkpoint "
                              f"({type(err).__name__}: {str(err)[:120]})") from None


# ------------------------------------------------------------------------------------- writing

def _write_group(group, tree, where):
    keys = list(tree)
    for k in keys:
        if not isinstance(k, str) or not k or "/" in k or k == ".":
            raise TypeError(f"checkpoint key {k!r} at {where or '/'}: keys are non-empty str "
                            "without '/'")
    group.attrs["type"] = "dict"
    group.attrs["keys"] = json.dumps(keys)
    for k in keys:
        _write(group, k, tree[k], f"{where}/{k}")


def _write(parent, name, value, where):
    if isinstance(value, dict):
        _write_group(parent.create_group(name), value, where)
        return
    if isinstance(value, list) and all(type(v) in _PLAIN for v in value):
        _dataset(parent, name, json.dumps(value), "json")
        return
    if isinstance(value, (list, tuple)):
        group = parent.create_group(name)
        group.attrs["type"] = "list" if isinstance(value, list) else "tuple"
        for i, v in enumerate(value):
            _write(group, str(i), v, f"{where}/{i}")
        return
    if isinstance(value, np.ndarray):
        _check_dtype(value.dtype, where)
        _dataset(parent, name, value, "array")
    elif isinstance(value, np.generic):
        _check_dtype(value.dtype, where)
        _dataset(parent, name, np.asarray(value), "scalar")
    elif value is None:
        _dataset(parent, name, np.int8(0), "none")
    elif isinstance(value, bool):
        _dataset(parent, name, np.bool_(value), "bool")
    elif isinstance(value, int):
        _dataset(parent, name, np.int64(value), "int")     # OverflowError beyond 64 bits
    elif isinstance(value, float):
        _dataset(parent, name, np.float64(value), "float")
    elif isinstance(value, str):
        _dataset(parent, name, value, "str")
    elif isinstance(value, (bytes, bytearray)):
        _dataset(parent, name, np.frombuffer(bytes(value), dtype=np.uint8), "bytes")
    else:
        raise TypeError(f"checkpoint value at {where}: {type(value).__name__} is not plain data "
                        "(give the object's state())")


def _check_dtype(dtype, where):
    if dtype.names is not None:
        for field in dtype.names:
            sub = dtype.fields[field][0]
            if sub.names is not None or sub.subdtype is not None or sub.kind not in _NUMERIC_KINDS:
                raise TypeError(f"checkpoint array at {where}: field {field!r} of {sub} is not "
                                "a number")
    elif dtype.kind not in _NUMERIC_KINDS:
        raise TypeError(f"checkpoint array at {where}: dtype {dtype} is not numeric")


def _dataset(parent, name, data, kind):
    if isinstance(data, str):
        import h5py
        ds = parent.create_dataset(name, data=data, dtype=h5py.string_dtype("utf-8"))
    else:
        ds = parent.create_dataset(name, data=data)
    ds.attrs["type"] = kind


# ------------------------------------------------------------------------------------- reading

def _text(value):
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError:
            return None
    return value if isinstance(value, str) else None


def _fail(path, where, why):
    raise CheckpointError(f"{path} is not a valid vibro-openmm checkpoint: {where} {why}")


def _read(obj, where, path):
    import h5py
    kind = _text(obj.attrs.get("type"))
    if isinstance(obj, h5py.Group):
        if kind not in _GROUP_TYPES:
            _fail(path, where, f"is a group of type {kind!r}, not one of {_GROUP_TYPES}")
        names = _members(obj, where, path)
        if kind == "dict":
            keys = _json(obj.attrs.get("keys"), where, path)
            if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys) or \
                    sorted(keys) != sorted(names):
                _fail(path, where, "has keys that do not match its members")
            return {k: _read(obj[k], f"{where.rstrip('/')}/{k}", path) for k in keys}
        if sorted(names) != sorted(str(i) for i in range(len(names))):
            _fail(path, where, "has members that are not 0, 1, ... of a list")
        items = [_read(obj[str(i)], f"{where}/{i}", path) for i in range(len(names))]
        return items if kind == "list" else tuple(items)
    if not isinstance(obj, h5py.Dataset):
        _fail(path, where, f"is a {type(obj).__name__}, not a group or dataset")
    if kind not in _DATASET_TYPES:
        _fail(path, where, f"is a dataset of type {kind!r}, not one of {_DATASET_TYPES}")
    if obj.id.get_create_plist().get_nfilters():
        _fail(path, where, "is a filtered dataset (a checkpoint holds none)")
    if obj.is_virtual or obj.external:
        _fail(path, where, "keeps its data in another file")
    dtype = obj.dtype
    if kind in ("str", "json"):
        if h5py.check_string_dtype(dtype) is None or obj.shape != ():
            _fail(path, where, f"of type {kind!r} is not a scalar string")
        text = obj.asstr()[()]
        return text if kind == "str" else _plain_list(_json(text, where, path), where, path)
    if dtype.kind == "O" or h5py.check_vlen_dtype(dtype) is not None or dtype.kind == "V" and \
            dtype.names is None:
        _fail(path, where, f"holds {dtype} data (opaque, variable-length or object), not numbers")
    try:
        _check_dtype(dtype, where)
    except TypeError as err:
        _fail(path, where, f"is not numeric ({err})")
    value = obj[()]
    if kind == "array":
        return np.asarray(value).reshape(obj.shape)
    if kind == "bytes":
        if dtype != np.uint8 or obj.ndim != 1:
            _fail(path, where, "of type 'bytes' is not a 1-d uint8 array")
        return np.asarray(value).tobytes()
    if obj.shape != ():
        _fail(path, where, f"of type {kind!r} is not a scalar")
    if kind == "scalar":
        return np.asarray(value)[()]
    if kind == "none":
        return None
    if kind == "bool":
        if dtype.kind != "b":
            _fail(path, where, "of type 'bool' is not a boolean")
        return bool(value)
    if kind == "int":
        if dtype.kind not in "iu":
            _fail(path, where, "of type 'int' is not an integer")
        return int(value)
    if dtype.kind != "f":
        _fail(path, where, "of type 'float' is not a float")
    return float(value)


def _members(group, where, path):
    import h5py
    names = list(group.keys())
    for name in names:
        if not isinstance(group.get(name, getlink=True), h5py.HardLink):
            _fail(path, f"{where.rstrip('/')}/{name}", "is a link (soft or to another file)")
    return names


def _json(text, where, path):
    text = _text(text)
    if text is None:
        _fail(path, where, "has no JSON text")
    try:
        return json.loads(text)
    except ValueError:
        _fail(path, where, "holds text that is not JSON")


def _plain_list(value, where, path):
    if not isinstance(value, list) or not all(type(v) in _PLAIN for v in value):
        _fail(path, where, "of type 'json' is not a list of numbers, strings, booleans and None")
    return value
