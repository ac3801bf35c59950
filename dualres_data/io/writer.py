"""Writing MCAP files: the contract's episode logs and any dualres MCAP (sidecars, rollouts).

Images go into MCAP chunks of their own: small-topic messages are buffered and written as separate
chunks every ``small_flush_ns`` of log time and at close, so that a tool reading only the small
topics never decompresses an image chunk. Files are written under a temporary name unique to the
run (:func:`dualres.data.protocol.atomic.temp_path`) and renamed when complete: a crash leaves no
half-written file under the final name, and a failed close (a full disk) removes the temporary file.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, cast

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration as CalibrationPb
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import Message as ProtoMessage
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from .. import __version__
from ..contract import (
    CAMERA_FRAME_LEFT,
    CAMERA_FRAME_RIGHT,
    EPISODE_METADATA_NAME,
    JSON_SCHEMAS,
    ROBOT_BASE_FRAME,
    SCHEMA_GAZE,
    SCHEMA_GRIPPER,
    SCHEMA_JOINT_STATE,
    SCHEMA_SIM_STATE,
    SCHEMA_TASK_EVENT,
    SIM_STATE_FIELDS,
    SIM_STATE_TOPIC,
    CameraCalibration,
    EpisodeMetadata,
    GazeMessage,
    GripperMessage,
    JointStateMessage,
    SimStateMessage,
    TaskEventMessage,
    Topic,
)
from ..protocol import atomic
from ..protocol.atomic import encode_json

JPEG_QUALITY = 90


def encode_jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG-encode an HxWx3 uint8 RGB image."""
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise ValueError(f"JPEG encoding failed for an image of shape {rgb.shape}")
    return buf.tobytes()


def _stamp(msg: CalibrationPb | CompressedImage | PoseInFrame, log_time_ns: int) -> None:
    msg.timestamp.seconds = log_time_ns // 1_000_000_000
    msg.timestamp.nanos = log_time_ns % 1_000_000_000


