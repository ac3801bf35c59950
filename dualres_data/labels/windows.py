"""Failure and recovery windows (the paper, Section III-C), from three sources.

Failure: the thread passes by the needle without going through the eye; recovery: the retreat
that follows, until the next threading attempt starts. Failure steps are dropped from training,
recovery steps train their own network, and at each failure step ``recovery_steps_left`` says how
many recovery steps follow (the recovery step predictor's target).

Precedence, per log: (1) **events** in the log (``failure_start`` .. ``failure_end``,
``recovery_start`` .. ``recovery_end``), when the log has any failure/recovery event or an attempt
outcome event (a recorder that tracks attempts reports failures too); else (2) the rows of a
**windows file** a person wrote; else (3) the automatic **proposal** from motion alone
(:func:`propose_windows`, a retreat detector).

Time conventions. Events are half-open in time: a window covers the steps with
``t_start <= t_ns < t_end``. A windows file is inclusive at both ends: in unit ``step`` the step
indices ``start .. end``; in unit ``s`` the steps whose time since the first step is in
``[start, end]`` seconds. :class:`~dualres.data.labels.annotation.Window` holds inclusive step indices.

The windows file is CSV with a header ``log,kind,start,end[,unit]``; ``unit`` is ``step``
(the default when the column is absent) or ``s``. Blank lines and lines starting with ``#`` are
ignored. ``log`` names a log by path (relative to the windows file or the working directory),
file name or stem.

This module holds the events source, the labels and the precedence, and is the one to import
from: the windows file is read in ``_windows_file``, the proposal and its scoring are in
``_retreat``; the kind and source names are defined with :class:`~dualres.data.labels.annotation.Window`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..contract import EventKind
from ..records import TaskEvent
from ._retreat import RetreatDetector, WindowScore, propose_windows, score_windows
from ._windows_file import (
    UNITS,
    WindowRow,
    format_windows_file,
    match_rows,
    read_windows_file,
    windows_from_rows,
)
from .annotation import (
    FAILURE,
    KINDS,
    RECOVERY,
    SOURCE_EVENTS,
    SOURCE_FILE,
    SOURCE_PROPOSAL,
    Window,
)

_STARTS = {EventKind.FAILURE_START: FAILURE, EventKind.RECOVERY_START: RECOVERY}
_ENDS = {EventKind.FAILURE_END: FAILURE, EventKind.RECOVERY_END: RECOVERY}
AUTHORITATIVE_EVENTS = frozenset(
    {
        *map(str, _STARTS),
        *map(str, _ENDS),
        EventKind.THREAD_ATTEMPT,
        EventKind.MISS,
        EventKind.SUCCESS,
        EventKind.GIVE_UP,
    }
)
"""Event kinds that make a log's events the source of its windows (even zero windows)."""


# -- source 1: events -----------------------------------------------------------------------------
def has_window_events(events: Iterable[TaskEvent]) -> bool:
    """True when the events say where the failures are (or that there were none)."""
    return any(e.kind in AUTHORITATIVE_EVENTS for e in events)


def windows_from_events(
    t_ns: np.ndarray, events: Sequence[TaskEvent]
) -> tuple[list[Window], list[str]]:
    """Windows from ``*_start`` / ``*_end`` events; returns (windows, problems).

    Steps with ``t_start <= t_ns < t_end``. A start without an end runs to the last step; an end
    without a start is ignored; both are reported in the problems.
    """
    t = np.asarray(t_ns, np.int64)
    windows: list[Window] = []
    problems: list[str] = []
    open_at: dict[str, int] = {}
    for event in sorted(events, key=lambda e: e.log_time_ns):
        if event.kind in _STARTS:
            kind = _STARTS[EventKind(event.kind)]
            if kind in open_at:
                problems.append(
                    f"{kind}_start at t={event.log_time_ns} ns while a {kind} window "
                    f"is open since t={open_at[kind]} ns; the earlier one ends here"
                )
                _add_time_window(windows, problems, t, kind, open_at.pop(kind), event.log_time_ns)
            open_at[kind] = event.log_time_ns
        elif event.kind in _ENDS:
            kind = _ENDS[EventKind(event.kind)]
            if kind not in open_at:
                problems.append(
                    f"{kind}_end at t={event.log_time_ns} ns without a {kind}_start; ignored"
                )
                continue
            _add_time_window(windows, problems, t, kind, open_at.pop(kind), event.log_time_ns)
    for kind, start in sorted(open_at.items(), key=lambda kv: kv[1]):
        problems.append(
            f"{kind}_start at t={start} ns has no {kind}_end; the window runs to the last step"
        )
        _add_time_window(windows, problems, t, kind, start, None)
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return windows, problems


