"""Algorithm 1 in the simulator: a trained run drives NeedleThreadingEnv on held-out seeds.

Each control step: render both 1280x720 frames and hand them, with the end-effector pose and the
gripper state, to the policy (dualres.policy: the periphery, the gaze (MDN), the fovea at the
predicted gaze, the gripper, the recovery classifier and step predictor, the speed classifier),
then execute its action: the evaluator calls only :class:`dualres.policy.Policy`, as a robot loop
would (docs/robot-loop.md). A trial stops at thread success or ``max_steps``. Every rollout is written as
a contract log plus ``/rollout/predicted_gaze`` and ``/rollout/branch`` channels.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

from dualres.data.contract import ROLLOUT_BRANCH_TOPIC as BRANCH_TOPIC
from dualres.data.contract import ROLLOUT_GAZE_TOPIC as PREDICTED_GAZE_TOPIC
from dualres.data.contract import SCHEMA_GAZE, EpisodeMetadata, EventKind
from dualres.data.io.writer import LogWriter
from dualres.data.stats import wilson_interval
from dualres.data.vision.gaze import EYES
from dualres.policy import Action, Branch, Observation, Policy

from .records import AfterMiss, EvalReport, TrialEvent, TrialRecord
from .sim_view import FrameSource, GazeSource, oracle_gaze, rendered_frames, state_of

if TYPE_CHECKING:
    from dualres.sim.env import NeedleThreadingEnv

SCHEMA_ROLLOUT_STEP = "dualres.RolloutStep"


def held_out_seeds(n: int, offset: int, training_seeds: list[int]) -> list[int]:
    """The first ``n`` seeds >= ``offset`` that no training episode used."""
    used, s = set(training_seeds), offset
    seeds: list[int] = []
    while len(seeds) < n:
        if s not in used:
            seeds.append(s)
        s += 1
    return seeds


@dataclass
class TrialResult:
    seed: int
    steps: int
    pick_success: bool
    thread_success: bool
    steps_per_branch: dict[str, int]
    recoveries_started: int
    recovery_ended_in_success: int  # 1 when the trial threaded after its last recovery
    control_seconds: float  # rendering + networks + physics
    total_seconds: float  # including the rollout log
    rollout: str
    events: list[TrialEvent] = field(default_factory=list)

    def record(self) -> TrialRecord:
        """The result as its trial file and the report hold it: its fields by name (its own
        ``__dict__``, not a copy)."""
        return cast(TrialRecord, self.__dict__)


def _rollout_log(path: Path, env: NeedleThreadingEnv, seed: int, ablation: str) -> LogWriter:
    """The rollout's contract log, opened, with the simulator's configuration as the metadata
    record dualres-sim replay resets a fresh environment with."""
    # the simulator module is imported here, where a simulator runs, so that the readers of
    # the reports need no MuJoCo
    from dualres.sim.record import SIM_CONFIG_RECORD, sim_config_record

    meta = EpisodeMetadata(
        operator=f"dualres-eval ({ablation})",
        seed=seed,
        tags={"source": "dualres-eval", "ablation": ablation},
    )
    left_cal, right_cal = env.calibration
    log = LogWriter(path, meta, left_cal, right_cal)
    try:
        log.add_metadata(SIM_CONFIG_RECORD, sim_config_record(env.config))
    except BaseException:
        log.abort()  # no partial rollout is left behind
        raise
    return log


def run_trial(
    policy: Policy,
    seed: int,
    rollout_path: Path,
    max_steps: int,
    env: NeedleThreadingEnv,
    *,
    gaze: GazeSource = GazeSource.PREDICTED,
    frames: FrameSource = FrameSource.JPEG,
) -> TrialResult:
    """One trial of Algorithm 1 on ``seed``; writes the rollout log.

    ``GazeSource.ORACLE`` crops the fovea at the operator's fixation target (``oracle_gaze``)
    instead of the gaze predictor's output. ``FrameSource.JPEG``: the networks see each rendered
    frame as dualres-sim record stores it (``as_recorded``), the domain they trained on."""
    gaze, frames = GazeSource(gaze), FrameSource(frames)  # a wrong string: ValueError here
    policy.reset()
    obs = env.reset(seed)
    branches = {b.value: 0 for b in Branch}
    control_s = 0.0
    t_begin = time.perf_counter()
    events: list[TrialEvent] = []
    last_recovery_step: int | None = None
    log = _rollout_log(rollout_path, env, seed, policy.config.ablation)
    try:
        log.write_event(0, EventKind.EPISODE_START, f"seed {seed}")
        seen_events = 0
        # a physics_reset ends the trial: the scene after it is MuJoCo's initial state
        while (
            env.step_count < max_steps and not env.thread_success and env.physics_reset_at is None
        ):
            t_ns = obs.t_ns
            t0 = time.perf_counter()
            left, right = rendered_frames(env, frames)
            oracle = gaze is GazeSource.ORACLE and policy.networks.uses_gaze
            pos, quat = env.ee_pose()  # the state the action is chosen in
            out = policy.act(
                Observation(
                    left,
                    right,
                    pos,
                    quat,
                    gripper_command=env.gripper_command,
                    fixation=oracle_gaze(env) if oracle else None,
                    sim_state=state_of(env) if policy.networks.uses_state else None,
                )
            )
            names, fingers = env.finger_joints()
            opening = env.gripper_opening()
            obs = env.step(out.ee_delta, out.gripper)
            control_s += time.perf_counter() - t0
            # the rollout log: what the policy saw, predicted and did at t_ns
            branches[out.decision.branch.value] += 1
            log.write_frame("left", t_ns, left)
            log.write_frame("right", t_ns, right)
            log.write_ee_pose(t_ns, pos, quat)
            log.write_gripper(t_ns, out.gripper, opening)
            log.write_joints(t_ns, names, fingers)
            _write_policy_outputs(log, t_ns, out)
            if out.decision.started_recovery:
                last_recovery_step = env.step_count
                log.write_event(
                    t_ns,
                    EventKind.RECOVERY_START,
                    f"predicted {out.decision.predicted_steps} steps",
                )
                events.append({"t_ns": t_ns, "kind": "recovery_start"})
            for ev_t, kind, detail in env.events[seen_events:]:
                log.write_event(ev_t, kind, detail)
                events.append({"t_ns": ev_t, "kind": str(kind), "detail": detail})
            seen_events = len(env.events)
        end_t = env.time_ns
        if env.thread_success:
            log.write_event(end_t, EventKind.SUCCESS, "thread success")
        log.write_event(end_t, EventKind.EPISODE_END, f"{env.step_count} steps")
    except BaseException:
        log.abort()
        raise
    log.close()
    return TrialResult(
        seed=seed,
        steps=env.step_count,
        pick_success=bool(env.pick_success),
        thread_success=bool(env.thread_success),
        steps_per_branch=branches,
        recoveries_started=policy.recoveries_started,
        recovery_ended_in_success=int(bool(env.thread_success) and last_recovery_step is not None),
        control_seconds=control_s,
        total_seconds=time.perf_counter() - t_begin,
        rollout=str(rollout_path),
        events=events,
    )


def _write_policy_outputs(log: LogWriter, t_ns: int, out: Action) -> None:
    """The rollout's extra topics at ``t_ns``: the predicted gaze and the branch taken."""
    if out.gaze is not None:
        message: dict[str, float | bool] = {}
        for name, (x, y) in zip(EYES, out.gaze.eyes, strict=True):
            message.update({f"{name}_x": float(x), f"{name}_y": float(y), f"{name}_valid": True})
        log.write_json(PREDICTED_GAZE_TOPIC, SCHEMA_GAZE, t_ns, message)
    log.write_json(
        BRANCH_TOPIC,
        SCHEMA_ROLLOUT_STEP,
        t_ns,
        {
            "branch": out.decision.branch.value,
            "recovery_count": out.decision.recovery_count,
            "recovery_prob": out.recovery_prob,
            "fast_prob": out.fast_prob,
            "gripper_prob": out.gripper_prob,
        },
    )


