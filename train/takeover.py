"""DAgger on the recovery branch: the policy drives, and after its own miss the scripted operator
takes over and shows what to do from there (``dualres-eval --takeover``).

The recovery classifier, the step predictor and the recovery policy learn from the operator's
misses, which are aimed past the eye on purpose. The policy's own misses leave other states (the
tip a few mm beside the eye, pushed on for as long as its recovery branch does not fire). A
takeover episode records those states with labels from the simulator: the failure window starts
at the miss the simulator detects (its ``miss`` event), the policy keeps driving for a drawn
number of steps (the states it reaches in closed loop before anything stops it), then the
operator reacts, backs off and threads as after a miss of its own, and the episode is a contract
log like a recorded demonstration's (frames, the operator's gaze through the eye tracker model,
pose, gripper, task events), which ``dualres-annotate`` and ``dualres-export`` take as they are.

The policy's own steps before the takeover are not the operator's actions; a run retrains on
these logs only the networks whose rows they label (the recovery classifier on every row, the
step predictor on the failure rows, the recovery policy on the operator's recovery rows).

DAgger on the approach (``--takeover approach``): the policy drives until it holds the thread and
its tip comes within a drawn distance of the eye's plane, then the operator aims an attempt of
its own from there. The operator's align and insert steps start from the states the slow
policy's own aim reaches; ``dualres-export --after-takeover`` leaves the policy's steps out (the
``takeover`` event marks where the operator's begin), so every row a network learns an action
from is the operator's.

DAgger at the false start (``--takeover false_start``): the policy drives until its recovery
classifier starts a recovery while the held thread's tip is still in front of the eye's plane
(no miss to recover from), and the operator aims an attempt from that state instead. Those are
the states where a recovery that backs the tip off and a slow aim that brings it back along the
same line can repeat until the step limit; the operator's rows show the slow policy another aim
from them. A miss before any false start is taken over as with ``--takeover``.

DAgger close in (``--takeover close_in``): the policy drives until its held tip is in front of
the eye by at most a drawn distance under the operator's pre-insert distance (12 mm), or until
its recovery starts without a miss that close; the operator then pushes in from where the tip
is, correcting across and up as it goes (its insert), instead of backing off to align first. The
slow policy's aim stops closing its offset across the eye 3-4 mm short while still pushing
forward; the operator's rows from those states are the correction it lacks.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from dualres.data.contract import EventKind
from dualres.data.io.reader import LogReader
from dualres.policy import Branch, Observation, Policy
from dualres.sim.config import SimConfig, TeleopConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.record import record_episode
from dualres.sim.teleop import PRE_INSERT_M, Phase, ScriptedTeleoperator, TeleopCommand

from .eval_plan import TakeoverAt
from .evaluate import TrialResult
from .records import TrialEvent
from .sim_view import FrameSource, rendered_frames

POLICY_STEPS_AFTER_MISS = (0, 8)
"""The policy keeps driving a number of steps drawn from this range (inclusive) after its miss
before the operator takes over: the failure rows then cover the states the policy pushes on to,
not only the moment of the miss."""
PASSED_BY_M = 0.06
"""A crossing of the eye's plane this close to the eye (across or up) is a miss; the simulator
reports those within 30 mm as ``miss`` events."""
APPROACH_TAKEOVER_M = (0.002, 0.03)
"""``--takeover approach``: the operator takes over once the held thread's tip is in front of
the eye's plane by at most a distance drawn per episode from this range (m): from 2 mm, where an
attempt is all but made, to 30 mm, where the policy's fast transport hands over to its slow aim."""
CLOSE_IN_TAKEOVER_M = (0.002, PRE_INSERT_M)
"""``--takeover close_in``: the operator takes over once the held thread's tip is in front of the
eye's plane by at most a distance drawn per episode from this range (m): from 2 mm to the
pre-insert point, where the operator itself starts its insert."""
DART_NOISE = 0.5  # the operator's DART-style noise, as in the committed run's demonstrations


