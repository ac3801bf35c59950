"""From gaze samples and camera frames to what the networks see: the one rule every tool shares.

Export (vectorised over an episode's steps), the trainer's dataset, the evaluator (one step at a
time) and viz all call these functions; none keeps a copy. The primitives (crop window, resize,
gaze normalisation) are in :mod:`dualres.data.vision.image`; this module composes them:

1. **Gaze usable at a step** (:func:`track_gaze`): a sample outside the frame counts as invalid
   (the caller may refuse it instead); an invalid sample (blink) holds the last valid one of
   that eye for at most ``max_hold`` steps; a longer gap, or one at the start, leaves the step
   without gaze (export drops it, viz draws no crop).
2. **Fovea window** (:func:`fovea_origins`): ``vision.fovea_origin`` per step, full-resolution
   pixels, shifted to stay inside the frame.
3. **Context window** (:func:`context_origins`): the fovea window grown by ``margin`` pixels on
   every side (shifted to stay inside the frame), so that the trainer can cut a fovea whose centre
   is displaced by up to ``margin`` pixels from the recorded gaze (:func:`recrop`). With no
   displacement the re-cut crop is byte-identical to the crop at the gaze.
4. **Half resolution** (:func:`crop_frames`): the frames are first resized to ``crop_frame_size``
   and the normalised gaze is mapped onto them, so the crop covers the same visual angle.

Pixel coordinates are full-resolution pixels of the frame the gaze was recorded in unless a name
says otherwise; normalised gaze is [-1, 1] with the image edges at -1 and +1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..shards.columns import FOVEA_SIZE, PERIPHERY_SIZE
from . import image as vision
from .image import Size

MAX_GAZE_HOLD_STEPS = 3  # default: a blink holds the last valid gaze this many steps at most


@dataclass(frozen=True)
class GazeTrack:
    """One eye's gaze over an episode, as the networks' inputs use it (all (N,) unless noted)."""

    xy: np.ndarray  # (N, 2) full-resolution px; held samples filled in, unusable ones as recorded
    usable: np.ndarray  # bool: a crop can be cut around xy at this step
    held: np.ndarray  # bool: xy was held from an earlier step (blink)
    outside: np.ndarray  # bool: the recorded sample was valid but outside the frame


def hold_gaze(
    xy: np.ndarray, valid: np.ndarray, max_hold: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fill invalid gaze with the last valid sample for at most ``max_hold`` steps.

    Returns (gaze (N, 2) px, usable (N,) bool, held (N,) bool). A step is unusable when its gaze
    is invalid and the last valid sample is more than ``max_hold`` steps back (or there is none).
    """
    out = np.array(xy, copy=True)
    usable = np.array(valid, bool, copy=True)
    held = np.zeros(usable.shape, bool)
    last = -1
    for t in range(usable.size):
        if valid[t]:
            last = t
        elif last >= 0 and t - last <= max_hold:
            out[t] = xy[last]
            usable[t] = True
            held[t] = True
    return out, usable, held


def track_gaze(xy: np.ndarray, valid: np.ndarray, frame_size: Size, max_hold: int) -> GazeTrack:
    """Rule 1 of the module docstring for one eye: outside the frame = invalid, blinks held."""
    valid = np.asarray(valid, bool)
    outside = valid & ~np.asarray(vision.gaze_inside(np.reshape(xy, (-1, 2)), frame_size))
    filled, usable, held = hold_gaze(np.asarray(xy, np.float64), valid & ~outside, max_hold)
    return GazeTrack(filled, usable, held, outside)


