"""Recorder sinks: where every recorded message goes besides the MCAP file (e.g. the live view, :mod:`vsp.live`).

A sink (:data:`vsp.recorder.mcap_recorder.Sink`) is called, in recording order, on the thread or process that
encodes the messages for the file, never on the control loop's, with ``(topic, schema name, message encoding,
data, log_time_ns)``: the encoded message exactly as written to the file. A sink must return quickly and never
block (the recorder waits for it); a sink that raises is removed and the recording goes on.

A sink that re-publishes the messages needs the schemas themselves: :func:`topic_schema`.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass


@dataclass(frozen=True)
class TopicSchema:
    """How a topic's messages are encoded, as an MCAP channel says: ``message_encoding`` (``"json"``,
    ``"protobuf"``) and the schema's ``name``, ``encoding`` (``"jsonschema"``, ``"protobuf"``) and ``data``."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


@functools.lru_cache(maxsize=None)
def topic_schema(topic: str) -> TopicSchema:
    """The schema a vsp recording gives ``topic`` (the same bytes as the file's Schema record).

    Raises
    ------
    KeyError
        ``topic`` is not a recording topic.
    """
    from mcap_protobuf.schema import build_file_descriptor_set

    from vsp.layout import foxglove, schemas, topics

    if topic in topics.JSON_SCHEMA_OF:
        name = topics.JSON_SCHEMA_OF[topic]
        return TopicSchema(name, "jsonschema", json.dumps(schemas.BY_NAME[name]).encode(), "json")
    if topic in foxglove.PROTO_CLASSES:
        cls = foxglove.PROTO_CLASSES[topic]
        return TopicSchema(cls.DESCRIPTOR.full_name, "protobuf", build_file_descriptor_set(cls).SerializeToString(),
                           "protobuf")
    raise KeyError(f"unknown recording topic {topic!r}")


def recording_topics() -> tuple[str, ...]:
    """Every topic a vsp recording may hold (those ``vsp replay --out`` adds included)."""
    from vsp.layout import foxglove, topics

    return tuple(topics.JSON_SCHEMA_OF) + tuple(foxglove.PROTO_CLASSES)
