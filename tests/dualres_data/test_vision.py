"""Foveated and peripheral vision at the paper's sizes (1280x720 frames, a couple of them)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dualres.data.io.writer import encode_jpeg
from dualres.data.vision import image as vision

W, H = 1280, 720


@pytest.fixture(scope="module")
def coded_frame() -> np.ndarray:
    """Every pixel is unique: R = x % 256, G = y % 256, B = 16 * (x // 256) + y // 256."""
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([x % 256, y % 256, 16 * (x // 256) + y // 256], axis=-1).astype(np.uint8)


def test_fovea_is_the_slice_centred_on_the_gaze(coded_frame: np.ndarray) -> None:
    crop = vision.foveate(coded_frame, (640.7, 360.2))
    assert crop.shape == (120, 142, 3)
    # hand-computed: x0 = floor(640.7) - 142 // 2 = 569, y0 = floor(360.2) - 120 // 2 = 300
    assert np.array_equal(crop, coded_frame[300:420, 569:711])
    assert np.array_equal(crop[60, 71], coded_frame[360, 640])  # the gaze pixel


@pytest.mark.parametrize(
    ("gaze", "x0", "y0"),
    [
        ((10.0, 700.0), 0, 600),  # bottom-left: shifted right and up
        ((1279.9, 0.0), 1138, 0),  # top-right corner
        ((70.0, 59.0), 0, 0),  # one pixel short of fitting: shifted by one
        ((71.0, 60.0), 0, 0),  # exactly fits
        ((1208.0, 659.0), 1137, 599),  # exactly fits at the bottom-right
    ],
)
def test_fovea_window_shifts_inside_at_the_border(
    coded_frame: np.ndarray, gaze: tuple[float, float], x0: int, y0: int
) -> None:
    assert vision.fovea_origin(gaze, (W, H)) == (x0, y0)
    crop = vision.foveate(coded_frame, gaze)
    assert crop.shape == (120, 142, 3)
    assert np.array_equal(crop, coded_frame[y0 : y0 + 120, x0 : x0 + 142])


def test_fovea_rejects_a_window_larger_than_the_frame_and_nan_gaze() -> None:
    with pytest.raises(ValueError, match="a 142x120 fovea does not fit in a 100x100 frame"):
        vision.fovea_origin((50, 50), (100, 100))
    with pytest.raises(ValueError, match="not finite"):
        vision.fovea_origin((float("nan"), 5), (W, H))


def test_periphery_is_the_10x10_box_mean(coded_frame: np.ndarray) -> None:
    small = vision.periphery(coded_frame)
    assert small.shape == (72, 128, 3)
    assert np.array_equal(small, cv2.resize(coded_frame, (128, 72), interpolation=cv2.INTER_AREA))
    block = coded_frame[30:40, 50:60].astype(np.float64)  # output pixel (row 3, column 5)
    assert np.allclose(small[3, 5], block.mean(axis=(0, 1)), atol=0.5)


def test_gaze_normalisation_edges_and_centre() -> None:
    px = np.array([[0.0, 0.0], [640.0, 360.0], [1280.0, 720.0]])
    norm = vision.normalize_gaze(px, (W, H))
    assert norm.dtype == np.float32
    assert np.allclose(norm, [[-1, -1], [0, 0], [1, 1]])
    assert vision.gaze_inside((0.0, 719.99), (W, H))
    assert not vision.gaze_inside((1280.0, 10.0), (W, H))
    assert not vision.gaze_inside((-0.1, 10.0), (W, H))


@given(st.floats(0, W), st.floats(0, H))
def test_gaze_normalisation_round_trips(x: float, y: float) -> None:
    back = vision.denormalize_gaze(vision.normalize_gaze(np.array([x, y]), (W, H)), (W, H))
    assert np.allclose(back, [x, y], atol=1e-3)


def test_reduced_jpeg_decoding_sizes(coded_frame: np.ndarray) -> None:
    data = encode_jpeg(coded_frame)
    assert vision.decode_jpeg(data).shape == (H, W, 3)
    assert vision.decode_jpeg(data, 8).shape == (90, 160, 3)
    assert vision.reduction_for((W, H), (128, 72)) == 8
    assert vision.reduction_for((W, H), (640, 360)) == 2
    assert vision.reduction_for((W, H), (1280, 720)) == 1
    rgb = vision.decode_jpeg(data)
    bgr = vision.decode_jpeg(data, bgr=True)
    assert np.array_equal(rgb, bgr[..., ::-1])
    with pytest.raises(ValueError, match="could not be decoded"):
        vision.decode_jpeg(b"not a jpeg")
    with pytest.raises(ValueError, match="reduce must be 1, 2, 4 or 8, got 3"):
        vision.decode_jpeg(data, 3)
