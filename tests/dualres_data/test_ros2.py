"""ROS 2 bags (written with mcap_ros2's writer under ZED-style topic names) through a topic map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from logfactory import HEIGHT, JOINTS, T0_NS, WIDTH, ZED_TOPICS, write_ros2_bag, zed_toml

from dualres.data.errors import ContractError, UsageError
from dualres.data.io.episode import load_episode
from dualres.data.io.reader import LogReader
from dualres.data.io.ros2 import MSGDEFS
from dualres.data.io.topic_map import Role, load_topic_map

REPO = Path(__file__).resolve().parents[2]


def test_bag_reads_through_a_topic_map(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=6, blink_steps=(2,))
    ep = load_episode(bag, load_topic_map(zed_toml(tmp_path / "map.toml")))
    assert len(ep) == 6
    np.testing.assert_allclose(ep.ee_position[:, 0], 0.1 * np.arange(6))
    assert ep.joint_names == (*JOINTS, "finger_joint")
    assert ep.gripper_command.tolist() == [0, 0, 0, 1, 1, 1]
    assert np.isnan(ep.gripper_opening).all()  # a Float64 command carries no opening
    np.testing.assert_allclose(ep.gaze_left[[0, 1, 3], 0], WIDTH / 2 + np.array([0, 1, 3]))
    np.testing.assert_allclose(ep.gaze_right[[0, 1, 3], 0], WIDTH / 2 + np.array([0, 1, 3]) - 5)
    # NaN x/y = the tracker lost the eye
    assert ep.gaze_left_valid.tolist() == [True, True, False, True, True, True]
    assert ep.gaze_right_valid.tolist() == ep.gaze_left_valid.tolist()
    assert ep.left_calibration is not None and ep.left_calibration.width == WIDTH
    assert ep.right_calibration is not None
    assert math.isclose(ep.right_calibration.baseline_m, 0.063)
    assert ep.right_calibration.frame_id == "zed_right_camera_optical_frame"
    with ep.frames() as frames:
        left, right = frames[2]
    assert left.shape == (HEIGHT, WIDTH, 3)
    assert abs(int(left[0, 0, 0]) - 20) < 4 and abs(int(right[0, 0, 1]) - 200) < 4


def test_raw_bgra_images(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=3, raw_images=True)
    tmap = load_topic_map(
        zed_toml(
            tmp_path / "map.toml",
            left_image="/zed/zed_node/left/image_rect_color",
            right_image="/zed/zed_node/right/image_rect_color",
        )
    )
    ep = load_episode(bag, tmap)
    with ep.frames() as frames:
        left, right = frames[1]
    assert left[0, 0].tolist() == [10, 100, 255] and right[0, 0].tolist() == [10, 200, 255]


def test_gripper_from_a_joint_state_and_joint_selection(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=4)
    path = zed_toml(tmp_path / "map.toml", gripper="/joint_states")
    path.write_text(
        path.read_text()
        + (
            '[options.gripper]\njoint = "finger_joint"\nopen_value = 0.0\nclosed_value = 0.8\n'
            "max_opening_m = 0.085\n"
            '[options.joint_states]\nnames = ["elbow", "shoulder_pan"]\n'
        )
    )
    ep = load_episode(bag, load_topic_map(path))
    assert ep.gripper_command.tolist() == [0, 0, 1, 1]
    np.testing.assert_allclose(ep.gripper_opening, [0.085, 0.085, 0, 0])
    assert ep.joint_names == ("elbow", "shoulder_pan") and ep.joints.shape == (4, 2)


def test_bag_without_a_map_says_to_write_one(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=2)
    with pytest.raises(
        ContractError,
        match=(
            r"bag\.mcap: a ROS 2 bag without the native dualres topics; write a topic map TOML "
            r".*roles: left_image, right_image.*--topics FILE \(example: "
            r"docs/topics-zed-ros2\.toml\); guessed from its topics: "
            r"left_image=/zed/zed_node/left/image_rect_color/compressed"
        ),
    ):
        LogReader(bag)


def test_point_stamped_must_be_mapped_as_gaze(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=2)
    tmap = load_topic_map(zed_toml(tmp_path / "m.toml", ee_pose=ZED_TOPICS["gaze_left"]))
    with pytest.raises(
        ContractError,
        match=(
            r"topic '/eye_tracker/gaze/left' \(ee_pose \(topic map .*m\.toml\)\) has unexpected "
            r"schema 'geometry_msgs/msg/PointStamped'; expected foxglove\.PoseInFrame or "
            r"geometry_msgs/msg/PoseStamped"
        ),
    ):
        load_episode(bag, tmap)


def test_min_confidence_option(tmp_path: Path) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=2)  # z = 1.0 on every gaze point
    path = zed_toml(tmp_path / "m.toml")
    path.write_text(path.read_text() + "[options.gaze_left]\nmin_confidence = 1.5\n")
    ep = load_episode(bag, load_topic_map(path))
    assert not ep.gaze_left_valid.any() and ep.gaze_right_valid.all()


def test_example_map_in_docs_loads() -> None:
    tmap = load_topic_map(REPO / "docs" / "topics-zed-ros2.toml")
    assert tmap.topic(Role.LEFT_IMAGE) == "/zed/zed_node/left/image_rect_color/compressed"
    assert tmap.options_for(Role.GRIPPER) == {"open_value": 0.0, "closed_value": 1.0}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[topics]\nleft_eye = "/x"\n',
            r"m\.toml: unknown role 'left_eye' in \[topics\]; roles are: left_image, right_image",
        ),
        ("[topics\nleft_image = 1", r"m\.toml: not valid TOML \(.*line 1.*\); see docs/topics-zed"),
        (
            "[topics]\nleft_image = 3\n",
            r"m\.toml: \[topics\] left_image must be a topic name string",
        ),
        ("[camera]\nx = 1\n", r"m\.toml: unknown table or key 'camera'"),
        ("x = 1\n", r"m\.toml: unknown table or key 'x'"),
        ("[options.gripper]\nopen_value = 0\n", r"m\.toml: no \[topics\] table"),
        (
            '[topics]\ngripper = "/g"\n[options.gripper]\nscale = 2\n',
            r"m\.toml: unknown option 'scale' in \[options\.gripper\]; options for gripper: open_value",
        ),
    ],
)
def test_topic_map_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(UsageError, match=message):
        load_topic_map(path)


def test_missing_topic_map_file(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"nope\.toml: cannot read the topic map"):
        load_topic_map(tmp_path / "nope.toml")


def test_msgdefs_cover_the_ros2_schemas() -> None:
    assert set(MSGDEFS) >= {
        "sensor_msgs/msg/CompressedImage",
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/JointState",
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PointStamped",
        "sensor_msgs/msg/CameraInfo",
        "std_msgs/msg/Float64",
    }
    assert T0_NS > 0
