"""The synthetic eye tracker: on target within the jitter, saccade latency, blinks, own clock."""

from __future__ import annotations

import numpy as np

from dualres.sim.config import GazeConfig, SimConfig
from dualres.sim.gaze import CameraView, GazeModel
from dualres.sim.scene import calibrations, camera_poses

STEP_NS = 100_000_000


def model(config: GazeConfig, seed: int = 0) -> tuple[GazeModel, CameraView, CameraView]:
    sim = SimConfig()
    left_cal, right_cal = calibrations(sim)
    left_pos, right_pos, rot = camera_poses(sim)
    left, right = CameraView(left_cal, left_pos, rot), CameraView(right_cal, right_pos, rot)
    return GazeModel(config, left, right, STEP_NS, np.random.default_rng(seed)), left, right


POINTS = {"thread": np.array([-0.08, -0.02, 0.001]), "needle_eye": np.array([0.05, 0.07, 0.071])}


def test_fixations_land_on_the_target_within_the_jitter() -> None:
    config = GazeConfig(blink_rate_hz=0.0)
    gaze, left, right = model(config)
    samples = [
        s for k in range(100) for s in gaze.step_samples(k, k * STEP_NS, "needle_eye", POINTS)
    ]
    target_l, target_r = left.project(POINTS["needle_eye"]), right.project(POINTS["needle_eye"])
    assert target_l is not None and target_r is not None
    err_l = np.array([s.left_xy for s in samples]) - target_l
    err_r = np.array([s.right_xy for s in samples]) - target_r
    total_sd = np.hypot(config.jitter_px, config.drift_px)
    assert np.all(np.abs(err_l) < 5 * total_sd) and np.all(np.abs(err_r) < 5 * total_sd)
    assert 0.5 * total_sd < err_l.std() < 1.5 * total_sd
    assert np.all(np.abs(err_l.mean(axis=0)) < total_sd)
    # 63 mm baseline: the right eye's point sits left of the left eye's, same row
    assert target_r[0] < target_l[0] and abs(target_r[1] - target_l[1]) < 1e-6
    # tracker clock: 45 Hz, not locked to the frames
    t = np.array([s.t_ns for s in samples])
    assert len(samples) in (449, 450, 451)
    np.testing.assert_allclose(np.diff(t), 1e9 / 45, atol=1)


def test_saccade_follows_a_target_change_after_one_or_two_steps() -> None:
    for seed in range(10):
        gaze, left, _ = model(GazeConfig(blink_rate_hz=0.0), seed)
        for k in range(5):
            gaze.step_samples(k, k * STEP_NS, "thread", POINTS)
        labels = []
        for k in range(5, 10):
            samples = gaze.step_samples(k, k * STEP_NS, "needle_eye", POINTS)
            labels.append(samples[-1].target)
        lag = labels.index("needle_eye")
        assert 1 <= lag <= 2, labels


def test_blinks_make_samples_invalid() -> None:
    gaze, _, _ = model(GazeConfig(blink_rate_hz=1.0), seed=3)
    samples = [s for k in range(300) for s in gaze.step_samples(k, k * STEP_NS, "thread", POINTS)]
    invalid = np.array([not s.left_valid for s in samples])
    assert np.array_equal(invalid, [not s.right_valid for s in samples])  # both eyes blink
    # ~1 blink/s of 0.1-0.2 s: 10-20 % of samples
    assert 0.05 < invalid.mean() < 0.3


def test_same_seed_same_gaze() -> None:
    runs = []
    for _ in range(2):
        gaze, _, _ = model(GazeConfig(), seed=11)
        runs.append(
            [s for k in range(20) for s in gaze.step_samples(k, k * STEP_NS, "thread", POINTS)]
        )
    assert runs[0] == runs[1]
