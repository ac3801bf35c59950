"""What the evaluator reads from the simulator: the frames the networks see, where the oracle-gaze
rung cuts the fovea, and the privileged state of the state rung.

Imports no torch (``dualres-eval --help`` reads the choices here) and the simulator only under
TYPE_CHECKING and inside the functions that need it (the evaluator is the one part of
``dualres.train`` that may import ``dualres.sim``; docs/architecture.md).
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from dualres.data.contract import flatten_sim_state
from dualres.data.io.writer import encode_jpeg
from dualres.data.vision import image as vision
from dualres.data.vision.gaze import StereoGaze

if TYPE_CHECKING:
    from dualres.sim.env import NeedleThreadingEnv
    from dualres.sim.scene import SceneLayout


class GazeSource(StrEnum):
    """Where the fovea is cut in closed loop (``dualres-eval --gaze``)."""

    PREDICTED = "predicted"  # the gaze predictor's output (Algorithm 1)
    ORACLE = "oracle"  # the operator's fixation target (the oracle-gaze rung R3)


class FrameSource(StrEnum):
    """What the networks see of each render (``dualres-eval --frames``)."""

    JPEG = "jpeg"  # the frame as dualres-sim record stores it: JPEG at its quality, decoded
    RAW = "raw"  # the render itself (every evaluation before jpeg became the default)


def oracle_gaze(env: NeedleThreadingEnv) -> StereoGaze:
    """Both eyes' gaze at the scripted operator's fixation target: the thread's grasp point until
    it is held, then the needle's eye (as dualres-sim's recorded gaze, without the tracker's
    jitter, drift, latency and blinks). A point outside an image is held at its edge; an eye that
    cannot see it (behind the camera) looks at the image's centre."""
    from dualres.sim.gaze import CameraView
    from dualres.sim.scene import camera_poses

    layout = _layout(env)
    point = (
        env.thread_vertex(layout.grasp_vertex) if env.grasped_vertex is None else env.eye_frame()[0]
    )
    left_pos, right_pos, rot = camera_poses(env.config)
    size = (env.config.width, env.config.height)
    eyes = []
    for cal, pos in zip(env.calibration, (left_pos, right_pos), strict=True):
        px = CameraView(cal, pos, rot).project(point)
        xy = np.array(size, np.float64) / 2.0 if px is None else np.asarray(px, np.float64)
        eyes.append(np.clip(xy, 0.0, np.array(size, np.float64)))
    return StereoGaze(eyes[0], eyes[1], size)


def state_of(env: NeedleThreadingEnv) -> np.ndarray:
    """What ``/sim/state`` would record now (dualres-sim record --state), flattened."""
    from dualres.sim.record import sim_state

    values: list[float] = flatten_sim_state(sim_state(env, _layout(env).grasp_vertex))
    return np.array(values, np.float64)


def _layout(env: NeedleThreadingEnv) -> SceneLayout:
    if env.layout is None:
        raise RuntimeError("the simulator has no scene yet: reset it with a seed first")
    return env.layout


def as_recorded(rgb: np.ndarray, quality: int) -> np.ndarray:
    """A rendered frame JPEG-encoded at ``quality`` and decoded, as the training shards hold it
    (dualres-sim record stores JPEG; the periphery and the fovea are cut from the decoded frame)."""
    return vision.decode_jpeg(encode_jpeg(rgb, quality))


def rendered_frames(env: NeedleThreadingEnv, frames: FrameSource) -> tuple[np.ndarray, np.ndarray]:
    """The stereo pair the networks see this step."""
    left, right = env.render_stereo()
    if FrameSource(frames) is FrameSource.JPEG:
        quality = env.config.jpeg_quality
        return as_recorded(left, quality), as_recorded(right, quality)
    return left, right
