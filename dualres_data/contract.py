"""The dualres log contract, encoded once: topics, schemas, units, frames and timestamps.

See docs/log-contract.md for the prose version. Every tool takes topic names, schema names and
units from here. All timestamps are integer nanoseconds (``log_time_ns``), as MCAP stores them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NotRequired, TypedDict

from .jsontypes import JsonValue

CONTRACT_VERSION = "1.0"
"""Written into every log's ``dualres.episode`` metadata record (key ``contract_version``)."""

EPISODE_METADATA_NAME = "dualres.episode"
STEP_RATE_HZ_DEFAULT = 10.0  # the paper's teleoperation step rate


class Topic(StrEnum):
    """Native contract topics. Images live in MCAP chunks of their own (see writer)."""

    LEFT_IMAGE = "/camera/left/image"  # foxglove.CompressedImage (JPEG) or foxglove.RawImage
    RIGHT_IMAGE = "/camera/right/image"
    LEFT_CALIBRATION = "/camera/left/calibration"  # foxglove.CameraCalibration
    RIGHT_CALIBRATION = "/camera/right/calibration"
    GAZE = "/gaze"  # dualres.Gaze (JSON), both eyes, full-resolution pixels, tracker rate
    JOINT_STATES = "/robot/joint_states"  # dualres.JointState (JSON), rad
    EE_POSE = "/robot/ee_pose"  # foxglove.PoseInFrame, m + unit quaternion, frame "base"
    GRIPPER = "/robot/gripper"  # dualres.Gripper (JSON)
    TASK_EVENTS = "/task/events"  # dualres.TaskEvent (JSON)


# The evaluator's extra channels in a rollout log (a contract log plus these two; viz reads them).
SIM_STATE_TOPIC = "/sim/state"  # dualres.SimState (JSON), one per step; simulators only (optional)
SCHEMA_SIM_STATE = "dualres.SimState"
SIM_STATE_FIELDS: tuple[tuple[str, int], ...] = (
    ("grasp_point", 3),  # m, base frame: the thread vertex the operator grasps
    ("thread_tip", 3),  # m
    ("eye_position", 3),  # m: the centre of the needle's eye
    ("eye_orientation", 4),  # quaternion x, y, z, w: x across the opening, y insertion, z up
    ("ee_position", 3),  # m
    ("ee_orientation", 4),  # quaternion x, y, z, w
    ("gripper_opening_m", 1),  # m
    ("grasped", 1),  # 1 while the thread is held, else 0
)
"""The privileged simulator state of one step, in this order when flattened (22 values): what a
state policy sees (docs/results.md, rung R2). A robot's log has no such topic."""
SIM_STATE_DIM = sum(width for _, width in SIM_STATE_FIELDS)


SimStateMessage = Mapping[str, Sequence[float]]
"""A ``dualres.SimState`` message (JSON): field -> its values, :data:`SIM_STATE_FIELDS`."""


def flatten_sim_state(state: SimStateMessage) -> list[float]:
    """A ``dualres.SimState`` message (field -> values) as SIM_STATE_DIM floats in field order;
    KeyError/TypeError/ValueError for a message that lacks a field or holds a non-number."""
    values = [float(v) for name, width in SIM_STATE_FIELDS for v in state[name][:width]]
    if len(values) != SIM_STATE_DIM:
        raise ValueError(f"{len(values)} values, expected {SIM_STATE_DIM}")
    return values


ROLLOUT_GAZE_TOPIC = "/rollout/predicted_gaze"  # dualres.Gaze, full-resolution pixels
ROLLOUT_BRANCH_TOPIC = "/rollout/branch"  # dualres.RolloutStep (JSON), one per control step

IMAGE_TOPICS = (Topic.LEFT_IMAGE, Topic.RIGHT_IMAGE)
CALIBRATION_TOPICS = (Topic.LEFT_CALIBRATION, Topic.RIGHT_CALIBRATION)
SMALL_TOPICS = (Topic.GAZE, Topic.JOINT_STATES, Topic.EE_POSE, Topic.GRIPPER, Topic.TASK_EVENTS)

