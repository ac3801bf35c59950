"""Tiny annotated logs for the export and dataloader tests (no simulator, no annotate run).

Frames are 320x180 (a 142x120 fovea fits; the periphery is a 2.5x reduction) unless a test asks for
the real 1280x720. Each frame's pixels encode the camera and the step, and the gaze walks over
the image, so crops can be checked against hand-computed slices of the decoded frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.io.episode import load_episode
from dualres.data.io.writer import LogWriter
from dualres.data.labels.annotation import Annotation, Window
from dualres.data.labels.segmentation import GmmParams
from dualres.data.labels.sidecar import sidecar_path, write_sidecar
from dualres.data.protocol.atomic import sha256_file

STEP_NS = 100_000_000
SIZE = (320, 180)


def frame(step: int, camera: str, size: tuple[int, int] = SIZE) -> np.ndarray:
    """A smooth gradient (JPEG keeps it close) whose level depends on the camera and the step."""
    width, height = size
    x = np.linspace(0, 200, width, dtype=np.float32)[None, :]
    y = np.linspace(0, 50, height, dtype=np.float32)[:, None]
    img = np.zeros((height, width, 3), np.uint8)
    img[..., 0] = (x + 0 * y).astype(np.uint8)
    img[..., 1] = (y + 0 * x + (0 if camera == "left" else 150)).astype(np.uint8)
    img[..., 2] = np.uint8((step * 20) % 250)
    return img


def gaze_track(steps: int, size: tuple[int, int] = SIZE) -> np.ndarray:
    """(steps, 4) left x, y, right x, y in px: a walk from near the top-left corner to the middle."""
    width, height = size
    t = np.linspace(0.0, 1.0, steps)
    left = np.stack([5 + t * (width / 2), 3 + t * (height / 2)], axis=1)
    right = left + [-4.0, 0.0]
    return np.hstack([left, np.clip(right, 0, None)])


def write_annotated_log(
    path: Path,
    steps: int = 12,
    *,
    size: tuple[int, int] = SIZE,
    gaze: np.ndarray | None = None,
    blink_steps: Sequence[int] = (),
    failure: tuple[int, int] | None = (5, 6),
    recovery: tuple[int, int] | None = (7, 8),
    annotations: Path | None = None,
    sidecar: bool = True,
    seed: int = 0,
) -> Path:
    """A log of ``steps`` stereo steps plus its sidecar (unless ``sidecar=False``)."""
    width, height = size
    calib = [
        CameraCalibration(width, height, 300.0, 300.0, width / 2, height / 2, b, f)
        for b, f in ((0.0, "camera_left"), (0.063, "camera_right"))
    ]
    track = gaze_track(steps, size) if gaze is None else gaze
    rng = np.random.default_rng(seed)
    speeds = np.where(np.arange(steps) % 4 < 2, 0.01, 0.002)
    pos = np.cumsum(np.stack([speeds, np.zeros(steps), np.zeros(steps)], axis=1), axis=0)
    with LogWriter(path, EpisodeMetadata(seed=seed), calib[0], calib[1]) as log:
        for i in range(steps):
            t = i * STEP_NS
            log.write_frame("left", t, frame(i, "left", size))
            log.write_frame("right", t + 1000, frame(i, "right", size))
            angle = 0.01 * i + 0.001 * rng.random()
            log.write_ee_pose(t, pos[i], (0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)))
            log.write_gripper(t, float(i >= steps // 2), 0.01)
            valid = i not in blink_steps
            log.write_gaze(t, track[i, :2], valid, track[i, 2:], valid)
    if sidecar:
        write_sidecar(make_annotation(path, failure, recovery), sidecar_path(path, annotations))
    return path


def make_annotation(
    log: Path, failure: tuple[int, int] | None, recovery: tuple[int, int] | None
) -> Annotation:
    ep = load_episode(log)
    n = len(ep)
    speed = np.full(n, np.nan)
    speed[:-1] = np.linalg.norm(np.diff(ep.ee_position, axis=0), axis=1)
    threshold = 0.005
    is_failure = np.zeros(n, bool)
    is_recovery = np.zeros(n, bool)
    left = np.zeros(n, np.int64)
    windows = []
    failure = failure if failure and failure[1] < n else None
    recovery = recovery if recovery and recovery[1] < n else None
    if failure:
        is_failure[failure[0] : failure[1] + 1] = True
        windows.append(Window("failure", failure[0], failure[1], "file"))
    if recovery:
        is_recovery[recovery[0] : recovery[1] + 1] = True
        windows.append(Window("recovery", recovery[0], recovery[1], "file"))
        if failure:
            left[failure[0] : failure[1] + 1] = recovery[1] - recovery[0] + 1
    return Annotation(
        source_log=log,
        source_sha256=sha256_file(log),
        t_ns=ep.t_ns,
        speed=speed,
        is_fast=np.nan_to_num(speed, nan=0.0) >= threshold,
        is_failure=is_failure,
        is_recovery=is_recovery,
        recovery_steps_left=left,
        threshold_m_per_step=threshold,
        threshold_rule="intersection",
        gmm=GmmParams((0.5, 0.5), (0.002, 0.01), (0.001, 0.002)),
        windows=windows,
    )


def write_logs(directory: Path, count: int, steps: int = 12, **kw: object) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    return [
        write_annotated_log(directory / f"ep{i:02d}.mcap", steps, seed=i, **kw)  # type: ignore[arg-type]
        for i in range(count)
    ]
