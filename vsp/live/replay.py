"""``vsp replay FILE --live [HOST:]PORT [--rate R]``: a recording streamed to Foxglove at its own rate (``R`` times
it), for demos and reviews: every topic on the file's own schemas, messages sent when their log time is due.

The file is read twice: once to check it whole (a damaged or non-vsp file is refused before anything is streamed)
and to collect its channels, which are all advertised before the first message; then to stream.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vsp.export.source import SourceRecording
from vsp.live.server import LiveServer
from vsp.recorder.sink import TopicSchema

log = logging.getLogger(__name__)


@dataclass
class Streamed:
    """What one streamed replay sent: messages per topic, the recording's span and the wall-clock time taken."""

    counts: dict[str, int] = field(default_factory=dict)
    span_s: float = 0.0
    seconds: float = 0.0
    stopped: bool = False


def recording_channels(path: str | Path) -> dict[str, TopicSchema]:
    """Every topic of a vsp recording and its schema, after checking the whole file.

    Raises
    ------
    RecordingError
        Not MCAP, damaged, or not a vsp recording.
    """
    source = SourceRecording(path)
    out: dict[str, TopicSchema] = {}
    for raw in source.messages():
        if raw.topic not in out:
            s = raw.schema
            out[raw.topic] = TopicSchema(s.name if s else "", s.encoding if s else "", bytes(s.data) if s else b"",
                                         raw.channel.message_encoding)
    source.check()
    return out


def stream_recording(
    path: str | Path,
    server: LiveServer,
    rate: float = 1.0,
    stop: Callable[[], bool] = lambda: False,
    sleep: Callable[[float], None] = time.sleep,
) -> Streamed:
    """Stream the recording at ``path`` to ``server``, ``rate`` times its own speed; ``stop()`` ends it early."""
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"--rate must be > 0, got {rate}")
    channels = recording_channels(path)
    server.advertise_all(channels.items())
    result = Streamed()
    t0_wall = time.perf_counter()
    t0_log: int | None = None
    for raw in SourceRecording(path).messages():
        if stop():
            result.stopped = True
            break
        if t0_log is None:
            t0_log = raw.log_time
        due = (raw.log_time - t0_log) * 1e-9 / rate
        wait = due - (time.perf_counter() - t0_wall)
        if wait > 0:
            sleep(wait)
        server.publish(raw.topic, bytes(raw.data), raw.log_time)
        result.counts[raw.topic] = result.counts.get(raw.topic, 0) + 1
        result.span_s = (raw.log_time - t0_log) * 1e-9
    result.seconds = time.perf_counter() - t0_wall
    return result
