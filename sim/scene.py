"""The needle-threading scene as MJCF: table, sponge block with a needle, a flexible thread, a
mocap-driven gripper and a ZED-Mini-like stereo pair.

World frame = robot base frame: x right (seen from the cameras), y away from the cameras, z up,
metres; the table top is z = 0. The needle's eye is an opening of four box geoms whose free width is
``2 * thread_radius + clearance``; its frame (site ``needle_eye``) has x across the opening, y along
the insertion direction and z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualres.data.contract import CAMERA_FRAME_LEFT, CAMERA_FRAME_RIGHT, CameraCalibration

from .config import SimConfig

# -- fixed geometry (m) -----------------------------------------------------------------------
SPONGE_HALF = 0.025  # the 5 cm x 5 cm sponge block
SPONGE_HEIGHT = 0.030
NEEDLE_HEIGHT = 0.045  # needle length above the sponge
NEEDLE_HALF = 0.0006  # half cross-section of the shaft
EYE_HEIGHT = 0.006  # free height of the eye opening
EYE_POST = 0.0005  # half width of the eye's side posts and caps
THREAD_VERTICES = 26
THREAD_SPACING = 0.004  # 10 cm of thread
THREAD_MASS = 0.002  # kg
FINGER_HALF = 0.0015  # half thickness of a finger (x)
FINGER_OPEN = 0.008  # each finger's travel when open, m
HOME_POSITION = (-0.07, 0.06, 0.10)  # gripper start, m
CAMERA_CENTER = (-0.01, -0.09, 0.19)  # midpoint of the stereo pair, m
CAMERA_PITCH_DEG = 51.0  # below horizontal, looking along +y

# -- random placement (m, rad) ----------------------------------------------------------------
NEEDLE_AREA_CENTER = (0.045, 0.065)
NEEDLE_AREA_HALF = 0.045  # the paper's 9 cm x 9 cm area
NEEDLE_YAW = (-0.55, -0.25)  # eye normal turned towards +x, so the hand never hides the eye
THREAD_AREA = ((-0.10, -0.06), (-0.045, -0.005))  # (x range, y range) of the thread's middle
THREAD_YAW = (-0.65, -0.15)
GRASP_FROM_TIP = (0.018, 0.036)  # short and long grasps (the paper's Fig. 2)


@dataclass(frozen=True)
class SceneLayout:
    """What varies between episodes; drawn from the episode's seed."""

    needle_xy: tuple[float, float]  # centre of the sponge block, m
    needle_yaw_rad: float  # rotation of block and needle about z
    thread_xy: tuple[float, float]  # middle of the thread, m
    thread_yaw_rad: float  # 0 = thread along +y with its tip at the +y end
    grasp_vertex: int  # the thread vertex the operator grasps (tip is THREAD_VERTICES - 1)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> SceneLayout:
        cx, cy = NEEDLE_AREA_CENTER
        needle = (
            cx + rng.uniform(-NEEDLE_AREA_HALF, NEEDLE_AREA_HALF),
            cy + rng.uniform(-NEEDLE_AREA_HALF, NEEDLE_AREA_HALF),
        )
        (x0, x1), (y0, y1) = THREAD_AREA
        from_tip = rng.uniform(*GRASP_FROM_TIP)
        return cls(
            needle_xy=(float(needle[0]), float(needle[1])),
            needle_yaw_rad=float(rng.uniform(*NEEDLE_YAW)),
            thread_xy=(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))),
            thread_yaw_rad=float(rng.uniform(*THREAD_YAW)),
            grasp_vertex=THREAD_VERTICES - 1 - round(from_tip / THREAD_SPACING),
        )

    @property
    def eye_center(self) -> np.ndarray:
        """World position of the eye's centre, m."""
        return np.array([*self.needle_xy, SPONGE_HEIGHT + eye_center_height()])


