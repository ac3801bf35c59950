"""ROS 2 bag ingest: converters from ROS 2 messages to the contract's records.

A bag recorded with ``ros2 bag record -s mcap`` is read through a topic map
(:func:`dualres.data.io.topic_map.load_topic_map`); ``mcap-ros2-support`` decodes the CDR messages and
the converters below turn them into the same records a native log gives. Times are the MCAP log
time (when the recorder received the message), as for native logs; header stamps are not used, so
that every stream of a bag is on one clock.

Per-role options (``[options.<role>]`` in the topic map):

- ``gripper`` from ``std_msgs/msg/Float64`` (a command) or ``sensor_msgs/msg/JointState`` (a finger
  joint): ``open_value`` (default 0.0) and ``closed_value`` (default 1.0) map the value linearly
  onto the contract's command, 0 = open .. 1 = closed (clipped); ``joint`` picks the joint of a
  JointState (default: its first joint); ``max_opening_m`` (JointState only) gives the opening in
  m as ``max_opening_m * (1 - command)``, else the opening is NaN (not measured).
- ``joint_states``: ``names`` keeps these joints, in this order (default: all, as published).
- ``gaze_left`` / ``gaze_right`` (``geometry_msgs/msg/PointStamped``, one topic per eye): x, y are
  full-resolution pixels of that eye's camera image. A sample is valid when x and y are finite
  (trackers publish NaN while they lose the eye); with ``min_confidence`` set, z is read as the
  tracker's confidence in [0, 1] and a sample below it is invalid too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, TypeAlias

from ..contract import (
    ROS2_CAMERA_INFO,
    ROS2_COMPRESSED_IMAGE,
    ROS2_FLOAT64,
    ROS2_IMAGE,
    ROS2_JOINT_STATE,
    ROS2_POINT_STAMPED,
    ROS2_POSE_STAMPED,
    CameraCalibration,
)
from ..jsontypes import JsonObject
from ..records import EncodedImage, GazeSample, GripperSample, JointSample, PoseSample, Record

Ros2Message: TypeAlias = Any  # mcap_ros2 builds each message class at run time from the bag's
# msgdef text, so no static type exists; each converter reads the fields its msgdef names

RAW_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
"""``sensor_msgs/msg/Image`` encodings dualres decodes (the ZED wrapper publishes bgra8)."""


def _compressed_image(msg: Ros2Message, t: int, **_: object) -> list[Record]:
    # image_transport writes e.g. "jpeg", "bgr8; jpeg compressed bgr8" or "rgb8; png compressed".
    fmt = str(msg.format).lower()
    kind = "png" if "png" in fmt else "jpeg"
    return [EncodedImage(t, kind, bytes(msg.data))]


def _image(msg: Ros2Message, t: int, **_: object) -> list[Record]:
    encoding = str(msg.encoding).lower()
    if encoding not in RAW_ENCODINGS:
        raise ValueError(
            f"image encoding {msg.encoding!r} is not supported; dualres reads "
            f"{', '.join(RAW_ENCODINGS)} (or a CompressedImage topic)"
        )
    return [
        EncodedImage(t, encoding, bytes(msg.data), int(msg.width), int(msg.height), int(msg.step))
    ]


def _camera_info(msg: Ros2Message, t: int, **_: object) -> list[Record]:
    k, p = list(msg.k), list(msg.p)
    if len(k) != 9 or not k[0]:
        raise ValueError(f"camera_info has no intrinsics (k = {k})")
    fx = float(k[0])
    baseline = -float(p[3]) / fx if len(p) >= 4 else 0.0
    return [
        CameraCalibration(
            int(msg.width),
            int(msg.height),
            fx,
            float(k[4]),
            float(k[2]),
            float(k[5]),
            baseline,
            str(msg.header.frame_id),
        )
    ]


def _pose_stamped(msg: Ros2Message, t: int, **_: object) -> list[Record]:
    p, q = msg.pose.position, msg.pose.orientation
    return [
        PoseSample(
            t,
            (float(p.x), float(p.y), float(p.z)),
            (float(q.x), float(q.y), float(q.z), float(q.w)),
        )
    ]


def _gaze_point(
    msg: Ros2Message,
    t: int,
    *,
    role: str = "",
    min_confidence: float | None = None,
    **_: object,
) -> list[Record]:
    if role not in ("gaze_left", "gaze_right"):
        raise ValueError(
            f"a PointStamped topic must be mapped as gaze_left or gaze_right, "
            f"not {role or 'no role'}"
        )
    x, y, z = float(msg.point.x), float(msg.point.y), float(msg.point.z)
    valid = math.isfinite(x) and math.isfinite(y)
    if min_confidence is not None:
        valid = valid and math.isfinite(z) and z >= float(min_confidence)
    return [GazeSample(t, role.removeprefix("gaze_"), x, y, valid)]


def _command(value: float, open_value: float, closed_value: float) -> float:
    if closed_value == open_value:
        raise ValueError(f"gripper open_value and closed_value are both {open_value}")
    return min(1.0, max(0.0, (value - open_value) / (closed_value - open_value)))


def _float64(
    msg: Ros2Message,
    t: int,
    *,
    role: str = "",
    open_value: float = 0.0,
    closed_value: float = 1.0,
    **_: object,
) -> list[Record]:
    if role != "gripper":
        raise ValueError(f"a Float64 topic can only be mapped as gripper, not {role or 'no role'}")
    return [GripperSample(t, _command(float(msg.data), open_value, closed_value), math.nan)]


def _joint_state(
    msg: Ros2Message,
    t: int,
    *,
    role: str = "",
    names: list[str] | None = None,
    joint: str | None = None,
    open_value: float = 0.0,
    closed_value: float = 1.0,
    max_opening_m: float | None = None,
    **_: object,
) -> list[Record]:
    all_names = tuple(str(n) for n in msg.name)
    positions = [float(v) for v in msg.position]
    if len(positions) != len(all_names):
        raise ValueError(f"{len(all_names)} joint names but {len(positions)} positions")
    if role == "gripper":
        if not all_names:
            raise ValueError("the gripper JointState has no joints")
        index = 0 if joint is None else _index(all_names, joint)
        command = _command(positions[index], open_value, closed_value)
        opening = math.nan if max_opening_m is None else float(max_opening_m) * (1.0 - command)
        return [GripperSample(t, command, opening)]
    if names is None:
        return [JointSample(t, all_names, tuple(positions))]
    picked = [_index(all_names, n) for n in names]
    return [JointSample(t, tuple(names), tuple(positions[i] for i in picked))]


def _index(names: tuple[str, ...], name: str) -> int:
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"joint {name!r} not in this JointState ({', '.join(names)})") from None


ROS2_CONVERTERS: Mapping[str, Callable[..., list[Record]]] = MappingProxyType(
    {
        ROS2_COMPRESSED_IMAGE: _compressed_image,
        ROS2_IMAGE: _image,
        ROS2_CAMERA_INFO: _camera_info,
        ROS2_POSE_STAMPED: _pose_stamped,
        ROS2_POINT_STAMPED: _gaze_point,
        ROS2_FLOAT64: _float64,
        ROS2_JOINT_STATE: _joint_state,
    }
)
"""The converters of the ROS 2 schemas a topic map may name (:data:`contract.ROS2_SCHEMAS`);
joined with the native ones by :func:`dualres.data.io._convert.converters`."""


# -- message definitions ---------------------------------------------------------------------------
# The concatenated ``ros2msg`` definitions ``ros2 bag record -s mcap`` stores as MCAP schemas, for
# writing bags (tests, tools): ``mcap_ros2.writer.Writer.register_msgdef(name, MSGDEFS[name])``.

_SEP = "=" * 80
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_DEPS = {
    "std_msgs/Header": _HEADER,
    "builtin_interfaces/Time": _TIME,
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
}


def _msgdef(body: str, *deps: str) -> str:
    parts = [body]
    for dep in deps:
        parts.append(f"{_SEP}\nMSG: {dep}\n{_DEPS[dep]}")
    return "\n".join(parts)


MSGDEFS: dict[str, str] = {
    ROS2_COMPRESSED_IMAGE: _msgdef(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ),
    ROS2_IMAGE: _msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ),
    ROS2_CAMERA_INFO: _msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nRegionOfInterest roi\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "sensor_msgs/RegionOfInterest",
    ),
    ROS2_JOINT_STATE: _msgdef(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ),
    ROS2_POSE_STAMPED: _msgdef(
        "std_msgs/Header header\nPose pose\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
    ),
    ROS2_POINT_STAMPED: _msgdef(
        "std_msgs/Header header\nPoint point\n",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Point",
    ),
    ROS2_FLOAT64: "float64 data\n",
}


def header(log_time_ns: int, frame_id: str = "") -> JsonObject:
    """A ``std_msgs/Header`` dict for ``mcap_ros2`` 's writer (stamp = the given time)."""
    return {
        "stamp": {"sec": log_time_ns // 1_000_000_000, "nanosec": log_time_ns % 1_000_000_000},
        "frame_id": frame_id,
    }
