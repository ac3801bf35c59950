"""Streaming a log's kept steps into shards: decode each frame once, crop the fovea (and its
context) at the precomputed windows, resize the periphery, and write record batches.

:func:`write_shards` is called by :func:`dualres.export._log.export_log` with the steps,
windows and per-step columns it worked out; the crops are :mod:`dualres.data.vision.network_input`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from dualres.data.errors import ContractError
from dualres.data.io.episode import StereoFrames
from dualres.data.records import EncodedImage
from dualres.data.shards import columns as S
from dualres.data.shards import files as sh
from dualres.data.shards import variants
from dualres.data.shards.manifest import ShardInfo
from dualres.data.vision import image as vision
from dualres.data.vision import network_input as ni

from .config import LogTask


class _Batch:
    """Preallocated numpy buffers for one record batch of rows."""

    def __init__(self, v: variants.Variant, rows: int) -> None:
        self.v = v
        self.rows = rows
        self.images = {
            name: np.empty((rows, *v.image_shape(name)), np.uint8) for name, _ in v.images
        }
        self.jpeg: dict[str, list[bytes]] = {name: [] for name in S.FULL_JPEG} if v.jpeg else {}
        self.index: list[int] = []  # step of each row

    def __len__(self) -> int:
        return len(self.index)

    def camera(self, name: str, cam: int) -> np.ndarray:
        """(3, h, w): the channels of camera ``cam`` of the row being added to column ``name``."""
        row: np.ndarray = self.images[name][len(self)]
        camera: np.ndarray = row.reshape(len(self.v.cameras), 3, *row.shape[1:])[cam]
        return camera


def decode(image: EncodedImage, reduce: int = 1) -> tuple[np.ndarray, bool]:
    """(HxWx3 array, is_bgr). JPEG/PNG decode with OpenCV straight to BGR (no colour copy);
    ``reduce`` > 1 decodes a JPEG at 1/reduce size (libjpeg DCT scaling)."""
    if image.format in ("jpeg", "jpg"):
        return vision.decode_jpeg(image.data, reduce, bgr=True), True
    if image.format == "png":
        return vision.decode_jpeg(image.data, bgr=True), True
    return image.decode(), False


def write_shards(  # the frames are streamed once, in step order
    task: LogTask,
    v: variants.Variant,
    frames: StereoFrames,
    keep: np.ndarray,
    windows: dict[str, np.ndarray],
    scalars: dict[str, np.ndarray],
    *,
    frame_size: tuple[int, int],
    log: Path,
) -> list[ShardInfo]:
    """Crop, resize and write the kept steps' frames with their columns; the shards written."""
    variants.require_cameras(v, frames.episode.cameras, log)
    cfg = task.config
    schema = variants.arrow_schema(v)
    row_bytes = sum(int(np.prod(v.image_shape(c))) for c, _ in v.images) or 200_000
    rows_per_batch = max(1, cfg.batch_bytes // row_bytes)
    writer = sh.ShardWriter(Path(task.root), task.episode, schema, cfg.max_shard_bytes)
    batch = _Batch(v, rows_per_batch)
    reduce = 1
    if cfg.reduced_decode and not v.has_fovea and v.images:
        reduce = vision.reduction_for(frame_size, max((size for _, size in v.images)))
    try:
        for step, frames_of_step in frames.iter_cameras():  # a one-camera log's: the left one
            if not keep[step]:
                continue
            origins = {name: w[step] for name, w in windows.items()}  # (cameras, 2) each
            images = frames_of_step[: len(v.cameras)]
            _add_row(batch, step, images, origins, frame_size=frame_size, log=log, reduce=reduce)
            if len(batch) == batch.rows:
                writer.write(_to_record_batch(batch, schema, scalars, task))
                batch = _Batch(v, rows_per_batch)
        if len(batch):
            writer.write(_to_record_batch(batch, schema, scalars, task))
        return writer.close()
    except BaseException:
        writer.abort()
        raise


def _add_row(
    batch: _Batch,
    step: int,
    images: Sequence[EncodedImage],
    origins: dict[str, np.ndarray],
    *,
    frame_size: tuple[int, int],
    log: Path,
    reduce: int = 1,
) -> None:
    v = batch.v
    for cam, image in enumerate(images):
        if v.jpeg:
            data = image.data if image.format in ("jpeg", "jpg") else _reencode(image)
            batch.jpeg[S.FULL_JPEG[cam]].append(data)
            continue
        try:
            frame, is_bgr = decode(image, reduce)
        except ValueError as exc:
            raise ContractError(
                f"{log}: step {step} (t={image.log_time_ns} ns): {exc} "
                "(corrupt frame); drop it or re-export it from the recorder"
            ) from exc
        expected = (
            tuple(-(-side // reduce) for side in frame_size)
            if reduce > 1 and (image.format in ("jpeg", "jpg"))
            else tuple(frame_size)
        )
        if (frame.shape[1], frame.shape[0]) != expected:
            raise ContractError(
                f"{log}: step {step} (t={image.log_time_ns} ns): frame is "
                f"{frame.shape[1]}x{frame.shape[0]}, expected {frame_size[0]}x{frame_size[1]} "
                "(the calibration's size)"
            )
        for name, size in v.images:
            if name in origins:  # the fovea, or the fovea with its context
                small = vision.crop(frame, origins[name][cam], size)
            else:
                small = vision.periphery(frame, size)
            ni.chw([small], from_bgr=is_bgr, out=batch.camera(name, cam))
    batch.index.append(step)


def _reencode(image: EncodedImage) -> bytes:
    from dualres.data.io.writer import encode_jpeg

    return encode_jpeg(image.decode())


def _to_record_batch(
    batch: _Batch, schema: pa.Schema, scalars: dict[str, np.ndarray], task: LogTask
) -> pa.RecordBatch:
    idx = np.asarray(batch.index, np.int64)
    k = idx.size
    columns: dict[str, sh.ColumnValues] = {name: arr[:k] for name, arr in batch.images.items()}
    columns.update(batch.jpeg)
    for name, arr in scalars.items():
        columns[name] = np.asarray(arr)[idx]
    columns[S.EPISODE] = [task.episode] * k
    columns[S.EPISODE_INDEX] = np.full(k, task.episode_index, np.int32)
    return sh.record_batch(schema, columns)