def fovea_origins(xy: np.ndarray, frame_size: Size, size: Size = FOVEA_SIZE) -> np.ndarray:
    """(N, 2) int32 top-left corners of the crop windows around gaze points (N, 2) px."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.array([vision.fovea_origin(p, frame_size, size) for p in xy], np.int32).reshape(-1, 2)


def context_size(size: Size, margin: int) -> Size:
    """(width, height) of the fovea window grown by ``margin`` px on every side."""
    return size[0] + 2 * margin, size[1] + 2 * margin


def context_origins(
    xy: np.ndarray, frame_size: Size, size: Size = FOVEA_SIZE, margin: int = 0
) -> np.ndarray:
    """(N, 2) int32 top-left corners of the context windows (fovea + ``margin``) around gaze."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    outer = context_size(size, margin)
    # centred on the same gaze pixel as the fovea (its corner is the fovea's minus the margin),
    # then shifted to stay in the frame
    return np.array([vision.fovea_origin(p, frame_size, outer) for p in xy], np.int32).reshape(
        -1, 2
    )


def recrop_origin(
    gaze_px: Sequence[float] | np.ndarray,
    displacement_px: Sequence[float] | np.ndarray,
    frame_size: Size,
    context_origin: Sequence[int] | np.ndarray,
    margin: int,
    size: Size = FOVEA_SIZE,
) -> tuple[int, int]:
    """Top-left corner, in context pixels, of the fovea around ``gaze_px + displacement_px``.

    The window is the one :func:`vision.fovea_origin` gives for the displaced point (inside the
    frame), then kept inside the context window (a displacement beyond ``margin`` is clipped).
    """
    point = (
        float(gaze_px[0]) + float(displacement_px[0]),
        float(gaze_px[1]) + float(displacement_px[1]),
    )
    x0, y0 = vision.fovea_origin(point, frame_size, size)
    cx, cy = int(context_origin[0]), int(context_origin[1])
    return min(max(x0 - cx, 0), 2 * margin), min(max(y0 - cy, 0), 2 * margin)


def recrop(context: np.ndarray, origin: tuple[int, int], size: Size = FOVEA_SIZE) -> np.ndarray:
    """The ``size`` crop at ``origin`` (context px) of a (C, H, W) context image (a view)."""
    x0, y0 = origin
    return context[:, y0 : y0 + size[1], x0 : x0 + size[0]]


def crop(frame: np.ndarray, origin: Sequence[int] | np.ndarray, size: Size) -> np.ndarray:
    """The ``size`` = (width, height) window at ``origin`` (full-res px) of an HxWxC frame."""
    x0, y0 = int(origin[0]), int(origin[1])
    return frame[y0 : y0 + size[1], x0 : x0 + size[0]]


def chw(images: Sequence[np.ndarray]) -> np.ndarray:
    """HxWx3 RGB images -> one (3*len, H, W) uint8 array, the images' channels in order."""
    return np.ascontiguousarray(np.concatenate([im.transpose(2, 0, 1) for im in images], axis=0))


def periphery_stack(frames: Sequence[np.ndarray], size: Size = PERIPHERY_SIZE) -> np.ndarray:
    """(3*len, h, w) uint8: every frame (HxWx3 RGB) resized to the periphery, channels stacked."""
    return chw([vision.periphery(f, size) for f in frames])


def crop_frames(
    frames: Sequence[np.ndarray],
    gaze_norm: np.ndarray,
    fovea_size: Size = FOVEA_SIZE,
    crop_frame_size: Size | None = None,
) -> np.ndarray:
    """(3*len, h, w) uint8: each frame's fovea around its eye's normalised gaze (4,) or (2,).

    With ``crop_frame_size`` (the half-resolution ablation) the frames are resized to it first
    (``INTER_AREA``) and the gaze is mapped onto the resized frame. The pixel point is snapped to
    1/1000 px before the window is placed, so that a recorded pixel gaze that went through float32
    normalisation (the shards' ``gaze`` column) lands on the pixel export cropped around."""
    crops = []
    for eye, frame in enumerate(frames):
        if crop_frame_size is not None and (frame.shape[1], frame.shape[0]) != crop_frame_size:
            frame = cv2.resize(frame, crop_frame_size, interpolation=cv2.INTER_AREA)
        h, w = frame.shape[:2]
        point = np.round(
            vision.denormalize_gaze(np.asarray(gaze_norm)[2 * eye : 2 * eye + 2], (w, h)), 3
        )
        crops.append(vision.foveate(frame, (float(point[0]), float(point[1])), fovea_size))
    return chw(crops)
