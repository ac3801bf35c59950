"""The writer: images in chunks of their own, small topics flushed to the file as they go."""

from __future__ import annotations

from pathlib import Path

from logfactory import STEP_NS, T0_NS, calibrations, frame

from dualres.data.contract import IMAGE_TOPICS, EpisodeMetadata
from dualres.data.io.reader import LogReader
from dualres.data.io.writer import LogWriter


def _write_steps(log: LogWriter, start: int, stop: int) -> None:
    for i in range(start, stop):
        t = T0_NS + i * STEP_NS
        log.write_frame("left", t, frame(i))
        log.write_frame("right", t + 1000, frame(i, "right"))
        log.write_ee_pose(t, (0.01 * i, 0, 0), (0, 0, 0, 1))
        log.write_gripper(t, 0.0)
        log.write_gaze(t, (10, 10), True, (10, 10), True)


def test_image_and_small_topics_never_share_a_chunk(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    with LogWriter(path, EpisodeMetadata(), *calibrations(), small_flush_ns=500_000_000) as log:
        _write_steps(log, 0, 40)
    with LogReader(path) as reader:
        summary = reader._reader.get_summary()
        assert summary is not None
        image_ids = {reader.summary.topics[str(t)].channel_id for t in IMAGE_TOPICS}
        kinds = [bool(set(c.message_index_offsets) & image_ids) for c in summary.chunk_indexes]
        for chunk in summary.chunk_indexes:
            ids = set(chunk.message_index_offsets)
            assert ids <= image_ids or not ids & image_ids, ids
        assert kinds.count(False) >= 8  # calibration at open, then every 0.5 s of log time
        assert kinds.count(True) >= 2
        assert len(reader.poses()) == 40 and reader.image_times("left").size == 40


def test_flushed_small_topics_are_in_the_file_before_close(tmp_path: Path) -> None:
    """A crash after a flush keeps what was flushed (the partial file holds whole chunks)."""
    path = tmp_path / "ep.mcap"
    log = LogWriter(path, EpisodeMetadata(), *calibrations(), small_flush_ns=1_000_000_000)
    try:
        _write_steps(log, 0, 25)  # 2.4 s of log time: two flushes
        partial = log.partial_path
        with LogReader(partial, read_damaged=True) as reader:  # no summary yet: read linearly
            assert reader.summary.truncated
            poses = reader.poses()
            assert len(poses) >= 20
            assert reader.calibration("left") == calibrations()[0]
    finally:
        log.abort()
    assert not path.exists()
