"""The one gaze -> network-input rule: export, trainer, evaluator and viz cut the same bytes."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "annotate"))
from exportsynth import write_annotated_log  # noqa: E402

from dualres.data.io.episode import load_episode  # noqa: E402
from dualres.data.shards import columns as S  # noqa: E402
from dualres.data.shards.dataset import ShardDataset  # noqa: E402
from dualres.data.vision import image as vision  # noqa: E402
from dualres.data.vision import network_input as ni  # noqa: E402
from dualres.data.vision.gaze import StereoGaze  # noqa: E402
from dualres.export import export as ex  # noqa: E402

SIZE = (400, 260)  # room for a 142x120 fovea plus a 20 px margin away from the edges
STEPS = 10


def _gaze() -> np.ndarray:
    """Gaze away from every edge (so vertical and horizontal centring both matter), one blink."""
    t = np.linspace(0.0, 1.0, STEPS)
    left = np.stack([150 + 80 * t, 100 + 37.3 * t], axis=1)
    return np.hstack([left, left + [-6.0, 1.0]])


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("netin")
    log = write_annotated_log(root / "ep.mcap", STEPS, size=SIZE, gaze=_gaze(), blink_steps=(4,))
    plain, margin = root / "plain", root / "margin"
    ex.run_export([log], plain, ex.ExportConfig(val_fraction=0.0), progress=False)
    ex.run_export(
        [log], margin, ex.ExportConfig(val_fraction=0.0, fovea_margin_px=20), progress=False
    )
    return log, plain, margin


def _decoded(log: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    ep = load_episode(log)
    with ep.frames() as frames:
        return {s: (a.decode(), b.decode()) for s, a, b in frames.iter_encoded()}


def test_export_evaluator_and_viz_cut_identical_bytes(exports: tuple[Path, Path, Path]) -> None:
    log, plain, _ = exports
    ds = ShardDataset(plain, split="all", columns=[S.FOVEA, S.PERIPHERY, S.GAZE, S.STEP])
    frames = _decoded(log)
    ep = load_episode(log)
    tracks = [
        ni.track_gaze(ep.gaze_left, ep.gaze_left_valid, SIZE, ni.MAX_GAZE_HOLD_STEPS),
        ni.track_gaze(ep.gaze_right, ep.gaze_right_valid, SIZE, ni.MAX_GAZE_HOLD_STEPS),
    ]
    assert tracks[0].held[4], "the blink at step 4 is held"
    for i in range(len(ds)):
        row = ds[i]
        step = int(row[S.STEP])
        left, right = frames[step]
        exported = row[S.FOVEA].numpy()
        # the evaluator: crop at the normalised gaze, as policy_step does with the predicted one
        evaluator = ni.crop_frames([left, right], row[S.GAZE].numpy())
        # viz: the held gaze track, the crop around it
        viz = ni.chw(
            [vision.foveate(f, t.xy[step]) for f, t in zip((left, right), tracks, strict=True)]
        )
        assert exported.tobytes() == evaluator.tobytes() == viz.tobytes(), f"step {step}"
        assert row[S.PERIPHERY].numpy().tobytes() == ni.periphery_stack([left, right]).tobytes()


def test_export_crop_is_centred_on_the_gaze_pixel(exports: tuple[Path, Path, Path]) -> None:
    log, plain, _ = exports
    ds = ShardDataset(plain, split="all", columns=[S.FOVEA, S.GAZE_PX, S.STEP])
    frames = _decoded(log)
    for i in range(len(ds)):
        row = ds[i]
        gx, gy = row[S.GAZE_PX].numpy()[:2]
        left = frames[int(row[S.STEP])][0]
        x0, y0 = int(np.floor(gx)) - 71, int(np.floor(gy)) - 60
        assert x0 > 0 and y0 > 0, "the test's gaze stays away from the edges"
        expected = left[y0 : y0 + 120, x0 : x0 + 142].transpose(2, 0, 1)
        assert np.array_equal(row[S.FOVEA].numpy()[:3], expected)


def test_margin_export_recrops_the_same_fovea_and_displaces_it(
    exports: tuple[Path, Path, Path],
) -> None:
    log, plain, margin = exports
    base = ShardDataset(plain, split="all", columns=[S.FOVEA, S.STEP])
    ctx = ShardDataset(margin, split="all", columns=[S.FOVEA, S.STEP, S.GAZE_PX])
    assert ctx.manifest.variant_spec.fovea_margin == 20
    assert ctx.manifest.columns[S.FOVEA_CONTEXT]["shape"] == [6, 160, 182]
    assert len(base) == len(ctx)
    for i in range(len(ctx)):
        assert torch.equal(base[i][S.FOVEA], ctx[i][S.FOVEA]), "no displacement: same bytes"
    frames = _decoded(log)
    ctx.fovea_displacement = lambda index: np.array([7.0, -5.0, -3.0, 11.0])
    for i in range(len(ctx)):
        row = ctx[i]
        step, gaze = int(row[S.STEP]), row[S.GAZE_PX].numpy()
        left, right = frames[step]
        moved = [
            vision.foveate(left, (gaze[0] + 7, gaze[1] - 5)),
            vision.foveate(right, (gaze[2] - 3, gaze[3] + 11)),
        ]
        assert row[S.FOVEA].numpy().tobytes() == ni.chw(moved).tobytes()
    # beyond the margin the window stops at the context's edge
    ctx.fovea_displacement = lambda index: np.array([500.0, 0.0, 0.0, 0.0])
    row = ctx[0]
    gaze = row[S.GAZE_PX].numpy()
    x0 = int(np.floor(gaze[0])) - 71 + 20
    left = frames[int(row[S.STEP])][0]
    y0 = int(np.floor(gaze[1])) - 60
    expected = left[y0 : y0 + 120, x0 : x0 + 142].transpose(2, 0, 1)
    assert np.array_equal(row[S.FOVEA].numpy()[:3], expected)


def test_track_gaze_outside_counts_as_a_blink() -> None:
    xy = np.array([[10.0, 10.0], [500.0, 10.0], [12.0, 11.0], [np.nan, np.nan]])
    valid = np.array([True, True, True, False])
    track = ni.track_gaze(xy, valid, (400, 260), max_hold=1)
    assert track.outside.tolist() == [False, True, False, False]
    assert track.held.tolist() == [False, True, False, True]
    assert track.xy[1].tolist() == [10.0, 10.0] and track.xy[3].tolist() == [12.0, 11.0]


def test_recrop_origin_stays_inside_the_frame_at_the_border() -> None:
    # gaze at the left edge: the fovea window is clamped at x0 = 0, the context too
    corner = ni.fovea_origins(np.array([[3.0, 130.0]]), (400, 260), S.FOVEA_SIZE, 20)[0]
    assert corner.tolist() == [0, 130 - 60 - 20]
    origin = ni.recrop_origin((3.0 - 15.0, 130.0), (400, 260), corner, 20)
    assert origin == (0, 20)


def test_the_one_crop_cuts_both_layouts() -> None:
    rng = np.random.default_rng(0)
    hwc = rng.integers(0, 255, (50, 60, 3), np.uint8)
    chw = np.ascontiguousarray(hwc.transpose(2, 0, 1))
    cut = vision.crop(hwc, (7, 11), (20, 10))
    assert np.shares_memory(cut, hwc) and np.array_equal(cut, hwc[11:21, 7:27])
    assert np.array_equal(
        vision.crop(chw, (7, 11), (20, 10), channels_first=True), chw[:, 11:21, 7:27]
    )
    assert np.array_equal(vision.foveate(hwc, (17.5, 16.2), (20, 10)), cut)


def test_windows_of_both_eyes_and_the_context() -> None:
    gaze = StereoGaze.from_packed(
        np.array([[150.0, 100.0, 144.0, 101.0], [3.0, 250.0, 399.0, 0.0]]), SIZE
    )
    fovea = ni.fovea_windows(gaze)
    assert fovea.shape == (2, 2, 2) and fovea.dtype == np.int32
    expected = [
        [vision.fovea_origin(xy, SIZE) for xy in step.eyes] for step in map(gaze.at, range(2))
    ]
    assert fovea.tolist() == [[list(c) for c in eyes] for eyes in expected]
    assert ni.fovea_windows(gaze, eyes=1).tolist() == fovea[:, :1].tolist()
    context = ni.fovea_windows(gaze, margin=20)
    assert context[0, 0].tolist() == (fovea[0, 0] - 20).tolist()  # away from the edges
    assert context[1, 0].tolist() == [0, SIZE[1] - 160]  # clamped in the frame


def test_chw_orders_channels_and_reverses_bgr() -> None:
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert np.array_equal(ni.chw([img])[0], img[..., 0])
    assert np.array_equal(ni.chw([img], from_bgr=True)[0], img[..., 2])
    out = np.zeros((6, 2, 3), np.uint8)
    ni.chw([img], from_bgr=True, out=out[3:])
    assert np.array_equal(out[3:], img[..., ::-1].transpose(2, 0, 1)) and not out[:3].any()


def test_hwc_undoes_chw() -> None:
    rng = np.random.default_rng(0)
    left, right = (rng.integers(0, 256, (4, 5, 3), dtype=np.uint8) for _ in range(2))
    back = ni.hwc(ni.chw([left, right]))
    assert len(back) == 2 and np.array_equal(back[0], left) and np.array_equal(back[1], right)


# -- pins of the packed gaze layout and the window columns (before the gaze became one type) ----
def test_gaze_columns_pack_left_then_right(exports: tuple[Path, Path, Path]) -> None:
    """``gaze_px`` is [lx, ly, rx, ry] of the held gaze; ``gaze`` the same, each eye normalised."""
    log, plain, _ = exports
    ds = ShardDataset(plain, split="all", columns=[S.GAZE, S.GAZE_PX, S.STEP])
    ep = load_episode(log)
    for i in range(len(ds)):
        row = ds[i]
        step = int(row[S.STEP])
        held = 3 if step == 4 else step  # the blink at step 4 holds step 3's gaze
        px = np.concatenate([ep.gaze_left[held], ep.gaze_right[held]])
        assert row[S.GAZE_PX].numpy().tolist() == px.astype(np.float32).tolist()
        norm = (2.0 * px / np.array(SIZE * 2, np.float64) - 1.0).astype(np.float32)
        assert row[S.GAZE].numpy().tolist() == norm.tolist()


def test_window_columns_are_each_eyes_window(exports: tuple[Path, Path, Path]) -> None:
    """``fovea_origin_px`` / ``fovea_context_origin_px``: x0, y0 of each eye's window, left first."""
    _, _, margin = exports
    ds = ShardDataset(
        margin, split="all", columns=[S.GAZE_PX, S.FOVEA_ORIGIN, S.FOVEA_CONTEXT_ORIGIN]
    )
    outer = (S.FOVEA_SIZE[0] + 40, S.FOVEA_SIZE[1] + 40)
    for i in range(len(ds)):
        row = ds[i]
        gaze = row[S.GAZE_PX].numpy().astype(np.float64)
        eyes = (gaze[:2], gaze[2:])
        fovea = [c for p in eyes for c in vision.fovea_origin(p, SIZE)]
        context = [c for p in eyes for c in vision.fovea_origin(p, SIZE, outer)]
        assert row[S.FOVEA_ORIGIN].numpy().tolist() == fovea
        assert row[S.FOVEA_CONTEXT_ORIGIN].numpy().tolist() == context


