"""A one-camera log (the left camera alone, no right camera topic) through the real tools:
validate passes it and says in one line what it cannot do, annotate labels it, viz shows its
left camera, export writes it as mono and refuses a stereo variant (and --format lerobot) in one
line that names the log and the fix. Logs are written with dualres's own MCAP writer."""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from dualres.annotate import cli_annotate
from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.io.episode import load_episode
from dualres.data.io.topic_map import load_topic_map
from dualres.data.io.writer import LogWriter, encode_jpeg
from dualres.data.labels.sidecar import read_sidecar
from dualres.data.shards.manifest import load_manifest
from dualres.export import cli_export
from dualres.validate import cli_validate
from dualres.viz import cli as cli_viz

sys.path.insert(0, str(Path(__file__).resolve().parent / "dualres_data"))
from logfactory import write_ros2_bag, zed_toml  # noqa: E402 (the ROS 2 bag writer of those tests)

W, H = 320, 240  # room for the 142x120 fovea with export's default 48 px of context
STEPS = 24
STEP_NS = 100_000_000  # 10 Hz
# fast (4 mm per step) and slow (0.5 mm) runs, so that the speed GMM has two modes
DISPLACEMENT_M = ([0.004] * 4 + [0.0005] * 4) * 3


def write_one_camera_log(path: Path) -> Path:
    """A log with the left camera only: frames, its calibration, gaze (the right eye invalid),
    pose, gripper, joints and events; no ``/camera/right/*`` topic."""
    left = CameraCalibration(W, H, 250.0, 250.0, W / 2, H / 2, 0.0, "camera_left")
    positions = np.cumsum([[0.0, 0.0, 0.3]] + [[d, 0.0, 0.0] for d in DISPLACEMENT_M], 0)
    yy, xx = np.mgrid[0:H, 0:W]
    log = LogWriter(path, EpisodeMetadata(operator="test", seed=3), left, None)
    with log:
        for step in range(STEPS):
            t = step * STEP_NS
            rgb = np.stack([xx * 255 // W, yy * 255 // H, np.full_like(xx, 9 * step)], -1)
            log.write_frame("left", t, encode_jpeg(rgb.astype(np.uint8), 80))
            log.write_gaze(t, (100.0 + 4 * step, 120.0), True, (0.0, 0.0), False)
            log.write_ee_pose(t, positions[step], (0.0, 0.0, 0.0, 1.0))
            log.write_gripper(t, 1.0 if step >= STEPS // 2 else 0.0, 0.04)
            log.write_joints(t, ("waist", "shoulder", "elbow"), [0.01 * step, 0.2, -0.1])
        log.write_event(0, "episode_start")
        log.write_event((STEPS - 1) * STEP_NS, "episode_end")
    return path


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_one_camera_log(tmp_path_factory.mktemp("onecam") / "one_camera.mcap")


@pytest.fixture(scope="module")
def sidecars(log: Path) -> Path:
    out = log.parent / "annotations"
    assert cli_annotate.main([str(log), "-o", str(out), "-q"]) == 0
    return out


def _err_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line for line in err.splitlines() if line.strip()]


def test_the_log_is_a_one_camera_episode(log: Path) -> None:
    ep = load_episode(log)
    assert ep.cameras == ("left",) and ep.right_image_ns is None and len(ep) == STEPS
    assert ep.report.right_frames == 0 and not ep.report.unpaired_left_ns
    assert not ep.gaze_right_valid.any() and ep.gaze_left_valid.all()
    with ep.frames() as frames:
        (left,) = frames[3]
        assert left.shape == (H, W, 3)
        assert [step for step, _ in frames.iter_cameras()] == list(range(STEPS))


def test_validate_passes_it_and_says_in_one_line_what_it_cannot_do(
    log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_validate.main([str(log)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{log}  OK  (contract 1.0, {STEPS} steps, 2.3 s, 7 topics)"
    notes = [line for line in out if line.startswith("  note: ")]
    assert notes == [
        f"  note: {log}: one camera (no '/camera/right/image'): export it with dualres-export "
        "--variant mono (the left image alone, the paper's Table I(g)); the stereo variants "
        "(dual, periphery, full, half) and --format lerobot need both cameras"
    ]
    assert out[-1] == "1 log(s): 1 passed, 0 with problems, 0 unreadable"

    assert cli_validate.main([str(log), "--tables", "--strict"]) == 0  # no warning either
    table = capsys.readouterr().out
    assert "  required topics       ok    5/5 present" in table
    assert f"  frames                ok    one camera: {STEPS} left frames, 0 dropped" in table
    assert "  gaze                  ok    left 100% valid, 100% in frame\n" in table

    assert cli_validate.main([str(log), "--json"]) == 0
    (report,) = json.loads(capsys.readouterr().out)["logs"]
    assert report["status"] == "ok" and len(report["notes"]) == 1
    assert "--variant mono" in report["notes"][0]


def test_a_topic_map_naming_a_right_camera_the_log_lacks_is_a_missing_topic(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    topics = tmp_path / "topics.toml"
    topics.write_text(
        '[topics]\nleft_image = "/camera/left/image"\nright_image = "/camera/right/image"\n'
        'left_calibration = "/camera/left/calibration"\ngaze = "/gaze"\n'
        'ee_pose = "/robot/ee_pose"\ngripper = "/robot/gripper"\n'
    )
    assert cli_validate.main([str(log), "--topics", str(topics)]) == 1
    out = capsys.readouterr().out
    assert "missing required topic for right_image (topic '/camera/right/image')" in out
    assert "note:" not in out
    assert cli_annotate.main([str(log), "--topics", str(topics), "-o", str(tmp_path / "a")]) == 1
    (line,) = _err_lines(capsys)
    assert line == (
        f"dualres-annotate: error: {log}: missing required topic '/camera/right/image' (right "
        "camera frames); record it, or pass --topics FILE to map your topic names"
    )


def test_a_topic_map_that_names_no_right_camera_reads_a_bag_as_one_camera(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=6)
    topics = zed_toml(tmp_path / "left.toml", right_image="", right_calibration="", gaze_right="")
    assert cli_validate.main([str(bag), "--topics", str(topics)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1] == (
        f"  note: {bag}: one camera (the topic map names no right_image): export it with "
        "dualres-export --variant mono (the left image alone, the paper's Table I(g)); the "
        "stereo variants (dual, periphery, full, half) and --format lerobot need both cameras"
    )
    assert len(load_episode(bag, load_topic_map(topics))) == 6


def test_a_log_without_either_camera_misses_both(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "no_camera.mcap"
    log = LogWriter(path, EpisodeMetadata(operator="test"), None, None)
    with log:
        for step in range(3):
            log.write_ee_pose(step * STEP_NS, (0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
            log.write_gripper(step * STEP_NS, 0.0)
    assert cli_validate.main([str(path)]) == 1
    out = capsys.readouterr().out
    for camera in ("left", "right"):
        assert f"missing required topic for {camera}_image" in out
    assert "stereo pairing" in out and "note:" not in out


def test_annotate_labels_every_step(log: Path, sidecars: Path) -> None:
    annotation = read_sidecar(sidecars / "one_camera.annot.mcap")
    assert annotation.is_fast.size == STEPS
    assert 0 < int(annotation.is_fast.sum()) < STEPS  # both fast and slow steps
    assert (sidecars / "summary.json").is_file()


def test_export_mono_writes_the_left_camera(
    log: Path, sidecars: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "shards"
    argv = [str(log), "--annotations", str(sidecars), "-o", str(out), "-q"]
    assert cli_export.main([*argv, "--variant", "mono"]) == 0
    manifest = load_manifest(out)
    assert manifest.variant == "mono"
    assert manifest.rows is not None and manifest.rows.total == STEPS - 1  # the last: no action
    columns = json.loads((out / "manifest.json").read_text())["columns"]
    assert columns["fovea_context"]["shape"] == [3, 216, 238]  # the fovea + 48 px per side
    assert columns["periphery"]["shape"] == [3, 72, 128]
    capsys.readouterr()
    assert cli_validate.main([str(out)]) == 0


@pytest.mark.parametrize("variant", ["dual", "periphery", "full", "half"])
def test_a_stereo_variant_refuses_it_in_one_line(
    variant: str,
    log: Path,
    sidecars: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "shards"
    argv = [str(log), "--annotations", str(sidecars), "-o", str(out), "-q"]
    assert cli_export.main([*argv, "--variant", variant]) == 1
    assert _err_lines(capsys) == [
        f"dualres-export: error: {log}: a one-camera log (no right camera), and --variant "
        f"{variant} needs both cameras; export it with --variant mono (the left image alone)"
    ]
    assert not out.exists() and not (tmp_path / "shards.partial").exists()


def test_the_lerobot_format_refuses_it_in_one_line(
    log: Path, sidecars: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "dataset"
    argv = [str(log), "--annotations", str(sidecars), "-o", str(out), "-q"]
    assert cli_export.main([*argv, "--format", "lerobot"]) == 1
    (line,) = _err_lines(capsys)
    assert line.endswith(
        f"{log}: a one-camera log (no right camera), and --format lerobot exports both "
        "cameras; export it as shards with --variant mono (the left image alone)"
    )
    assert not out.exists()


def test_viz_shows_the_left_camera_into_an_rrd(
    log: Path, sidecars: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "one_camera.rrd"
    argv = [str(log), "--annotations", str(sidecars), "--save", str(rrd), "-q"]
    assert cli_viz.main([*argv, "--network-stride", "1"]) == 0
    assert _err_lines(capsys) == []
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows: Counter[str] = Counter()
    for chunk in reader.stream(store=store):
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    for path in ("/camera/left/image", "/camera/left/gaze", "/camera/left/fovea"):
        assert rows[path] == STEPS, path
    assert rows["/network/fovea/left"] == rows["/network/periphery/left"] == STEPS
    assert not [path for path in rows if "right" in path]
    (blueprint,) = reader.blueprints()
    origins: set[str] = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origins.update(v[0] for v in batch.column("ViewBlueprint:space_origin").to_pylist())
    assert "/camera/left" in origins and not [o for o in origins if "right" in o]
