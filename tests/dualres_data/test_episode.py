"""Episode alignment: the step grid, dropped frames, unpaired stereo, tolerances, frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from logfactory import HEIGHT, JOINTS, STEP_NS, T0_NS, WIDTH, frame, write_log

from dualres.data.contract import EpisodeMetadata
from dualres.data.errors import ContractError
from dualres.data.io.episode import load_episode, nearest_index, pair_stereo
from dualres.data.io.writer import LogWriter


def test_nearest_index_tolerance_is_inclusive_and_ties_go_earlier() -> None:
    samples = np.array([0, 10, 20], np.int64)
    idx = nearest_index(samples, np.array([-3, 5, 14, 16, 26, 27]), tolerance_ns=6)
    assert idx.tolist() == [0, 0, 1, 2, 2, -1]
    assert nearest_index(np.zeros(0, np.int64), np.array([1]), 5).tolist() == [-1]


def test_pair_stereo_is_one_to_one() -> None:
    left = np.array([0, 100, 200], np.int64)
    right = np.array([2, 98, 350], np.int64)
    li, ri = pair_stereo(left, right, tolerance_ns=25)
    assert li.tolist() == [0, 1] and ri.tolist() == [0, 1]


def test_aligned_arrays(tmp_path: Path) -> None:
    ep = load_episode(write_log(tmp_path / "ep.mcap", steps=8))
    assert len(ep) == 8
    np.testing.assert_array_equal(ep.t_ns, T0_NS + STEP_NS * np.arange(8))
    np.testing.assert_array_equal(ep.right_image_ns - ep.left_image_ns, 1_000_000)
    np.testing.assert_allclose(ep.ee_position[:, 0], 0.1 * np.arange(8))
    np.testing.assert_array_equal(ep.ee_orientation[:, 3], 1.0)
    assert ep.joint_names == JOINTS and ep.joints.shape == (8, 6)
    assert ep.gripper_command.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    np.testing.assert_allclose(ep.gripper_opening, 0.04)
    np.testing.assert_allclose(ep.gaze_left[:, 0], WIDTH / 2 + np.arange(8))
    np.testing.assert_allclose(ep.gaze_right[:, 0], WIDTH / 2 + np.arange(8) - 5)
    assert ep.gaze_left_valid.all() and ep.gaze_right_valid.all()
    assert [e.kind for e in ep.events] == ["episode_start", "success"]
    assert ep.image_size == (WIDTH, HEIGHT)
    assert ep.right_calibration is not None and ep.right_calibration.baseline_m == 0.063
    assert ep.report.gaps == [] and ep.report.steps_without == {}
    assert ep.step_of(T0_NS + 2 * STEP_NS + 5) == 2 and ep.step_of(0) == 0


def test_dropped_frames_are_reported(tmp_path: Path) -> None:
    ep = load_episode(write_log(tmp_path / "ep.mcap", steps=10, skip_steps=(4, 5)))
    assert len(ep) == 8
    assert ep.report.gaps == [(3, 3 * STEP_NS, 2)]
    assert ep.report.dropped_frames == 2


def test_unpaired_stereo_frames_are_reported(tmp_path: Path) -> None:
    ep = load_episode(write_log(tmp_path / "ep.mcap", steps=10, drop_left=(2,), drop_right=(6,)))
    assert len(ep) == 8
    assert ep.report.unpaired_right_ns == [T0_NS + 2 * STEP_NS + 1_000_000]
    assert ep.report.unpaired_left_ns == [T0_NS + 6 * STEP_NS]
    assert (ep.report.left_frames, ep.report.right_frames) == (9, 9)


def test_pair_tolerance(tmp_path: Path) -> None:
    path = write_log(tmp_path / "ep.mcap", steps=4, right_offset_ns=30_000_000)  # 30 ms late
    default = load_episode(path)  # default pair tolerance: a quarter step, 25 ms
    assert len(default) == 0 and len(default.report.unpaired_left_ns) == 4
    assert len(load_episode(path, pair_tolerance_ns=30_000_000)) == 4  # inclusive bound


def test_sample_tolerance_and_steps_without(tmp_path: Path) -> None:
    path = write_log(tmp_path / "ep.mcap", steps=6, blink_steps=(1,))
    ep = load_episode(path)
    assert ep.gaze_left_valid.tolist() == [True, False, True, True, True, True]
    tight = load_episode(path, tolerance_ns=0)  # pose at exactly the step time: still found
    assert "ee_pose" not in tight.report.steps_without
    assert "gaze_left" not in tight.report.steps_without


def test_stream_missing_near_a_step_is_counted(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    with LogWriter(path, EpisodeMetadata()) as log:
        for i in range(5):
            t = T0_NS + i * STEP_NS
            log.write_frame("left", t, frame(i))
            log.write_frame("right", t, frame(i, "right"))
            log.write_gripper(t, 0.0)
        log.write_ee_pose(T0_NS, (0, 0, 0), (0, 0, 0, 1))  # only at the first step
    ep = load_episode(path)
    assert ep.report.steps_without["ee_pose"] == 4
    assert np.isnan(ep.ee_position[1:]).all()
    assert ep.report.missing_streams == ["joint_states", "gaze"]
    assert not ep.gaze_left_valid.any()


def test_missing_pose_is_an_error(tmp_path: Path) -> None:
    path = write_log(tmp_path / "ep.mcap", pose=False)
    with pytest.raises(ContractError, match=r"ep\.mcap: missing required topic '/robot/ee_pose'"):
        load_episode(path)
    assert load_episode(path, require_pose=False).report.missing_streams == ["ee_pose"]


def test_frames_random_access_and_streaming(tmp_path: Path) -> None:
    ep = load_episode(write_log(tmp_path / "ep.mcap", steps=6, drop_right=(2,)))
    with ep.frames() as frames:
        left, right = frames[3]
        assert left.shape == (HEIGHT, WIDTH, 3)
        # step 2's right frame was dropped, so episode step 3 is recorded step 4 (red = 40)
        assert abs(int(left[0, 0, 0]) - 40) < 4 and abs(int(right[0, 0, 1]) - 200) < 4
        steps = [step for step, _, _ in frames]
        encoded = [(step, a.format) for step, a, _ in frames.iter_encoded()]
    assert steps == list(range(len(ep))) and len(ep) == 5
    assert encoded == [(s, "jpeg") for s in steps]
