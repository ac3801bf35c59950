"""The presets: ``proposed`` is the committed run's recipe, trained in one call exactly as its
three calls trained it; ``paper`` has no departure on; every config field is accounted for."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dualres.annotate import cli_annotate
from dualres.export import cli_export
from dualres.train import cli_train
from dualres.train.choices import LRSchedule, NetworkTraining
from dualres.train.config import NETWORK_TUPLES, TrainConfig
from dualres.train.presets import (
    DEFAULT_PRESET,
    DEPARTURES,
    PRESETS,
    departures_on,
    preset_config,
    with_fields,
)

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "models" / "proposed"
# fields that say how a run is executed or measured, not what it learns
NOT_A_METHOD = (
    "ablation",  # a Table I variant: dualres-train --ablation
    "batch_size",
    "weight_decay",
    "fc_units",
    "action_fc_layers",
    "other_fc_layers",
    "periphery_channels",
    "fovea_channels",
    "mdn_components",  # not given in the paper
    "action_l1_weight",
    "action_l2_weight",
    "recovery_steps_scale",
    "recovery_policy_steps",
    "max_val_batches",
    "metrics_max_samples",
    "num_workers",
    "seed",
    "action_normalisation",  # not given in the paper
    "fovea_jitter_px",  # read only when fovea_jitter is on
    "fovea_jitter_scale",
    "grasp_window_m",  # read only with gripper_labels=grasp_window
    "gaze_refine_jitter_px",  # read only with gaze_refinement_steps > 0
    "aux_state_networks",  # read only with aux_state_weight > 0
    "threads",
    "networks",
    "extra",
)
# the recipe's three calls (the gaze network first: its errors set the crop jitter), at a tiny
# budget: the long networks 3 epochs with a cosine schedule, the others 2 with early stopping
TINY = [
    *("--set", "fc_units=16", "--set", "mdn_components=2", "--set", "periphery_channels=4,4"),
    *("--set", "fovea_channels=4,4", "--set", "max_val_batches=2"),
    *("--set", "metrics_max_samples=32", "--batch-size", "8", "--max-batches", "2", "-q"),
]
LONG = ["--epochs", "3", "--set", "lr_schedule=cosine", "--set", "early_stopping_patience=0"]
SHORT = ["--epochs", "2", "--set", "lr_schedule=constant", "--set", "early_stopping_patience=2"]
SHORT_NETWORKS = "fast,recovery,recovery_steps,gripper,recovery_classifier,speed_classifier"


@pytest.fixture(scope="module")
def sample_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("presets")
    logs = sorted(str(p) for p in (REPO / "sample_logs").glob("*.mcap"))
    assert cli_annotate.main([*logs, "-o", str(root / "annotations"), "-q"]) == 0
    argv = [*logs, "--annotations", str(root / "annotations"), "-o", str(root / "shards")]
    assert cli_export.main([*argv, "--val-fraction", "0.2", "--seed", "0", "-q"]) == 0
    return root / "shards"


def _tensors(run: Path) -> dict[str, dict[str, torch.Tensor]]:
    return {
        p.stem: torch.load(p, weights_only=True)["model"]
        for p in sorted((run / "checkpoints").glob("*.pt"))
    }


def test_one_call_of_the_proposed_preset_trains_what_its_three_calls_trained(
    sample_shards: Path, tmp_path: Path
) -> None:
    three, one = tmp_path / "three", tmp_path / "one"
    for i, (networks, regime) in enumerate(
        (("gaze", LONG), (SHORT_NETWORKS, SHORT), ("slow,gaze_refine", LONG))
    ):
        mode = "--force" if i == 0 else "--resume"
        argv = [str(sample_shards), "-o", str(three), mode, "--networks", networks, *TINY]
        assert cli_train.main([*argv, *regime]) == 0
    long_networks = [f"--set={n}.epochs=3" for n in ("gaze", "slow", "gaze_refine")]
    argv = [str(sample_shards), "-o", str(one), *TINY, "--epochs", "2", *long_networks]
    assert cli_train.main(argv) == 0
    a, b = _tensors(three), _tensors(one)
    assert len(a) == 9 and a.keys() == b.keys()
    for name in a:
        assert a[name].keys() == b[name].keys()
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), f"{name}: {key}"
    # config.json: every network's settings as trained, the earlier calls' networks included
    for run in (three, one):
        networks = json.loads((run / "config.json").read_text())["networks"]
        assert {n: networks[n]["epochs"] for n in ("gaze", "fast", "slow", "gaze_refine")} == {
            "gaze": 3,
            "fast": 2,
            "slow": 3,
            "gaze_refine": 3,
        }
        assert networks["slow"]["lr_schedule"] == "cosine"
        assert networks["gripper"]["early_stopping_patience"] == 2


def test_the_proposed_preset_is_the_committed_run_s_recipe() -> None:
    """Each committed network's checkpoint config agrees with the preset's config for that
    network in every field it records (a field a checkpoint predates is not checked)."""
    preset = PRESETS["proposed"].config
    ignored = {"networks", "threads", "num_workers", "extra", "network_training"}
    for path in sorted((COMMITTED / "checkpoints").glob("*.pt")):
        trained = torch.load(path, weights_only=True)["config"]
        mine = preset.for_network(path.stem).to_dict()
        for field, value in trained.items():
            if field in ignored:
                continue
            if field in NETWORK_TUPLES:  # what this network sees
                assert (path.stem in value) == (path.stem in mine[field]), (path.stem, field)
            else:
                expected = list(value) if isinstance(value, tuple) else value
                got = list(mine[field]) if isinstance(mine[field], tuple) else mine[field]
                assert got == expected, (path.stem, field)
    assert preset.threads == 1  # as the committed networks were trained


def test_proposed_is_the_default_and_the_command_line_names_it() -> None:
    assert DEFAULT_PRESET == "proposed"
    args = cli_train.build_parser().parse_args(["SHARDS", "-o", "RUN"])
    assert cli_train.resolve_config(args) == PRESETS["proposed"].config
    assert "Default: proposed" in cli_train.build_parser().format_help().replace("\n", " ")


def test_the_paper_preset_has_no_departure_on() -> None:
    paper = PRESETS["paper"].config
    assert departures_on(paper) == []
    assert paper == TrainConfig()  # the config's defaults are the paper's
    assert paper.epochs == 30 and paper.learning_rate == 1e-4 and paper.batch_size == 64
    on = {d.field for d in departures_on(PRESETS["proposed"].config)}
    assert {"fovea_jitter", "gaze_refinement_steps", "gripper_labels", "lr_schedule"} <= on


def test_every_config_field_is_a_departure_or_not_a_method_choice() -> None:
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    listed = {d.field for d in DEPARTURES}
    assert not listed & set(NOT_A_METHOD)
    assert fields == listed | set(NOT_A_METHOD)
    assert all(d.why and len(d.why) < 80 for d in DEPARTURES)


def test_a_run_wide_field_given_on_the_command_line_applies_to_every_network() -> None:
    config = preset_config("proposed", epochs=2)
    assert {config.for_network(n).epochs for n in ("gaze", "slow", "fast")} == {2}
    assert config.for_network("slow").lr_schedule == LRSchedule.COSINE  # its own schedule stays
    config = with_fields(config, lr_schedule=LRSchedule.CONSTANT, early_stopping_patience=2)
    assert config.network_training == {}
    own = dataclasses.replace(config, network_training={"slow": NetworkTraining(epochs=5)})
    assert own.for_network("slow").epochs == 5 and own.for_network("fast").epochs == 2


def test_base_retrains_the_named_networks_and_takes_the_rest_as_they_are(
    sample_shards: Path, tmp_path: Path
) -> None:
    """``--base RUN --networks N``: N trains on these shards, every other network is RUN's,
    byte for byte; config.json names the base and both runs' training seeds."""
    from dualres.policy import Policy

    base, dagger = tmp_path / "base", tmp_path / "dagger"
    quick = [*TINY, "--epochs", "1"]
    assert cli_train.main([str(sample_shards), "-o", str(base), *quick]) == 0
    argv = [str(sample_shards), "-o", str(dagger), *quick, "--set", "seed=1"]
    assert cli_train.main([*argv, "--base", str(base), "--networks", "recovery_classifier"]) == 0
    for path in sorted((base / "checkpoints").glob("*.pt")):
        mine = (dagger / "checkpoints" / path.name).read_bytes()
        assert (mine == path.read_bytes()) == (path.stem != "recovery_classifier"), path.stem
    saved = json.loads((dagger / "config.json").read_text())
    assert saved["base"] == str(base)
    assert (
        saved["training_seeds"] == json.loads((base / "config.json").read_text())["training_seeds"]
    )
    assert set(saved["networks"]) == {p.stem for p in (base / "checkpoints").glob("*.pt")}
    Policy.from_run(dagger)  # the nine networks load as one policy


