"""A scenario written back as a complete TOML file: every key, its value, and a comment with its type and default.

Generated from the dataclasses of :mod:`vsp.scenario` (their fields, types, ranges and defaults), so a new key
shows up here by itself. The text parses back to the same scenario (``vsp scenarios --show NAME`` is a template
``vsp run`` accepts as it is).
"""

from __future__ import annotations

import dataclasses
import json
import math
import textwrap
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, Union, get_args, get_origin

from vsp.scenario import Scenario

_COMMENT_COLUMN = 34
_WIDTH = 118


def toml_value(x: Any) -> str:
    """One TOML value: a string, boolean, number, array, or inline table (a dataclass or a mapping)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        x = {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}
    if isinstance(x, Mapping):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in x.items()) + " }" if x else "{}"
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            raise ValueError(f"{x!r} has no TOML form a scenario accepts")
        return repr(x)
    if isinstance(x, str):
        return json.dumps(x)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in x) + "]"
    raise TypeError(f"no TOML form for {type(x).__name__}")


def describe_type(tp: Any, meta: Mapping[str, Any]) -> str:
    """What a key accepts, in the words of ``docs/scenario.md`` (``number > 0``, ``"ibvs" | "pbvs"``, ...)."""
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(json.dumps(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(describe_type(a, meta) for a in get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "table { " + ", ".join(f.name for f in dataclasses.fields(tp)) + " }"
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {describe_type(args[0], {})}"
        return f"array of {len(args)} {_range_text('numbers', meta)}"
    if tp is bool:
        return "true | false"
    if tp is str:
        choices = meta.get("choices")  # a name from a registry (the laws, interaction matrices, depth sources)
        return " | ".join(json.dumps(c) for c in choices) if choices else "string"
    if tp is int:
        return _range_text("integer", meta)
    if tp is float:
        return _range_text("number", meta)
    return getattr(tp, "__name__", str(tp))


def _range_text(noun: str, meta: Mapping[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and hi is not None:
        return f"{noun} in [{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{noun} {'>' if meta.get('lo_open') else '>='} {lo:g}"
    if hi is not None:
        return f"{noun} <= {hi:g}"
    return noun


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _line(key: str, value: Any, f: dataclasses.Field[Any], tp: Any) -> str:
    text = f"{key} = {toml_value(value)}"
    default = "required" if f.metadata.get("required") else f"default {toml_value(_default(f))}"
    comment = f"# {describe_type(tp, f.metadata)}; {default}"
    return f"{text:<{_COMMENT_COLUMN - 1}} {comment}" if len(text) < _COMMENT_COLUMN - 1 else f"{text}  {comment}"


def _summary(cls: Any) -> str:
    """The first sentence of a section's docstring, without reST markup."""
    doc = " ".join((cls.__doc__ or "").split("\n\n")[0].split())
    return doc.replace("``", "")


def _comment(text: str) -> list[str]:
    """``text`` as ``#`` comment lines of at most :data:`_WIDTH` characters (an empty line for an empty text)."""
    return [f"# {line}" for line in textwrap.wrap(text, _WIDTH - 2)] or ["#"]


def scenario_toml(scenario: Scenario, header: str = "") -> str:
    """``scenario`` as a complete TOML file: every key of every section, each with a comment giving what it accepts
    and its default (or ``required``); ``header`` (lines of text) goes first, as comments."""
    out = [line for paragraph in header.splitlines() for line in _comment(paragraph)]
    hints = typing.get_type_hints(Scenario)
    sections = []
    first = ["schema_version"]  # the version first, as in every shipped file
    fields = sorted(dataclasses.fields(Scenario), key=lambda f: f.name not in first)
    for f in fields:
        value = getattr(scenario, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            sections.append((f, value))
        else:
            out.append(_line(f.name, value, f, hints[f.name]))
    for f, value in sections:
        cls = hints[f.name]
        out += ["", *_comment(_summary(cls)), f"[{f.name}]"]
        section_hints = typing.get_type_hints(cls)
        for sf in dataclasses.fields(cls):
            out.append(_line(sf.name, getattr(value, sf.name), sf, section_hints[sf.name]))
    return "\n".join(out) + "\n"
