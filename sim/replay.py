"""A recorded log's actions replayed open loop in the simulator (rung R1 of the diagnostic ladder).

The per-step actions that dualres-annotate and dualres-export derive from a log (the end-effector
pose deltas, :func:`dualres.data.labels.segmentation.pose_delta_actions`) and its gripper
commands are sent to a fresh environment reset with the log's seed and the simulator
configuration it was recorded with, physics only (no rendering). Where they reproduce the
recorded track and outcome, what a policy learns from the log is sound, and an imitation policy
that fails is failing in the learning, not in the data.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from dualres.data.contract import EventKind
from dualres.data.errors import ContractError
from dualres.data.io.episode import episode_from_reader
from dualres.data.io.reader import LogReader
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.data.records import TaskEvent

from .config import GazeConfig, SimConfig, TeleopConfig
from .env import NeedleThreadingEnv
from .record import SIM_CONFIG_RECORD


@dataclass(frozen=True)
class ReplaySummary:
    """One log replayed: the outcome in the replay, the outcome the log records by its last step
    (:func:`recorded_outcome`), and how far the replayed end-effector left the logged one."""

    path: str
    seed: int
    steps: int
    pick_success: bool
    thread_success: bool
    recorded_pick: bool
    recorded_thread: bool
    max_position_error_mm: float  # replayed minus logged end-effector position, worst step

    @property
    def as_recorded(self) -> bool:
        return (self.pick_success, self.thread_success) == (
            self.recorded_pick,
            self.recorded_thread,
        )


def _dataclass_from(cls: type[Any], doc: dict[str, Any]) -> Any:
    """``cls`` from the JSON of its fields (lists back to tuples); unknown keys are refused."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ValueError(f"unknown field(s) {', '.join(unknown)}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in doc.items()})


def sim_config_from_dict(doc: dict[str, Any]) -> SimConfig:
    """The :class:`SimConfig` whose :func:`~dualres.sim.config.config_dict` is ``doc``."""
    doc = dict(doc)
    teleop = _dataclass_from(TeleopConfig, doc.pop("teleop", {}))
    gaze = _dataclass_from(GazeConfig, doc.pop("gaze", {}))
    config: SimConfig = _dataclass_from(SimConfig, doc)
    return replace(config, teleop=teleop, gaze=gaze)


def _recorded_config(reader: LogReader) -> SimConfig:
    record = reader.metadata_record(SIM_CONFIG_RECORD)
    if record is None or "config" not in record:
        raise ContractError(
            f"{reader.path}: no {SIM_CONFIG_RECORD!r} metadata record; only logs the simulator "
            "recorded (dualres-sim record, dualres-eval's rollouts) can be replayed in it (a "
            "rollout of an older dualres-eval lacks the record: evaluate again)"
        )
    try:
        return sim_config_from_dict(json.loads(record["config"]))
    except (ValueError, TypeError) as exc:
        raise ContractError(
            f"{reader.path}: metadata record {SIM_CONFIG_RECORD!r} is not a simulator "
            f"configuration ({exc}); record the episode again with dualres-sim record"
        ) from None


def recorded_outcome(events: list[TaskEvent], last_step_ns: int) -> tuple[bool, bool]:
    """(picked, threaded) as the log's events have them by its last step: what its N - 1
    derivable actions can reach. A log has no pose after its last step, so that step's action
    is not in it: a dualres-eval rollout ends on the step that threads, a recording three steps
    after."""
    kinds = {e.kind for e in events if e.log_time_ns <= last_step_ns}
    return EventKind.PICK_SUCCESS.value in kinds, EventKind.SUCCESS.value in kinds


def replay_log(path: str | Path) -> ReplaySummary:
    """Replay ``path``'s derived actions open loop; see the module docstring."""
    with LogReader(path) as reader:
        metadata = reader.metadata
        if metadata is None or metadata.seed is None:
            raise ContractError(
                f"{path}: no simulator seed in the episode metadata; only logs the simulator "
                "recorded (dualres-sim record, dualres-eval's rollouts) can be replayed in it"
            )
        config = _recorded_config(reader)
        episode = episode_from_reader(reader)
    recorded_pick, recorded_thread = recorded_outcome(episode.events, int(episode.t_ns[-1]))
    actions = pose_delta_actions(episode.ee_position, episode.ee_orientation)
    env = NeedleThreadingEnv(replace(config, render=False, max_steps=len(episode) + 1))
    try:
        env.reset(int(metadata.seed))
        worst = 0.0
        for step in range(len(episode) - 1):
            position, _ = env.ee_pose()
            worst = max(worst, float(np.linalg.norm(position - episode.ee_position[step])))
            env.step(actions[step], int(episode.gripper_command[step]))
        return ReplaySummary(
            path=str(path),
            seed=int(metadata.seed),
            steps=env.step_count,
            pick_success=bool(env.pick_success),
            thread_success=bool(env.thread_success),
            recorded_pick=recorded_pick,
            recorded_thread=recorded_thread,
            max_position_error_mm=worst * 1e3,
        )
    finally:
        env.close()
