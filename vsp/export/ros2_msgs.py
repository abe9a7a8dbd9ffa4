"""The ROS 2 message definitions the ROS 2 export writes (``ros2msg`` schemas, as ``ros2 bag record`` stores them).

Each schema is the type's own definition followed by the definitions it depends on, each introduced by a line of 80
``=`` and a ``MSG: package/Type`` line (the MCAP ``ros2msg`` encoding). The fields are those of ROS 2's
``builtin_interfaces``, ``std_msgs``, ``geometry_msgs``, ``sensor_msgs`` and ``tf2_msgs`` packages (comments left
out); ``tests/test_export_ros2.py`` checks them against ROS 2 Humble's definitions as ``rosbags`` ships them.
"""

from __future__ import annotations

_SEPARATOR = "=" * 80

# package/Type -> (fields, the types the fields use)
_FIELDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "builtin_interfaces/Time": ("int32 sec\nuint32 nanosec", ()),
    "std_msgs/Header": ("builtin_interfaces/Time stamp\nstring frame_id", ("builtin_interfaces/Time",)),
    "std_msgs/String": ("string data", ()),
    "geometry_msgs/Vector3": ("float64 x\nfloat64 y\nfloat64 z", ()),
    "geometry_msgs/Quaternion": ("float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1", ()),
    "geometry_msgs/Twist": (
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
        ("geometry_msgs/Vector3",),
    ),
    "geometry_msgs/TwistStamped": (
        "std_msgs/Header header\ngeometry_msgs/Twist twist",
        ("std_msgs/Header", "geometry_msgs/Twist"),
    ),
    "geometry_msgs/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
        ("geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    ),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform",
        ("std_msgs/Header", "geometry_msgs/Transform"),
    ),
    "tf2_msgs/TFMessage": ("geometry_msgs/TransformStamped[] transforms", ("geometry_msgs/TransformStamped",)),
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
        "uint8[] data",
        ("std_msgs/Header",),
    ),
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
        (),
    ),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\n"
        "float64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi",
        ("std_msgs/Header", "sensor_msgs/RegionOfInterest"),
    ),
}

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
TYPES = (IMAGE, CAMERA_INFO, TWIST_STAMPED, TF_MESSAGE, STRING)


def _short(datatype: str) -> str:
    """``pkg/msg/Type`` -> ``pkg/Type``."""
    parts = datatype.split("/")
    return f"{parts[0]}/{parts[-1]}"


def _dependencies(name: str) -> list[str]:
    """Every type ``name`` uses, directly or not, each once, depth first."""
    seen: list[str] = []

    def visit(n: str) -> None:
        for dep in _FIELDS[n][1]:
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(name)
    return seen


def msgdef(datatype: str) -> str:
    """The ``ros2msg`` schema text of ``datatype`` (e.g. ``"sensor_msgs/msg/Image"``)."""
    name = _short(datatype)
    if name not in _FIELDS:
        raise KeyError(f"no ROS 2 definition for {datatype!r}")
    parts = [_FIELDS[name][0]]
    for dep in _dependencies(name):
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{_FIELDS[dep][0]}")
    return "\n".join(parts) + "\n"
