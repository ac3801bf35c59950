"""Log one episode into a Rerun recording: one ``_log_<stream>()`` per stream.

Per-step series go in bulk with ``send_columns`` on two timelines, ``step`` (sequence, the step
grid) and ``log_time`` (timestamp, the log's nanoseconds). The frames and the networks' inputs
are logged by :mod:`dualres.viz.images`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import rerun as rr

from dualres.data.io.episode import Episode
from dualres.data.labels.annotation import Annotation
from dualres.data.labels.segmentation import shift_steps
from dualres.data.shards.columns import FOVEA_SIZE
from dualres.data.vision import network_input as ni

from . import blueprint as bp
from ._steps import EYES, fovea_track, frame_size, gaze_of, times
from .blueprint import MM_PER_M
from .images import log_images
from .sources import EpisodeSource

_WARN_KINDS = {"failure_start", "failure_end", "miss", "give_up"}


def log_episode(
    rec: rr.RecordingStream,
    source: EpisodeSource,
    *,
    network_stride: int = 10,
    progress: Callable[[int], None] | None = None,
) -> None:
    """Send everything about one episode to ``rec`` (whose sink is already attached)."""
    ep, annotation = source.episode, source.annotation
    rec.send_recording_name(source.log_path.stem)
    _log_notes(rec, source)
    _log_gaze(rec, ep)
    _log_fovea_boxes(rec, source)
    _log_speed(rec, ep, annotation)
    _log_labels(rec, ep, annotation)
    _log_windows(rec, ep, annotation)
    _log_joints(rec, ep)
    _log_gripper(rec, ep)
    _log_events(rec, ep)
    if source.rollout is not None:
        _log_rollout(rec, source)
    log_images(rec, source, network_stride=network_stride, progress=progress)


def _log_notes(rec: rr.RecordingStream, source: EpisodeSource) -> None:
    ep = source.episode
    lines = [f"# {source.log_path.name}", "", f"- steps: {len(ep)}"]
    lines.append(f"- sidecar: {source.sidecar_path or 'none'}")
    if source.annotation is not None:
        a = source.annotation
        lines.append(
            f"- threshold: {a.threshold_m_per_step * MM_PER_M:.3f} mm/step ({a.threshold_rule}), "
            f"{int(a.is_fast.sum())} fast / {int((~a.is_fast).sum())} slow steps, {a.shifts} shifts"
        )
    if ep.report.missing_streams:
        lines.append(f"- missing streams: {', '.join(ep.report.missing_streams)}")
    if ep.cameras != EYES:
        lines.append(f"- cameras: {', '.join(ep.cameras)} only (a one-camera log)")
    lines += ["", *(f"- **{note}**" for note in source.notes)]
    rec.log(bp.NOTES, rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
    for note in source.notes:
        rec.log(bp.EVENTS, rr.TextLog(note, level=rr.TextLogLevel.WARN), static=True)


def _log_gaze(rec: rr.RecordingStream, ep: Episode) -> None:
    """Each eye's gaze point over its own image; an invalid sample logs an empty batch (no point)."""
    if "gaze" in ep.report.missing_streams:
        return
    for eye in ep.cameras:  # a one-camera log: the left eye over the left image
        xy, valid = gaze_of(ep, eye)
        rec.log(
            bp.eye_path(bp.GAZE, eye),
            rr.Points2D.from_fields(colors=bp.GAZE_COLOR, radii=6.0),
            static=True,
        )
        rec.send_columns(
            bp.eye_path(bp.GAZE, eye),
            indexes=times(ep),
            columns=rr.Points2D.columns(positions=xy[valid]).partition(valid.astype(np.int32)),
        )


def _fast_colors(annotation: Annotation | None, n: int) -> np.ndarray:
    if annotation is None:
        return np.full(n, bp.UNLABELLED_COLOR, np.uint32)
    return np.where(annotation.is_fast, bp.FAST_COLOR, bp.SLOW_COLOR).astype(np.uint32)


def _fast_labels(annotation: Annotation | None, n: int) -> np.ndarray:
    if annotation is None:
        return np.full(n, "unlabelled")
    return np.where(annotation.is_fast, "fast", "slow")


