"""Algorithm 1 in the simulator: a tiny trained run, a short trial, a replayable rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from train_fixtures import synthetic_split, tiny_config

from dualres_data.errors import LogReadError
from dualres_data.reader import LogReader
from train import cli_eval, evaluate, trainer
from train.config import ABLATIONS, network_specs
from train.data import InMemorySource
from train.evaluate import (
    BRANCH_TOPIC,
    PREDICTED_GAZE_TOPIC,
    Policy,
    held_out_seeds,
    policy_step,
    wilson_interval,
)
from train.networks import build_network, image_shapes_for, model_args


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
    for _ in range(2):
        out = policy_step(policy, controller, left, right)
        assert out.action.shape == (6,) and np.isfinite(out.action).all()
        assert out.gripper in (0.0, 1.0)
        assert (out.gaze_px is None) == (ablation.startswith("no_gaze"))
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
    (run / "checkpoints" / "gripper.pt").unlink()
    with pytest.raises(LogReadError, match=r"gripper\.pt: missing, the run is unfinished"):
        evaluate.load_policy(run)
