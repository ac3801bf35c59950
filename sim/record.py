"""Record one scripted episode into a contract log.

Per 10 Hz step ``k`` at ``t = k * 100 ms``: both frames (JPEG), the end-effector pose, the gripper
(the command sent at this step and the measured opening), the finger joints, then the tracker's
gaze samples in ``[t, t + 100 ms)`` and the task events at their exact (physics-substep) times.
Everything is drawn from the seed: the layout from ``default_rng(seed)``, the operator from
``default_rng([seed, 1])`` and the gaze from ``default_rng([seed, 2])``, so a seed always gives
the same episode.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from dualres.data.contract import EpisodeMetadata, EventKind
from dualres.data.errors import DualresError, UsageError
from dualres.data.io.reader import LogReader
from dualres.data.io.writer import LogWriter

from .config import SimConfig, config_dict
from .env import NeedleThreadingEnv
from .gaze import CameraView, GazeModel
from .scene import SceneLayout, camera_poses
from .teleop import ScriptedTeleoperator, TeleopCommand

HOLD_STEPS = 3  # steps recorded after the operator is done
SIM_CONFIG_RECORD = "dualres.sim_config"  # the metadata record that holds a log's SimConfig


class Driver(Protocol):
    """What commands the robot in a recording: the scripted operator, or another driver that
    hands over to it (``dualres-eval --takeover``: a policy until its miss)."""

    @property
    def done(self) -> bool: ...

    def act(self) -> TeleopCommand: ...

    def closing_events(self) -> list[tuple[int, str, str]]:
        """Task events to write when the episode ends, before ``episode_end``."""
        ...


DriverFactory = Callable[[NeedleThreadingEnv, ScriptedTeleoperator], Driver]


@dataclass(frozen=True)
class EpisodeSummary:
    """What happened in a recorded episode."""

    path: str
    seed: int
    steps: int
    attempts: int
    failures: int
    pick_success: bool
    thread_success: bool
    wall_s: float  # recording time, s

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else float("nan")


def episode_path(out_dir: str | os.PathLike[str], seed: int) -> Path:
    """The file name ``dualres-sim record`` gives the episode of ``seed``."""
    return Path(out_dir) / f"episode_{seed:06d}.mcap"


def damage_of(path: Path, seed: int) -> str | None:
    """Why ``path`` is not a whole recorded episode of ``seed``, or None when it is: it must
    open as a log with its summary (not truncated), pass every chunk's CRC, carry the metadata
    of ``seed`` and end with its ``episode_end`` event (the last thing a recording writes)."""
    try:
        with LogReader(path) as reader:
            reader.require_intact()
            metadata = reader.metadata
            if metadata is None or metadata.seed != seed:
                found = None if metadata is None else metadata.seed
                return f"{path}: holds the episode of seed {found}, not of seed {seed}"
            if not any(e.kind == EventKind.EPISODE_END for e in reader.events()):
                return f"{path}: has no {EventKind.EPISODE_END} event (the recording did not end)"
    except DualresError as exc:
        return str(exc).splitlines()[0]
    return None


def kept_episodes(out_dir: Path, seeds: list[int]) -> set[Path]:
    """``--resume``: the episodes of ``seeds`` already in ``out_dir`` that are whole (checked
    as :func:`damage_of` says); a damaged one is named in a warning and recorded again."""
    kept = set()
    for seed in seeds:
        path = episode_path(out_dir, seed)
        if not path.exists():
            continue
        damage = damage_of(path, seed)
        if damage is None:
            kept.add(path)
        else:
            print(f"dualres-sim: warning: {damage}; recording it again", file=sys.stderr)
    return kept


def record_episode(
    path: str | os.PathLike[str],
    seed: int,
    config: SimConfig | None = None,
    *,
    on_step: Callable[[int], None] | None = None,
    state: bool = False,
    driver: DriverFactory | None = None,
    operator_name: str = "scripted",
) -> EpisodeSummary:
    """Simulate the scripted operator for one episode and write it to ``path`` (a contract log).
    ``state``: also write the simulator's privileged state of every step on ``/sim/state``
    (:func:`sim_state`), for the state rung R2 and auxiliary losses; the other topics are the
    same either way. ``driver(env, operator)``: what commands the robot instead of the operator
    (it may hand over to the operator it is given); ``operator_name`` goes in the metadata."""
    config = config or SimConfig()
    if not config.render:
        raise UsageError("record_episode needs SimConfig(render=True): a log must carry frames")
    started = time.perf_counter()
    env = NeedleThreadingEnv(config)
    try:
        env.reset(seed)
        layout = env.layout
        assert layout is not None
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]), config.teleop)
        commands: Driver = operator if driver is None else driver(env, operator)
        gaze = _gaze_model(config, env, seed)
        left_cal, right_cal = env.calibration
        metadata = EpisodeMetadata(
            operator=operator_name,
            step_rate_hz=config.step_rate_hz,
            seed=seed,
            tags=_tags(config, layout),
        )
        log = LogWriter(path, metadata, left_cal, right_cal, jpeg_quality=config.jpeg_quality)
        with log:  # discards the .partial file on an exception
            log.add_metadata(SIM_CONFIG_RECORD, sim_config_record(config))
            log.write_event(0, EventKind.EPISODE_START, f"seed {seed}")
            _Recording(log, env, layout, commands, gaze, state).write_steps(on_step)
            for event_ns, kind, detail in commands.closing_events():
                log.write_event(event_ns, kind, detail)
            log.write_event(env.time_ns, EventKind.EPISODE_END, _end_detail(env, commands))
        return EpisodeSummary(
            str(path),
            seed,
            env.step_count + 1,
            operator.attempts,
            operator.failures,
            env.pick_success,
            env.thread_success,
            time.perf_counter() - started,
        )
    finally:
        env.close()


def _gaze_model(config: SimConfig, env: NeedleThreadingEnv, seed: int) -> GazeModel:
    """The synthetic eye tracker of the episode of ``seed``, looking through both cameras."""
    left_pos, right_pos, rot = camera_poses(config)
    left_cal, right_cal = env.calibration
    return GazeModel(
        config.gaze,
        CameraView(left_cal, left_pos, rot),
        CameraView(right_cal, right_pos, rot),
        config.step_ns,
        np.random.default_rng([seed, 2]),
    )


def _tags(config: SimConfig, layout: SceneLayout) -> dict[str, str]:
    """The episode's metadata tags: the simulator settings and the drawn layout."""
    tags = {
        "simulator": "dualres-sim",
        "clearance_m": f"{config.clearance_m:.6g}",
        "image_size": f"{config.width}x{config.height}",
        "needle_xy_m": f"{layout.needle_xy[0]:.4f},{layout.needle_xy[1]:.4f}",
        "needle_yaw_rad": f"{layout.needle_yaw_rad:.4f}",
        "grasp_vertex": str(layout.grasp_vertex),
        "failure_rate": f"{config.teleop.failure_rate:.6g}",
        "joints": "finger_left, finger_right: prismatic finger joints (m)",
    }
    if config.teleop.dart_noise > 0.0:  # only then: plain recordings keep their bytes
        tags["dart_noise"] = f"{config.teleop.dart_noise:.6g}"
    return tags


