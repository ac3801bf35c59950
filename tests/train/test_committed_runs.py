"""The committed DAgger runs are what models/README.md says they are: the networks a run took
from its base are the base's byte for byte, and its committed held-out report is what its
committed checkpoints do."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
GAZE_REFINE_RUN = REPO / "models" / "proposed_dagger_gaze_refine"
SECOND_ROUND = REPO / "models" / "proposed_dagger_second_round"
APPROACH = REPO / "models" / "proposed_dagger_approach"
# the networks the second round did not retrain (the gaze, the periphery's, the gripper)
TAKEN_FROM_THE_APPROACH_RUN = ("fast", "gaze", "gaze_refine", "gripper", "speed_classifier")
RETRAINED = ("slow", "recovery", "recovery_classifier", "recovery_steps")


def test_the_second_round_takes_five_networks_from_the_approach_run_byte_for_byte() -> None:
    for name in TAKEN_FROM_THE_APPROACH_RUN:
        ours = (SECOND_ROUND / "checkpoints" / f"{name}.pt").read_bytes()
        assert ours == (APPROACH / "checkpoints" / f"{name}.pt").read_bytes(), name
    for name in RETRAINED:
        ours = (SECOND_ROUND / "checkpoints" / f"{name}.pt").read_bytes()
        assert ours != (APPROACH / "checkpoints" / f"{name}.pt").read_bytes(), name
    readme = " ".join((REPO / "models" / "README.md").read_text(encoding="utf-8").split())
    assert "The five other networks are `proposed_dagger_approach/`'s, byte for byte." in readme


def test_the_gaze_refine_run_is_the_second_round_with_its_refinement_retrained() -> None:
    from dualres.train.config import KNOWN_NETWORKS

    assert len(KNOWN_NETWORKS) == 9  # the eight of Algorithm 1 and the refinement
    for name in KNOWN_NETWORKS:
        ours = (GAZE_REFINE_RUN / "checkpoints" / f"{name}.pt").read_bytes()
        theirs = (SECOND_ROUND / "checkpoints" / f"{name}.pt").read_bytes()
        assert (ours == theirs) == (name != "gaze_refine"), name
    config = json.loads((GAZE_REFINE_RUN / "config.json").read_text())
    assert config["base"] == "models/proposed_dagger_second_round"
    assert config["networks"]["gaze_refine"]["networks"] == ["gaze_refine"]
    readme = " ".join((REPO / "models" / "README.md").read_text(encoding="utf-8").split())
    assert (
        "The eight other networks are `proposed_dagger_second_round/`'s, byte for byte." in readme
    )


@pytest.mark.slow
@pytest.mark.parametrize("run", [SECOND_ROUND, GAZE_REFINE_RUN], ids=lambda p: p.name)
def test_a_committed_dagger_run_reruns_a_held_out_trial_of_its_report(
    run: Path, tmp_path: Path
) -> None:
    """The shortest held-out trial of the committed report, rerun from the committed
    checkpoints at the report's settings, ends as the report says, on the same step."""
    import torch

    from dualres.policy import Policy
    from dualres.sim.env import NeedleThreadingEnv, SimConfig
    from dualres.train.evaluate import run_trial

    torch.set_num_threads(1)
    os.environ.setdefault("MUJOCO_GL", "egl")
    report = json.loads((run / "eval" / "report.json").read_text())
    assert report["gaze"] == "predicted" and report["frames"] == "jpeg"
    trial = min(report["per_trial"], key=lambda t: t["steps"])
    env = NeedleThreadingEnv(SimConfig(max_steps=report["max_steps"]))
    try:
        policy = Policy.from_run(run)
        result = run_trial(policy, trial["seed"], tmp_path / "trial.mcap", report["max_steps"], env)
    finally:
        env.close()
    assert (result.pick_success, result.thread_success) == (
        trial["pick_success"],
        trial["thread_success"],
    )
    assert result.steps == trial["steps"]
    assert result.steps_per_branch == trial["steps_per_branch"]
