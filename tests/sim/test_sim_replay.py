"""The action convention closes the loop: the per-step actions that annotate/export derive from a
recorded log (pose deltas, rotation vector in the base frame) replayed open-loop in the
environment reproduce the recorded end-effector track and the task outcome. If export and the
environment disagreed on the convention, no policy could learn from the logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualres.data.io.episode import load_episode
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.record import record_episode


def test_replaying_logged_actions_reproduces_the_episode(tmp_path: Path) -> None:
    seed = 3  # misses once, then threads: exercises grasp, lift, retreat and insertion
    summary = record_episode(tmp_path / "ep.mcap", seed, SimConfig(width=64, height=36))
    assert summary.thread_success
    ep = load_episode(tmp_path / "ep.mcap")
    actions = pose_delta_actions(ep.ee_position, ep.ee_orientation)

    env = NeedleThreadingEnv(SimConfig(render=False))
    env.reset(seed)
    errors, angle_errors = [], []
    for step in range(len(ep) - 1):
        pos, quat = env.ee_pose()
        errors.append(float(np.linalg.norm(pos - ep.ee_position[step])))
        angle_errors.append(1.0 - abs(float(np.dot(quat, ep.ee_orientation[step]))))
        env.step(actions[step], ep.gripper_command[step])
    env.close()
    assert max(errors) < 1e-6  # m
    assert max(angle_errors) < 1e-9
    assert env.pick_success and env.thread_success
