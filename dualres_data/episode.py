"""An episode on the step grid: every stream aligned to the stereo frame pairs.

The grid is anchored on stereo pairs (a left frame and the right frame nearest to it within
``pair_tolerance_ns``); step ``i`` has the time of its left frame. Every other stream is sampled
at the nearest message within ``tolerance_ns`` of the step time (inclusive); a step without one
gets NaN (or invalid gaze) and is counted in the :class:`AlignmentReport`. Dropped frames and
unpaired stereo frames are reported, never hidden. Images are not loaded: :meth:`Episode.frames`
decodes them on demand.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import numpy as np

from .contract import STEP_RATE_HZ_DEFAULT, CameraCalibration, EpisodeMetadata
from .errors import ContractError
from .reader import LogReader
from .records import EncodedImage, TaskEvent
from .topic_map import Role, TopicMap


@dataclass
class AlignmentReport:
    """What alignment found; nothing here is hidden from the user."""

    left_frames: int = 0
    right_frames: int = 0
    steps: int = 0
    unpaired_left_ns: list[int] = field(default_factory=list)
    unpaired_right_ns: list[int] = field(default_factory=list)
    gaps: list[tuple[int, int, int]] = field(default_factory=list)  # (after_step, gap_ns, missing)
    steps_without: dict[str, int] = field(default_factory=dict)  # stream -> steps with no sample
    missing_streams: list[str] = field(default_factory=list)

    @property
    def dropped_frames(self) -> int:
        return sum(missing for _, _, missing in self.gaps)


def nearest_index(sample_ns: np.ndarray, query_ns: np.ndarray, tolerance_ns: int) -> np.ndarray:
    """For each query time the index of the nearest sample within tolerance (inclusive), else -1.

    ``sample_ns`` must be sorted. Ties go to the earlier sample.
    """
    if sample_ns.size == 0:
        return np.full(query_ns.shape, -1, np.int64)
    right = np.searchsorted(sample_ns, query_ns, side="left")
    left = np.clip(right - 1, 0, sample_ns.size - 1)
    right = np.clip(right, 0, sample_ns.size - 1)
    d_left = np.abs(query_ns - sample_ns[left])
    d_right = np.abs(sample_ns[right] - query_ns)
    best = np.where(d_left <= d_right, left, right)
    best_d = np.minimum(d_left, d_right)
    return np.where(best_d <= tolerance_ns, best, -1).astype(np.int64)


def pair_stereo(
    left_ns: np.ndarray, right_ns: np.ndarray, tolerance_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one pairing of left and right frame times; returns index arrays."""
    idx = nearest_index(right_ns, left_ns, tolerance_ns)
    used: set[int] = set()
    li, ri = [], []
    for i, j in enumerate(idx):
        if j >= 0 and int(j) not in used:
            used.add(int(j))
            li.append(i)
            ri.append(int(j))
    return np.array(li, np.int64), np.array(ri, np.int64)


