"""JSON schemas (draft 2020-12) of vsp's own messages."""

from __future__ import annotations

from typing import Any

_NUM = {"type": "number"}
_VEC6 = {"type": "array", "items": _NUM, "minItems": 6, "maxItems": 6}
_POINTS = {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}}
_NUM_OR_NULL = {"type": ["number", "null"]}


def _obj(properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "properties": properties,
        "required": required,
    }


FEATURES = _obj(
    {
        "frame": {"type": "integer"},
        "t": _NUM,
        "indices": {"type": "array", "items": {"type": "integer"}},
        "tag_ids": {"type": "array", "items": {"type": "integer"}},
        "uv": _POINTS,
        "uv_star": _POINTS,
        "tracker_path": {"type": "string"},
    },
    ["frame", "t", "indices", "uv", "uv_star"],
)

ERROR = _obj(
    {
        "frame": {"type": "integer"},
        "t": _NUM,
        "error": {"type": "array", "items": _NUM},
        "norm": _NUM,
        "max_px": _NUM_OR_NULL,
    },
    ["frame", "t", "error", "norm"],
)

COMMAND = _obj(
    {
        "frame": {"type": "integer"},
        "t": _NUM,
        "velocity": _VEC6,
        "status": {"type": "string"},
        "condition_number": _NUM_OR_NULL,
        "law": {"type": "string"},
    },
    ["frame", "t", "velocity", "status"],
)

TIMING = _obj(
    {
        "frame": {"type": "integer"},
        "t": _NUM,
        "stages_ms": {"type": "object", "additionalProperties": _NUM},
        "latency_ms": _NUM,
        "dropped_before": {"type": "integer", "minimum": 0},
        "dropped_total": {"type": "integer", "minimum": 0},
        "queue_frames": {"type": "integer", "minimum": 0},
        "writer_lag_ms": _NUM_OR_NULL,
        "writer_ms": _NUM_OR_NULL,
    },
    ["frame", "stages_ms"],
)

SCENARIO = _obj({"scenario": {"type": "object"}, "vsp_version": {"type": "string"}}, ["scenario"])

_PERCENTILES = {"type": "object", "additionalProperties": _NUM_OR_NULL}
SUMMARY = _obj(
    {
        "status": {"type": "string"},
        "iterations": {"type": "integer"},
        "frames": {"type": "integer", "minimum": 0},
        "frames_captured": {"type": "integer", "minimum": 0},
        "dropped_frames": {"type": "integer", "minimum": 0},
        "realtime": {"type": "boolean"},
        "target_rate_hz": _NUM_OR_NULL,
        "achieved_rate_hz": _NUM_OR_NULL,
        "latency_ms": _PERCENTILES,
        "stages_ms": {"type": "object", "additionalProperties": _PERCENTILES},
        "recorder": {"type": ["object", "null"]},
    },
    ["status", "iterations"],
)

PLAN = _obj(
    {
        "target": {"type": "string"},
        "t_start": _NUM,
        "duration_s": _NUM,
        "dt": _NUM,
        "planning_time_ms": _NUM,
        "steps": {"type": "integer"},
        "repulsive_steps": {"type": "integer"},
        "margin_px": _NUM,
        "min_margin_px": _NUM,
        "Y_initial": _VEC6,
        "t": {"type": "array", "items": _NUM},
        "uv": {"type": "array", "items": _POINTS},
    },
    ["target", "t", "uv"],
)

TRACKING = _obj(
    {
        "frame": {"type": "integer"},
        "t": _NUM,
        "phase": {"enum": ["tracking", "final"]},
        "t_plan": _NUM,
        "indices": {"type": "array", "items": {"type": "integer"}},
        "uv_planned": _POINTS,
        "error_px": _POINTS,
        "max_px": _NUM,
    },
    ["frame", "t", "phase", "uv_planned", "error_px"],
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
}