class PolicyThenOperator:
    """A :class:`dualres.sim.record.Driver`: ``policy`` until its first miss (plus a drawn
    number of steps), or with ``at=approach`` until the held thread's tip is a drawn distance in
    front of the eye, or with ``at=false_start`` until its recovery starts in front of the eye
    without a miss, or with ``at=close_in`` until the first of a drawn distance under the
    pre-insert point and a false start that close, then ``operator``."""

    def __init__(
        self,
        env: NeedleThreadingEnv,
        operator: ScriptedTeleoperator,
        policy: Policy,
        rng: np.random.Generator,
        at: TakeoverAt = TakeoverAt.MISS,
    ) -> None:
        self.env, self.operator, self.policy, self.rng = env, operator, policy, rng
        self.at = TakeoverAt(at)
        self.miss_ns: int | None = None
        self.taken_over_at: int | None = None  # the step the operator took over at
        self.branches = {b.value: 0 for b in Branch}  # the policy's steps by branch
        self._steps_left = 0
        self._tip_before: np.ndarray | None = None
        self._approach_m = 0.0
        if self.at is TakeoverAt.APPROACH:
            self._approach_m = float(rng.uniform(*APPROACH_TAKEOVER_M))
        elif self.at is TakeoverAt.CLOSE_IN:
            self._approach_m = float(rng.uniform(*CLOSE_IN_TAKEOVER_M))

    @property
    def done(self) -> bool:
        """The operator is done, or the policy threaded without a takeover."""
        if self.taken_over_at is None:
            return self.env.thread_success
        return self.operator.done

    def act(self) -> TeleopCommand:
        if self.taken_over_at is not None:
            return self.operator.act()
        self._watch_for_a_miss()
        events: list[tuple[int, str, str]] = []
        why = "in front of the eye"
        if self.miss_ns is not None and self._steps_left <= 0:
            self.operator.take_over_after_miss(self.miss_ns, events)
            why = "after the policy's miss"
        elif self.at is TakeoverAt.APPROACH and self._in_front_of_the_eye(self._approach_m):
            self.operator.take_over_before_attempt()
        elif self.at is TakeoverAt.CLOSE_IN and self._in_front_of_the_eye(self._approach_m):
            self.operator.take_over_close_in(events)
            why = "close in front of the eye"
        else:
            self._steps_left -= 1
            command = self._policy_step()
            if command is not None:
                return command
            why = "at the policy's false start, in front of the eye"
            if self.at is TakeoverAt.CLOSE_IN:
                self.operator.take_over_close_in(events)
            else:
                self.operator.take_over_before_attempt()
        self.taken_over_at = self.env.step_count
        events.insert(0, (self.env.time_ns, EventKind.TAKEOVER, f"from the policy, {why}"))
        command = self.operator.act()
        command.events[:0] = events
        return command

    def closing_events(self) -> list[tuple[int, str, str]]:
        """An episode the operator never took over was the policy's to its end: its
        ``takeover`` event is then at the end, so that ``dualres-export --after-takeover``
        leaves every step of it out."""
        if self.taken_over_at is not None:
            return []
        return [(self.env.time_ns, EventKind.TAKEOVER, "never: the policy drove to the end")]

    def _in_front_of_the_eye(self, within_m: float) -> bool:
        """The policy holds the thread and its tip is in front of the eye's plane, at most
        ``within_m`` from it and within :data:`PASSED_BY_M` of the eye across and up."""
        tip = self._tip_before
        if tip is None or self.env.grasped_vertex is None or self.env.thread_success:
            return False
        beside = max(abs(float(tip[0])), abs(float(tip[2]))) < PASSED_BY_M
        return beside and -within_m <= float(tip[1]) < 0.0

    def _watch_for_a_miss(self) -> None:
        """The policy missed when the held thread's tip crosses the eye's plane, in the direction
        of insertion, without going through: the simulator's ``miss`` (the tip beside the eye)
        or a crossing farther off than it reports (:data:`PASSED_BY_M`)."""
        env = self.env
        centre, rot = env.eye_frame()
        tip = rot.T @ (env.thread_tip() - centre)  # (across, along the normal, up), m
        before, self._tip_before = self._tip_before, tip
        if self.miss_ns is not None or before is None or env.grasped_vertex is None:
            return
        crossed = before[1] < 0.0 <= tip[1] and not env.thread_success
        if crossed and max(abs(tip[0]), abs(tip[2])) < PASSED_BY_M:
            self.miss_ns = env.time_ns
            low, high = POLICY_STEPS_AFTER_MISS
            self._steps_left = int(self.rng.integers(low, high + 1))

    def _policy_step(self) -> TeleopCommand | None:
        """The policy's command, or None with ``--takeover false_start`` (``close_in``) when
        the policy's recovery starts at a false start in front of the eye (closer than the
        pre-insert point): the operator acts instead, from the same state."""
        env = self.env
        left, right = rendered_frames(env, FrameSource.JPEG)
        pos, quat = env.ee_pose()
        out = self.policy.act(
            Observation(left, right, pos, quat, gripper_command=env.gripper_command)
        )
        within = {TakeoverAt.FALSE_START: math.inf, TakeoverAt.CLOSE_IN: PRE_INSERT_M}
        if (
            self.at in within
            and out.decision.started_recovery
            and self.miss_ns is None  # a recovery with no miss to recover from
            and self._in_front_of_the_eye(within[self.at])
        ):
            return None
        self.branches[out.decision.branch.value] += 1
        holding = env.grasped_vertex is not None
        return TeleopCommand(
            action=np.asarray(out.ee_delta, np.float64),
            gripper=int(out.gripper),
            phase=Phase.INSERT if holding else Phase.REACH,  # only the recorder's bookkeeping
            gaze_target_name="needle_eye" if holding else "thread",
        )


