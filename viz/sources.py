"""What one call to dualres-viz shows for a log: the episode, its annotation sidecar, rollout data.

Everything here is read-only and Rerun-free: the log is aligned on the step grid
(:func:`dualres.data.io.episode.load_episode`), the sidecar is found with annotate's rules and kept
only when its recorded SHA-256 matches the log, and a rollout's ``/rollout/*`` JSON channels are
read when present. Problems that do not stop the view are collected as ``notes`` (one line each),
shown in the view and printed to stderr by the CLI.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dualres.data.contract import ROLLOUT_BRANCH_TOPIC, ROLLOUT_GAZE_TOPIC
from dualres.data.errors import DualresError
from dualres.data.io.episode import Episode, episode_from_reader, nearest_index
from dualres.data.io.reader import LogReader
from dualres.data.io.topic_map import TopicMap
from dualres.data.labels.annotation import Annotation
from dualres.data.labels.sidecar import read_sidecar, sidecar_mismatch, sidecar_path
from dualres.data.protocol import freshness
from dualres.data.vision.gaze import StereoGaze

from ._steps import frame_size

_RECORDING_NAMESPACE = uuid.UUID("6f1c3f52-3f7e-4c1e-9a55-5d2f0c6a7e11")


@dataclass
class RolloutData:
    """A rollout's extra channels on the episode's step grid (NaN / "" where a step has none)."""

    predicted_gaze: StereoGaze  # (N, 2) per eye, full-resolution pixels (NaN: none)
    branch: list[str]  # (N,) "fast" | "slow" | "recovery" | ""
    recovery_count: np.ndarray  # (N,) float (NaN without a branch message)
    recovery_prob: np.ndarray  # (N,) float in [0, 1]
    fast_prob: np.ndarray  # (N,) float in [0, 1]
    gripper_prob: np.ndarray | None = None  # (N,) the gripper network's P(close); older: None


@dataclass
class EpisodeSource:
    """One log, ready to be drawn."""

    log_path: Path
    episode: Episode
    recording_id: str
    annotation: Annotation | None = None
    sidecar_path: Path | None = None
    rollout: RolloutData | None = None
    notes: list[str] = field(default_factory=list)  # one-line warnings, shown in the view

    @property
    def has_gaze(self) -> bool:
        return "gaze" not in self.episode.report.missing_streams

    @property
    def has_predicted_gaze(self) -> bool:
        ro = self.rollout
        return ro is not None and bool(np.isfinite(ro.predicted_gaze.left).all(axis=1).any())

    def fovea_gaze(self, eye: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(N, 2) px and (N,) valid of the gaze the fovea is cropped around: the recorded gaze,
        or for a rollout without one the policy's predicted gaze (what it cropped around)."""
        ep = self.episode
        if self.has_gaze:
            return (
                (ep.gaze_left, ep.gaze_left_valid)
                if eye == "left"
                else (ep.gaze_right, ep.gaze_right_valid)
            )
        if self.has_predicted_gaze:
            assert self.rollout is not None
            ro = self.rollout
            xy = ro.predicted_gaze.eye(eye)
            return xy, np.isfinite(xy).all(axis=1)
        return None


def read_annotation(path: Path) -> Annotation:
    """Read a sidecar; an unreadable one raises a one-line DualresError naming the file."""
    try:
        return read_sidecar(path)
    except (KeyError, ValueError) as exc:
        raise DualresError(f"{path}: not a readable annotation sidecar ({exc})") from exc


def recording_id_for(reader: LogReader) -> str:
    """A recording id derived from the log itself: the same log always opens as the same recording."""
    s = reader.summary
    key = f"{reader.path.stem}:{s.start_time_ns}:{s.end_time_ns}:{s.message_count}:{s.file_bytes}"
    return str(uuid.uuid5(_RECORDING_NAMESPACE, key))


