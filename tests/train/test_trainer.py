"""The training loop on tiny in-memory samples: loss goes down, best epoch, checkpoints, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from train_fixtures import synthetic_source, tiny_config

from dualres.data.errors import ContractError, UsageError
from dualres.data.shards import columns as S
from dualres.train import trainer
from dualres.train.checkpoint import load_network
from dualres.train.config import TrainConfig, network_specs
from dualres.train.data import DictDataset, InMemorySource, sample_mask
from dualres.train.networks import build_network, image_shapes_for, model_args
from dualres.train.tables import training_table


def test_one_optimisation_step_lowers_the_loss_on_a_fixed_batch() -> None:
    config = tiny_config()
    src = synthetic_source(16, 4)
    batch = {k: v[:8] for k, v in src.splits["train"].items()}
    ctx = trainer.Context(
        config, torch.device("cpu"), 0, 1, torch.zeros(6), torch.full((6,), 0.005), print
    )
    shapes = image_shapes_for((24, 28), (18, 32))
    for name, spec in network_specs(config).items():
        torch.manual_seed(0)
        net = build_network(model_args(spec, 6, shapes, config))
        opt = torch.optim.RAdam(net.parameters(), lr=1e-2)
        net.train()  # batch statistics of the same batch: the loss is deterministic
        before = trainer.batch_loss(net, spec, batch, ctx)
        opt.zero_grad()
        before.backward()
        opt.step()
        with torch.no_grad():
            after = trainer.batch_loss(net, spec, batch, ctx)
        assert float(after) < before.item(), name


def test_best_epoch_is_the_lowest_finite_validation_loss() -> None:
    assert trainer.best_epoch([3.0, 1.0, 2.0, 1.0]) == 1
    assert trainer.best_epoch([math.nan, 2.0, math.inf]) == 1
    assert trainer.best_epoch([math.nan]) == -1


def test_sample_selection_per_network() -> None:
    labels = {
        S.IS_FAST: np.array([1, 0, 0, 1, 0, 0], bool),
        S.IS_FAILURE: np.array([0, 0, 1, 0, 0, 0], bool),
        S.IS_RECOVERY: np.array([0, 0, 0, 1, 1, 0], bool),
    }
    assert sample_mask("fast", labels).tolist() == [1, 0, 0, 1, 0, 0]
    assert sample_mask("slow_standard", labels).tolist() == [0, 1, 0, 0, 0, 1]
    assert sample_mask("recovery_slow", labels).tolist() == [0, 0, 0, 0, 1, 0]
    assert sample_mask("not_failure", labels).tolist() == [1, 1, 0, 1, 1, 1]
    assert sample_mask("failure", labels).tolist() == [0, 0, 1, 0, 0, 0]
    assert sample_mask("all", labels).all()


def test_train_keeps_the_best_epoch_and_writes_safe_checkpoints(tmp_path: Path) -> None:
    config = tiny_config(epochs=2)
    metrics = trainer.train(synthetic_source(), config, tmp_path, device="cpu", log=lambda s: None)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert set(saved["networks"]) == set(network_specs(config))
    for name, m in metrics["networks"].items():
        history = m["history"]
        losses = [h["selection_loss"] for h in history]
        assert m["best_epoch"] == trainer.best_epoch(losses) + 1, name
        path = tmp_path / "checkpoints" / f"{name}.pt"
        ckpt = torch.load(path, weights_only=True)
        assert ckpt["epoch"] == m["best_epoch"] and ckpt["network"] == name
        net, _ = load_network(path, config.to_dict())
        assert not net.training
    gaze_val = saved["networks"]["gaze"]["val"]
    assert set(gaze_val) == {
        f"gaze_median_error_pct_{e}_{a}"
        for e in ("left", "right")
        for a in ("horizontal", "vertical")
    }
    assert 0 <= saved["networks"]["speed_classifier"]["val"]["accuracy_pct"] <= 100
    assert saved["macs"]["ratio"] > 1


def test_the_kept_state_is_the_best_epochs_state(tmp_path: Path) -> None:
    config = tiny_config(epochs=3, networks=("speed_classifier",))
    src = synthetic_source()
    trainer.train(src, config, tmp_path, device="cpu", log=lambda s: None)
    path = tmp_path / "checkpoints" / "speed_classifier.pt"
    net, ckpt = load_network(path)
    ctx = trainer.Context(config, torch.device("cpu"), 0, 1, torch.zeros(6), torch.ones(6), print)
    spec = network_specs(config)["speed_classifier"]
    val = src.splits["val"]
    idx = np.flatnonzero(
        sample_mask(
            spec.samples, {k: val[k].numpy() for k in (S.IS_FAST, S.IS_FAILURE, S.IS_RECOVERY)}
        )
    )
    loader = trainer.make_loader(DictDataset(val), idx, ctx, shuffle=False)
    loss = trainer.mean_loss(net, spec, loader, ctx, config.max_val_batches)
    best = ckpt["metrics"]["history"][ckpt["epoch"] - 1]["val_loss"]
    assert loss == pytest.approx(best, rel=1e-5)


def test_resume_skips_finished_networks_and_refuses_another_config(tmp_path: Path) -> None:
    config = tiny_config(epochs=1, networks=("gripper",))
    trainer.train(synthetic_source(), config, tmp_path, device="cpu", log=lambda s: None)
    lines: list[str] = []
    trainer.train(synthetic_source(), config, tmp_path, device="cpu", resume=True, log=lines.append)
    assert any("[gripper] resumed" in line for line in lines)
    other = tiny_config(epochs=1, networks=("gripper",), fc_units=12)
    with pytest.raises(
        ContractError,
        match=r"gripper\.pt: checkpoint from another configuration"
        r" \(fc_units: 16 vs 12\)",
    ):
        trainer.train(
            synthetic_source(), other, tmp_path, device="cpu", resume=True, log=lambda s: None
        )


def test_metrics_json_keeps_the_networks_an_earlier_call_trained(tmp_path: Path) -> None:
    """--networks trains some of a run's networks; metrics.json still has every network the run
    holds (each from its checkpoint), in the ablation's order."""
    src = synthetic_source()
    config = tiny_config(epochs=1, networks=("slow", "gripper"))
    trainer.train(src, config, tmp_path, device="cpu", log=lambda s: None)
    first = json.loads((tmp_path / "metrics.json").read_text())["networks"]
    (tmp_path / "checkpoints" / "gripper.pt").unlink()
    trainer.train(
        src,
        tiny_config(epochs=1, networks=("gripper",), fc_units=12),
        tmp_path,
        device="cpu",
        resume=True,
        log=lambda s: None,
    )  # the gripper again, with another head
    second = json.loads((tmp_path / "metrics.json").read_text())["networks"]
    assert list(second) == ["slow", "gripper"]
    assert second["slow"] == first["slow"]


