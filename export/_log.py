"""The per-log export function: one annotated log -> the shards of one episode.

Per step ``t`` of an episode (the step grid of :func:`dualres.data.io.episode.load_episode`):

- action = end-effector delta from ``t`` to ``t+1`` in the base frame: position (m) and the
  rotation vector of ``R(t+1) R(t)^-1`` (rad) (:func:`dualres.data.labels.segmentation.pose_delta_actions`).
  The last step has no action and is dropped; so is a step without a pose or gripper command.
- gaze: an invalid sample (blink) holds the last valid gaze of that eye for at most
  ``max_gaze_hold_steps`` steps (``gaze_held`` marks it); a longer gap, or one at the start of the
  episode, drops the step. Gaze outside the frame is an error (``gaze_outside="error"``) or is
  treated like a blink (``"invalid"``).
- failure steps are kept and marked (``is_failure``): the trainer leaves them out of the policy
  targets and the recovery classifier learns from them.
Every dropped step is counted by reason. Run through :func:`dualres.export.export.run_export`.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np

from dualres.data.contract import SIM_STATE_TOPIC, EventKind
from dualres.data.errors import ContractError, UsageError
from dualres.data.io.episode import Episode, StereoFrames, load_episode
from dualres.data.labels.annotation import Annotation
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.data.labels.sidecar import check_annotation, read_sidecar
from dualres.data.protocol import atomic, freshness
from dualres.data.shards import columns as S
from dualres.data.shards import files as sh
from dualres.data.shards import variants
from dualres.data.shards.manifest import EpisodeSource, GmmJson, ShardInfo, ShardJson
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import EYES, StereoGaze

from ._rows import decode, write_shards
from .config import ExportConfig, GazeOutside, LogTask

DONE_DIR = "done"  # in the partial export: one EpisodeResult per finished episode (resume)

SourceKey = dict[str, str | int]
"""What identifies a log and its sidecar (:func:`source_key`): ``log``, ``log_bytes``,
``log_mtime_ns`` and the same for ``sidecar``."""


class ActionSums(TypedDict):
    """One action group's kept policy targets of an episode (summed into the manifest's stats)."""

    count: int
    sum: list[float]  # per action dimension
    sumsq: list[float]  # of the squares


@dataclass(frozen=True, kw_only=True)
class EpisodeResult(EpisodeSource):
    """What one task wrote (also saved as ``done/<episode>.json`` for resuming: :func:`write_done`,
    :func:`reusable_results`): the episode's :class:`EpisodeSource` and what only export keeps."""

    source_key: SourceKey
    shards: list[ShardJson]
    action_stats: dict[str, ActionSums]  # group -> its sums
    seconds: float = 0.0  # wall clock of the task
    cpu_seconds: float = 0.0  # CPU time of the task's process

    def to_json(self) -> dict[str, object]:
        return asdict(self)


def write_done(root: Path, result: EpisodeResult) -> None:
    """Record a finished episode in ``root/done/`` (not fsynced: a lost record redoes the
    episode)."""
    done = root / DONE_DIR
    done.mkdir(exist_ok=True)
    atomic.write_json(done / f"{result.episode}.json", result.to_json(), fsync=False)


def reusable_results(root: Path, keys: dict[str, SourceKey]) -> dict[str, EpisodeResult]:
    """The finished episodes under ``root/done/`` that an export of the sources ``keys`` (log
    path -> :func:`source_key`) can reuse, by log path: the record's source key is current
    (:func:`dualres.data.protocol.freshness.is_current`) and every shard it lists is there, at the size
    it recorded."""
    reusable: dict[str, EpisodeResult] = {}
    for path in sorted((root / DONE_DIR).glob("*.json")):
        result = _read_done(path)
        if result is None:
            continue  # redone
        log = str(result.source_key["log"])
        shards = [ShardInfo(**s) for s in result.shards]
        if freshness.is_current(result.source_key, keys.get(log)) and not sh.shard_problems(
            root, shards, checksums=False
        ):
            reusable[log] = result
    return reusable


def _read_done(path: Path) -> EpisodeResult | None:
    """A ``done/`` record, or None when it cannot be used: cut short (records are not fsynced),
    or written by another version (e.g. one that called the threshold ``speed_threshold``)."""
    try:
        doc = json.loads(path.read_text())
        result = EpisodeResult(**doc)
        result.source_key["log"]  # noqa: B018 (a record without it is unusable)
    except (OSError, ValueError, TypeError, KeyError):
        return None
    return result