class McapFileWriter:
    """An MCAP writer with JSON and protobuf channels, separate chunks for bulky messages, and an
    atomic rename on :meth:`close`. Use as a context manager; an exception inside discards the file.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        profile: str = "dualres",
        small_flush_ns: int = 2_000_000_000,
        chunk_size: int = 1024 * 1024,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = atomic.AtomicFile(self.path)
        self.partial_path = self._file.temp
        assert self._file.file is not None
        self._stream = cast(BinaryIO, self._file.file)  # opened "wb"
        try:  # the header is written at once: a full disk here leaves no temporary file
            self._writer = McapWriter(
                self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD
            )
            self._writer.start(profile=profile, library=f"dualres {__version__}")
        except BaseException:
            self._file.discard()
            raise
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._small: list[tuple[int, int, bytes]] = []  # (channel_id, log_time_ns, data)
        self._small_flush_ns = small_flush_ns
        self._last_flush_ns: int | None = None
        self._closed = False

    # -- channels -------------------------------------------------------------------------------
    def _channel(
        self, topic: str, schema_name: str, encoding: str, schema_data: bytes, message_encoding: str
    ) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is not None:
            return channel_id
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, encoding, schema_data)
            self._schemas[schema_name] = schema_id
        channel_id = self._writer.register_channel(topic, message_encoding, schema_id)
        self._channels[topic] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    def json_channel(self, topic: str, schema_name: str, schema: bytes | None = None) -> int:
        """Register (once) a JSON channel; ``schema`` defaults to the contract's JSON schema."""
        data = schema if schema is not None else JSON_SCHEMAS.get(schema_name, b"")
        return self._channel(
            topic, schema_name, SchemaEncoding.JSONSchema, data, MessageEncoding.JSON
        )

    def proto_channel(self, topic: str, message_class: type[ProtoMessage]) -> int:
        name = message_class.DESCRIPTOR.full_name
        fds = build_file_descriptor_set(message_class).SerializeToString()
        return self._channel(topic, name, SchemaEncoding.Protobuf, fds, MessageEncoding.Protobuf)

    # -- messages -------------------------------------------------------------------------------
    def _add(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        sequence = self._sequence[channel_id]
        self._sequence[channel_id] = sequence + 1
        self._writer.add_message(
            channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=sequence
        )

    def write_small(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Queue a small message; small messages are flushed into chunks of their own."""
        self._small.append((channel_id, int(log_time_ns), data))
        if self._last_flush_ns is None:
            self._last_flush_ns = int(log_time_ns)
        elif log_time_ns - self._last_flush_ns >= self._small_flush_ns:
            self.flush_small()

    def write_bulky(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Write a large message (an image) straight into the current bulky chunk."""
        self._add(channel_id, int(log_time_ns), data)

    def write_json(self, topic: str, schema_name: str, log_time_ns: int, obj: object) -> None:
        """One JSON message (anything :func:`~dualres.data.protocol.atomic.encode_json` encodes)."""
        self.write_small(self.json_channel(topic, schema_name), log_time_ns, encode_json(obj))

    def write_proto(
        self, topic: str, msg: ProtoMessage, log_time_ns: int, bulky: bool = False
    ) -> None:
        channel_id = self.proto_channel(topic, type(msg))
        data = msg.SerializeToString()
        if bulky:
            self.write_bulky(channel_id, log_time_ns, data)
        else:
            self.write_small(channel_id, log_time_ns, data)

    def flush_small(self) -> None:
        """End the current bulky chunk and write the queued small messages as chunks of their own.

        mcap's ``Writer.flush()`` finishes the chunk in progress (none is written when it holds
        no message) and hands everything so far to the file, so the flushed small messages
        survive a crash of this process.
        """
        if not self._small:
            return
        self._writer.flush()
        for channel_id, log_time_ns, data in sorted(self._small, key=lambda m: m[1]):
            self._add(channel_id, log_time_ns, data)
        self._writer.flush()
        self._small.clear()
        self._last_flush_ns = None

    def add_metadata(self, name: str, record: dict[str, str]) -> None:
        self._writer.add_metadata(name, record)

    # -- finishing ------------------------------------------------------------------------------
    def close(self) -> Path:
        """Finish the file, fsync it and rename it to its final name; on failure (a full disk)
        the temporary file is removed and the error raised."""
        if self._closed:
            return self.path
        try:
            self.flush_small()
            self._writer.finish()
        except BaseException:
            self.abort()
            raise
        self._file.commit()  # removes the temporary file when it fails
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Discard the partial file."""
        if self._closed:
            return
        self._file.discard()
        self._closed = True

    def __enter__(self) -> McapFileWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def calibration_message(calib: CameraCalibration, log_time_ns: int) -> CalibrationPb:
    msg = CalibrationPb()
    _stamp(msg, log_time_ns)
    msg.frame_id = calib.frame_id
    msg.width, msg.height = calib.width, calib.height
    msg.distortion_model = "plumb_bob"
    msg.D.extend([0.0] * 5)
    msg.K.extend([calib.fx, 0.0, calib.cx, 0.0, calib.fy, calib.cy, 0.0, 0.0, 1.0])
    msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    tx = -calib.fx * calib.baseline_m
    msg.P.extend([calib.fx, 0.0, calib.cx, tx, 0.0, calib.fy, calib.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return msg


class LogWriter(McapFileWriter):
    """Writes one episode log in the dualres contract.

    >>> with LogWriter("ep.mcap", EpisodeMetadata(seed=3), left_calib, right_calib) as log:
    ...     log.write_frame("left", t_ns, rgb_or_jpeg_bytes)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: EpisodeMetadata,
        left_calibration: CameraCalibration | None = None,
        right_calibration: CameraCalibration | None = None,
        *,
        start_time_ns: int = 0,
        jpeg_quality: int = JPEG_QUALITY,
        small_flush_ns: int = 2_000_000_000,
    ) -> None:
        super().__init__(path, small_flush_ns=small_flush_ns)
        if not metadata.tool_version:
            metadata = EpisodeMetadata(**{**metadata.__dict__, "tool_version": __version__})
        self.jpeg_quality = jpeg_quality
        try:  # written at once: a full disk here leaves no temporary file
            self.add_metadata(EPISODE_METADATA_NAME, metadata.to_record())
            for topic, calib in (
                (Topic.LEFT_CALIBRATION, left_calibration),
                (Topic.RIGHT_CALIBRATION, right_calibration),
            ):
                if calib is not None:
                    message = calibration_message(calib, start_time_ns)
                    self.write_proto(topic, message, start_time_ns)
            self.flush_small()  # the calibration survives a recording cut off at any point
        except BaseException:
            self.abort()
            raise

    def write_frame(self, camera: str, log_time_ns: int, image: np.ndarray | bytes) -> None:
        """One camera frame: an HxWx3 uint8 RGB array (JPEG-encoded here) or JPEG bytes."""
        if camera not in ("left", "right"):
            raise ValueError(f"camera must be 'left' or 'right', got {camera!r}")
        topic = Topic.LEFT_IMAGE if camera == "left" else Topic.RIGHT_IMAGE
        msg = CompressedImage()
        _stamp(msg, log_time_ns)
        msg.frame_id = CAMERA_FRAME_LEFT if camera == "left" else CAMERA_FRAME_RIGHT
        msg.format = "jpeg"
        msg.data = image if isinstance(image, bytes) else encode_jpeg(image, self.jpeg_quality)
        self.write_proto(topic, msg, log_time_ns, bulky=True)

    def write_gaze(
        self,
        log_time_ns: int,
        left_xy: Sequence[float],
        left_valid: bool,
        right_xy: Sequence[float],
        right_valid: bool,
    ) -> None:
        """Gaze of both eyes in full-resolution pixels of each camera's image."""
        self.write_json(
            Topic.GAZE,
            SCHEMA_GAZE,
            log_time_ns,
            GazeMessage(
                left_x=float(left_xy[0]),
                left_y=float(left_xy[1]),
                left_valid=bool(left_valid),
                right_x=float(right_xy[0]),
                right_y=float(right_xy[1]),
                right_valid=bool(right_valid),
            ),
        )

    def write_joints(
        self, log_time_ns: int, names: Sequence[str], positions_rad: Sequence[float] | np.ndarray
    ) -> None:
        self.write_json(
            Topic.JOINT_STATES,
            SCHEMA_JOINT_STATE,
            log_time_ns,
            JointStateMessage(name=list(names), position=[float(p) for p in positions_rad]),
        )

    def write_ee_pose(
        self,
        log_time_ns: int,
        position_m: Sequence[float] | np.ndarray,
        orientation_xyzw: Sequence[float] | np.ndarray,
    ) -> None:
        """End-effector pose in the robot base frame: position in m, unit quaternion (x, y, z, w)."""
        msg = PoseInFrame()
        _stamp(msg, log_time_ns)
        msg.frame_id = ROBOT_BASE_FRAME
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(v) for v in position_m)
        q.x, q.y, q.z, q.w = (float(v) for v in orientation_xyzw)
        self.write_proto(Topic.EE_POSE, msg, log_time_ns)

    def write_gripper(
        self, log_time_ns: int, command: float, opening_m: float | None = None
    ) -> None:
        """Gripper command (0 = open, 1 = closed) and, if measured, the finger opening in m."""
        obj = GripperMessage(command=float(command))
        if opening_m is not None:
            obj["opening_m"] = float(opening_m)
        self.write_json(Topic.GRIPPER, SCHEMA_GRIPPER, log_time_ns, obj)

    def write_sim_state(self, log_time_ns: int, state: SimStateMessage) -> None:
        """The simulator's privileged state of a step (:data:`SIM_STATE_FIELDS`, optional topic)."""
        obj = {name: [float(v) for v in state[name]] for name, _ in SIM_STATE_FIELDS}
        self.write_json(SIM_STATE_TOPIC, SCHEMA_SIM_STATE, log_time_ns, obj)

    def write_event(self, log_time_ns: int, kind: str, detail: str = "") -> None:
        self.write_json(
            Topic.TASK_EVENTS,
            SCHEMA_TASK_EVENT,
            log_time_ns,
            TaskEventMessage(kind=str(kind), detail=detail),
        )
