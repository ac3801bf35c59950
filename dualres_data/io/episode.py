"""An episode on the step grid: every stream aligned to the stereo frame pairs.

The grid is anchored on stereo pairs (a left frame and the right frame nearest to it within
``pair_tolerance_ns``); step ``i`` has the time of its left frame. A one-camera log (no right
camera: ``LogReader.cameras``) has a step per left frame. Every other stream is sampled
at the nearest message within ``tolerance_ns`` of the step time (inclusive); a step without one
gets NaN (or invalid gaze) and is counted in the :class:`AlignmentReport`. Dropped frames and
unpaired stereo frames are reported, never hidden. Images are not loaded: :meth:`Episode.frames`
decodes them on demand.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Protocol, TypeVar

import numpy as np

from ..contract import (
    SCHEMA_SIM_STATE,
    SIM_STATE_DIM,
    SIM_STATE_TOPIC,
    STEP_RATE_HZ_DEFAULT,
    CameraCalibration,
    EpisodeMetadata,
    flatten_sim_state,
)
from ..errors import ContractError
from ..records import EncodedImage, GazeSample, JointSample, TaskEvent
from .reader import LogReader
from .topic_map import ONE_CAMERA, STEREO, Role, TopicMap

GAP_STEPS = 1.5
"""A time between consecutive stereo pairs (here) or messages of one topic (validate) longer than
this many steps is a gap, and is reported."""


def step_rate_hz_of(metadata: EpisodeMetadata | None) -> float:
    """A log's step rate, Hz: its metadata's, else ``STEP_RATE_HZ_DEFAULT`` (no metadata, or a
    rate that is not positive)."""
    return metadata.step_rate_hz if metadata and metadata.step_rate_hz > 0 else STEP_RATE_HZ_DEFAULT


def step_ns_of(metadata: EpisodeMetadata | None) -> int:
    """A log's step period, ns (of :func:`step_rate_hz_of`, rounded)."""
    return int(round(1e9 / step_rate_hz_of(metadata)))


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
    right_image_ns: np.ndarray | None  # (N,) int64; None for a one-camera log
    ee_position: np.ndarray  # (N, 3) m, robot base frame
    ee_orientation: np.ndarray  # (N, 4) unit quaternion x, y, z, w
    joint_names: tuple[str, ...]
    joints: np.ndarray  # (N, J) rad
    gripper_command: np.ndarray  # (N,) 0 = open, 1 = closed
    gripper_opening: np.ndarray  # (N,) m, NaN when not measured
    gaze_left: np.ndarray  # (N, 2) full-resolution pixels of the left image
    gaze_right: np.ndarray  # (N, 2) full-resolution pixels of the right image (NaN, invalid
    # for a one-camera log: there is no right image)
    gaze_left_valid: np.ndarray  # (N,) bool
    gaze_right_valid: np.ndarray  # (N,) bool
    events: list[TaskEvent]
    left_calibration: CameraCalibration | None
    right_calibration: CameraCalibration | None
    report: AlignmentReport
    topic_map: TopicMap | None = None
    sim_state: np.ndarray | None = None  # (N, SIM_STATE_DIM) the simulator's /sim/state, NaN
    # where a step has none; None when the log has no such topic (every robot's log)
    read_damaged: bool = False  # read from a truncated log as far as it goes (load_episode's)

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def cameras(self) -> tuple[str, ...]:
        """``("left", "right")``, or ``("left",)`` for a one-camera log."""
        return ONE_CAMERA if self.right_image_ns is None else STEREO

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(width, height) of the full-resolution frames, from the calibration."""
        c = self.left_calibration
        return (c.width, c.height) if c else None

    def step_of(self, log_time_ns: int) -> int:
        """The last step at or before ``log_time_ns`` (0 before the first step)."""
        return max(0, int(np.searchsorted(self.t_ns, log_time_ns, side="right")) - 1)

    def frames(self) -> StereoFrames:
        """Open the log for lazy frame access: ``with ep.frames() as f: left, right = f[i]``
        (``left, = f[i]`` for a one-camera log)."""
        return StereoFrames(self)

    def image_ns(self, camera: str) -> np.ndarray:
        """(N,) int64 log times of one camera's frame at each step; ContractError for the right
        camera of a one-camera log."""
        if camera == "left":
            return self.left_image_ns
        if self.right_image_ns is None:
            raise ContractError(
                f"{self.path}: a one-camera log (no right camera frames); what needs both "
                "cameras cannot read it (dualres-export --variant mono uses the left one)"
            )
        return self.right_image_ns


class StereoFrames:
    """Lazy access to an episode's frames (one decoded step in memory at a time): both cameras',
    or the left camera's of a one-camera log (:attr:`Episode.cameras`)."""

    def __init__(self, episode: Episode) -> None:
        self.episode = episode
        self._reader = LogReader(episode.path, episode.topic_map, read_damaged=episode.read_damaged)

    def encoded(self, step: int) -> tuple[EncodedImage, ...]:
        """The step's frame of each camera, in :attr:`Episode.cameras` order."""
        ep = self.episode
        return tuple(
            self._reader.read_encoded_image(camera, int(ep.image_ns(camera)[step]))
            for camera in ep.cameras
        )

    def __getitem__(self, step: int) -> tuple[np.ndarray, ...]:
        """The step's frame of each camera decoded (HxWx3 RGB), in :attr:`Episode.cameras` order."""
        ep = self.episode
        return tuple(
            self._reader.read_image(camera, int(ep.image_ns(camera)[step])) for camera in ep.cameras
        )

    def iter_cameras(self) -> Iterator[tuple[int, tuple[EncodedImage, ...]]]:
        """(step, the frame of each camera in :attr:`Episode.cameras` order) in step order,
        streaming through the image chunks once."""
        ep = self.episode
        cameras = ep.cameras
        step_of = {
            camera: {int(t): i for i, t in enumerate(ep.image_ns(camera))} for camera in cameras
        }
        pending: dict[int, dict[str, EncodedImage]] = {}
        for camera, image in self._reader.iter_encoded_images(cameras):
            step = step_of[camera].get(image.log_time_ns)
            if step is None:
                continue  # an unpaired frame (reported by alignment)
            slot = pending.setdefault(step, {})
            slot[camera] = image
            if len(slot) == len(cameras):
                del pending[step]
                yield step, tuple(slot[c] for c in cameras)
        self._reader.require_intact()  # the chunks this pass did not read (checked once each)

    def iter_encoded(self) -> Iterator[tuple[int, EncodedImage, EncodedImage]]:
        """(step, left, right) in step order, streaming through the image chunks once; a
        one-camera log raises ContractError (:meth:`iter_cameras` reads it)."""
        self.episode.image_ns("right")  # a one-camera log raises here
        for step, (left, right) in self.iter_cameras():
            yield step, left, right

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
    read_damaged: bool = False,
) -> Episode:
    """Read the small topics and image timestamps of a log and align them on the step grid.

    ``tolerance_ns`` defaults to half a step, ``pair_tolerance_ns`` to a quarter step. No image
    chunk is decompressed. A truncated log raises DamagedLogError unless ``read_damaged`` (then
    its readable part is read).
    """
    with LogReader(path, topic_map, read_damaged=read_damaged) as reader:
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
    """Align the streams of an open log on its step grid (see :func:`load_episode`)."""
    path = reader.path
    metadata = reader.metadata or EpisodeMetadata(task="unknown", contract_version="")
    rate, step_ns = step_rate_hz_of(metadata), step_ns_of(metadata)
    tol = tolerance_ns if tolerance_ns is not None else step_ns // 2
    pair_tol = pair_tolerance_ns if pair_tolerance_ns is not None else step_ns // 4
    report = AlignmentReport()
    left_ns, right_ns = _camera_steps(reader, report, step_ns, pair_tol)
    grid = _Grid(left_ns, tol, report)

    # every small topic in one pass over the small chunks
    records = reader.small_records()

    poses = records.poses
    if not poses:
        if require_pose:
            raise ContractError(
                f"{path}: missing required topic {reader.topic_map.topic(Role.EE_POSE)!r} "
                "(end-effector pose); without it there are no actions — record it, or map it "
                "with --topics FILE"
            )
        report.missing_streams.append("ee_pose")
    idx = grid.index(poses, "ee_pose")
    ee_position = _values(poses, lambda p: p.position_m, 3, idx)
    ee_orientation = _values(poses, lambda p: p.orientation_xyzw, 4, idx)

    joint_samples = records.joints
    joint_names = _joint_names(reader, joint_samples)
    if not joint_samples:
        report.missing_streams.append("joint_states")
    idx = grid.index(joint_samples, "joint_states") if joint_samples else grid.nowhere()
    joints = _values(joint_samples, lambda j: j.positions_rad, len(joint_names), idx)

    grip = records.gripper
    if not grip:
        report.missing_streams.append("gripper")
    idx = grid.index(grip, "gripper")
    gripper_command = _values(grip, lambda g: (g.command,), 1, idx)[:, 0]
    gripper_opening = _values(grip, lambda g: (g.opening_m,), 1, idx)[:, 0]

    gaze = sorted(records.gaze, key=lambda g: g.log_time_ns)
    if not gaze:
        report.missing_streams.append("gaze")
    (gaze_left, left_valid), (gaze_right, right_valid) = (
        _gaze_of(grid, gaze, eye) for eye in ("left", "right")
    )

    return Episode(
        path=path,
        metadata=metadata,
        step_rate_hz=rate,
        t_ns=left_ns.astype(np.int64),
        left_image_ns=left_ns.astype(np.int64),
        right_image_ns=None if right_ns is None else right_ns.astype(np.int64),
        ee_position=ee_position,
        ee_orientation=ee_orientation,
        joint_names=tuple(joint_names),
        joints=joints,
        gripper_command=gripper_command,
        gripper_opening=gripper_opening,
        gaze_left=gaze_left,
        gaze_right=gaze_right,
        gaze_left_valid=left_valid,
        gaze_right_valid=right_valid,
        events=records.events,
        left_calibration=_first(records.left_calibration),
        right_calibration=_first(records.right_calibration),
        report=report,
        topic_map=reader.topic_map,
        sim_state=_sim_state(reader, grid),
        read_damaged=reader.read_damaged,
    )


