"""Which topic plays which contract role in a log.

The native contract needs no map. A ROS 2 bag (``ros2 bag record -s mcap``) is read through a
small TOML file that names the topic of each role (see docs/log-contract.md, "ROS 2 bags").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from .contract import Topic


class Role(StrEnum):
    LEFT_IMAGE = "left_image"
    RIGHT_IMAGE = "right_image"
    LEFT_CALIBRATION = "left_calibration"
    RIGHT_CALIBRATION = "right_calibration"
    GAZE = "gaze"  # both eyes in one message (native)
    GAZE_LEFT = "gaze_left"  # one topic per eye (ROS 2 PointStamped)
    GAZE_RIGHT = "gaze_right"
    JOINT_STATES = "joint_states"
    EE_POSE = "ee_pose"
    GRIPPER = "gripper"
    TASK_EVENTS = "task_events"


NATIVE_TOPICS: dict[Role, str] = {
    Role.LEFT_IMAGE: Topic.LEFT_IMAGE,
    Role.RIGHT_IMAGE: Topic.RIGHT_IMAGE,
    Role.LEFT_CALIBRATION: Topic.LEFT_CALIBRATION,
    Role.RIGHT_CALIBRATION: Topic.RIGHT_CALIBRATION,
    Role.GAZE: Topic.GAZE,
    Role.JOINT_STATES: Topic.JOINT_STATES,
    Role.EE_POSE: Topic.EE_POSE,
    Role.GRIPPER: Topic.GRIPPER,
    Role.TASK_EVENTS: Topic.TASK_EVENTS,
}


@dataclass(frozen=True)
class TopicMap:
    """Role -> topic name. ``options`` carries per-role decoding options (e.g. gripper scaling)."""

    topics: dict[Role, str] = field(default_factory=lambda: dict(NATIVE_TOPICS))
    options: dict[str, object] = field(default_factory=dict)
    source: str = "native contract"  # where the map came from, for messages

    def topic(self, role: Role) -> str | None:
        return self.topics.get(role)

    def role_of(self, topic: str) -> Role | None:
        for role, name in self.topics.items():
            if name == topic:
                return role
        return None


NATIVE = TopicMap()
