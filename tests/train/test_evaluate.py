"""Algorithm 1 in the simulator: a tiny trained run, a short trial, a replayable rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from train_fixtures import synthetic_split, tiny_config

from dualres.data.io.reader import LogReader
from dualres.data.stats import wilson_interval
from dualres.sim.replay import replay_log
from dualres.train import cli_eval, sim_view, trainer
from dualres.train.data import InMemorySource
from dualres.train.evaluate import (
    BRANCH_TOPIC,
    PREDICTED_GAZE_TOPIC,
    held_out_seeds,
)
from dualres.train.sim_view import FrameSource


def _tiny_run(tmp_path: Path, training_seeds: list[int] | None = None) -> Path:
    """A run of the tiny networks, one batch of one epoch on synthetic rows of the real input
    sizes, with the config.json dualres-eval reads."""
    real = {"fovea_hw": (120, 142), "periphery_hw": (72, 128)}
    source = InMemorySource(
        {"train": synthetic_split(24, 0, **real), "val": synthetic_split(8, 1, **real)},
        {"variant": "dual"},
    )
    run = tmp_path / "run"
    config = tiny_config(epochs=1, max_train_batches=1)
    trainer.train(source, config, run, device="cpu", log=lambda s: None)
    recorded: dict[str, object] = {"config": config.to_dict()}
    if training_seeds is not None:
        recorded["training_seeds"] = training_seeds
    (run / "config.json").write_text(json.dumps(recorded))
    return run


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(13, 16)  # the paper's 81.25 %
    assert lo == pytest.approx(0.5699, abs=1e-3) and hi == pytest.approx(0.9341, abs=1e-3)
    assert wilson_interval(0, 16)[0] == 0.0
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_held_out_seeds_skip_training_seeds() -> None:
    assert held_out_seeds(4, 10, [11, 13, 99]) == [10, 12, 14, 15]


def test_eval_runs_algorithm1_and_writes_replayable_rollouts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _tiny_run(tmp_path, training_seeds=[100_000])
    out = tmp_path / "eval"
    assert cli_eval.main([str(run), "--trials", "1", "--max-steps", "3", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "pick" in printed and "control steps/s" in printed
    report = json.loads((out / "report.json").read_text())
    assert report["seeds"] == [100_001]  # the training seed is skipped
    assert sum(report["steps_per_branch"].values()) == 3
    rollout = Path(report["per_trial"][0]["rollout"])
    with LogReader(rollout) as log:
        topics = log.summary.topics
        assert topics[BRANCH_TOPIC].message_count == 3
        assert topics[PREDICTED_GAZE_TOPIC].message_count == 3
        assert topics["/camera/left/image"].message_count == 3
        assert log.metadata is not None and log.metadata.seed == 100_001
        branches = [m for m in log.iter_decoded([BRANCH_TOPIC])]
    assert len(branches) == 3
    replayed = replay_log(rollout)  # the policy's actions, open loop, retrace its track
    assert replayed.seed == 100_001 and replayed.as_recorded
    assert replayed.max_position_error_mm < 1e-3
    assert cli_eval.main([str(run), "--trials", "1", "-o", str(out)]) == 2
    assert "an evaluation exists; pass --force" in capsys.readouterr().err
    argv = [str(run), "--trials", "1", "--max-steps", "2", "--frames", "jpeg", "-o", str(out)]
    assert cli_eval.main([*argv, "--force"]) == 0
    assert json.loads((out / "report.json").read_text())["frames"] == "jpeg"
    assert cli_eval.main([*argv, "--force", "--recovery-threshold", "0.2"]) == 0
    assert json.loads((out / "report.json").read_text())["recovery_threshold"] == 0.2
    capsys.readouterr()
    assert cli_eval.main([*argv, "--force", "--recovery-threshold", "1.5"]) == 2
    assert "--recovery-threshold is a probability, 0 to 1, got 1.5" in capsys.readouterr().err


class _Frames:
    """A stand-in renderer: one fixed noisy stereo pair (the simulator's config for its quality)."""

    def __init__(self) -> None:
        from dualres.sim.config import SimConfig

        self.config = SimConfig(render=False)
        g = np.random.default_rng(0)
        self.pair = tuple(g.integers(0, 256, (36, 64, 3), dtype=np.uint8) for _ in range(2))

    def render_stereo(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pair


def test_the_networks_can_see_the_frames_as_recorded() -> None:
    env = _Frames()
    raw = sim_view.rendered_frames(env, FrameSource.RAW)  # type: ignore[arg-type]
    assert all(a is b for a, b in zip(raw, env.pair, strict=True))
    jpeg = sim_view.rendered_frames(env, FrameSource.JPEG)  # type: ignore[arg-type]
    for seen, rendered in zip(jpeg, env.pair, strict=True):
        assert seen.shape == rendered.shape and seen.dtype == np.uint8
        assert np.array_equal(seen, sim_view.as_recorded(rendered, env.config.jpeg_quality))
        assert not np.array_equal(seen, rendered)  # lossy: noise does not survive JPEG
    with pytest.raises(ValueError, match="'png' is not a valid FrameSource"):
        sim_view.rendered_frames(env, "png")  # type: ignore[arg-type]


def test_the_oracle_gaze_is_the_grasp_point_seen_by_each_camera() -> None:
    """oracle_gaze: the grasp point projected into both images (what --gaze oracle crops at),
    a StereoGaze in pixels whose normalised form the policy step takes."""
    from dualres.sim.config import SimConfig
    from dualres.sim.env import NeedleThreadingEnv
    from dualres.sim.gaze import CameraView
    from dualres.sim.scene import camera_poses

    env = NeedleThreadingEnv(SimConfig(render=False))
    try:
        env.reset(100000)
        gaze = sim_view.oracle_gaze(env)
        left_pos, right_pos, rot = camera_poses(env.config)
        point = env.thread_vertex(env.layout.grasp_vertex)
        for cal, pos, seen in zip(env.calibration, (left_pos, right_pos), gaze.eyes, strict=True):
            np.testing.assert_allclose(seen, CameraView(cal, pos, rot).project(point))
        assert gaze.frame_size == (env.config.width, env.config.height)
        assert gaze.normalised().dtype == np.float32
        assert np.all(np.abs(gaze.normalised()) <= 1.0)
        assert gaze.left[0] > gaze.right[0]  # the left camera sees the point further right
    finally:
        env.close()


def test_a_trial_ends_where_the_simulation_diverged(tmp_path: Path) -> None:
    """MuJoCo resets a diverged scene to its start: the trial ends in that step, its rollout
    and record carry the physics_reset event and the report names its seed."""
    from dualres.data.contract import EventKind
    from dualres.policy import Policy
    from dualres.sim.config import SimConfig
    from dualres.sim.env import NeedleThreadingEnv
    from dualres.train.evaluate import physics_resets, run_trial
    from dualres.train.tables import evaluation_table

    class DivergingEnv(NeedleThreadingEnv):
        """The real simulator, its velocities blown up before its second step."""

        def step(self, action: object, gripper_command: float) -> object:  # type: ignore[override]
            if self.step_count == 1 and self.data is not None:
                self.data.qvel[:] = 1e300
            return super().step(action, gripper_command)  # type: ignore[arg-type]

    run = _tiny_run(tmp_path)
    env = DivergingEnv(SimConfig(width=320, height=180))
    try:
        result = run_trial(Policy.from_run(run), 7, tmp_path / "trial.mcap", 6, env)
    finally:
        env.close()
    assert result.steps == 2 and not result.thread_success
    assert [e["kind"] for e in result.events] == [EventKind.PHYSICS_RESET]
    assert physics_resets([result]) == [7]
    with LogReader(tmp_path / "trial.mcap") as log:
        kinds = [e.kind for e in log.events()]
    assert EventKind.PHYSICS_RESET in kinds
    report = {
        "trials": 1,
        "seeds": [7],
        "ablation": "proposed",
        "max_steps": 6,
        "pick": {"successes": 0, "rate": 0.0, "ci95": [0.0, 0.79]},
        "thread": {"successes": 0, "rate": 0.0, "ci95": [0.0, 0.79]},
        "steps_per_branch": result.steps_per_branch,
        "recoveries": {"started": 0, "ended_in_success": 0},
        "control_steps_per_s": 1.0,
        "physics_resets": [7],
    }
    text = evaluation_table(report)  # type: ignore[arg-type]
    assert "physics: MuJoCo reset a diverged scene in 1 trial(s) (seeds 7)" in text
