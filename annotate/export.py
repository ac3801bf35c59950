"""Export annotated logs to training shards: one function per log, run by a pool or by Ray.

:func:`export_log` turns one log and its annotation sidecar into the shards of one episode and
returns an :class:`EpisodeResult`; :func:`run_export` checks every input first, runs the per-log
function over a local process pool (``jobs``) or Ray (``engine="ray"``), then gathers the results
into ``manifest.json`` and publishes the export atomically (see :mod:`dualres_data.shards`).

Per step ``t`` of an episode (the step grid of :func:`dualres_data.episode.load_episode`):

- action = end-effector delta from ``t`` to ``t+1`` in the base frame: position (m) and the
  rotation vector of ``R(t+1) R(t)^-1`` (rad). The last step has no action and is dropped.
- gaze: an invalid sample (blink) holds the last valid gaze of that eye for at most
  ``max_gaze_hold_steps`` steps (``gaze_held`` marks it); a longer gap, or one at the start of the
  episode, drops the step. Gaze outside the frame is an error (``gaze_outside="error"``) or is
  treated like a blink (``"invalid"``).
- failure steps are kept and marked (``is_failure``): the trainer leaves them out of the policy
  targets and the recovery classifier learns from them.
Every dropped step is counted by reason in the manifest.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from dualres_data import __version__
from dualres_data import sample_schema as S
from dualres_data import shards as sh
from dualres_data import vision
from dualres_data.annotation import Annotation
from dualres_data.episode import Episode, load_episode
from dualres_data.errors import ContractError, DualresError, UsageError
from dualres_data.segmentation import pose_delta_actions
from dualres_data.topic_map import TopicMap

ENGINES = ("local", "ray")
GAZE_OUTSIDE = ("error", "invalid")
ACTION_GROUPS = ("fast", "slow", "recovery")  # policy targets (failure steps excluded)


@dataclass(frozen=True)
class ExportConfig:
    """What shapes the shards; saved in the manifest. Defaults follow the paper."""

    variant: str = "dual"  # dual | periphery | full | half | mono (see shards.VARIANTS)
    val_fraction: float = 0.1  # share of episodes in the validation split (paper: 148 of 1861)
    seed: int = 0  # seed of the episode split
    max_gaze_hold_steps: int = 3  # a blink holds the last valid gaze this many steps at most
    gaze_outside: str = "error"  # gaze outside the frame: "error" refuses, "invalid" = a blink
    max_shard_bytes: int = 256 * 1024 * 1024  # a shard file stays below this (one batch at least)
    batch_bytes: int = 8 * 1024 * 1024  # bytes per Arrow record batch (the writer's buffer)

    def __post_init__(self) -> None:
        sh.variant(self.variant)
        if not 0.0 <= self.val_fraction < 1.0:
            raise UsageError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_gaze_hold_steps < 0:
            raise UsageError(f"max_gaze_hold_steps must be >= 0, got {self.max_gaze_hold_steps}")
        if self.gaze_outside not in GAZE_OUTSIDE:
            raise UsageError(f"gaze_outside must be one of {GAZE_OUTSIDE}, got "
                             f"{self.gaze_outside!r}")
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
    """What one task wrote (also saved as ``done/<episode>.json`` for resuming)."""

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
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


# -- checks -----------------------------------------------------------------------------------
def source_key(log: Path, sidecar: Path) -> dict[str, Any]:
    """Cheap identity of the inputs (path, size, mtime) used for "up to date" and resuming."""
    key: dict[str, Any] = {}
    for name, path in (("log", log), ("sidecar", sidecar)):
        st = path.stat()
        key[name] = str(path.resolve())
        key[f"{name}_bytes"] = st.st_size
        key[f"{name}_mtime_ns"] = st.st_mtime_ns
    return key


def check_annotation(annotation: Annotation, episode: Episode, log: Path, sidecar: Path,
                     log_sha256: str) -> None:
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


def hold_gaze(xy: np.ndarray, valid: np.ndarray, max_hold: int) -> tuple[np.ndarray, np.ndarray,
                                                                          np.ndarray]:
    """Fill invalid gaze with the last valid sample for at most ``max_hold`` steps.

    Returns (gaze (N, 2) px, usable (N,) bool, held (N,) bool). A step is unusable when its gaze
    is invalid and the last valid sample is more than ``max_hold`` steps back (or there is none).
    """
    out = xy.copy()
    usable = valid.copy()
    held = np.zeros(valid.shape, bool)
    last = -1
    for t in range(valid.size):
        if valid[t]:
            last = t
        elif last >= 0 and t - last <= max_hold:
            out[t] = xy[last]
            usable[t] = True
            held[t] = True
    return out, usable, held


def _gaze_inside(xy: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return (xy[:, 0] >= 0) & (xy[:, 0] < size[0]) & (xy[:, 1] >= 0) & (xy[:, 1] < size[1])


# -- the per-log function ---------------------------------------------------------------------
class _Batch:
    """Preallocated numpy buffers for one record batch of rows."""

    def __init__(self, v: sh.Variant, rows: int) -> None:
        self.v = v
        self.rows = rows
        self.images = {name: np.empty((rows, *v.image_shape(name)), np.uint8)
                       for name, _ in v.images}
        self.jpeg: dict[str, list[bytes]] = {name: [] for name in sh.FULL_JPEG} if v.jpeg else {}
        self.index: list[int] = []  # step of each row

    def __len__(self) -> int:
        return len(self.index)


def _decode(image: Any) -> tuple[np.ndarray, bool]:
    """(HxWx3 array, is_bgr). JPEG/PNG decode with OpenCV straight to BGR (no colour copy)."""
    if image.format in ("jpeg", "jpg", "png"):
        return vision.decode_jpeg(image.data, bgr=True), True
    return image.decode(), False


def export_log(task: LogTask) -> EpisodeResult:
    """Export one log into shards under ``task.root``; returns what was written."""
    from dualres_data.sidecar import read_sidecar, sha256_file  # written by the annotate helper

    started = time.perf_counter()
    cfg, v = task.config, sh.variant(task.config.variant)
    log, sidecar = Path(task.log), Path(task.sidecar)
    key = source_key(log, sidecar)
    log_sha = sha256_file(log)
    sidecar_sha = sha256_file(sidecar)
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
        eyes = ((episode.gaze_left, episode.gaze_left_valid),
                (episode.gaze_right, episode.gaze_right_valid))
        for eye, (xy, raw_valid) in enumerate(eyes):
            used = eye < len(v.cameras)
            outside = raw_valid & ~_gaze_inside(xy, frame_size)
            if used and outside.any():
                t = int(np.flatnonzero(outside)[0])
                if cfg.gaze_outside == "error":
                    raise ContractError(
                        f"{log}: {('left', 'right')[eye]} gaze ({xy[t, 0]:.1f}, {xy[t, 1]:.1f}) px "
                        f"is outside the {frame_size[0]}x{frame_size[1]} frame at step {t} "
                        f"(t={int(episode.t_ns[t])} ns; {int(outside.sum())} such steps); fix the "
                        "gaze calibration, or pass --gaze-outside invalid to treat them as blinks"
                    )
                outside_steps += int((outside & keep).sum())
            filled, usable, held = hold_gaze(xy, raw_valid & ~outside, cfg.max_gaze_hold_steps)
            gaze_px[:, 2 * eye:2 * eye + 2] = filled
            if used:
                usable_all &= usable
                held_any |= held
        bad_gaze = keep & ~usable_all
        dropped["gaze_invalid"] = int(bad_gaze.sum())
        keep &= ~bad_gaze

        origins = np.zeros((n, 4), np.int32)
        if v.has_fovea:
            for t in np.flatnonzero(keep):
                for eye in range(len(v.cameras)):
                    origins[t, 2 * eye:2 * eye + 2] = vision.fovea_origin(
                        gaze_px[t, 2 * eye:2 * eye + 2], frame_size)
        gaze_norm = np.hstack([vision.normalize_gaze(gaze_px[:, :2], frame_size),
                               vision.normalize_gaze(gaze_px[:, 2:], frame_size)])

        # stream the frames once, in step order
        schema = sh.arrow_schema(v)
        row_bytes = sum(int(np.prod(v.image_shape(c))) for c, _ in v.images) or 200_000
        rows_per_batch = max(1, cfg.batch_bytes // row_bytes)
        writer = sh.ShardWriter(Path(task.root), task.episode, schema, cfg.max_shard_bytes)
        scalars = {
            S.ACTION: act_full.astype(np.float32), S.GRIPPER: episode.gripper_command,
            S.GAZE: gaze_norm, S.GAZE_PX: gaze_px.astype(np.float32), S.PROPRIO: proprio,
            S.IS_FAST: annotation.is_fast, S.IS_FAILURE: annotation.is_failure,
            S.IS_RECOVERY: annotation.is_recovery,
            S.RECOVERY_STEPS_LEFT: annotation.recovery_steps_left,
            S.STEP: np.arange(n), S.LOG_TIME_NS: episode.t_ns, sh.GAZE_HELD: held_any,
            sh.FOVEA_ORIGIN: origins[:, : 2 * len(v.cameras)],
        }
        batch = _Batch(v, rows_per_batch)
        try:
            for step, left, right in frames.iter_encoded():
                if not keep[step]:
                    continue
                _add_row(batch, step, (left, right)[: len(v.cameras)], origins[step],
                         frame_size, log)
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
        episode=task.episode, episode_index=task.episode_index, log=str(log),
        log_sha256=log_sha, sidecar=str(sidecar), sidecar_sha256=sidecar_sha, source_key=key,
        steps=n, rows=rows, frame_size=[int(frame_size[0]), int(frame_size[1])], dropped=dropped,
        gaze_held_steps=int((held_any & kept).sum()), gaze_outside_steps=outside_steps,
        label_counts={
            "fast": int((annotation.is_fast & kept).sum()),
            "failure": int((annotation.is_failure & kept).sum()),
            "recovery": int((annotation.is_recovery & kept).sum()),
        },
        shards=[s.to_json() for s in shard_infos],
        action_stats=_action_stats(act_full, annotation, kept),
        speed_threshold=float(annotation.threshold), threshold_rule=annotation.threshold_rule,
        gmm=asdict(annotation.gmm) if annotation.gmm is not None else None,
        seconds=time.perf_counter() - started,
    )
    done = Path(task.root) / "done"
    done.mkdir(exist_ok=True)
    sh.write_json_atomic(done / f"{task.episode}.json", result.to_json())
    return result


def _add_row(batch: _Batch, step: int, images: Sequence[Any], origin: np.ndarray,
             frame_size: tuple[int, int], log: Path) -> None:
    k = len(batch)
    v = batch.v
    for cam, image in enumerate(images):
        if v.jpeg:
            data = image.data if image.format in ("jpeg", "jpg") else _reencode(image)
            batch.jpeg[sh.FULL_JPEG[cam]].append(data)
            continue
        try:
            frame, is_bgr = _decode(image)
        except ValueError as exc:
            raise ContractError(f"{log}: step {step} (t={image.log_time_ns} ns): {exc} "
                                "(corrupt frame); drop it or re-export it from the recorder"
                                ) from exc
        if (frame.shape[1], frame.shape[0]) != tuple(frame_size):
            raise ContractError(
                f"{log}: step {step} (t={image.log_time_ns} ns): frame is "
                f"{frame.shape[1]}x{frame.shape[0]}, expected {frame_size[0]}x{frame_size[1]} "
                "(the calibration's size)"
            )
        channels = slice(3 * cam, 3 * cam + 3)
        for name, size in v.images:
            if name == S.FOVEA:
                x0, y0 = int(origin[2 * cam]), int(origin[2 * cam + 1])
                small = frame[y0:y0 + size[1], x0:x0 + size[0]]
            else:
                small = vision.periphery(frame, size)
            batch.images[name][k, channels] = vision.to_chw(small, from_bgr=is_bgr)
    batch.index.append(step)


def _reencode(image: Any) -> bytes:
    from dualres_data.writer import encode_jpeg

    return encode_jpeg(image.decode())


def _to_record_batch(batch: _Batch, schema: Any, scalars: dict[str, np.ndarray],
                     task: LogTask) -> Any:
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
        out[name] = {"count": int(mask.sum()), "sum": a.sum(axis=0).tolist(),
                     "sumsq": (a * a).sum(axis=0).tolist()}
    return out


# -- orchestration ----------------------------------------------------------------------------
def _init_worker() -> None:
    cv2.setNumThreads(1)


def _run_local(tasks: list[LogTask], jobs: int, on_done: Callable[[EpisodeResult], None],
               on_error: Callable[[LogTask, BaseException], None]) -> None:
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            try:
                on_done(export_log(task))
            except DualresError as exc:
                on_error(task, exc)
        return
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=get_context("spawn"),
                             initializer=_init_worker) as pool:
        pending: dict[Future[EpisodeResult], LogTask] = {pool.submit(export_log, t): t
                                                         for t in tasks}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                task = pending.pop(future)
                try:
                    on_done(future.result())
                except DualresError as exc:
                    on_error(task, exc)


def _run_ray(tasks: list[LogTask], jobs: int, on_done: Callable[[EpisodeResult], None],
             on_error: Callable[[LogTask, BaseException], None]) -> None:
    try:
        import ray
    except ImportError:
        raise UsageError("--engine ray needs Ray: pip install 'dualres[ray]' "
                         "(ray[data]==2.60.0)") from None
    started_here = not ray.is_initialized()
    if started_here:
        address = os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(export_log)
        refs = {remote.remote(t): t for t in tasks}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                task = refs.pop(ref)
                try:
                    on_done(ray.get(ref))
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    if not isinstance(cause, DualresError):
                        raise
                    on_error(task, cause)
    finally:
        if started_here:
            ray.shutdown()


def assign_splits(episodes: Sequence[str], val_fraction: float, seed: int) -> dict[str, str]:
    """Episode -> "train" | "val". A seeded permutation of the sorted names; at least one
    validation episode when ``val_fraction > 0`` and there are two or more episodes."""
    names = sorted(episodes)
    n_val = int(round(val_fraction * len(names)))
    if val_fraction > 0 and len(names) >= 2:
        n_val = min(max(n_val, 1), len(names) - 1)
    order = np.random.default_rng(seed).permutation(len(names))
    val = {names[i] for i in order[:n_val]}
    return {name: ("val" if name in val else "train") for name in names}


@dataclass
class ExportSummary:
    out_dir: Path
    manifest: dict[str, Any]
    exported: int  # episodes exported in this run
    reused: int  # episodes reused from an interrupted run (resume)
    up_to_date: bool = False
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def _fingerprint(config: ExportConfig, keys: Iterable[dict[str, Any]]) -> dict[str, Any]:
    return {"config": asdict(config), "sources": sorted(keys, key=lambda k: k["log"]),
            "tool_version": __version__}


def resolve_inputs(logs: Sequence[str | os.PathLike[str]], annotations: str | None
                   ) -> list[tuple[Path, Path, str]]:
    """(log, sidecar, episode name) for every log; every problem is gathered into one error."""
    from dualres_data.sidecar import sidecar_path

    missing_logs, missing_sidecars, seen = [], [], {}
    out = []
    for item in logs:
        log = Path(item)
        if not log.is_file():
            missing_logs.append(str(log))
            continue
        sidecar = Path(sidecar_path(log, annotations))
        if not sidecar.is_file():
            missing_sidecars.append(f"{log} (expected {sidecar})")
        name = log.stem
        if name in seen:
            raise UsageError(f"{log} and {seen[name]} have the same name {name!r}; episode names "
                             "must be unique: rename one of them")
        seen[name] = log
        out.append((log, sidecar, name))
    if missing_logs:
        raise UsageError(f"no such log: {', '.join(missing_logs)}")
    if missing_sidecars:
        hint = f" --out {annotations}" if annotations else ""
        raise UsageError(
            f"{len(missing_sidecars)} log(s) have no annotation sidecar: "
            f"{'; '.join(missing_sidecars)}; make them with `dualres-annotate{hint} LOG...`"
        )
    if not out:
        raise UsageError("no logs given")
    return out


def _check_out_dir(out_dir: Path, fingerprint: dict[str, Any], force: bool) -> bool:
    """True when ``out_dir`` already holds exactly this export (nothing to do)."""
    old = out_dir.with_name(out_dir.name + ".old")
    if not out_dir.exists() and (old / sh.MANIFEST_NAME).is_file():
        os.replace(old, out_dir)  # a run stopped between the two renames of publish()
    if not out_dir.exists():
        return False
    if not out_dir.is_dir():
        raise UsageError(f"{out_dir} exists and is not a directory; choose another -o")
    if not (out_dir / sh.MANIFEST_NAME).is_file():
        if any(out_dir.iterdir()):
            raise UsageError(f"{out_dir} is not empty and holds no dualres export (no "
                             f"{sh.MANIFEST_NAME}); choose an empty or new directory for -o")
        return False
    manifest = sh.load_manifest(out_dir)
    previous = manifest.get("fingerprint")
    if previous == fingerprint and not force:
        return True
    if not force:
        before = manifest.get("config", {})
        raise UsageError(
            f"{out_dir} holds a different export (variant {before.get('variant')!r}, "
            f"{len(manifest.get('episodes', []))} episodes, made {manifest.get('created_utc')}); "
            "pass --force to replace it, or choose another -o"
        )
    return False


def _prepare_partial(partial: Path, fingerprint: dict[str, Any]) -> dict[str, EpisodeResult]:
    """Reuse what an interrupted run with the same inputs finished; else start clean."""
    marker = partial / "export.json"
    reusable: dict[str, EpisodeResult] = {}
    if partial.exists():
        if not marker.is_file():
            raise UsageError(f"{partial} exists but was not made by dualres-export; remove it")
        previous = json.loads(marker.read_text())
        same = (previous.get("config") == fingerprint["config"]
                and previous.get("tool_version") == fingerprint["tool_version"])
        if same:
            keys = {k["log"]: k for k in fingerprint["sources"]}
            for path in sorted((partial / "done").glob("*.json")):
                result = EpisodeResult(**json.loads(path.read_text()))
                if keys.get(result.source_key["log"]) == result.source_key and all(
                    (partial / s["path"]).is_file() for s in result.shards
                ):
                    reusable[result.source_key["log"]] = result
        else:
            shutil.rmtree(partial)
    partial.mkdir(parents=True, exist_ok=True)
    sh.write_json_atomic(marker, {"config": fingerprint["config"],
                                  "tool_version": fingerprint["tool_version"]})
    return reusable


def run_export(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: ExportConfig | None = None,
    *,
    annotations: str | None = None,
    jobs: int = 1,
    engine: str = "local",
    force: bool = False,
    topic_map: TopicMap | None = None,
    progress: bool = True,
) -> ExportSummary:
    """Export ``logs`` into ``out_dir`` (see the module docstring); returns what was done."""
    started = time.perf_counter()
    config = config or ExportConfig()
    if engine not in ENGINES:
        raise UsageError(f"engine must be one of {ENGINES}, got {engine!r}")
    if jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out_dir)
    inputs = resolve_inputs(logs, annotations)
    keys = [source_key(log, sidecar) for log, sidecar, _ in inputs]
    fingerprint = _fingerprint(config, keys)
    if _check_out_dir(out, fingerprint, force):
        return ExportSummary(out, sh.load_manifest(out), 0, 0, up_to_date=True)

    partial = sh.partial_dir(out)
    reusable = _prepare_partial(partial, fingerprint)
    index = {name: i for i, name in enumerate(sorted(name for _, _, name in inputs))}
    results: dict[str, EpisodeResult] = {}
    tasks = []
    for (log, sidecar, name), key in zip(inputs, keys, strict=True):
        if key["log"] in reusable and reusable[key["log"]].episode_index == index[name]:
            results[name] = reusable[key["log"]]
        else:
            tasks.append(LogTask(str(log), str(sidecar), name, index[name], str(partial), config,
                                 topic_map))
    reused = len(results)

    bar = tqdm(total=len(inputs), initial=reused, unit="log", desc="export", file=sys.stderr,
               disable=not progress)
    errors: list[str] = []

    def on_done(result: EpisodeResult) -> None:
        results[result.episode] = result
        bar.update(1)
        bar.set_postfix(steps=sum(r.rows for r in results.values()))

    def on_error(task: LogTask, exc: BaseException) -> None:
        errors.append(str(exc))
        bar.update(1)

    try:
        (_run_ray if engine == "ray" else _run_local)(tasks, jobs, on_done, on_error)
    except OSError as exc:
        raise _disk_error(exc, out, partial) from exc
    finally:
        bar.close()
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ContractError(errors[0] + more)

    try:
        manifest = build_manifest(config, [results[name] for _, _, name in inputs], fingerprint)
        shutil.rmtree(partial / "done", ignore_errors=True)
        (partial / "export.json").unlink(missing_ok=True)
        sh.write_json_atomic(partial / sh.MANIFEST_NAME, manifest)
        sh.publish(partial, out)
    except OSError as exc:
        raise _disk_error(exc, out, partial) from exc
    return ExportSummary(out, manifest, len(tasks), reused,
                         seconds=time.perf_counter() - started)


def _disk_error(exc: OSError, out: Path, partial: Path) -> DualresError:
    what = "no space left on device" if exc.errno == errno.ENOSPC else str(exc)
    return DualresError(
        f"{partial}: writing failed ({what}); the previous export in {out} is untouched — free "
        "space and re-run the same command to resume"
    )


def build_manifest(config: ExportConfig, results: list[EpisodeResult],
                   fingerprint: dict[str, Any]) -> dict[str, Any]:
    v = sh.variant(config.variant)
    splits = assign_splits([r.episode for r in results], config.val_fraction, config.seed)
    shards, episodes = [], []
    rows = {"train": 0, "val": 0}
    for r in sorted(results, key=lambda r: r.episode_index):
        split = splits[r.episode]
        rows[split] += r.rows
        for s in r.shards:
            shards.append({**s, "split": split, "episode": r.episode})
        episodes.append({
            "episode": r.episode, "episode_index": r.episode_index, "split": split,
            "log": r.log, "log_sha256": r.log_sha256, "sidecar": r.sidecar,
            "sidecar_sha256": r.sidecar_sha256, "steps": r.steps, "rows": r.rows,
            "frame_size": r.frame_size, "dropped": r.dropped,
            "gaze_held_steps": r.gaze_held_steps,
            "gaze_outside_steps": r.gaze_outside_steps, "label_counts": r.label_counts,
            "speed_threshold": r.speed_threshold, "threshold_rule": r.threshold_rule,
            "gmm": r.gmm, "shards": [s["path"] for s in r.shards],
        })
    dropped: dict[str, int] = {}
    for r in results:
        for reason, count in r.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + count
    thresholds = {(r.speed_threshold, r.threshold_rule, json.dumps(r.gmm)) for r in results}
    one = next(iter(thresholds)) if len(thresholds) == 1 else None
    frame_sizes = {tuple(r.frame_size) for r in results}
    stats = _combine_stats([r for r in results if splits[r.episode] == "train"])
    return {
        "format": sh.FORMAT, "format_version": sh.FORMAT_VERSION,
        "tool": "dualres-export", "tool_version": __version__,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "variant": v.name, "variant_description": v.description,
        "cameras": list(v.cameras), "channels": v.channels,
        "columns": sh.column_specs(v),
        "geometry": {
            "frame_size": list(next(iter(frame_sizes))) if len(frame_sizes) == 1 else None,
            "periphery_size": list(S.PERIPHERY_SIZE), "fovea_size": list(S.FOVEA_SIZE),
            "half_size": list(sh.HALF_SIZE), "resize": "cv2.INTER_AREA",
            "fovea_center": "gaze pixel floor(x), floor(y) at crop pixel (w // 2, h // 2)",
            "fovea_border": "shift: the window is clamped inside the frame; gaze stays true",
            "gaze_normalisation": "u = 2 x / W - 1, v = 2 y / H - 1 (image edges at -1 and +1)",
            "channel_order": "left RGB then right RGB, channels first (C, H, W)",
        },
        "config": asdict(config),
        "labels": {
            "speed_threshold": one[0] if one else None,
            "threshold_rule": one[1] if one else None,
            "gmm": json.loads(one[2]) if one else None,
            "per_episode": one is None,
        },
        "split": {"by": "episode", "seed": config.seed, "val_fraction": config.val_fraction,
                  "train": sorted(e for e, s in splits.items() if s == "train"),
                  "val": sorted(e for e, s in splits.items() if s == "val")},
        "rows": {**rows, "total": rows["train"] + rows["val"]},
        "dropped": dropped,
        "action_mean": stats["all"]["mean"], "action_std": stats["all"]["std"],
        "action_stats": stats,
        "episodes": episodes,
        "shards": shards,
        "fingerprint": fingerprint,
    }


def _combine_stats(results: list[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Mean/std of the policy targets (train split, failure steps excluded), per group and all.

    ``std`` is floored at 1e-6 so that dividing by it is always safe.
    """
    out: dict[str, dict[str, Any]] = {}
    total = {"count": 0, "sum": np.zeros(6), "sumsq": np.zeros(6)}
    for group in (*ACTION_GROUPS, "all"):
        if group == "all":
            acc = total
        else:
            acc = {"count": 0, "sum": np.zeros(6), "sumsq": np.zeros(6)}
            for r in results:
                g = r.action_stats[group]
                acc["count"] += g["count"]
                acc["sum"] = acc["sum"] + np.asarray(g["sum"])
                acc["sumsq"] = acc["sumsq"] + np.asarray(g["sumsq"])
            total["count"] += acc["count"]
            total["sum"] = total["sum"] + acc["sum"]
            total["sumsq"] = total["sumsq"] + acc["sumsq"]
        count = max(int(acc["count"]), 1)
        mean = np.asarray(acc["sum"]) / count
        var = np.maximum(np.asarray(acc["sumsq"]) / count - mean * mean, 0.0)
        out[group] = {"count": int(acc["count"]), "mean": mean.tolist(),
                      "std": np.maximum(np.sqrt(var), 1e-6).tolist()}
    return out
