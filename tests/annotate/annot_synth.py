"""Synthetic teleoperation episodes for the annotate tests and bench (no simulator needed).

A scripted track like a human's (the paper's needle threading): fast transport to the thread, slow
homing and grasp, fast transport to the needle, slow approach along a threading axis; a failed
attempt overshoots past the eye (failure), retreats (recovery) and retries. Speeds are bimodal in
the paper's range (slow ~0.002, fast ~0.01 m per step). Ground-truth windows are returned and can
be written as task events.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dualres.data.contract import CameraCalibration, EpisodeMetadata, EventKind
from dualres.data.io.writer import LogWriter, encode_jpeg

STEP_NS = 100_000_000  # 10 Hz


@dataclass
class SynthEpisode:
    positions: np.ndarray  # (N, 3) m
    gripper: np.ndarray  # (N,) 0 open / 1 closed
    windows: list[tuple[str, int, int]] = field(default_factory=list)  # (kind, start, end) incl.

    @property
    def steps(self) -> int:
        return int(self.positions.shape[0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def synth_episode(seed: int, failures: int | None = None) -> SynthEpisode:
    """One episode's end-effector track; ``failures`` attempts fail before the last succeeds."""
    rng = np.random.default_rng(seed)
    if failures is None:
        failures = int(rng.random() < 0.364) + int(rng.random() < 0.15)
    pos = [np.array([0.0, 0.0, 0.15])]
    grip: list[float] = [0.0]
    windows: list[tuple[str, int, int]] = []

    def move(direction: np.ndarray, speed: float, sd: float, n: int, g: float) -> None:
        d = _unit(direction)
        for _ in range(n):
            s = abs(rng.normal(speed, sd))
            jitter = rng.normal(0, 0.15 * s, 3)
            pos.append(pos[-1] + d * s + jitter)
            grip.append(g)

    thread = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0])
    move(thread + [0, 0, 0.02] - pos[-1], 0.011, 0.003, int(rng.integers(10, 16)), 0.0)
    move(thread - pos[-1], 0.002, 0.0012, int(rng.integers(8, 14)), 0.0)
    needle = np.array([rng.uniform(0.1, 0.2), rng.uniform(-0.05, 0.05), 0.05])
    axis = _unit(np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0]))
    start = needle - 0.03 * axis
    move(start - pos[-1], 0.011, 0.003, int(rng.integers(10, 16)), 1.0)
    for _ in range(failures):
        move(axis, 0.002, 0.0008, int(rng.integers(6, 10)), 1.0)  # approach
        f0 = len(pos) - 1
        move(axis, 0.0022, 0.0008, int(rng.integers(2, 4)), 1.0)  # passes by the eye
        windows.append(("failure", f0, len(pos) - 2))
        r0 = len(pos) - 1
        move(axis, 0.0002, 0.0001, 1, 1.0)  # the operator sees it and stops: recovery begins
        move(-axis, 0.0035, 0.001, int(rng.integers(5, 9)), 1.0)  # retreat
        windows.append(("recovery", r0, len(pos) - 2))
        move(axis + rng.normal(0, 0.3, 3) * [1, 1, 0], 0.0006, 0.0003, 2, 1.0)  # re-aim
    move(axis, 0.002, 0.0008, int(rng.integers(10, 16)), 1.0)  # the successful insertion
    move(np.array([0.0, 0.0, 1.0]), 0.0005, 0.0003, 3, 0.0)  # release
    return SynthEpisode(np.array(pos), np.array(grip), windows)


def tiny_calibration(
    width: int = 32, height: int = 24
) -> tuple[CameraCalibration, CameraCalibration]:
    left = CameraCalibration(width, height, 30.0, 30.0, width / 2, height / 2, 0.0, "camera_left")
    right = CameraCalibration(
        width, height, 30.0, 30.0, width / 2, height / 2, 0.063, "camera_right"
    )
    return left, right


def write_log(
    path: Path,
    positions: np.ndarray,
    *,
    gripper: np.ndarray | None = None,
    windows: list[tuple[str, int, int]] | None = None,
    write_events: bool = True,
    write_pose: bool = True,
    size: tuple[int, int] = (32, 24),
    jpegs: list[bytes] | None = None,
    gaze: bool = True,
    seed: int = 0,
) -> Path:
    """Write a contract log: one stereo pair, pose, gripper (and gaze) per step; windows as events.

    Event times: ``*_start`` at the first step of the window, ``*_end`` at the step after its
    last step (windows are half-open in time). ``jpegs`` are reused in turn for the frames.
    """
    width, height = size
    if jpegs is None:
        rng = np.random.default_rng(seed)
        jpegs = [encode_jpeg(rng.integers(0, 255, (height, width, 3), dtype=np.uint8))]
    left, right = tiny_calibration(width, height)
    n = int(positions.shape[0])
    grip = np.zeros(n) if gripper is None else gripper
    events: list[tuple[int, str]] = []
    for kind, s, e in windows or []:
        begin = EventKind.FAILURE_START if kind == "failure" else EventKind.RECOVERY_START
        end = EventKind.FAILURE_END if kind == "failure" else EventKind.RECOVERY_END
        events += [(s * STEP_NS, str(begin)), ((e + 1) * STEP_NS, str(end))]
    events.sort()
    with LogWriter(path, EpisodeMetadata(seed=seed), left, right) as log:
        if write_events:
            log.write_event(0, EventKind.EPISODE_START)
        for i in range(n):
            t = i * STEP_NS
            frame = jpegs[i % len(jpegs)]
            log.write_frame("left", t, frame)
            log.write_frame("right", t + 1_000, frame)
            if write_pose:
                log.write_ee_pose(t, positions[i], (0.0, 0.0, 0.0, 1.0))
            log.write_gripper(t, float(grip[i]), 0.01)
            if gaze:
                log.write_gaze(t, (width / 2, height / 2), True, (width / 2 - 2, height / 2), True)
            if write_events:
                while events and events[0][0] <= t:
                    et, kind = events.pop(0)
                    log.write_event(et, kind)
        if write_events:
            for et, kind in events:
                log.write_event(et, kind)
            log.write_event((n - 1) * STEP_NS, EventKind.SUCCESS)
    return path


def write_synth_log(
    path: Path, seed: int, *, failures: int | None = None, write_events: bool = True, **kw: object
) -> SynthEpisode:
    """Write the episode of ``seed`` as a log; its ground-truth windows as events if asked."""
    ep = synth_episode(seed, failures)
    write_log(
        path,
        ep.positions,
        gripper=ep.gripper,
        windows=ep.windows,
        write_events=write_events,
        seed=seed,
        **kw,
    )  # type: ignore[arg-type]
    return ep
