"""The two per-log stages of dualres-annotate, and the mixture fitted between them.

:func:`read_track` reads a log's small topics (no image chunk is decompressed) and hashes it;
:func:`fit_threshold` fits the mixture once on the speeds pooled over all logs;
:func:`annotate_log` labels one log and writes its sidecar (kept when it is up to date). The
``*_safe`` forms return a :class:`Failed` instead of raising, so that a run on a process pool or
on Ray gathers every log's problem. Run through :func:`dualres.annotate.annotate.run_annotate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dualres.data import __version__
from dualres.data.errors import ContractError, DualresError
from dualres.data.io.episode import episode_from_reader
from dualres.data.io.reader import LogReader
from dualres.data.io.topic_map import TopicMap
from dualres.data.labels.annotation import Annotation, Window
from dualres.data.labels.segmentation import (
    FIXED,
    THRESHOLD_RULES,
    GmmParams,
    SpeedFitError,
    ThresholdChoice,
    count_shifts,
    fit_gmm,
    label_fast,
    speeds,
    threshold_value,
)
from dualres.data.labels.sidecar import sidecar_is_current, sidecar_path, write_sidecar
from dualres.data.labels.windows import (
    FAILURE,
    RECOVERY,
    SOURCE_PROPOSAL,
    RetreatDetector,
    WindowRow,
    propose_windows,
    resolve_windows,
    window_labels,
)
from dualres.data.protocol import freshness
from dualres.data.protocol.freshness import SourceHash
from dualres.data.records import TaskEvent

MIN_LOG_STEPS = 5
"""A log with fewer steps is too short to annotate (it is not a demonstration)."""


@dataclass
class Failed:
    """A per-log error carried back from a worker (message is one line per problem)."""

    message: str
    exit_code: int


# -- stage 1: read one log ------------------------------------------------------------------------
@dataclass
class LogTrack:
    """What annotate needs from one log (small arrays only)."""

    path: Path
    sha256: str
    t_ns: np.ndarray  # (N,) int64 step times
    positions: np.ndarray  # (N, 3) m
    gripper: np.ndarray  # (N,) 0 open / 1 closed, NaN unknown
    events: list[TaskEvent]
    speed: np.ndarray  # (N,) m per step, last NaN
    file_hash: SourceHash  # (size, mtime_ns, sha256) of the file when it was read


def read_track(
    path: Path, topic_map: TopicMap | None = None, known_sha: SourceHash | None = None
) -> LogTrack:
    """Read one log's step grid, end-effector track, gripper and events; hash the file.

    ``known_sha`` is the file's hash from an earlier run, reused while the file's size and
    modification time still match (:func:`dualres.data.protocol.freshness.source_hash`); the file is
    hashed after the small topics are read, so a log that cannot be annotated fails before its
    bytes are all read. Raises DualresError for a log that cannot be annotated.
    """
    with LogReader(path, topic_map) as reader:
        episode = episode_from_reader(reader)
        reader.require_intact()  # the image chunks it never reads: a damaged one is reported
    file_hash = freshness.source_hash(path, known_sha)
    n = len(episode)
    if n < MIN_LOG_STEPS:
        raise ContractError(
            f"{path}: only {n} step(s) (stereo frame pairs); annotate needs at least "
            f"{MIN_LOG_STEPS} to have speeds to fit — record a longer episode or leave it out"
        )
    return LogTrack(
        path,
        file_hash.sha256,
        episode.t_ns,
        episode.ee_position,
        episode.gripper_command,
        list(episode.events),
        speeds(episode.ee_position),
        file_hash,
    )


def read_track_safe(job: tuple[Path, TopicMap | None, SourceHash | None]) -> LogTrack | Failed:
    """:func:`read_track` of ``(path, topic_map, known_sha)``, a DualresError as :class:`Failed`."""
    path, topic_map, known_sha = job
    try:
        return read_track(path, topic_map, known_sha)
    except DualresError as exc:
        return Failed(str(exc), exc.exit_code)


# -- between the stages: one mixture over all logs ------------------------------------------------
def fit_threshold(
    tracks: Sequence[LogTrack], choice: ThresholdChoice, seed: int = 0
) -> tuple[float, GmmParams | None, dict[str, float]]:
    """Fit the mixture on the pooled speeds; returns (threshold, gmm, alternatives by rule)."""
    pooled = np.concatenate([t.speed for t in tracks]) if tracks else np.zeros(0)
    names = ", ".join(str(t.path) for t in tracks[:3]) + (" ..." if len(tracks) > 3 else "")
    try:
        gmm: GmmParams | None = fit_gmm(pooled, seed)
    except SpeedFitError as exc:
        if choice.needs_fit:
            raise ContractError(
                f"{names}: {exc}; pass --threshold NUMBER (m per step, e.g. 0.0057) instead"
            ) from exc
        gmm = None
    alternatives: dict[str, float] = {}
    if gmm is not None:
        for rule in THRESHOLD_RULES:
            try:
                alternatives[rule] = threshold_value(ThresholdChoice(rule), gmm)
            except ValueError as exc:
                if rule == choice.rule:
                    raise ContractError(f"{names}: {exc}") from exc
    if choice.rule == FIXED:
        assert choice.value is not None
        alternatives[FIXED] = choice.value
    return alternatives[choice.rule], gmm, alternatives


# -- stage 2: label one log and write its sidecar ------------------------------------------------
@dataclass(frozen=True)
class Labelling:
    """What every log is labelled with (the same for the whole run)."""

    threshold_m_per_step: float  # fast when speed >= it
    threshold_rule: str
    gmm: GmmParams | None
    alternatives: dict[str, float]  # rule -> threshold, for the shift comparison
    out_dir: Path | None
    force: bool
    detector: RetreatDetector


@dataclass
class LogResult:
    summary: dict[str, Any]
    proposed: list[Window]  # the proposal's windows, when the proposal was the source


def label_track(
    track: LogTrack, rows: Sequence[WindowRow], labelling: Labelling
) -> tuple[Annotation, str, list[str]]:
    """The annotation of one log (no file is written); returns (annotation, source, problems)."""
    is_fast = label_fast(track.speed, labelling.threshold_m_per_step)
    windows, source, problems = resolve_windows(
        track.t_ns,
        track.events,
        rows,
        track.path,
        lambda: propose_windows(track.positions, is_fast, track.gripper, labelling.detector),
    )
    labels = window_labels(len(track.t_ns), windows)
    annotation = Annotation(
        source_log=track.path,
        source_sha256=track.sha256,
        t_ns=track.t_ns,
        speed=track.speed,
        is_fast=is_fast,
        is_failure=labels.is_failure,
        is_recovery=labels.is_recovery,
        recovery_steps_left=labels.recovery_steps_left,
        threshold_m_per_step=labelling.threshold_m_per_step,
        threshold_rule=labelling.threshold_rule,
        gmm=labelling.gmm,
        windows=windows,
        tool_version=__version__,
    )
    return annotation, source, problems + labels.problems


def annotate_log(track: LogTrack, rows: Sequence[WindowRow], labelling: Labelling) -> LogResult:
    """Label one log and write its sidecar unless an up-to-date one is there."""
    annotation, source, problems = label_track(track, rows, labelling)
    out = sidecar_path(track.path, labelling.out_dir)
    status = "written"
    if not labelling.force and sidecar_is_current(out, annotation):
        status = "up to date"
    if status == "written":
        write_sidecar(annotation, out)
    windows = annotation.windows
    summary = {
        "log": str(track.path),
        "sidecar": str(out),
        "status": status,
        "source_sha256": track.sha256,
        "steps": len(annotation),
        "fast_steps": int(annotation.is_fast.sum()),
        "slow_steps": int((~annotation.is_fast).sum()),
        "shifts": annotation.shifts,
        "failure_windows": sum(w.kind == FAILURE for w in windows),
        "recovery_windows": sum(w.kind == RECOVERY for w in windows),
        "failure_steps": int(annotation.is_failure.sum()),
        "recovery_steps": int(annotation.is_recovery.sum()),
        "windows_source": source,
        "shifts_by_threshold": {
            rule: count_shifts(label_fast(track.speed, value))
            for rule, value in labelling.alternatives.items()
        },
        "problems": problems,
    }
    return LogResult(summary, windows if source == SOURCE_PROPOSAL else [])


def annotate_log_safe(job: tuple[LogTrack, Sequence[WindowRow], Labelling]) -> LogResult | Failed:
    """:func:`annotate_log` of ``(track, rows, labelling)``, a DualresError as :class:`Failed`."""
    track, rows, labelling = job
    try:
        return annotate_log(track, rows, labelling)
    except DualresError as exc:
        return Failed(str(exc), exc.exit_code)