# -- checks -----------------------------------------------------------------------------------
def source_key(log: Path, sidecar: Path) -> SourceKey:
    """Cheap identity of the inputs (path, size, mtime) used for "up to date" and resuming."""
    key: SourceKey = {}
    for name, path in (("log", log), ("sidecar", sidecar)):
        size, mtime_ns = freshness.stamp(path)
        key[name] = str(path.resolve())
        key[f"{name}_bytes"] = size
        key[f"{name}_mtime_ns"] = mtime_ns
    return key


# -- the per-log function ---------------------------------------------------------------------
@dataclass
class _Steps:
    """Which steps of a log become rows, and why the others were dropped."""

    keep: np.ndarray  # (n,) bool
    dropped: dict[str, int]
    actions: np.ndarray  # (n, 6) pose-delta actions
    proprio: np.ndarray  # (n, 7) float32 end-effector position + orientation


@dataclass
class _Gaze:
    """The gaze of the eyes the variant uses, after the blink hold and the frame check."""

    gaze: StereoGaze  # (n, 2) per eye: held gaze pixels (as recorded where unusable)
    held: np.ndarray  # (n,) bool: a blink-held sample at this step
    usable: np.ndarray  # (n,) bool: every used eye has a gaze
    outside_steps: int  # kept steps whose gaze was outside the frame (treated as blinks)


def _check_margin(v: variants.Variant, frame_size: tuple[int, int], log: Path) -> None:
    """The fovea and its context margin must fit in the frame (one line with the fix)."""
    if v.has_fovea and (S.FOVEA_SIZE[0] > frame_size[0] or S.FOVEA_SIZE[1] > frame_size[1]):
        raise UsageError(
            f"{log}: its {frame_size[0]}x{frame_size[1]} frames are smaller than the "
            f"{S.FOVEA_SIZE[0]}x{S.FOVEA_SIZE[1]} fovea; export it with --variant periphery "
            "(no fovea), or record larger frames"
        )
    if not v.fovea_margin:
        return
    w, h = ni.context_size(S.FOVEA_SIZE, v.fovea_margin)
    if w <= frame_size[0] and h <= frame_size[1]:
        return
    room = (frame_size[0] - S.FOVEA_SIZE[0]) // 2, (frame_size[1] - S.FOVEA_SIZE[1]) // 2
    raise UsageError(
        f"{log}: the fovea with {v.fovea_margin} px of context ({w}x{h}) does not fit in its "
        f"{frame_size[0]}x{frame_size[1]} frames; pass --fovea-margin {max(min(room), 0)} or "
        "less (0: the fovea only)"
    )


def export_log(task: LogTask) -> EpisodeResult:
    """Export one log into shards under ``task.root``; returns what was written."""
    started, cpu_started = time.perf_counter(), time.process_time()
    cfg = task.config
    v = cfg.variant_spec
    log, sidecar = Path(task.log), Path(task.sidecar)
    key = source_key(log, sidecar)
    log_sha = freshness.source_hash(log).sha256
    sidecar_sha = freshness.source_hash(sidecar).sha256
    annotation = read_sidecar(sidecar)
    episode = load_episode(log, task.topic_map)
    check_annotation(annotation, episode, log, sidecar, log_sha)

    steps = _usable_steps(episode)
    if cfg.after_takeover:
        before = _before_takeover(episode)
        steps.dropped["before_takeover"] = int((steps.keep & before).sum())
        steps.keep &= ~before
    frames = episode.frames()
    try:
        frame_size = _frame_size(episode, frames)
        _check_margin(v, frame_size, log)
        gaze = _track_gaze(episode, v, frame_size=frame_size, keep=steps.keep, log=log, cfg=cfg)
        bad_gaze = steps.keep & ~gaze.usable
        steps.dropped["gaze_invalid"] = int(bad_gaze.sum())
        steps.keep &= ~bad_gaze
        windows = _windows(v, gaze.gaze, steps.keep)
        scalars = _scalar_columns(
            v,
            episode=episode,
            annotation=annotation,
            steps=steps,
            gaze=gaze,
            windows=windows,
        )
        shard_infos = write_shards(
            task, v, frames, steps.keep, windows, scalars, frame_size=frame_size, log=log
        )
    finally:
        frames.close()

    rows = sum(s.rows for s in shard_infos)
    missing_frames = int(steps.keep.sum()) - rows
    if missing_frames:
        steps.dropped["no_frame"] = missing_frames
    kept = steps.keep.copy()
    result = EpisodeResult(
        episode=task.episode,
        episode_index=task.episode_index,
        log=str(log),
        log_sha256=log_sha,
        sidecar=str(sidecar),
        sidecar_sha256=sidecar_sha,
        source_key=key,
        steps=len(episode),
        rows=rows,
        frame_size=[int(frame_size[0]), int(frame_size[1])],
        dropped=steps.dropped,
        gaze_held_steps=int((gaze.held & kept).sum()),
        gaze_outside_steps=gaze.outside_steps,
        label_counts={
            "fast": int((annotation.is_fast & kept).sum()),
            "failure": int((annotation.is_failure & kept).sum()),
            "recovery": int((annotation.is_recovery & kept).sum()),
        },
        shards=[s.to_json() for s in shard_infos],
        action_stats=_action_stats(steps.actions, annotation, kept),
        threshold_m_per_step=float(annotation.threshold_m_per_step),
        threshold_rule=annotation.threshold_rule,
        gmm=_gmm_json(annotation),
        seed=episode.metadata.seed,
        seconds=time.perf_counter() - started,
        cpu_seconds=time.process_time() - cpu_started,
    )
    write_done(Path(task.root), result)
    return result


