"""Scenario overrides: ``KEY=VALUE`` settings applied on top of a scenario, validated like the file.

One implementation for every place a user changes a scenario without editing it: ``vsp run --set``, the what-if
options of ``vsp replay`` and ``vsp.load_scenario(name, **overrides)``. Keys are dotted paths into the scenario's
tables (``camera.rate_hz``, ``errors.intrinsics_factor``); values are TOML (``60``, ``[1.1, 0.9, 1, 1]``,
``true``, ``"centroid"``), a bare word being a string (``law=pbvs``).
"""

from __future__ import annotations

import copy
import json
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any

from vsp.scenario import Scenario, ScenarioError, scenario_from_dict


def parse_value(text: str) -> Any:
    """A TOML value (number, boolean, string, array, inline table); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> ``(key, value)`` (see :func:`parse_value`).

    Raises
    ------
    ValueError
        No ``=``, or an empty key.
    """
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), parse_value(value.strip())


def flatten(overrides: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested overrides (``{"camera": {"rate_hz": 60}}``) -> dotted ones (``{"camera.rate_hz": 60}``); dotted keys
    pass through."""
    out: dict[str, Any] = {}
    for k, v in overrides.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def nest(pairs: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """Dotted ``(key, value)`` pairs -> the nested dict they describe (a later pair wins)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ScenarioError(f"{key}: {part} is set to a value, not a table")
            node = child
        node[parts[-1]] = value
    return out


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of plain scenario data (as parsed from TOML) with ``overrides`` (dotted or nested) set.

    Missing tables on the way are created; whether the key exists and the value is valid is for the scenario's
    validation to say (:func:`vsp.scenario.scenario_from_dict`).

    Raises
    ------
    ScenarioError
        A dotted key goes through a value that is not a table (``gain.x``), or a part of it is empty.
    """
    out = copy.deepcopy(dict(data))
    for key, value in flatten(overrides).items():
        parts = key.split(".")
        if not all(parts):
            raise ScenarioError(f"{key}: not a key (dotted names, e.g. camera.rate_hz)")
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ScenarioError(f"{key}: {'.'.join(parts[:i + 1])} is not a table")
            node = child
        node[parts[-1]] = value
    return out


def override_scenario(scenario: Scenario, overrides: Mapping[str, Any], source: str = "overrides") -> Scenario:
    """``scenario`` with ``overrides`` (dotted or nested) applied and validated as a file would be.

    Raises
    ------
    ScenarioError
        An unknown key, a wrong type or an out-of-range value, the message starting with ``source``.
    """
    if not overrides:
        return scenario
    try:
        data = apply_overrides(scenario.to_dict(), overrides)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
    return scenario_from_dict(data, source)


def describe(overrides: Mapping[str, Any]) -> str:
    """``overrides`` as the ``KEY=VALUE`` list a user would type."""
    return " ".join(f"{k}={json.dumps(v)}" for k, v in flatten(overrides).items())
