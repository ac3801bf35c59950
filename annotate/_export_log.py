"""The per-log export function: one annotated log -> the shards of one episode.

Per step ``t`` of an episode (the step grid of :func:`dualres.data.episode.load_episode`):

- action = end-effector delta from ``t`` to ``t+1`` in the base frame: position (m) and the
  rotation vector of ``R(t+1) R(t)^-1`` (rad) (:func:`dualres.data.segmentation.pose_delta_actions`).
  The last step has no action and is dropped; so is a step without a pose or gripper command.
- gaze: an invalid sample (blink) holds the last valid gaze of that eye for at most
  ``max_gaze_hold_steps`` steps (``gaze_held`` marks it); a longer gap, or one at the start of the
  episode, drops the step. Gaze outside the frame is an error (``gaze_outside="error"``) or is
  treated like a blink (``"invalid"``).
- failure steps are kept and marked (``is_failure``): the trainer leaves them out of the policy
  targets and the recovery classifier learns from them.
Every dropped step is counted by reason. Run through :func:`dualres.annotate.export.run_export`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dualres.data import freshness, vision
from dualres.data import network_input as ni
from dualres.data import sample_schema as S
from dualres.data import shards as sh
from dualres.data.annotation import Annotation
from dualres.data.episode import Episode, load_episode
from dualres.data.errors import ContractError, UsageError
from dualres.data.segmentation import pose_delta_actions
from dualres.data.sidecar import read_sidecar
from dualres.data.topic_map import TopicMap

GAZE_OUTSIDE = ("error", "invalid")
DONE_DIR = "done"  # in the partial export: one EpisodeResult per finished episode (resume)


@dataclass(frozen=True)
class ExportConfig:
    """What shapes the shards; saved in the manifest. Defaults follow the paper."""

    variant: str = "dual"  # dual | periphery | full | half | mono (see shards.VARIANTS)
    val_fraction: float = 0.1  # share of episodes in the validation split (paper: 148 of 1861)
    seed: int = 0  # seed of the episode split
    max_gaze_hold_steps: int = (
        ni.MAX_GAZE_HOLD_STEPS
    )  # a blink holds the last valid gaze this many steps at most
    gaze_outside: str = "error"  # gaze outside the frame: "error" refuses, "invalid" = a blink
    max_shard_bytes: int = 256 * 1024 * 1024  # a shard file stays below this (one batch at least)
    batch_bytes: int = 8 * 1024 * 1024  # bytes per Arrow record batch (the writer's buffer)
    reduced_decode: bool = False  # variants without a fovea: JPEG DCT-scaled decode, then resize
    fovea_margin_px: int = 0  # > 0: keep the fovea plus this many px around it, for re-cropping

    def __post_init__(self) -> None:
        sh.variant(self.variant)
        if not 0.0 <= self.val_fraction < 1.0:
            raise UsageError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_gaze_hold_steps < 0:
            raise UsageError(f"max_gaze_hold_steps must be >= 0, got {self.max_gaze_hold_steps}")
        if self.gaze_outside not in GAZE_OUTSIDE:
            raise UsageError(
                f"gaze_outside must be one of {GAZE_OUTSIDE}, got {self.gaze_outside!r}"
            )
        if self.fovea_margin_px < 0:
            raise UsageError(f"fovea_margin_px must be >= 0, got {self.fovea_margin_px}")
        if self.max_shard_bytes < 1 << 20:
            raise UsageError(f"max_shard_bytes must be at least 1 MiB, got {self.max_shard_bytes}")

    def shard_params(self) -> dict[str, Any]:
        """The fields that change shard contents (the split is decided at the end)."""
        params = asdict(self)
        params.pop("val_fraction")
        params.pop("seed")
        return params


@dataclass(frozen=True)
class LogTask:
    """Everything one export task needs (picklable, for process pools and Ray)."""

    log: str
    sidecar: str
    episode: str
    episode_index: int
    root: str  # the partial export directory the task writes into
    config: ExportConfig
    topic_map: TopicMap | None = None


@dataclass
class EpisodeResult:
    """What one task wrote (also saved as ``done/<episode>.json`` for resuming: :func:`write_done`,
    :func:`reusable_results`)."""

    episode: str
    episode_index: int
    log: str
    log_sha256: str
    sidecar: str
    sidecar_sha256: str
    source_key: dict[str, Any]
    steps: int
    rows: int
    frame_size: list[int]
    dropped: dict[str, int]
    gaze_held_steps: int
    gaze_outside_steps: int  # gaze samples outside the frame treated as blinks
    label_counts: dict[str, int]
    shards: list[dict[str, Any]]
    action_stats: dict[str, dict[str, Any]]  # group -> {count, sum[6], sumsq[6]}
    speed_threshold: float
    threshold_rule: str
    gmm: dict[str, Any] | None
    seed: int | None = None  # the simulator seed from the log's metadata, if any
    seconds: float = 0.0  # wall clock of the task
    cpu_seconds: float = 0.0  # CPU time of the task's process

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def write_done(root: Path, result: EpisodeResult) -> None:
    """Record a finished episode in ``root/done/`` (not fsynced: a lost record redoes the
    episode)."""
    done = root / DONE_DIR
    done.mkdir(exist_ok=True)
    sh.write_json_atomic(done / f"{result.episode}.json", result.to_json(), fsync=False)


def reusable_results(root: Path, keys: dict[str, dict[str, Any]]) -> dict[str, EpisodeResult]:
    """The finished episodes under ``root/done/`` that an export of the sources ``keys`` (log
    path -> :func:`source_key`) can reuse, by log path: the record's source key is current
    (:func:`dualres.data.freshness.is_current`) and every shard it lists is there, at the size
    it recorded."""
    reusable: dict[str, EpisodeResult] = {}
    for path in sorted((root / DONE_DIR).glob("*.json")):
        result = EpisodeResult(**json.loads(path.read_text()))
        log = result.source_key["log"]
        if freshness.is_current(result.source_key, keys.get(log)) and all(
            (root / s["path"]).is_file() and (root / s["path"]).stat().st_size == s["bytes"]
            for s in result.shards
        ):
            reusable[log] = result
    return reusable


# -- checks -----------------------------------------------------------------------------------
def source_key(log: Path, sidecar: Path) -> dict[str, Any]:
    """Cheap identity of the inputs (path, size, mtime) used for "up to date" and resuming."""
    key: dict[str, Any] = {}
    for name, path in (("log", log), ("sidecar", sidecar)):
        size, mtime_ns = freshness.stamp(path)
        key[name] = str(path.resolve())
        key[f"{name}_bytes"] = size
        key[f"{name}_mtime_ns"] = mtime_ns
    return key


def check_annotation(
    annotation: Annotation, episode: Episode, log: Path, sidecar: Path, log_sha256: str
) -> None:
    """Refuse a sidecar that was made from another version of the log."""
    if annotation.source_sha256 and annotation.source_sha256 != log_sha256:
        raise ContractError(
            f"{sidecar}: stale annotation: made from a log with sha256 "
            f"{annotation.source_sha256[:12]}..., but {log} now has sha256 {log_sha256[:12]}...; "
            f"re-run `dualres-annotate {log}`"
        )
    if len(annotation) != len(episode) or not np.array_equal(annotation.t_ns, episode.t_ns):
        raise ContractError(
            f"{sidecar}: {len(annotation)} annotated steps do not match the {len(episode)} steps "
            f"of {log} (stale or from another log); re-run `dualres-annotate {log}`"
        )


# -- the per-log function ---------------------------------------------------------------------
class _Batch:
    """Preallocated numpy buffers for one record batch of rows."""

    def __init__(self, v: sh.Variant, rows: int) -> None:
        self.v = v
        self.rows = rows
        self.images = {
            name: np.empty((rows, *v.image_shape(name)), np.uint8) for name, _ in v.images
        }
        self.jpeg: dict[str, list[bytes]] = {name: [] for name in sh.FULL_JPEG} if v.jpeg else {}
        self.index: list[int] = []  # step of each row

    def __len__(self) -> int:
        return len(self.index)


def _decode(image: Any, reduce: int = 1) -> tuple[np.ndarray, bool]:
    """(HxWx3 array, is_bgr). JPEG/PNG decode with OpenCV straight to BGR (no colour copy);
    ``reduce`` > 1 decodes a JPEG at 1/reduce size (libjpeg DCT scaling)."""
    if image.format in ("jpeg", "jpg"):
        return vision.decode_jpeg(image.data, reduce, bgr=True), True
    if image.format == "png":
        return vision.decode_jpeg(image.data, bgr=True), True
    return image.decode(), False


def export_log(task: LogTask) -> EpisodeResult:
    """Export one log into shards under ``task.root``; returns what was written."""
    started, cpu_started = time.perf_counter(), time.process_time()
    cfg = task.config
    v = sh.variant(cfg.variant).with_fovea_margin(cfg.fovea_margin_px)
    log, sidecar = Path(task.log), Path(task.sidecar)
    key = source_key(log, sidecar)
    log_sha = freshness.source_hash(log).sha256
    sidecar_sha = freshness.source_hash(sidecar).sha256
    annotation = read_sidecar(sidecar)
    episode = load_episode(log, task.topic_map)
    check_annotation(annotation, episode, log, sidecar, log_sha)

    n = len(episode)
    dropped = {"last_step": 1 if n else 0, "no_pose": 0, "no_gripper": 0, "gaze_invalid": 0}
    outside_steps = 0
    keep = np.zeros(n, bool)
    keep[:-1] = True
    act_full = pose_delta_actions(episode.ee_position, episode.ee_orientation)
    proprio = np.hstack([episode.ee_position, episode.ee_orientation]).astype(np.float32)
    no_pose = keep & ~(np.isfinite(act_full).all(axis=1) & np.isfinite(proprio).all(axis=1))
    dropped["no_pose"] = int(no_pose.sum())
    keep &= ~no_pose
    no_grip = keep & ~np.isfinite(episode.gripper_command)
    dropped["no_gripper"] = int(no_grip.sum())
    keep &= ~no_grip

    frame_size = episode.image_size
    frames = episode.frames()
    try:
        if frame_size is None and n:
            first = _decode(frames.encoded(0)[0])[0]
            frame_size = (int(first.shape[1]), int(first.shape[0]))
        frame_size = frame_size or (S.FULL_SIZE[0], S.FULL_SIZE[1])

        # gaze: outside the frame, blinks held for a bounded time (only the eyes the variant uses)
        gaze_px = np.full((n, 4), math.nan)
        held_any = np.zeros(n, bool)
        usable_all = np.ones(n, bool)
        eyes = (
            (episode.gaze_left, episode.gaze_left_valid),
            (episode.gaze_right, episode.gaze_right_valid),
        )
        for eye, (xy, raw_valid) in enumerate(eyes):
            used = eye < len(v.cameras)
            track = ni.track_gaze(xy, raw_valid, frame_size, cfg.max_gaze_hold_steps)
            if used and track.outside.any():
                t = int(np.flatnonzero(track.outside)[0])
                if cfg.gaze_outside == "error":
                    raise ContractError(
                        f"{log}: {('left', 'right')[eye]} gaze ({xy[t, 0]:.1f}, {xy[t, 1]:.1f}) px "
                        f"is outside the {frame_size[0]}x{frame_size[1]} frame at step {t} "
                        f"(t={int(episode.t_ns[t])} ns; {int(track.outside.sum())} such steps); "
                        "fix the gaze calibration, or pass --gaze-outside invalid to treat them "
                        "as blinks"
                    )
                outside_steps += int((track.outside & keep).sum())
            gaze_px[:, 2 * eye : 2 * eye + 2] = track.xy
            if used:
                usable_all &= track.usable
                held_any |= track.held
        bad_gaze = keep & ~usable_all
        dropped["gaze_invalid"] = int(bad_gaze.sum())
        keep &= ~bad_gaze

        origins = np.zeros((n, 4), np.int32)  # fovea windows, full-resolution px
        context = np.zeros((n, 4), np.int32)  # context windows (fovea + margin)
        if v.has_fovea:
            kept_steps = np.flatnonzero(keep)
            for eye in range(len(v.cameras)):
                xy = gaze_px[kept_steps, 2 * eye : 2 * eye + 2]
                origins[kept_steps, 2 * eye : 2 * eye + 2] = ni.fovea_origins(xy, frame_size)
                if v.fovea_margin:
                    context[kept_steps, 2 * eye : 2 * eye + 2] = ni.context_origins(
                        xy, frame_size, S.FOVEA_SIZE, v.fovea_margin
                    )
        gaze_norm = np.hstack(
            [
                vision.normalize_gaze(gaze_px[:, :2], frame_size),
                vision.normalize_gaze(gaze_px[:, 2:], frame_size),
            ]
        )

        # stream the frames once, in step order
        schema = sh.arrow_schema(v)
        row_bytes = sum(int(np.prod(v.image_shape(c))) for c, _ in v.images) or 200_000
        rows_per_batch = max(1, cfg.batch_bytes // row_bytes)
        writer = sh.ShardWriter(Path(task.root), task.episode, schema, cfg.max_shard_bytes)
        scalars = {
            S.ACTION: act_full.astype(np.float32),
            S.GRIPPER: episode.gripper_command,
            S.GAZE: gaze_norm,
            S.GAZE_PX: gaze_px.astype(np.float32),
            S.PROPRIO: proprio,
            S.IS_FAST: annotation.is_fast,
            S.IS_FAILURE: annotation.is_failure,
            S.IS_RECOVERY: annotation.is_recovery,
            S.RECOVERY_STEPS_LEFT: annotation.recovery_steps_left,
            S.STEP: np.arange(n),
            S.LOG_TIME_NS: episode.t_ns,
            sh.GAZE_HELD: held_any,
            sh.FOVEA_ORIGIN: origins[:, : 2 * len(v.cameras)],
        }
        if v.fovea_margin:
            scalars[sh.FOVEA_CONTEXT_ORIGIN] = context[:, : 2 * len(v.cameras)]
        batch = _Batch(v, rows_per_batch)
        reduce = 1
        if cfg.reduced_decode and not v.has_fovea and v.images:
            reduce = vision.reduction_for(frame_size, max((size for _, size in v.images)))
        try:
            for step, left, right in frames.iter_encoded():
                if not keep[step]:
                    continue
                _add_row(
                    batch,
                    step,
                    (left, right)[: len(v.cameras)],
                    {S.FOVEA: origins[step], sh.FOVEA_CONTEXT: context[step]},
                    frame_size,
                    log,
                    reduce,
                )
                if len(batch) == batch.rows:
                    writer.write(_to_record_batch(batch, schema, scalars, task))
                    batch = _Batch(v, rows_per_batch)
            if len(batch):
                writer.write(_to_record_batch(batch, schema, scalars, task))
            shard_infos = writer.close()
        except BaseException:
            writer.abort()
            raise
    finally:
        frames.close()

    rows = sum(s.rows for s in shard_infos)
    missing_frames = int(keep.sum()) - rows
    if missing_frames:
        dropped["no_frame"] = missing_frames
    kept = keep.copy()
    result = EpisodeResult(
        episode=task.episode,
        episode_index=task.episode_index,
        log=str(log),
        log_sha256=log_sha,
        sidecar=str(sidecar),
        sidecar_sha256=sidecar_sha,
        source_key=key,
        steps=n,
        rows=rows,
        frame_size=[int(frame_size[0]), int(frame_size[1])],
        dropped=dropped,
        gaze_held_steps=int((held_any & kept).sum()),
        gaze_outside_steps=outside_steps,
        label_counts={
            "fast": int((annotation.is_fast & kept).sum()),
            "failure": int((annotation.is_failure & kept).sum()),
            "recovery": int((annotation.is_recovery & kept).sum()),
        },
        shards=[s.to_json() for s in shard_infos],
        action_stats=_action_stats(act_full, annotation, kept),
        speed_threshold=float(annotation.threshold),
        threshold_rule=annotation.threshold_rule,
        gmm=asdict(annotation.gmm) if annotation.gmm is not None else None,
        seed=episode.metadata.seed,
        seconds=time.perf_counter() - started,
        cpu_seconds=time.process_time() - cpu_started,
    )
    write_done(Path(task.root), result)
    return result


def _add_row(
    batch: _Batch,
    step: int,
    images: Sequence[Any],
    origins: dict[str, np.ndarray],
    frame_size: tuple[int, int],
    log: Path,
    reduce: int = 1,
) -> None:
    k = len(batch)
    v = batch.v
    for cam, image in enumerate(images):
        if v.jpeg:
            data = image.data if image.format in ("jpeg", "jpg") else _reencode(image)
            batch.jpeg[sh.FULL_JPEG[cam]].append(data)
            continue
        try:
            frame, is_bgr = _decode(image, reduce)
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
        channels = slice(3 * cam, 3 * cam + 3)
        for name, size in v.images:
            if name in origins:  # the fovea, or the fovea with its context
                small = ni.crop(frame, origins[name][2 * cam : 2 * cam + 2], size)
            else:
                small = vision.periphery(frame, size)
            batch.images[name][k, channels] = vision.to_chw(small, from_bgr=is_bgr)
    batch.index.append(step)


def _reencode(image: Any) -> bytes:
    from dualres.data.writer import encode_jpeg

    return encode_jpeg(image.decode())


def _to_record_batch(
    batch: _Batch, schema: Any, scalars: dict[str, np.ndarray], task: LogTask
) -> Any:
    idx = np.asarray(batch.index, np.int64)
    k = idx.size
    columns: dict[str, Any] = {name: arr[:k] for name, arr in batch.images.items()}
    columns.update(batch.jpeg)
    for name, arr in scalars.items():
        columns[name] = np.asarray(arr)[idx]
    columns[S.EPISODE] = [task.episode] * k
    columns[S.EPISODE_INDEX] = np.full(k, task.episode_index, np.int32)
    return sh.record_batch(schema, columns)


def _action_stats(act: np.ndarray, annotation: Annotation, kept: np.ndarray) -> dict[str, Any]:
    policy = kept & ~annotation.is_failure
    groups = {
        "fast": policy & annotation.is_fast & ~annotation.is_recovery,
        "slow": policy & ~annotation.is_fast & ~annotation.is_recovery,
        "recovery": policy & annotation.is_recovery,
    }
    out = {}
    for name, mask in groups.items():
        a = act[mask].astype(np.float64)
        out[name] = {
            "count": int(mask.sum()),
            "sum": a.sum(axis=0).tolist(),
            "sumsq": (a * a).sum(axis=0).tolist(),
        }
    return out
