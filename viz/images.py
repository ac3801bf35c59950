"""Camera frames and the networks' inputs of one episode.

Frames are the log's JPEG bytes, passed through as ``EncodedImage`` in batches (never decoded
and re-encoded). The networks' inputs — ``dualres.data.vision.image.foveate`` (142x120 around the gaze)
and ``periphery`` (128x72), exactly as export computes them — need a decode per eye, so they are
computed on every ``network_stride``-th step only, and stored as lossless PNG.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import cv2
import numpy as np
import rerun as rr

from dualres.data.records import EncodedImage
from dualres.data.shards.columns import FOVEA_SIZE
from dualres.data.vision import image as vision

from . import blueprint as bp
from ._steps import fovea_track, set_time
from .sources import EpisodeSource

IMAGE_BATCH_STEPS = 32  # frames sent per send_columns call


def _send_encoded(rec: rr.RecordingStream, eye: str, batch: list[tuple[int, EncodedImage]]) -> None:
    if not batch:
        return
    rec.send_columns(
        bp.eye_path(bp.IMAGE, eye),
        indexes=[
            rr.TimeColumn(bp.STEP, sequence=[step for step, _ in batch]),
            rr.TimeColumn(
                bp.LOG_TIME,
                timestamp=np.asarray([im.log_time_ns for _, im in batch], "datetime64[ns]"),
            ),
        ],
        columns=rr.EncodedImage.columns(
            blob=[im.data for _, im in batch],
            media_type=[_media_type(im) for _, im in batch],
        ),
    )
    batch.clear()


def _media_type(image: EncodedImage) -> str:
    return "image/png" if image.format == "png" else "image/jpeg"


def log_images(
    rec: rr.RecordingStream,
    source: EpisodeSource,
    *,
    network_stride: int,
    progress: Callable[[int], None] | None,
) -> None:
    """Camera frames as stored (JPEG bytes, sent in batches), and the networks' inputs on every
    ``network_stride``-th step (each needs a decode per eye)."""
    ep = source.episode
    batches: dict[str, list[tuple[int, EncodedImage]]] = {eye: [] for eye in ep.cameras}
    warned = False
    with ep.frames() as frames:
        for step, images in frames.iter_cameras():  # a one-camera log: the left frame alone
            for eye, image in zip(ep.cameras, images, strict=True):
                if image.format in ("jpeg", "jpg", "png"):
                    batches[eye].append((step, image))
                else:  # a raw frame: there is nothing to pass through
                    set_time(rec, step, image.log_time_ns)
                    rec.log(bp.eye_path(bp.IMAGE, eye), rr.Image(image.decode()))
                if len(batches[eye]) >= IMAGE_BATCH_STEPS:
                    _send_encoded(rec, eye, batches[eye])
            if network_stride > 0 and step % network_stride == 0:
                try:
                    _log_network_inputs(rec, source, step, images)
                except ValueError as exc:
                    if not warned:
                        print(
                            f"dualres-viz: warning: {ep.path}: step {step}: {exc}", file=sys.stderr
                        )
                        warned = True
            if progress is not None:
                progress(1)
    for eye in ep.cameras:
        _send_encoded(rec, eye, batches[eye])


def _png(rgb: np.ndarray) -> rr.EncodedImage:
    """Lossless PNG of a network input: the exact pixels, at ~1/2 (camera) to 1/8 (sim) the size."""
    ok, data = cv2.imencode(
        ".png", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    if not ok:
        raise ValueError(f"PNG encoding failed for an image of shape {rgb.shape}")
    return rr.EncodedImage(contents=data.tobytes(), media_type="image/png")


def _log_network_inputs(
    rec: rr.RecordingStream,
    source: EpisodeSource,
    step: int,
    images: tuple[EncodedImage, ...],
) -> None:
    """The networks' inputs of each camera's frame (``images``, in ``Episode.cameras`` order)."""
    set_time(rec, step, int(source.episode.t_ns[step]))
    for eye, image in zip(source.episode.cameras, images, strict=True):
        frame = image.decode()
        rec.log(bp.eye_path(bp.PERIPHERY, eye), _png(vision.periphery(frame)))
        h, w = frame.shape[:2]
        track = fovea_track(source.fovea_gaze(eye), (w, h))
        if track is None:
            continue
        if track.usable[step]:
            crop = vision.foveate(frame, track.xy[step], FOVEA_SIZE)
            rec.log(bp.eye_path(bp.FOVEA_CROP, eye), _png(crop))
        else:  # no gaze at this step: no crop (rather than a stale one)
            rec.log(bp.eye_path(bp.FOVEA_CROP, eye), rr.Clear(recursive=False))