def test_shards_of_another_variant_are_refused(tmp_path: Path) -> None:
    src = synthetic_source(variant="periphery")
    with pytest.raises(
        ContractError,
        match="'periphery' variant but ablation 'proposed' "
        "needs 'dual'; export them with dualres-export --variant dual",
    ):
        trainer.train(src, tiny_config(), tmp_path, device="cpu", log=lambda s: None)


def test_threshold_ablation_needs_shards_labelled_with_its_rule(tmp_path: Path) -> None:
    src = synthetic_source(labels={"threshold_rule": "intersection"})
    with pytest.raises(
        ContractError,
        match="threshold rule 'intersection' but ablation 'threshold_mu2' needs 'mu2'",
    ):
        trainer.train(src, tiny_config(ablation="threshold_mu2"), tmp_path, device="cpu")


def test_manifest_rows_must_match_the_shards(tmp_path: Path) -> None:
    src = synthetic_source(48, 16, rows={"train": 50, "val": 16})
    with pytest.raises(ContractError, match="manifest says 50 train rows but the shards hold 48"):
        trainer.train(src, tiny_config(), tmp_path, device="cpu", log=lambda s: None)


def test_an_empty_training_split_is_refused(tmp_path: Path) -> None:
    empty = {k: v[:0] for k, v in synthetic_source().splits["train"].items()}
    src = InMemorySource({"train": empty, "val": empty}, {"variant": "dual"})
    with pytest.raises(ContractError, match="the training split has no rows"):
        trainer.train(src, tiny_config(), tmp_path, device="cpu", log=lambda s: None)


