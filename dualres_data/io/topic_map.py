"""Which topic plays which contract role in a log.

The native contract needs no map. A ROS 2 bag (``ros2 bag record -s mcap``) is read through a
small TOML file that names the topic of each role (see docs/log-contract.md, "ROS 2 bags")::

    [topics]
    left_image = "/zed/zed_node/left/image_rect_color/compressed"
    gripper = "/gripper/command"

    [options.gripper]          # optional, per role
    open_value = 0.0
    closed_value = 1.0
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

from ..contract import (
    ROS2_CAMERA_INFO,
    ROS2_COMPRESSED_IMAGE,
    ROS2_FLOAT64,
    ROS2_IMAGE,
    ROS2_JOINT_STATE,
    ROS2_POINT_STAMPED,
    ROS2_POSE_STAMPED,
    ROS2_SCHEMAS,
    TOPIC_SCHEMAS,
    Topic,
)
from ..errors import ContractError, UsageError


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
    Role.LEFT_IMAGE: Topic.LEFT_IMAGE.value,
    Role.RIGHT_IMAGE: Topic.RIGHT_IMAGE.value,
    Role.LEFT_CALIBRATION: Topic.LEFT_CALIBRATION.value,
    Role.RIGHT_CALIBRATION: Topic.RIGHT_CALIBRATION.value,
    Role.GAZE: Topic.GAZE.value,
    Role.JOINT_STATES: Topic.JOINT_STATES.value,
    Role.EE_POSE: Topic.EE_POSE.value,
    Role.GRIPPER: Topic.GRIPPER.value,
    Role.TASK_EVENTS: Topic.TASK_EVENTS.value,
}

REQUIRED_ROLES = (Role.LEFT_IMAGE, Role.EE_POSE, Role.GRIPPER)
"""Without these there is no step: the left camera's frames and the end-effector track. Gaze,
joints, calibration and events are expected; their absence is reported by validate, not fatal.
The right camera is optional: a log without it is a one-camera log (:data:`ONE_CAMERA`)."""

STEREO = ("left", "right")
"""The cameras of a stereo log, in the order every tool lists them."""
ONE_CAMERA = ("left",)
"""The cameras of a one-camera log: the left one alone (no right camera topic, or a topic map
that names no ``right_image``); ``dualres-export --variant mono`` is its export."""

_ROS2_SCHEMAS: dict[Role, tuple[str, ...]] = {
    Role.LEFT_IMAGE: (ROS2_COMPRESSED_IMAGE, ROS2_IMAGE),
    Role.RIGHT_IMAGE: (ROS2_COMPRESSED_IMAGE, ROS2_IMAGE),
    Role.LEFT_CALIBRATION: (ROS2_CAMERA_INFO,),
    Role.RIGHT_CALIBRATION: (ROS2_CAMERA_INFO,),
    Role.GAZE_LEFT: (ROS2_POINT_STAMPED,),
    Role.GAZE_RIGHT: (ROS2_POINT_STAMPED,),
    Role.JOINT_STATES: (ROS2_JOINT_STATE,),
    Role.EE_POSE: (ROS2_POSE_STAMPED,),
    Role.GRIPPER: (ROS2_FLOAT64, ROS2_JOINT_STATE),
}
"""The ROS 2 schemas a role accepts besides its native topic's (``contract.TOPIC_SCHEMAS``)."""

ROLE_SCHEMAS: dict[Role, tuple[str, ...]] = {
    role: TOPIC_SCHEMAS.get(NATIVE_TOPICS.get(role, ""), ()) + _ROS2_SCHEMAS.get(role, ())
    for role in Role
}
"""The schemas each role accepts (native and ROS 2); anything else is an unexpected schema."""

ROLE_OPTIONS: dict[Role, tuple[str, ...]] = {
    Role.GRIPPER: ("open_value", "closed_value", "joint", "max_opening_m"),
    Role.JOINT_STATES: ("names",),
    Role.GAZE_LEFT: ("min_confidence",),
    Role.GAZE_RIGHT: ("min_confidence",),
}
"""Decoding options a topic map may give per role (see dualres.data.io.ros2 for their meaning)."""

EXAMPLE_MAP = "docs/topics-zed-ros2.toml"


@dataclass(frozen=True)
class TopicMap:
    """Role -> topic name. ``options`` carries per-role decoding options (e.g. gripper scaling)."""

    topics: dict[Role, str] = field(default_factory=lambda: dict(NATIVE_TOPICS))
    options: dict[str, object] = field(default_factory=dict)
    source: str = "native contract"  # where the map came from, for messages

    def topic(self, role: Role) -> str | None:
        return self.topics.get(role)

    def role_of(self, topic: str) -> Role | None:
        """The first role mapped to ``topic`` (a topic may serve several roles)."""
        for role, name in self.topics.items():
            if name == topic:
                return role
        return None

    @property
    def is_native(self) -> bool:
        """True for the native contract's map (by value, so that it survives pickling)."""
        return self.topics == NATIVE_TOPICS and not self.options

    def options_for(self, role: Role) -> dict[str, object]:
        opts = self.options.get(str(role))
        return dict(opts) if isinstance(opts, dict) else {}


NATIVE = TopicMap()


def _role_names() -> str:
    return ", ".join(r.value for r in Role)