def test_half_resolution_crop_maps_the_normalised_gaze_onto_the_resized_frame() -> None:
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (720, 1280, 3), np.uint8) for _ in range(2)]
    gaze = np.array([0.1234567, -0.3, -0.55, 0.62], np.float32)
    out = ni.crop_frames(frames, gaze, S.HALF_FOVEA_SIZE, S.HALF_SIZE)
    expected = []
    for eye, frame in enumerate(frames):
        half = cv2.resize(frame, S.HALF_SIZE, interpolation=cv2.INTER_AREA)
        point = (gaze[2 * eye : 2 * eye + 2].astype(np.float64) + 1.0) * 0.5 * np.array(S.HALF_SIZE)
        x0 = int(np.floor(np.round(point[0], 3))) - S.HALF_FOVEA_SIZE[0] // 2
        y0 = int(np.floor(np.round(point[1], 3))) - S.HALF_FOVEA_SIZE[1] // 2
        crop = half[y0 : y0 + S.HALF_FOVEA_SIZE[1], x0 : x0 + S.HALF_FOVEA_SIZE[0]]
        expected.append(crop.transpose(2, 0, 1))
    assert out.shape == (6, 60, 71)
    assert out.tobytes() == np.concatenate(expected).tobytes()


def _window_centre(x0: int, y0: int) -> np.ndarray:
    return vision.normalize_gaze(np.array([x0 + 71.0, y0 + 60.0]), SIZE)


