"""The environment API the evaluator calls, the scene geometry and the calibration."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from dualres.data.errors import UsageError
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.gaze import CameraView
from dualres.sim.scene import SPONGE_HEIGHT, SceneLayout, camera_poses

TINY = dict(width=160, height=90)


@pytest.fixture(scope="module")
def env() -> Iterator[NeedleThreadingEnv]:
    e = NeedleThreadingEnv(SimConfig(**TINY, max_steps=6))
    yield e
    e.close()


def test_reset_step_render(env: NeedleThreadingEnv) -> None:
    obs = env.reset(seed=4)
    assert obs.step == 0 and obs.t_ns == 0 and not obs.done
    assert obs.left_rgb is not None and obs.left_rgb.shape == (90, 160, 3)
    assert obs.left_rgb.dtype == np.uint8
    start, quat = env.ee_pose()
    assert quat.shape == (4,) and np.isclose(np.linalg.norm(quat), 1.0)
    obs = env.step([0.01, 0.0, -0.005, 0.0, 0.0, 0.05], gripper_command=0)
    assert obs.step == env.step_count == 1 and obs.t_ns == 100_000_000
    np.testing.assert_allclose(obs.ee_position - start, [0.01, 0.0, -0.005], atol=1e-9)
    left, right = env.render_stereo()
    assert left is obs.left_rgb  # rendered once per step
    assert not np.array_equal(left, right)  # 63 mm apart
    assert not env.pick_success and not env.thread_success
    cal_left, cal_right = env.calibration
    assert cal_left.baseline_m == 0.0 and cal_right.baseline_m == pytest.approx(0.063)
    assert env.max_steps == 6


def test_step_limit_and_bad_actions(env: NeedleThreadingEnv) -> None:
    env.reset(seed=4)
    with pytest.raises(UsageError, match=r"step 0: action must be 6 finite numbers"):
        env.step([0.0, 0.0, 0.0], 0)
    with pytest.raises(UsageError, match=r"step 0: action must be 6 finite numbers"):
        env.step([np.nan, 0, 0, 0, 0, 0], 0)
    for _ in range(6):
        obs = env.step(np.zeros(6), 0)
    assert obs.done
    with pytest.raises(UsageError, match=r"step limit 6 reached at step 6; call reset"):
        env.step(np.zeros(6), 0)


def test_no_render_mode_refuses_frames() -> None:
    env = NeedleThreadingEnv(SimConfig(render=False))
    with pytest.raises(UsageError, match=r"call reset\(seed\) before"):
        env.ee_pose()
    obs = env.reset(seed=1)
    assert obs.left_rgb is None
    with pytest.raises(UsageError, match=r"render_stereo\(\) needs SimConfig\(render=True\)"):
        env.render_stereo()


def test_config_checks_quote_the_value() -> None:
    with pytest.raises(UsageError, match=r"clearance_m must be in \[0.0002, 0.005\] m, got 0.01"):
        SimConfig(clearance_m=0.01)
    with pytest.raises(UsageError, match=r"failure_rate must be in \[0, 1\), got 1.5"):
        SimConfig().teleop.__class__(failure_rate=1.5)


def test_layout_is_drawn_from_the_seed() -> None:
    a = SceneLayout.sample(np.random.default_rng(7))
    assert a == SceneLayout.sample(np.random.default_rng(7))
    assert a != SceneLayout.sample(np.random.default_rng(8))
    xs = [SceneLayout.sample(np.random.default_rng(s)).needle_xy for s in range(200)]
    spread = np.ptp(np.array(xs), axis=0)
    assert np.all(spread <= 0.09) and np.all(spread > 0.08)  # the 9 cm x 9 cm area


def test_eye_opening_follows_clearance() -> None:
    env = NeedleThreadingEnv(SimConfig(render=False, clearance_m=0.002))
    env.reset(seed=2)
    model = env.model
    assert model is not None
    gap = model.geom("eye_right").pos[0] - model.geom("eye_left").pos[0]
    post = 2 * model.geom("eye_right").size[0]
    assert gap - post == pytest.approx(2 * 0.0007 + 0.002)


def test_calibration_matches_the_rendering() -> None:
    """A point on the yellow sponge projects onto yellow pixels in both cameras."""
    config = SimConfig(width=320, height=180)
    env = NeedleThreadingEnv(config)
    try:
        env.reset(seed=0)
        assert env.layout is not None
        left_pos, right_pos, rot = camera_poses(config)
        point = np.array([*env.layout.needle_xy, SPONGE_HEIGHT]) + np.array([0.012, -0.012, 0])
        for view, image in zip(
            (
                CameraView(env.calibration[0], left_pos, rot),
                CameraView(env.calibration[1], right_pos, rot),
            ),
            env.render_stereo(),
            strict=True,
        ):
            pixel = view.project(point)
            assert pixel is not None
            r, g, b = image[int(pixel[1]), int(pixel[0])].astype(int)
            assert r > 150 and g > 120 and b < 110, (pixel, (r, g, b))
    finally:
        env.close()


def test_missing_gl_backend_is_one_clear_error() -> None:
    import os
    import subprocess
    import sys

    code = (
        "from dualres.sim.env import NeedleThreadingEnv, SimConfig\n"
        "NeedleThreadingEnv(SimConfig(width=16, height=16)).reset(0)\n"
    )
    env = {**os.environ, "MUJOCO_GL": "disable"}
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert result.returncode != 0
    assert "could not open an offscreen OpenGL context with MUJOCO_GL='disable'" in result.stderr


def test_a_diverged_step_is_a_physics_reset_event() -> None:
    """MuJoCo resets the scene when the solver diverges; the env says in which step, once."""
    from dualres.data.contract import EventKind

    env = NeedleThreadingEnv(SimConfig(render=False, max_steps=6))
    env.reset(3)
    env.step(np.zeros(6), 0.0)
    assert env.physics_reset_at is None and not env.events
    assert env.data is not None
    env.data.qvel[:] = 1e300  # diverges in the next step's first substep
    env.step(np.zeros(6), 0.0)
    assert env.physics_reset_at == 1
    kinds = [kind for _, kind, _ in env.events]
    assert kinds == [EventKind.PHYSICS_RESET]
    assert "step 1: bad velocity at DOF 0; MuJoCo reset the scene" in env.events[0][2]
    env.data.qvel[:] = 1e300
    env.step(np.zeros(6), 0.0)
    assert env.physics_reset_at == 1 and len(env.events) == 1  # the first reset only
    env.reset(3)
    assert env.physics_reset_at is None


def test_each_kind_of_mujoco_warning_is_shown_once(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from dualres.sim import env as sim_env

    monkeypatch.setattr(sim_env, "_SHOWN_WARNINGS", set())  # none shown yet in this process
    env = NeedleThreadingEnv(SimConfig(render=False, max_steps=6))
    for seed in (3, 4):  # the same warning in two episodes, at other times and DOFs
        env.reset(seed)
        assert env.data is not None
        env.data.qvel[:] = 1e300
        env.step(np.zeros(6), 0.0)
        assert env.physics_reset_at == 0
    lines = [line for line in capfd.readouterr().err.splitlines() if "QVEL" in line]
    assert len(lines) == 1, lines  # MuJoCo warns in each episode; shown once
    assert lines[0].startswith("MuJoCo warning (each kind shown once): Nan, Inf or huge value")
