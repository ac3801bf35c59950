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
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from dualres.data.contract import EventKind

from .config import TeleopConfig
from .env import NeedleThreadingEnv
from .scene import THREAD_VERTICES, SceneLayout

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


OPEN_PHASES = frozenset({Phase.REACH, Phase.HOME})  # the gripper is open (0) in these
# DART-style noise perturbs the phases the operator steers toward a goal by feedback; not the
# contact phases (close, insert, failure, pull), whose push the operator does not correct
DART_PHASES = frozenset(
    {Phase.REACH, Phase.HOME, Phase.LIFT, Phase.TRANSPORT, Phase.ALIGN, Phase.RECOVER}
)

Event = tuple[int, str, str]  # (t_ns, kind, detail)
Motion = tuple[np.ndarray, float]  # (translation (3,) m, yaw step rad) of one step


@dataclass
class TeleopCommand:
    """One step of the operator: what it sends to the robot and where it looks."""

    action: np.ndarray  # (6,) [dx, dy, dz m, drx, dry, drz rad], base frame
    gripper: int  # 0 open, 1 closed
    phase: Phase
    gaze_target_name: str  # what the operator fixates: "thread" or "needle_eye"
    events: list[Event] = field(default_factory=list)  # (t_ns, kind, detail)


@dataclass(frozen=True)
class _Scene:
    """What the operator sees at the start of a step (world frame, m)."""

    t_ns: int
    layout: SceneLayout
    hand: np.ndarray  # (3,) end-effector position
    eye: np.ndarray  # (3,) centre of the needle's eye
    u_axis: np.ndarray  # (3,) across the eye opening
    normal: np.ndarray  # (3,) insertion direction through the eye
    up: np.ndarray  # (3,) the eye's up
    tip: np.ndarray  # (3,) thread tip
    grasp_point: np.ndarray  # (3,) the thread vertex the operator grasps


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
        self._phase_step: dict[Phase, Callable[[_Scene, list[Event]], Motion]] = {
            Phase.REACH: self._reach,
            Phase.HOME: self._home,
            Phase.CLOSE: self._close,
            Phase.LIFT: self._lift,
            Phase.TRANSPORT: self._transport,
            Phase.ALIGN: self._align,
            Phase.INSERT: self._insert,
            Phase.FAILURE: self._failure,
            Phase.RECOVER: self._recover,
            Phase.PULL: self._pull,
            Phase.DONE: self._hold,
        }

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    def closing_events(self) -> list[Event]:
        """The operator's events are written as they happen: none at the end."""
        return []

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

    def _dart(self, move: np.ndarray) -> np.ndarray:
        """The step ``move`` as executed under DART-style noise (after Laskey et al. 2017): its
        direction perturbed by zero-mean Gaussian noise of ``dart_noise`` times its length per
        axis, its length kept, so the speeds (and the fast/slow split) stay the operator's.
        The operator steers from the true state every step, so it corrects what the noise did."""
        length = float(np.linalg.norm(move))
        noisy = move + self.rng.normal(0.0, self.config.dart_noise * length, 3)
        norm = float(np.linalg.norm(noisy))
        executed: np.ndarray = noisy * (length / norm) if norm > 1e-12 else move
        return executed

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
        """This step's command: a move toward the current phase's goal (entering the next phase
        once it is reached), the gripper, and where the operator looks."""
        scene = self._look()
        was = self.phase
        events: list[Event] = []
        self._phase_steps += 1
        move, drz = self._phase_step[self.phase](scene, events)
        if self.config.dart_noise > 0.0 and was in DART_PHASES:
            move = self._dart(move)
        gripper = 0 if was in OPEN_PHASES or self.phase in OPEN_PHASES else 1
        target = self._gaze_target()
        return TeleopCommand(np.r_[move, 0.0, 0.0, drz], gripper, self.phase, target, events)

    def _look(self) -> _Scene:
        env = self.env
        layout = env.layout
        if layout is None:
            raise RuntimeError("reset the environment before acting")
        hand, _ = env.ee_pose()
        eye, eye_rot = env.eye_frame()
        return _Scene(
            t_ns=env.time_ns,
            layout=layout,
            hand=hand,
            eye=eye,
            u_axis=eye_rot[:, 0],
            normal=eye_rot[:, 1],
            up=eye_rot[:, 2],
            tip=env.thread_tip(),
            grasp_point=env.thread_vertex(layout.grasp_vertex),
        )

    def _gaze_target(self) -> str:
        """The thread until just after the grasp, then the needle's eye."""
        if self.phase in (Phase.REACH, Phase.HOME, Phase.CLOSE) or (
            self.phase is Phase.LIFT and self._phase_steps <= 1
        ):
            return "thread"
        return "needle_eye"

    # -- one step of each phase: (move m, yaw step rad); entering the next phase when done ------
    def _reach(self, s: _Scene, events: list[Event]) -> Motion:
        delta = s.grasp_point + np.array([0.0, 0.0, REACH_ABOVE_M]) - s.hand
        move = self._toward(delta, self._fast_speed(), lateral_noise=0.15)
        drz = self._yaw_step(s.layout.thread_yaw_rad, 0.12)
        if np.linalg.norm(delta) < 1.3 * self.config.fast_speed_mean:
            self._enter(Phase.HOME)
        return move, drz

    def _home(self, s: _Scene, events: list[Event]) -> Motion:
        delta = s.grasp_point - s.hand
        move = self._toward(delta, self._slow_speed())
        drz = self._yaw_step(s.layout.thread_yaw_rad, 0.03)
        if np.linalg.norm(delta) < 0.0012:
            self._enter(Phase.CLOSE)
        return move, drz

    def _close(self, s: _Scene, events: list[Event]) -> Motion:
        move = self._toward(s.grasp_point - s.hand, 0.0003)
        if self.env.grasped_vertex is not None and self._phase_steps >= 2:
            self._enter(Phase.LIFT)
        elif self._phase_steps >= 4:  # missed the thread: open and home again
            self._enter(Phase.HOME)
        return move, 0.0

    def _lift(self, s: _Scene, events: list[Event]) -> Motion:
        delta = np.array([0.0, 0.0, LIFT_M + 0.001 - s.hand[2]])
        move = self._toward(delta, self._slow_speed())
        if delta[2] < 0.002:
            self._enter(Phase.TRANSPORT)
        return move, 0.0

    def _transport(self, s: _Scene, events: list[Event]) -> Motion:
        goal_tip = s.eye - TRANSPORT_GOAL_M * s.normal + TRANSPORT_HEIGHT_M * s.up
        delta = goal_tip - s.tip
        move = self._toward(delta, self._fast_speed(), lateral_noise=0.15)
        drz = self._yaw_step(s.layout.needle_yaw_rad, 0.1)
        if np.linalg.norm(delta) < 1.3 * self.config.fast_speed_mean:
            self._aim = self._new_attempt_aim()
            self._enter(Phase.ALIGN)
        return move, drz

    def _align(self, s: _Scene, events: list[Event]) -> Motion:
        goal_tip = s.eye - PRE_INSERT_M * s.normal + self._aim[0] * s.u_axis + self._aim[1] * s.up
        delta = goal_tip - s.tip
        move = self._toward(delta, self._slow_speed())
        drz = self._tip_yaw_correction(s.normal)
        if np.linalg.norm(delta) < 0.0008 or self._phase_steps > 40:
            self._start_attempt(s, events)
        return move, drz

    def _insert(self, s: _Scene, events: list[Event]) -> Motion:
        move = self._insert_move(s)
        if self.env.thread_success:
            self._enter(Phase.PULL)
        else:
            self._fail_if_missed(s, events)
        return move, 0.0

    def _failure(self, s: _Scene, events: list[Event]) -> Motion:
        move = self._toward(s.normal, self._slow_speed() * 0.6)
        if self._phase_steps >= self._reaction_steps:
            events.append((s.t_ns, EventKind.FAILURE_END, f"attempt {self.attempts}"))
            events.append((s.t_ns, EventKind.RECOVERY_START, f"attempt {self.attempts}"))
            self._enter(Phase.RECOVER)
        return move, 0.0

    def _recover(self, s: _Scene, events: list[Event]) -> Motion:
        goal_tip = s.eye - (PRE_INSERT_M + 0.003) * s.normal + 0.004 * s.up
        delta = goal_tip - s.tip
        move = self._toward(delta, self._slow_speed() * 1.3)
        if np.linalg.norm(delta) < 0.0015 or self._phase_steps > 30:
            self._end_recovery(s.t_ns, events)
        return move, 0.0

    def _pull(self, s: _Scene, events: list[Event]) -> Motion:
        move = self._insert_move(s)
        if self._phase_steps * self.config.slow_speed_mean > PULL_M:
            self._enter(Phase.DONE)
        return move, 0.0

    def _hold(self, s: _Scene, events: list[Event]) -> Motion:
        return np.zeros(3), 0.0

    # -- attempts -------------------------------------------------------------------------------
    def _start_attempt(self, s: _Scene, events: list[Event]) -> None:
        self.attempts += 1
        self._attempt_crossings = len(self.env.crossings)
        self._insert_start = s.hand.copy()
        events.append((s.t_ns, EventKind.THREAD_ATTEMPT, f"attempt {self.attempts}"))
        self._enter(Phase.INSERT)

    def _fail_if_missed(self, s: _Scene, events: list[Event]) -> None:
        """Enter the failure phase once the tip passed by the eye, or pushed too far without
        going through (blocked by the needle)."""
        miss = [c for c in self.env.crossings[self._attempt_crossings :] if not c.inside]
        pushed = (
            float(np.dot(s.hand - self._insert_start, s.normal))
            if (self._insert_start is not None)
            else 0.0
        )
        if not (miss or pushed > INSERT_TRAVEL_M):
            return
        start_ns = miss[0].t_ns if miss else s.t_ns
        why = "tip passed by the eye" if miss else "tip blocked by the needle"
        events.append((start_ns, EventKind.FAILURE_START, f"attempt {self.attempts}: {why}"))
        self.failures += 1
        self._reaction_steps = int(self.rng.integers(2, 5))
        self._enter(Phase.FAILURE)

    def take_over_after_miss(self, miss_ns: int, events: list[Event]) -> None:
        """Take the episode over from another driver (a policy) whose threading attempt missed
        at ``miss_ns``: that attempt counts as the operator's, its failure window starts at the
        miss, and the operator reacts (the failure phase), backs off (recover) and tries again,
        as after a miss of its own."""
        self.attempts += 1
        self.failures += 1
        detail = f"attempt {self.attempts}"
        events.append((miss_ns, EventKind.THREAD_ATTEMPT, f"{detail}: the policy's"))
        events.append((miss_ns, EventKind.FAILURE_START, f"{detail}: tip passed by the eye"))
        self._reaction_steps = int(self.rng.integers(1, 3))
        self._enter(Phase.FAILURE)

    def take_over_before_attempt(self) -> None:
        """Take the episode over from another driver (a policy) that holds the thread in front of
        the eye and has not crossed its plane: the operator aims an attempt of its own from where
        the tip is (the align phase, then the insert)."""
        self._aim = self._new_attempt_aim()
        self._enter(Phase.ALIGN)

    def take_over_close_in(self, events: list[Event]) -> None:
        """Take the episode over from another driver (a policy) whose held tip is in front of
        the eye and closer than the pre-insert point (``PRE_INSERT_M``): the operator makes its
        attempt from there, pushing along the eye's normal while it corrects across and up (the
        insert phase), instead of backing off to the pre-insert point to align first."""
        self._aim = self._new_attempt_aim()
        self._start_attempt(self._look(), events)

    def _end_recovery(self, t_ns: int, events: list[Event]) -> None:
        """Back in front of the eye: try again, or give up after ``max_attempts``."""
        events.append((t_ns, EventKind.RECOVERY_END, f"attempt {self.attempts}"))
        if self.attempts >= self.config.max_attempts:
            events.append((t_ns, EventKind.GIVE_UP, f"after {self.attempts} attempts"))
            self._enter(Phase.DONE)
        else:
            events.append((t_ns, EventKind.RETRY, f"attempt {self.attempts + 1}"))
            self._aim = self._new_attempt_aim()
            self._enter(Phase.ALIGN)

    def _insert_move(self, s: _Scene) -> np.ndarray:
        """Push along the eye normal while holding the aimed (u, v) of this attempt."""
        rel = s.tip - s.eye
        u_err = self._aim[0] - float(np.dot(rel, s.u_axis))
        v_err = self._aim[1] - float(np.dot(rel, s.up))
        correction = 0.5 * (u_err * s.u_axis + v_err * s.up)
        move: np.ndarray = self._toward(s.normal, self._slow_speed()) + correction
        return move

    def _tip_yaw_correction(self, normal: np.ndarray) -> float:
        env = self.env
        direction = env.thread_tip() - env.thread_vertex(THREAD_VERTICES - 3)
        err = math.atan2(normal[1], normal[0]) - math.atan2(direction[1], direction[0])
        return float(np.clip(0.5 * _wrap(err), -0.03, 0.03))
