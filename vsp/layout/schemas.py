"""JSON schemas (draft 2020-12) of vsp's own messages, as embedded in every recording.

Every schema declares every key the writer puts in (with its type) and refuses others (``additionalProperties:
false``), so a recording describes itself completely. The scenario's schema is derived from the scenario's own
dataclasses (:mod:`vsp.scenario`), so the two cannot drift apart. Readers do not validate: they take the keys they
know and ignore the others (a newer minor layout version may add some, see :mod:`vsp.layout.version`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin

from vsp.scenario import Scenario

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_NAT = {"type": "integer", "minimum": 0}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_VEC6 = {"type": "array", "items": _NUM, "minItems": 6, "maxItems": 6}
_POINT = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
_POINTS = {"type": "array", "items": _POINT}
_INTS = {"type": "array", "items": _INT}

#: The stages a frame's time is split into (``/vsp/timing`` ``stages_ms``, ``/vsp/summary`` ``stages_ms``).
STAGES = ("acquire", "detect", "features", "law", "robot", "record")


def _obj(properties: dict[str, Any], required: list[str], top: bool = False) -> dict[str, Any]:
    head = {"$schema": "https://json-schema.org/draft/2020-12/schema"} if top else {}
    return {**head, "type": "object", "properties": properties, "required": required, "additionalProperties": False}


def _keys(keys: tuple[str, ...] | list[str], value: dict[str, Any], required: bool = True) -> dict[str, Any]:
    """An object with exactly ``keys``, each a ``value``."""
    return _obj({k: value for k in keys}, list(keys) if required else [])


# ----------------------------------------------------------------------------------------------------------------
# Schemas of dataclasses


def dataclass_schema(cls: Any, required: bool = True) -> dict[str, Any]:
    """The JSON schema of ``dataclasses.asdict`` of ``cls`` (tuples as arrays): every field, typed, and nothing
    else; ``required=False``: any subset of the fields (a partial table, as in replay overrides)."""
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    properties = {}
    for f in fields:
        choices = f.metadata.get("choices")  # a name from a registry: one of these
        properties[f.name] = {"enum": list(choices)} if choices is not None else _type_schema(hints[f.name], required)
    return _obj(properties, [f.name for f in fields] if required else [])


def _type_schema(tp: Any, required: bool) -> dict[str, Any]:
    origin = get_origin(tp)
    if origin is Literal:
        return {"enum": list(get_args(tp))}
    if origin in (Union, types.UnionType):
        return {"anyOf": [_type_schema(a, required) for a in get_args(tp)]}
    if dataclasses.is_dataclass(tp):
        return dataclass_schema(tp, required)
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0], required)}
        return {
            "type": "array", "prefixItems": [_type_schema(a, required) for a in args], "items": False,
            "minItems": len(args),
        }
    simple = {bool: _BOOL, int: _INT, float: _NUM, str: _STR}
    if tp in simple:
        return simple[tp]
    raise TypeError(f"no JSON schema for the type {tp!r}")  # a scenario type this module does not know yet


# ----------------------------------------------------------------------------------------------------------------
# Per-frame messages

_FRAME = {"frame": _INT, "t": _NUM}

FEATURES = _obj(
    {**_FRAME, "indices": _INTS, "tag_ids": _INTS, "uv": _POINTS, "uv_star": _POINTS, "tracker_path": _STR},
    ["frame", "t", "indices", "uv", "uv_star"],
    top=True,
)

ERROR = _obj(
    {**_FRAME, "error": {"type": "array", "items": _NUM}, "norm": _NUM, "max_px": _NUM_OR_NULL},
    ["frame", "t", "error", "norm"],
    top=True,
)

#: What the step made of the frame (``vsp.pipeline.step.StepResult.outcome``).
OUTCOME = {"type": "string"}

COMMAND = _obj(
    {
        **_FRAME, "velocity": _VEC6, "status": _STR, "condition_number": _NUM_OR_NULL, "law": _STR,
        "outcome": OUTCOME,
    },
    ["frame", "t", "velocity", "status"],
    top=True,
)

TIMING = _obj(
    {
        **_FRAME,
        "stages_ms": _keys(STAGES, _NUM_OR_NULL, required=False),
        "latency_ms": _NUM_OR_NULL,
        "dropped_before": _NAT,
        "dropped_total": _NAT,
        "queue_frames": _NAT,
        "writer_lag_ms": _NUM_OR_NULL,
        "writer_ms": _NUM_OR_NULL,
    },
    ["frame", "stages_ms"],
    top=True,
)

TRACKING = _obj(
    {
        **_FRAME,
        "phase": {"enum": ["tracking", "final"]},
        "t_plan": _NUM,
        "indices": _INTS,
        "uv_planned": _POINTS,
        "error_px": _POINTS,
        "max_px": _NUM,
    },
    ["frame", "t", "phase", "uv_planned", "error_px"],
    top=True,
)

PLAN = _obj(
    {
        "target": {"enum": ["known", "planar"]},
        "t_start": _NUM,
        "duration_s": _NUM,
        "dt": _NUM,
        "planning_time_ms": _NUM,
        "steps": _INT,
        "repulsive_steps": _INT,
        "margin_px": _NUM,
        "min_margin_px": _NUM,
        "Y_initial": _VEC6,
        "t": {"type": "array", "items": _NUM},
        "uv": {"type": "array", "items": _POINTS},
    },
    ["target", "t", "uv"],
    top=True,
)

# ----------------------------------------------------------------------------------------------------------------
# Once per recording

SCENARIO = _obj(
    {
        "scenario": dataclass_schema(Scenario),
        "vsp_version": _STR,
        # A replay's scenario (/replay/scenario): what it changed, and of which recording.
        "overrides": dataclass_schema(Scenario, required=False),
        "replay_of": _STR,
    },
    ["scenario"],
    top=True,
)

#: The writer's statistics (:class:`vsp.recorder.writer.WriterStats`, ``to_json``).
WRITER_STATS = _obj(
    {
        "frames": _NAT, "max_queue_frames": _NAT, "max_queue_mb": _NUM, "max_lag_ms": _NUM, "mean_lag_ms": _NUM,
        "blocked_count": _NAT, "blocked_ms": _NUM, "drain_ms": _NUM, "busy_ms": _NUM, "capacity_frames": _NAT,
        "capacity_mb": _NUM, "fell_behind": _BOOL,
    },
    [],
)

#: The world process's statistics (:class:`vsp.pipeline.processes.ProcessServoLoop`).
WORLD_STATS = _obj(
    {
        "process": _BOOL, "lockstep": _BOOL, "frames_published": _NAT, "frames_skipped_ring_full": _NAT,
        "frames_skipped_late": _NAT, "watchdog_trips": _NAT, "watchdog_periods": _NAT, "placement": _STR,
        "acquisition_ms": _NUM_OR_NULL,
    },
    [],
)

_P3 = ("p50", "p99", "max")
#: The run summary (:class:`vsp.pipeline.summary.RunSummary`, ``to_dict``: non-finite numbers are null).
SUMMARY = _obj(
    {
        "status": _STR,
        "iterations": _NAT,
        "final_error_px": _NUM_OR_NULL,
        "final_translation_error_m": _NUM_OR_NULL,
        "final_rotation_error_deg": _NUM_OR_NULL,
        "min_border_margin_px": _NUM_OR_NULL,
        "camera_path_length_m": _NUM_OR_NULL,
        "max_target_distance_m": _NUM_OR_NULL,
        "min_target_distance_m": _NUM_OR_NULL,
        "loop_rate_hz": _NUM_OR_NULL,
        "recording": {"type": ["string", "null"]},
        "law": _STR,
        "scenario": _STR,
        "condition_number_min": _NUM_OR_NULL,
        "condition_number_max": _NUM_OR_NULL,
        "frames": _NAT,
        "reason": _STR,
        "source": _STR,
        "realtime": _BOOL,
        "target_rate_hz": _NUM_OR_NULL,
        "achieved_rate_hz": _NUM_OR_NULL,
        "frames_captured": _NAT,
        "dropped_frames": _NAT,
        "lost_frames": _NAT,
        "latency_ms": _keys(_P3, _NUM_OR_NULL),
        "latency_world_ms": _keys((*_P3, "mean"), _NUM_OR_NULL, required=False),
        "latency_controller_ms": _keys((*_P3, "mean"), _NUM_OR_NULL, required=False),
        "stages_ms": _keys(STAGES, _keys((*_P3, "mean"), _NUM_OR_NULL)),
        "recorder": {"anyOf": [WRITER_STATS, {"type": "null"}]},
        "world": {"anyOf": [WORLD_STATS, {"type": "null"}]},
        "point_behind_camera": _BOOL,
    },
    ["status", "iterations"],
    top=True,
)

_INT_OR_NULL = {"type": ["integer", "null"]}
#: One damaged region of a recording (:class:`vsp.recorder.reader.Damage`).
_DAMAGE = _obj(
    {"kind": {"enum": ["truncated", "corrupted"]}, "offset": _NAT, "resumed_at": _INT_OR_NULL, "reason": _STR},
    ["kind", "offset", "resumed_at", "reason"],
)
#: What one pass over a recording could read (:class:`vsp.analysis.recording.ReadReport`, ``to_json``).
READ_REPORT = _obj(
    {
        "path": _STR, "file_size": _NAT, "complete": _BOOL, "bytes_read": _NAT, "stopped_at": _INT_OR_NULL,
        "error": _STR, "chunks": _NAT, "messages": {"type": "object", "additionalProperties": _NAT}, "frames": _NAT,
        "last_frame": _INT_OR_NULL, "last_t": _NUM_OR_NULL, "incomplete_frames": _INTS, "warning": _STR,
        "damages": {"type": "array", "items": _DAMAGE}, "messages_lost": _INT_OR_NULL, "frames_lost": _INT_OR_NULL,
    },
    [],
)
_STOP = _obj({"frame": _INT, "outcome": _STR, "reason": _STR}, ["frame", "outcome"])
#: The replay's result (:class:`vsp.replay.replay.ReplayResult`, ``to_dict``, with ``status`` and ``iterations``).
REPLAY_SUMMARY = _obj(
    {
        "status": _STR,
        "iterations": _NAT,
        "recording": _STR,
        "law": _STR,
        "overrides": dataclass_schema(Scenario, required=False),
        "what_if": _BOOL,
        "frames_replayed": _NAT,
        "commands_compared": _NAT,
        "identical": _BOOL,
        "matches": _BOOL,
        "tolerance": _NUM,
        "velocity_scale": _NUM,
        "max_diff": _NUM_OR_NULL,
        "max_diff_relative": _NUM_OR_NULL,
        "max_diff_frame": _INT_OR_NULL,
        "max_diff_component": {"type": ["string", "null"]},
        "max_abs_diff": {"type": "array", "items": _NUM_OR_NULL, "maxItems": 6},
        "first_differing_frame": _INT_OR_NULL,
        "first_frame_beyond_tolerance": _INT_OR_NULL,
        "features_compared": _NAT,
        "features_identical": _BOOL,
        "first_features_differing_frame": _INT_OR_NULL,
        "goal_identical": {"type": ["boolean", "null"]},
        "outcomes": {"type": "object", "additionalProperties": _NAT},
        "first_stop": {"anyOf": [_STOP, {"type": "null"}]},
        "complete": _BOOL,
        "read": READ_REPORT,
        "out": {"type": ["string", "null"]},
        "wall_s": _NUM_OR_NULL,
        "frames_per_s": _NUM_OR_NULL,
        "realtime_factor": _NUM_OR_NULL,
        "recorded_vsp_version": {"type": ["string", "null"]},
        "vsp_version": _STR,
        "notes": {"type": "array", "items": _STR},
    },
    ["status", "iterations"],
    top=True,
)

BY_NAME: dict[str, dict[str, Any]] = {
    "vsp.Features": FEATURES,
    "vsp.Error": ERROR,
    "vsp.Command": COMMAND,
    "vsp.Timing": TIMING,
    "vsp.Scenario": SCENARIO,
    "vsp.Summary": SUMMARY,
    "vsp.Plan": PLAN,
    "vsp.Tracking": TRACKING,
    "vsp.ReplaySummary": REPLAY_SUMMARY,
}
