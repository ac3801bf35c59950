"""An evaluation's plan, its estimate, and the trials it has finished: what ``dualres-eval``
says before the first trial and after each, and what ``--resume`` continues from.

``OUT/plan.json`` records the options that decide the trials' outcomes (the run, the seeds, the
step limit, the gaze and frame sources, the frame size, the thresholds) when the evaluation
starts; ``OUT/trials/trial_NNN.json`` the result of each trial once its rollout log is complete.
``--resume`` keeps those trials and refuses other options; a folder that holds an unfinished
evaluation is refused without ``--resume`` or ``--force``, so that two evaluations never mix.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from enum import StrEnum
from pathlib import Path
from typing import cast

from dualres.data.cli.timing import duration
from dualres.data.errors import UsageError
from dualres.data.protocol.atomic import PARTIAL_SUFFIX, write_json

from .records import TrialRecord
from .run_config import RUN_CONFIG_NAME

PLAN_NAME = "plan.json"
TRIALS_DIR = "trials"
REPORT_NAME = "report.json"
ROLLOUTS_DIR = "rollouts"
STEPS_PER_S = 8.7
"""Control steps per second of a trial with its rollout log, on a 2-core CPU at 1280x720: the
committed run's 20-trial report (models/proposed/eval/report.json: 4,302 steps in 496 s)."""


class TakeoverAt(StrEnum):
    """When the scripted operator takes the robot over from the policy (``--takeover``)."""

    MISS = "miss"  # after the policy's first miss: DAgger on the recovery branch
    APPROACH = "approach"  # in front of the eye, before the policy's attempt: DAgger on the aim
    FALSE_START = "false_start"  # where the policy's recovery starts in front of the eye, no miss
    CLOSE_IN = "close_in"  # closer than the pre-insert point: the operator pushes in from there


TAKEOVER_AT = tuple(t.value for t in TakeoverAt)  # the CLI's choices


@dataclass(frozen=True)
class EvalPlan:
    """The options that decide an evaluation's outcomes."""

    run: str
    seeds: list[int]
    max_steps: int
    gaze: str
    frames: str
    frame_size: list[int]
    gaze_refinement_steps: int
    recovery_threshold: float
    takeover: bool = False  # the scripted operator takes over from the policy (--takeover)
    takeover_at: str = "miss"  # when: after its miss, or in front of the eye (train.takeover)

    def differences(self, other: EvalPlan) -> list[str]:
        mine, theirs = asdict(self), asdict(other)
        return [f"{k}: {mine[k]!r} vs {theirs[k]!r}" for k in mine if mine[k] != theirs[k]]

    def estimate_line(self, prog: str) -> str:
        trials, steps = len(self.seeds), len(self.seeds) * self.max_steps
        seeds = (
            f"{self.seeds[0]}-{self.seeds[-1]}"
            if self.seeds == list(range(self.seeds[0], self.seeds[0] + trials))
            else ",".join(map(str, self.seeds))
        )
        return (
            f"{prog}: plan: {trials} trial(s) of at most {self.max_steps} steps on seeds {seeds}, "
            f"{self.gaze} gaze; at most about {duration(steps / STEPS_PER_S)} (the committed "
            f"run's {STEPS_PER_S} steps/s on a 2-core CPU; a trial that threads ends sooner)"
        )


def check_out(out: Path, plan: EvalPlan, *, resume: bool, force: bool) -> dict[int, TrialRecord]:
    """Refuse an output folder this evaluation may not write; the finished trials ``--resume``
    keeps, by index (none without ``--resume``)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory; choose another -o")
    ours = {PLAN_NAME, TRIALS_DIR, REPORT_NAME, ROLLOUTS_DIR, "success.png"}
    entries = (
        {p.name for p in out.iterdir() if not p.name.startswith(".")} if out.exists() else set()
    )
    entries = {e for e in entries if not e.endswith(PARTIAL_SUFFIX)}  # a killed run's temporaries
    if entries - ours:
        if RUN_CONFIG_NAME in entries:
            raise UsageError(f"{out}: is a training run, not an evaluation; choose another -o")
        raise UsageError(
            f"{out}: not an evaluation folder (it holds {sorted(entries - ours)[0]}); choose "
            "another -o"
        )
    if force:
        return {}
    if (out / REPORT_NAME).exists() and not resume:
        raise UsageError(
            f"{out}: an evaluation exists; pass --force to overwrite it or choose another -o"
        )
    if not entries & {PLAN_NAME, TRIALS_DIR, ROLLOUTS_DIR, REPORT_NAME}:
        return {}  # nothing started here
    if not resume:
        raise UsageError(
            f"{out}: holds an unfinished evaluation; pass --resume to continue it or --force to "
            "start over"
        )
    return _resumed(out, plan)


def _resumed(out: Path, plan: EvalPlan) -> dict[int, TrialRecord]:
    """``--resume``: the finished trials of the evaluation in ``out``, whose plan must be
    ``plan``."""
    saved = load_plan(out)
    if saved is None and not finished_trials(out, len(plan.seeds)):
        return {}  # stopped before its plan was written: nothing finished to keep
    if saved is None:
        raise UsageError(
            f"{out}: holds an evaluation without {PLAN_NAME}, which --resume needs; pass --force "
            "to start over"
        )
    changed = saved.differences(plan)
    if changed:
        raise UsageError(
            f"{out}/{PLAN_NAME}: --resume with other options than the evaluation's "
            f"({'; '.join(changed)}); give its options again, or --force to start over"
        )
    return finished_trials(out, len(plan.seeds))


def load_plan(out: Path) -> EvalPlan | None:
    try:
        return EvalPlan(**json.loads((out / PLAN_NAME).read_text()))
    except (OSError, ValueError, TypeError):
        return None


def save_plan(out: Path, plan: EvalPlan) -> None:
    write_json(out / PLAN_NAME, asdict(plan))


def trial_path(out: Path, index: int) -> Path:
    return out / TRIALS_DIR / f"trial_{index:03d}.json"


def save_trial(out: Path, index: int, result: TrialRecord) -> None:
    """The result of a finished trial (its rollout log complete)."""
    write_json(trial_path(out, index), result)


def finished_trials(out: Path, trials: int) -> dict[int, TrialRecord]:
    """The trials whose result and rollout log are both complete, by index."""
    done: dict[int, TrialRecord] = {}
    for index in range(trials):
        try:
            result = json.loads(trial_path(out, index).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(result, dict) and Path(str(result.get("rollout", ""))).is_file():
            done[index] = cast(TrialRecord, result)  # as save_trial wrote it
    return done


def time_left(seconds: list[float], left: int) -> str:
    """``about 3 min left``: the trials left at the mean time of those finished."""
    if not seconds or left <= 0:
        return "done" if left <= 0 else "?"
    return f"about {duration(sum(seconds) / len(seconds) * left)} left"
