"""Converters from decoded messages (protobuf, JSON, ROS 2) to the contract's records.

Keyed by schema name, so that a native log and a ROS 2 bag read through a topic map give the same
records (:mod:`dualres.data.records`). :data:`NATIVE_CONVERTERS` is the table of the native
schemas, :data:`dualres.data.io.ros2.ROS2_CONVERTERS` that of the ROS 2 ones; :func:`converters`
joins them (nothing is registered as a side effect of an import).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from types import MappingProxyType

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration as CalibrationPb
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from ..contract import (
    SCHEMA_CALIBRATION,
    SCHEMA_COMPRESSED_IMAGE,
    SCHEMA_GAZE,
    SCHEMA_GRIPPER,
    SCHEMA_JOINT_STATE,
    SCHEMA_POSE,
    SCHEMA_RAW_IMAGE,
    SCHEMA_TASK_EVENT,
    CameraCalibration,
    GazeMessage,
    GripperMessage,
    JointStateMessage,
    TaskEventMessage,
)
from ..records import (
    EncodedImage,
    GazeSample,
    GripperSample,
    JointSample,
    PoseSample,
    Record,
    TaskEvent,
)

Converter = Callable[..., list[Record]]
"""``converter(decoded_message, log_time_ns, **topic_map_options) -> records``: each converter
declares the message type of its schema (a foxglove protobuf class, a contract ``TypedDict``, a
ROS 2 message); the table is keyed by schema name, so the reader calls it with that type."""


def _pose(msg: PoseInFrame, t: int, **_: object) -> list[Record]:
    p, q = msg.pose.position, msg.pose.orientation
    return [PoseSample(t, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))]


def _gaze(msg: GazeMessage, t: int, **_: object) -> list[Record]:
    return [
        GazeSample(t, "left", float(msg["left_x"]), float(msg["left_y"]), bool(msg["left_valid"])),
        GazeSample(
            t, "right", float(msg["right_x"]), float(msg["right_y"]), bool(msg["right_valid"])
        ),
    ]


def _joints(msg: JointStateMessage, t: int, **_: object) -> list[Record]:
    return [JointSample(t, tuple(msg["name"]), tuple(float(v) for v in msg["position"]))]


def _gripper(msg: GripperMessage, t: int, **_: object) -> list[Record]:
    return [GripperSample(t, float(msg["command"]), float(msg.get("opening_m", math.nan)))]


def _event(msg: TaskEventMessage, t: int, **_: object) -> list[Record]:
    return [TaskEvent(t, str(msg["kind"]), str(msg.get("detail", "")))]


def _compressed(msg: CompressedImage, t: int, **_: object) -> list[Record]:
    return [EncodedImage(t, msg.format.lower() or "jpeg", bytes(msg.data))]


def _raw(msg: RawImage, t: int, **_: object) -> list[Record]:
    return [EncodedImage(t, msg.encoding, bytes(msg.data), msg.width, msg.height, msg.step)]


def _calibration(msg: CalibrationPb, t: int, **_: object) -> list[Record]:
    k, p = list(msg.K), list(msg.P)
    fx = k[0] if k else 0.0
    baseline = -p[3] / fx if len(p) >= 4 and fx else 0.0
    return [
        CameraCalibration(
            int(msg.width), int(msg.height), fx, k[4], k[2], k[5], baseline, msg.frame_id
        )
    ]


NATIVE_CONVERTERS: Mapping[str, Converter] = MappingProxyType(
    {
        SCHEMA_POSE: _pose,
        SCHEMA_GAZE: _gaze,
        SCHEMA_JOINT_STATE: _joints,
        SCHEMA_GRIPPER: _gripper,
        SCHEMA_TASK_EVENT: _event,
        SCHEMA_COMPRESSED_IMAGE: _compressed,
        SCHEMA_RAW_IMAGE: _raw,
        SCHEMA_CALIBRATION: _calibration,
    }
)
"""The converters of the native contract's schemas (:data:`dualres.data.contract.TOPIC_SCHEMAS`)."""


@functools.cache
def converters() -> Mapping[str, Converter]:
    """Every converter by schema name: the native ones and the ROS 2 ones (read-only)."""
    from .ros2 import ROS2_CONVERTERS

    overlap = set(NATIVE_CONVERTERS) & set(ROS2_CONVERTERS)
    if overlap:  # pragma: no cover - a programming error
        raise RuntimeError(f"schemas with two converters: {sorted(overlap)}")
    return MappingProxyType({**NATIVE_CONVERTERS, **ROS2_CONVERTERS})
