"""Synthetic human-like binocular gaze from a simulated eye tracker.

Both eyes fixate the operator's current target (a world point), projected through each camera:
fixational drift shared by the eyes plus independent per-eye jitter (px), a saccade that follows a
change of target after a latency of a step or two, blinks that make samples invalid, and a tracker
clock of its own (``GazeConfig.rate_hz``, not locked to the 10 Hz frames). Pure numpy. Jitter and
drift are specified in pixels of a 1280-px-wide image and scale with the rendered width.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dualres.data.contract import CameraCalibration
from dualres.data.vision.image import gaze_inside

from .config import GazeConfig

DRIFT_TIME_CONSTANT_S = 0.5  # correlation time of the fixational drift, s


@dataclass(frozen=True)
class GazeSample:
    """One tracker sample; pixels of each camera's full-resolution image (origin top-left)."""

    t_ns: int
    left_xy: tuple[float, float]
    left_valid: bool
    right_xy: tuple[float, float]
    right_valid: bool
    target: str  # the target the eyes were fixating ("" while saccading or blinking)


@dataclass(frozen=True)
class CameraView:
    """What projection needs: intrinsics, and the camera pose as optical-frame extrinsics."""

    calibration: CameraCalibration
    position: np.ndarray  # (3,) camera centre in the world, m
    rotation: np.ndarray  # (3, 3) columns: MuJoCo camera axes (x right, y up, z backwards)

    def project(self, point_world: np.ndarray) -> tuple[float, float] | None:
        """Full-resolution pixel of a world point (m), or None behind the camera."""
        p = self.rotation.T @ (np.asarray(point_world, float) - self.position)
        optical = (p[0], -p[1], -p[2])
        if optical[2] <= 1e-6:
            return None
        return self.calibration.project(optical)


class GazeModel:
    """Produces the tracker samples of each 10 Hz step of an episode."""

    def __init__(
        self,
        config: GazeConfig,
        left: CameraView,
        right: CameraView,
        step_ns: int,
        rng: np.random.Generator,
    ) -> None:
        self.config = config
        self.views = (left, right)
        self.step_ns = step_ns
        self.rng = rng
        self.period_ns = 1e9 / config.rate_hz
        self._phase_ns = float(rng.uniform(0.0, self.period_ns))
        self._next_index = 0
        # Jitter and drift are given for 1280-px-wide images and scale with the image width.
        self.px_scale = left.calibration.width / 1280.0
        self._drift = rng.normal(0.0, config.drift_px, 2)
        self._drift_a = math.exp(-1.0 / (config.rate_hz * DRIFT_TIME_CONSTANT_S))
        self._blink_until_ns = -1
        self._current: str | None = None
        self._pending: tuple[str, int] | None = None  # (target, step at which the saccade starts)
        self._saccading = False

    def fixated_target(self, step: int, target: str) -> str:
        """The target the eyes are on at ``step`` when the operator's target is ``target``."""
        if self._current is None:
            self._current = target
        if target != self._current and (self._pending is None or self._pending[0] != target):
            lo, hi = self.config.saccade_latency_steps
            self._pending = (target, step + int(self.rng.integers(lo, hi + 1)))
        if target == self._current:
            self._pending = None
        if self._pending is not None and step >= self._pending[1]:
            self._current = self._pending[0]
            self._pending = None
            self._saccading = True
        return self._current

    def step_samples(
        self, step: int, t0_ns: int, target: str, points: Mapping[str, np.ndarray]
    ) -> list[GazeSample]:
        """Tracker samples in ``[t0_ns, t0_ns + step_ns)``; ``points``: world points of targets."""
        previous = self._current
        fixated = self.fixated_target(step, target)
        point = np.asarray(points[fixated], float)
        saccade_from = (
            np.asarray(points[previous], float)
            if (self._saccading and previous is not None and previous in points)
            else None
        )
        self._saccading = False
        c = self.config
        samples = []
        while True:
            t_ns = round(self._phase_ns + self._next_index * self.period_ns)
            if t_ns >= t0_ns + self.step_ns:
                break
            self._next_index += 1
            if t_ns < t0_ns:
                continue
            a = self._drift_a
            self._drift = a * self._drift + math.sqrt(1 - a * a) * self.rng.normal(0, c.drift_px, 2)
            if self._blink_until_ns < t_ns and self.rng.random() < c.blink_rate_hz / c.rate_hz:
                self._blink_until_ns = t_ns + round(self.rng.uniform(*c.blink_duration_s) * 1e9)
            blinking = t_ns <= self._blink_until_ns
            aim, label = point, fixated
            if saccade_from is not None:  # the first sample after a saccade starts is mid-flight
                aim, label, saccade_from = 0.5 * (point + saccade_from), "", None
            xy: list[tuple[float, float]] = []
            valid: list[bool] = []
            for view in self.views:
                pixel = view.project(aim)
                size = (view.calibration.width, view.calibration.height)
                inside = pixel is not None and bool(gaze_inside(pixel, size))
                if blinking or pixel is None or not inside:
                    xy.append((0.0, 0.0))
                    valid.append(False)
                    continue
                noise = (self.rng.normal(0.0, c.jitter_px, 2) + self._drift) * self.px_scale
                xy.append((pixel[0] + float(noise[0]), pixel[1] + float(noise[1])))
                valid.append(True)
            samples.append(
                GazeSample(t_ns, xy[0], valid[0], xy[1], valid[1], "" if blinking else label)
            )
        return samples
