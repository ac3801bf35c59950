"""Logs -> LeRobotDataset v3.0 -> logs: the layout LeRobot reads, and what survives the trip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot_synth import write_logs

from dualres.data.io.episode import load_episode
from dualres.export import cli_export
from dualres.lerobot import layout as L
from dualres.lerobot.export import run_lerobot_export
from dualres.lerobot.importer import run_lerobot_import
from dualres.lerobot.video import decode_frames

STEPS = 10


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    root = tmp_path_factory.mktemp("rt")
    logs = write_logs(root / "logs", 2, steps=STEPS)
    summary = run_lerobot_export(logs, root / "ds", progress=False)
    assert summary.episodes == 2 and summary.frames == 2 * STEPS
    return logs, root / "ds"


def test_the_layout_is_lerobots_v30(exported: tuple[list[Path], Path]) -> None:
    _, ds = exported
    info = json.loads((ds / L.INFO_PATH).read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 2 and info["total_frames"] == 2 * STEPS
    feats = info["features"]
    assert feats[L.LEFT_IMAGE]["dtype"] == "video" and feats[L.LEFT_IMAGE]["shape"] == [180, 320, 3]
    assert feats[L.LEFT_IMAGE]["info"]["video.codec"] in ("h264", "av1")
    for name in (L.STATE, L.EE_POSE, L.ACTION, L.GAZE, L.GAZE_PX, L.IS_FAST, L.RECOVERY_STEPS_LEFT):
        assert name in feats
    assert feats[L.ACTION]["names"] == L.ACTION_NAMES
    data = pq.read_table(ds / "data/chunk-000/file-000.parquet")
    assert data.num_rows == 2 * STEPS
    assert data[L.INDEX].to_pylist() == list(range(2 * STEPS))
    assert data[L.TIMESTAMP].to_pylist()[:3] == pytest.approx([0.0, 0.1, 0.2])
    assert set(data.column_names) == {k for k, f in feats.items() if f["dtype"] != "video"}
    episodes = pq.read_table(ds / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["dataset_from_index"] for e in episodes] == [0, STEPS]
    key = f"videos/{L.LEFT_IMAGE}"
    assert episodes[1][f"{key}/from_timestamp"] == pytest.approx(STEPS / 10)
    stats = json.loads((ds / L.STATS_PATH).read_text())
    assert np.array(stats[L.LEFT_IMAGE]["mean"]).shape == (3, 1, 1)
    assert stats[L.ACTION]["count"] == [2 * STEPS] and len(stats[L.ACTION]["q99"]) == 7
    tasks = pq.read_table(ds / L.TASKS_PATH).to_pandas()
    assert tasks.index.name == "task" and list(tasks["task_index"]) == [0]
    # every frame of every episode is in the video, at i / fps
    times = [t for t, _ in decode_frames(ds / f"videos/{L.LEFT_IMAGE}/chunk-000/file-000.mp4")]
    assert times == pytest.approx([i / 10 for i in range(2 * STEPS)])


def test_the_metadata_says_where_it_came_from(exported: tuple[list[Path], Path]) -> None:
    logs, ds = exported
    meta = json.loads((ds / L.DUALRES_META_PATH).read_text())
    assert "source of truth" in meta["derived"]
    assert meta["labels"]["threshold_m_per_step"] == pytest.approx(0.005)
    assert meta["labels"]["gmm"]["means"] == [0.002, 0.01]
    assert [len(e["log_sha256"]) for e in meta["episodes"]] == [64, 64]
    assert meta["episodes"][0]["log"] == str(logs[0])


def test_the_round_trip_keeps_small_topics_and_bounds_the_pixel_error(
    exported: tuple[list[Path], Path], tmp_path: Path
) -> None:
    logs, ds = exported
    summary = run_lerobot_import(ds, tmp_path / "back", progress=False)
    assert [p.name for p in summary.logs] == [p.name for p in logs]
    errors = []
    for log in logs:
        a, b = load_episode(log), load_episode(tmp_path / "back" / log.name)
        np.testing.assert_array_equal(a.t_ns, b.t_ns)
        for name in ("ee_position", "ee_orientation", "gripper_command", "gripper_opening"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-6)
        np.testing.assert_array_equal(a.gaze_left_valid, b.gaze_left_valid)
        ok = a.gaze_left_valid
        np.testing.assert_allclose(a.gaze_left[ok], b.gaze_left[ok], atol=1e-3)
        assert b.left_calibration == a.left_calibration
        assert b.metadata.seed == a.metadata.seed and b.metadata.tags["source"] == "lerobot"
        with a.frames() as fa, b.frames() as fb:
            for (_, la, ra), (_, lb, rb) in zip(fa, fb, strict=True):
                errors += [np.abs(la.astype(int) - lb).mean(), np.abs(ra.astype(int) - rb).mean()]
    assert float(np.mean(errors)) < 3.0  # H.264 crf 18 + JPEG q95 on smooth gradients


def test_the_cli_exports_then_is_up_to_date_then_refuses_another(
    exported: tuple[list[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs, _ = exported
    out = tmp_path / "ds"
    argv = [*map(str, logs), "--format", "lerobot", "-o", str(out), "-q"]
    assert cli_export.main(argv) == 0
    assert "LeRobotDataset v3.0, 2 episodes" in capsys.readouterr().out
    assert cli_export.main(argv) == 0
    assert "up to date" in capsys.readouterr().out
    assert cli_export.main([str(logs[0]), "--format", "lerobot", "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a different LeRobot export" in err[0]