def summarise(
    policy: Policy,
    results: list[TrialResult],
    max_steps: int,
    run_dir: Path,
    training_seeds_known: bool,
) -> EvalReport:
    n = len(results)
    picks = sum(r.pick_success for r in results)
    threads = sum(r.thread_success for r in results)
    steps = sum(r.steps for r in results)
    branch_totals = {b.value: sum(r.steps_per_branch[b.value] for r in results) for b in Branch}
    control_s = sum(r.control_seconds for r in results)
    total_s = sum(r.total_seconds for r in results)
    return {
        "run": str(run_dir),
        "ablation": policy.config.ablation,
        "trials": n,
        "seeds": [r.seed for r in results],
        "training_seeds_known": training_seeds_known,
        "max_steps": max_steps,
        "pick": {
            "successes": picks,
            "rate": picks / n if n else 0.0,
            "ci95": list(wilson_interval(picks, n)),
        },
        "thread": {
            "successes": threads,
            "rate": threads / n if n else 0.0,
            "ci95": list(wilson_interval(threads, n)),
        },
        "steps_per_branch": branch_totals,
        "recoveries": {
            "started": sum(r.recoveries_started for r in results),
            "ended_in_success": sum(r.recovery_ended_in_success for r in results),
        },
        "after_miss": after_miss(results),
        "physics_resets": physics_resets(results),
        "control_steps_per_s": steps / control_s if control_s else 0.0,
        "steps_per_s_with_logging": steps / total_s if total_s else 0.0,
        "per_trial": [r.record() for r in results],
    }


def physics_resets(results: list[TrialResult]) -> list[int]:
    """Seeds of the trials that ended where the simulator diverged and MuJoCo reset the scene
    (their ``physics_reset`` event): outcomes of the physics, not of the policy."""
    return [r.seed for r in results if any(e["kind"] == EventKind.PHYSICS_RESET for e in r.events)]


def after_miss(results: list[TrialResult]) -> AfterMiss:
    """How the trials went on after a miss (the simulator's ``miss`` events): how many misses a
    recovery followed before the next miss or the trial's end, and how many of the trials whose
    first attempt at the eye missed threaded on a later attempt."""
    misses = followed = first_missed = threaded = 0
    for r in results:
        kinds = [e["kind"] for e in sorted(r.events, key=lambda e: e["t_ns"])]
        for i, kind in enumerate(kinds):
            if kind != EventKind.MISS:
                continue
            misses += 1
            after = kinds[i + 1 :]
            until = after.index(EventKind.MISS) if EventKind.MISS in after else len(after)
            followed += EventKind.RECOVERY_START in after[:until]
        passes = [k for k in kinds if k in (EventKind.MISS, EventKind.SUCCESS)]
        if passes and passes[0] == EventKind.MISS:
            first_missed += 1
            threaded += r.thread_success
    return {
        "misses": misses,
        "followed_by_recovery": followed,
        "trials_missing_first_attempt": first_missed,
        "of_which_threaded": threaded,
    }
