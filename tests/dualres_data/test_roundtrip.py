"""Property test: every contract topic written with LogWriter reads back unchanged."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualres.data.contract import CONTRACT_VERSION, CameraCalibration, EpisodeMetadata, Topic
from dualres.data.io.reader import LogReader
from dualres.data.io.topic_map import Role
from dualres.data.io.writer import LogWriter

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=64)
pixels = st.floats(-100, 2000, allow_nan=False, allow_infinity=False)
text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)


@st.composite
def episodes(draw: st.DrawFn) -> dict:
    n = draw(st.integers(1, 5))
    times = sorted(draw(st.sets(st.integers(0, 10**12), min_size=n, max_size=n)))
    joint_count = draw(st.integers(0, 7))
    calib = CameraCalibration(
        draw(st.integers(1, 4096)),
        draw(st.integers(1, 4096)),
        draw(st.floats(1, 5000)),
        draw(st.floats(1, 5000)),
        draw(pixels),
        draw(pixels),
        draw(st.floats(0, 1)),
        draw(text),
    )
    return {
        "times": times,
        "meta": EpisodeMetadata(
            task=draw(text),
            operator=draw(text),
            step_rate_hz=draw(st.floats(0.5, 100)),
            seed=draw(st.none() | st.integers(0, 2**31)),
            tags=draw(st.dictionaries(text, text, max_size=3)),
        ),
        "calib": calib,
        "poses": [
            (tuple(draw(finite) for _ in range(3)), tuple(draw(finite) for _ in range(4)))
            for _ in times
        ],
        "joint_names": tuple(f"j{i}" for i in range(joint_count)),
        "joints": [tuple(draw(finite) for _ in range(joint_count)) for _ in times],
        "gripper": [(draw(st.sampled_from([0.0, 1.0])), draw(st.none() | finite)) for _ in times],
        "gaze": [
            (
                draw(pixels),
                draw(pixels),
                draw(st.booleans()),
                draw(pixels),
                draw(pixels),
                draw(st.booleans()),
            )
            for _ in times
        ],
        "events": [(draw(text), draw(text)) for _ in times],
        "jpeg": [draw(st.binary(min_size=1, max_size=64)) for _ in times],
        "raw": draw(st.booleans()),
    }


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ep=episodes())
def test_every_topic_round_trips(ep: dict) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ep.mcap"
        right_calib = CameraCalibration(**{**ep["calib"].__dict__, "frame_id": "right"})
        with LogWriter(
            path, ep["meta"], ep["calib"], right_calib, start_time_ns=ep["times"][0]
        ) as log:
            for i, t in enumerate(ep["times"]):
                log.write_frame("left", t, ep["jpeg"][i])
                if ep["raw"]:
                    raw = RawImage(
                        width=2, height=1, encoding="rgb8", step=6, data=bytes([i, 1, 2, 3, 4, 5])
                    )
                    log.write_proto(Topic.RIGHT_IMAGE, raw, t, bulky=True)
                else:
                    log.write_frame("right", t, ep["jpeg"][i][::-1])
                log.write_ee_pose(t, *ep["poses"][i])
                log.write_joints(t, ep["joint_names"], ep["joints"][i])
                log.write_gripper(t, *ep["gripper"][i])
                lx, ly, lv, rx, ry, rv = ep["gaze"][i]
                log.write_gaze(t, (lx, ly), lv, (rx, ry), rv)
                log.write_event(t, *ep["events"][i])
        assert not Path(str(path) + ".partial").exists()

        with LogReader(path) as r:
            meta = r.metadata
            assert meta is not None and meta.contract_version == CONTRACT_VERSION
            assert (meta.task, meta.operator, meta.seed, meta.tags) == (
                ep["meta"].task,
                ep["meta"].operator,
                ep["meta"].seed,
                ep["meta"].tags,
            )
            assert meta.step_rate_hz == ep["meta"].step_rate_hz
            for camera, want in (("left", ep["calib"]), ("right", right_calib)):
                got = r.calibration(camera)
                assert got is not None
                # the baseline is stored as P[3] = -fx * baseline: equal up to rounding
                assert math.isclose(got.baseline_m, want.baseline_m, rel_tol=1e-12)
                assert got == CameraCalibration(**{**want.__dict__, "baseline_m": got.baseline_m})
            times = ep["times"]
            assert [p.log_time_ns for p in r.poses()] == times
            assert [(p.position_m, p.orientation_xyzw) for p in r.poses()] == ep["poses"]
            assert [j.positions_rad for j in r.joints()] == ep["joints"]
            assert all(j.names == ep["joint_names"] for j in r.joints())
            for g, (command, opening) in zip(r.gripper(), ep["gripper"], strict=True):
                assert g.command == command
                assert math.isnan(g.opening_m) if opening is None else g.opening_m == opening
            gaze = r.gaze()
            left = [(g.x, g.y, g.valid) for g in gaze if g.eye == "left"]
            right = [(g.x, g.y, g.valid) for g in gaze if g.eye == "right"]
            assert left == [(lx, ly, lv) for lx, ly, lv, *_ in ep["gaze"]]
            assert right == [(rx, ry, rv) for *_, rx, ry, rv in ep["gaze"]]
            assert [(e.kind, e.detail) for e in r.events()] == ep["events"]
            np.testing.assert_array_equal(r.image_times("left"), times)
            np.testing.assert_array_equal(r.image_times("right"), times)
            lefts = [im.data for cam, im in r.iter_encoded_images(["left"])]
            assert lefts == ep["jpeg"]
            for i, t in enumerate(times):
                right_image = r.read_encoded_image("right", t)
                if ep["raw"]:
                    assert r.read_image("right", t).tolist() == [[[i, 1, 2], [3, 4, 5]]]
                else:
                    assert right_image.data == ep["jpeg"][i][::-1]
            # time windows: start inclusive, end exclusive
            window = list(r.iter_records(Role.EE_POSE, times[0], times[-1]))
            assert [p.log_time_ns for p in window] == times[:-1]
            assert r.summary.topics[Topic.GAZE].message_count == len(times)


def test_jpeg_frame_round_trips_within_jpeg_error(tmp_path: Path) -> None:
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, :32] = (200, 30, 90)
    path = tmp_path / "ep.mcap"
    with LogWriter(path, EpisodeMetadata()) as log:
        log.write_frame("left", 5, rgb)
    with LogReader(path) as r:
        out = r.read_image("left", 5)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - rgb).mean() < 3


@settings(max_examples=40, deadline=None)
@given(
    messages=st.lists(
        st.tuples(st.sampled_from(["/a", "/b", "/img"]), st.integers(0, 10**9)),
        min_size=1,
        max_size=60,
    ),
    flush_ns=st.integers(1, 10**9),
    window=st.tuples(st.integers(0, 10**9), st.integers(0, 10**9)),
)
def test_iter_decoded_is_complete_and_in_log_time_order(
    messages: list[tuple[str, int]], flush_ns: int, window: tuple[int, int]
) -> None:
    """Small and bulky messages in overlapping chunks come back complete and time-ordered."""
    from dualres.data.io.writer import McapFileWriter

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.mcap"
        with McapFileWriter(path, small_flush_ns=flush_ns, chunk_size=200) as w:
            for i, (topic, t) in enumerate(messages):
                channel = w.json_channel(topic, "test.Msg", b"{}")
                data = json.dumps({"i": i}).encode()
                if topic == "/img":
                    w.write_bulky(channel, t, data)
                else:
                    w.write_small(channel, t, data)
        with LogReader(path) as r:
            got = [
                (topic, t, msg["i"]) for topic, _, t, msg in r.iter_decoded(["/a", "/b", "/img"])
            ]
            start, end = min(window), max(window)
            part = [(topic, t) for topic, _, t, _ in r.iter_decoded(["/a", "/img"], start, end)]
    times = [t for _, t, _ in got]
    assert times == sorted(times)
    assert sorted(got) == sorted((topic, t, i) for i, (topic, t) in enumerate(messages))
    want = sorted((topic, t) for topic, t in messages if topic != "/b" and start <= t < end)
    assert sorted(part) == want and [t for _, t in part] == sorted(t for _, t in part)
