"""MCAP writer for vsp recordings: Foxglove protobuf schemas for images, annotations, calibration and transforms,
JSON (with a JSON schema) for vsp's own messages. All messages of one frame share its timestamp. What goes on each
topic is the layout's (:mod:`vsp.layout`); the recorder writes it.

A :class:`Recorder` is used from one thread at a time: the servo loop hands it to a
:class:`~vsp.recorder.writer.BackgroundWriter` thread while it runs. Topics and schemas: ``docs/recording.md``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import IO, Any, Callable, Protocol

import numpy as np
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from google.protobuf.message import Message
from mcap.records import Channel, Schema
from mcap.records import Message as McapMessage
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from vsp.camera import CameraIntrinsics
from vsp.layout import foxglove, schemas, topics, version
from vsp.recorder.output import OutputFile


class RawMessage(Protocol):
    """A message as read from a recording (e.g. :class:`vsp.analysis.recording.RawMessage`), to copy."""

    @property
    def channel(self) -> Channel: ...

    @property
    def schema(self) -> Schema | None: ...

    @property
    def message(self) -> McapMessage: ...


log = logging.getLogger(__name__)

#: Topic -> JSON schema name, and topic -> protobuf class, of everything a recorder writes (``vsp check`` reads them).
_JSON_TOPICS = topics.JSON_SCHEMA_OF
_PROTO_TOPICS: dict[str, type[Message]] = foxglove.PROTO_CLASSES
# A message on one of these is a frame: the first one puts the recording in place of its output path.
_FRAME_TOPICS = frozenset(topics.PER_FRAME) | {topics.TF_CAMERA, topics.TF_TARGET, topics.TF_TARGET_ESTIMATED}


#: A sink receives every message the recorder writes: (topic, schema name, message encoding, data, log_time ns).
Sink = Callable[[str, str, str, bytes, int], None]


def _version() -> str:
    from vsp import __version__

    return __version__


class Recorder:
    """Writes one run into an MCAP file.

    Parameters
    ----------
    output:
        File path or binary stream.
    compression:
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
    chunk_size:
        Bytes per chunk: a run killed without warning loses at most the chunk being written.
    library:
        What wrote the file (the MCAP header's ``library``), after ``vsp <version>``: e.g. ``"replay"``.
    force:
        A path that exists may be replaced (else :class:`~vsp.recorder.output.OutputError`).

    Every file starts with the layout's metadata record (:func:`vsp.layout.version.layout_metadata`). A path is
    written safely (:mod:`vsp.recorder.output`): into a locked temporary file next to it, put in place at the first
    frame (the first message on a per-frame topic) or at :meth:`close`; :meth:`abort` before the first frame leaves
    nothing behind (and an existing file as it was).
    """

    def __init__(
        self,
        output: str | Path | IO[bytes],
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        library: str = "",
        force: bool = False,
    ) -> None:
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f"compression must be one of {sorted(kinds)}, got {compression!r}")
        self._output: OutputFile | None = None
        if isinstance(output, (str, Path)):
            self._output = OutputFile(output, force=force)
            self.path: Path | None = self._output.path
            self._stream: IO[bytes] = self._output.open()
        else:
            self.path = None
            self._stream = output
        self._committed = self._output is None
        try:
            self._writer = Writer(
                self._stream, chunk_size=chunk_size, compression=kinds[compression], enable_data_crcs=True
            )
            self._writer.start(profile="", library=f"vsp {_version()}" + (f" {library}" if library else ""))
            self._writer.add_metadata(version.METADATA_NAME, version.layout_metadata())
        except BaseException:
            if self._output is not None:
                self._output.discard()
            raise
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._copied_schemas: dict[tuple[str, str, bytes], int] = {}
        self._copied_channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        self._calibration_cache: tuple[CameraIntrinsics, bytes] | None = None
        self._annotation_cache: dict[str, tuple[bytes, list[bytes]]] = {}
        #: Called with every message written, after it is in the file (a live view's tap, vsp.recorder.sink; in the
        #: recorder process of a real-time run, see docs/realtime.md).
        #: A sink that raises is removed (logged): a viewer never stops a recording.
        self.sinks: list[Sink] = []

    # -- channels --------------------------------------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if topic in self._copied_channels:
            raise ValueError(f"{topic}: this recorder copies the topic from another recording; it cannot write it")
        if topic in _JSON_TOPICS:
            name = _JSON_TOPICS[topic]
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schemas.BY_NAME[name]).encode()
                )
            ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=self._schemas[name])
        elif topic in _PROTO_TOPICS:
            cls = _PROTO_TOPICS[topic]
            name = cls.DESCRIPTOR.full_name
            if name not in self._schemas:
                fds = build_file_descriptor_set(cls)
                self._schemas[name] = self._writer.register_schema(
                    name=name, encoding="protobuf", data=fds.SerializeToString()
                )
            ch = self._writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=self._schemas[name])
        else:
            raise KeyError(f"unknown recording topic {topic!r}")
        self._channels[topic] = ch
        return ch

    def prepare(self, names: list[str] | tuple[str, ...]) -> None:
        """Register the channels (and schemas) of ``names`` now, so that the first message of each costs no more
        than the others (building a protobuf descriptor set takes milliseconds)."""
        for topic in names:
            self._channel(topic)

    def _write(self, topic: str, t_ns: int, data: bytes) -> None:
        if self.closed:
            raise RuntimeError("recorder is closed")
        ch = self._channel(topic)
        seq = self._sequence.get(topic, 0)
        if not self._committed and topic in _FRAME_TOPICS:
            self._commit()
        self._writer.add_message(channel_id=ch, log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)
        self._sequence[topic] = seq + 1
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.sinks:
            schema, encoding = self.schema_of(topic)
            for sink in list(self.sinks):
                try:
                    sink(topic, schema, encoding, data, t_ns)
                except Exception as e:
                    log.error("recording sink %r failed, removed: %s", sink, e)
                    self.sinks.remove(sink)

    @staticmethod
    def schema_of(topic: str) -> tuple[str, str]:
        """(schema name, message encoding) of a topic vsp writes, e.g. ``("vsp.Command", "json")``."""
        if topic in _JSON_TOPICS:
            return _JSON_TOPICS[topic], "json"
        return _PROTO_TOPICS[topic].DESCRIPTOR.full_name, "protobuf"

    def write_json(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        """A vsp JSON message (validated by ``vsp check`` against its schema)."""
        self._write(topic, t_ns, json.dumps(message, allow_nan=False, separators=(",", ":")).encode())

    def write_json_text(self, topic: str, t_ns: int, text: str) -> None:
        """A vsp JSON message already serialized as :meth:`write_json` would (``payloads.compact_json``)."""
        self._write(topic, t_ns, text.encode())

    def write_proto(self, topic: str, t_ns: int, message: Message) -> None:
        self._write(topic, t_ns, message.SerializeToString())

    def copy(self, raw: RawMessage) -> None:
        """A message of another recording, byte for byte: its schema, channel, times and sequence number as they
        were (a copied topic is not written by this recorder otherwise)."""
        if self.closed:
            raise RuntimeError("recorder is closed")
        topic = raw.channel.topic
        if topic in self._channels:
            raise ValueError(f"{topic}: this recorder writes the topic itself; it cannot also copy it")
        ch = self._copied_channels.get(topic)
        if ch is None:
            sid = 0
            if raw.schema is not None:
                key = (raw.schema.name, raw.schema.encoding, raw.schema.data)
                if key not in self._copied_schemas:
                    self._copied_schemas[key] = self._writer.register_schema(*key)
                sid = self._copied_schemas[key]
            ch = self._writer.register_channel(
                topic=topic, message_encoding=raw.channel.message_encoding, schema_id=sid,
                metadata=dict(raw.channel.metadata),
            )
            self._copied_channels[topic] = ch
        m = raw.message
        self._writer.add_message(
            channel_id=ch, log_time=m.log_time, publish_time=m.publish_time, data=m.data, sequence=m.sequence
        )
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- Foxglove messages ------------------------------------------------------------------------------------------
    def image(self, t_ns: int, frame: np.ndarray) -> None:
        """A mono8 frame (2-D uint8)."""
        self._write(topics.IMAGE, t_ns, foxglove.encode_mono8(t_ns, frame))

    def calibration(self, t_ns: int, cam: CameraIntrinsics) -> None:
        """The pinhole calibration (no distortion) as a foxglove.CameraCalibration."""
        # Everything but the timestamp is the same every frame: serialized once; a protobuf message may be the
        # concatenation of its fields, so the timestamp is serialized alone and prepended.
        cached = self._calibration_cache
        if cached is None or cached[0] != cam:
            cached = (cam, foxglove.calibration_body(cam))
            self._calibration_cache = cached
        self._write(topics.CALIBRATION, t_ns, foxglove.calibration_stamp(t_ns) + cached[1])

    def transform(self, topic: str, t_ns: int, parent: str, child: str, parentMchild: np.ndarray) -> None:
        """Pose of ``child`` in ``parent`` (ViSP's parentMchild) as a foxglove.FrameTransform."""
        self.write_proto(topic, t_ns, foxglove.transform_message(t_ns, parent, child, parentMchild))

    def annotations(
        self,
        t_ns: int,
        measured: np.ndarray | None,
        desired: np.ndarray | None,
        planned: list[np.ndarray] | None = None,
    ) -> None:
        """Detected corners (green points), desired features (red points) and planned paths (blue lines): the bytes
        of :func:`vsp.layout.foxglove.annotations_message`, with the desired points and the planned paths (the same
        every frame) serialized once and reused."""
        bodies = []
        if measured is not None and len(measured):
            bodies.append(foxglove.points_body(measured, PointsAnnotation.POINTS, foxglove.MEASURED_STYLE))
        if desired is not None and len(desired):
            bodies += self._cached_bodies("desired", [desired], PointsAnnotation.POINTS, foxglove.DESIRED_STYLE)
        if planned:
            bodies += self._cached_bodies("planned", planned, PointsAnnotation.LINE_STRIP, foxglove.PLANNED_STYLE)
        self._write(topics.ANNOTATIONS, t_ns, foxglove.annotations_bytes(t_ns, bodies))

    def _cached_bodies(self, kind: str, arrays: list[np.ndarray], shape: int, style: foxglove.Style) -> list[bytes]:
        key = b"|".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays)
        cached = self._annotation_cache.get(kind)
        if cached is None or cached[0] != key:
            cached = (key, [foxglove.points_body(a, shape, style) for a in arrays])
            self._annotation_cache[kind] = cached
        return cached[1]

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (string keys and values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def _commit(self) -> None:
        """The first frame: the recording takes the place of the output path (see :mod:`vsp.recorder.output`)."""
        assert self._output is not None
        self._output.commit()
        self._committed = True

    def close(self) -> None:
        """Finish the file (last chunk, summary, index, footer) and close it (a path: put in place, if no frame did
        it yet). Safe to call twice; the file is closed even when finishing fails (the error is raised after)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            if self._output is not None:
                self._output.close()
            else:
                self._stream.flush()

    def abort(self) -> None:
        """The run was refused or failed: before the first frame, nothing is kept (an existing file stays as it
        was); after it, the same as :meth:`close` (a valid file with the frames written)."""
        if self.closed:
            return
        if self._committed:
            self.close()
            return
        self.closed = True
        assert self._output is not None
        self._output.discard()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
