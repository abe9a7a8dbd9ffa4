"""MCAP writer for vsp recordings: Foxglove protobuf schemas for images, annotations, calibration and transforms,
JSON (with a JSON schema) for vsp's own messages. All messages of one frame share its timestamp.

A :class:`Recorder` is used from one thread at a time: the servo loop hands it to a
:class:`~vsp.recorder.writer.BackgroundWriter` thread while it runs. Topics and schemas: ``docs/recording.md``.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from vsp.camera import CameraIntrinsics
from vsp.recorder import schemas, topics

log = logging.getLogger(__name__)

_JSON_TOPICS = {
    topics.FEATURES: "vsp.Features",
    topics.ERROR: "vsp.Error",
    topics.COMMAND: "vsp.Command",
    topics.TIMING: "vsp.Timing",
    topics.SCENARIO: "vsp.Scenario",
    topics.SUMMARY: "vsp.Summary",
    topics.PLAN: "vsp.Plan",
    topics.TRACKING: "vsp.Tracking",
}
_PROTO_TOPICS: dict[str, type[Message]] = {
    topics.IMAGE: RawImage,
    topics.CALIBRATION: CameraCalibration,
    topics.ANNOTATIONS: ImageAnnotations,
    topics.TF_CAMERA: FrameTransform,
    topics.TF_TARGET: FrameTransform,
    topics.TF_TARGET_ESTIMATED: FrameTransform,
}


def _version() -> str:
    from vsp import __version__

    return __version__


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def encode_mono8(t_ns: int, frame: np.ndarray) -> bytes:
    """A serialized ``foxglove.RawImage`` (mono8) of ``frame``, copying the pixels once.

    Protobuf lets a message be the concatenation of its fields, so the small fields are serialized by protobuf and
    the pixel field (``data``, field 6, length-delimited) is appended as its tag, its length and the raw bytes.
    """
    if frame.ndim != 2 or frame.dtype != np.uint8:
        raise ValueError(f"a mono8 image is a 2-D uint8 array, got {frame.dtype} {frame.shape}")
    frame = np.ascontiguousarray(frame)
    head = RawImage(frame_id=topics.FRAME_CAMERA, width=frame.shape[1], height=frame.shape[0], encoding="mono8")
    head.timestamp.FromNanoseconds(t_ns)
    head.step = frame.shape[1]
    return b"".join((head.SerializeToString(), b"\x32", _varint(frame.nbytes), memoryview(frame.data).cast("B")))


def _quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix, w >= 0 (Shepperd's method: from the largest of w, x, y, z, so it is
    accurate at every angle, 180 degrees included)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (
        (float(R[0, 0]), float(R[0, 1]), float(R[0, 2])),
        (float(R[1, 0]), float(R[1, 1]), float(R[1, 2])),
        (float(R[2, 0]), float(R[2, 1]), float(R[2, 2])),
    )
    trace = r00 + r11 + r22
    if trace >= max(r00, r11, r22):
        w = 0.5 * math.sqrt(max(1.0 + trace, 0.0))
        f = 0.25 / w
        x, y, z = (r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f
    elif r00 >= r11 and r00 >= r22:
        x = 0.5 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        f = 0.25 / x
        w, y, z = (r21 - r12) * f, (r01 + r10) * f, (r02 + r20) * f
    elif r11 >= r22:
        y = 0.5 * math.sqrt(max(1.0 - r00 + r11 - r22, 0.0))
        f = 0.25 / y
        w, x, z = (r02 - r20) * f, (r01 + r10) * f, (r12 + r21) * f
    else:
        z = 0.5 * math.sqrt(max(1.0 - r00 - r11 + r22, 0.0))
        f = 0.25 / z
        w, x, y = (r10 - r01) * f, (r02 + r20) * f, (r12 + r21) * f
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


_Style = tuple[tuple[float, float, float, float], float]
_MEASURED_STYLE: _Style = ((0.1, 0.9, 0.2, 1.0), 6.0)
_DESIRED_STYLE: _Style = ((0.95, 0.15, 0.1, 1.0), 6.0)
_PLANNED_STYLE: _Style = ((0.2, 0.4, 1.0, 0.8), 1.5)


def _timestamp_field(t_ns: int) -> bytes:
    """``timestamp`` as field 1 of a message (its tag, its length, the google.protobuf.Timestamp)."""
    msg = PointsAnnotation()
    msg.timestamp.FromNanoseconds(t_ns)
    return msg.SerializeToString()


def _points_body(points: np.ndarray, kind: int, style: _Style) -> bytes:
    """A PointsAnnotation without its timestamp (fields 2 onwards)."""
    rgba, size = style
    a = PointsAnnotation()
    a.type = kind  # type: ignore[assignment]
    a.thickness = size
    a.outline_color.r, a.outline_color.g, a.outline_color.b, a.outline_color.a = rgba
    for u, v in np.asarray(points, dtype=float).reshape(-1, 2):
        p = a.points.add()
        p.x, p.y = float(u), float(v)
    return a.SerializeToString()


#: A sink receives every message the recorder writes: (topic, schema name, message encoding, data, log_time ns).
Sink = Callable[[str, str, str, bytes, int], None]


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
    """

    def __init__(self, output: str | Path | IO[bytes], compression: str = "zstd", chunk_size: int = 1 << 20) -> None:
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f"compression must be one of {sorted(kinds)}, got {compression!r}")
        self.path = Path(output) if isinstance(output, (str, Path)) else None
        self._stream: IO[bytes] = open(self.path, "wb") if self.path is not None else output  # type: ignore[assignment]
        try:
            self._writer = Writer(
                self._stream, chunk_size=chunk_size, compression=kinds[compression], enable_data_crcs=True
            )
            self._writer.start(profile="", library=f"vsp {_version()}")
        except BaseException:
            if self.path is not None:
                self._stream.close()
            raise
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        self._calibration_cache: tuple[CameraIntrinsics, bytes] | None = None
        self._annotation_cache: dict[str, tuple[bytes, list[bytes]]] = {}
        #: Called with every message written, after it is in the file (a live view's tap; see docs/realtime.md).
        #: A sink that raises is removed (logged): a viewer never stops a recording.
        self.sinks: list[Sink] = []

    # -- channels --------------------------------------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        if topic in self._channels:
            return self._channels[topic]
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
        """(schema name, message encoding) of a topic, e.g. ``("vsp.Command", "json")``."""
        if topic in _JSON_TOPICS:
            return _JSON_TOPICS[topic], "json"
        return _PROTO_TOPICS[topic].DESCRIPTOR.full_name, "protobuf"

    def write_json(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        """A vsp JSON message (validated by ``vsp check`` against its schema)."""
        self._write(topic, t_ns, json.dumps(message, allow_nan=False, separators=(",", ":")).encode())

    def write_raw_json(self, topic: str, t_ns: int, text: str) -> None:
        """A vsp JSON message already serialized (compact, finite: what :meth:`write_json` writes)."""
        self._write(topic, t_ns, text.encode())

    def write_proto(self, topic: str, t_ns: int, message: Message) -> None:
        self._write(topic, t_ns, message.SerializeToString())

    # -- Foxglove messages ------------------------------------------------------------------------------------------
    def image(self, t_ns: int, frame: np.ndarray) -> None:
        """A mono8 frame (2-D uint8)."""
        self._write(topics.IMAGE, t_ns, encode_mono8(t_ns, frame))

    def calibration(self, t_ns: int, cam: CameraIntrinsics) -> None:
        """The pinhole calibration (no distortion) as a foxglove.CameraCalibration."""
        # Everything but the timestamp is the same every frame: serialized once; a protobuf message may be the
        # concatenation of its fields, so the timestamp is serialized alone and prepended.
        cached = self._calibration_cache
        if cached is None or cached[0] != cam:
            cached = (cam, self._calibration_body(cam))
            self._calibration_cache = cached
        stamp = CameraCalibration()
        stamp.timestamp.FromNanoseconds(t_ns)
        self._write(topics.CALIBRATION, t_ns, stamp.SerializeToString() + cached[1])

    @staticmethod
    def _calibration_body(cam: CameraIntrinsics) -> bytes:
        msg = CameraCalibration(frame_id=topics.FRAME_CAMERA, width=cam.width, height=cam.height)
        msg.distortion_model = "plumb_bob"
        msg.D.extend([0.0] * 5)
        msg.K.extend([cam.px, 0.0, cam.u0, 0.0, cam.py, cam.v0, 0.0, 0.0, 1.0])
        msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        msg.P.extend([cam.px, 0.0, cam.u0, 0.0, 0.0, cam.py, cam.v0, 0.0, 0.0, 0.0, 1.0, 0.0])
        return msg.SerializeToString()

    def transform(self, topic: str, t_ns: int, parent: str, child: str, parentMchild: np.ndarray) -> None:
        """Pose of ``child`` in ``parent`` (ViSP's parentMchild) as a foxglove.FrameTransform."""
        msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
        msg.timestamp.FromNanoseconds(t_ns)
        t = parentMchild[:3, 3]
        msg.translation.x, msg.translation.y, msg.translation.z = float(t[0]), float(t[1]), float(t[2])
        q = _quaternion(parentMchild[:3, :3])
        msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = q
        self.write_proto(topic, t_ns, msg)

    def annotations(
        self,
        t_ns: int,
        measured: np.ndarray | None,
        desired: np.ndarray | None,
        planned: list[np.ndarray] | None = None,
    ) -> None:
        """Detected corners (green points), desired features (red points) and planned paths (blue lines).

        A ``foxglove.ImageAnnotations`` serializes as its ``points`` entries (field 2) then its timestamp (field 5),
        and each ``PointsAnnotation`` as its timestamp (field 1) then the rest: the rest of the desired points and of
        the planned paths, the same every frame, is serialized once and reused (the bytes are those protobuf writes).
        """
        stamp = _timestamp_field(t_ns)
        parts = []
        if measured is not None and len(measured):
            parts.append(_points_body(measured, PointsAnnotation.POINTS, _MEASURED_STYLE))
        if desired is not None and len(desired):
            parts.extend(self._cached_bodies("desired", [desired], PointsAnnotation.POINTS, _DESIRED_STYLE))
        if planned:
            parts.extend(self._cached_bodies("planned", planned, PointsAnnotation.LINE_STRIP, _PLANNED_STYLE))
        out = []
        for body in parts:
            out += [b"\x12", _varint(len(stamp) + len(body)), stamp, body]
        out += [b"\x2a", stamp[1:]]  # ImageAnnotations.timestamp is field 5: the same Time message, another tag
        self._write(topics.ANNOTATIONS, t_ns, b"".join(out))

    def _cached_bodies(self, kind: str, arrays: list[np.ndarray], shape: int, style: _Style) -> list[bytes]:
        key = b"|".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays)
        cached = self._annotation_cache.get(kind)
        if cached is None or cached[0] != key:
            cached = (key, [_points_body(a, shape, style) for a in arrays])
            self._annotation_cache[kind] = cached
        return cached[1]

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (string keys and values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def close(self) -> None:
        """Finish the file (last chunk, summary, index, footer) and close it. Safe to call twice; the file is
        closed even when finishing fails (the error is raised after)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            if self.path is not None:
                self._stream.close()
            else:
                self._stream.flush()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
