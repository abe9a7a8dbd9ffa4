"""The JSON payloads of a recording: their builders (the writers' one way to make them) and their readers.

Builders take plain values (arrays, numbers, strings) so that every writer (the live loop's recording tap, replay)
makes the same messages; they match the schemas of :mod:`vsp.layout.schemas` (a test validates fresh recordings
against them). Readers take a decoded message and return a typed record; they read the keys they know and ignore
the others, so a file of a newer minor layout version reads (see :mod:`vsp.layout.version`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _num_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def finite_or_none(x: Any) -> Any:
    """JSON-ready copy: non-finite floats become None (JSON has no nan/inf)."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# ----------------------------------------------------------------------------------------------------------------
# Builders


def features_payload(
    frame: int, t: float, indices: NDArray[np.int64], tag_ids: NDArray[Any], uv: Array, uv_star: Array,
    tracker_path: str,
) -> dict[str, Any]:
    """``vsp.Features``: the measured points (``indices`` into the target's points, pixels) and the desired ones."""
    return {
        "frame": frame,
        "t": t,
        "indices": indices.tolist(),
        "tag_ids": [int(i) for i in tag_ids],
        "uv": uv.tolist(),
        "uv_star": uv_star.tolist(),
        "tracker_path": tracker_path,
    }


def compact_json(message: Any) -> str:
    """A message as the recorder writes it (compact separators, no nan)."""
    return json.dumps(message, allow_nan=False, separators=(",", ":"))


def features_json(
    frame: int, t: float, indices: NDArray[np.int64], tag_ids: NDArray[Any], uv: Array, uv_star_json: str,
    tracker_path: str,
) -> str:
    """:func:`features_payload` serialized (:func:`compact_json`), with the desired points given already serialized
    (``compact_json(uv_star.tolist())``: the same every frame, encoded once per run). The same text."""
    head = compact_json({"frame": frame, "t": t, "indices": indices.tolist(), "tag_ids": [int(i) for i in tag_ids],
                         "uv": uv.tolist()})
    return f'{head[:-1]},"uv_star":{uv_star_json},"tracker_path":{compact_json(tracker_path)}}}'


def error_payload(frame: int, t: float, error: Array, max_px: float) -> dict[str, Any]:
    """``vsp.Error``: the law's task error, its norm, and the max pixel error (null when nothing was measured)."""
    return {
        "frame": frame,
        "t": t,
        "error": error.tolist(),
        "norm": float(np.linalg.norm(error)) if error.size else 0.0,
        "max_px": _num_or_none(max_px),
    }


def command_payload(
    frame: int, t: float, velocity: Array, status: str, condition_number: float, law: str, outcome: str
) -> dict[str, Any]:
    """``vsp.Command``: the velocity sent, the law's status and condition number, and the step's outcome."""
    return {
        "frame": frame,
        "t": t,
        "velocity": [float(x) for x in velocity],
        "status": status,
        "condition_number": _num_or_none(condition_number),
        "law": law,
        "outcome": outcome,
    }


def tracking_payload(frame: int, t: float, tracking: Mapping[str, Any]) -> dict[str, Any]:
    """``vsp.Tracking``: law ``planned``'s s*(t) and tracking error (its command's ``tracking`` extras)."""
    return {"frame": frame, "t": t, **tracking}


def timing_payload(
    frame: int, t: float, stages_ms: Mapping[str, float], latency_ms: float, dropped_before: int, dropped_total: int,
    queue_frames: int, writer_lag_ms: float, writer_ms: float,
) -> dict[str, Any]:
    """``vsp.Timing``: the frame's stage times, latency, drops and how the recording queue kept up."""
    return finite_or_none({
        "frame": frame,
        "t": t,
        "stages_ms": dict(stages_ms),
        "latency_ms": latency_ms,
        "dropped_before": dropped_before,
        "dropped_total": dropped_total,
        "queue_frames": queue_frames,
        "writer_lag_ms": writer_lag_ms,
        "writer_ms": writer_ms,
    })


def scenario_payload(
    scenario: dict[str, Any], vsp_version: str, overrides: dict[str, Any] | None = None, replay_of: str | None = None
) -> dict[str, Any]:
    """``vsp.Scenario``: the scenario (``Scenario.to_dict()``) and the vsp that ran it; a replay adds what it
    changed and which recording it replays."""
    msg: dict[str, Any] = {"scenario": scenario, "vsp_version": vsp_version}
    if overrides is not None:
        msg["overrides"] = overrides
    if replay_of is not None:
        msg["replay_of"] = replay_of
    return msg


# ----------------------------------------------------------------------------------------------------------------
# Readers


def _points(x: Any) -> Array:
    return np.asarray(x if x is not None else [], dtype=np.float64).reshape(-1, 2)


def _float_or_nan(x: Any) -> float:
    return float(x) if x is not None else math.nan


@dataclass(frozen=True)
class FeaturesRecord:
    """A ``vsp.Features`` message read back."""

    frame: int
    t: float | None
    indices: NDArray[np.int64]
    uv: Array
    uv_star: Array
    tag_ids: NDArray[np.int64]
    tracker_path: str

    @classmethod
    def read(cls, msg: Mapping[str, Any]) -> FeaturesRecord:
        return cls(
            frame=int(msg.get("frame", -1)),
            t=float(msg["t"]) if "t" in msg else None,
            indices=np.asarray(msg.get("indices", []), dtype=np.int64),
            uv=_points(msg.get("uv")),
            uv_star=_points(msg.get("uv_star")),
            tag_ids=np.asarray(msg.get("tag_ids", []), dtype=np.int64),
            tracker_path=str(msg.get("tracker_path", "")),
        )


@dataclass(frozen=True)
class CommandRecord:
    """A ``vsp.Command`` message read back (``condition_number`` nan when null; ``outcome`` "" before 1.1)."""

    frame: int
    velocity: Array
    status: str
    condition_number: float
    law: str
    outcome: str

    @classmethod
    def read(cls, msg: Mapping[str, Any]) -> CommandRecord:
        return cls(
            frame=int(msg.get("frame", -1)),
            velocity=np.asarray(msg["velocity"], dtype=np.float64),
            status=str(msg.get("status", "")),
            condition_number=_float_or_nan(msg.get("condition_number")),
            law=str(msg.get("law", "")),
            outcome=str(msg.get("outcome", "")),
        )


@dataclass(frozen=True)
class ErrorRecord:
    """A ``vsp.Error`` message read back (``max_px`` nan when null)."""

    frame: int
    error: Array
    norm: float
    max_px: float

    @classmethod
    def read(cls, msg: Mapping[str, Any]) -> ErrorRecord:
        return cls(
            frame=int(msg.get("frame", -1)),
            error=np.asarray([math.nan if v is None else v for v in msg.get("error", [])], dtype=np.float64),
            norm=_float_or_nan(msg.get("norm")),
            max_px=_float_or_nan(msg.get("max_px")),
        )


@dataclass(frozen=True)
class TrackingRecord:
    """A ``vsp.Tracking`` message read back (``indices`` None when the message has none: those of the features)."""

    frame: int
    phase: str
    indices: NDArray[np.int64] | None
    uv_planned: Array

    @classmethod
    def read(cls, msg: Mapping[str, Any]) -> TrackingRecord:
        return cls(
            frame=int(msg.get("frame", -1)),
            phase=str(msg.get("phase", "")),
            indices=np.asarray(msg["indices"], dtype=np.int64) if "indices" in msg else None,
            uv_planned=_points(msg.get("uv_planned")),
        )
