"""The scripted teleoperator: a human-like operator who picks the thread and threads the needle.

Phases (fast = transport at ~0.01 m/step, slow = homing at ~0.002 m/step, as the paper's GMM):
reach (fast) -> home (slow) -> close -> lift (slow) -> transport (fast) -> align (slow) ->
insert (slow) -> pull on success; on a miss: failure (the operator keeps pushing for a reaction
time) -> recover (retreat, slow) -> align again. Each threading attempt is aimed past the eye with
probability ``TeleopConfig.failure_rate``; whether the tip really went through is decided by the
environment's geometric check, so the events are ground truth.

The operator sees the simulator's true state (thread tip, needle eye), as a human sees the scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from dualres.data.contract import EventKind

from .config import TeleopConfig
from .env import NeedleThreadingEnv
from .scene import THREAD_VERTICES

REACH_ABOVE_M = 0.022  # the fast reach ends this far above the grasp point, m
PRE_INSERT_M = 0.012  # the tip waits this far in front of the eye before an attempt, m
TRANSPORT_GOAL_M = 0.03  # the fast transport aims the tip this far in front of the eye, m
INSERT_TRAVEL_M = 0.022  # how far an attempt pushes along the eye normal, m
PULL_M = 0.008  # after success the thread is pulled through this far, m
LIFT_M = 0.022  # slow lift after the grasp, m
TRANSPORT_HEIGHT_M = 0.012  # the transport goal is this much above the eye, m


class Phase(StrEnum):
    REACH = "reach"
    HOME = "home"
    CLOSE = "close"
    LIFT = "lift"
    TRANSPORT = "transport"
    ALIGN = "align"
    INSERT = "insert"
    FAILURE = "failure"
    RECOVER = "recover"
    PULL = "pull"
    DONE = "done"


FAST_PHASES = frozenset({Phase.REACH, Phase.TRANSPORT})


@dataclass
class TeleopCommand:
    """One step of the operator: what it sends to the robot and where it looks."""

    action: np.ndarray  # (6,) [dx, dy, dz m, drx, dry, drz rad], base frame
    gripper: int  # 0 open, 1 closed
    phase: Phase
    gaze_target: np.ndarray  # (3,) world point the operator fixates, m
    gaze_target_name: str  # "thread" or "needle_eye"
    events: list[tuple[int, str, str]] = field(default_factory=list)  # (t_ns, kind, detail)


def _yaw(quat_xyzw: np.ndarray) -> float:
    x, y, z, w = quat_xyzw
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class ScriptedTeleoperator:
    """Drives a :class:`NeedleThreadingEnv` through one episode; call :meth:`act` every step."""

    def __init__(
        self, env: NeedleThreadingEnv, rng: np.random.Generator, config: TeleopConfig | None = None
    ) -> None:
        self.env = env
        self.rng = rng
        self.config = config or TeleopConfig()
        self.phase = Phase.REACH
        self.attempts = 0
        self.failures = 0
        self._phase_steps = 0
        self._aim = np.zeros(2)  # (u, v) aim offset of the current attempt, m
        self._attempt_crossings = 0
        self._insert_start: np.ndarray | None = None
        self._reaction_steps = 0
        self._grasp_tries = 0

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    # -- speeds ---------------------------------------------------------------------------------
    def _fast_speed(self) -> float:
        c = self.config
        return float(np.clip(self.rng.normal(c.fast_speed_mean, c.fast_speed_sd), 0.004, 0.022))

    def _slow_speed(self) -> float:
        c = self.config
        return float(np.clip(self.rng.normal(c.slow_speed_mean, c.slow_speed_sd), 0.0004, 0.0048))

    def _toward(self, delta: np.ndarray, speed: float, lateral_noise: float = 0.0) -> np.ndarray:
        """A step of length min(speed, |delta|) along delta, plus hand tremor."""
        dist = float(np.linalg.norm(delta))
        step = delta * (min(speed, dist) / dist) if dist > 1e-9 else np.zeros(3)
        noise = self.rng.normal(0.0, self.config.hand_noise_m + lateral_noise * speed, 3)
        return step + noise

    def _yaw_step(self, target_yaw: float, max_rate: float) -> float:
        _, quat = self.env.ee_pose()
        return float(np.clip(_wrap(target_yaw - _yaw(quat)), -max_rate, max_rate))

    # -- the operator -----------------------------------------------------------------------------
    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self._phase_steps = 0

    def _new_attempt_aim(self) -> np.ndarray:
        c = self.config
        if self.rng.random() < c.failure_rate:
            u = self.rng.uniform(*c.miss_offset_m) * self.rng.choice([-1.0, 1.0])
            return np.array([u, self.rng.normal(0.0, 0.0005)])
        return self.rng.normal(0.0, 0.00012, 2)

    def act(self) -> TeleopCommand:
        env = self.env
        layout = env.layout
        if layout is None:
            raise RuntimeError("reset the environment before acting")
        t_ns = env.time_ns
        events: list[tuple[int, str, str]] = []
        hand, _ = env.ee_pose()
        eye, eye_rot = env.eye_frame()
        u_axis, normal, up = eye_rot[:, 0], eye_rot[:, 1], eye_rot[:, 2]
        tip = env.thread_tip()
        grasp_point = env.thread_vertex(layout.grasp_vertex)
        move = np.zeros(3)
        drz = 0.0
        gripper = 0 if self.phase in (Phase.REACH, Phase.HOME) else 1
        self._phase_steps += 1

        if self.phase is Phase.REACH:
            delta = grasp_point + np.array([0.0, 0.0, REACH_ABOVE_M]) - hand
            move = self._toward(delta, self._fast_speed(), lateral_noise=0.15)
            drz = self._yaw_step(layout.thread_yaw_rad, 0.12)
            if np.linalg.norm(delta) < 1.3 * self.config.fast_speed_mean:
                self._enter(Phase.HOME)
        elif self.phase is Phase.HOME:
            delta = grasp_point - hand
            move = self._toward(delta, self._slow_speed())
            drz = self._yaw_step(layout.thread_yaw_rad, 0.03)
            if np.linalg.norm(delta) < 0.0012:
                self._enter(Phase.CLOSE)
        elif self.phase is Phase.CLOSE:
            move = self._toward(grasp_point - hand, 0.0003)
            if env.grasped_vertex is not None and self._phase_steps >= 2:
                self._enter(Phase.LIFT)
            elif self._phase_steps >= 4:  # missed the thread: open and home again
                self._grasp_tries += 1
                self._enter(Phase.HOME)
                gripper = 0
        elif self.phase is Phase.LIFT:
            delta = np.array([0.0, 0.0, LIFT_M + 0.001 - hand[2]])
            move = self._toward(delta, self._slow_speed())
            if delta[2] < 0.002:
                self._enter(Phase.TRANSPORT)
        elif self.phase is Phase.TRANSPORT:
            goal_tip = eye - TRANSPORT_GOAL_M * normal + TRANSPORT_HEIGHT_M * up
            delta = goal_tip - tip
            move = self._toward(delta, self._fast_speed(), lateral_noise=0.15)
            drz = self._yaw_step(layout.needle_yaw_rad, 0.1)
            if np.linalg.norm(delta) < 1.3 * self.config.fast_speed_mean:
                self._aim = self._new_attempt_aim()
                self._enter(Phase.ALIGN)
        elif self.phase is Phase.ALIGN:
            goal_tip = eye - PRE_INSERT_M * normal + self._aim[0] * u_axis + self._aim[1] * up
            delta = goal_tip - tip
            move = self._toward(delta, self._slow_speed())
            drz = self._tip_yaw_correction(normal)
            if np.linalg.norm(delta) < 0.0008 or self._phase_steps > 40:
                self.attempts += 1
                self._attempt_crossings = len(env.crossings)
                self._insert_start = hand.copy()
                events.append((t_ns, EventKind.THREAD_ATTEMPT, f"attempt {self.attempts}"))
                self._enter(Phase.INSERT)
        elif self.phase is Phase.INSERT:
            move = self._insert_move(tip, eye, u_axis, normal, up)
            if env.thread_success:
                self._enter(Phase.PULL)
            else:
                miss = [c for c in env.crossings[self._attempt_crossings :] if not c.inside]
                pushed = (
                    float(np.dot(hand - self._insert_start, normal))
                    if (self._insert_start is not None)
                    else 0.0
                )
                if miss or pushed > INSERT_TRAVEL_M:
                    start_ns = miss[0].t_ns if miss else t_ns
                    why = "tip passed by the eye" if miss else "tip blocked by the needle"
                    events.append(
                        (start_ns, EventKind.FAILURE_START, f"attempt {self.attempts}: {why}")
                    )
                    self.failures += 1
                    self._reaction_steps = int(self.rng.integers(2, 5))
                    self._enter(Phase.FAILURE)
        elif self.phase is Phase.FAILURE:
            move = self._toward(normal, self._slow_speed() * 0.6)
            if self._phase_steps >= self._reaction_steps:
                events.append((t_ns, EventKind.FAILURE_END, f"attempt {self.attempts}"))
                events.append((t_ns, EventKind.RECOVERY_START, f"attempt {self.attempts}"))
                self._enter(Phase.RECOVER)
        elif self.phase is Phase.RECOVER:
            goal_tip = eye - (PRE_INSERT_M + 0.003) * normal + 0.004 * up
            delta = goal_tip - tip
            move = self._toward(delta, self._slow_speed() * 1.3)
            if np.linalg.norm(delta) < 0.0015 or self._phase_steps > 30:
                events.append((t_ns, EventKind.RECOVERY_END, f"attempt {self.attempts}"))
                if self.attempts >= self.config.max_attempts:
                    events.append((t_ns, EventKind.GIVE_UP, f"after {self.attempts} attempts"))
                    self._enter(Phase.DONE)
                else:
                    events.append((t_ns, EventKind.RETRY, f"attempt {self.attempts + 1}"))
                    self._aim = self._new_attempt_aim()
                    self._enter(Phase.ALIGN)
        elif self.phase is Phase.PULL:
            move = self._insert_move(tip, eye, u_axis, normal, up)
            if self._phase_steps * self.config.slow_speed_mean > PULL_M:
                self._enter(Phase.DONE)
        # Phase.DONE: hold still

        if self.phase in (Phase.REACH, Phase.HOME, Phase.CLOSE) or (
            self.phase is Phase.LIFT and self._phase_steps <= 1
        ):
            target, name = grasp_point, "thread"
        else:
            target, name = eye, "needle_eye"
        if self.phase in (Phase.REACH, Phase.HOME):
            gripper = 0
        return TeleopCommand(np.r_[move, 0.0, 0.0, drz], gripper, self.phase, target, name, events)

    def _insert_move(
        self,
        tip: np.ndarray,
        eye: np.ndarray,
        u_axis: np.ndarray,
        normal: np.ndarray,
        up: np.ndarray,
    ) -> np.ndarray:
        """Push along the eye normal while holding the aimed (u, v) of this attempt."""
        rel = tip - eye
        u_err = self._aim[0] - float(np.dot(rel, u_axis))
        v_err = self._aim[1] - float(np.dot(rel, up))
        correction = 0.5 * (u_err * u_axis + v_err * up)
        return self._toward(normal, self._slow_speed()) + correction

    def _tip_yaw_correction(self, normal: np.ndarray) -> float:
        env = self.env
        direction = env.thread_tip() - env.thread_vertex(THREAD_VERTICES - 3)
        err = math.atan2(normal[1], normal[0]) - math.atan2(direction[1], direction[0])
        return float(np.clip(0.5 * _wrap(err), -0.03, 0.03))
