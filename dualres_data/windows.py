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
``[start, end]`` seconds. :class:`~dualres_data.annotation.Window` holds inclusive step indices.

The windows file is CSV with a header ``log,kind,start,end[,unit]``; ``unit`` is ``step``
(the default when the column is absent) or ``s``. Blank lines and lines starting with ``#`` are
ignored. ``log`` names a log by path (relative to the windows file or the working directory),
file name or stem.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .annotation import Window
from .contract import EventKind
from .errors import ContractError, UsageError
from .records import TaskEvent

FAILURE, RECOVERY = "failure", "recovery"
KINDS = (FAILURE, RECOVERY)
SOURCE_EVENTS, SOURCE_FILE, SOURCE_PROPOSAL = "events", "file", "proposal"
UNITS = {"step": "step", "steps": "step", "s": "s", "sec": "s", "seconds": "s"}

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


# -- source 2: a windows file ---------------------------------------------------------------------
@dataclass(frozen=True)
class WindowRow:
    """One row of a windows file, as written (``line`` is its 1-based line number)."""

    path: Path  # the windows file
    line: int
    log: str
    kind: str
    start: float
    end: float
    unit: str  # "step" or "s"

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"


def read_windows_file(path: str | os.PathLike[str]) -> list[WindowRow]:
    """Parse a windows file. Raises ContractError listing every bad row (one line each)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the windows file ({exc.strerror})") from exc
    lines = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        return []
    reader = csv.reader(io.StringIO("\n".join(line for _, line in lines)))
    header = [h.strip().lower() for h in next(reader)]
    missing = [c for c in ("log", "kind", "start", "end") if c not in header]
    if missing:
        raise ContractError(
            f"{path}:{lines[0][0]}: the header lacks column(s) {', '.join(missing)}; expected "
            "log,kind,start,end[,unit] (unit: step or s)"
        )
    col = {name: header.index(name) for name in header}
    rows: list[WindowRow] = []
    problems: list[str] = []
    for (number, _), fields in zip(lines[1:], reader, strict=True):
        where = f"{path}:{number}"
        cells = [f.strip() for f in fields]
        if len(cells) < len(header):
            problems.append(
                f"{where}: {len(cells)} columns, expected {len(header)} ({','.join(header)})"
            )
            continue
        kind = cells[col["kind"]].lower()
        unit_text = cells[col["unit"]].lower() if "unit" in col else "step"
        unit = UNITS.get(unit_text or "step")
        try:
            start, end = float(cells[col["start"]]), float(cells[col["end"]])
        except ValueError:
            problems.append(
                f"{where}: start and end must be numbers, got "
                f"{cells[col['start']]!r}, {cells[col['end']]!r}"
            )
            continue
        if kind not in KINDS:
            problems.append(f"{where}: kind must be failure or recovery, got {kind!r}")
        elif unit is None:
            problems.append(f"{where}: unit must be step or s, got {unit_text!r}")
        elif not (math.isfinite(start) and math.isfinite(end)) or start > end:
            problems.append(f"{where}: start {start:g} must not be after end {end:g}")
        elif unit == "step" and (start != int(start) or end != int(end)):
            problems.append(f"{where}: step indices must be whole numbers, got {start:g}..{end:g}")
        elif not cells[col["log"]]:
            problems.append(f"{where}: the log column is empty")
        else:
            rows.append(WindowRow(path, number, cells[col["log"]], kind, start, end, unit))
    if problems:
        raise ContractError("\n".join(problems))
    return rows


def match_rows(rows: Sequence[WindowRow], logs: Sequence[Path]) -> dict[Path, list[WindowRow]]:
    """Assign rows to the input logs. Raises ContractError for rows naming no input log."""
    out: dict[Path, list[WindowRow]] = {log: [] for log in logs}
    resolved = {log: log.resolve() for log in logs}
    problems: list[str] = []
    for row in rows:
        named = Path(row.log)
        candidates = {(row.path.parent / named).resolve(), named.resolve()}
        hits = [log for log in logs if resolved[log] in candidates]
        if not hits:
            hits = [log for log in logs if row.log in (log.name, log.stem)]
        if len(hits) == 1:
            out[hits[0]].append(row)
        elif not hits:
            problems.append(
                f"{row.where}: log {row.log!r} is not among the {len(logs)} input "
                "log(s); fix the name or add the log to the command"
            )
        else:
            problems.append(
                f"{row.where}: log {row.log!r} matches {len(hits)} input logs "
                f"({', '.join(str(h) for h in hits)}); give its path instead"
            )
    if problems:
        raise ContractError("\n".join(problems))
    return out


def windows_from_rows(rows: Sequence[WindowRow], t_ns: np.ndarray, log: Path) -> list[Window]:
    """Validate rows against the log's steps; raises ContractError listing every bad row."""
    t = np.asarray(t_ns, np.int64)
    n = int(t.size)
    windows: list[Window] = []
    problems: list[str] = []
    duration_s = (t[-1] - t[0]) / 1e9 if n else 0.0
    for row in rows:
        if row.unit == "step":
            first, last = int(row.start), int(row.end)
            if first < 0 or last > n - 1:
                problems.append(
                    f"{row.where}: {row.kind} window steps {first}..{last} is outside "
                    f"{log} (steps 0..{n - 1}); fix the row"
                )
                continue
        else:
            since = (t - t[0]) / 1e9
            eps = 1e-6
            inside = np.flatnonzero((since >= row.start - eps) & (since <= row.end + eps))
            if row.start < -eps or row.end > duration_s + eps or inside.size == 0:
                problems.append(
                    f"{row.where}: {row.kind} window {row.start:g}..{row.end:g} s is "
                    f"outside {log} (0..{duration_s:g} s from its first step); fix "
                    "the row"
                )
                continue
            first, last = int(inside[0]), int(inside[-1])
        windows.append(Window(row.kind, first, last, SOURCE_FILE))
    if problems:
        raise ContractError("\n".join(problems))
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return windows


