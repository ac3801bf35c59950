"""The contract's plain records: what reading a log gives, whatever its format.

A native log and a ROS 2 bag read through a topic map give the same records
(:meth:`dualres.data.io.reader.LogReader.iter_records`); the converters that make them from decoded
messages live in ``dualres.data.io._convert`` (native schemas) and :mod:`dualres.data.io.ros2`.
Units: m, rad, full-resolution pixels; every time is an integer ``log_time_ns``.
:class:`~dualres.data.contract.CameraCalibration` (a calibration topic's record) is defined with
the contract and re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .contract import CameraCalibration

RAW_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
"""Raw image encodings :meth:`EncodedImage.decode` reads, and their channels per pixel."""


@dataclass(frozen=True, slots=True)
class PoseSample:
    """End-effector pose in the robot base frame."""

    log_time_ns: int
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]  # unit quaternion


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
    kind: str  # an EventKind value (or another recorder's kind)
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
        if self.format in RAW_CHANNELS:
            return self._decode_raw(RAW_CHANNELS[self.format])
        # straight to RGB (no BGR copy, no conversion pass); cv2 still holds a temporary copy
        rgb = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_COLOR_RGB)
        if rgb is None or rgb.ndim != 3:
            raise ValueError(f"{self.format or 'compressed'} image data could not be decoded")
        return rgb

    def _decode_raw(self, channels: int) -> np.ndarray:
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


Record = (
    PoseSample
    | GazeSample
    | JointSample
    | GripperSample
    | TaskEvent
    | EncodedImage
    | CameraCalibration
)
"""Every kind of record a converter makes from a decoded message (:data:`dualres.data.io._convert.Converter`)."""


__all__ = [
    "RAW_CHANNELS",
    "CameraCalibration",
    "EncodedImage",
    "GazeSample",
    "GripperSample",
    "JointSample",
    "PoseSample",
    "Record",
    "TaskEvent",
]