def _usable_steps(episode: Episode) -> _Steps:
    """Every step but the last (no next pose to act towards) with a finite pose and gripper."""
    n = len(episode)
    dropped = {"last_step": 1 if n else 0, "no_pose": 0, "no_gripper": 0, "gaze_invalid": 0}
    keep = np.zeros(n, bool)
    keep[:-1] = True
    actions = pose_delta_actions(episode.ee_position, episode.ee_orientation)
    proprio = np.hstack([episode.ee_position, episode.ee_orientation]).astype(np.float32)
    no_pose = keep & ~(np.isfinite(actions).all(axis=1) & np.isfinite(proprio).all(axis=1))
    dropped["no_pose"] = int(no_pose.sum())
    keep &= ~no_pose
    no_grip = keep & ~np.isfinite(episode.gripper_command)
    dropped["no_gripper"] = int(no_grip.sum())
    keep &= ~no_grip
    return _Steps(keep, dropped, actions, proprio)


def _before_takeover(episode: Episode) -> np.ndarray:
    """(N,) bool: the steps before the log's first ``takeover`` event, whose commands were
    another driver's (none without one)."""
    takeovers = [e.log_time_ns for e in episode.events if e.kind == EventKind.TAKEOVER]
    if not takeovers:
        return np.zeros(len(episode), bool)
    return np.asarray(episode.t_ns) < min(takeovers)


def _frame_size(episode: Episode, frames: StereoFrames) -> tuple[int, int]:
    """(width, height): the calibration's, else the first frame's, else the full size."""
    if episode.image_size is not None:
        return episode.image_size
    if len(episode):
        first = decode(frames.encoded(0)[0])[0]
        return int(first.shape[1]), int(first.shape[0])
    return S.FULL_SIZE[0], S.FULL_SIZE[1]


def _track_gaze(
    episode: Episode,
    v: variants.Variant,
    *,
    frame_size: tuple[int, int],
    keep: np.ndarray,
    log: Path,
    cfg: ExportConfig,
) -> _Gaze:
    """Gaze outside the frame, blinks held for a bounded time (only the eyes ``v`` uses);
    outside-the-frame steps are counted among the ``keep`` steps."""
    n = len(episode)
    recorded = (
        (episode.gaze_left, episode.gaze_left_valid),
        (episode.gaze_right, episode.gaze_right_valid),
    )
    tracks = [
        ni.track_gaze(xy, raw_valid, frame_size, cfg.max_gaze_hold_steps)
        for xy, raw_valid in recorded
    ]
    gaze = _Gaze(
        StereoGaze(tracks[0].xy, tracks[1].xy, frame_size), np.zeros(n, bool), np.ones(n, bool), 0
    )
    for eye, track, (xy, _) in zip(EYES[: len(v.cameras)], tracks, recorded, strict=False):
        if track.outside.any() and cfg.gaze_outside is GazeOutside.ERROR:
            t = int(np.flatnonzero(track.outside)[0])
            raise ContractError(
                f"{log}: {eye} gaze ({xy[t, 0]:.1f}, {xy[t, 1]:.1f}) px "
                f"is outside the {frame_size[0]}x{frame_size[1]} frame at step {t} "
                f"(t={int(episode.t_ns[t])} ns; {int(track.outside.sum())} such steps); "
                "fix the gaze calibration, or pass --gaze-outside invalid to treat them "
                "as blinks"
            )
        gaze.outside_steps += int((track.outside & keep).sum())
        gaze.usable &= track.usable
        gaze.held |= track.held
    return gaze