def _end_detail(env: NeedleThreadingEnv, operator: Driver) -> str:
    """Why the episode ended, and whether the thread went through the eye."""
    reason = (
        "step limit" if env.step_count >= env.max_steps and not operator.done else "operator done"
    )
    return f"{reason}; thread_success={env.thread_success}"


@dataclass
class _Recording:
    """The step loop of one episode: what the simulator shows, what the operator does."""

    log: LogWriter
    env: NeedleThreadingEnv
    layout: SceneLayout
    operator: Driver
    gaze: GazeModel
    state: bool = False  # write /sim/state at every step

    def write_steps(self, on_step: Callable[[int], None] | None) -> None:
        """Record every step until the step limit, or ``HOLD_STEPS`` after the operator is done;
        the last step has no command (its gripper is the measured grasp)."""
        env, operator = self.env, self.operator
        env_events = 0
        hold = HOLD_STEPS
        while True:
            t_ns = env.time_ns
            self._write_state(t_ns)
            last = env.step_count >= env.max_steps or (operator.done and hold == 0)
            command = None if last else operator.act()
            self._write_gripper_and_gaze(t_ns, command)
            if on_step is not None:
                on_step(env.step_count)
            if command is None:
                break
            self._write_events(command.events)
            if operator.done:
                hold -= 1
            env.step(command.action, command.gripper)
            self._write_events(env.events[env_events:])
            env_events = len(env.events)

    def _write_state(self, t_ns: int) -> None:
        """Both frames, the end-effector pose and the finger joints at ``t_ns``."""
        env, log = self.env, self.log
        left, right = env.render_stereo()
        log.write_frame("left", t_ns, left)
        log.write_frame("right", t_ns, right)
        pos, quat = env.ee_pose()
        log.write_ee_pose(t_ns, pos.tolist(), quat.tolist())
        names, fingers = env.finger_joints()
        log.write_joints(t_ns, names, fingers.tolist())
        if self.state:
            log.write_sim_state(t_ns, sim_state(env, self.layout.grasp_vertex))

    def _write_gripper_and_gaze(self, t_ns: int, command: TeleopCommand | None) -> None:
        """The gripper command and opening, then the gaze samples of ``[t_ns, t_ns + step)``."""
        env, log = self.env, self.log
        if command is not None:
            gripper = command.gripper
        else:
            gripper = 1 if env.grasped_vertex is not None else 0
        log.write_gripper(t_ns, gripper, env.gripper_opening())
        target = command.gaze_target_name if command is not None else "needle_eye"
        points = {
            "thread": env.thread_vertex(self.layout.grasp_vertex),
            "needle_eye": env.eye_frame()[0],
        }
        for s in self.gaze.step_samples(env.step_count, t_ns, target, points):
            log.write_gaze(s.t_ns, s.left_xy, s.left_valid, s.right_xy, s.right_valid)

    def _write_events(self, events: list[tuple[int, str, str]]) -> None:
        for event_ns, kind, detail in events:
            self.log.write_event(event_ns, kind, detail)