def test_config_checks_quote_the_bad_value() -> None:
    with pytest.raises(UsageError, match="unknown ablation 'no_such'; choose one of: proposed"):
        TrainConfig(ablation="no_such")
    with pytest.raises(UsageError, match="batch_size must be >= 2 \\(batch norm\\), got 1"):
        TrainConfig(batch_size=1)
    with pytest.raises(UsageError, match="unknown config field\\(s\\) \\['bogus'\\]"):
        TrainConfig.from_dict({"bogus": 1})


def test_binary_classifiers_start_at_their_training_label_rate() -> None:
    config = tiny_config()
    shapes = image_shapes_for((24, 28), (18, 32))
    specs = network_specs(config)
    labels = {S.GRIPPER: np.array([1, 1, 1, 0], np.float32)}
    idx = np.arange(4)
    gripper = build_network(model_args(specs["gripper"], 6, shapes, config))
    trainer.init_output_bias(gripper, specs["gripper"], labels, idx)
    assert float(gripper.head[-1].bias) == pytest.approx(math.log(0.75 / 0.25))
    # the rows a network trains on decide the rate, and a rate of 0 is clipped, not -inf
    trainer.init_output_bias(gripper, specs["gripper"], labels, np.array([3]))
    assert float(gripper.head[-1].bias) == pytest.approx(math.log(0.01 / 0.99))
    # networks that are not binary classifiers keep their initialisation
    slow = build_network(model_args(specs["slow"], 6, shapes, config))
    before = slow.head[-1].bias.detach().clone()
    trainer.init_output_bias(slow, specs["slow"], labels, idx)
    assert torch.equal(slow.head[-1].bias, before)


def test_fast_failure_rows_train_no_policy() -> None:
    # row 0 is fast and a failure: the classifier sees it, no policy does
    labels = {
        S.IS_FAST: np.array([1, 1, 0], bool),
        S.IS_FAILURE: np.array([1, 0, 0], bool),
        S.IS_RECOVERY: np.array([0, 0, 0], bool),
    }
    assert sample_mask("fast", labels).tolist() == [0, 1, 0]
    assert sample_mask("not_failure", labels).tolist() == [0, 1, 1]
    assert sample_mask("all", labels).tolist() == [1, 1, 1]


def test_each_network_has_its_own_seed(tmp_path: Path) -> None:
    """A network's initial weights do not depend on which other networks the run trains."""
    src = synthetic_source()
    full, part = tmp_path / "full", tmp_path / "part"
    trainer.train(src, tiny_config(epochs=1), full, device="cpu", log=lambda s: None)
    trainer.train(
        src, tiny_config(epochs=1, networks=("slow",)), part, device="cpu", log=lambda s: None
    )
    a, _ = load_network(full / "checkpoints" / "slow.pt")
    b, _ = load_network(part / "checkpoints" / "slow.pt")
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k
    assert trainer.network_seed(0, "slow") != trainer.network_seed(0, "fast")
    assert trainer.network_seed(0, "slow") != trainer.network_seed(1, "slow")


def test_action_networks_normalise_with_their_own_rows(tmp_path: Path) -> None:
    src = synthetic_source()
    trainer.train(src, tiny_config(epochs=1), tmp_path, device="cpu", log=lambda s: None)
    labels = {k: v.numpy() for k, v in src.splits["train"].items()}
    for name, rows in (("fast", "fast"), ("slow", "slow_standard")):
        ckpt = torch.load(tmp_path / "checkpoints" / f"{name}.pt", weights_only=True)
        actions = labels[S.ACTION][sample_mask(rows, labels)]
        assert np.allclose(ckpt["action_mean"], actions.mean(axis=0), atol=1e-6), name
        assert np.allclose(ckpt["action_std"], actions.std(axis=0), atol=1e-6), name
    fast = torch.load(tmp_path / "checkpoints" / "fast.pt", weights_only=True)
    slow = torch.load(tmp_path / "checkpoints" / "slow.pt", weights_only=True)
    assert fast["action_mean"][0] > slow["action_mean"][0] + 0.005  # fixture: fast dx + 1 cm


def test_early_stopping_stops_after_patience_epochs(tmp_path: Path) -> None:
    src = synthetic_source()
    config = tiny_config(epochs=30, early_stopping_patience=1, networks=("gaze",))
    metrics = trainer.train(src, config, tmp_path, device="cpu", log=lambda s: None)
    history = metrics["networks"]["gaze"]["history"]
    assert len(history) < 30
    losses = [h["selection_loss"] for h in history]
    assert trainer.best_epoch(losses) == len(history) - 2  # stopped one epoch after the best