def open_source(
    log_path: Path, annotations_dir: Path | None = None, topic_map: TopicMap | None = None
) -> EpisodeSource:
    """Read a log (no image chunk is decompressed), its sidecar and its rollout channels.

    ``topic_map`` reads a ROS 2 bag (``--topics FILE``); None: the native contract topics.

    Raises :class:`~dualres.data.errors.DualresError` (one line) when the log cannot be shown.
    """
    log_path = Path(log_path)
    with LogReader(log_path, topic_map) as reader:
        episode = episode_from_reader(reader, require_pose=False)
        source = EpisodeSource(log_path, episode, recording_id_for(reader))
        if len(episode) == 0:
            frames = (
                f"no stereo frame pairs (left {episode.report.left_frames}, right "
                f"{episode.report.right_frames} frames)"
                if len(episode.cameras) == 2
                else "no left camera frames (a one-camera log)"
            )
            raise DualresError(f"{log_path}: {frames}; nothing to show — run dualres-validate")
        source.rollout = _read_rollout(reader, episode)
    if not source.has_gaze and source.has_predicted_gaze:
        source.notes.append(
            f"{log_path}: no recorded gaze on '/gaze' (a rollout): fovea boxes and crops follow "
            "the predicted gaze on '/rollout/predicted_gaze'"
        )
    elif not source.has_gaze:
        source.notes.append(
            f"{log_path}: topic '/gaze' has no messages: gaze is missing, frames are shown "
            "without gaze points, fovea boxes or foveated crops"
        )
    if "ee_pose" in episode.report.missing_streams:
        source.notes.append(f"{log_path}: no end-effector pose: speed cannot be shown")
    _attach_annotation(source, annotations_dir)
    return source


def _attach_annotation(source: EpisodeSource, annotations_dir: Path | None) -> None:
    path = sidecar_path(source.log_path, annotations_dir)
    if not path.exists():
        if annotations_dir is not None:
            source.notes.append(
                f"{source.log_path}: no sidecar {path}; labels are not shown "
                "(run dualres-annotate, or pass --annotations DIR)"
            )
        return
    try:
        annotation = read_annotation(path)
    except DualresError as exc:
        source.notes.append(f"{exc}; skipping it")
        return
    problem = sidecar_mismatch(
        annotation,
        sidecar=path,
        log=source.log_path,
        log_sha256=freshness.source_hash(source.log_path).sha256,
        t_ns=source.episode.t_ns,
    )
    if problem is not None:
        source.notes.append(f"{problem}; skipping it")
        return
    source.annotation, source.sidecar_path = annotation, path


def _read_rollout(reader: LogReader, episode: Episode) -> RolloutData | None:
    topics = [t for t in (ROLLOUT_GAZE_TOPIC, ROLLOUT_BRANCH_TOPIC) if t in reader.summary.topics]
    if not topics:
        return None
    n = len(episode)
    gaze_t: list[int] = []
    gaze_xy: list[tuple[float, float, float, float]] = []
    branch_t: list[int] = []
    branch_rows: list[tuple[str, float, float, float, float]] = []
    for topic, _, t, msg in reader.iter_decoded(topics):
        if topic == ROLLOUT_GAZE_TOPIC:
            left = (msg["left_x"], msg["left_y"]) if msg.get("left_valid", True) else (np.nan,) * 2
            right = (
                (msg["right_x"], msg["right_y"]) if msg.get("right_valid", True) else (np.nan,) * 2
            )
            gaze_t.append(t)
            gaze_xy.append((*left, *right))
        else:
            branch_t.append(t)
            branch_rows.append(
                (
                    str(msg.get("branch", "")),
                    float(msg.get("recovery_count", np.nan)),
                    float(msg.get("recovery_prob", np.nan)),
                    float(msg.get("fast_prob", np.nan)),
                    float(msg.get("gripper_prob", np.nan)),
                )
            )
    tol = int(round(0.5e9 / episode.step_rate_hz))
    gi = nearest_index(np.asarray(gaze_t, np.int64), episode.t_ns, tol)
    g = np.asarray(gaze_xy, np.float64).reshape(-1, 4)
    pred = np.full((n, 4), np.nan)
    pred[gi >= 0] = g[gi[gi >= 0]]
    bi = nearest_index(np.asarray(branch_t, np.int64), episode.t_ns, tol)
    branch = [branch_rows[i][0] if i >= 0 else "" for i in bi]
    cols = np.full((n, 4), np.nan)
    numeric = np.asarray([r[1:] for r in branch_rows], np.float64).reshape(-1, 4)
    cols[bi >= 0] = numeric[bi[bi >= 0]]
    gripper = cols[:, 3] if np.isfinite(cols[:, 3]).any() else None
    return RolloutData(
        StereoGaze.from_packed(pred, frame_size(episode)),
        branch,
        cols[:, 0],
        cols[:, 1],
        cols[:, 2],
        gripper,
    )