def _log_fovea_boxes(rec: rr.RecordingStream, source: EpisodeSource) -> None:
    """The 142x120 crop window around each valid gaze point, coloured fast/slow."""
    ep, annotation = source.episode, source.annotation
    size = frame_size(ep)
    if FOVEA_SIZE[0] > size[0] or FOVEA_SIZE[1] > size[1]:
        return  # frames smaller than the fovea: there is no crop window to draw
    colors, labels = _fast_colors(annotation, len(ep)), _fast_labels(annotation, len(ep))
    half = np.array(FOVEA_SIZE, np.float64) / 2
    for eye in ep.cameras:
        track = fovea_track(source.fovea_gaze(eye), size)
        if track is None:
            return
        valid = track.usable
        origin = ni.fovea_origins(track.xy[valid], size).astype(np.float64)
        rec.send_columns(
            bp.eye_path(bp.FOVEA_BOX, eye),
            indexes=times(ep),
            columns=rr.Boxes2D.columns(
                centers=origin.reshape(-1, 2) + half,
                half_sizes=np.tile(half, (len(origin), 1)),
                colors=colors[valid],
                labels=labels[valid],
            ).partition(valid.astype(np.int32)),
        )


def _log_speed(rec: rr.RecordingStream, ep: Episode, annotation: Annotation | None) -> None:
    """Speed (mm/step) with fast/slow colouring, the threshold as a line, shifts marked."""
    if annotation is None:
        if "ee_pose" in ep.report.missing_streams:
            return
        # no sidecar: show the raw step displacement, unlabelled
        speed = np.append(np.linalg.norm(np.diff(ep.ee_position, axis=0), axis=1), np.nan)
    else:
        speed = annotation.speed
    speed_mm = speed * MM_PER_M
    rec.log(bp.SPEED, rr.SeriesLines(names="speed", colors=0x9E9E9EFF, widths=1.5), static=True)
    rec.send_columns(bp.SPEED, indexes=times(ep), columns=rr.Scalars.columns(scalars=speed_mm))
    if annotation is None:
        return
    rec.log(bp.SPEED_FAST_SLOW, rr.SeriesPoints(names="fast/slow", marker_sizes=3.0), static=True)
    rec.send_columns(
        bp.SPEED_FAST_SLOW,
        indexes=times(ep),
        columns=[
            *rr.Scalars.columns(scalars=speed_mm),
            *rr.SeriesPoints.columns(colors=_fast_colors(annotation, len(ep))),
        ],
    )
    name = f"threshold {annotation.threshold_m_per_step * MM_PER_M:.3f} mm/step ({annotation.threshold_rule})"
    rec.log(bp.THRESHOLD, rr.SeriesLines(names=name, colors=0x000000FF, widths=1.0), static=True)
    rec.send_columns(
        bp.THRESHOLD,
        indexes=times(ep),
        columns=rr.Scalars.columns(
            scalars=np.full(len(ep), annotation.threshold_m_per_step * MM_PER_M)
        ),
    )
    shifts, _ = shift_steps(annotation.is_fast)
    rec.log(
        bp.SHIFTS,
        rr.SeriesPoints(names="action shift", colors=0xFFB300FF, markers="cross", marker_sizes=6),
        static=True,
    )
    if shifts.size:
        rec.send_columns(
            bp.SHIFTS,
            indexes=times(ep, shifts),
            columns=rr.Scalars.columns(scalars=np.nan_to_num(speed_mm[shifts])),
        )


def _state_changes(values: list[str]) -> tuple[np.ndarray, list[str]]:
    """Steps where a per-step state changes, and the new states ("" = no state, a reset)."""
    steps = [i for i, v in enumerate(values) if (i == 0 and v) or (i > 0 and v != values[i - 1])]
    return np.asarray(steps, np.int64), [values[i] for i in steps]


def _send_states(rec: rr.RecordingStream, ep: Episode, path: str, values: list[str]) -> None:
    steps, states = _state_changes(values)
    rec.send_columns(path, indexes=times(ep, steps), columns=rr.StateChange.columns(state=states))


def _rgba(*colors: int) -> np.ndarray:
    return np.asarray(colors, np.uint32)


def _log_labels(rec: rr.RecordingStream, ep: Episode, annotation: Annotation | None) -> None:
    """The fast/slow lane: one state change per action shift."""
    if annotation is None:
        return
    rec.log(
        bp.MOTION_LABEL,
        rr.StateConfiguration(values=["fast", "slow"], colors=_rgba(bp.FAST_COLOR, bp.SLOW_COLOR)),
        static=True,
    )
    _send_states(rec, ep, bp.MOTION_LABEL, list(_fast_labels(annotation, len(ep))))


