"""Datasets dualres did not write (made with pyarrow, v3.0 and v2.1, AV-ALOHA layout) import
through the shipped feature map; without gaze, the gaze is marked absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lerobot_synth import H, W, write_aloha_dataset

from dualres.annotate import cli_annotate
from dualres.data.io.episode import load_episode
from dualres.data.validate.logs import validate_path
from dualres.export import cli_export
from dualres.lerobot import cli_import
from dualres.lerobot.feature_map import load_feature_map
from dualres.lerobot.importer import run_lerobot_import

REPO = Path(__file__).resolve().parents[2]
ALOHA_MAP = REPO / "docs/lerobot-av-aloha.toml"


@pytest.mark.parametrize("version", ["v3.0", "v2.1"])
def test_an_aloha_dataset_imports_through_the_shipped_map(version: str, tmp_path: Path) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", version=version, lengths=(8, 6))
    out = tmp_path / "logs"
    assert cli_import.main(["lerobot", str(ds), "-o", str(out), "--map", str(ALOHA_MAP), "-q"]) == 0
    logs = sorted(out.glob("*.mcap"))
    assert [p.name for p in logs] == ["episode_000000.mcap", "episode_000001.mcap"]
    ep = load_episode(logs[1])
    assert len(ep) == 6 and ep.step_rate_hz == 10.0
    assert ep.metadata.task == "thread the needle" and ep.metadata.tags["gaze"] == "present"
    assert ep.metadata.tags["calibration"] == "nominal" and ep.image_size == (W, H)
    # the pose is the 4x4 matrix's translation; the gripper goes open (1.0) -> closed
    np.testing.assert_allclose(ep.ee_position[:, 2], 0.2, atol=1e-6)
    np.testing.assert_allclose(ep.ee_orientation, np.tile([0, 0, 0, 1.0], (6, 1)), atol=1e-6)
    np.testing.assert_array_equal(ep.gripper_command, [0, 0, 0, 1, 1, 1])
    assert ep.joint_names[0] == "waist" and ep.joints.shape == (6, 6)
    # left_eye in [-1, 1] -> px: u = 2x/W - 1
    np.testing.assert_allclose(ep.gaze_left[0], [(-0.5 + 1) / 2 * W, (-0.2 + 1) / 2 * H], atol=1e-3)
    assert ep.gaze_left_valid.all()
    report = validate_path(logs[0])
    assert report.status != "fail", report.problems


NO_GAZE_MAP = """
[features]
left_image = "observation.images.zed_cam_left"
right_image = "observation.images.zed_cam_right"
ee_pose = "right_arm_pose"
gripper = "observation.state"
[options.ee_pose]
layout = "matrix4x4"
[options.gripper]
index = 13
open_value = 1.0
closed_value = 0.0
"""


def test_a_dataset_without_gaze_imports_with_gaze_absent_and_export_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(6,), gaze=False)
    no_gaze = tmp_path / "nogaze.toml"
    no_gaze.write_text(NO_GAZE_MAP)
    out = tmp_path / "logs"
    summary = run_lerobot_import(ds, out, load_feature_map(no_gaze), progress=False)
    assert not summary.gaze
    log = summary.logs[0]
    ep = load_episode(log)
    assert ep.metadata.tags["gaze"] == "absent" and not ep.gaze_left_valid.any()
    assert "gaze" in " ".join(validate_path(log).problems)
    assert cli_annotate.main([str(log), "--threshold", "0.005", "-q"]) == 0  # needs no gaze
    capsys.readouterr()
    argv = [str(log), "-o", str(tmp_path / "shards"), "-q", "--fovea-margin", "0"]  # 160x120
    assert cli_export.main(argv) == 1
    assert "no valid gaze" in capsys.readouterr().err
    assert not (tmp_path / "shards").exists()
