"""From gaze samples and camera frames to what the networks see: the one rule every tool shares.

Export (vectorised over an episode's steps), the trainer's dataset, the evaluator (one step at a
time) and viz all call these functions; none keeps a copy. The primitives (the crop window, the
one crop, resize, gaze normalisation) are in :mod:`dualres.data.vision.image`, both eyes' gaze is a
:class:`~dualres.data.vision.gaze.StereoGaze`; this module composes them:

1. **Gaze usable at a step** (:func:`track_gaze`): a sample outside the frame counts as invalid
   (the caller may refuse it instead); an invalid sample (blink) holds the last valid one of
   that eye for at most ``max_hold`` steps; a longer gap, or one at the start, leaves the step
   without gaze (export drops it, viz draws no crop).
2. **Fovea window** (:func:`fovea_origins` for one eye, :func:`fovea_windows` for both):
   ``vision.fovea_origin`` per step, full-resolution pixels, shifted to stay inside the frame.
3. **Context window** (the same functions with ``margin``): the fovea window grown by ``margin``
   pixels on every side (shifted to stay inside the frame), so that the trainer can cut a fovea
   whose centre is displaced by up to ``margin`` pixels from the recorded gaze
   (:func:`fovea_from_context`). With no displacement the re-cut crop is byte-identical to the
   crop at the gaze.
4. **Half resolution** (:func:`crop_frames`): the frames are first resized to ``crop_frame_size``
   and the normalised gaze is mapped onto them, so the crop covers the same visual angle.

The crop path: a window corner from ``vision.fovea_origin`` (the one placement rule), then
``vision.crop`` (the one cut): export cuts each frame at its step's :func:`fovea_windows`, viz and
the evaluator with ``vision.foveate`` (the two together), the dataset from the context with
:func:`fovea_from_context`; :func:`chw` gives every input its channel order.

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
from .gaze import EYES, StereoGaze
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


def fovea_origins(
    xy: np.ndarray, frame_size: Size, size: Size = FOVEA_SIZE, margin: int = 0
) -> np.ndarray:
    """(N, 2) int32 top-left corners of the crop windows around one eye's gaze points (N, 2) px:
    the fovea's, or with ``margin`` its context window (the fovea grown by ``margin`` px per side,
    centred on the same gaze pixel, then shifted to stay in the frame)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    outer = context_size(size, margin)
    return np.array([vision.fovea_origin(p, frame_size, outer) for p in xy], np.int32).reshape(
        -1, 2
    )


def fovea_windows(
    gaze: StereoGaze, eyes: int = 2, size: Size = FOVEA_SIZE, margin: int = 0
) -> np.ndarray:
    """(N, eyes, 2) int32: each step's window corners (:func:`fovea_origins`) for the first
    ``eyes`` eyes (2, or 1 for the left camera alone), from a gaze of N steps."""
    corners = [fovea_origins(xy, gaze.frame_size, size, margin) for xy in gaze.eyes[:eyes]]
    return np.stack(corners, axis=1)


def context_size(size: Size, margin: int) -> Size:
    """(width, height) of the fovea window grown by ``margin`` px on every side."""
    return size[0] + 2 * margin, size[1] + 2 * margin


def recrop_origin(
    gaze_px: Sequence[float] | np.ndarray,
    frame_size: Size,
    context_origin: Sequence[int] | np.ndarray,
    margin: int,
    size: Size = FOVEA_SIZE,
) -> tuple[int, int]:
    """Top-left corner, in context pixels, of the fovea around ``gaze_px`` (one eye, full-res px).

    The window is the one :func:`vision.fovea_origin` gives for the point (inside the frame), then
    kept inside the context window whose corner is ``context_origin`` (a point farther than
    ``margin`` from the gaze the context was cut around is clipped to the context's edge).
    """
    x0, y0 = vision.fovea_origin(gaze_px, frame_size, size)
    cx, cy = int(context_origin[0]), int(context_origin[1])
    return min(max(x0 - cx, 0), 2 * margin), min(max(y0 - cy, 0), 2 * margin)


def fovea_from_context(
    context: np.ndarray,
    context_origins: np.ndarray,
    gaze: StereoGaze,
    margin: int,
    size: Size = FOVEA_SIZE,
) -> np.ndarray:
    """(3*eyes, h, w) uint8: each eye's fovea around ``gaze`` cut from its stored context.

    ``context`` is (3*eyes, h + 2 margin, w + 2 margin) (the shards' ``fovea_context``, channels
    of each eye in turn), ``context_origins`` (eyes, 2) or packed (2*eyes,) its corners in the
    frame (``fovea_context_origin_px``). At the recorded gaze the result is byte-identical to the
    fovea cut from the frame."""
    corners = np.asarray(context_origins).reshape(-1, 2)
    per_eye = context.reshape(len(corners), -1, *context.shape[1:])
    crops = [
        vision.crop(
            eye_context,
            recrop_origin(point, gaze.frame_size, corner, margin, size),
            size,
            channels_first=True,
        )
        for eye_context, corner, point in zip(per_eye, corners, gaze.eyes, strict=False)
    ]
    return np.ascontiguousarray(np.concatenate(crops))


