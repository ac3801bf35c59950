"""StereoGaze: both eyes as one value, the shards' packed layout, the normalisation rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dualres.data.vision import image as vision
from dualres.data.vision.gaze import EYES, StereoGaze

W, H = 1280, 720
_coord = st.floats(-50.0, 1400.0, allow_nan=False, width=64)


@given(arrays(np.float64, st.tuples(st.integers(0, 5), st.just(4)), elements=_coord))
def test_packed_round_trips_left_then_right(packed: np.ndarray) -> None:
    gaze = StereoGaze.from_packed(packed, (W, H))
    assert gaze.left.tolist() == packed[:, 0:2].tolist()
    assert gaze.right.tolist() == packed[:, 2:4].tolist()
    assert gaze.packed().tolist() == packed.tolist()
    assert gaze.eyes == (gaze.left, gaze.right)
    assert [gaze.eye(name) is xy for name, xy in zip(EYES, gaze.eyes, strict=True)] == [True] * 2


def test_one_step_is_a_vector_per_eye() -> None:
    gaze = StereoGaze.from_packed([10.0, 20.0, 30.0, 40.0], (W, H))
    assert gaze.left.tolist() == [10.0, 20.0] and gaze.right.tolist() == [30.0, 40.0]
    assert gaze.packed().shape == (4,) and gaze.normalised().shape == (4,)


@given(arrays(np.float64, st.tuples(st.integers(0, 5), st.just(4)), elements=_coord))
def test_normalised_is_each_eyes_normalisation_in_float32(packed: np.ndarray) -> None:
    """The shards' ``gaze`` column: u = 2 x / W - 1, v = 2 y / H - 1 per eye, float32."""
    norm = StereoGaze.from_packed(packed, (W, H)).normalised()
    scale = np.array([W, H, W, H], np.float64)
    assert norm.dtype == np.float32
    assert norm.tobytes() == (2.0 * packed / scale - 1.0).astype(np.float32).tobytes()


@given(arrays(np.float32, st.just(4), elements=st.floats(-1.0, 1.0, width=32)))
def test_from_normalised_places_each_eye_on_the_frame(norm: np.ndarray) -> None:
    """What the evaluator does with the gaze network's output (and half resolution, a size)."""
    for size in ((W, H), (640, 360)):
        gaze = StereoGaze.from_normalised(norm, size)
        for eye, xy in zip(range(2), gaze.eyes, strict=True):
            expected = vision.denormalize_gaze(norm[2 * eye : 2 * eye + 2], size)
            assert xy.tobytes() == expected.tobytes()
        assert gaze.frame_size == size


def test_steps_and_displacements() -> None:
    packed = np.arange(12, dtype=np.float64).reshape(3, 4)
    gaze = StereoGaze.from_packed(packed, (W, H))
    assert gaze.at(1).packed().tolist() == [4.0, 5.0, 6.0, 7.0]
    assert gaze.at(np.array([True, False, True])).packed().tolist() == packed[[0, 2]].tolist()
    moved = gaze.at(0).shifted(np.array([7.0, -5.0, -3.0, 11.0], np.float32))
    assert moved.packed().tolist() == [7.0, -4.0, -1.0, 14.0]
    with pytest.raises(ValueError, match="eye must be 'left' or 'right'"):
        gaze.eye("centre")


def test_a_normalised_offset_is_half_the_image_per_unit() -> None:
    """StereoGaze.offset_from_normalised: a normalised displacement (a prediction less its
    target) in pixels; equal to the difference of the two points' pixels."""
    size = (1280, 720)
    pred, target = np.array([0.1, -0.2, 0.3, 0.0]), np.array([0.0, 0.0, 0.25, 0.5])
    offset = StereoGaze.offset_from_normalised(pred - target, size)
    np.testing.assert_allclose(offset.left, [64.0, -72.0])
    np.testing.assert_allclose(offset.right, [32.0, -180.0])
    both = (
        StereoGaze.from_normalised(pred, size).packed()
        - StereoGaze.from_normalised(target, size).packed()
    )
    np.testing.assert_allclose(offset.packed(), both)
