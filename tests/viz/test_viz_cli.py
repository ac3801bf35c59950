"""dualres-viz end to end: write .rrd files headless and read them back with Rerun's own reader."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from rerun.chunk import RrdReader, StoreEntry
from viz_fixtures import STEPS, annotate, write_log

from dualres.viz import blueprint as bp
from dualres.viz.cli import main


def _rows(reader: RrdReader, store: StoreEntry) -> Counter[str]:
    """Temporal rows per entity path (static rows are styling, not data)."""
    rows: Counter[str] = Counter()
    for chunk in reader.stream(store=store):
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    return rows


def _column(reader: RrdReader, store: StoreEntry, path: str, column: str) -> list[object]:
    """One component column of an entity, over all its temporal chunks, in step order."""
    values: list[tuple[int, object]] = []
    for chunk in reader.stream(store=store):
        if chunk.entity_path == path and not chunk.is_static:
            batch = chunk.to_record_batch()
            steps = batch.column("step").to_pylist()
            values += zip(steps, batch.column(column).to_pylist(), strict=True)
    return [v for _, v in sorted(values, key=lambda sv: sv[0])]


def _text(reader: RrdReader, store: StoreEntry, path: str) -> str:
    for chunk in reader.stream(store=store):
        if chunk.entity_path == path:
            return str(chunk.to_record_batch().column("TextDocument:text").to_pylist()[0][0])
    return ""


def _view_origins(reader: RrdReader) -> set[str]:
    """The space origins of the views of the blueprint stored in the .rrd."""
    (store,) = reader.blueprints()
    origins: set[str] = set()
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origins.update(v[0] for v in batch.column("ViewBlueprint:space_origin").to_pylist())
    return origins


def test_episode_with_sidecar_saves_every_stream(log_path: Path, tmp_path: Path) -> None:
    annotate(log_path)  # annotations/ep_001.annot.mcap beside the log
    rrd = tmp_path / "x.rrd"
    assert main([str(log_path), "--save", str(rrd), "--network-stride", "1"]) == 0

    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    assert store.application_id == bp.APPLICATION_ID
    assert {"/camera/left", "/camera/right", "/speed", "/network/fovea/left"} <= _view_origins(
        reader
    ), "the blueprint is stored in the .rrd"
    rows = _rows(reader, store)
    for eye in ("left", "right"):
        assert rows[f"/camera/{eye}/image"] == STEPS
        assert rows[f"/camera/{eye}/gaze"] == STEPS  # one row per step, empty at the blink
        assert rows[f"/camera/{eye}/fovea"] == STEPS
        assert rows[f"/network/fovea/{eye}"] == STEPS
        assert rows[f"/network/periphery/{eye}"] == STEPS
    assert rows[bp.SPEED] == STEPS
    assert rows[bp.THRESHOLD] == STEPS
    assert rows[bp.SPEED_FAST_SLOW] == STEPS
    assert rows[bp.SHIFTS] == 2  # fast -> slow at step 4, slow -> fast at step 9
    assert rows[bp.MOTION_LABEL] == 3  # fast, slow, fast (the last step keeps its label)
    assert rows[bp.WINDOWS] == 3  # failure at 7, recovery at 9, none from 11
    assert rows[bp.JOINTS] == STEPS
    assert rows[bp.EVENTS] == 4

    gaze = _column(reader, store, "/camera/left/gaze", "Points2D:positions")
    assert [len(g) for g in gaze] == [0 if step == 5 else 1 for step in range(STEPS)]  # type: ignore[arg-type]
    labels = _column(reader, store, "/camera/left/fovea", "Boxes2D:labels")
    # the blink at step 5 holds the last gaze (as export does), so the crop window is still drawn
    assert labels[0] == ["fast"] and labels[4] == ["slow"] and labels[5] == ["slow"]
    states = _column(reader, store, bp.MOTION_LABEL, "StateChange:state")
    assert states == [["fast"], ["slow"], ["fast"]]
    images = _column(reader, store, "/camera/left/image", "EncodedImage:media_type")
    assert images[0] == ["image/jpeg"]


def test_jpeg_bytes_pass_through(log_path: Path, tmp_path: Path) -> None:
    from dualres.data.io.reader import LogReader

    rrd = tmp_path / "x.rrd"
    assert main([str(log_path), "--save", str(rrd), "--network-stride", "0"]) == 0
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    blobs = _column(reader, store, "/camera/right/image", "EncodedImage:blob")
    with LogReader(log_path) as log:
        stored = [im.data for cam, im in log.iter_encoded_images(["right"]) if cam == "right"]
    assert [bytes(b[0]) for b in blobs] == stored  # type: ignore[index, call-overload]
    assert "/network/fovea/left" not in _rows(reader, store)


def test_several_logs_are_separate_recordings(tmp_path: Path) -> None:
    logs = [write_log(tmp_path / f"ep_{i}.mcap") for i in range(2)]
    rrd = tmp_path / "both.rrd"
    assert main([*map(str, logs), "--save", str(rrd), "--network-stride", "0"]) == 0
    reader = RrdReader(rrd)
    stores = reader.recordings()
    assert len({s.recording_id for s in stores}) == 2
    assert {s.application_id for s in stores} == {bp.APPLICATION_ID}
    for store in stores:
        assert _rows(reader, store)["/camera/left/image"] == STEPS
    assert not list(tmp_path.glob("*.partial"))
    # the recording id comes from the log: saving again gives the same ids
    again = tmp_path / "again.rrd"
    assert main([*map(str, logs), "--save", str(again), "--network-stride", "0"]) == 0
    assert {s.recording_id for s in RrdReader(again).recordings()} == {
        s.recording_id for s in stores
    }


def test_log_without_gaze_shows_frames_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write_log(tmp_path / "no_gaze.mcap", gaze=False)
    rrd = tmp_path / "x.rrd"
    assert main([str(log), "--save", str(rrd)]) == 0
    assert "gaze is missing" in capsys.readouterr().err
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows = _rows(reader, store)
    assert rows["/camera/left/image"] == STEPS
    assert "/camera/left/gaze" not in rows and "/camera/left/fovea" not in rows
    assert "gaze is missing" in _text(reader, store, bp.NOTES)


def test_sidecar_of_another_log_is_skipped(
    log_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    annotate(log_path, tmp_path / "annot", sha256="0" * 64)
    rrd = tmp_path / "x.rrd"
    argv = [str(log_path), "--annotations", str(tmp_path / "annot"), "--save", str(rrd)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "sidecar belongs to another log" in err and "skipping it" in err
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows = _rows(reader, store)
    assert bp.THRESHOLD not in rows and bp.MOTION_LABEL not in rows
    assert rows["/camera/left/fovea"] == STEPS  # boxes drawn, unlabelled


def test_rollout_channels(tmp_path: Path) -> None:
    log = write_log(tmp_path / "rollout.mcap", rollout=True)
    rrd = tmp_path / "x.rrd"
    assert main([str(log), "--save", str(rrd), "--network-stride", "0"]) == 0
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows = _rows(reader, store)
    assert _column(reader, store, bp.BRANCH, "StateChange:state") == [
        ["fast"],
        ["slow"],
        ["recovery"],
        ["slow"],
    ]
    assert rows["/camera/left/predicted_gaze"] == STEPS
    assert rows[f"{bp.ROLLOUT_SERIES}/recovery_count"] == STEPS
    assert rows[f"{bp.ROLLOUT_SERIES}/gaze_error_left_px"] == STEPS


def test_not_mcap_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log\n")
    rrd = tmp_path / "x.rrd"
    assert main([str(bad), "--save", str(rrd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("dualres-viz: error: ") and "not an MCAP file" in err[0]
    assert not rrd.exists()


def test_no_display_names_the_flags(
    log_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main([str(log_path)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "--save out.rrd" in err and "--serve" in err


def test_headless_alone_names_save(log_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(log_path), "--headless"]) == 2
    assert "--save out.rrd" in capsys.readouterr().err


def test_network_inputs_are_what_export_computes(log_path: Path, tmp_path: Path) -> None:
    import cv2
    import numpy as np

    from dualres.data.io.episode import load_episode
    from dualres.data.vision.image import foveate, periphery

    rrd = tmp_path / "x.rrd"
    assert main([str(log_path), "--save", str(rrd), "--network-stride", "4"]) == 0
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    assert _rows(reader, store)["/network/fovea/left"] == 3  # steps 0, 4, 8
    ep = load_episode(log_path)
    with ep.frames() as frames:
        left, _ = frames[4]
    for path, expected in (
        ("/network/fovea/left", foveate(left, ep.gaze_left[4])),
        ("/network/periphery/left", periphery(left)),
    ):
        blob = _column(reader, store, path, "EncodedImage:blob")[1]
        png = np.frombuffer(bytes(blob[0]), np.uint8)  # type: ignore[index, call-overload]
        decoded = cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(decoded, expected)


def test_rollout_without_recorded_gaze_follows_the_prediction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write_log(tmp_path / "rollout.mcap", rollout=True, gaze=False)
    rrd = tmp_path / "x.rrd"
    assert main([str(log), "--save", str(rrd), "--network-stride", "6"]) == 0
    assert "fovea boxes and crops follow the predicted gaze" in capsys.readouterr().err
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows = _rows(reader, store)
    assert "/camera/left/gaze" not in rows
    assert rows["/camera/left/predicted_gaze"] == STEPS
    assert rows["/camera/left/fovea"] == STEPS and rows["/network/fovea/left"] == 2


def test_frames_smaller_than_the_fovea_show_without_fovea_windows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """64x48 frames (smaller than the 142x120 fovea): the frames and gaze show, the fovea's
    crop window and crops do not, and a warning line says why; no traceback."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "dualres_data"))
    from logfactory import write_log as write_small_log

    log = write_small_log(tmp_path / "small.mcap")
    rrd = tmp_path / "small.rrd"
    assert main([str(log), "--save", str(rrd)]) == 0
    err = capsys.readouterr().err
    assert "fovea does not fit in a 64x48 frame" in err and "Traceback" not in err
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    rows = _rows(reader, store)
    assert rows["/camera/left/image"] == 10
    assert not any("fovea" in path for path in rows), sorted(rows)