def fovea_position(
    gaze: StereoGaze,
    size: Size = FOVEA_SIZE,
    context_origins: np.ndarray | None = None,
    margin: int = 0,
) -> np.ndarray:
    """(4,) float32: the centre of each eye's fovea window around ``gaze``, normalised to [-1, 1]
    of its image (``[lu, lv, ru, rv]``; a mono gaze repeats the left eye).

    Where the crop was cut, not where the gaze pointed: the window is the one
    :func:`fovea_from_context` cuts (``context_origins`` and ``margin`` given: kept inside the
    stored context) or ``vision.fovea_origin`` places in the frame (the evaluator's crop)."""
    centres = []
    corners = None if context_origins is None else np.asarray(context_origins).reshape(-1, 2)
    eyes = gaze.eyes if corners is None else gaze.eyes[: len(corners)]
    for i, point in enumerate(eyes):
        if corners is None:  # snapped to 1/1000 px as crop_frames does, so the two agree
            x0, y0 = vision.fovea_origin(np.round(point, 3), gaze.frame_size, size)
        else:
            dx, dy = recrop_origin(point, gaze.frame_size, corners[i], margin, size)
            x0, y0 = int(corners[i][0]) + dx, int(corners[i][1]) + dy
        centres.append(
            vision.normalize_gaze(np.array([x0 + size[0] / 2, y0 + size[1] / 2]), gaze.frame_size)
        )
    if len(centres) == 1:
        centres.append(centres[0])
    return np.concatenate(centres).astype(np.float32)


def chw(
    images: Sequence[np.ndarray], *, from_bgr: bool = False, out: np.ndarray | None = None
) -> np.ndarray:
    """HxWx3 images -> one (3*len, H, W) uint8 array, the images' channels in order (RGB; each
    image's channels reversed from OpenCV's BGR with ``from_bgr``), written into ``out`` if given.
    The networks' channel order, for every input."""
    planes = [im.transpose(2, 0, 1) for im in images]
    if from_bgr:
        planes = [p[::-1] for p in planes]
    if out is not None:
        return np.concatenate(planes, axis=0, out=out)
    return np.ascontiguousarray(np.concatenate(planes, axis=0))


def hwc(stack: np.ndarray) -> list[np.ndarray]:
    """The inverse of :func:`chw`: a (3*k, H, W) array -> k HxWx3 views, in order (RGB)."""
    return [stack[c : c + 3].transpose(1, 2, 0) for c in range(0, stack.shape[0], 3)]


def periphery_stack(frames: Sequence[np.ndarray], size: Size = PERIPHERY_SIZE) -> np.ndarray:
    """(3*len, h, w) uint8: every frame (HxWx3 RGB) resized to the periphery, channels stacked."""
    return chw([vision.periphery(f, size) for f in frames])


def crop_frames(
    frames: Sequence[np.ndarray],
    gaze_norm: Sequence[float] | np.ndarray,
    fovea_size: Size = FOVEA_SIZE,
    crop_frame_size: Size | None = None,
) -> np.ndarray:
    """(3*len, h, w) uint8: each frame's fovea around its eye's normalised gaze, packed (4,)
    ``[lu, lv, ru, rv]`` (frames: the left, or the left and the right).

    With ``crop_frame_size`` (the half-resolution ablation) the frames are resized to it first
    (``INTER_AREA``) and the gaze is mapped onto the resized frame. The pixel point is snapped to
    1/1000 px before the window is placed, so that a recorded pixel gaze that went through float32
    normalisation (the shards' ``gaze`` column) lands on the pixel export cropped around."""
    crops = []
    for eye, frame in zip(EYES, frames, strict=False):
        if crop_frame_size is not None and (frame.shape[1], frame.shape[0]) != crop_frame_size:
            frame = cv2.resize(frame, crop_frame_size, interpolation=cv2.INTER_AREA)
        h, w = frame.shape[:2]
        point = np.round(StereoGaze.from_normalised(gaze_norm, (w, h)).eye(eye), 3)
        crops.append(vision.foveate(frame, point, fovea_size))
    return chw(crops)
