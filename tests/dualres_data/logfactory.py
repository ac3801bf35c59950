"""Tiny synthetic logs for the dualres_data tests (native contract and ROS 2 bags)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer as Ros2Writer

from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.io.ros2 import MSGDEFS, header
from dualres.data.io.writer import LogWriter, encode_jpeg

WIDTH, HEIGHT = 64, 48
STEP_NS = 100_000_000  # 10 Hz
T0_NS = 1_000_000_000
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")


def calibrations() -> tuple[CameraCalibration, CameraCalibration]:
    left = CameraCalibration(WIDTH, HEIGHT, 50.0, 50.0, WIDTH / 2, HEIGHT / 2, 0.0, "camera_left")
    right = CameraCalibration(
        WIDTH, HEIGHT, 50.0, 50.0, WIDTH / 2, HEIGHT / 2, 0.063, "camera_right"
    )
    return left, right


def frame(step: int, camera: str = "left", size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    """A small RGB frame whose content depends on the step (so decoding can be checked)."""
    width, height = size
    img = np.zeros((height, width, 3), np.uint8)
    img[..., 0] = (step * 10) % 256
    img[..., 1] = 100 if camera == "left" else 200
    img[:, : (step % width) + 1, 2] = 255
    return img


def write_log(
    path: Path,
    steps: int = 10,
    *,
    gaze_rate: int = 3,  # gaze samples per step
    drop_left: tuple[int, ...] = (),  # steps whose left frame is not written
    drop_right: tuple[int, ...] = (),
    skip_steps: tuple[int, ...] = (),  # steps with no frames at all (a gap)
    gaze_xy: tuple[float, float] | None = None,  # fixed gaze point (default: image centre)
    blink_steps: tuple[int, ...] = (),  # steps whose gaze is invalid
    right_offset_ns: int = 1_000_000,  # right frames arrive 1 ms after the left ones
    calibration: bool = True,
    pose: bool = True,
    gripper: bool = True,
    events: bool = True,
    frame_bytes: dict[tuple[str, int], bytes] | None = None,  # (camera, step) -> raw JPEG bytes
    metadata: EpisodeMetadata | None = None,
) -> Path:
    left_c, right_c = calibrations() if calibration else (None, None)
    meta = metadata or EpisodeMetadata(operator="test", seed=1)
    with LogWriter(path, meta, left_c, right_c, start_time_ns=T0_NS) as log:
        for i in range(steps):
            t = T0_NS + i * STEP_NS
            if i not in skip_steps:
                for camera, dt, dropped in (
                    ("left", 0, drop_left),
                    ("right", right_offset_ns, drop_right),
                ):
                    if i in dropped:
                        continue
                    data = (frame_bytes or {}).get((camera, i))
                    log.write_frame(camera, t + dt, data if data is not None else frame(i, camera))
            if pose:
                log.write_ee_pose(t, (0.1 * i, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
            log.write_joints(t, JOINTS, [0.01 * i] * len(JOINTS))
            if gripper:
                log.write_gripper(t, 1.0 if i >= steps // 2 else 0.0, 0.04)
            for k in range(gaze_rate):
                tg = t + k * STEP_NS // gaze_rate
                xy = gaze_xy or (WIDTH / 2 + i, HEIGHT / 2)
                valid = i not in blink_steps
                log.write_gaze(tg, xy, valid, (xy[0] - 5, xy[1]), valid)
        if events:
            log.write_event(T0_NS, "episode_start")
            log.write_event(T0_NS + (steps - 1) * STEP_NS, "success", "threaded")
    return path


ZED_TOPICS = {
    "left_image": "/zed/zed_node/left/image_rect_color/compressed",
    "right_image": "/zed/zed_node/right/image_rect_color/compressed",
    "left_calibration": "/zed/zed_node/left/camera_info",
    "right_calibration": "/zed/zed_node/right/camera_info",
    "gaze_left": "/eye_tracker/gaze/left",
    "gaze_right": "/eye_tracker/gaze/right",
    "joint_states": "/joint_states",
    "ee_pose": "/ur/tcp_pose",
    "gripper": "/gripper/command",
}


def write_ros2_bag(
    path: Path,
    steps: int = 6,
    *,
    raw_images: bool = False,
    blink_steps: tuple[int, ...] = (),
    step_displacement_m: Sequence[float] | None = None,
    size: tuple[int, int] = (WIDTH, HEIGHT),
) -> Path:
    """A ZED-wrapper-style ROS 2 bag written with mcap_ros2's writer.

    The end effector moves along x by 0.1 m per step, or by ``step_displacement_m[i]`` from step
    i to i + 1 (fast and slow steps for annotate); the gaze moves right 1 px per step, wrapping
    every 10 steps so that it stays inside the frames (``size`` = (width, height) px)."""
    width, height = size
    xs = (
        [0.1 * i for i in range(steps)]
        if step_displacement_m is None
        else np.concatenate([[0.0], np.cumsum(step_displacement_m)])[:steps].tolist()
    )
    with open(path, "wb") as stream:
        writer = Ros2Writer(stream)
        schemas = {name: writer.register_msgdef(name, text) for name, text in MSGDEFS.items()}
        for side, baseline in (("left", 0.0), ("right", 0.063)):
            fx = 50.0
            writer.write_message(
                ZED_TOPICS[f"{side}_calibration"],
                schemas["sensor_msgs/msg/CameraInfo"],
                {
                    "header": header(T0_NS, f"zed_{side}_camera_optical_frame"),
                    "height": height,
                    "width": width,
                    "distortion_model": "plumb_bob",
                    "d": [0.0] * 5,
                    "k": [fx, 0, width / 2, 0, fx, height / 2, 0, 0, 1],
                    "r": [1, 0, 0, 0, 1, 0, 0, 0, 1],
                    "p": [fx, 0, width / 2, -fx * baseline, 0, fx, height / 2, 0, 0, 0, 1, 0],
                    "binning_x": 0,
                    "binning_y": 0,
                    "roi": {
                        "x_offset": 0,
                        "y_offset": 0,
                        "height": 0,
                        "width": 0,
                        "do_rectify": False,
                    },
                },
                log_time=T0_NS,
            )
        for i in range(steps):
            t = T0_NS + i * STEP_NS
            for side, dt in (("left", 0), ("right", 1_000_000)):
                img = frame(i, side, size)
                if raw_images:
                    bgra = np.concatenate([img[..., ::-1], np.full_like(img[..., :1], 255)], 2)
                    writer.write_message(
                        ZED_TOPICS[f"{side}_image"].removesuffix("/compressed"),
                        schemas["sensor_msgs/msg/Image"],
                        {
                            "header": header(t),
                            "height": height,
                            "width": width,
                            "encoding": "bgra8",
                            "is_bigendian": 0,
                            "step": width * 4,
                            "data": bgra.tobytes(),
                        },
                        log_time=t + dt,
                    )
                else:
                    writer.write_message(
                        ZED_TOPICS[f"{side}_image"],
                        schemas["sensor_msgs/msg/CompressedImage"],
                        {
                            "header": header(t),
                            "format": "bgr8; jpeg compressed bgr8",
                            "data": encode_jpeg(img),
                        },
                        log_time=t + dt,
                    )
            writer.write_message(
                ZED_TOPICS["ee_pose"],
                schemas["geometry_msgs/msg/PoseStamped"],
                {
                    "header": header(t, "base"),
                    "pose": {
                        "position": {"x": xs[i], "y": 0.0, "z": 0.3},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                },
                log_time=t,
            )
            writer.write_message(
                ZED_TOPICS["joint_states"],
                schemas["sensor_msgs/msg/JointState"],
                {
                    "header": header(t),
                    "name": [*JOINTS, "finger_joint"],
                    "position": [0.01 * i] * len(JOINTS) + [0.8 if i >= steps // 2 else 0.0],
                    "velocity": [],
                    "effort": [],
                },
                log_time=t,
            )
            writer.write_message(
                ZED_TOPICS["gripper"],
                schemas["std_msgs/msg/Float64"],
                {"data": 1.0 if i >= steps // 2 else 0.0},
                log_time=t,
            )
            for side, dx in (("left", 0.0), ("right", -5.0)):
                x = math.nan if i in blink_steps else width / 2 + i % 10 + dx
                writer.write_message(
                    ZED_TOPICS[f"gaze_{side}"],
                    schemas["geometry_msgs/msg/PointStamped"],
                    {"header": header(t), "point": {"x": x, "y": height / 2, "z": 1.0}},
                    log_time=t + 2_000_000,
                )
        writer.finish()
    return path


def zed_toml(path: Path, **overrides: str) -> Path:
    lines = ["[topics]"]
    for role, topic in {**ZED_TOPICS, **overrides}.items():
        if topic:
            lines.append(f'{role} = "{topic}"')
    path.write_text("\n".join(lines) + "\n")
    return path
