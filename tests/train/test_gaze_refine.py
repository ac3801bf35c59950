"""The gaze refinement network's target, its training displacements, and what one refinement
does to the fovea in closed loop (dualres.train.gaze_refine)."""

from __future__ import annotations

import numpy as np
import torch
from train_fixtures import tiny_config

from dualres.data.shards import columns as S
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import StereoGaze
from dualres.train import gaze_refine as gr
from dualres.train.config import network_specs
from dualres.train.networks import build_network, model_args

FRAME = (320, 180)


def test_the_target_is_the_recorded_gaze_from_the_crop_centre() -> None:
    batch = {
        S.GAZE: torch.tensor([[0.1, -0.2, 0.3, 0.0]]),
        S.FOVEA_POSITION: torch.tensor([[0.0, 0.0, 0.3, 0.1]]),
    }
    target = gr.offset_target(batch)
    assert torch.allclose(target, torch.tensor([[1.0, -2.0, 0.0, -1.0]]))
    px = gr.offset_px(target, (1280, 720))  # 0.1 normalised = 64 px across, 36 px down
    np.testing.assert_allclose(px, [[64.0, -72.0, 0.0, -36.0]])


def test_the_report_says_how_far_the_crops_were_before_and_after() -> None:
    target = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    report = gr.refine_report(target * 0.95, target, (1280, 720))
    assert report["rows"] == 2
    assert report["before"]["median_px"] > 10 * report["after"]["median_px"]
    assert report["after"]["within_5px_pct"] == 100.0 and report["before"]["within_5px_pct"] == 0


def test_training_displacements_are_uniform_per_axis_and_eye() -> None:
    jitter = gr.FoveaJitter("uniform", seed=3, sd_px=30.0)
    draws = np.array([jitter.train_sampler(i) for i in range(2000)])
    assert np.abs(draws).max() <= 30.0 and np.abs(draws).mean() > 13.0
    assert abs(np.corrcoef(draws[:, 0], draws[:, 2])[0, 1]) < 0.1  # each eye its own draw
    np.testing.assert_array_equal(jitter.val_sampler(7), jitter.val_sampler(7))
    assert "uniform" in jitter.summary() and jitter.describe()["half_width_px"] == 30.0


def _constant_refiner(offset: list[float]) -> torch.nn.Module:
    """A real gaze_refine network whose output is ``offset`` whatever it sees."""
    config = tiny_config(gaze_refinement_steps=1)
    spec = network_specs(config)[gr.GAZE_REFINE]
    net = build_network(model_args(spec, 6, {S.FOVEA: (120, 142)}, config)).eval()
    last = net.head[-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(offset))
    return net


def test_each_refinement_moves_the_gaze_to_the_crop_centre_plus_the_offset() -> None:
    frames = [np.zeros((FRAME[1], FRAME[0], 3), np.uint8)] * 2
    net = _constant_refiner([0.5, -0.5, 0.25, 0.0])
    start = np.array([-0.2, 0.1, 0.0, -0.1])
    once = gr.refine_gaze(net, frames, start, S.FOVEA_SIZE, 1)
    centre = ni.fovea_position(StereoGaze.from_normalised(start, FRAME), S.FOVEA_SIZE)
    np.testing.assert_allclose(once, centre + np.array([0.05, -0.05, 0.025, 0.0]), atol=1e-6)
    twice = gr.refine_gaze(net, frames, start, S.FOVEA_SIZE, 2)
    centre = ni.fovea_position(StereoGaze.from_normalised(once, FRAME), S.FOVEA_SIZE)
    np.testing.assert_allclose(twice, centre + np.array([0.05, -0.05, 0.025, 0.0]), atol=1e-6)
    np.testing.assert_array_equal(gr.refine_gaze(net, frames, start, S.FOVEA_SIZE, 0), start)