def _windows(v: variants.Variant, gaze: StereoGaze, keep: np.ndarray) -> dict[str, np.ndarray]:
    """Column -> (n, cameras, 2) int32 top-left corners of its crop windows per camera,
    full-resolution px: the fovea's and the context's (fovea + margin), at the kept steps (zeros
    elsewhere and without a fovea)."""
    cameras = len(v.cameras)
    origins = np.zeros((len(keep), cameras, 2), np.int32)
    context = np.zeros((len(keep), cameras, 2), np.int32)
    windows = {S.FOVEA: origins, S.FOVEA_CONTEXT: context}
    if not v.has_fovea:
        return windows
    kept_steps = np.flatnonzero(keep)
    kept_gaze = gaze.at(kept_steps)
    origins[kept_steps] = ni.fovea_windows(kept_gaze, cameras)
    if v.fovea_margin:
        context[kept_steps] = ni.fovea_windows(kept_gaze, cameras, S.FOVEA_SIZE, v.fovea_margin)
    return windows


def _scalar_columns(
    v: variants.Variant,
    *,
    episode: Episode,
    annotation: Annotation,
    steps: _Steps,
    gaze: _Gaze,
    windows: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """The per-step (non-image) columns, indexed by step."""
    n = len(episode)
    scalars = {
        S.ACTION: steps.actions.astype(np.float32),
        S.GRIPPER: episode.gripper_command,
        S.GAZE: gaze.gaze.normalised(),
        S.GAZE_PX: gaze.gaze.packed().astype(np.float32),
        S.PROPRIO: steps.proprio,
        S.IS_FAST: annotation.is_fast,
        S.IS_FAILURE: annotation.is_failure,
        S.IS_RECOVERY: annotation.is_recovery,
        S.RECOVERY_STEPS_LEFT: annotation.recovery_steps_left,
        S.STEP: np.arange(n),
        S.LOG_TIME_NS: episode.t_ns,
        S.GAZE_HELD: gaze.held,
        S.FOVEA_ORIGIN: windows[S.FOVEA].reshape(n, 2 * len(v.cameras)),  # x0, y0 per camera
    }
    if v.fovea_margin:
        scalars[S.FOVEA_CONTEXT_ORIGIN] = windows[S.FOVEA_CONTEXT].reshape(n, 2 * len(v.cameras))
    if v.sim_state:
        scalars[S.SIM_STATE] = _sim_state(episode, steps.keep)
    return scalars


def _sim_state(episode: Episode, keep: np.ndarray) -> np.ndarray:
    """The ``/sim/state`` of every step (--state): the log must carry it at every kept step."""
    state = episode.sim_state
    if state is None:
        raise ContractError(
            f"{episode.path}: no {SIM_STATE_TOPIC} topic; --state needs logs recorded with "
            "dualres-sim record --state (drop --state for this log)"
        )
    missing = keep & ~np.isfinite(state).all(axis=1)
    if missing.any():
        step = int(np.flatnonzero(missing)[0])
        raise ContractError(
            f"{episode.path}: {SIM_STATE_TOPIC} has no message at step {step} "
            f"(t={int(episode.t_ns[step])} ns); re-record the log with --state"
        )
    return state.astype(np.float32)


def _gmm_json(annotation: Annotation) -> GmmJson | None:
    gmm = annotation.gmm
    if gmm is None:
        return None
    return GmmJson(weights=list(gmm.weights), means=list(gmm.means), stds=list(gmm.stds))


def _action_stats(
    act: np.ndarray, annotation: Annotation, kept: np.ndarray
) -> dict[str, ActionSums]:
    policy = kept & ~annotation.is_failure
    groups = {
        "fast": policy & annotation.is_fast & ~annotation.is_recovery,
        "slow": policy & ~annotation.is_fast & ~annotation.is_recovery,
        "recovery": policy & annotation.is_recovery,
    }
    out: dict[str, ActionSums] = {}
    for name, mask in groups.items():
        a = act[mask].astype(np.float64)
        out[name] = {
            "count": int(mask.sum()),
            "sum": a.sum(axis=0).tolist(),
            "sumsq": (a * a).sum(axis=0).tolist(),
        }
    return out
