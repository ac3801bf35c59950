"""A joint-space dataset in the ALOHA shape (one camera, 14 joint values as state and action, no
Cartesian pose) imports through the shipped docs/lerobot-aloha.toml: the pose is the forward
kinematics of a robot model (tests/lerobot/fixtures/two_arms.xml standing in for Menagerie's
ALOHA, with its joint and site names), checked here against MuJoCo run independently; every
joint of both arms and the dataset's action are kept. What the importer is told is checked: a
mapped pose that is no rotation, a frame of the wrong length, a video span that disagrees with
the episode, a model, site or joint that does not exist are one line each."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lerobot_synth import MOTORS, aloha_joints, write_joint_space_dataset
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from dualres.annotate import cli_annotate
from dualres.data.io.reader import LogReader
from dualres.lerobot import cli_import

REPO = Path(__file__).resolve().parents[2]
ALOHA_MAP = REPO / "docs/lerobot-aloha.toml"
MODEL = Path(__file__).resolve().parent / "fixtures/two_arms.xml"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
RIGHT_ARM = [f"right/{m.removeprefix('right_')}" for m in MOTORS[7:13]]  # right/waist, ...


@pytest.fixture(scope="module")
def aloha(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_joint_space_dataset(tmp_path_factory.mktemp("aloha") / "ds", lengths=(6, 5))


def _map(tmp_path: Path, replace: dict[str, str] | None = None) -> Path:
    """The shipped map, beside the fixture model at the path the map names (aloha/aloha.xml)."""
    (tmp_path / "aloha").mkdir(exist_ok=True)
    shutil.copy(MODEL, tmp_path / "aloha/aloha.xml")
    text = ALOHA_MAP.read_text(encoding="utf-8")
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def _run(
    ds: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], fmap: Path
) -> tuple[int, list[str]]:
    out = tmp_path / "out"
    code = cli_import.main(["lerobot", str(ds), "-o", str(out), "-q", "--map", str(fmap)])
    err = capsys.readouterr().err.strip().splitlines()
    if code != 0:
        assert not out.exists() and not (tmp_path / "out.partial").exists()
    return code, err


def _expected_pose(q_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The right gripper site's position and rotation matrix, by MuJoCo's mj_forward."""
    model = mujoco.MjModel.from_xml_path(str(MODEL))
    data = mujoco.MjData(model)
    for name, value in zip(RIGHT_ARM, q_right, strict=True):
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    site = model.site("right/gripper").id
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def test_the_pose_is_the_forward_kinematics_of_the_right_arm(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _run(aloha, tmp_path, capsys, _map(tmp_path))
    assert code == 0, err
    q = aloha_joints(5, 1).astype(np.float64)
    with LogReader(tmp_path / "out/episode_000001.mcap") as log:
        poses = log.poses()
        metadata = log.metadata
    assert metadata is not None
    tags = metadata.tags
    assert len(poses) == 5
    for step in (0, 2, 4):
        position, matrix = _expected_pose(q[step, 7:13])
        pose = poses[step]
        np.testing.assert_allclose(pose.position_m, position, atol=1e-9)
        quat = np.asarray(pose.orientation_xyzw)
        assert abs(np.linalg.norm(quat) - 1.0) < 1e-9
        np.testing.assert_allclose(Rotation.from_quat(quat).as_matrix(), matrix, atol=1e-9)
    assert len({tuple(p.position_m) for p in poses}) == 5  # the arm moves
    assert tags["ee_pose"].startswith("forward kinematics: site 'right/gripper' of ")
    assert tags["cameras"] == "left only"


def test_both_arms_joints_and_the_dataset_action_are_kept(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _run(aloha, tmp_path, capsys, _map(tmp_path))
    assert code == 0, err
    log = tmp_path / "out/episode_000000.mcap"
    q = aloha_joints(6, 0).astype(np.float64)
    with LogReader(log) as reader:
        joints = reader.joints()
        gripper = [g.command for g in reader.gripper()]
    assert [list(j.names) for j in joints] == [MOTORS] * 6
    np.testing.assert_allclose([j.positions_rad for j in joints], q, atol=0)
    np.testing.assert_array_equal(gripper, [0, 0, 1, 1, 1, 1])  # index 13: open (1) -> closed
    table = pq.read_table(aloha / DATA).slice(0, 6)
    action = np.asarray(table["action"].to_pylist(), np.float64)
    with log.open("rb") as f:  # the action channel read with the mcap package itself
        got = [
            (schema.name, channel.message_encoding, json.loads(message.data))
            for schema, channel, message in make_reader(f).iter_messages(topics=["/lerobot/action"])
        ]
    assert {(s, e) for s, e, _ in got} == {("dualres.LeRobotAction", "json")}
    assert [m["feature"] for _, _, m in got] == ["action"] * 6
    assert [m["name"] for _, _, m in got] == [MOTORS] * 6
    np.testing.assert_allclose([m["value"] for _, _, m in got], action, atol=0)
    assert not np.allclose(action, q)  # the dataset's action, not a copy of the state


def test_a_one_camera_log_is_imported_and_says_in_one_line_what_it_cannot_do(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _run(aloha, tmp_path, capsys, _map(tmp_path))
    assert code == 0 and len(err) == 1, err
    assert err[0].startswith(f"dualres-import: note: {aloha}: one camera (observation.images.cam")
    assert "dualres-validate, dualres-annotate and dualres-viz read these logs" in err[0]
    assert "dualres-export needs --variant mono" in err[0]
    log = tmp_path / "out/episode_000000.mcap"
    with LogReader(log) as reader:
        assert reader.image_times("left").size == 6 and reader.image_topic("right") is None
        assert reader.calibration("right") is None
    assert cli_annotate.main([str(log), "--threshold", "0.005", "-q"]) == 0  # as the note says


def test_joint_values_mapped_as_a_pose_are_one_line(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fmap = _map(tmp_path)
    text = fmap.read_text().split("\n[kinematics]\n")[0] + "\n"
    fmap.write_text(
        text.replace("[features]", '[features]\nee_pose = "observation.state"')
        + "[options.ee_pose]\nindices = [0, 1, 2, 3, 4, 5, 6]\n"
    )
    code, err = _run(aloha, tmp_path, capsys, fmap)
    assert code == 1 and len(err) == 1, err
    assert f"{aloha / DATA}: episode 0: ee_pose feature 'observation.state'" in err[0]
    assert "(layout xyz_qxyzw) is not a pose at 6 of 6 frames (the first at frame 0" in err[0]
    assert "quaternion norm off by" in err[0] and "name a robot model in [kinematics]" in err[0]


def test_a_frame_of_the_wrong_length_is_one_line(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = Path(shutil.copytree(aloha, tmp_path / "ds"))
    table = pq.read_table(ds / DATA)
    state = table["observation.state"].to_pylist()
    state[8] = state[8][:13]  # episode 1, frame 2
    i = table.column_names.index("observation.state")
    column = pa.array(state, pa.list_(pa.float32()))
    pq.write_table(table.set_column(i, "observation.state", column), ds / DATA)
    code, err = _run(ds, tmp_path, capsys, _map(tmp_path))
    assert code == 1 and len(err) == 1, err
    assert (
        f"{ds / DATA}: episode 1: feature 'observation.state' has 13 value(s) at frame 2 "
        "(1 of 5 frames differ), meta/info.json declares shape [14]"
    ) in err[0]


def test_a_video_span_that_disagrees_with_the_episode_is_one_line(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = Path(shutil.copytree(aloha, tmp_path / "ds"))
    episodes = pq.read_table(ds / EPISODES)
    key = "videos/observation.images.cam_high/to_timestamp"
    i = episodes.column_names.index(key)
    ends = episodes[key].to_pylist()
    ends[1] += 0.1  # five more frames at 50 fps
    pq.write_table(episodes.set_column(i, key, pa.array(ends)), ds / EPISODES)
    code, err = _run(ds, tmp_path, capsys, _map(tmp_path))
    assert code == 1 and len(err) == 1, err
    assert "episode 1: videos/observation.images.cam_high spans 0.12 .. 0.32 s (10 frames" in err[0]
    assert "the episode has 5 frames" in err[0]


KINEMATICS_MISTAKES = [
    ({'site = "right/gripper"': 'site = "right/hand"'}, "site = 'right/hand' is not a site of"),
    ({'"right/elbow"': '"right/elbo"'}, "joints: 'right/elbo' is not a hinge or slide joint"),
    ({'model = "aloha/aloha.xml"': 'model = "none.xml"'}, "none.xml does not exist; the path"),
    ({"indices = [7, 8, 9, 10, 11, 12]": "indices = [7, 8]"}, "joints names 6 model joints"),
    ({"[features]": '[features]\nee_pose = "action"'}, "both [features] ee_pose and [kinematics]"),
    ({"indices = [7, 8, 9, 10, 11, 12]": "indices = [7, 8, 9, 10, 11, 14]"}, "index 14 is outside"),
]


@pytest.mark.parametrize(("replace", "says"), KINEMATICS_MISTAKES)
def test_a_kinematics_mistake_is_one_line(
    aloha: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    replace: dict[str, str],
    says: str,
) -> None:
    fmap = _map(tmp_path, replace)
    code, err = _run(aloha, tmp_path, capsys, fmap)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"dualres-import: error: {fmap}: ") and says in err[0]


def test_a_model_that_does_not_load_is_one_line(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fmap = _map(tmp_path)
    (tmp_path / "aloha/aloha.xml").write_text("<mujoco><worldbody><body></mujoco>")
    code, err = _run(aloha, tmp_path, capsys, fmap)
    assert code == 2 and len(err) == 1, err
    assert "aloha.xml does not load in MuJoCo (" in err[0] and "give an MJCF or URDF" in err[0]


def test_a_map_with_no_pose_says_how_to_give_one(
    aloha: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fmap = _map(tmp_path)
    fmap.write_text(fmap.read_text().split("\n[kinematics]\n")[0] + "\n")
    code, err = _run(aloha, tmp_path, capsys, fmap)
    assert code == 2 and len(err) == 1, err
    assert "[features] has no ee_pose and the map has no [kinematics]" in err[0]