def test_base_under_another_ablation_takes_only_the_networks_it_would_build(
    sample_shards: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A Table I row on the committed run: ``--ablation fast_from_fovea --base RUN --networks
    fast`` takes RUN's other networks with their weights as they are, recorded under the row's
    ablation so that the run loads as one policy; a network the ablation changes (the fast
    policy reads the fovea there) is refused unless it is retrained."""
    import torch

    from dualres.policy import Policy
    from dualres.train.checkpoint import load_checkpoint

    base, row = tmp_path / "base", tmp_path / "row"
    quick = [*TINY, "--epochs", "1"]
    assert cli_train.main([str(sample_shards), "-o", str(base), *quick]) == 0
    argv = [str(sample_shards), *quick, "--ablation", "fast_from_fovea", "--base", str(base)]
    assert cli_train.main([*argv, "-o", str(tmp_path / "x"), "--networks", "slow"]) == 2
    err = capsys.readouterr().err
    assert "fast" in err and "--networks" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()  # every copy is checked before any is written
    assert cli_train.main([*argv, "-o", str(row), "--networks", "fast"]) == 0
    for path in sorted((base / "checkpoints").glob("*.pt")):
        if path.stem == "fast":
            continue
        theirs, mine = load_checkpoint(path), load_checkpoint(row / "checkpoints" / path.name)
        assert mine["config"]["ablation"] == "fast_from_fovea", path.stem
        assert {**mine["config"], "ablation": "proposed"} == theirs["config"], path.stem
        assert mine["model_args"] == theirs["model_args"], path.stem
        for k, v in theirs["model"].items():
            assert torch.equal(mine["model"][k], v), (path.stem, k)
    Policy.from_run(row)


def test_base_needs_the_networks_to_retrain(sample_shards: Path, tmp_path: Path) -> None:
    base = tmp_path / "base"
    assert cli_train.main([str(sample_shards), "-o", str(base), *TINY, "--epochs", "1"]) == 0
    argv = [str(sample_shards), "-o", str(tmp_path / "x"), "--base", str(base), *TINY]
    assert cli_train.main(argv) == 2
    assert not (tmp_path / "x").exists()


def test_fine_tune_starts_the_retrained_network_from_the_base_runs_weights(
    sample_shards: Path, tmp_path: Path
) -> None:
    """``--base RUN --networks slow --fine-tune``: the slow policy starts from RUN's weights and
    keeps RUN's model arguments and action normalisation; at a learning rate of 1e-12 its
    weights stay RUN's (within 1e-6; the batch-norm statistics move); config.json names it."""
    import torch

    from dualres.train.checkpoint import load_checkpoint

    base, tuned = tmp_path / "base", tmp_path / "tuned"
    quick = [*TINY, "--epochs", "1"]
    assert cli_train.main([str(sample_shards), "-o", str(base), *quick]) == 0
    argv = [str(sample_shards), "-o", str(tuned), *quick, "--set", "learning_rate=1e-12"]
    argv += ["--base", str(base), "--networks", "slow", "--fine-tune"]
    assert cli_train.main(argv) == 0
    before = load_checkpoint(base / "checkpoints" / "slow.pt")
    after = load_checkpoint(tuned / "checkpoints" / "slow.pt")
    assert after["model_args"] == before["model_args"]
    assert after["action_mean"] == before["action_mean"]
    assert after["action_std"] == before["action_std"]
    weights = [k for k in before["model"] if k.rsplit(".", 1)[-1] not in BATCH_NORM_STATISTICS]
    for k in weights:
        assert torch.allclose(before["model"][k], after["model"][k], rtol=0, atol=1e-6), k
    # without --fine-tune the same call starts afresh: far from RUN's trained weights
    fresh_argv = [a if a != str(tuned) else str(tmp_path / "fresh") for a in argv[:-1]]
    assert cli_train.main(fresh_argv) == 0
    fresh = load_checkpoint(tmp_path / "fresh" / "checkpoints" / "slow.pt")["model"]
    assert any(not torch.allclose(fresh[k], before["model"][k], atol=1e-3) for k in weights)
    assert json.loads((tuned / "config.json").read_text())["fine_tuned"] == ["slow"]


BATCH_NORM_STATISTICS = {"running_mean", "running_var", "num_batches_tracked"}


def test_fine_tune_needs_a_base(sample_shards: Path, tmp_path: Path) -> None:
    argv = [str(sample_shards), "-o", str(tmp_path / "x"), *TINY, "--fine-tune"]
    assert cli_train.main([*argv, "--networks", "slow"]) == 2
    assert not (tmp_path / "x").exists()
