"""Shared helpers of the episode view: the eyes, the two timelines, gaze per eye."""

from __future__ import annotations

import numpy as np
import rerun as rr

from dualres.data.io.episode import Episode
from dualres.data.shards.columns import FULL_SIZE
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import EYES as EYES

from . import blueprint as bp


def times(ep: Episode, steps: np.ndarray | None = None) -> list[rr.TimeColumn]:
    """Index columns for the given steps (default: all) on both timelines."""
    steps = np.arange(len(ep)) if steps is None else np.asarray(steps, np.int64)
    return [
        rr.TimeColumn(bp.STEP, sequence=steps),
        rr.TimeColumn(bp.LOG_TIME, timestamp=ep.t_ns[steps].astype("datetime64[ns]")),
    ]


def set_time(rec: rr.RecordingStream, step: int, t_ns: int) -> None:
    rec.set_time(bp.STEP, sequence=step)
    rec.set_time(bp.LOG_TIME, timestamp=np.datetime64(int(t_ns), "ns"))


def gaze_of(ep: Episode, eye: str) -> tuple[np.ndarray, np.ndarray]:
    if eye == "left":
        return ep.gaze_left, ep.gaze_left_valid
    return ep.gaze_right, ep.gaze_right_valid


def frame_size(ep: Episode) -> tuple[int, int]:
    return ep.image_size or FULL_SIZE


def fovea_track(
    source_gaze: tuple[np.ndarray, np.ndarray] | None, size: tuple[int, int]
) -> ni.GazeTrack | None:
    """The gaze the networks' fovea is cut around, per step: network_input.track_gaze (outside the
    frame = invalid, blinks held as export holds them), or None without gaze."""
    if source_gaze is None:
        return None
    xy, valid = source_gaze
    return ni.track_gaze(xy, valid, size, ni.MAX_GAZE_HOLD_STEPS)