# Schema names and encodings of each native topic.
SCHEMA_COMPRESSED_IMAGE = "foxglove.CompressedImage"
SCHEMA_RAW_IMAGE = "foxglove.RawImage"
SCHEMA_CALIBRATION = "foxglove.CameraCalibration"
SCHEMA_POSE = "foxglove.PoseInFrame"
SCHEMA_GAZE = "dualres.Gaze"
SCHEMA_JOINT_STATE = "dualres.JointState"
SCHEMA_GRIPPER = "dualres.Gripper"
SCHEMA_TASK_EVENT = "dualres.TaskEvent"

TOPIC_SCHEMAS: dict[str, tuple[str, ...]] = {
    Topic.LEFT_IMAGE: (SCHEMA_COMPRESSED_IMAGE, SCHEMA_RAW_IMAGE),
    Topic.RIGHT_IMAGE: (SCHEMA_COMPRESSED_IMAGE, SCHEMA_RAW_IMAGE),
    Topic.LEFT_CALIBRATION: (SCHEMA_CALIBRATION,),
    Topic.RIGHT_CALIBRATION: (SCHEMA_CALIBRATION,),
    Topic.GAZE: (SCHEMA_GAZE,),
    Topic.JOINT_STATES: (SCHEMA_JOINT_STATE,),
    Topic.EE_POSE: (SCHEMA_POSE,),
    Topic.GRIPPER: (SCHEMA_GRIPPER,),
    Topic.TASK_EVENTS: (SCHEMA_TASK_EVENT,),
}

# ROS 2 schemas read through a topic map (``ros2 bag record -s mcap``; see dualres.data.io.ros2).
ROS2_COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
ROS2_IMAGE = "sensor_msgs/msg/Image"
ROS2_CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ROS2_JOINT_STATE = "sensor_msgs/msg/JointState"
ROS2_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ROS2_POINT_STAMPED = "geometry_msgs/msg/PointStamped"
ROS2_FLOAT64 = "std_msgs/msg/Float64"
ROS2_SCHEMAS = (
    ROS2_COMPRESSED_IMAGE,
    ROS2_IMAGE,
    ROS2_CAMERA_INFO,
    ROS2_JOINT_STATE,
    ROS2_POSE_STAMPED,
    ROS2_POINT_STAMPED,
    ROS2_FLOAT64,
)

CAMERA_FRAME_LEFT = "camera_left"
CAMERA_FRAME_RIGHT = "camera_right"
ROBOT_BASE_FRAME = "base"


class EventKind(StrEnum):
    """Task events a recorder may write on ``/task/events``.

    Failure/recovery ground truth: ``failure_start`` .. ``failure_end`` is the failure window
    (the thread passes by the eye), ``recovery_start`` .. ``recovery_end`` the retreat after it.
    ``takeover``: the steps before it were commanded by another driver than the operator (a
    policy in ``dualres-eval --takeover``); ``dualres-export --after-takeover`` leaves them out.
    Appended last: a kind's position is its bit in a LeRobot export's ``task_events``.
    """

    EPISODE_START = "episode_start"
    GRASP = "grasp"
    PICK_SUCCESS = "pick_success"
    RELEASE = "release"
    THREAD_ATTEMPT = "thread_attempt"
    MISS = "miss"
    FAILURE_START = "failure_start"
    FAILURE_END = "failure_end"
    RECOVERY_START = "recovery_start"
    RECOVERY_END = "recovery_end"
    RETRY = "retry"
    SUCCESS = "success"
    GIVE_UP = "give_up"
    EPISODE_END = "episode_end"
    TAKEOVER = "takeover"  # the operator takes over from another driver (a policy) here
    PHYSICS_RESET = "physics_reset"  # the simulator diverged and MuJoCo reset the scene here


def _object_schema(title: str, properties: Mapping[str, JsonValue], required: list[str]) -> bytes:
    schema = {"title": title, "type": "object", "properties": properties, "required": required}
    return json.dumps(schema, sort_keys=True).encode()


class GazeMessage(TypedDict):
    """A ``dualres.Gaze`` message: both eyes, full-resolution pixels of each eye's own image."""

    left_x: float
    left_y: float
    left_valid: bool
    right_x: float
    right_y: float
    right_valid: bool


class JointStateMessage(TypedDict):
    """A ``dualres.JointState`` message: joint names and positions (rad, or m if prismatic)."""

    name: list[str]
    position: list[float]


