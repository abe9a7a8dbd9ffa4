"""Message sinks: where every recorded message goes besides the MCAP file (e.g. the live view, :mod:`vsp.live`).

A sink is called, in recording order, on the thread (or process) that encodes the messages, never on the control
loop's, with ``(topic, schema, data, log_time_ns)``: the topic, its :class:`TopicSchema`, the encoded message as
written to the file, and its log time. A sink must return quickly and never block (the recorder waits for it); a
sink that raises is removed and the recording goes on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class TopicSchema:
    """How a topic's messages are encoded, as an MCAP channel says: ``message_encoding`` (``"json"``,
    ``"protobuf"``) and the schema's ``name``, ``encoding`` (``"jsonschema"``, ``"protobuf"``) and ``data``."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


class MessageSink(Protocol):
    def __call__(self, topic: str, schema: TopicSchema, data: bytes, log_time_ns: int) -> None: ...