def test_a_network_without_validation_rows_is_named(tmp_path: Path) -> None:
    src = synthetic_source()
    src.splits["val"][S.IS_FAILURE] = torch.zeros_like(src.splits["val"][S.IS_FAILURE])
    lines: list[str] = []
    config = tiny_config(epochs=1, networks=("recovery_steps", "gripper"))
    trainer.train(src, config, tmp_path, device="cpu", log=lines.append)
    warned = [line for line in lines if "no validation rows" in line]
    assert len(warned) == 1 and warned[0].startswith("[recovery_steps] warning")


def test_reuse_takes_identical_networks_from_another_run(tmp_path: Path) -> None:
    src = synthetic_source()
    first, second = tmp_path / "proposed", tmp_path / "no_step"
    trainer.train(src, tiny_config(epochs=1), first, device="cpu", log=lambda s: None)
    (first / "config.json").write_text(json.dumps({"shards": str(Path(src.origin).resolve())}))
    lines: list[str] = []
    config = tiny_config(epochs=1, ablation="no_action_separation")
    trainer.train(
        src, config, second, device="cpu", other=trainer.OtherRuns(reuse=first), log=lines.append
    )
    reused = {line.split("]")[0][1:] for line in lines if "reused from" in line}
    # the slow network changes input and rows without action separation: it is retrained
    assert reused == {"gaze", "recovery", "gripper", "recovery_classifier", "recovery_steps"}
    ckpt = torch.load(second / "checkpoints" / "gripper.pt", weights_only=True)
    assert ckpt["config"]["ablation"] == "no_action_separation"
    original = torch.load(first / "checkpoints" / "gripper.pt", weights_only=True)
    for k, v in original["model"].items():
        assert torch.equal(v, ckpt["model"][k])


def test_resume_names_the_best_epoch_of_the_epochs_run(tmp_path: Path) -> None:
    config = tiny_config(epochs=2, networks=("gripper",))
    metrics = trainer.train(synthetic_source(), config, tmp_path, device="cpu", log=lambda s: None)
    best = metrics["networks"]["gripper"]["best_epoch"]
    lines: list[str] = []
    trainer.train(synthetic_source(), config, tmp_path, device="cpu", resume=True, log=lines.append)
    assert any(f"(best epoch {best} of 2)" in line for line in lines), lines


