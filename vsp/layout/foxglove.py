"""The Foxglove (protobuf) messages of a recording: how vsp encodes images, calibrations, transforms and
annotations, and how it decodes them back.

Images are ``mono8`` ``foxglove.RawImage``; poses are ``foxglove.FrameTransform`` (ViSP's ``parentMchild``, the
rotation as a unit quaternion, w >= 0); the calibration is the pinhole model without distortion.
"""

from __future__ import annotations

import math

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.layout import topics

Array = NDArray[np.float64]

#: The protobuf class of every Foxglove topic.
PROTO_CLASSES: dict[str, type[Message]] = {
    topics.IMAGE: RawImage,
    topics.CALIBRATION: CameraCalibration,
    topics.ANNOTATIONS: ImageAnnotations,
    topics.TF_CAMERA: FrameTransform,
    topics.TF_TARGET: FrameTransform,
    topics.TF_TARGET_ESTIMATED: FrameTransform,
}


class PayloadError(ValueError):
    """A message that does not decode as the layout says it should."""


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
    return b"".join((head.SerializeToString(), b"\x32", _varint(frame.nbytes), frame.data.cast("B")))


def quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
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


def calibration_body(cam: CameraIntrinsics) -> bytes:
    """A ``foxglove.CameraCalibration`` of ``cam`` without its timestamp (the same every frame: a message may be the
    concatenation of its fields, so the writer serializes this once and prepends :func:`calibration_stamp`)."""
    msg = CameraCalibration(frame_id=topics.FRAME_CAMERA, width=cam.width, height=cam.height)
    msg.distortion_model = "plumb_bob"
    msg.D.extend([0.0] * 5)
    msg.K.extend([cam.px, 0.0, cam.u0, 0.0, cam.py, cam.v0, 0.0, 0.0, 1.0])
    msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    msg.P.extend([cam.px, 0.0, cam.u0, 0.0, 0.0, cam.py, cam.v0, 0.0, 0.0, 0.0, 1.0, 0.0])
    return msg.SerializeToString()


def calibration_stamp(t_ns: int) -> bytes:
    """The timestamp field of a ``foxglove.CameraCalibration``, serialized alone."""
    stamp = CameraCalibration()
    stamp.timestamp.FromNanoseconds(t_ns)
    return stamp.SerializeToString()


def transform_message(t_ns: int, parent: str, child: str, parentMchild: Array) -> FrameTransform:
    """Pose of ``child`` in ``parent`` (ViSP's parentMchild) as a ``foxglove.FrameTransform``."""
    msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
    msg.timestamp.FromNanoseconds(t_ns)
    t = parentMchild[:3, 3]
    msg.translation.x, msg.translation.y, msg.translation.z = float(t[0]), float(t[1]), float(t[2])
    q = quaternion(parentMchild[:3, :3])
    msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = q
    return msg


def annotations_message(
    t_ns: int, measured: Array | None, desired: Array | None, planned: list[Array] | None = None
) -> ImageAnnotations:
    """Detected corners (green points), desired features (red points) and planned paths (blue lines)."""
    msg = ImageAnnotations()
    msg.timestamp.FromNanoseconds(t_ns)

    def add(points: Array, kind: int, rgba: tuple[float, float, float, float], size: float) -> None:
        a = msg.points.add()
        a.timestamp.FromNanoseconds(t_ns)
        a.type = kind
        a.thickness = size
        a.outline_color.r, a.outline_color.g, a.outline_color.b, a.outline_color.a = rgba
        for u, v in np.asarray(points, dtype=float).reshape(-1, 2):
            p = a.points.add()
            p.x, p.y = float(u), float(v)

    if measured is not None and len(measured):
        add(measured, PointsAnnotation.POINTS, (0.1, 0.9, 0.2, 1.0), 6.0)
    if desired is not None and len(desired):
        add(desired, PointsAnnotation.POINTS, (0.95, 0.15, 0.1, 1.0), 6.0)
    for path in planned or []:
        add(path, PointsAnnotation.LINE_STRIP, (0.2, 0.4, 1.0, 0.8), 1.5)
    return msg


Style = tuple[tuple[float, float, float, float], float]
MEASURED_STYLE: Style = ((0.1, 0.9, 0.2, 1.0), 6.0)
DESIRED_STYLE: Style = ((0.95, 0.15, 0.1, 1.0), 6.0)
PLANNED_STYLE: Style = ((0.2, 0.4, 1.0, 0.8), 1.5)


def timestamp_field(t_ns: int) -> bytes:
    """``timestamp`` as field 1 of a message (its tag, its length, the google.protobuf.Timestamp)."""
    msg = PointsAnnotation()
    msg.timestamp.FromNanoseconds(t_ns)
    return msg.SerializeToString()


def points_body(points: Array, kind: int, style: Style) -> bytes:
    """A ``PointsAnnotation`` without its timestamp (its fields 2 onwards)."""
    rgba, size = style
    a = PointsAnnotation()
    a.type = kind  # type: ignore[assignment]
    a.thickness = size
    a.outline_color.r, a.outline_color.g, a.outline_color.b, a.outline_color.a = rgba
    for u, v in np.asarray(points, dtype=float).reshape(-1, 2):
        p = a.points.add()
        p.x, p.y = float(u), float(v)
    return a.SerializeToString()


def annotations_bytes(t_ns: int, bodies: list[bytes]) -> bytes:
    """The serialized :func:`annotations_message` from its annotations' bodies (:func:`points_body`), the same bytes.

    A ``foxglove.ImageAnnotations`` serializes as its ``points`` entries (field 2) then its timestamp (field 5);
    each ``PointsAnnotation`` as its timestamp (field 1) then the rest: bodies that do not change from frame to frame
    (the desired points, the planned paths) can be serialized once and reused.
    """
    stamp = timestamp_field(t_ns)
    out: list[bytes] = []
    for body in bodies:
        out += [b"\x12", _varint(len(stamp) + len(body)), stamp, body]
    out += [b"\x2a", stamp[1:]]  # ImageAnnotations.timestamp is field 5: the same Time message, another tag
    return b"".join(out)


# ----------------------------------------------------------------------------------------------------------------
# Decoding


def decode_image(data: bytes) -> NDArray[np.uint8]:
    """A foxglove.RawImage (mono8) as a (height, width) uint8 array."""
    msg = RawImage.FromString(data)
    if msg.encoding != "mono8":
        raise PayloadError(f"image encoding {msg.encoding!r} is not supported (vsp records mono8)")
    step = msg.step or msg.width
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    if buf.size < step * msg.height or step < msg.width:
        raise PayloadError(f"image of {msg.width}x{msg.height} (step {step}) holds only {buf.size} bytes")
    img = buf[: step * msg.height].reshape(msg.height, step)[:, : msg.width]
    return np.ascontiguousarray(img)


def rotation_from_quaternion(x: float, y: float, z: float, w: float) -> Array:
    """Rotation matrix of a (normalised here) quaternion (x, y, z, w)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0:
        raise PayloadError("zero quaternion in a transform")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def decode_transform(data: bytes) -> Array:
    """A foxglove.FrameTransform as the 4x4 pose parentMchild."""
    msg = FrameTransform.FromString(data)
    M = np.eye(4)
    q = msg.rotation
    M[:3, :3] = rotation_from_quaternion(q.x, q.y, q.z, q.w)
    M[:3, 3] = (msg.translation.x, msg.translation.y, msg.translation.z)
    return M