def _sim_state(reader: LogReader, grid: _Grid) -> np.ndarray | None:
    """The optional ``/sim/state`` topic on the step grid (flattened in SIM_STATE_FIELDS order)."""
    if SIM_STATE_TOPIC not in reader.summary.topics:
        return None
    times: list[int] = []
    rows: list[list[float]] = []
    for _, _, t_ns, msg in reader.iter_decoded([SIM_STATE_TOPIC]):
        try:
            rows.append(flatten_sim_state(msg))
        except (KeyError, TypeError, ValueError) as exc:
            raise ContractError(
                f"{reader.path}: {SIM_STATE_TOPIC} at t={t_ns} ns is not a {SCHEMA_SIM_STATE} "
                f"message ({type(exc).__name__}: {exc}); re-record the log"
            ) from None
        times.append(t_ns)
    order = np.argsort(np.asarray(times, np.int64), kind="stable")
    values = np.asarray(rows, np.float64).reshape(len(rows), SIM_STATE_DIM)[order]
    samples = [_Timed(times[i]) for i in order]
    return _take(values, grid.index(samples, "sim_state"), SIM_STATE_DIM)


@dataclass(frozen=True)
class _Timed:
    log_time_ns: int


def _camera_steps(
    reader: LogReader, report: AlignmentReport, step_ns: int, pair_tolerance_ns: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """The step grid: (left, right) frame times of the stereo pairs, or (left, None) for a
    one-camera log (a step per left frame); fills the frame counts, the unpaired frames and the
    gaps of ``report``."""
    for camera in reader.cameras:
        if reader.image_topic(camera) is None:
            role = Role.LEFT_IMAGE if camera == "left" else Role.RIGHT_IMAGE
            raise ContractError(
                f"{reader.path}: missing required topic {reader.topic_map.topic(role)!r} "
                f"({camera} camera frames); record it, or pass --topics FILE to map your topic "
                "names"
            )
    left_all = reader.image_times("left")
    report.left_frames = int(left_all.size)
    right: np.ndarray | None = None
    if reader.cameras == ONE_CAMERA:
        t_ns = left_all
    else:
        right_all = reader.image_times("right")
        report.right_frames = int(right_all.size)
        li, ri = pair_stereo(left_all, right_all, pair_tolerance_ns)
        report.unpaired_left_ns = [int(t) for t in np.delete(left_all, li)]
        report.unpaired_right_ns = [int(t) for t in np.delete(right_all, ri)]
        t_ns, right = left_all[li], right_all[ri]
    report.steps = int(t_ns.size)
    if t_ns.size >= 2:
        dt = np.diff(t_ns)
        for i in np.flatnonzero(dt > GAP_STEPS * step_ns):
            report.gaps.append((int(i), int(dt[i]), int(round(dt[i] / step_ns)) - 1))
    return t_ns, right


class _Stamped(Protocol):
    """A sample with a time (every record, and the sim state's :class:`_Timed`)."""

    @property
    def log_time_ns(self) -> int: ...


S = TypeVar("S", bound=_Stamped)


@dataclass
class _Grid:
    """The step times, and how a stream is sampled on them: the nearest sample within the
    tolerance (inclusive); a stream's steps without one are counted in the report."""

    t_ns: np.ndarray
    tolerance_ns: int
    report: AlignmentReport

    def index(self, samples: Sequence[_Stamped], name: str) -> np.ndarray:
        """Per step, the index of its sample in ``samples`` (sorted by time), else -1."""
        times = np.asarray([s.log_time_ns for s in samples], np.int64)
        idx = nearest_index(times, self.t_ns, self.tolerance_ns)
        missing = int((idx < 0).sum())
        if missing:
            self.report.steps_without[name] = missing
        return idx

    def nowhere(self) -> np.ndarray:
        """No sample at any step (a stream the log lacks: not counted per step)."""
        return np.full(self.t_ns.size, -1, np.int64)


def _values(
    samples: Sequence[S], columns: Callable[[S], Sequence[float]], width: int, idx: np.ndarray
) -> np.ndarray:
    """(steps, width) float64: ``columns(sample)`` of each step's sample, NaN where none."""
    values = np.array([columns(s) for s in samples], np.float64).reshape(len(samples), width)
    return _take(values, idx, width)


def _joint_names(reader: LogReader, samples: Sequence[JointSample]) -> tuple[str, ...]:
    """The joints of the first message; every message must name the same ones."""
    names = samples[0].names if samples else ()
    for j in samples:
        if j.names != names or len(j.positions_rad) != len(names):
            raise ContractError(
                f"{reader.path}: topic {reader.topic(Role.JOINT_STATES)!r} at "
                f"t={j.log_time_ns} ns: joints {list(j.names)} differ from the first message's "
                f"{list(names)}; pick a fixed set with [options.joint_states] names = [...] in "
                "the topic map"
            )
    return names


def _gaze_of(grid: _Grid, gaze: Sequence[GazeSample], eye: str) -> tuple[np.ndarray, np.ndarray]:
    """One eye's gaze on the grid: (xy (N, 2) px, valid (N,)); a step without a sample, with an
    invalid one or with a non-finite point is invalid."""
    samples = [g for g in gaze if g.eye == eye]
    idx = grid.index(samples, f"gaze_{eye}") if gaze else grid.nowhere()
    xy = _values(samples, lambda g: (g.x, g.y), 2, idx)
    valid_all = np.array([g.valid for g in samples], bool)
    valid = np.zeros(idx.size, bool)
    ok = idx >= 0
    valid[ok] = valid_all[idx[ok]] & np.isfinite(xy[ok]).all(axis=1)
    return xy, valid


def _take(values: np.ndarray, idx: np.ndarray, width: int) -> np.ndarray:
    out = np.full((idx.size, width), math.nan, np.float64)
    ok = idx >= 0
    if values.size:
        out[ok] = values[idx[ok]]
    return out


def _first(records: list[CameraCalibration]) -> CameraCalibration | None:
    return records[0] if records else None
