"""Failure/recovery windows: events, a person's windows file, the proposal, precedence, labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualres.data.errors import ContractError, UsageError
from dualres.data.labels.annotation import Window
from dualres.data.labels.windows import (
    RetreatDetector,
    format_windows_file,
    has_window_events,
    match_rows,
    propose_windows,
    read_windows_file,
    resolve_windows,
    score_windows,
    window_labels,
    windows_from_events,
    windows_from_rows,
)
from dualres.data.records import TaskEvent

STEP = 100_000_000
T = np.arange(40, dtype=np.int64) * STEP + 5 * STEP  # 40 steps, starting at 0.5 s


def ev(step: float, kind: str) -> TaskEvent:
    return TaskEvent(int(5 * STEP + step * STEP), kind)


# -- events ---------------------------------------------------------------------------------------
def test_events_are_half_open_in_time() -> None:
    events = [
        ev(10, "failure_start"),
        ev(14, "failure_end"),
        ev(14, "recovery_start"),
        ev(20.5, "recovery_end"),
        ev(30, "success"),
    ]
    windows, problems = windows_from_events(T, events)
    assert windows == [Window("failure", 10, 13, "events"), Window("recovery", 14, 20, "events")]
    assert problems == []


def test_unmatched_events_are_reported() -> None:
    windows, problems = windows_from_events(T, [ev(3, "recovery_end"), ev(30, "failure_start")])
    assert windows == [Window("failure", 30, 39, "events")]
    assert any("recovery_end at t=" in p and "without a recovery_start" in p for p in problems)
    assert any("has no failure_end; the window runs to the last step" in p for p in problems)


def test_which_events_are_authoritative() -> None:
    assert not has_window_events([ev(0, "episode_start"), ev(1, "grasp")])
    assert has_window_events([ev(0, "episode_start"), ev(30, "success")])  # no failure at all
    assert has_window_events([ev(5, "failure_start")])


# -- windows file ---------------------------------------------------------------------------------
def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "windows.csv"
    path.write_text(text)
    return path


def test_windows_file_steps_and_seconds(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "# a person's corrections\nlog,kind,start,end,unit\n"
        "ep.mcap,failure,10,13,step\n\nep.mcap,Recovery,1.4,2.0,s\n",
    )
    rows = read_windows_file(path)
    assert [(r.line, r.kind, r.unit) for r in rows] == [
        (3, "failure", "step"),
        (5, "recovery", "s"),
    ]
    windows = windows_from_rows(rows, T, Path("ep.mcap"))
    # seconds from the first step, inclusive: 1.4 s .. 2.0 s are steps 14..20
    assert windows == [Window("failure", 10, 13, "file"), Window("recovery", 14, 20, "file")]


def test_windows_file_without_unit_column_is_in_steps(tmp_path: Path) -> None:
    rows = read_windows_file(write(tmp_path, "log,kind,start,end\nep,failure,1,2\n"))
    assert rows[0].unit == "step"


def test_windows_file_bad_rows_are_all_reported(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "log,kind,start,end,unit\nep,slip,1,2,step\nep,failure,5,2,step\n"
        "ep,failure,a,2,step\nep,failure,1,2,min\nep,recovery,1.5,3,step\n",
    )
    with pytest.raises(ContractError) as info:
        read_windows_file(path)
    lines = str(info.value).splitlines()
    assert len(lines) == 5
    assert lines[0] == f"{path}:2: kind must be failure or recovery, got 'slip'"
    assert "must not be after end" in lines[1]
    assert "must be numbers" in lines[2]
    assert "unit must be step or s, got 'min'" in lines[3]
    assert "whole numbers" in lines[4]


def test_windows_file_header_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ContractError, match=r"windows.csv:1: the header lacks column\(s\) end"):
        read_windows_file(write(tmp_path, "log,kind,start\n"))
    with pytest.raises(UsageError, match="cannot read the windows file"):
        read_windows_file(tmp_path / "nope.csv")


def test_window_outside_the_episode(tmp_path: Path) -> None:
    rows = read_windows_file(
        write(tmp_path, "log,kind,start,end,unit\nep,failure,35,45,step\nep,recovery,3.5,4.5,s\n")
    )
    with pytest.raises(ContractError) as info:
        windows_from_rows(rows, T, Path("ep.mcap"))
    lines = str(info.value).splitlines()
    assert lines[0].endswith(
        "failure window steps 35..45 is outside ep.mcap (steps 0..39); fix the row"
    )
    assert (
        "recovery window 3.5..4.5 s is outside ep.mcap (0..3.9 s from its first step)" in lines[1]
    )


def test_rows_naming_a_missing_or_ambiguous_log(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    logs = [tmp_path / "a" / "ep.mcap", tmp_path / "b" / "ep.mcap", tmp_path / "other.mcap"]
    path = write(
        tmp_path,
        "log,kind,start,end\nmissing.mcap,failure,1,2\nep,failure,1,2\n"
        "a/ep.mcap,failure,1,2\nother,recovery,3,4\n",
    )
    with pytest.raises(ContractError) as info:
        match_rows(read_windows_file(path), logs)
    lines = str(info.value).splitlines()
    assert lines[0] == (
        f"{path}:2: log 'missing.mcap' is not among the 3 input log(s); fix the "
        "name or add the log to the command"
    )
    assert "matches 2 input logs" in lines[1]
    assert len(lines) == 2
    good = match_rows(
        read_windows_file(
            write(tmp_path, "log,kind,start,end\na/ep.mcap,failure,1,2\nother,recovery,3,4\n")
        ),
        logs,
    )
    assert [len(good[log]) for log in logs] == [1, 0, 1]


def test_format_then_read_round_trip(tmp_path: Path) -> None:
    windows = [Window("failure", 3, 5, "proposal"), Window("recovery", 6, 9, "proposal")]
    text = format_windows_file([("logs/ep1.mcap", windows), ("logs/ep2.mcap", [])], "note\nline 2")
    assert "# logs/ep2.mcap: no window proposed" in text
    rows = read_windows_file(write(tmp_path, text))
    assert [(r.log, r.kind, int(r.start), int(r.end)) for r in rows] == [
        ("logs/ep1.mcap", "failure", 3, 5),
        ("logs/ep1.mcap", "recovery", 6, 9),
    ]


# -- precedence -----------------------------------------------------------------------------------
def test_precedence_events_then_file_then_proposal(tmp_path: Path) -> None:
    rows = read_windows_file(write(tmp_path, "log,kind,start,end\nep,failure,1,2\n"))
    proposed = [Window("recovery", 30, 33, "proposal")]
    calls: list[int] = []

    def proposal() -> list[Window]:
        calls.append(1)
        return proposed

    events = [ev(10, "failure_start"), ev(12, "failure_end")]
    windows, source, problems = resolve_windows(T, events, rows, Path("ep"), proposal)
    assert (source, windows) == ("events", [Window("failure", 10, 11, "events")])
    assert "1 windows-file row(s) ignored: the log's events take precedence" in problems[0]
    windows, source, _ = resolve_windows(T, [ev(0, "grasp")], rows, Path("ep"), proposal)
    assert (source, windows) == ("file", [Window("failure", 1, 2, "file")])
    assert calls == []  # the proposal is not computed when another source applies
    windows, source, _ = resolve_windows(T, [], [], Path("ep"), proposal)
    assert (source, windows) == ("proposal", proposed)


# -- the proposal ---------------------------------------------------------------------------------
def threading_track() -> tuple[np.ndarray, np.ndarray]:
    """Fast transport, a slow approach along +x, an overshoot, a retreat, a retry; slow = True."""
    v: list[list[float]] = [[0.0, 0.01, 0.0]] * 10  # fast transport along +y
    v += [[0.002, 0, 0]] * 8  # slow approach along +x
    v += [[0.002, 0, 0]] * 3 + [[0.0003, 0, 0]] * 2  # passes by the eye, stops (failure)
    v += [[-0.003, 0, 0]] * 6  # retreat (recovery)
    v += [[0.0005, 0.0002, 0]] * 2 + [[0.002, 0, 0]] * 10  # re-aim, retry
    p = np.concatenate([[[0.0, 0.0, 0.0]], np.cumsum(v, axis=0)])
    fast = np.linalg.norm(np.diff(p, axis=0), axis=1) >= 0.005
    return p, np.append(fast, fast[-1])


def test_proposal_finds_the_retreat_and_the_overshoot() -> None:
    p, fast = threading_track()
    # recovery: the last pause step (22) and the steps 23..28 that move backwards; failure: the
    # forward steps within 4 mm of the deepest point
    assert propose_windows(p, fast) == [
        Window("failure", 20, 21, "proposal"),
        Window("recovery", 22, 28, "proposal"),
    ]
    assert propose_windows(p, fast, detector=RetreatDetector(pause_in_recovery=False)) == [
        Window("failure", 20, 22, "proposal"),
        Window("recovery", 23, 28, "proposal"),
    ]


def test_proposal_ignores_phases_with_the_gripper_open_and_small_wobbles() -> None:
    p, fast = threading_track()
    assert propose_windows(p, fast, gripper_command=np.zeros(len(p))) == []
    small = RetreatDetector(min_retreat_m=0.05)
    assert propose_windows(p, fast, detector=small) == []
    assert propose_windows(p[:2], fast[:2]) == []


def test_detector_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="min_retreat_steps must be at least 1, got 0"):
        RetreatDetector(min_retreat_steps=0)


# -- labels ---------------------------------------------------------------------------------------
def test_recovery_steps_left_at_failure_steps() -> None:
    windows = [
        Window("failure", 2, 4, "events"),
        Window("recovery", 5, 9, "events"),
        Window("failure", 15, 16, "events"),
        Window("recovery", 16, 18, "events"),
        Window("failure", 25, 26, "events"),
    ]
    labels = window_labels(30, windows)
    assert labels.is_failure[2:5].all() and not labels.is_failure[5:15].any()
    assert labels.recovery_steps_left[2:5].tolist() == [5, 5, 5]
    assert labels.is_recovery[16] and not labels.is_failure[16]  # overlap -> recovery
    assert labels.recovery_steps_left[15] == 3 and labels.recovery_steps_left[16] == 0
    assert labels.recovery_steps_left[25:27].tolist() == [0, 0]
    assert int(labels.recovery_steps_left.sum()) == 15 + 3
    assert labels.problems == [
        "1 step(s) in both a failure and a recovery window: labelled recovery",
        "failure window steps 25..26 has no recovery window after it: recovery_steps_left is 0",
    ]


# -- scoring --------------------------------------------------------------------------------------
def test_score_windows() -> None:
    truth = [Window("failure", 10, 13, "events"), Window("failure", 30, 33, "events")]
    proposed = [Window("failure", 11, 14, "proposal"), Window("failure", 20, 21, "proposal")]
    score = score_windows(proposed, truth, 40, "failure")
    assert (score.matched_windows, score.precision, score.recall) == (1, 0.5, 0.5)
    assert score.step_f1 == pytest.approx(2 * 3 / (8 + 6))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 39), st.integers(0, 5)), max_size=5))
def test_a_perfect_proposal_scores_one(spans: list[tuple[int, int]]) -> None:
    windows = [Window("recovery", s, min(39, s + d), "events") for s, d in spans]
    score = score_windows(windows, windows, 40, "recovery")
    assert score.step_f1 == 1.0 and score.recall == 1.0
    labels = window_labels(40, windows)
    assert labels.is_recovery.sum() == score.true_steps