def test_an_interrupted_network_continues_from_its_last_epoch_to_the_same_weights(
    tmp_path: Path,
) -> None:
    """Epoch-level checkpoints: killed after epoch 1 of 3, --resume finishes the network and
    its weights equal an uninterrupted run's (optimizer, schedule and crop jitter restored)."""
    config = tiny_config(epochs=3, networks=("slow", "gripper"), lr_schedule="cosine")
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    trainer.train(synthetic_source(), config, whole, device="cpu", log=lambda s: None)

    def killed_in_epoch_2(line: str) -> None:
        if line.startswith("[slow] epoch 2/3"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        trainer.train(synthetic_source(), config, cut, device="cpu", log=killed_in_epoch_2)
    progress = cut / "checkpoints" / "slow.progress.pt"
    assert progress.is_file() and not (cut / "checkpoints" / "slow.pt").exists()
    lines: list[str] = []
    trainer.train(synthetic_source(), config, cut, device="cpu", resume=True, log=lines.append)
    assert any(line.startswith("[slow] continuing after epoch 1") for line in lines)
    assert not progress.exists()
    for name in ("slow", "gripper"):
        a = torch.load(whole / "checkpoints" / f"{name}.pt", weights_only=True)
        b = torch.load(cut / "checkpoints" / f"{name}.pt", weights_only=True)
        assert a["epoch"] == b["epoch"]
        for key, tensor in a["model"].items():
            assert torch.equal(tensor, b["model"][key]), f"{name}: {key} differs"


def test_the_gripper_metrics_report_the_close_onsets_and_phases(tmp_path: Path) -> None:
    config = tiny_config(
        networks=("slow", "gripper"), gripper_labels="grasp_window", gripper_threshold=None
    )
    metrics = trainer.train(synthetic_source(), config, tmp_path, device="cpu", log=lambda s: None)
    gripper = metrics["networks"]["gripper"]
    assert gripper["onsets"]["onsets"] > 0
    assert 0 < gripper["decision_threshold"] < 1
    ckpt = torch.load(tmp_path / "checkpoints" / "gripper.pt", weights_only=True)
    assert ckpt["decision_threshold"] == gripper["decision_threshold"]
    phases = metrics["networks"]["slow"]["per_phase_l1"]
    assert phases["all"]["rows"] == metrics["networks"]["slow"]["samples_val"]


def test_the_recovery_classifier_reports_the_failure_windows_and_its_threshold(
    tmp_path: Path,
) -> None:
    """recovery_threshold=None: chosen on the validation failure windows and checkpointed (the
    evaluator reads it from there), and the training table says what it detects."""
    config = tiny_config(networks=("recovery_classifier",), recovery_threshold=None)
    metrics = trainer.train(synthetic_source(), config, tmp_path, device="cpu", log=lambda s: None)
    theta = metrics["networks"]["recovery_classifier"]
    assert theta["failure_windows"]["windows"] > 0
    assert theta["failure_windows_at_0.5"]["threshold"] == 0.5
    assert theta["failure_windows"]["threshold"] == theta["decision_threshold"]
    ckpt = torch.load(tmp_path / "checkpoints" / "recovery_classifier.pt", weights_only=True)
    assert ckpt["decision_threshold"] == theta["decision_threshold"]
    assert "failure windows" in training_table(metrics)
    with pytest.raises(UsageError, match="recovery_threshold must be in"):
        TrainConfig(recovery_threshold=0.0)
    with pytest.raises(UsageError, match="recovery_positive_weight must be > 0, got 0"):
        TrainConfig(recovery_positive_weight=0)


def test_set_overrides_are_typed_and_bad_ones_named() -> None:
    from dualres.train.choices import GripperLabels, LRSchedule, NetworkTraining
    from dualres.train.overrides import parse_overrides

    fields, own = parse_overrides(
        ["gripper_labels=grasp_window", "proprio_networks=slow,gripper", "gripper_threshold=none"]
    )
    assert fields == {
        "gripper_labels": GripperLabels.GRASP_WINDOW,
        "proprio_networks": ("slow", "gripper"),
        "gripper_threshold": None,
    }
    assert own == {}
    fields, own = parse_overrides(
        ["fovea_channels=8,16", "use_proprio=true", "slow.epochs=30", "slow.lr_schedule=cosine"]
    )
    assert fields == {"fovea_channels": (8, 16), "use_proprio": True}
    assert own == {"slow": NetworkTraining(epochs=30, lr_schedule=LRSchedule.COSINE)}
    with pytest.raises(UsageError, match="--set 'no_such=1': expected FIELD=VALUE"):
        parse_overrides(["no_such=1"])
    with pytest.raises(UsageError, match="--set epochs=many: not a valid int"):
        parse_overrides(["epochs=many"])
    with pytest.raises(UsageError, match="recovery_threshold=abc: not a valid finite number$"):
        parse_overrides(["recovery_threshold=abc"])
    with pytest.raises(UsageError, match="--set learning_rate=inf: not a valid finite number"):
        parse_overrides(["learning_rate=inf"])
    with pytest.raises(UsageError, match="lr_schedule=steps: not a valid choice: one of constant"):
        parse_overrides(["lr_schedule=steps"])
    with pytest.raises(UsageError, match="NETWORK.FIELD needs a network of gaze"):
        parse_overrides(["wrist.epochs=3"])
    with pytest.raises(UsageError, match="gripper_threshold must be in"):
        TrainConfig(gripper_threshold=1.5)
    with pytest.raises(UsageError, match="proprio_fourier_octaves must be in"):
        TrainConfig(proprio_fourier_octaves=-1)


def test_the_pose_statistics_are_the_training_rows_and_reload_with_the_network(
    source: InMemorySource, tmp_path: Path
) -> None:
    config = tiny_config(
        epochs=1,
        networks=("gripper", "slow"),
        proprio_networks=("gripper",),
        proprio_normalisation=True,
    )
    trainer.train(source, config, tmp_path / "run", device="cpu", log=lambda s: None)
    ckpt = torch.load(tmp_path / "run" / "checkpoints" / "gripper.pt", weights_only=True)
    poses = source.splits["train"][S.PROPRIO].numpy()
    np.testing.assert_allclose(
        ckpt["model_args"]["proprio_stats"][0], poses.mean(axis=0), atol=1e-6
    )
    net, _ = load_network(tmp_path / "run" / "checkpoints" / "gripper.pt")
    torch.testing.assert_close(net.get_buffer("proprio_std"), torch.tensor(poses.std(axis=0)))
    slow = torch.load(tmp_path / "run" / "checkpoints" / "slow.pt", weights_only=True)
    assert "proprio_stats" not in slow["model_args"]  # its head does not see the pose


def test_the_pose_fourier_features_travel_in_the_checkpoint(
    source: InMemorySource, tmp_path: Path
) -> None:
    config = tiny_config(
        epochs=1,
        networks=("gripper",),
        proprio_networks=("gripper",),
        proprio_fourier_octaves=4,
    )
    trainer.train(source, config, tmp_path / "run", device="cpu", log=lambda s: None)
    path = tmp_path / "run" / "checkpoints" / "gripper.pt"
    assert torch.load(path, weights_only=True)["model_args"]["proprio_fourier_octaves"] == 4
    net, _ = load_network(path)
    assert net.proprio_fourier_octaves == 4


def test_the_failure_rows_weight_reaches_the_recovery_classifiers_loss() -> None:
    from dualres.train._batches import _target_loss
    from dualres.train._setup import Context

    spec = network_specs(TrainConfig())["recovery_classifier"]
    batch = {S.IS_FAILURE: torch.tensor([1.0, 0.0, 0.0, 0.0])}
    out = torch.zeros(4, 1)

    def loss(weight: float) -> float:
        ctx = Context(
            TrainConfig(recovery_positive_weight=weight),
            torch.device("cpu"),
            0,
            1,
            torch.zeros(6),
            torch.ones(6),
            lambda s: None,
        )
        return float(_target_loss(out, spec, batch, ctx))

    assert loss(10.0) > loss(1.0)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"learning_rate": float("inf")}, "learning_rate must be a finite number, got inf"),
        ({"weight_decay": float("nan")}, "weight_decay must be a finite number, got nan"),
        ({"weight_decay": -1.0}, "weight_decay must be >= 0, got -1.0"),
        ({"seed": -1}, "seed must be >= 0, got -1"),
        ({"num_workers": -1}, "num_workers must be >= 0, got -1"),
        ({"max_train_batches": -1}, "max_train_batches must be >= 0 or none, got -1"),
        ({"threads": 0}, "threads must be >= 1 or none, got 0"),
        ({"periphery_channels": ()}, r"periphery_channels must be one or more widths >= 1"),
        ({"lr_schedule": "steps"}, "unknown lr_schedule 'steps'; choose one of: constant, cosine"),
        ({"gaze_decoding": "x"}, "unknown gaze_decoding 'x'; choose one of: per_eye, stereo"),
    ],
)
def test_every_number_and_choice_is_checked_before_training(
    values: dict[str, object], message: str
) -> None:
    with pytest.raises(UsageError, match=message):
        TrainConfig(**values)  # type: ignore[arg-type]


def test_a_bad_set_value_leaves_no_run_behind(tmp_path: Path) -> None:
    """The config is resolved before the run folder exists: the corrected rerun is not refused."""
    from dualres.train import cli_train

    run = tmp_path / "run"
    for bad in ("learning_rate=inf", "seed=-1", "num_workers=-1", "weight_decay=nan"):
        assert cli_train.main([str(tmp_path / "shards"), "-o", str(run), "--set", bad]) == 2
        assert not run.exists()


def test_only_a_classifier_s_checkpoint_holds_a_decision_threshold(tmp_path: Path) -> None:
    trainer.train(synthetic_source(), tiny_config(epochs=1), tmp_path, device="cpu", log=print)
    held = {
        p.stem: "decision_threshold" in torch.load(p, weights_only=True)
        for p in sorted((tmp_path / "checkpoints").glob("*.pt"))
    }
    classifiers = {"gripper", "recovery_classifier", "speed_classifier"}
    assert held == {name: name in classifiers for name in held} and len(held) == 8