def sim_state(env: NeedleThreadingEnv, grasp_vertex: int) -> dict[str, list[float]]:
    """The privileged state of the current step, by field of :data:`SIM_STATE_FIELDS` (what
    ``/sim/state`` carries, and what the evaluator gives a state policy)."""
    eye_pos, eye_rot = env.eye_frame()
    pos, quat = env.ee_pose()
    return {
        "grasp_point": env.thread_vertex(grasp_vertex).tolist(),
        "thread_tip": env.thread_tip().tolist(),
        "eye_position": eye_pos.tolist(),
        "eye_orientation": matrix_quat(eye_rot).tolist(),
        "ee_position": pos.tolist(),
        "ee_orientation": quat.tolist(),
        "gripper_opening_m": [env.gripper_opening()],
        "grasped": [1.0 if env.grasped_vertex is not None else 0.0],
    }


def matrix_quat(rot: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a 3x3 rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, np.float64).reshape(9))
    return np.array([quat[1], quat[2], quat[3], quat[0]])  # MuJoCo's w, x, y, z -> x, y, z, w


def sim_config_record(config: SimConfig) -> dict[str, str]:
    """The ``dualres.sim_config`` metadata record of a log the simulator ran: what
    ``dualres-sim replay`` resets a fresh environment with."""
    return {"config": json.dumps(config_dict(config), sort_keys=True)}