def format_windows_file(entries: Sequence[tuple[str, Sequence[Window]]], note: str) -> str:
    """A windows file (unit ``step``) for a person to edit: one row per window, a comment line for
    a log without any. ``entries`` pairs the ``log`` column text with that log's windows."""
    out = io.StringIO()
    for line in note.splitlines():
        out.write(f"# {line}\n")
    out.write("log,kind,start,end,unit\n")
    writer = csv.writer(out, lineterminator="\n")
    for log, windows in entries:
        if not windows:
            out.write(f"# {log}: no window proposed\n")
        for w in windows:
            writer.writerow([log, w.kind, w.start_step, w.end_step, "step"])
    return out.getvalue()


# -- source 3: the automatic proposal -------------------------------------------------------------
@dataclass(frozen=True)
class RetreatDetector:
    """Finds recoveries as retreats along the threading axis in a slow phase (motion alone).

    A slow phase is a run of slow steps (short fast gaps merged), held with the gripper closed at
    its start when the gripper is known. Its axis is the dominant direction of motion in the
    phase (the first principal direction of the step displacements), pointing the way the phase
    goes overall: approaches and retries outweigh retreats. A recovery is a run of steps moving
    backwards along the axis (short pauses merged); the failure is the forward steps just before
    it that reach within ``failure_depth_m`` of the deepest point.
    """

    min_phase_steps: int = 8  # shortest slow phase searched, steps
    max_fast_gap: int = 2  # fast runs up to this long do not end a slow phase, steps
    retreat_speed_m: float = 0.0008  # backward speed along the axis that counts, m per step
    min_retreat_steps: int = 3  # shortest retreat, steps
    max_retreat_gap: int = 2  # pauses up to this long inside a retreat do not end it, steps
    min_retreat_m: float = 0.006  # least backward travel of a retreat, m
    failure_depth_m: float = 0.004  # failure = forward steps within this of the deepest point, m
    pause_in_recovery: bool = True  # a pause step just before a retreat starts the recovery
    max_failure_steps: int = 10  # longest failure window, steps

    def __post_init__(self) -> None:
        for name in ("min_phase_steps", "min_retreat_steps", "max_failure_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _merge_runs(runs: list[tuple[int, int]], max_gap: int) -> list[tuple[int, int]]:
    """Join runs separated by at most ``max_gap`` steps."""
    merged: list[tuple[int, int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] - 1 <= max_gap:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def propose_windows(
    positions_m: np.ndarray,
    is_fast: np.ndarray,
    gripper_command: np.ndarray | None = None,
    detector: RetreatDetector | None = None,
) -> list[Window]:
    """Failure/recovery windows proposed from the end-effector track (source ``proposal``)."""
    det = detector or RetreatDetector()
    p = np.asarray(positions_m, np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n < 3:
        return []
    velocity = np.zeros((n, 3))
    velocity[:-1] = np.nan_to_num(np.diff(p, axis=0))  # the action of step t moves p[t] -> p[t+1]
    slow = ~np.asarray(is_fast, bool)
    for a, b in _runs(~slow):  # merge short fast gaps inside a slow phase
        if a > 0 and b < n - 1 and b - a + 1 <= det.max_fast_gap:
            slow[a : b + 1] = True
    grip = None if gripper_command is None else np.asarray(gripper_command, np.float64)
    windows: list[Window] = []
    for a, b in _runs(slow):
        if b - a + 1 < det.min_phase_steps:
            continue
        if grip is not None and np.isfinite(grip[a]) and grip[a] < 0.5:
            continue  # the gripper is open: homing onto the thread, not threading
        step_v = velocity[a : b + 1]
        # the threading axis: the dominant direction of the back-and-forth motion in the phase,
        # pointing the way the phase goes overall (approaches and retries outweigh retreats)
        eigenvalues, eigenvectors = np.linalg.eigh(step_v.T @ step_v)
        if eigenvalues[-1] <= 1e-18:
            continue
        axis = eigenvectors[:, -1]
        along = step_v @ axis
        if along.sum() < 0:
            along = -along
        depth = np.concatenate([[0.0], np.cumsum(along)])  # depth[i] = position of step a+i
        previous_end = -1  # phase-relative end of the last recovery found
        for r0, r1 in _merge_runs(_runs(along < -det.retreat_speed_m), det.max_retreat_gap):
            travel = depth[r0] - depth[r1 + 1]
            if r1 - r0 + 1 < det.min_retreat_steps or travel < det.min_retreat_m:
                continue
            if r0 - 1 <= previous_end:
                continue  # no forward motion before it: not a retreat after a failed attempt
            peak = float(np.max(depth[r0 - 1 : r0 + 1]))
            if (
                det.pause_in_recovery
                and r0 - 2 > previous_end
                and (abs(along[r0 - 1]) < det.retreat_speed_m)
            ):
                r0 -= 1  # the operator stops on seeing the miss: the recovery has begun
            f1 = r0 - 1
            f0 = f1
            while (
                f0 - 1 > previous_end
                and f1 - (f0 - 1) + 1 <= det.max_failure_steps
                and depth[f0 - 1] >= peak - det.failure_depth_m
            ):
                f0 -= 1
            windows.append(Window(FAILURE, a + f0, a + f1, SOURCE_PROPOSAL))
            windows.append(Window(RECOVERY, a + r0, a + r1, SOURCE_PROPOSAL))
            previous_end = r1
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return windows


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


# -- scoring a proposal against ground truth ------------------------------------------------------
@dataclass
class WindowScore:
    """Counts for window-level precision/recall and step-level F1 of one kind."""

    true_windows: int = 0
    proposed_windows: int = 0
    matched_windows: int = 0  # one-to-one matches with IoU >= the match threshold
    true_steps: int = 0
    proposed_steps: int = 0
    overlap_steps: int = 0

    def add(self, other: WindowScore) -> None:
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))

    @property
    def precision(self) -> float:
        return self.matched_windows / self.proposed_windows if self.proposed_windows else 1.0

    @property
    def recall(self) -> float:
        return self.matched_windows / self.true_windows if self.true_windows else 1.0

    @property
    def step_f1(self) -> float:
        denominator = self.true_steps + self.proposed_steps
        return 2 * self.overlap_steps / denominator if denominator else 1.0


def score_windows(
    proposed: Sequence[Window],
    truth: Sequence[Window],
    n_steps: int,
    kind: str,
    min_iou: float = 0.2,
) -> WindowScore:
    """Score one kind of window of one episode (greedy one-to-one matching by IoU)."""
    prop = [w for w in proposed if w.kind == kind]
    true = [w for w in truth if w.kind == kind]
    score = WindowScore(true_windows=len(true), proposed_windows=len(prop))
    pairs = []
    for i, p in enumerate(prop):
        for j, t in enumerate(true):
            inter = min(p.end_step, t.end_step) - max(p.start_step, t.start_step) + 1
            if inter > 0:
                union = max(p.end_step, t.end_step) - min(p.start_step, t.start_step) + 1
                pairs.append((inter / union, i, j))
    used_p: set[int] = set()
    used_t: set[int] = set()
    for iou, i, j in sorted(pairs, reverse=True):
        if iou >= min_iou and i not in used_p and j not in used_t:
            used_p.add(i)
            used_t.add(j)
            score.matched_windows += 1
    mask_p = np.zeros(n_steps, bool)
    mask_t = np.zeros(n_steps, bool)
    for w in prop:
        mask_p[w.start_step : w.end_step + 1] = True
    for w in true:
        mask_t[w.start_step : w.end_step + 1] = True
    score.true_steps = int(mask_t.sum())
    score.proposed_steps = int(mask_p.sum())
    score.overlap_steps = int((mask_p & mask_t).sum())
    return score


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
