"""The MuJoCo needle-threading simulator, the scripted teleoperator and synthetic gaze.

Importing this package picks the headless OpenGL backend before anything imports ``mujoco``:
``MUJOCO_GL`` is left alone when the user set it, else it becomes ``egl`` when libEGL is found
(Mesa llvmpipe renders on the CPU), ``osmesa`` when only libOSMesa is, and ``disable`` when
neither is (physics only). On the team machine EGL works; OSMesa is not installed, and
``MUJOCO_GL=osmesa`` then fails inside ``import mujoco``.
"""

from __future__ import annotations

import ctypes.util
import os
import sys


def _pick_gl_backend() -> str:
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    # No headless GL library: physics still works (SimConfig(render=False)); creating a renderer
    # raises a UsageError that says what to install.
    return "disable"


if "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", _pick_gl_backend())
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        # PyOpenGL must agree with mujoco on the platform of the offscreen context.
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
