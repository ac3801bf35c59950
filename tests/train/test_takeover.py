"""DAgger on the recovery branch (dualres.train.takeover): the committed policy drives, the
scripted operator takes over after its miss, and the episode is a demonstration log whose
failure and recovery windows start where the simulator says the policy missed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dualres.data.contract import EventKind
from dualres.data.io.reader import LogReader
from dualres.data.labels.windows import windows_from_events
from dualres.train.evaluate import TrialResult, after_miss

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "models" / "proposed"


def _trial(thread: bool, *kinds: str) -> TrialResult:
    events = [{"t_ns": 100 * i, "kind": k} for i, k in enumerate(kinds)]
    return TrialResult(
        seed=0,
        steps=1,
        pick_success=True,
        thread_success=thread,
        steps_per_branch={},
        recoveries_started=0,
        recovery_ended_in_success=0,
        control_seconds=1.0,
        total_seconds=1.0,
        rollout="",
        events=events,  # type: ignore[arg-type]
    )


def test_after_miss_counts_the_recoveries_that_follow_a_miss_and_the_later_threads() -> None:
    figures = after_miss(
        [
            _trial(True, "miss", "recovery_start", "success"),  # missed, recovered, threaded
            _trial(False, "miss", "miss"),  # two misses, no recovery
            _trial(True, "success"),  # threaded at once
            _trial(False, "recovery_start", "miss"),  # a recovery before the miss: not after it
        ]
    )
    assert figures == {
        "misses": 4,
        "followed_by_recovery": 1,
        "trials_missing_first_attempt": 3,
        "of_which_threaded": 1,
    }


@pytest.mark.slow
def test_the_operator_takes_over_after_the_policys_miss(tmp_path: Path) -> None:
    """Seed 200001: the committed policy's tip passes 37 mm beside the eye at step 91 (no
    simulator ``miss`` event, farther off than it reports); the operator takes over, backs off
    and threads."""
    import torch

    from dualres.policy import Policy
    from dualres.train.takeover import POLICY_STEPS_AFTER_MISS, record_takeover

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    policy = Policy.from_run(COMMITTED)
    path = tmp_path / "takeover.mcap"
    result = record_takeover(policy, 200001, path, 200, (1280, 720))
    assert result.recoveries_started == 1 and result.pick_success
    kinds = [e["kind"] for e in result.events]
    first_failure = kinds.index(EventKind.FAILURE_START)
    assert kinds[first_failure - 1] == EventKind.THREAD_ATTEMPT
    assert "the policy's" in str(result.events[first_failure - 1].get("detail"))
    assert kinds.index(EventKind.RECOVERY_START) > first_failure
    with LogReader(path) as reader:
        reader.require_intact()
        events = list(reader.events())
        t_ns = reader.image_times("left")
    windows, problems = windows_from_events(t_ns, events)
    assert problems == []
    failure = next(w for w in windows if w.kind == "failure")
    recovery = next(w for w in windows if w.kind == "recovery")
    policy_steps = sum(result.steps_per_branch.values())
    low, high = POLICY_STEPS_AFTER_MISS
    # the failure window starts at the policy's miss; the policy drove on for low..high steps
    assert failure.start_step + low <= policy_steps <= failure.start_step + high + 1
    assert recovery.start_step > failure.end_step


def test_takeover_refuses_the_oracle_gaze(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "dualres.train.cli_eval", str(COMMITTED), "--takeover"]
        + ["--gaze", "oracle", "-o", str(tmp_path / "ev")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("dualres-eval: error: --takeover")
    assert not (tmp_path / "ev").exists()


@pytest.mark.slow
def test_the_operator_takes_over_in_front_of_the_eye_and_export_keeps_its_steps(
    tmp_path: Path,
) -> None:
    """``--takeover approach``: the committed policy picks and carries the thread; once its tip
    is in front of the eye (within the drawn distance), the operator takes over and makes the
    attempt. ``dualres-export --after-takeover`` leaves the policy's steps out of the rows."""
    import numpy as np
    import torch

    from dualres.annotate.cli_annotate import main as annotate
    from dualres.data.shards.manifest import load_manifest
    from dualres.export.cli_export import main as export
    from dualres.policy import Policy
    from dualres.train.eval_plan import TakeoverAt
    from dualres.train.takeover import record_takeover

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = tmp_path / "logs" / "approach.mcap"
    path.parent.mkdir()
    policy = Policy.from_run(COMMITTED)
    result = record_takeover(policy, 200002, path, 300, (1280, 720), TakeoverAt.APPROACH)
    kinds = [e["kind"] for e in result.events]
    assert result.pick_success and kinds.count(EventKind.TAKEOVER) == 1
    takeover = kinds.index(EventKind.TAKEOVER)
    assert kinds.index(EventKind.PICK_SUCCESS) < takeover < kinds.index(EventKind.THREAD_ATTEMPT)
    assert "the policy's" not in str(result.events[takeover + 1].get("detail"))  # its own attempt
    with LogReader(path) as reader:
        reader.require_intact()
        t_ns = np.asarray(reader.image_times("left"))
    policy_steps = int((t_ns < result.events[takeover]["t_ns"]).sum())
    assert policy_steps == sum(result.steps_per_branch.values())

    assert annotate([str(path), "-q"]) == 0
    whole, operator = tmp_path / "whole", tmp_path / "operator"
    assert export([str(path), "-o", str(whole), "-q"]) == 0
    assert export([str(path), "-o", str(operator), "--after-takeover", "-q"]) == 0
    rows_whole = load_manifest(whole).to_json()["rows"]["total"]
    dropped = load_manifest(operator).to_json()["dropped"]
    assert dropped["before_takeover"] == policy_steps
    assert load_manifest(operator).to_json()["rows"]["total"] == rows_whole - policy_steps