@dataclass
class Episode:
    """Per-step arrays of one log. Units: m, rad, full-resolution pixels, int ns."""

    path: Path
    metadata: EpisodeMetadata
    step_rate_hz: float
    t_ns: np.ndarray  # (N,) int64, the step times (left frame times)
    left_image_ns: np.ndarray  # (N,) int64, the log time of each step's left frame
    right_image_ns: np.ndarray  # (N,) int64
    ee_position: np.ndarray  # (N, 3) m, robot base frame
    ee_orientation: np.ndarray  # (N, 4) unit quaternion x, y, z, w
    joint_names: tuple[str, ...]
    joints: np.ndarray  # (N, J) rad
    gripper_command: np.ndarray  # (N,) 0 = open, 1 = closed
    gripper_opening: np.ndarray  # (N,) m, NaN when not measured
    gaze_left: np.ndarray  # (N, 2) full-resolution pixels of the left image
    gaze_right: np.ndarray  # (N, 2) full-resolution pixels of the right image
    gaze_left_valid: np.ndarray  # (N,) bool
    gaze_right_valid: np.ndarray  # (N,) bool
    events: list[TaskEvent]
    left_calibration: CameraCalibration | None
    right_calibration: CameraCalibration | None
    report: AlignmentReport
    topic_map: TopicMap | None = None

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(width, height) of the full-resolution frames, from the calibration."""
        c = self.left_calibration
        return (c.width, c.height) if c else None

    def step_of(self, log_time_ns: int) -> int:
        """The last step at or before ``log_time_ns`` (0 before the first step)."""
        return max(0, int(np.searchsorted(self.t_ns, log_time_ns, side="right")) - 1)

    def frames(self) -> StereoFrames:
        """Open the log for lazy frame access: ``with ep.frames() as f: left, right = f[i]``."""
        return StereoFrames(self)


class StereoFrames:
    """Lazy access to an episode's stereo frames (one decoded pair in memory at a time)."""

    def __init__(self, episode: Episode) -> None:
        self.episode = episode
        self._reader = LogReader(episode.path, episode.topic_map)

    def encoded(self, step: int) -> tuple[EncodedImage, EncodedImage]:
        ep = self.episode
        return (
            self._reader.read_encoded_image("left", int(ep.left_image_ns[step])),
            self._reader.read_encoded_image("right", int(ep.right_image_ns[step])),
        )

    def __getitem__(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        ep = self.episode
        return (
            self._reader.read_image("left", int(ep.left_image_ns[step])),
            self._reader.read_image("right", int(ep.right_image_ns[step])),
        )

    def iter_encoded(self) -> Iterator[tuple[int, EncodedImage, EncodedImage]]:
        """(step, left, right) in step order, streaming through the image chunks once."""
        ep = self.episode
        left_step = {int(t): i for i, t in enumerate(ep.left_image_ns)}
        right_step = {int(t): i for i, t in enumerate(ep.right_image_ns)}
        pending: dict[int, dict[str, EncodedImage]] = {}
        for camera, image in self._reader.iter_encoded_images(("left", "right")):
            lookup = left_step if camera == "left" else right_step
            step = lookup.get(image.log_time_ns)
            if step is None:
                continue  # an unpaired frame (reported by alignment)
            slot = pending.setdefault(step, {})
            slot[camera] = image
            if len(slot) == 2:
                del pending[step]
                yield step, slot["left"], slot["right"]

    def __iter__(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for step, left, right in self.iter_encoded():
            try:
                yield step, left.decode(), right.decode()
            except ValueError as exc:
                raise ContractError(
                    f"{self.episode.path}: step {step} (t={left.log_time_ns} ns): {exc} "
                    "(corrupt JPEG)"
                ) from exc

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> StereoFrames:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def load_episode(
    path: str | os.PathLike[str],
    topic_map: TopicMap | None = None,
    *,
    tolerance_ns: int | None = None,
    pair_tolerance_ns: int | None = None,
    require_pose: bool = True,
) -> Episode:
    """Read the small topics and image timestamps of a log and align them on the step grid.

    ``tolerance_ns`` defaults to half a step, ``pair_tolerance_ns`` to a quarter step. No image
    chunk is decompressed.
    """
    with LogReader(path, topic_map) as reader:
        return episode_from_reader(
            reader,
            tolerance_ns=tolerance_ns,
            pair_tolerance_ns=pair_tolerance_ns,
            require_pose=require_pose,
        )


def episode_from_reader(
    reader: LogReader,
    *,
    tolerance_ns: int | None = None,
    pair_tolerance_ns: int | None = None,
    require_pose: bool = True,
) -> Episode:
    path = reader.path
    metadata = reader.metadata or EpisodeMetadata(task="unknown", contract_version="")
    rate = metadata.step_rate_hz if metadata.step_rate_hz > 0 else STEP_RATE_HZ_DEFAULT
    step_ns = int(round(1e9 / rate))
    tol = tolerance_ns if tolerance_ns is not None else step_ns // 2
    pair_tol = pair_tolerance_ns if pair_tolerance_ns is not None else step_ns // 4
    report = AlignmentReport()

    for camera in ("left", "right"):
        if reader.image_topic(camera) is None:
            role = Role.LEFT_IMAGE if camera == "left" else Role.RIGHT_IMAGE
            raise ContractError(
                f"{path}: missing required topic {reader.topic_map.topic(role)!r} ({camera} "
                "camera frames); record it, or pass --topics FILE to map your topic names"
            )
    left_all, right_all = reader.image_times("left"), reader.image_times("right")
    report.left_frames, report.right_frames = int(left_all.size), int(right_all.size)
    li, ri = pair_stereo(left_all, right_all, pair_tol)
    report.unpaired_left_ns = [int(t) for t in np.delete(left_all, li)]
    report.unpaired_right_ns = [int(t) for t in np.delete(right_all, ri)]
    t_ns = left_all[li]
    n = int(t_ns.size)
    report.steps = n
    if n >= 2:
        dt = np.diff(t_ns)
        for i in np.flatnonzero(dt > 1.5 * step_ns):
            report.gaps.append((int(i), int(dt[i]), int(round(dt[i] / step_ns)) - 1))

    def sample(times: list[int], name: str) -> np.ndarray:
        idx = nearest_index(np.asarray(times, np.int64), t_ns, tol)
        missing = int((idx < 0).sum())
        if missing:
            report.steps_without[name] = missing
        return idx

    # every small topic in one pass over the small chunks
    records = reader.small_records()

    # end-effector pose
    poses = records[Role.EE_POSE]
    if not poses:
        if require_pose:
            raise ContractError(
                f"{path}: missing required topic {reader.topic_map.topic(Role.EE_POSE)!r} "
                "(end-effector pose); without it there are no actions — record it, or map it "
                "with --topics FILE"
            )
        report.missing_streams.append("ee_pose")
    idx = sample([p.log_time_ns for p in poses], "ee_pose")
    pos_all = np.array([p.position_m for p in poses], np.float64).reshape(-1, 3)
    quat_all = np.array([p.orientation_xyzw for p in poses], np.float64).reshape(-1, 4)
    ee_position = _take(pos_all, idx, 3)
    ee_orientation = _take(quat_all, idx, 4)

    # joints
    joint_samples = records[Role.JOINT_STATES]
    if not joint_samples:
        report.missing_streams.append("joint_states")
    joint_names = joint_samples[0].names if joint_samples else ()
    for j in joint_samples:
        if j.names != joint_names or len(j.positions_rad) != len(joint_names):
            raise ContractError(
                f"{path}: topic {reader.topic(Role.JOINT_STATES)!r} at t={j.log_time_ns} ns: "
                f"joints {list(j.names)} differ from the first message's {list(joint_names)}; "
                "pick a fixed set with [options.joint_states] names = [...] in the topic map"
            )
    idx = (
        sample([j.log_time_ns for j in joint_samples], "joint_states")
        if joint_samples
        else (np.full(n, -1, np.int64))
    )
    joint_all = np.array([j.positions_rad for j in joint_samples], np.float64).reshape(
        len(joint_samples), len(joint_names)
    )
    joints = _take(joint_all, idx, len(joint_names))

    # gripper
    grip = records[Role.GRIPPER]
    if not grip:
        report.missing_streams.append("gripper")
    idx = sample([g.log_time_ns for g in grip], "gripper")
    gripper_command = _take(
        np.array([[g.command] for g in grip], np.float64).reshape(-1, 1), idx, 1
    )[:, 0]
    gripper_opening = _take(
        np.array([[g.opening_m] for g in grip], np.float64).reshape(-1, 1), idx, 1
    )[:, 0]

    # gaze, each eye on its own
    gaze = sorted(
        records[Role.GAZE] + records[Role.GAZE_LEFT] + records[Role.GAZE_RIGHT],
        key=lambda g: g.log_time_ns,
    )
    if not gaze:
        report.missing_streams.append("gaze")
    eyes = {}
    for eye in ("left", "right"):
        samples = [g for g in gaze if g.eye == eye]
        idx = (
            sample([g.log_time_ns for g in samples], f"gaze_{eye}")
            if gaze
            else (np.full(n, -1, np.int64))
        )
        xy = _take(np.array([[g.x, g.y] for g in samples], np.float64).reshape(-1, 2), idx, 2)
        valid_all = np.array([g.valid for g in samples], bool)
        valid = np.zeros(n, bool)
        ok = idx >= 0
        valid[ok] = valid_all[idx[ok]] & np.isfinite(xy[ok]).all(axis=1)
        eyes[eye] = (xy, valid)

    return Episode(
        path=path,
        metadata=metadata,
        step_rate_hz=rate,
        t_ns=t_ns.astype(np.int64),
        left_image_ns=left_all[li].astype(np.int64),
        right_image_ns=right_all[ri].astype(np.int64),
        ee_position=ee_position,
        ee_orientation=ee_orientation,
        joint_names=tuple(joint_names),
        joints=joints,
        gripper_command=gripper_command,
        gripper_opening=gripper_opening,
        gaze_left=eyes["left"][0],
        gaze_right=eyes["right"][0],
        gaze_left_valid=eyes["left"][1],
        gaze_right_valid=eyes["right"][1],
        events=records[Role.TASK_EVENTS],
        left_calibration=_first(records[Role.LEFT_CALIBRATION]),
        right_calibration=_first(records[Role.RIGHT_CALIBRATION]),
        report=report,
        topic_map=reader.topic_map,
    )


def _take(values: np.ndarray, idx: np.ndarray, width: int) -> np.ndarray:
    out = np.full((idx.size, width), math.nan, np.float64)
    ok = idx >= 0
    if values.size:
        out[ok] = values[idx[ok]]
    return out


def _first(records: list[CameraCalibration]) -> CameraCalibration | None:
    return records[0] if records else None