class GripperMessage(TypedDict):
    """A ``dualres.Gripper`` message: the command (0 open, 1 closed), the opening if measured (m)."""

    command: float
    opening_m: NotRequired[float]


class TaskEventMessage(TypedDict):
    """A ``dualres.TaskEvent`` message: an :class:`EventKind` value and a free detail."""

    kind: str
    detail: NotRequired[str]


_NUM = {"type": "number"}
_BOOL = {"type": "boolean"}
JSON_SCHEMAS: dict[str, bytes] = {
    SCHEMA_GAZE: _object_schema(
        SCHEMA_GAZE,
        {
            "left_x": _NUM,  # full-resolution pixels of the left image, origin top-left, +x right
            "left_y": _NUM,  # +y down
            "left_valid": _BOOL,  # false while the tracker lost the eye (blink)
            "right_x": _NUM,
            "right_y": _NUM,
            "right_valid": _BOOL,
        },
        ["left_x", "left_y", "left_valid", "right_x", "right_y", "right_valid"],
    ),
    SCHEMA_JOINT_STATE: _object_schema(
        SCHEMA_JOINT_STATE,
        {
            "name": {"type": "array", "items": {"type": "string"}},
            "position": {"type": "array", "items": _NUM},
        },  # rad (or m for prismatic joints)
        ["name", "position"],
    ),
    SCHEMA_GRIPPER: _object_schema(
        SCHEMA_GRIPPER,
        {
            "command": _NUM,  # 0 = open, 1 = closed (what the operator asked for)
            "opening_m": _NUM,
        },  # measured finger opening, m
        ["command"],
    ),
    SCHEMA_TASK_EVENT: _object_schema(
        SCHEMA_TASK_EVENT,
        {"kind": {"type": "string"}, "detail": {"type": "string"}},
        ["kind"],
    ),
    SCHEMA_SIM_STATE: _object_schema(
        SCHEMA_SIM_STATE,
        {
            name: {"type": "array", "items": _NUM, "minItems": width, "maxItems": width}
            for name, width in SIM_STATE_FIELDS
        },
        [name for name, _ in SIM_STATE_FIELDS],
    ),
}


@dataclass(frozen=True)
class EpisodeMetadata:
    """The ``dualres.episode`` metadata record of a log (MCAP metadata values are strings)."""

    task: str = "needle_threading"
    operator: str = "unknown"
    step_rate_hz: float = STEP_RATE_HZ_DEFAULT  # teleoperation steps per second
    tool_version: str = ""
    contract_version: str = CONTRACT_VERSION
    seed: int | None = None  # simulator seed, when the log comes from dualres-sim
    tags: dict[str, str] = field(default_factory=dict)  # free tags

    def to_record(self) -> dict[str, str]:
        record = {
            "task": self.task,
            "operator": self.operator,
            "step_rate_hz": repr(float(self.step_rate_hz)),
            "tool_version": self.tool_version,
            "contract_version": self.contract_version,
            "tags": json.dumps(self.tags, sort_keys=True),
        }
        if self.seed is not None:
            record["seed"] = str(self.seed)
        return record

    @classmethod
    def from_record(cls, record: dict[str, str]) -> EpisodeMetadata:
        seed = record.get("seed")
        return cls(
            task=record.get("task", "unknown"),
            operator=record.get("operator", "unknown"),
            step_rate_hz=float(record.get("step_rate_hz", STEP_RATE_HZ_DEFAULT)),
            tool_version=record.get("tool_version", ""),
            contract_version=record.get("contract_version", ""),
            seed=int(seed) if seed not in (None, "") else None,
            tags=json.loads(record.get("tags", "{}") or "{}"),
        )


@dataclass(frozen=True)
class CameraCalibration:
    """Pinhole intrinsics of one camera, in full-resolution pixels.

    ``baseline_m`` is the stereo baseline (the right camera's offset along +x of the left camera),
    stored as ``P[3] = -fx * baseline_m`` in the right camera's projection matrix (ROS convention).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float = 0.0
    frame_id: str = ""

    def project(self, point_camera_m: Iterable[float]) -> tuple[float, float]:
        """Project a point in this camera's optical frame (+z forward, +x right, +y down), m."""
        x, y, z = (float(v) for v in point_camera_m)
        return self.fx * x / z + self.cx, self.fy * y / z + self.cy
