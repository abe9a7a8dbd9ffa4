"""A vsp recording frame by frame: the messages that share a frame's timestamp, decoded through the layout
(:mod:`vsp.layout`), with the recording's header (scenario, summary, channels, metadata, layout version).

Frames are grouped by timestamp: the recorder stamps every message of one frame with that frame's time, and
writes the frames in order.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.analysis.reader import RawMessage, ReadReport, RecordingError, decode_json, iter_messages
from vsp.layout import topics
from vsp.layout.foxglove import PayloadError, decode_image, decode_transform
from vsp.layout.version import LayoutVersionError, check_layout

Array = NDArray[np.float64]

#: The topics of one recording source: what ``vsp run`` records, or what ``vsp replay --out`` adds next to it.
SOURCE_TOPICS = topics.SOURCE_TOPICS


@dataclass
class RecordedFrame:
    """Everything recorded about one frame.

    Attributes
    ----------
    index, t, t_ns:
        Frame number and time (s, as the law saw it; ns, the messages' timestamp).
    image:
        The frame (decoded only when asked for), or None.
    features, command, error, tracking:
        The JSON payloads of ``/vsp/features``, ``/vsp/command``, ``/vsp/error``, ``/vsp/tracking`` (law
        ``planned``: s*(t)); None when missing.
    cMo_true, wMc:
        Ground truth from ``/tf/target`` and ``/tf/camera`` (None when missing).
    messages:
        Every raw message of the frame, in file order (for copying into another file).
    """

    index: int
    t: float
    t_ns: int
    image: NDArray[np.uint8] | None = None
    features: dict[str, Any] | None = None
    command: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    tracking: dict[str, Any] | None = None
    cMo_true: Array | None = None
    wMc: Array | None = None
    has_image: bool = False
    messages: list[RawMessage] = field(default_factory=list)


@dataclass
class RecordingHeader:
    """What a recording says about itself: the scenario it ran, vsp's version, the channels, the metadata."""

    scenario: dict[str, Any] | None = None
    vsp_version: str | None = None
    summary: dict[str, Any] | None = None
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    layout_version: str | None = None  # checked once the metadata is read (see vsp.layout.version)
    pre_frame_messages: list[RawMessage] = field(default_factory=list)  # e.g. the scenario message
    post_frame_messages: list[RawMessage] = field(default_factory=list)  # e.g. the summary message


_ONCE_TOPICS = {topics.SCENARIO, topics.SUMMARY}


def _check_layout(header: RecordingHeader, path: str) -> None:
    """The recording's layout version, refused when of another major version (the layout record comes first in a
    vsp file, so it is known before the first frame)."""
    try:
        header.layout_version = check_layout(header.metadata, path)
    except LayoutVersionError as e:
        raise RecordingError(str(e)) from None


def iter_frames(
    path: str | Path,
    report: ReadReport,
    header: RecordingHeader,
    images: bool = True,
    keep_messages: bool = False,
    source: str = "recorded",
) -> Iterator[RecordedFrame]:
    """The recording frame by frame.

    Parameters
    ----------
    path:
        The MCAP file.
    report:
        Filled while reading; ``report.frames``/``last_frame`` count the frames yielded.
    header:
        Filled while reading: the scenario as soon as its message is read (it comes before the first frame), the
        summary at the end, the channels seen.
    images:
        Decode ``/camera/image`` into ``RecordedFrame.image`` (else images are skipped, not even copied out).
    keep_messages:
        Keep every raw message in ``RecordedFrame.messages`` (to copy the recording).
    source:
        ``"recorded"`` (what ``vsp run`` wrote) or ``"replay"`` (what ``vsp replay --out`` added).
    """
    names = SOURCE_TOPICS[source]
    once = {names["scenario"], names["summary"]} | _ONCE_TOPICS
    pending: list[RawMessage] = []  # messages of the frame being assembled
    p = str(path)

    gaps = 0  # frames missing between two frames read (a damaged chunk in between)
    partial = 0  # frames read in part (the rest was in a damaged chunk)
    image_seen = False  # images are read (not skipped) and the recording has some

    def finish(frame_msgs: list[RawMessage]) -> RecordedFrame:
        nonlocal gaps, partial
        if header.layout_version is None:
            _check_layout(header, p)
        fr = _assemble(frame_msgs, names, images, p)
        if keep_messages:
            fr.messages = frame_msgs
        if fr.index < 0:  # a frame cut before its features/command: it follows the previous one
            fr.index = (report.last_frame + 1) if report.last_frame is not None else 0
        previous = report.last_frame if report.last_frame is not None else -1
        gaps += max(0, fr.index - previous - 1)
        if fr.features is None or fr.command is None or (not fr.has_image and image_seen):
            partial += 1
        report.frames += 1
        report.last_frame, report.last_t = fr.index, fr.t
        return fr

    # Images are the bulk of a recording: not even copied out of their chunk unless needed.
    skip = None if (images or keep_messages) else [topics.IMAGE]
    for raw in iter_messages(path, report, topics_skipped=skip, metadata=header.metadata):
        topic = raw.topic
        if topic not in header.channels:
            header.channels[topic] = raw.schema.name if raw.schema is not None else ""
            image_seen = image_seen or topic == topics.IMAGE
        if topic in once:
            obj = decode_json(raw, p)
            if topic == names["scenario"]:
                header.scenario = obj.get("scenario")
                header.vsp_version = obj.get("vsp_version")
            elif topic == names["summary"]:
                header.summary = obj
            # Written once, before the first frame (scenario) or after the last (summary), sharing their stamps.
            if topic in (topics.SUMMARY, names["summary"]):
                header.post_frame_messages.append(raw)
            else:
                header.pre_frame_messages.append(raw)
            continue
        if pending and raw.log_time != pending[0].log_time:
            yield finish(pending)
            pending = []
        pending.append(raw)
    if pending:
        yield finish(pending)
    if header.layout_version is None:
        _check_layout(header, p)
    if report.damages:
        total = (header.summary or {}).get("frames", (header.summary or {}).get("iterations"))
        # The run summary counts the frames processed; without it (cut off), the gaps in the frame numbers.
        whole = report.frames - partial
        report.frames_lost = max(0, total - whole) if isinstance(total, int) else gaps + partial
    else:
        report.frames_lost = 0
    for topic in report.messages:  # skipped topics too
        header.channels.setdefault(topic, "")
    if header.scenario is None and "scenario" in header.metadata:
        try:
            header.scenario = json.loads(header.metadata["scenario"].get("toml_json", ""))
            header.vsp_version = header.metadata["scenario"].get("vsp_version")
        except json.JSONDecodeError:
            pass


def _transform(raw: RawMessage, path: str) -> Array:
    try:
        return decode_transform(raw.data)
    except PayloadError as e:
        raise RecordingError(f"{path}: the transform on {raw.topic} at t = {raw.log_time} ns: {e}") from e


def _assemble(msgs: list[RawMessage], names: dict[str, str], images: bool, path: str) -> RecordedFrame:
    """One frame out of the messages sharing a timestamp."""
    features = command = error = tracking = None
    cMo = wMc = None
    image_data: bytes | None = None
    for raw in msgs:
        topic = raw.topic
        if topic == names["features"]:
            features = decode_json(raw, path)
        elif topic == names["command"]:
            command = decode_json(raw, path)
        elif topic == names["error"]:
            error = decode_json(raw, path)
        elif topic == names["tracking"]:
            tracking = decode_json(raw, path)
        elif topic == topics.TF_TARGET:
            cMo = _transform(raw, path)
        elif topic == topics.TF_CAMERA:
            wMc = _transform(raw, path)
        elif topic == topics.IMAGE:
            image_data = raw.data
    t_ns = msgs[0].log_time
    index: int | None = None
    t: float | None = None
    for obj in (features, command, error):
        if obj is not None and "frame" in obj:
            index = int(obj["frame"])
            t = float(obj["t"]) if "t" in obj else None
            break
    if index is None:
        index = -1  # resolved by the caller from neighbours; a frame with only an image (cut off) is rare
    if t is None:
        t = t_ns * 1e-9
    fr = RecordedFrame(index=index, t=t, t_ns=t_ns, features=features, command=command, error=error,
                       tracking=tracking, cMo_true=cMo, wMc=wMc, has_image=image_data is not None)
    if images and image_data is not None:
        try:
            fr.image = decode_image(image_data)
        except Exception as e:  # noqa: BLE001  (protobuf DecodeError and friends)
            raise RecordingError(f"{path}: the image at t = {t_ns} ns does not decode ({e})") from e
    return fr