def load_topic_map(path: str | os.PathLike[str]) -> TopicMap:
    """Read a topic map TOML file (``[topics]`` role = topic, optional ``[options.<role>]``).

    Raises UsageError with one line naming the file and the bad key.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the topic map ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise UsageError(
            f"{path}: the topic map is not UTF-8 (byte {exc.object[exc.start]:#04x} at offset "
            f"{exc.start}); save it as UTF-8, see {EXAMPLE_MAP}"
        ) from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(
            f"{path}: not valid TOML ({exc}); see {EXAMPLE_MAP} for the format"
        ) from exc
    unknown = sorted(set(doc) - {"topics", "options"})
    if unknown:
        raise UsageError(
            f"{path}: unknown table or key {unknown[0]!r}; a topic map has [topics] and "
            f"[options.<role>] (see {EXAMPLE_MAP})"
        )
    raw_topics = doc.get("topics")
    if not isinstance(raw_topics, dict) or not raw_topics:
        raise UsageError(
            f"{path}: no [topics] table; map each role to a topic, e.g. "
            f'left_image = "/zed/zed_node/left/image_rect_color/compressed" (see {EXAMPLE_MAP})'
        )
    topics: dict[Role, str] = {}
    for key, value in raw_topics.items():
        role = _parse_role(path, key, "[topics]")
        if not isinstance(value, str) or not value:
            raise UsageError(f"{path}: [topics] {key} must be a topic name string, got {value!r}")
        topics[role] = value
    options = _parse_options(path, doc.get("options", {}))
    return TopicMap(topics=topics, options=options, source=str(path))


def _parse_options(path: Path, raw_options: object) -> dict[str, object]:
    """The ``[options.<role>]`` tables, each option checked against the role's own."""
    if not isinstance(raw_options, dict):
        raise UsageError(f"{path}: 'options' must be a table of [options.<role>] tables")
    options: dict[str, object] = {}
    for key, value in raw_options.items():
        role = _parse_role(path, key, "[options]")
        if not isinstance(value, dict):
            raise UsageError(f"{path}: [options.{key}] must be a table, got {value!r}")
        allowed = ROLE_OPTIONS.get(role, ())
        for name in value:
            if name not in allowed:
                hint = ", ".join(allowed) if allowed else "none"
                raise UsageError(
                    f"{path}: unknown option {name!r} in [options.{key}]; options for {key}: {hint}"
                )
        options[role.value] = dict(value)
    return options


def _parse_role(path: Path, key: str, table: str) -> Role:
    try:
        return Role(key)
    except ValueError:
        raise UsageError(
            f"{path}: unknown role {key!r} in {table}; roles are: {_role_names()}"
        ) from None


def log_cameras(topic_map: TopicMap, *, has_left: bool, has_right: bool) -> tuple[str, ...]:
    """A log's cameras: :data:`STEREO`, or :data:`ONE_CAMERA` when the log has the left camera
    and the right camera's topic is absent from a native log, or the topic map names no
    ``right_image``. A map that names a right camera topic the log lacks keeps the log stereo
    (the topic is missing), and so does a log without the left camera (both are asked for)."""
    if has_right or not has_left:
        return STEREO
    if topic_map.topic(Role.RIGHT_IMAGE) is None or topic_map.is_native:
        return ONE_CAMERA
    return STEREO


def require_topic_map(
    path: str | os.PathLike[str], topic_schemas: Mapping[str, str], topic_map: TopicMap
) -> None:
    """Raise ContractError when a log needs a topic map but none was given.

    That is: the native contract is assumed (``topic_map`` is NATIVE), the log has none of the
    native topics, and it has ROS 2 schemas (a ``ros2 bag record -s mcap`` bag). The message names
    the roles and suggests a topic for the ones it can guess. ``topic_schemas``: topic -> schema.
    """
    if not topic_map.is_native:
        return
    if any(topic in topic_schemas for topic in NATIVE_TOPICS.values()):
        return
    ros2 = {t: s for t, s in topic_schemas.items() if s in ROS2_SCHEMAS or "/msg/" in s}
    if not ros2:
        return
    guesses = suggest_topic_map(ros2)
    guess = (
        "; guessed from its topics: " + ", ".join(f"{r}={t}" for r, t in guesses.items())
        if guesses
        else ""
    )
    raise ContractError(
        f"{path}: a ROS 2 bag without the native dualres topics; write a topic map TOML "
        f'([topics] role = "topic", roles: {_role_names()}) and pass --topics FILE '
        f"(example: {EXAMPLE_MAP}){guess}"
    )


def suggest_topic_map(topic_schemas: Mapping[str, str]) -> dict[str, str]:
    """Best guesses role -> topic from schema names and 'left'/'right' in topic names."""
    guesses: dict[str, str] = {}

    def pick(role: Role, schemas: tuple[str, ...], side: str = "") -> None:
        for topic, schema in sorted(topic_schemas.items()):
            if schema in schemas and (not side or side in topic.lower()):
                guesses.setdefault(role.value, topic)

    for side, image, calib, gaze in (
        ("left", Role.LEFT_IMAGE, Role.LEFT_CALIBRATION, Role.GAZE_LEFT),
        ("right", Role.RIGHT_IMAGE, Role.RIGHT_CALIBRATION, Role.GAZE_RIGHT),
    ):
        pick(image, (ROS2_COMPRESSED_IMAGE,), side)
        pick(image, (ROS2_IMAGE,), side)
        pick(calib, (ROS2_CAMERA_INFO,), side)
        pick(gaze, (ROS2_POINT_STAMPED,), side)
    pick(Role.EE_POSE, (ROS2_POSE_STAMPED,))
    pick(Role.JOINT_STATES, (ROS2_JOINT_STATE,))
    pick(Role.GRIPPER, (ROS2_FLOAT64,))
    return guesses
