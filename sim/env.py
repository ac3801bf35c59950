"""The needle-threading task as a small environment: the scripted teleoperator and a trained
policy are its two clients.

>>> env = NeedleThreadingEnv(SimConfig(width=1280, height=720))
>>> obs = env.reset(seed=3)
>>> obs = env.step([0.0, 0.0, -0.002, 0.0, 0.0, 0.0], gripper_command=0)
>>> left_rgb, right_rgb = env.render_stereo()

Actions are end-effector deltas in the base (world) frame: ``[dx, dy, dz]`` in m and a rotation
vector ``[drx, dry, drz]`` in rad, applied over one 10 Hz step (the mocap target moves linearly
through the physics substeps). ``gripper_command`` is 0 (open) or 1 (closed). Grasping is a pair of
connect constraints switched on when the fingers close around a thread vertex; the task checks are
geometric: pick success = thread held in the gripper and lifted 1 cm off the table, thread success =
the thread's tip crosses the plane of the needle's eye inside the opening.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass

import mujoco
import numpy as np

from dualres.data.contract import CameraCalibration, EventKind
from dualres.data.errors import UsageError

from .config import SimConfig
from .scene import (
    EYE_HEIGHT,
    FINGER_OPEN,
    THREAD_VERTICES,
    SceneLayout,
    build_mjcf,
    calibrations,
)

__all__ = ["NeedleThreadingEnv", "Observation", "SimConfig"]

SETTLE_S = 0.3  # physics time the thread gets to settle on the table at reset, s
GRASP_REACH_M = 0.004  # a vertex this close to the finger centre is caught when they close, m
LIFT_HEIGHT_M = 0.01  # pick success: the grasped vertex this high above the table, m
MAX_STEP_M = 0.05  # translation per step beyond this is clipped, m
MAX_ROTATION_RAD = 0.3  # rotation per step beyond this is clipped, rad
WORKSPACE = np.array([[-0.30, 0.30], [-0.12, 0.35], [0.001, 0.25]])  # mocap bounds (x, y, z), m
FINGER_JOINTS = ("finger_left", "finger_right")


@dataclass(frozen=True)
class Observation:
    """What a client sees after reset/step. Images are None when ``config.render`` is False."""

    step: int  # steps taken since reset
    t_ns: int  # simulated time since reset, ns
    left_rgb: np.ndarray | None  # HxWx3 uint8
    right_rgb: np.ndarray | None
    ee_position: np.ndarray  # (3,) m, base frame
    ee_orientation: np.ndarray  # (4,) unit quaternion x, y, z, w
    gripper_opening_m: float  # distance between the fingers, m
    pick_success: bool
    thread_success: bool
    done: bool  # thread success or the step limit


@dataclass(frozen=True)
class EyeCrossing:
    """The thread's tip crossed the eye plane (forwards) at ``t_ns``; ``u``/``v`` in m."""

    t_ns: int
    u_m: float  # across the opening, 0 = centre
    v_m: float  # vertical, 0 = centre
    inside: bool


def _make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # the GL backend's own error types vary
        backend = os.environ.get("MUJOCO_GL", "")
        raise UsageError(
            f"MuJoCo could not open an offscreen OpenGL context with MUJOCO_GL={backend!r} "
            f"({type(exc).__name__}: {exc}); install libegl1 (MUJOCO_GL=egl) or libosmesa6 "
            "(MUJOCO_GL=osmesa), set MUJOCO_GL before starting, or use SimConfig(render=False)"
        ) from exc


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _rotvec_quat(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation vector, rad."""
    q = np.empty(4)
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    return q


DIVERGENCE_WARNINGS = {  # MuJoCo resets the scene after each of these
    "position": mujoco.mjtWarning.mjWARN_BADQPOS,
    "velocity": mujoco.mjtWarning.mjWARN_BADQVEL,
    "acceleration": mujoco.mjtWarning.mjWARN_BADQACC,
}


_SHOWN_WARNINGS: set[str] = set()


def _show_once(message: str) -> None:
    """MuJoCo's warning handler while a simulator exists: each kind of warning (its text without
    the numbers) once per process on stderr. The solver can repeat one hundreds of times a trial
    ("Linesearch objective is not convex": 523 lines in one 60-trial evaluation), burying the
    progress lines; a divergence is in the episode's events as well (``physics_reset``)."""
    kind = re.sub(r"[-+]?\d[\d.e+-]*", "N", message)
    if kind not in _SHOWN_WARNINGS:
        _SHOWN_WARNINGS.add(kind)
        print(f"MuJoCo warning (each kind shown once): {message}", file=sys.stderr, flush=True)