@pytest.mark.slow
def test_an_episode_the_operator_never_took_over_exports_no_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Within 20 steps the policy never reaches the eye: the episode was the policy's to its end,
    its ``takeover`` event is the last before ``episode_end``, and ``--after-takeover`` keeps
    none of its steps (alone, nothing is left to export: one line, exit 1)."""
    import torch

    from dualres.annotate.cli_annotate import main as annotate
    from dualres.export.cli_export import main as export
    from dualres.policy import Policy
    from dualres.train.eval_plan import TakeoverAt
    from dualres.train.takeover import record_takeover

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = tmp_path / "logs" / "never.mcap"
    path.parent.mkdir()
    result = record_takeover(
        Policy.from_run(COMMITTED), 200002, path, 20, (1280, 720), TakeoverAt.APPROACH
    )
    kinds = [e["kind"] for e in result.events]
    assert kinds[-2:] == [EventKind.TAKEOVER, EventKind.EPISODE_END]
    assert result.recoveries_started == 0
    assert annotate([str(path), "-q"]) == 0
    capsys.readouterr()
    assert export([str(path), "-o", str(tmp_path / "shards"), "--after-takeover", "-q"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "no sample to export" in line and "20 for before_takeover" in line


@pytest.mark.slow
def test_the_operator_takes_over_at_the_policys_false_start(tmp_path: Path) -> None:
    """``--takeover false_start``: on seed 200012 the DAgger-on-the-approach run's recovery
    classifier fires in front of the eye before any miss (its evaluation then loops on such
    recoveries to the step limit); the operator takes over at that step, from that state, and
    makes the attempt itself. The policy's step that started the recovery is not executed."""
    import numpy as np
    import torch

    from dualres.policy import Policy
    from dualres.train.eval_plan import TakeoverAt
    from dualres.train.takeover import record_takeover

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = tmp_path / "logs" / "false_start.mcap"
    path.parent.mkdir()
    policy = Policy.from_run(REPO / "models" / "proposed_dagger_approach")
    result = record_takeover(policy, 200012, path, 300, (1280, 720), TakeoverAt.FALSE_START)
    kinds = [e["kind"] for e in result.events]
    assert kinds.count(EventKind.TAKEOVER) == 1
    takeover = kinds.index(EventKind.TAKEOVER)
    assert "false start" in str(result.events[takeover]["detail"])
    assert kinds.index(EventKind.PICK_SUCCESS) < takeover < kinds.index(EventKind.THREAD_ATTEMPT)
    assert EventKind.MISS not in kinds[:takeover]
    assert policy.recoveries_started == 1 and result.steps_per_branch["recovery"] == 0
    with LogReader(path) as reader:
        reader.require_intact()
        t_ns = np.asarray(reader.image_times("left"))
    assert int((t_ns < result.events[takeover]["t_ns"]).sum()) == sum(
        result.steps_per_branch.values()
    )


@pytest.mark.slow
def test_the_operator_takes_over_close_in_and_pushes_in_from_there(tmp_path: Path) -> None:
    """``--takeover close_in``: on seed 200012 (where the DAgger-on-the-approach run's aim stalls
    beside the eye) the policy drives until its tip is within the drawn 2-12 mm in front of the
    eye; the operator's attempt starts at that very step (no align back to the pre-insert
    point first) and goes through."""
    import torch

    from dualres.policy import Policy
    from dualres.train.eval_plan import TakeoverAt
    from dualres.train.takeover import record_takeover

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = tmp_path / "logs" / "close_in.mcap"
    path.parent.mkdir()
    policy = Policy.from_run(REPO / "models" / "proposed_dagger_approach")
    result = record_takeover(policy, 200012, path, 300, (1280, 720), TakeoverAt.CLOSE_IN)
    kinds = [e["kind"] for e in result.events]
    assert kinds.count(EventKind.TAKEOVER) == 1 and EventKind.MISS not in kinds
    takeover = kinds.index(EventKind.TAKEOVER)
    assert "close in front of the eye" in str(result.events[takeover]["detail"])
    attempt = kinds.index(EventKind.THREAD_ATTEMPT)
    assert attempt == takeover + 1
    assert result.events[attempt]["t_ns"] == result.events[takeover]["t_ns"]
    assert result.thread_success and kinds.count(EventKind.THREAD_ATTEMPT) == 1
    assert result.steps_per_branch["recovery"] == 0
