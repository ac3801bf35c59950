"""Output shapes of every network, at the paper's input sizes (batch 2)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dualres.data.contract import SIM_STATE_DIM
from dualres.data.shards import columns as S
from dualres.train.config import ABLATIONS, ALL_NETWORKS, TrainConfig, network_specs
from dualres.train.macs import macs_versus_full
from dualres.train.networks import (
    Architecture,
    DualResNet,
    SpatialSoftmax,
    build_network,
    fourier_features,
    image_shapes_for,
    model_args,
    proprio_stats,
)

SHAPES = image_shapes_for((120, 142), (72, 128))


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "annotate"))
from exportsynth import write_annotated_log  # noqa: E402


def _batch(channels: int = 6, n: int = 2) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        S.PERIPHERY: torch.randint(0, 255, (n, channels, 72, 128), generator=g, dtype=torch.uint8),
        S.FOVEA: torch.randint(0, 255, (n, channels, 120, 142), generator=g, dtype=torch.uint8),
        S.PROPRIO: torch.randn(n, 7, generator=g),
        S.SIM_STATE: torch.randn(n, SIM_STATE_DIM, generator=g) * 0.05,
    }


EXPECTED_OUT = {
    "gaze": 2 * 5 * 6,
    "fast": 6,
    "slow": 6,
    "recovery": 6,
    "gripper": 1,
    "recovery_classifier": 1,
    "recovery_steps": 1,
    "speed_classifier": 1,
}


@pytest.mark.parametrize("use_proprio", [False, True])
def test_each_network_output_shape(use_proprio: bool) -> None:
    config = TrainConfig(use_proprio=use_proprio)
    specs = network_specs(config)
    assert tuple(specs) == ALL_NETWORKS
    batch = _batch()
    for name, spec in specs.items():
        net = build_network(model_args(spec, 6, SHAPES, config)).eval()
        out = net(batch)
        assert out.shape == (2, EXPECTED_OUT[name]), name


def test_fc_layers_and_trunks_follow_the_paper() -> None:
    config = TrainConfig()
    for name, spec in network_specs(config).items():
        net = build_network(model_args(spec, 6, SHAPES, config))
        linears = [m for m in net.head if isinstance(m, torch.nn.Linear)]
        norms = [m for m in net.head if isinstance(m, torch.nn.BatchNorm1d)]
        action = name in ("fast", "slow", "recovery", "gripper")
        assert len(linears) == (3 if action else 2), name
        assert len(norms) == len(linears) - 1
        assert all(m.out_features == 200 for m in linears[:-1])
        peripheral = name in ("gaze", "fast")
        has_softmax = any(isinstance(m, SpatialSoftmax) for m in net.modules())
        has_pool = any(isinstance(m, torch.nn.MaxPool2d) for m in net.modules())
        assert has_softmax == peripheral and has_pool == (not peripheral), name


def test_spatial_softmax_finds_the_peak() -> None:
    x = torch.full((1, 1, 9, 17), -50.0)
    x[0, 0, 0, 16] = 50.0  # top-right corner
    assert torch.allclose(SpatialSoftmax()(x), torch.tensor([[1.0, -1.0]]), atol=1e-4)


@pytest.mark.parametrize("ablation", [a for a in ABLATIONS if a not in ("no_gaze_1280x720",)])
def test_every_ablation_builds_and_runs(ablation: str) -> None:
    config = TrainConfig(
        ablation=ablation, periphery_channels=(4,), fovea_channels=(4, 4), fc_units=8
    )
    channels = 3 if ablation == "left_camera_only" else 6
    shapes = image_shapes_for((60, 71) if ablation == "half_resolution" else (120, 142), (72, 128))
    batch = _batch(channels)
    if ablation == "half_resolution":
        batch[S.FOVEA] = batch[S.FOVEA][:, :, :60, :71]
    for name, spec in network_specs(config).items():
        net = DualResNet(spec, channels, shapes, Architecture((4,), (4, 4), 8, 5, False)).eval()
        assert net(batch).shape[0] == 2, (ablation, name)


def test_ablations_change_the_right_networks() -> None:
    def specs(a: str) -> dict:
        return network_specs(TrainConfig(ablation=a))

    assert "gaze" not in specs("no_gaze_128x72")
    assert {s.input for s in specs("no_gaze_128x72").values()} == {"periphery"}
    assert {"fast", "speed_classifier"}.isdisjoint(specs("no_action_separation"))
    assert specs("no_action_separation")["slow"].input == "periphery"
    assert specs("fast_from_fovea")["fast"].input == "fovea"
    assert specs("slow_from_fovea_periphery")["slow"].input == "fovea+periphery"
    assert "recovery_steps" not in specs("no_recovery_step_predictor")
    one = specs("one_network_standard_recovery")
    assert {"recovery", "recovery_classifier", "recovery_steps"}.isdisjoint(one)
    assert TrainConfig(ablation="left_camera_only").shard_variant == "mono"


def test_macs_are_counted_and_full_resolution_costs_more() -> None:
    config = dataclasses.replace(TrainConfig(), networks=())
    macs = macs_versus_full(config, 6, SHAPES)
    per = macs["per_network_gmacs"]
    assert set(per) == set(ALL_NETWORKS)
    assert all(v > 0 for v in per.values())
    assert macs["pipeline_gmacs"] == pytest.approx(sum(per.values()))
    assert macs["ratio"] > 8.0  # the paper's 8.1x; the exact figure is in bench/


def test_half_resolution_inputs_from_the_shards_equal_those_from_the_half_column(
    tmp_path: Path,
) -> None:
    """The trainer's half-resolution dataset reads the shards' decoded frames directly; its
    periphery and fovea are, tensor for tensor, those made from the stacked ``half`` column."""
    from dualres.data.shards.dataset import ShardDataset
    from dualres.export.export import ExportConfig, run_export
    from dualres.train.data import HalfResolutionDataset, ShardSource

    gaze = np.array([[5.0, 700.0, 1275.0, 3.0], [640.0, 360.0, 600.0, 300.0]] * 2)
    log = write_annotated_log(
        tmp_path / "ep.mcap", 4, size=(1280, 720), gaze=gaze, failure=None, recovery=None
    )
    for reduced in (False, True):
        shards = tmp_path / f"half_{reduced}"
        config = ExportConfig(variant="half", val_fraction=0.0, reduced_decode=reduced)
        run_export([log], shards, config, progress=False)
        columns = [S.PERIPHERY, S.FOVEA, S.ACTION]
        direct = ShardSource(shards).dataset("train", columns)
        stacked = HalfResolutionDataset(
            ShardDataset(shards, "train", columns=[S.HALF, S.GAZE, S.ACTION]), columns
        )
        assert len(direct) == len(stacked) > 0  # type: ignore[arg-type]
        for i in range(len(stacked)):
            a, b = direct[i], stacked[i]
            assert set(a) == set(b) == set(columns)
            for name in columns:
                assert torch.equal(a[name], b[name]), (reduced, i, name)


def test_half_resolution_fovea_moves_by_the_jitter_in_logged_pixels() -> None:
    """The fovea jitter's displacement is in the logs' full-resolution pixels: 20 px there move
    the 640x360 crop by 10 px."""
    from dualres.train.data import DictDataset, HalfResolutionDataset

    half = torch.zeros((1, 6, 360, 640), dtype=torch.uint8)
    half[0, 0:3, 100, 200] = 255  # the left eye's gaze point
    half[0, 3:6, 200, 300] = 255  # the right eye's
    gaze = torch.tensor(
        [[2 * 200.5 / 640 - 1, 2 * 100.5 / 360 - 1, 2 * 300.5 / 640 - 1, 2 * 200.5 / 360 - 1]]
    )
    ds = HalfResolutionDataset(
        DictDataset({"half": half, S.GAZE: gaze}), [S.FOVEA], frame_size=(1280, 720)
    )
    assert ds[0][S.FOVEA][0, 30, 35] == 255 and ds[0][S.FOVEA][3, 30, 35] == 255
    ds.fovea_displacement = lambda i: np.array([20.0, 0.0, 0.0, -40.0])
    moved = ds[0][S.FOVEA]
    assert moved[0, 30, 35 - 10] == 255  # the window went 10 px right: the point 10 px left
    assert moved[3, 30 + 20, 35] == 255  # 20 px up: the point 20 px lower in the crop


def test_half_resolution_fovea_is_cut_at_the_gaze() -> None:
    from dualres.train.data import DictDataset, HalfResolutionDataset

    half = torch.zeros((1, 6, 360, 640), dtype=torch.uint8)
    half[0, 0:3, 100, 200] = 255  # left eye looks at (200.5, 100.5) px of the 640x360 frame
    half[0, 3:6, 350, 50] = 255  # right eye at (50.5, 350.5), near the bottom edge
    gaze = torch.tensor(
        [[2 * 200.5 / 640 - 1, 2 * 100.5 / 360 - 1, 2 * 50.5 / 640 - 1, 2 * 350.5 / 360 - 1]]
    )
    ds = HalfResolutionDataset(DictDataset({"half": half, S.GAZE: gaze}), [S.FOVEA, S.PERIPHERY])
    row = ds[0]
    assert row[S.FOVEA].shape == (6, 60, 71) and row[S.PERIPHERY].shape == (6, 72, 128)
    assert row[S.FOVEA][0, 30, 35] == 255  # centred: crop pixel (w // 2, h // 2)
    # the window shifts to stay inside the frame: rows 300..359, so the gaze is on crop row 50
    assert row[S.FOVEA][3, 50, 35] == 255


def test_a_standardised_pose_is_the_pose_less_its_mean_over_its_std() -> None:
    """proprio_normalisation: the head sees (pose - mean) / std of the training rows, the
    statistics travel in the model arguments (and the checkpoint), a constant value keeps std 1."""
    poses = np.c_[
        np.random.default_rng(0).normal(0.05, 0.02, (50, 3)), np.zeros((50, 3)), np.ones(50)
    ]
    stats = proprio_stats(poses)
    assert stats[1][3:] == [1.0] * 4 and abs(stats[0][2] - poses[:, 2].mean()) < 1e-12
    config = TrainConfig(proprio_networks=("gripper",))
    spec = network_specs(config)["gripper"]
    plain_args = model_args(spec, 6, SHAPES, config)
    torch.manual_seed(0)
    scaled = build_network({**plain_args, "proprio_stats": stats}).eval()
    plain = build_network(plain_args).eval()
    weights = {k: v for k, v in scaled.state_dict().items() if not k.startswith("proprio_")}
    plain.load_state_dict(weights)
    batch = _batch()
    mean, std = (torch.tensor(v, dtype=torch.float32) for v in stats)
    standardised = {**batch, S.PROPRIO: (batch[S.PROPRIO] - mean) / std}
    torch.testing.assert_close(scaled(batch), plain(standardised))
    assert not torch.allclose(scaled(batch), plain(batch))
    assert set(scaled.state_dict()) - set(plain.state_dict()) == {"proprio_mean", "proprio_std"}


def test_fourier_features_tell_a_millimetre_of_height_apart() -> None:
    """proprio_fourier_octaves: sin and cos of the position at wavelengths 4 mm doubling; 1 mm
    and 7.7 mm of height (a right close and an early one) differ by more than 1 in some feature,
    where the standardised height (std 28 mm) differs by 0.24."""
    feats = fourier_features(torch.tensor([[0.0, 0.0, 0.001], [0.0, 0.0, 0.0077]]), 6)
    assert feats.shape == (2, 36)
    torch.testing.assert_close(feats[0, 0:6], torch.zeros(6))  # x = 0: every sine 0
    torch.testing.assert_close(feats[0, 24], torch.tensor(1.0))  # z = 1 mm, 4 mm: sin(pi/2)
    assert float((feats[0] - feats[1]).abs().max()) > 1.0


def test_a_head_with_fourier_features_reads_them_and_reloads() -> None:
    config = TrainConfig(proprio_networks=("gripper",), proprio_fourier_octaves=3)
    specs = network_specs(config)
    args = model_args(specs["gripper"], 6, SHAPES, config)
    assert args["proprio_fourier_octaves"] == 3
    assert "proprio_fourier_octaves" not in model_args(specs["slow"], 6, SHAPES, config)
    torch.manual_seed(0)
    net = build_network(args).eval()
    assert (
        net.head[0].in_features
        == build_network({**args, "proprio_fourier_octaves": 0}).head[0].in_features + 2 * 3 * 3
    )
    batch = _batch()
    lower = {**batch, S.PROPRIO: batch[S.PROPRIO].clone()}
    lower[S.PROPRIO][:, 2] -= 0.002  # 2 mm lower: only the Fourier features see it at this scale
    assert not torch.allclose(net(batch), net(lower))
    again = build_network(args)
    again.load_state_dict(net.state_dict())
    torch.testing.assert_close(again.eval()(batch), net(batch))
