"""Converters from decoded messages (protobuf, JSON, ROS 2) to the contract's plain records.

Keyed by schema name, so that a native log and a ROS 2 bag read through a topic map give the same
records. ``dualres_data.ros2`` registers the ROS 2 converters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .contract import (
    SCHEMA_CALIBRATION,
    SCHEMA_COMPRESSED_IMAGE,
    SCHEMA_GAZE,
    SCHEMA_GRIPPER,
    SCHEMA_JOINT_STATE,
    SCHEMA_POSE,
    SCHEMA_RAW_IMAGE,
    SCHEMA_TASK_EVENT,
    CameraCalibration,
)


@dataclass(frozen=True, slots=True)
class PoseSample:
    log_time_ns: int
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class GazeSample:
    """One eye's gaze point in full-resolution pixels of that eye's camera image."""

    log_time_ns: int
    eye: str  # "left" or "right"
    x: float
    y: float
    valid: bool


@dataclass(frozen=True, slots=True)
class JointSample:
    log_time_ns: int
    names: tuple[str, ...]
    positions_rad: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class GripperSample:
    log_time_ns: int
    command: float  # 0 = open, 1 = closed
    opening_m: float  # NaN when not measured


@dataclass(frozen=True, slots=True)
class TaskEvent:
    log_time_ns: int
    kind: str
    detail: str = ""


@dataclass(frozen=True, slots=True)
class EncodedImage:
    """An image message as stored: ``format`` is 'jpeg'/'png' (compressed) or a raw encoding."""

    log_time_ns: int
    format: str
    data: bytes
    width: int = 0  # raw images only
    height: int = 0
    step: int = 0

    def decode(self) -> np.ndarray:
        """Decode to an HxWx3 uint8 RGB array. Raises ValueError on corrupt data."""
        if self.format in ("rgb8", "bgr8", "rgba8", "bgra8", "mono8"):
            channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}[self.format]
            arr = np.frombuffer(self.data, np.uint8)
            row = self.step or self.width * channels
            if arr.size < row * self.height:
                raise ValueError(
                    f"raw {self.format} image holds {arr.size} bytes, expected {row * self.height}"
                )
            img = arr[: row * self.height].reshape(self.height, row)[:, : self.width * channels]
            img = img.reshape(self.height, self.width, channels)
            if self.format == "mono8":
                return np.repeat(img, 3, axis=2)
            if self.format.startswith("bgr"):
                img = img[..., 2::-1]
            return np.ascontiguousarray(img[..., :3])
        # straight to RGB (no BGR copy, no conversion pass); cv2 still holds a temporary copy
        rgb = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_COLOR_RGB)
        if rgb is None or rgb.ndim != 3:
            raise ValueError(f"{self.format or 'compressed'} image data could not be decoded")
        return rgb


Converter = Callable[..., list[Any]]
"""``converter(decoded_message, log_time_ns, **topic_map_options) -> records``"""
CONVERTERS: dict[str, Converter] = {}


def register(schema_name: str) -> Callable[[Converter], Converter]:
    def wrap(fn: Converter) -> Converter:
        CONVERTERS[schema_name] = fn
        return fn

    return wrap


@register(SCHEMA_POSE)
def _pose(msg: Any, t: int, **_: Any) -> list[Any]:
    p, q = msg.pose.position, msg.pose.orientation
    return [PoseSample(t, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))]


@register(SCHEMA_GAZE)
def _gaze(msg: Any, t: int, **_: Any) -> list[Any]:
    return [
        GazeSample(t, "left", float(msg["left_x"]), float(msg["left_y"]), bool(msg["left_valid"])),
        GazeSample(
            t, "right", float(msg["right_x"]), float(msg["right_y"]), bool(msg["right_valid"])
        ),
    ]


@register(SCHEMA_JOINT_STATE)
def _joints(msg: Any, t: int, **_: Any) -> list[Any]:
    return [JointSample(t, tuple(msg["name"]), tuple(float(v) for v in msg["position"]))]


@register(SCHEMA_GRIPPER)
def _gripper(msg: Any, t: int, **_: Any) -> list[Any]:
    return [GripperSample(t, float(msg["command"]), float(msg.get("opening_m", math.nan)))]


@register(SCHEMA_TASK_EVENT)
def _event(msg: Any, t: int, **_: Any) -> list[Any]:
    return [TaskEvent(t, str(msg["kind"]), str(msg.get("detail", "")))]


@register(SCHEMA_COMPRESSED_IMAGE)
def _compressed(msg: Any, t: int, **_: Any) -> list[Any]:
    return [EncodedImage(t, msg.format.lower() or "jpeg", bytes(msg.data))]


@register(SCHEMA_RAW_IMAGE)
def _raw(msg: Any, t: int, **_: Any) -> list[Any]:
    return [EncodedImage(t, msg.encoding, bytes(msg.data), msg.width, msg.height, msg.step)]


@register(SCHEMA_CALIBRATION)
def _calibration(msg: Any, t: int, **_: Any) -> list[Any]:
    k, p = list(msg.K), list(msg.P)
    fx = k[0] if k else 0.0
    baseline = -p[3] / fx if len(p) >= 4 and fx else 0.0
    return [
        CameraCalibration(
            int(msg.width), int(msg.height), fx, k[4], k[2], k[5], baseline, msg.frame_id
        )
    ]
