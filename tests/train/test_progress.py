"""The plan dualres-train prints before training and the ETA on each epoch line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from train_fixtures import tiny_config

from dualres.data.cli.timing import duration, time_left
from dualres.data.shards import columns as S
from dualres.train import progress as pg
from dualres.train import trainer
from dualres.train.config import network_specs
from dualres.train.data import InMemorySource


def _labels(n: int, fast_every: int = 4) -> dict[str, np.ndarray]:
    return {
        S.IS_FAST: np.arange(n) % fast_every == 0,
        S.IS_FAILURE: np.zeros(n, bool),
        S.IS_RECOVERY: np.zeros(n, bool),
    }


def test_plan_counts_rows_caps_and_validation() -> None:
    config = tiny_config(epochs=3, batch_size=8, max_train_batches=2, max_val_batches=1)
    plans = {
        p.name: p
        for p in pg.plan_run(
            network_specs(config), {"train": _labels(40), "val": _labels(12)}, config
        )
    }
    assert plans["gaze"].rows == 40 and plans["gaze"].per_epoch == 16  # 2 batches of 8
    assert plans["fast"].rows == 10 and plans["gaze"].val_per_epoch == 8
    assert plans["recovery"].rows == 0 and plans["recovery"].per_epoch == 0  # left untrained
    assert plans["gaze"].trunk == "spatial_softmax" and plans["slow"].trunk == "conv_blocks"
    lines = pg.plan_lines(list(plans.values()), config, "quick")
    assert "8 networks x 3 epochs, each epoch at most 2 batches of 8 (--max-batches)" in lines[0]
    assert "gaze 16 of 40" in lines[1] and "recovery 0 (left untrained: under 2 rows)" in lines[1]


def test_estimate_uses_the_rates_and_the_load() -> None:
    plan = pg.NetworkPlan("gaze", 300, 300, 2, val_per_epoch=0, trunk="spatial_softmax")
    quiet = 2 * (300 / pg.SAMPLES_PER_S["spatial_softmax"] + pg.EPOCH_SETUP_S)
    assert pg.estimate_s([plan]) == pytest.approx(quiet)
    assert pg.estimate_s([plan], load=3.0) == pytest.approx(3 * quiet)
    assert pg.estimate_s([plan], load=0.2) == pytest.approx(quiet)


def test_every_trunk_has_a_measured_rate() -> None:
    """A trunk without a rate would be planned at the slowest image rate: the privileged-state
    MLPs, which train in minutes, were planned at 26.5 h."""
    from dualres.train.config import ABLATIONS, TrainConfig

    trunks = {
        spec.trunk
        for ablation in ABLATIONS
        for spec in network_specs(TrainConfig(ablation=ablation)).values()
    }
    assert "state_mlp" in trunks and trunks <= set(pg.SAMPLES_PER_S)
    mlp = pg.NetworkPlan("slow", 10_000, 10_000, 25, trunk="state_mlp")
    assert mlp.seconds() < 60


def test_a_network_of_more_macs_is_planned_that_many_times_slower() -> None:
    """Table I (b) at 1280x720: its fovea-trunk networks have 56 times the committed ones' MACs,
    its fast policy 100 times; a network of fewer MACs keeps the measured rate."""
    reference = pg.REFERENCE_GMACS["conv_blocks"]
    plain = pg.NetworkPlan("slow", 640, 640, 1, trunk="conv_blocks")
    large = pg.NetworkPlan("slow", 640, 640, 1, trunk="conv_blocks", gmacs=56 * reference)
    small = pg.NetworkPlan("slow", 640, 640, 1, trunk="conv_blocks", gmacs=reference / 10)
    samples_s = plain.seconds() - pg.EPOCH_SETUP_S
    assert large.seconds() - pg.EPOCH_SETUP_S == pytest.approx(56 * samples_s)
    assert small.seconds() == pytest.approx(plain.seconds())
    config = tiny_config(epochs=1)
    specs = network_specs(config)
    labels = {"train": _labels(40), "val": _labels(12)}
    plans = pg.plan_run(specs, labels, config, {"gaze": 1.0})
    assert [p.gmacs for p in plans if p.gmacs is not None] == [1.0]
    line = pg.plan_lines([plain, large], config, "proposed")[0]
    assert ", x56 for the networks' MACs" in line


def test_progress_after_each_epoch() -> None:
    plans = [pg.NetworkPlan("a", 100, 100, 2), pg.NetworkPlan("b", 100, 100, 2)]
    progress = pg.Progress(plans)
    assert progress.epoch_done("a", {"samples": 100, "seconds": 10.0}) == (
        "; 25 % of the plan, about 30 s left"
    )
    # "a" stopped early: the first epoch of "b" finishes it
    assert progress.epoch_done("b", {"samples": 100, "seconds": 10.0}) == (
        "; 75 % of the plan, about 10 s left"
    )
    assert progress.epoch_done("unknown", {"samples": 1, "seconds": 1.0}) == ""


@pytest.mark.parametrize(
    ("seconds", "text"), [(0.2, "1 s"), (45, "45 s"), (600, "10 min"), (9000, "2.5 h")]
)
def test_duration(seconds: float, text: str) -> None:
    assert duration(seconds) == text


def test_time_left_at_the_mean_so_far() -> None:
    assert time_left(60.0, 2, 10) == "about 4 min left"  # 30 s each, 8 to go
    assert time_left(5.0, 4, 4) == "done" and time_left(0.0, 0, 4) == "?"


def test_the_plan_counts_the_samples_an_epoch_trains(
    source: InMemorySource, tmp_path: Path
) -> None:
    """The loader drops a last partial batch: 48 rows in batches of 10 train 40 per epoch, and
    the plan says 40, as every epoch line does."""
    config = tiny_config(epochs=1, batch_size=10, max_train_batches=None, networks=("gaze",))
    labels = {s: {k: v.numpy() for k, v in source.splits[s].items()} for s in ("train", "val")}
    plan = pg.plan_run(network_specs(config), labels, config)[0]
    lines: list[str] = []
    metrics = trainer.train(source, config, tmp_path, device="cpu", log=lines.append)
    epoch = metrics["networks"]["gaze"]["history"][0]
    assert plan.rows == 48 and plan.per_epoch == epoch["samples"] == 40
    assert any("40 samples)" in line for line in lines)
