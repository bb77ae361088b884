"""Declarative checking of scene and study files: keys with units, defaults, allowed values.

A schema is a mapping from key to :class:`Key` (a value) or :class:`Table` (a sub-table, or an array
of tables). :func:`check` walks a parsed TOML document against it and returns a plain dict with every
default filled in; any unknown key, wrong type or bad value raises
:class:`~vibro_openmm.errors.UserError` naming the full key path, the value and what is allowed
(with the nearest known key for a misspelling). :func:`reference_markdown` renders the schema as the
reference page of the docs, so the docs cannot drift from the code.
"""

import difflib
import math
from dataclasses import dataclass, field

from .errors import UserError

_TYPES = {"float": (int, float), "int": (int,), "str": (str,), "bool": (bool,),
          "list": (list,), "table": (dict,)}


@dataclass(frozen=True)
class Key:
    """One value: ``kind`` in float/int/str/bool/list, a default (``None``: optional, no value,
    ``REQUIRED``: must be given), a check ``(value) -> bool`` with the text of what is allowed, and
    the documentation (the unit is in the key's name)."""

    kind: str
    default: object = None
    doc: str = ""
    check: object = None
    allowed: str = ""
    choices: tuple = ()
    length: int = 0


@dataclass(frozen=True)
class Table:
    """A sub-table (``array=False``) or array of tables (``array=True``), or a table of named
    sub-tables of one schema (``named=True``, e.g. ``[materials.steel]``)."""

    keys: dict = field(default_factory=dict)
    doc: str = ""
    array: bool = False
    named: bool = False


REQUIRED = object()


def _fail(path, value, allowed):
    raise UserError(f"{path} = {value!r}: {allowed}")


def _check_value(path, spec, value):
    """The checked value of one key: its type, a finite number for a float (TOML's inf and nan
    never make sense in a scene: a positive number is a finite one), then the key's own check."""
    kinds = _TYPES[spec.kind]
    if isinstance(value, bool) and spec.kind != "bool":
        _fail(path, value, f"expected a {spec.kind}")
    if not isinstance(value, kinds):
        _fail(path, value, f"expected a {spec.kind}" + (f" ({spec.allowed})" if spec.allowed else ""))
    if spec.kind == "float":
        value = float(value)
        if not math.isfinite(value):
            _fail(path, value, spec.allowed if "finite" in spec.allowed else
                  "give a finite number" + (f" ({spec.allowed})" if spec.allowed else ""))
    if spec.choices and value not in spec.choices:
        near = difflib.get_close_matches(str(value), [str(c) for c in spec.choices], n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        _fail(path, value, f"allowed values are {', '.join(map(repr, spec.choices))}{hint}")
    if spec.length and len(value) != spec.length:
        _fail(path, value, f"give a list of {spec.length} numbers")
    if spec.kind == "list" and spec.length:
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                _fail(path, value, f"give a list of {spec.length} numbers")
        value = [float(v) for v in value]
        if not all(math.isfinite(v) for v in value):
            _fail(path, value, f"give a list of {spec.length} finite numbers (no inf or nan)")
    if spec.check is not None and not spec.check(value):
        _fail(path, value, spec.allowed or "value out of range")
    return value


def _check_table(path, schema, doc):
    if not isinstance(doc, dict):
        _fail(path, doc, "expected a table")
    out = {}
    for key in doc:
        if key not in schema:
            near = difflib.get_close_matches(key, list(schema), n=1, cutoff=0.6)
            hint = f"did you mean '{near[0]}'?" if near else \
                f"known keys here: {', '.join(sorted(schema))}"
            raise UserError(f"unknown key '{_join(path, key)}': {hint}")
    for key, spec in schema.items():
        sub = _join(path, key)
        if isinstance(spec, Table):
            value = doc.get(key, [] if spec.array else {})
            if spec.array:
                if not isinstance(value, list):
                    _fail(sub, value, "expected an array of tables ([[...]])")
                out[key] = [_check_table(f"{sub}[{i}]", spec.keys, v) for i, v in enumerate(value)]
            elif spec.named:
                if not isinstance(value, dict):
                    _fail(sub, value, "expected a table of named tables")
                out[key] = {name: _check_table(_join(sub, name), spec.keys, v)
                            for name, v in value.items()}
            else:
                out[key] = _check_table(sub, spec.keys, value)
        elif key in doc:
            out[key] = _check_value(sub, spec, doc[key])
        elif spec.default is REQUIRED:
            raise UserError(f"missing key '{sub}': {spec.doc}")
        else:
            out[key] = spec.default
    return out


def _join(path, key):
    return f"{path}.{key}" if path else key


def check(schema, doc, path=""):
    """Validate ``doc`` (a parsed TOML dict) against ``schema``; return it with defaults filled in."""
    return _check_table(path, schema, doc)


def reference_markdown(schema, title):
    """Render ``schema`` as a Markdown reference: one table of keys per (sub-)table."""
    lines = [f"# {title}", "",
             "Generated from the code (`vibro_openmm.scene.SCENE_SCHEMA`); every key that carries a "
             "unit says it in its name.", ""]

    def walk(path, keys, doc, header):
        if header:
            lines.extend([f"## `{header}`", ""])
        if doc:
            lines.extend([doc, ""])
        rows = [(k, s) for k, s in keys.items() if isinstance(s, Key)]
        if rows:
            lines.extend(["| key | type | default | meaning |", "| --- | --- | --- | --- |"])
            for k, s in rows:
                default = "required" if s.default is REQUIRED else (
                    "(none)" if s.default is None else f"`{s.default!r}`")
                allowed = f"; one of {', '.join(f'`{c}`' for c in s.choices)}" if s.choices else (
                    f" ({s.allowed})" if s.allowed else "")
                lines.append(f"| `{k}` | {s.kind} | {default} | {s.doc}{allowed} |")
            lines.append("")
        for k, s in keys.items():
            if isinstance(s, Table):
                sub = _join(path, k)
                shown = f"[[{sub}]]" if s.array else (f"[{sub}.NAME]" if s.named else f"[{sub}]")
                walk(sub, s.keys, s.doc, shown)

    walk("", schema, "", None)
    return "\n".join(lines) + "\n"
