"""One contract log and its sidecar -> the LeRobot columns of one episode (docs/lerobot.md).

Every step of the log's step grid is a frame (a LeRobot episode's frames are contiguous): a step
without a pose, gripper or joint value refuses the log; a blink holds the last valid gaze.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualres.data.errors import ContractError
from dualres.data.io.episode import Episode, load_episode
from dualres.data.io.topic_map import TopicMap
from dualres.data.labels.annotation import Annotation
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.data.labels.sidecar import check_annotation, read_sidecar
from dualres.data.protocol import freshness
from dualres.data.vision.gaze import StereoGaze

from . import features as F
from . import layout as L
from .carried import TASK_EVENTS, event_bits
from .export_config import LeRobotExportConfig


@dataclass
class ExportEpisode:
    """One log's frames as LeRobot columns, before the videos are written."""

    name: str
    log: Path
    sidecar: Path
    episode: Episode
    annotation: Annotation
    columns: dict[str, np.ndarray]
    task: str
    frame_size: tuple[int, int]  # (width, height) px of the log's frames
    out_size: tuple[int, int]  # (width, height) px of the dataset's videos


def read_episode(
    log: Path, sidecar: Path, name: str, config: LeRobotExportConfig, topic_map: TopicMap | None
) -> ExportEpisode:
    episode = load_episode(log, topic_map)
    annotation = read_sidecar(sidecar)
    check_annotation(annotation, episode, log, sidecar, freshness.source_hash(log).sha256)
    if len(episode.cameras) < 2:
        raise ContractError(
            f"{log}: a one-camera log (no right camera), and --format lerobot exports both "
            "cameras; export it as shards with --variant mono (the left image alone)"
        )
    if len(episode) == 0:
        raise ContractError(f"{log}: no steps (no stereo frame pair); nothing to export")
    frame_size = episode.image_size
    if frame_size is None:
        with episode.frames() as frames:
            first = frames[0][0]
        frame_size = (int(first.shape[1]), int(first.shape[0]))
    out_size = config.image_size or frame_size
    columns = _columns(episode, annotation, log, frame_size, out_size)
    task = config.task or episode.metadata.task
    return ExportEpisode(
        name, log, sidecar, episode, annotation, columns, task, frame_size, out_size
    )


def _columns(
    episode: Episode,
    annotation: Annotation,
    log: Path,
    frame_size: tuple[int, int],
    out_size: tuple[int, int],
) -> dict[str, np.ndarray]:
    pose = np.hstack([episode.ee_position, episode.ee_orientation])
    state = np.hstack([pose, episode.gripper_command[:, None], episode.joints])
    for what, values in (
        ("end-effector pose", pose),
        ("joint state or gripper command", state[:, F.GRIPPER_INDEX :]),
    ):
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            step = int(np.flatnonzero(bad)[0])
            raise ContractError(
                f"{log}: step {step} (t={int(episode.t_ns[step])} ns) has no {what} "
                f"({int(bad.sum())} such steps); every LeRobot frame needs every value: fix the "
                "log (dualres-validate tells what is missing)"
            )
    actions = pose_delta_actions(episode.ee_position, episode.ee_orientation)
    actions[-1] = 0.0  # the last step has no next pose: hold still
    gaze, gaze_valid = held_gaze(episode, frame_size)
    normalised = gaze.normalised()
    scale = np.array(out_size * 2, np.float64) / np.array(frame_size * 2, np.float64)
    return {
        L.STATE: state.astype(np.float32),
        L.GAZE: normalised,
        L.GAZE_PX: (gaze.packed() * scale).astype(np.float32),
        L.GAZE_VALID: gaze_valid.astype(np.float32),
        F.LEFT_EYE: np.ascontiguousarray(normalised[:, :2]),
        F.RIGHT_EYE: np.ascontiguousarray(normalised[:, 2:4]),
        L.ACTION: np.hstack([actions, episode.gripper_command[:, None]]).astype(np.float32),
        L.GRIPPER_COMMAND: episode.gripper_command.astype(np.float32),
        L.IS_FAST: annotation.is_fast.astype(bool),
        L.IS_FAILURE: annotation.is_failure.astype(bool),
        L.IS_RECOVERY: annotation.is_recovery.astype(bool),
        L.RECOVERY_STEPS_LEFT: annotation.recovery_steps_left.astype(np.int64),
        L.LOG_TIME_NS: episode.t_ns.astype(np.int64),
        TASK_EVENTS: event_bits(episode),
    }


def held_gaze(episode: Episode, frame_size: tuple[int, int]) -> tuple[StereoGaze, np.ndarray]:
    """The gaze with every invalid sample replaced by the last valid one (the first valid one
    before it; the image centre for an eye never seen), and (N, 2) bool validity per eye."""
    n = len(episode)
    held = []
    valid = np.zeros((n, 2), bool)
    centre = np.array([frame_size[0] / 2, frame_size[1] / 2])
    for eye, (xy, ok) in enumerate(
        (
            (episode.gaze_left, episode.gaze_left_valid),
            (episode.gaze_right, episode.gaze_right_valid),
        )
    ):
        good = ok & np.isfinite(xy).all(axis=1)
        valid[:, eye] = good
        if not good.any():
            held.append(np.tile(centre, (n, 1)))
            continue
        idx = np.where(good, np.arange(n), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(good)[0])
        held.append(np.asarray(xy[idx], np.float64))
    return StereoGaze(held[0], held[1], frame_size), valid
