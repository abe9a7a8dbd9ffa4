"""``vsp export ros2``: a vsp recording as a ROS 2 bag (one MCAP file, profile ``ros2``, ``ros2msg`` schemas, CDR
messages), which ``ros2 bag play`` plays and ROS tools read.

What each recorded topic becomes (header stamps are the frame times, the recording's log times):

================================  ============================  ==========================================
recorded                          exported                      type
================================  ============================  ==========================================
``/camera/image``                 ``/camera/image``             ``sensor_msgs/msg/Image`` (mono8)
``/camera/calibration``           ``/camera/camera_info``       ``sensor_msgs/msg/CameraInfo``
``/tf/camera``, ``/tf/target``,   ``/tf``                       ``tf2_msgs/msg/TFMessage``, one transform
``/tf/target_estimated``                                        each (world -> camera, camera -> target,
                                                                camera -> target_estimated)
``/vsp/command``                  ``/vsp/velocity``             ``geometry_msgs/msg/TwistStamped`` (the
                                                                screw, frame ``camera``), and as below
every JSON topic (``/vsp/*``,     the same topic                ``std_msgs/msg/String`` (the JSON text)
``/replay/*``)
``/camera/annotations``           not exported                  (Foxglove-only; the points are in
                                                                ``/vsp/features``)
================================  ============================  ==========================================

The file's metadata records (scenario, run) are copied.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.records import Schema
from mcap_ros2.writer import Writer

from vsp.analysis.recording import RawMessage, RecordingError
from vsp.export import ros2_msgs
from vsp.export.output import atomic_output
from vsp.export.source import SourceRecording
from vsp.layout import topics

log = logging.getLogger(__name__)

IMAGE_TOPIC = "/camera/image"
CAMERA_INFO_TOPIC = "/camera/camera_info"
TF_TOPIC = "/tf"
VELOCITY_TOPIC = "/vsp/velocity"

#: Recorded protobuf topic -> exported topic.
PROTO_TOPICS = {
    topics.IMAGE: IMAGE_TOPIC,
    topics.CALIBRATION: CAMERA_INFO_TOPIC,
    topics.TF_CAMERA: TF_TOPIC,
    topics.TF_TARGET: TF_TOPIC,
    topics.TF_TARGET_ESTIMATED: TF_TOPIC,
}
#: Recorded topics not exported.
NOT_EXPORTED = frozenset({topics.ANNOTATIONS})


@dataclass
class Ros2Export:
    """What one export wrote.

    Attributes
    ----------
    counts:
        Messages written per exported topic.
    source_counts:
        Messages read per recorded topic.
    skipped:
        Recorded topics not exported, with their message counts.
    frames:
        Frames (``/vsp/features`` messages) exported; ``seconds`` the export's wall-clock time.
    """

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    source_counts: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    seconds: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "frames": self.frames, "seconds": self.seconds,
            "frames_per_s": self.frames_per_s, "counts": self.counts, "source_counts": self.source_counts,
            "skipped": self.skipped,
        }


def _header(t_ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}, "frame_id": frame_id}


def image_message(raw: RawMessage) -> dict[str, Any]:
    """``sensor_msgs/msg/Image`` of a recorded ``foxglove.RawImage``."""
    m = RawImage.FromString(raw.data)
    if m.encoding != "mono8":
        raise RecordingError(f"{raw.topic} at t = {raw.log_time} ns: encoding {m.encoding!r}, vsp records mono8")
    return {
        "header": _header(raw.log_time, m.frame_id), "height": m.height, "width": m.width, "encoding": "mono8",
        "is_bigendian": 0, "step": m.step or m.width, "data": m.data,
    }


def camera_info_message(raw: RawMessage) -> dict[str, Any]:
    """``sensor_msgs/msg/CameraInfo`` of a recorded ``foxglove.CameraCalibration``."""
    m = CameraCalibration.FromString(raw.data)
    return {
        "header": _header(raw.log_time, m.frame_id), "height": m.height, "width": m.width,
        "distortion_model": m.distortion_model, "d": list(m.D), "k": list(m.K), "r": list(m.R), "p": list(m.P),
        "binning_x": 0, "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def tf_message(raw: RawMessage) -> dict[str, Any]:
    """``tf2_msgs/msg/TFMessage`` holding the one recorded ``foxglove.FrameTransform`` (parent -> child)."""
    m = FrameTransform.FromString(raw.data)
    t, q = m.translation, m.rotation
    return {"transforms": [{
        "header": _header(raw.log_time, m.parent_frame_id),
        "child_frame_id": m.child_frame_id,
        "transform": {"translation": {"x": t.x, "y": t.y, "z": t.z},
                      "rotation": {"x": q.x, "y": q.y, "z": q.z, "w": q.w}},
    }]}


def twist_message(raw: RawMessage, command: dict[str, Any]) -> dict[str, Any]:
    """``geometry_msgs/msg/TwistStamped`` of a ``/vsp/command`` (v, w in the camera frame)."""
    v = [float(x) for x in command["velocity"]]
    if len(v) != 6:
        raise RecordingError(f"{raw.topic} at t = {raw.log_time} ns: velocity has {len(v)} values, not 6")
    return {"header": _header(raw.log_time, topics.FRAME_CAMERA), "twist": {
        "linear": {"x": v[0], "y": v[1], "z": v[2]}, "angular": {"x": v[3], "y": v[4], "z": v[5]}}}


_CONVERT = {topics.IMAGE: image_message, topics.CALIBRATION: camera_info_message, topics.TF_CAMERA: tf_message,
            topics.TF_TARGET: tf_message, topics.TF_TARGET_ESTIMATED: tf_message}
_TYPE_OF = {IMAGE_TOPIC: ros2_msgs.IMAGE, CAMERA_INFO_TOPIC: ros2_msgs.CAMERA_INFO, TF_TOPIC: ros2_msgs.TF_MESSAGE,
            VELOCITY_TOPIC: ros2_msgs.TWIST_STAMPED}


class _Bag:
    """The ROS 2 writer, with one schema per type and sequence numbers per topic."""

    def __init__(self, writer: Writer, result: Ros2Export) -> None:
        self.writer = writer
        self.result = result
        self.schemas: dict[str, Schema] = {}

    def write(self, topic: str, datatype: str, message: dict[str, Any], t_ns: int) -> None:
        schema = self.schemas.get(datatype)
        if schema is None:
            schema = self.schemas[datatype] = self.writer.register_msgdef(datatype, ros2_msgs.msgdef(datatype))
        seq = self.result.counts.get(topic, 0)
        self.writer.write_message(topic, schema, message, log_time=t_ns, publish_time=t_ns, sequence=seq)
        self.result.counts[topic] = seq + 1


def export_ros2(src: str | Path, out: str | Path, force: bool = False) -> Ros2Export:
    """Write the recording ``src`` as a ROS 2 MCAP bag at ``out``.

    Raises
    ------
    RecordingError
        ``src`` is not MCAP, is damaged (truncated or corrupted), or is not a vsp recording.
    OutputError
        ``out`` exists (without ``force``) or cannot be written. In every failure no file is created or changed.
    """
    src, out = Path(src), Path(out)
    result = Ros2Export(path=out)
    t0 = time.perf_counter()
    recording = SourceRecording(src)
    with atomic_output(out, force, inputs=(src,)) as tmp, open(tmp, "wb") as stream:
        writer = Writer(stream)
        bag = _Bag(writer, result)
        for raw in recording.messages():
            topic = raw.topic
            result.source_counts[topic] = result.source_counts.get(topic, 0) + 1
            convert = _CONVERT.get(topic)
            if convert is not None:
                dest = PROTO_TOPICS[topic]
                try:
                    message = convert(raw)
                except RecordingError:
                    raise
                except Exception as e:  # noqa: BLE001  (protobuf DecodeError and friends)
                    raise RecordingError(f"{src}: {topic} at t = {raw.log_time} ns does not decode ({e})") from e
                bag.write(dest, _TYPE_OF[dest], message, raw.log_time)
            elif raw.channel.message_encoding == "json" and topic not in NOT_EXPORTED:
                text = bytes(raw.data).decode("utf-8", errors="strict")
                if topic == topics.COMMAND:
                    bag.write(VELOCITY_TOPIC, ros2_msgs.TWIST_STAMPED, twist_message(raw, json.loads(text)),
                              raw.log_time)
                if topic == topics.FEATURES:
                    result.frames += 1
                bag.write(topic, ros2_msgs.STRING, {"data": text}, raw.log_time)
            else:
                result.skipped[topic] = result.skipped.get(topic, 0) + 1
        recording.check()
        for name, data in recording.metadata.items():
            writer.add_metadata(name, data)
        writer.finish()
    result.seconds = time.perf_counter() - t0
    log.info("exported %d frames to %s in %.2f s", result.frames, out, result.seconds)
    return result