def test_fovea_position_is_the_centre_of_the_window_cut(
    exports: tuple[Path, Path, Path],
) -> None:
    """The dataset's fovea_position is where its fovea was cut: the evaluator's window at the
    recorded gaze, moved with the crop (one displacement per read), clipped with it."""
    log, plain, margin = exports
    frames = _decoded(log)
    for root in (plain, margin):
        ds = ShardDataset(root, split="all", columns=[S.FOVEA_POSITION, S.GAZE, S.GAZE_PX])
        for i in range(len(ds)):
            row = ds[i]
            at = ni.fovea_position(StereoGaze.from_normalised(row[S.GAZE].numpy(), SIZE))
            assert np.allclose(row[S.FOVEA_POSITION].numpy(), at, atol=1e-6), (root.name, i)
    draws = []

    def displacement(index: int) -> np.ndarray:
        draws.append(index)
        return np.array([7.0, -5.0, 500.0, 9.0]) * (1 + len(draws) % 2)

    ds = ShardDataset(margin, split="all", columns=[S.FOVEA, S.FOVEA_POSITION, S.GAZE_PX, S.STEP])
    ds.fovea_displacement = displacement
    row = ds[3]
    assert draws == [3], "the fovea and its position share one draw"
    (lx, ly, rx, ry), step = row[S.GAZE_PX].numpy(), int(row[S.STEP])
    left, right = frames[step]
    # the draw was (14, -10, 1000, 18): the left window moved by it, the right one stopped at the
    # context's edge, 20 px to the right of its window at the gaze
    lx0, ly0 = vision.fovea_origin((lx + 14, ly - 10), SIZE)
    rx0 = vision.fovea_origin((rx, ry), SIZE)[0] + 20
    ry0 = vision.fovea_origin((rx, ry + 18), SIZE)[1]
    cut = ni.chw(
        [vision.crop(f, o, S.FOVEA_SIZE) for f, o in ((left, (lx0, ly0)), (right, (rx0, ry0)))]
    )
    assert row[S.FOVEA].numpy().tobytes() == cut.tobytes()
    expected = np.concatenate([_window_centre(lx0, ly0), _window_centre(rx0, ry0)])
    assert np.allclose(row[S.FOVEA_POSITION].numpy(), expected, atol=1e-6)


def test_fovea_position_stays_with_the_window_at_the_frame_border() -> None:
    size = (1280, 720)
    middle = StereoGaze.from_packed([640.0, 360.0, 700.0, 300.0], size)
    assert np.allclose(
        ni.fovea_position(middle),
        vision.normalize_gaze(np.array([[640, 360], [700, 300]]), size).ravel(),
    )
    corner = ni.fovea_position(StereoGaze.from_packed([3.0, 2.0, 1279.0, 719.0], size))
    expected = vision.normalize_gaze(np.array([[71.0, 60.0], [1280 - 71.0, 720 - 60.0]]), size)
    assert np.allclose(corner, expected.ravel())