def record_takeover(
    policy: Policy,
    seed: int,
    path: Path,
    max_steps: int,
    frame_size: tuple[int, int],
    at: TakeoverAt = TakeoverAt.MISS,
) -> TrialResult:
    """One takeover episode on ``seed`` into ``path`` (a contract log), as a trial's result:
    pick and thread are the episode's (the operator's retries included), ``events`` its task
    events; ``steps_per_branch`` counts the policy's steps (the operator's are the rest);
    ``recoveries_started`` is 1 when the operator took over."""
    width, height = frame_size
    config = SimConfig(
        width=width, height=height, max_steps=max_steps, teleop=TeleopConfig(dart_noise=DART_NOISE)
    )
    policy.reset()
    drivers: list[PolicyThenOperator] = []

    def driver(env: NeedleThreadingEnv, operator: ScriptedTeleoperator) -> PolicyThenOperator:
        rng = np.random.default_rng([seed, 3])
        drivers.append(PolicyThenOperator(env, operator, policy, rng, at))
        return drivers[-1]

    started = time.perf_counter()
    summary = record_episode(
        path,
        seed,
        config,
        driver=driver,
        operator_name=f"dualres-eval {_option(at)} ({policy.config.ablation}, then scripted)",
    )
    elapsed = time.perf_counter() - started
    taken_over = drivers[0].taken_over_at
    return TrialResult(
        seed=seed,
        steps=summary.steps,
        pick_success=summary.pick_success,
        thread_success=summary.thread_success,
        steps_per_branch=drivers[0].branches,
        recoveries_started=int(taken_over is not None),
        recovery_ended_in_success=int(taken_over is not None and summary.thread_success),
        control_seconds=elapsed,
        total_seconds=elapsed,
        rollout=str(path),
        events=_events_of(path),
    )


def _option(at: TakeoverAt) -> str:
    return "--takeover" if at is TakeoverAt.MISS else f"--takeover {at}"


def _events_of(path: Path) -> list[TrialEvent]:
    with LogReader(path) as reader:
        return [
            {"t_ns": e.log_time_ns, "kind": str(e.kind), "detail": e.detail}
            for e in reader.events()
        ]
