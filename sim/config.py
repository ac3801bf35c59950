"""Configuration of the simulator, the scripted teleoperator and the synthetic gaze.

Defaults are the paper's setup (1280x720 stereo at 10 Hz, 500-step limit, 36.4 % failed threading
attempts) and run on a laptop CPU.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from dualres.data.errors import UsageError


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise UsageError(message)


@dataclass(frozen=True)
class TeleopConfig:
    """The scripted operator: speeds in m per 10 Hz step, distances in m."""

    failure_rate: float = 0.364  # probability that a threading attempt is aimed past the eye
    max_attempts: int = 5  # threading attempts before the operator gives up
    fast_speed_mean: float = 0.0100  # transport speed, m/step (the paper's fast GMM mean: 0.00985)
    fast_speed_sd: float = 0.0035  # m/step
    slow_speed_mean: float = 0.0021  # homing/alignment speed, m/step (paper's slow mean: 0.00208)
    slow_speed_sd: float = 0.0010  # m/step
    hand_noise_m: float = 0.0002  # per-step hand tremor, m (standard deviation per axis)
    miss_offset_m: tuple[float, float] = (0.0035, 0.0065)  # lateral aim error of a miss, m
    # DART-style noise (a departure, off by default): each step of the phases the operator steers
    # by feedback is executed with Gaussian noise of this many times the step's length (per axis)
    dart_noise: float = 0.0

    def __post_init__(self) -> None:
        _check(
            0.0 <= self.failure_rate < 1.0,
            f"failure_rate must be in [0, 1), got {self.failure_rate}",
        )
        _check(self.dart_noise >= 0.0, f"dart_noise must be >= 0, got {self.dart_noise}")
        _check(self.max_attempts >= 1, f"max_attempts must be >= 1, got {self.max_attempts}")
        _check(
            self.fast_speed_mean > self.slow_speed_mean > 0.0,
            "need fast_speed_mean > slow_speed_mean > 0, got "
            f"{self.fast_speed_mean} and {self.slow_speed_mean}",
        )


@dataclass(frozen=True)
class GazeConfig:
    """The synthetic eye tracker: full-resolution pixels, seconds."""

    rate_hz: float = 45.0  # tracker sample rate, independent of the 10 Hz frames
    jitter_px: float = 2.0  # fixation jitter per sample (standard deviation per axis), px
    drift_px: float = 2.0  # slow fixational drift shared by both eyes (stationary sd), px
    saccade_latency_steps: tuple[int, int] = (1, 2)  # steps the eyes lag a target change (incl.)
    blink_rate_hz: float = 0.25  # blinks per second (a blink makes samples invalid)
    blink_duration_s: tuple[float, float] = (0.10, 0.20)  # uniform range, s

    def __post_init__(self) -> None:
        _check(self.rate_hz > 0.0, f"gaze rate_hz must be > 0, got {self.rate_hz}")
        _check(self.jitter_px >= 0.0, f"gaze jitter_px must be >= 0, got {self.jitter_px}")
        lo, hi = self.saccade_latency_steps
        _check(0 <= lo <= hi, f"saccade_latency_steps must be 0 <= lo <= hi, got {(lo, hi)}")


@dataclass(frozen=True)
class SimConfig:
    """The needle-threading environment. Lengths in m, angles in degrees, images in pixels."""

    width: int = 1280  # image width of each camera, px
    height: int = 720  # image height of each camera, px
    clearance_m: float = 0.0016  # eye opening width minus thread diameter, m
    render: bool = True  # False: physics only (no GL context, render_stereo() refuses)
    physics_timestep_s: float = 0.002  # MuJoCo integration step, s
    step_rate_hz: float = 10.0  # teleoperation / policy steps per second
    max_steps: int = 500  # step limit of an episode (the paper's)
    fovy_deg: float = 60.0  # vertical field of view (16:9 gives ~91 deg horizontal)
    baseline_m: float = 0.063  # stereo baseline, ZED Mini
    thread_radius_m: float = 0.0007  # thread radius, m
    jpeg_quality: int = 85  # JPEG quality of recorded frames
    teleop: TeleopConfig = field(default_factory=TeleopConfig)  # the scripted operator
    gaze: GazeConfig = field(default_factory=GazeConfig)  # the synthetic eye tracker

    def __post_init__(self) -> None:
        _check(
            16 <= self.width <= 4096 and 16 <= self.height <= 4096,
            f"image size must be within 16..4096 px, got {self.width}x{self.height}",
        )
        _check(
            0.0002 <= self.clearance_m <= 0.005,
            f"clearance_m must be in [0.0002, 0.005] m, got {self.clearance_m}",
        )
        _check(
            0.0 < self.physics_timestep_s <= 0.01,
            f"physics_timestep_s must be in (0, 0.01], got {self.physics_timestep_s}",
        )
        substeps = 1.0 / (self.step_rate_hz * self.physics_timestep_s)
        _check(
            abs(substeps - round(substeps)) < 1e-6,
            f"1/(step_rate_hz*physics_timestep_s) must be an integer, got {substeps}",
        )
        _check(self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}")
        _check(
            1 <= self.jpeg_quality <= 100,
            f"jpeg_quality must be in [1, 100], got {self.jpeg_quality}",
        )

    @property
    def substeps(self) -> int:
        """Physics steps per teleoperation step."""
        return round(1.0 / (self.step_rate_hz * self.physics_timestep_s))

    @property
    def step_ns(self) -> int:
        """Duration of one teleoperation step, ns."""
        return round(1e9 / self.step_rate_hz)

    @property
    def eye_width_m(self) -> float:
        """Width of the needle's eye opening, m."""
        return 2.0 * self.thread_radius_m + self.clearance_m


def config_dict(config: SimConfig) -> dict[str, Any]:
    """``config`` as the JSON the recordings carry. An option that is off and newer than the
    format (``teleop.dart_noise``) is left out, so a plain recording keeps its bytes."""
    doc = asdict(config)
    if config.teleop.dart_noise == 0.0:
        del doc["teleop"]["dart_noise"]
    return doc
