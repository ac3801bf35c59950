"""Algorithm 1 in the simulator: a tiny trained run, a short trial, a replayable rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from train_fixtures import synthetic_split, tiny_config

from dualres.data.contract import SIM_STATE_DIM
from dualres.data.errors import LogReadError
from dualres.data.io.reader import LogReader
from dualres.train import cli_eval, evaluate, sim_view, trainer
from dualres.train.config import ABLATIONS, network_specs
from dualres.train.data import InMemorySource
from dualres.train.evaluate import (
    BRANCH_TOPIC,
    PREDICTED_GAZE_TOPIC,
    Policy,
    held_out_seeds,
    policy_step,
    wilson_interval,
)
from dualres.train.networks import build_network, image_shapes_for, model_args
from dualres.train.sim_view import FrameSource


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
    real = {"fovea_hw": (120, 142), "periphery_hw": (72, 128)}
    source = InMemorySource(
        {"train": synthetic_split(24, 0, **real), "val": synthetic_split(8, 1, **real)},
        {"variant": "dual"},
    )
    run = tmp_path / "run"
    config = tiny_config(epochs=1, max_train_batches=1)
    trainer.train(source, config, run, device="cpu", log=lambda s: None)
    (run / "config.json").write_text(
        json.dumps({"config": config.to_dict(), "training_seeds": [100_000]})
    )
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


@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_policy_step_runs_every_ablation(ablation: str) -> None:
    config = tiny_config(ablation=ablation)
    channels = 3 if ablation == "left_camera_only" else 6
    fovea_hw = (60, 71) if ablation == "half_resolution" else (120, 142)
    shapes = image_shapes_for(fovea_hw, (72, 128))
    nets = {
        name: build_network(model_args(spec, channels, shapes, config)).eval()
        for name, spec in network_specs(config).items()
    }
    policy = Policy(
        config, nets, torch.zeros(6), torch.full((6,), 0.002), channels, (fovea_hw[1], fovea_hw[0])
    )
    controller = policy.controller()
    rng = np.random.default_rng(0)
    left, right = (rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8) for _ in range(2))
    state = rng.normal(0, 0.05, SIM_STATE_DIM) if policy.uses_state else None
    assert policy.uses_state == (ablation == "privileged_state")
    for _ in range(2):
        out = policy_step(policy, controller, left, right, sim_state=state)
        assert out.action.shape == (6,) and np.isfinite(out.action).all()
        assert out.gripper in (0.0, 1.0)
        no_gaze = ablation.startswith("no_gaze") or ablation == "privileged_state"
        assert (out.gaze is None) == no_gaze
    if "speed_classifier" not in nets:
        assert out.decision.branch.value != "fast"


def test_the_policy_loads_every_network_after_a_partial_retrain(tmp_path: Path) -> None:
    source = InMemorySource(
        {"train": synthetic_split(16, 0), "val": synthetic_split(8, 1)}, {"variant": "dual"}
    )
    run = tmp_path / "run"
    config = tiny_config(epochs=1, max_train_batches=1)
    trainer.train(source, config, run, device="cpu", log=lambda s: None)
    # what `dualres-train ... --networks gaze --resume` leaves in config.json
    partial = tiny_config(epochs=1, max_train_batches=1, networks=("gaze",))
    (run / "config.json").write_text(json.dumps({"config": partial.to_dict()}))
    policy = evaluate.load_policy(run)
    assert set(policy.nets) == set(network_specs(config))
    assert policy.recovery_threshold == 0.5  # Algorithm 1's, the checkpoint's by default
    theta = run / "checkpoints" / "recovery_classifier.pt"
    torch.save({**torch.load(theta, weights_only=True), "decision_threshold": 0.25}, theta)
    assert evaluate.load_policy(run).recovery_threshold == 0.25
    (run / "checkpoints" / "gripper.pt").unlink()
    with pytest.raises(LogReadError, match=r"gripper\.pt: missing, the run is unfinished"):
        evaluate.load_policy(run)


class _Stub(torch.nn.Module):
    """A network whose output is fixed; it records that it ran and the fovea it was given."""

    def __init__(self, output: list[float], calls: list[str], name: str) -> None:
        super().__init__()
        self.output = torch.tensor([output])
        self.calls, self.name = calls, name
        self.trunks = torch.nn.ModuleDict()
        self.seen: list[torch.Tensor] = []

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        self.calls.append(self.name)
        if "fovea" in batch:
            self.seen.append(batch["fovea"])
        return self.output


def _stub_policy(recovery_logit: float, fast_logit: float, calls: list[str]) -> Policy:
    from dualres.train.config import FAST, GRIPPER, RECOVERY, SLOW

    config = tiny_config(mdn_components=1)
    gaze = [0.0] * 12  # one component per eye: mean (0, 0) = the image centre
    nets = {
        "gaze": _Stub(gaze, calls, "gaze"),
        FAST: _Stub([1.0] * 6, calls, FAST),
        SLOW: _Stub([2.0] * 6, calls, SLOW),
        RECOVERY: _Stub([3.0] * 6, calls, RECOVERY),
        GRIPPER: _Stub([5.0], calls, GRIPPER),
        "recovery_classifier": _Stub([recovery_logit], calls, "recovery_classifier"),
        "recovery_steps": _Stub([0.4], calls, "recovery_steps"),  # 0.4 * 10 = 4 steps
        "speed_classifier": _Stub([fast_logit], calls, "speed_classifier"),
    }
    stats = {
        FAST: (torch.zeros(6), torch.full((6,), 0.01)),
        SLOW: (torch.zeros(6), torch.full((6,), 0.001)),
        RECOVERY: (torch.full((6,), 0.5), torch.full((6,), 0.1)),
    }
    return Policy(
        config,
        nets,
        torch.zeros(6),
        torch.ones(6),
        6,
        (142, 120),
        stats,  # type: ignore[arg-type]
    )


@pytest.mark.parametrize(
    ("recovery_logit", "fast_logit", "branch", "action"),
    [
        (-5.0, 5.0, "fast", 0.01),  # 1.0 * 0.01 + 0
        (-5.0, -5.0, "slow", 0.002),  # 2.0 * 0.001 + 0
        (5.0, -5.0, "recovery", 0.8),  # 3.0 * 0.1 + 0.5
        (5.0, 5.0, "fast", 0.01),  # the fast branch comes first (Algorithm 1 line 16)
    ],
)
def test_policy_step_runs_the_branch_the_classifiers_choose(
    recovery_logit: float, fast_logit: float, branch: str, action: float
) -> None:
    calls: list[str] = []
    policy = _stub_policy(recovery_logit, fast_logit, calls)
    controller = policy.controller()
    left = np.zeros((720, 1280, 3), np.uint8)
    out = policy_step(policy, controller, left, left.copy())
    assert out.decision.branch.value == branch
    assert np.allclose(out.action, action)
    assert out.gripper == 1.0
    ran = [c for c in calls if c in ("fast", "slow", "recovery")]
    assert ran == [branch]
    if branch == "recovery":
        assert out.decision.started_recovery and out.decision.predicted_steps == 4
        assert "recovery_steps" in calls
        # while the counter runs, a slow step stays in recovery whatever the classifier says
        policy.nets["recovery_classifier"].output = torch.tensor([[-5.0]])  # type: ignore[union-attr]
        assert policy_step(policy, controller, left, left).decision.branch.value == "recovery"
    # psi runs when theta fires with no recovery running, in either branch (Algorithm 1 as written)
    assert ("recovery_steps" in calls) == (recovery_logit > 0)


def test_the_recovery_threshold_decides_when_a_recovery_starts() -> None:
    """P(failure) = sigmoid(-1.5) = 0.18: below Algorithm 1's 0.5, above a threshold of 0.15."""
    policy = _stub_policy(-1.5, -5.0, [])
    left = np.zeros((720, 1280, 3), np.uint8)
    assert policy_step(policy, policy.controller(), left, left).decision.branch.value == "slow"
    policy.recovery_threshold = 0.15
    out = policy_step(policy, policy.controller(), left, left)
    assert out.decision.branch.value == "recovery" and out.decision.started_recovery
    assert out.recovery_prob == pytest.approx(0.182, abs=1e-3)


def test_policy_step_crops_at_the_predicted_or_the_oracle_gaze() -> None:
    calls: list[str] = []
    policy = _stub_policy(-5.0, -5.0, calls)
    frame = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    gripper = policy.nets["gripper"]
    out = policy_step(policy, policy.controller(), frame, frame)
    assert out.gaze is not None and np.allclose(out.gaze.packed(), [640, 360, 640, 360])
    centre = frame[300:420, 569:711].transpose(2, 0, 1)
    assert np.array_equal(gripper.seen[-1][0, :3].numpy(), centre)  # type: ignore[union-attr]
    oracle = np.array([-0.5, -0.5, 0.5, 0.5])  # (320, 180) left, (960, 540) right
    out = policy_step(policy, policy.controller(), frame, frame, oracle)
    assert "gaze" not in calls[-8:]
    assert out.gaze is not None and np.allclose(out.gaze.packed(), [320, 180, 960, 540])
    right = frame[480:600, 889:1031].transpose(2, 0, 1)
    assert np.array_equal(gripper.seen[-1][0, 3:].numpy(), right)  # type: ignore[union-attr]