def _divergence_counts(data: mujoco.MjData) -> dict[str, int]:
    return {name: int(data.warning[w].number) for name, w in DIVERGENCE_WARNINGS.items()}


class NeedleThreadingEnv:
    """The MuJoCo needle-threading task with a step limit of ``config.max_steps``."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        mujoco.set_mju_user_warning(_show_once)
        self.max_steps = self.config.max_steps
        self.calibration: tuple[CameraCalibration, CameraCalibration] = calibrations(self.config)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.layout: SceneLayout | None = None
        self._renderer: mujoco.Renderer | None = None
        self._frames: tuple[np.ndarray, np.ndarray] | None = None
        self.step_count = 0
        self.pick_success = False
        self.thread_success = False
        self.events: list[tuple[int, str, str]] = []  # (t_ns, EventKind, detail) since reset
        self.crossings: list[EyeCrossing] = []
        self.grasped_vertex: int | None = None

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int) -> Observation:
        """Start an episode: the layout (needle, thread, grasp point) is drawn from ``seed``."""
        self.layout = SceneLayout.sample(np.random.default_rng(seed))
        model = mujoco.MjModel.from_xml_string(build_mjcf(self.config, self.layout))
        data = mujoco.MjData(model)
        self.model, self.data = model, data
        self._eq_ids = [model.equality(f"grasp_{i}").id for i in range(THREAD_VERTICES)]
        self._vertex_body = [model.body(f"thread_{i}").id for i in range(THREAD_VERTICES)]
        self._finger_qpos = [model.joint(n).qposadr[0] for n in FINGER_JOINTS]
        self._eye_site = model.site("needle_eye").id
        data.ctrl[:] = FINGER_OPEN
        data.qpos[self._finger_qpos] = FINGER_OPEN
        for _ in range(round(SETTLE_S / model.opt.timestep)):
            mujoco.mj_step(model, data)
        data.time = 0.0
        self.step_count = 0
        self.gripper_command = 0.0  # the command in force: open until a step closes it
        self.pick_success = self.thread_success = False
        self.events, self.crossings, self.grasped_vertex = [], [], None
        self.physics_reset_at: int | None = None  # the step in which MuJoCo reset the scene
        self._diverged = _divergence_counts(data)
        self._frames = None
        if self.config.render:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = _make_renderer(model, self.config.width, self.config.height)
        self._prev_tip_local = self._tip_in_eye_frame()
        return self._observe()

    def _check_physics(self, t_ns: int) -> None:
        """When the simulation diverges (a NaN or huge joint position, velocity or
        acceleration), MuJoCo resets the scene to its initial state and counts a warning: the
        world after it is not the episode's. The first such step is kept in
        ``physics_reset_at`` and as a ``physics_reset`` event (an evaluation ends the trial
        there)."""
        _, data = self._require()
        counts = _divergence_counts(data)
        changed = [name for name in counts if counts[name] != self._diverged[name]]
        self._diverged = counts
        if changed and self.physics_reset_at is None:
            self.physics_reset_at = self.step_count
            name = changed[0]
            dof = int(data.warning[DIVERGENCE_WARNINGS[name]].lastinfo)
            self.events.append(
                (
                    t_ns,
                    EventKind.PHYSICS_RESET,
                    f"step {self.step_count}: bad {name} at DOF {dof}; MuJoCo reset the scene",
                )
            )

    def step(self, action: np.ndarray | list[float], gripper_command: float) -> Observation:
        """Apply one end-effector delta (m, rad; base frame) and gripper command (0/1)."""
        model, data = self._require()
        if self.step_count >= self.max_steps:
            raise UsageError(
                f"episode is over: step limit {self.max_steps} reached at step "
                f"{self.step_count}; call reset(seed)"
            )
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise UsageError(
                f"step {self.step_count}: action must be 6 finite numbers "
                f"[dx, dy, dz, drx, dry, drz], got {np.asarray(action).tolist()}"
            )
        closed = float(gripper_command) >= 0.5
        move = a[:3]
        norm = float(np.linalg.norm(move))
        if norm > MAX_STEP_M:
            move = move * (MAX_STEP_M / norm)
        rotvec = a[3:]
        angle = float(np.linalg.norm(rotvec))
        if angle > MAX_ROTATION_RAD:
            rotvec = rotvec * (MAX_ROTATION_RAD / angle)
        start_pos = data.mocap_pos[0].copy()
        start_quat = data.mocap_quat[0].copy()
        goal_pos = np.clip(start_pos + move, WORKSPACE[:, 0], WORKSPACE[:, 1])
        data.ctrl[:] = 0.0 if closed else FINGER_OPEN
        self.gripper_command = 1.0 if closed else 0.0
        if not closed and self.grasped_vertex is not None:
            self._release()
        substeps = self.config.substeps
        dt_ns = round(model.opt.timestep * 1e9)
        t0_ns = self.step_count * self.config.step_ns
        for k in range(1, substeps + 1):
            f = k / substeps
            data.mocap_pos[0] = start_pos + f * (goal_pos - start_pos)
            data.mocap_quat[0] = _quat_mul(_rotvec_quat(f * rotvec), start_quat)
            mujoco.mj_step(model, data)
            t_ns = t0_ns + k * dt_ns
            if closed and self.grasped_vertex is None and self.gripper_opening() < 0.002:
                self._try_grasp(t_ns)
            self._check_eye(t_ns)
        self._check_physics(t0_ns + substeps * dt_ns)
        self.step_count += 1
        t_ns = self.step_count * self.config.step_ns
        if (
            not self.pick_success
            and self.grasped_vertex is not None
            and float(data.xpos[self._vertex_body[self.grasped_vertex]][2]) > LIFT_HEIGHT_M
        ):
            self.pick_success = True
            self.events.append((t_ns, EventKind.PICK_SUCCESS, f"vertex {self.grasped_vertex}"))
        self._frames = None
        return self._observe()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> NeedleThreadingEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sensing --------------------------------------------------------------------------------
    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) HxWx3 uint8 images of the current state (rendered once per step)."""
        model, data = self._require()
        if self._renderer is None:
            raise UsageError(
                "render_stereo() needs SimConfig(render=True); this environment "
                "was made with render=False"
            )
        if self._frames is None:
            images = []
            for camera in ("left", "right"):
                self._renderer.update_scene(data, camera)
                flags = self._renderer.scene.flags
                flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                images.append(self._renderer.render().copy())
            self._frames = (images[0], images[1])
        return self._frames

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End-effector (finger centre) position (m) and orientation quaternion x, y, z, w."""
        _, data = self._require()
        w, x, y, z = data.mocap_quat[0]
        return data.mocap_pos[0].copy(), np.array([x, y, z, w])

    def gripper_opening(self) -> float:
        """Distance between the fingers, m."""
        _, data = self._require()
        return float(sum(data.qpos[i] for i in self._finger_qpos))

    def finger_joints(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Names and positions (m) of the two prismatic finger joints."""
        _, data = self._require()
        return FINGER_JOINTS, np.array([data.qpos[i] for i in self._finger_qpos])

    def thread_vertex(self, index: int) -> np.ndarray:
        """World position of a thread vertex, m (``THREAD_VERTICES - 1`` is the tip)."""
        _, data = self._require()
        position: np.ndarray = data.xpos[self._vertex_body[index]].copy()
        return position

    def thread_tip(self) -> np.ndarray:
        return self.thread_vertex(THREAD_VERTICES - 1)

    def eye_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre (m) and 3x3 rotation of the eye: x across the opening, y insertion, z up."""
        _, data = self._require()
        return (
            data.site_xpos[self._eye_site].copy(),
            data.site_xmat[self._eye_site].reshape(3, 3).copy(),
        )

    @property
    def time_ns(self) -> int:
        return self.step_count * self.config.step_ns

    # -- internals ------------------------------------------------------------------------------
    def _require(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self.model is None or self.data is None:
            raise UsageError("call reset(seed) before using the environment")
        return self.model, self.data

    def _observe(self) -> Observation:
        pos, quat = self.ee_pose()
        left = right = None
        if self.config.render:
            left, right = self.render_stereo()
        return Observation(
            step=self.step_count,
            t_ns=self.time_ns,
            left_rgb=left,
            right_rgb=right,
            ee_position=pos,
            ee_orientation=quat,
            gripper_opening_m=self.gripper_opening(),
            pick_success=self.pick_success,
            thread_success=self.thread_success,
            done=self.thread_success or self.step_count >= self.max_steps,
        )

    def _tip_in_eye_frame(self) -> np.ndarray:
        center, rot = self.eye_frame()
        local: np.ndarray = rot.T @ (self.thread_tip() - center)
        return local

    def _check_eye(self, t_ns: int) -> None:
        local = self._tip_in_eye_frame()
        prev = self._prev_tip_local
        self._prev_tip_local = local
        if not (prev[1] < 0.0 <= local[1]):
            return
        f = -prev[1] / (local[1] - prev[1])
        u, v = (prev + f * (local - prev))[[0, 2]]
        if abs(u) > 0.03 or abs(v) > 0.03:
            return  # nowhere near the needle
        inside = abs(u) < self.config.eye_width_m / 2 and abs(v) < EYE_HEIGHT / 2
        self.crossings.append(EyeCrossing(t_ns, float(u), float(v), inside))
        if inside and not self.thread_success:
            self.thread_success = True
            self.events.append(
                (
                    t_ns,
                    EventKind.SUCCESS,
                    f"tip through the eye at u={u * 1e3:.2f} mm, v={v * 1e3:.2f} mm",
                )
            )
        elif not inside:
            self.events.append(
                (
                    t_ns,
                    EventKind.MISS,
                    f"tip passed the eye at u={u * 1e3:.2f} mm, v={v * 1e3:.2f} mm",
                )
            )

    def _try_grasp(self, t_ns: int) -> None:
        model, data = self._require()
        hand_pos = data.mocap_pos[0]
        positions = data.xpos[self._vertex_body]
        dist = np.linalg.norm(positions - hand_pos, axis=1)
        nearest = int(np.argmin(dist))
        if dist[nearest] > GRASP_REACH_M:
            return
        flat = np.empty(9)
        mujoco.mju_quat2Mat(flat, data.mocap_quat[0])
        hand_rot = flat.reshape(3, 3)
        for i in (nearest - 1, nearest, nearest + 1):
            if 0 <= i < THREAD_VERTICES:
                eq = self._eq_ids[i]
                model.eq_data[eq, 0:3] = hand_rot.T @ (positions[i] - hand_pos)
                model.eq_data[eq, 3:6] = 0.0
                data.eq_active[eq] = 1
        self.grasped_vertex = nearest
        self.events.append((t_ns, EventKind.GRASP, f"vertex {nearest}"))

    def _release(self) -> None:
        _, data = self._require()
        data.eq_active[:] = 0
        self.events.append((self.time_ns, EventKind.RELEASE, f"vertex {self.grasped_vertex}"))
        self.grasped_vertex = None
