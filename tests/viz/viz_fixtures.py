"""Tiny synthetic logs and sidecars for the viz tests (written with the shared writers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.io.writer import LogWriter, encode_jpeg
from dualres.data.labels.annotation import Annotation, Window
from dualres.data.labels.segmentation import GmmParams, label_fast
from dualres.data.labels.sidecar import sidecar_path, write_sidecar
from dualres.data.protocol.atomic import sha256_file

W, H = 160, 128  # small frames, still larger than the 142x120 fovea
STEPS = 12
STEP_NS = 100_000_000  # 10 Hz
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow")
# fast for steps 0-3, slow 4-8, fast 9-10; the last step has no next pose
STEP_DISPLACEMENT_M = [0.004] * 4 + [0.0005] * 5 + [0.004] * 2


def _calib() -> tuple[CameraCalibration, CameraCalibration]:
    left = CameraCalibration(W, H, 100.0, 100.0, W / 2, H / 2, 0.0, "camera_left")
    right = CameraCalibration(W, H, 100.0, 100.0, W / 2, H / 2, 0.063, "camera_right")
    return left, right


def _frame(step: int, eye: int) -> bytes:
    yy, xx = np.mgrid[0:H, 0:W]
    rgb = np.stack([(xx * 255 // W), (yy * 255 // H), np.full_like(xx, 40 * eye + step * 9)], -1)
    return encode_jpeg(rgb.astype(np.uint8), 80)


def write_log(
    path: Path,
    *,
    gaze: bool = True,
    rollout: bool = False,
    invalid_gaze_steps: tuple[int, ...] = (5,),
) -> Path:
    """A 12-step stereo log: frames, gaze (one blink), pose, gripper, joints, events."""
    left, right = _calib()
    positions = np.cumsum([[0.0, 0.0, 0.0]] + [[d, 0.0, 0.0] for d in STEP_DISPLACEMENT_M], 0)
    log = LogWriter(path, EpisodeMetadata(seed=1), left, right)
    with log:
        for step in range(STEPS):
            t = step * STEP_NS
            log.write_frame("left", t, _frame(step, 0))
            log.write_frame("right", t + 1_000_000, _frame(step, 1))
            if gaze:
                valid = step not in invalid_gaze_steps
                log.write_gaze(t, (20 + 10 * step, 60), valid, (15 + 10 * step, 62), valid)
            log.write_ee_pose(t, positions[step], (0.0, 0.0, 0.0, 1.0))
            log.write_gripper(t, 1.0 if step >= 6 else 0.0, 0.04 - 0.003 * step)
            log.write_joints(t, JOINTS, [0.1 * step, -0.05 * step, 0.3])
            if rollout:
                log.write_json(
                    "/rollout/predicted_gaze",
                    "dualres.Gaze",
                    t,
                    {
                        "left_x": 22.0 + 10 * step,
                        "left_y": 58.0,
                        "left_valid": True,
                        "right_x": 17.0 + 10 * step,
                        "right_y": 60.0,
                        "right_valid": True,
                    },
                )
                branch = "recovery" if step in (7, 8) else ("fast" if step < 4 else "slow")
                log.write_json(
                    "/rollout/branch",
                    "dualres.RolloutStep",
                    t,
                    {
                        "branch": branch,
                        "recovery_count": int(step >= 7),
                        "recovery_prob": 0.1,
                        "fast_prob": 0.9 if step < 4 else 0.2,
                    },
                )
        log.write_event(0, "episode_start")
        log.write_event(7 * STEP_NS + 5, "failure_start", "thread missed the eye")
        log.write_event(8 * STEP_NS, "failure_end")
        log.write_event(11 * STEP_NS, "episode_end")
    return path


def make_annotation(log_path: Path, sha256: str, threshold: float = 0.002) -> Annotation:
    speed = np.append(np.asarray(STEP_DISPLACEMENT_M), np.nan)
    is_failure = np.zeros(STEPS, bool)
    is_failure[7:9] = True
    is_recovery = np.zeros(STEPS, bool)
    is_recovery[9:11] = True
    left = np.zeros(STEPS, np.int64)
    left[7:9] = 2
    return Annotation(
        source_log=log_path,
        source_sha256=sha256,
        t_ns=np.arange(STEPS, dtype=np.int64) * STEP_NS,
        speed=speed,
        is_fast=label_fast(speed, threshold),
        is_failure=is_failure,
        is_recovery=is_recovery,
        recovery_steps_left=left,
        threshold_m_per_step=threshold,
        threshold_rule="intersection",
        gmm=GmmParams((0.5, 0.5), (0.0005, 0.004), (0.0002, 0.0008)),
        windows=[Window("failure", 7, 8, "events"), Window("recovery", 9, 10, "events")],
    )


def annotate(log_path: Path, out_dir: Path | None = None, *, sha256: str | None = None) -> Path:
    """Write the sidecar of ``log_path`` where annotate would (the labels of STEP_DISPLACEMENT_M)."""
    annotation = make_annotation(log_path, sha256 or sha256_file(log_path))
    return write_sidecar(annotation, sidecar_path(log_path, out_dir))