def _add_time_window(
    windows: list[Window],
    problems: list[str],
    t: np.ndarray,
    kind: str,
    start_ns: int,
    end_ns: int | None,
) -> None:
    first = int(np.searchsorted(t, start_ns, side="left"))
    last = t.size - 1 if end_ns is None else int(np.searchsorted(t, end_ns, side="left")) - 1
    if first > last:
        problems.append(f"{kind} window [{start_ns}, {end_ns}) ns holds no step; ignored")
        return
    windows.append(Window(kind, first, last, SOURCE_EVENTS))


# -- labels ---------------------------------------------------------------------------------------
@dataclass
class WindowLabels:
    is_failure: np.ndarray  # (N,) bool
    is_recovery: np.ndarray  # (N,) bool
    recovery_steps_left: np.ndarray  # (N,) int64, at failure steps: the recovery steps that follow
    problems: list[str]


def window_labels(n_steps: int, windows: Sequence[Window]) -> WindowLabels:
    """Per-step labels. Where a failure and a recovery window overlap, the step is recovery.

    Each failure window is paired with the first recovery window that starts after its start and
    before the next failure window; its steps get that recovery window's length.
    """
    is_failure = np.zeros(n_steps, bool)
    is_recovery = np.zeros(n_steps, bool)
    left = np.zeros(n_steps, np.int64)
    problems: list[str] = []
    failures = sorted((w for w in windows if w.kind == FAILURE), key=lambda w: w.start_step)
    recoveries = sorted((w for w in windows if w.kind == RECOVERY), key=lambda w: w.start_step)
    for w in failures:
        is_failure[w.start_step : w.end_step + 1] = True
    for w in recoveries:
        is_recovery[w.start_step : w.end_step + 1] = True
    overlap = int(np.count_nonzero(is_failure & is_recovery))
    if overlap:
        problems.append(
            f"{overlap} step(s) in both a failure and a recovery window: labelled recovery"
        )
    is_failure &= ~is_recovery
    for i, w in enumerate(failures):
        next_failure = failures[i + 1].start_step if i + 1 < len(failures) else n_steps
        after = [r for r in recoveries if w.start_step < r.start_step <= next_failure]
        if not after:
            problems.append(
                f"failure window steps {w.start_step}..{w.end_step} has no recovery "
                "window after it: recovery_steps_left is 0"
            )
            continue
        steps = np.arange(w.start_step, w.end_step + 1)
        steps = steps[is_failure[steps]]
        left[steps] = after[0].end_step - after[0].start_step + 1
    return WindowLabels(is_failure, is_recovery, left, problems)


# -- precedence -----------------------------------------------------------------------------------
def resolve_windows(
    t_ns: np.ndarray,
    events: Sequence[TaskEvent],
    rows: Sequence[WindowRow],
    log: Path,
    proposal: Callable[[], list[Window]],
) -> tuple[list[Window], str, list[str]]:
    """The windows of one log by precedence events > windows file > proposal.

    Returns (windows, source, problems); ``proposal`` is only called when it is needed.
    """
    if has_window_events(events):
        windows, problems = windows_from_events(t_ns, events)
        if rows:
            problems.append(
                f"{len(rows)} windows-file row(s) ignored: the log's events take "
                f"precedence ({rows[0].where})"
            )
        return windows, SOURCE_EVENTS, problems
    if rows:
        return windows_from_rows(rows, t_ns, log), SOURCE_FILE, []
    return proposal(), SOURCE_PROPOSAL, []


__all__ = [
    "AUTHORITATIVE_EVENTS",
    "FAILURE",
    "KINDS",
    "RECOVERY",
    "SOURCE_EVENTS",
    "SOURCE_FILE",
    "SOURCE_PROPOSAL",
    "UNITS",
    "RetreatDetector",
    "WindowLabels",
    "WindowRow",
    "WindowScore",
    "format_windows_file",
    "has_window_events",
    "match_rows",
    "propose_windows",
    "read_windows_file",
    "resolve_windows",
    "score_windows",
    "window_labels",
    "windows_from_events",
    "windows_from_rows",
]
