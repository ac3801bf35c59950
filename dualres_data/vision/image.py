"""Foveated and peripheral vision: the image geometry of the paper (Section III-A, appendix).

Pure numpy/OpenCV functions over HxWx3 uint8 frames; no file is opened here.

- **Periphery**: the whole frame resized to 128x72 with ``cv2.INTER_AREA`` (a box average; from
  1280x720 it is an exact 10x10 mean).
- **Fovea**: a 142x120 crop of the full-resolution frame centred on the gaze point (the central
  10 degrees of a ZED Mini eye).

Crop geometry (full-resolution pixels, origin at the top-left corner of the top-left pixel, +x
right, +y down; pixel ``(c, r)`` covers ``[c, c+1) x [r, r+1)``):

- The gaze pixel ``(floor(x), floor(y))`` lands on crop pixel ``(w // 2, h // 2)`` = ``(71, 60)``,
  i.e. the window's top-left corner is ``(floor(x) - w // 2, floor(y) - h // 2)``.
- **Border rule: the window shifts to stay inside the image** (it is clamped to
  ``[0, W - w] x [0, H - h]``), so every crop holds real pixels only and no padding value is
  invented. The gaze itself is never moved: shards record the true gaze (normalised and in pixels)
  and the window's top-left corner, so the gaze's position inside a shifted crop is known.
- Gaze outside the frame is not cropped: :func:`gaze_inside` tells the caller, which treats it as
  an error or as an invalid (blink) sample.

Normalised gaze maps the image's outer edges to -1 and +1: ``u = 2 x / W - 1``, ``v = 2 y / H - 1``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from ..shards.columns import FOVEA_SIZE, PERIPHERY_SIZE

Size = tuple[int, int]  # (width, height) in pixels


def periphery(frame: np.ndarray, size: Size = PERIPHERY_SIZE) -> np.ndarray:
    """The whole ``frame`` (HxWxC uint8) resized to ``size`` = (width, height), ``INTER_AREA``."""
    width, height = size
    if frame.shape[1] == width and frame.shape[0] == height:
        return frame
    return cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)


def fovea_origin(
    gaze_px: Sequence[float] | np.ndarray, frame_size: Size, size: Size = FOVEA_SIZE
) -> tuple[int, int]:
    """Top-left corner (x0, y0), full-resolution pixels, of the crop window around ``gaze_px``.

    The window is centred on the gaze pixel and shifted to stay inside a frame of ``frame_size``
    = (W, H) (see the module docstring). Raises ValueError when the window is larger than the
    frame or the gaze is not finite.
    """
    frame_w, frame_h = frame_size
    width, height = size
    if width > frame_w or height > frame_h:
        raise ValueError(f"a {width}x{height} fovea does not fit in a {frame_w}x{frame_h} frame")
    x, y = float(gaze_px[0]), float(gaze_px[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"gaze ({x}, {y}) is not finite")
    x0 = min(max(math.floor(x) - width // 2, 0), frame_w - width)
    y0 = min(max(math.floor(y) - height // 2, 0), frame_h - height)
    return x0, y0


def crop(
    image: np.ndarray,
    origin: Sequence[int] | np.ndarray,
    size: Size,
    *,
    channels_first: bool = False,
) -> np.ndarray:
    """The ``size`` = (width, height) window of ``image`` whose top-left corner is ``origin``
    (x0, y0), in the image's own pixels: a view, no copy. ``image`` is HxWxC, or CxHxW with
    ``channels_first``. The one crop every path cuts with (:func:`foveate`, export's windows, the
    dataset's re-crop from the context)."""
    x0, y0 = int(origin[0]), int(origin[1])
    rows, cols = slice(y0, y0 + size[1]), slice(x0, x0 + size[0])
    return image[:, rows, cols] if channels_first else image[rows, cols]


def foveate(
    frame: np.ndarray, gaze_px: Sequence[float] | np.ndarray, size: Size = FOVEA_SIZE
) -> np.ndarray:
    """The ``size`` = (width, height) crop of ``frame`` (HxWxC) around ``gaze_px`` (full-res px).

    Returns a view into ``frame`` (no copy); the window shifts to stay inside the image.
    """
    return crop(frame, fovea_origin(gaze_px, (frame.shape[1], frame.shape[0]), size), size)


def gaze_inside(gaze_px: Sequence[float] | np.ndarray, frame_size: Size) -> bool | np.ndarray:
    """Whether gaze points (full-resolution px) lie in the frame: ``0 <= x < W``, ``0 <= y < H``.

    One point (2,) gives a bool, points (N, 2) a (N,) bool array; NaN is outside."""
    xy = np.asarray(gaze_px, np.float64)
    with np.errstate(invalid="ignore"):
        inside = (
            (xy[..., 0] >= 0.0)
            & (xy[..., 0] < frame_size[0])
            & (xy[..., 1] >= 0.0)
            & (xy[..., 1] < frame_size[1])
        )
    return bool(inside) if inside.ndim == 0 else inside


def normalize_gaze(gaze_px: np.ndarray, frame_size: Size) -> np.ndarray:
    """Full-resolution pixels (..., 2) -> [-1, 1] of the image (edges at -1 and +1), float32."""
    scale = np.array(frame_size, np.float64)
    return (2.0 * np.asarray(gaze_px, np.float64) / scale - 1.0).astype(np.float32)


def denormalize_gaze(gaze_norm: np.ndarray, frame_size: Size) -> np.ndarray:
    """Inverse of :func:`normalize_gaze`: [-1, 1] (..., 2) -> full-resolution pixels, float64."""
    scale = np.array(frame_size, np.float64)
    return (np.asarray(gaze_norm, np.float64) + 1.0) * 0.5 * scale


def decode_jpeg(data: bytes, reduce: int = 1, *, bgr: bool = False) -> np.ndarray:
    """Decode JPEG bytes to HxWx3 uint8 (RGB, or OpenCV's BGR with ``bgr=True``).

    ``reduce`` in (1, 2, 4, 8) decodes straight to 1/reduce of the size with libjpeg's DCT
    scaling (``cv2.IMREAD_REDUCED_COLOR_*``), several times faster than a full decode. Raises
    ValueError on corrupt data.
    """
    flags = {
        1: cv2.IMREAD_COLOR,
        2: cv2.IMREAD_REDUCED_COLOR_2,
        4: cv2.IMREAD_REDUCED_COLOR_4,
        8: cv2.IMREAD_REDUCED_COLOR_8,
    }
    if reduce not in flags:
        raise ValueError(f"reduce must be 1, 2, 4 or 8, got {reduce}")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags[reduce])
    if image is None:
        raise ValueError("JPEG data could not be decoded")
    return image if bgr else image[..., ::-1]


def reduction_for(frame_size: Size, target: Size) -> int:
    """The largest JPEG DCT reduction (1, 2, 4, 8) that still leaves at least ``target`` pixels."""
    best = 1
    for factor in (2, 4, 8):
        if frame_size[0] // factor >= target[0] and frame_size[1] // factor >= target[1]:
            best = factor
    return best
