"""Typed conversion of a scenario's TOML tables into its frozen dataclass sections (:mod:`vsp.scenario`).

Each value is checked against its field's type hint (Literal, unions, tuples, nested dataclasses, bool, int, float,
str) and the field's metadata (ranges ``lo`` / ``hi`` / ``lo_open``, ``choices`` from a registry, ``required``,
``allow_empty``); the first problem raises a :class:`ScenarioError` naming the dotted key, e.g.
``camera.px: must be > 0, got -600.0``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the file, the key and the value."""



def _to_plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_plain(v) for v in x]
    return x


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_name(args[0])}"
        return f"array of {len(args)} numbers"
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def _check_range(value: float, meta: typing.Mapping[str, Any], key: str) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None:
        if meta.get("lo_open") and not value > lo:
            raise ScenarioError(f"{key}: must be > {lo}, got {value!r}")
        if not meta.get("lo_open") and not value >= lo:
            raise ScenarioError(f"{key}: must be >= {lo}, got {value!r}")
    if hi is not None and not value <= hi:
        raise ScenarioError(f"{key}: must be <= {hi}, got {value!r}")


def _convert(value: Any, tp: Any, key: str, meta: typing.Mapping[str, Any]) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        if value not in get_args(tp) or isinstance(value, bool):
            raise ScenarioError(f"{key}: must be one of {_type_name(tp)}, got {value!r}")
        return value
    if origin in (Union, types.UnionType):
        errors = []
        for option in get_args(tp):
            try:
                return _convert(value, option, key, meta)
            except ScenarioError as e:
                errors.append(str(e))
        raise ScenarioError(f"{key}: must be {_type_name(tp)}, got {value!r}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{key}: must be a table, got {value!r}")
        return _build(tp, value, key)
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key}: must be {_type_name(tp)}, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            if len(value) == 0 and not meta.get("allow_empty"):
                raise ScenarioError(f"{key}: must not be empty")
            return tuple(_convert(v, args[0], f"{key}[{i}]", meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{key}: must have {len(args)} elements, got {len(value)}")
        return tuple(_convert(v, a, f"{key}[{i}]", meta) for i, (v, a) in enumerate(zip(value, args, strict=False)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key}: must be an integer, got {value!r}")
        _check_range(value, meta, key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{key}: must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{key}: must be finite, got {value!r}")
        _check_range(value, meta, key)
        return value
    if tp is str:
        choices = meta.get("choices")
        if choices is not None:  # a name from a registry (e.g. the laws of vsp.control.registry)
            if not isinstance(value, str) or value not in choices:
                raise ScenarioError(f"{key}: must be one of {' | '.join(map(repr, choices))}, got {value!r}")
            return value
        if not isinstance(value, str) or not value:
            raise ScenarioError(f"{key}: must be a non-empty string, got {value!r}")
        return value
    raise TypeError(f"unsupported scenario type {tp!r} for {key}")  # a bug in the schema, not in the file


def _build(cls: Any, table: dict[str, Any], prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        where = f"{prefix}." if prefix else ""
        known = ", ".join(sorted(fields))
        raise ScenarioError(f"{where}{unknown[0]}: unknown key (known keys here: {known})")
    missing = [f.name for f in fields.values() if f.metadata.get("required") and f.name not in table]
    if missing:
        where = f"{prefix}." if prefix else ""
        raise ScenarioError(f"{where}{missing[0]}: missing key (required here: {', '.join(missing)})")
    values = {}
    for name, value in table.items():
        key = f"{prefix}.{name}" if prefix else name
        values[name] = _convert(value, hints[name], key, fields[name].metadata)
    return cls(**values)