def _log_windows(rec: rr.RecordingStream, ep: Episode, annotation: Annotation | None) -> None:
    """Failure and recovery windows as a lane, and the recovery steps left at each failure step."""
    if annotation is None:
        return
    rec.log(
        bp.WINDOWS,
        rr.StateConfiguration(
            values=["failure", "recovery"], colors=_rgba(bp.FAILURE_COLOR, bp.RECOVERY_COLOR)
        ),
        static=True,
    )
    kinds = np.where(
        annotation.is_failure, "failure", np.where(annotation.is_recovery, "recovery", "")
    )
    _send_states(rec, ep, bp.WINDOWS, [str(k) for k in kinds])
    rec.log(bp.RECOVERY_STEPS_LEFT, rr.SeriesLines(names="recovery steps left"), static=True)
    rec.send_columns(
        bp.RECOVERY_STEPS_LEFT,
        indexes=times(ep),
        columns=rr.Scalars.columns(scalars=annotation.recovery_steps_left.astype(np.float64)),
    )


def _log_joints(rec: rr.RecordingStream, ep: Episode) -> None:
    if not ep.joint_names:
        return
    rec.log(bp.JOINTS, rr.SeriesLines(names=list(ep.joint_names)), static=True)
    rec.send_columns(bp.JOINTS, indexes=times(ep), columns=rr.Scalars.columns(scalars=ep.joints))


def _log_gripper(rec: rr.RecordingStream, ep: Episode) -> None:
    if "gripper" in ep.report.missing_streams:
        return
    series = {"command": ep.gripper_command, "opening_mm": ep.gripper_opening * MM_PER_M}
    names = {"command": "command (0 open, 1 closed)", "opening_mm": "opening (mm)"}
    for key, values in series.items():
        if not np.isfinite(values).any():
            continue
        path = f"{bp.GRIPPER}/{key}"
        rec.log(path, rr.SeriesLines(names=names[key]), static=True)
        rec.send_columns(path, indexes=times(ep), columns=rr.Scalars.columns(scalars=values))


def _log_events(rec: rr.RecordingStream, ep: Episode) -> None:
    """Task events as a text log at their own log time (and the step they fall in)."""
    if not ep.events:
        return
    t = np.asarray([e.log_time_ns for e in ep.events], np.int64)
    steps = np.asarray([ep.step_of(int(v)) for v in t], np.int64)
    text = [f"{e.kind}: {e.detail}" if e.detail else e.kind for e in ep.events]
    levels = ["WARN" if e.kind in _WARN_KINDS else "INFO" for e in ep.events]
    rec.send_columns(
        bp.EVENTS,
        indexes=[
            rr.TimeColumn(bp.STEP, sequence=steps),
            rr.TimeColumn(bp.LOG_TIME, timestamp=t.astype("datetime64[ns]")),
        ],
        columns=rr.TextLog.columns(text=text, level=levels),
    )


def _log_rollout(rec: rr.RecordingStream, source: EpisodeSource) -> None:
    """Branch taken, recovery counter and probabilities, predicted against recorded gaze."""
    ep, ro = source.episode, source.rollout
    assert ro is not None
    if any(ro.branch):
        rec.log(
            bp.BRANCH,
            rr.StateConfiguration(
                values=["fast", "slow", "recovery"],
                colors=_rgba(bp.FAST_COLOR, bp.SLOW_COLOR, bp.RECOVERY_COLOR),
            ),
            static=True,
        )
        _send_states(rec, ep, bp.BRANCH, ro.branch)
    series = {
        "recovery_count": ro.recovery_count,
        "recovery_prob": ro.recovery_prob,
        "fast_prob": ro.fast_prob,
    }
    if ro.gripper_prob is not None:
        series["gripper_prob"] = ro.gripper_prob
    for eye, predicted in zip(EYES, ro.predicted_gaze.eyes, strict=True):
        ok = np.isfinite(predicted).all(axis=1)
        if not ok.any():
            continue
        path = bp.eye_path(bp.PREDICTED_GAZE, eye)
        rec.log(
            path, rr.Points2D.from_fields(colors=bp.PREDICTED_GAZE_COLOR, radii=6.0), static=True
        )
        rec.send_columns(
            path,
            indexes=times(ep),
            columns=rr.Points2D.columns(positions=predicted[ok]).partition(ok.astype(np.int32)),
        )
        recorded, valid = gaze_of(ep, eye)
        if valid.any():
            error = np.linalg.norm(predicted - recorded, axis=1)
            series[f"gaze_error_{eye}_px"] = np.where(valid, error, np.nan)
    for key, values in series.items():
        if np.isfinite(values).any():
            path = f"{bp.ROLLOUT_SERIES}/{key}"
            rec.log(path, rr.SeriesLines(names=key), static=True)
            rec.send_columns(path, indexes=times(ep), columns=rr.Scalars.columns(scalars=values))