def eye_center_height() -> float:
    """Height of the eye's centre above the sponge top, m."""
    return NEEDLE_HEIGHT - 2 * EYE_POST - EYE_HEIGHT / 2


def camera_poses(config: SimConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left position, right position, 3x3 rotation whose columns are the MuJoCo camera axes)."""
    a = math.radians(CAMERA_PITCH_DEG)
    x_axis = np.array([1.0, 0.0, 0.0])
    y_axis = np.array([0.0, math.sin(a), math.cos(a)])  # image up
    z_axis = np.cross(x_axis, y_axis)  # MuJoCo cameras look along -z
    center = np.array(CAMERA_CENTER)
    half = 0.5 * config.baseline_m * x_axis
    return center - half, center + half, np.stack([x_axis, y_axis, z_axis], axis=1)


def calibrations(config: SimConfig) -> tuple[CameraCalibration, CameraCalibration]:
    """Pinhole intrinsics of the rendered images (square pixels, principal point at the centre)."""
    f = 0.5 * config.height / math.tan(math.radians(config.fovy_deg) / 2)
    w, h = config.width, config.height
    return (
        CameraCalibration(w, h, f, f, w / 2, h / 2, 0.0, CAMERA_FRAME_LEFT),
        CameraCalibration(w, h, f, f, w / 2, h / 2, config.baseline_m, CAMERA_FRAME_RIGHT),
    )


def _v(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _needle_xml(config: SimConfig) -> str:
    w = config.eye_width_m
    top = SPONGE_HEIGHT + NEEDLE_HEIGHT
    eye_z = SPONGE_HEIGHT + eye_center_height()
    shaft_top = eye_z - EYE_HEIGHT / 2 - 2 * EYE_POST
    post_x = w / 2 + EYE_POST
    bar_half_x = w / 2 + 2 * EYE_POST
    geoms = [
        f'<geom name="needle_shaft" type="box" material="steel" '
        f'size="{_v(NEEDLE_HALF, NEEDLE_HALF, (shaft_top - SPONGE_HEIGHT) / 2 + 0.01)}" '
        f'pos="{_v(0, 0, (shaft_top + SPONGE_HEIGHT) / 2 - 0.01)}"/>',
        f'<geom name="eye_bottom" type="box" material="steel" '
        f'size="{_v(bar_half_x, EYE_POST, EYE_POST)}" pos="{_v(0, 0, shaft_top + EYE_POST)}"/>',
        f'<geom name="eye_top" type="box" material="steel" '
        f'size="{_v(bar_half_x, EYE_POST, EYE_POST)}" pos="{_v(0, 0, top - EYE_POST)}"/>',
    ]
    for side, sign in (("left", -1), ("right", 1)):
        geoms.append(
            f'<geom name="eye_{side}" type="box" material="steel" '
            f'size="{_v(EYE_POST, EYE_POST, EYE_HEIGHT / 2)}" pos="{_v(sign * post_x, 0, eye_z)}"/>'
        )
    return (
        "\n      ".join(geoms)
        + f'\n      <site name="needle_eye" pos="{_v(0, 0, eye_z)}" group="5" rgba="0 0 0 0"/>'
    )


def build_mjcf(config: SimConfig, layout: SceneLayout) -> str:
    """The MJCF document of one episode's scene."""
    r = config.thread_radius_m
    left, right, rot = camera_poses(config)
    xy = f"{_v(*rot[:, 0])} {_v(*rot[:, 1])}"
    thread_euler = _v(0, 0, layout.thread_yaw_rad + math.pi / 2)
    connects = "\n    ".join(
        f'<connect name="grasp_{i}" body1="hand" body2="thread_{i}" anchor="0 0 0" '
        f'active="false" solref="0.004 1"/>'
        for i in range(THREAD_VERTICES)
    )
    return f"""<mujoco model="needle_threading">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{config.physics_timestep_s}" gravity="0 0 -9.81" integrator="discrete"/>
  <visual>
    <global offwidth="{config.width}" offheight="{config.height}" fovy="{config.fovy_deg}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" builtin="gradient" rgb1="0.55 0.42 0.30" rgb2="0.42 0.31 0.22"
             width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="1 1" specular="0.05"/>
    <material name="sponge" rgba="0.93 0.80 0.25 1" specular="0.0"/>
    <material name="steel" rgba="0.86 0.87 0.92 1" specular="0.9" shininess="0.9"/>
    <material name="thread" rgba="0.85 0.08 0.10 1" specular="0.2"/>
    <material name="gripper" rgba="0.25 0.27 0.30 1" specular="0.4"/>
    <material name="finger" rgba="0.15 0.35 0.70 1" specular="0.3"/>
  </asset>
  <worldbody>
    <light name="top" directional="true" pos="0 0 1" dir="0.2 0.4 -1" diffuse="0.6 0.6 0.6"
           castshadow="false"/>
    <geom name="table" type="box" size="0.7 0.5 0.02" pos="0 0.25 -0.02" material="table"/>
    <camera name="left" pos="{_v(*left)}" xyaxes="{xy}" fovy="{config.fovy_deg}"/>
    <camera name="right" pos="{_v(*right)}" xyaxes="{xy}" fovy="{config.fovy_deg}"/>
    <body name="needle_block" pos="{_v(*layout.needle_xy, 0)}" euler="0 0 {layout.needle_yaw_rad}">
      <geom name="sponge" type="box" material="sponge"
            size="{_v(SPONGE_HALF, SPONGE_HALF, SPONGE_HEIGHT / 2)}" pos="0 0 {SPONGE_HEIGHT / 2}"/>
      {_needle_xml(config)}
    </body>
    <body name="hand" mocap="true" pos="{_v(*HOME_POSITION)}">
      <geom name="palm" type="box" size="0.010 0.005 0.0025" pos="0 -0.006 0.0135"
            material="gripper" contype="0" conaffinity="0"/>
      <geom name="forearm" type="capsule" fromto="-0.008 -0.007 0.015 -0.09 -0.025 0.06"
            size="0.006" material="gripper" contype="0" conaffinity="0"/>
      <body name="finger_left" pos="{-FINGER_HALF} 0 0">
        <joint name="finger_left" type="slide" axis="-1 0 0" range="0 {FINGER_OPEN}"
               damping="0.5"/>
        <geom type="box" size="{FINGER_HALF} 0.004 0.0065" pos="0 0 0.0055" material="finger"
              contype="0" conaffinity="0" mass="0.01"/>
      </body>
      <body name="finger_right" pos="{FINGER_HALF} 0 0">
        <joint name="finger_right" type="slide" axis="1 0 0" range="0 {FINGER_OPEN}"
               damping="0.5"/>
        <geom type="box" size="{FINGER_HALF} 0.004 0.0065" pos="0 0 0.0055" material="finger"
              contype="0" conaffinity="0" mass="0.01"/>
      </body>
    </body>
    <flexcomp name="thread" type="grid" dim="1" count="{THREAD_VERTICES} 1 1"
              spacing="{THREAD_SPACING} {THREAD_SPACING} {THREAD_SPACING}"
              pos="{_v(*layout.thread_xy, r + 0.0002)}" euler="{thread_euler}" radius="{r}"
              mass="{THREAD_MASS}" material="thread">
      <edge equality="true"/>
      <elasticity young="1e8" poisson="0" thickness="{2 * r}"/>
      <contact selfcollide="none" condim="3" friction="0.6" solref="0.004 1"/>
    </flexcomp>
  </worldbody>
  <equality>
    {connects}
  </equality>
  <actuator>
    <position name="finger_left" joint="finger_left" kp="40" ctrlrange="0 {FINGER_OPEN}"/>
    <position name="finger_right" joint="finger_right" kp="40" ctrlrange="0 {FINGER_OPEN}"/>
  </actuator>
</mujoco>
"""
