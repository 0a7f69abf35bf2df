"""Typed scenarios: dataclasses loaded from YAML with named, bounded fields.

Every scenario field may carry ``metadata={"range": (lo, hi)}`` or
``metadata={"choices": (...)}``. :func:`load_scenario` reads YAML (a file, a string
or nothing), applies ``--set key=value`` overrides (dotted keys for nested fields),
checks every key, type and bound, and raises :class:`ScenarioError` naming the key
and the allowed range; the result is built with Drake's ``yaml_load_typed``.
:func:`dump_scenario` writes the resolved scenario next to every result so a run can
be repeated exactly (``yaml_dump_typed``).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed


class ScenarioError(ValueError):
    """A scenario key is unknown, of the wrong type or out of range."""


def field(default, *, range=None, choices=None, doc: str = ""):  # noqa: A002 - mirrors dataclasses.field
    """A dataclass field with bounds and a one-line description."""
    md = {"doc": doc}
    if range is not None:
        md["range"] = tuple(range)
    if choices is not None:
        md["choices"] = tuple(choices)
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda d=default: _copy(d), metadata=md)
    return dataclasses.field(default=default, metadata=md)


def _copy(x):
    return copy.deepcopy(x)


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_value(key: str, value, tp, md: dict):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{key}: expected a mapping of the fields of {tp.__name__}, got {value!r}")
        _check_mapping(key + ".", value, tp)
        return
    if origin is list:
        (item_tp,) = typing.get_args(tp) or (object,)
        if not isinstance(value, list):
            raise ScenarioError(f"{key}: expected a list of {_type_name(item_tp)}, got {value!r}")
        for i, v in enumerate(value):
            _check_value(f"{key}[{i}]", v, item_tp, md)
        return
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true or false, got {value!r}")
        return
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key}: expected an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{key}: expected a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{key}: expected a string, got {value!r}")
    if "range" in md:
        lo, hi = md["range"]
        if not (lo <= value <= hi):
            raise ScenarioError(f"{key} = {value!r} is out of range: allowed [{lo}, {hi}]")
    if "choices" in md and value not in md["choices"]:
        raise ScenarioError(f"{key} = {value!r} is not allowed: choose one of {', '.join(map(str, md['choices']))}")


def _check_mapping(prefix: str, data: dict, schema):
    hints = typing.get_type_hints(schema)
    fields = {f.name: f for f in dataclasses.fields(schema)}
    for key, value in data.items():
        if key not in fields:
            raise ScenarioError(f"unknown key {prefix}{key!s}: allowed keys are {', '.join(fields)}")
        _check_value(prefix + key, value, hints[key], dict(fields[key].metadata))


def _parse_override(text: str):
    if "=" not in text:
        raise ScenarioError(f"--set expects key=value, got {text!r}")
    key, raw = text.split("=", 1)
    return key.strip(), yaml.safe_load(raw)


def _apply_override(data: dict, schema, key: str, value):
    parts = key.split(".")
    node, tp = data, schema
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(tp):
            raise ScenarioError(f"unknown key {key}: {'.'.join(parts[:i])} has no fields")
        names = [f.name for f in dataclasses.fields(tp)]
        if part not in names:
            raise ScenarioError(f"unknown key {'.'.join(parts[: i + 1])}: allowed keys are {', '.join(names)}")
        hint = typing.get_type_hints(tp)[part]
        if i == len(parts) - 1:
            if hint is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            node[part] = value
        else:
            node = node.setdefault(part, {})
            tp = hint


def _floatify(data, schema):
    """YAML ``1`` for a float field is fine for a person; convert before typed loading."""
    hints = typing.get_type_hints(schema)
    for key, value in list(data.items()):
        tp = hints[key]
        if tp is float and isinstance(value, int) and not isinstance(value, bool):
            data[key] = float(value)
        elif typing.get_origin(tp) is list and typing.get_args(tp) == (float,) and isinstance(value, list):
            data[key] = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        elif dataclasses.is_dataclass(tp) and isinstance(value, dict):
            _floatify(value, tp)


def load_scenario(schema, source=None, overrides=()):
    """Build a validated ``schema`` instance from YAML ``source`` plus ``overrides``.

    ``source``: None (defaults), a path, or YAML text. ``overrides``: ``"a.b=value"``.
    """
    data = {}
    if source is not None:
        text = Path(source).read_text() if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source and Path(source).is_file()) else source
        loaded = yaml.safe_load(text)
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ScenarioError(f"scenario must be a mapping of keys, got {type(loaded).__name__}")
        data = loaded
    for item in overrides:
        key, value = _parse_override(item) if isinstance(item, str) else item
        _apply_override(data, schema, key, value)
    _check_mapping("", data, schema)
    _floatify(data, schema)
    obj = yaml_load_typed(schema=schema, data=yaml.safe_dump(data), allow_schema_with_no_yaml=True) if data else schema()
    validate(obj)
    return obj


def validate(obj, prefix: str = ""):
    """Check the bounds of every field of a scenario instance (also of defaults)."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            validate(value, prefix + f.name + ".")
        else:
            _check_value(prefix + f.name, value, hints[f.name], dict(f.metadata))
    check = getattr(obj, "check", None)
    if callable(check):
        check()


def dump_scenario(obj, path: Path | None = None) -> str:
    text = yaml_dump_typed(obj)
    if path is not None:
        Path(path).write_text(text)
    return text
