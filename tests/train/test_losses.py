"""Losses against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from dualres.train import losses


def _bivariate(x: float, y: float, mx: float, my: float, sx: float, sy: float, rho: float) -> float:
    """The bivariate normal density, written out."""
    dx, dy = (x - mx) / sx, (y - my) / sy
    z = dx * dx + dy * dy - 2 * rho * dx * dy
    return math.exp(-z / (2 * (1 - rho**2))) / (2 * math.pi * sx * sy * math.sqrt(1 - rho**2))


def _mdn_output(params: list[list[tuple[float, ...]]]) -> torch.Tensor:
    """params[eye][k] = (mx, my, sx, sy, rho, weight) -> the raw MDN output of one sample."""
    raw = []
    for eye in params:
        for mx, my, sx, sy, rho, w in eye:
            raw += [
                mx,
                my,
                math.log(sx),
                math.log(sy),
                math.atanh(rho / losses.MAX_CORRELATION),
                math.log(w),
            ]
    return torch.tensor([raw], dtype=torch.float64)


def test_mdn_nll_matches_a_hand_computed_bivariate_mixture() -> None:
    params = [
        [(0.1, -0.2, 0.3, 0.5, 0.4, 0.7), (-0.5, 0.4, 0.2, 0.1, -0.6, 0.3)],  # left eye
        [(0.0, 0.0, 1.0, 1.0, 0.0, 0.5), (0.3, 0.3, 0.4, 0.2, 0.2, 0.5)],  # right eye
    ]
    gaze = [0.05, -0.1, 0.2, 0.25]
    expected = 0.0
    for eye, (gx, gy) in enumerate(((gaze[0], gaze[1]), (gaze[2], gaze[3]))):
        p = sum(
            w * _bivariate(gx, gy, mx, my, sx, sy, rho) for mx, my, sx, sy, rho, w in params[eye]
        )
        expected -= math.log(p)
    got = losses.mdn_nll(_mdn_output(params), torch.tensor([gaze], dtype=torch.float64), 2)
    assert math.isclose(float(got), expected, rel_tol=1e-9)


def test_mdn_point_is_the_mean_of_the_heaviest_component() -> None:
    params = [
        [(0.1, -0.2, 0.3, 0.5, 0.4, 0.2), (-0.5, 0.4, 0.2, 0.1, -0.6, 0.8)],
        [(0.7, 0.6, 1.0, 1.0, 0.0, 0.9), (0.3, 0.3, 0.4, 0.2, 0.2, 0.1)],
    ]
    point = losses.mdn_point(_mdn_output(params), 2)
    assert torch.allclose(point, torch.tensor([[-0.5, 0.4, 0.7, 0.6]], dtype=torch.float64))


def test_stereo_decoding_picks_both_eyes_on_one_point() -> None:
    """The left eye's heaviest component is on the thread, the right eye's on the needle's eye
    (rows apart): per eye the crops disagree; with the stereo prior the right eye's lighter
    component on the thread's row, at the workspace's disparity, wins."""
    thread_l, thread_r, needle_r = (-0.10, 0.40), (-0.42, 0.40), (0.05, -0.55)
    params = [
        [(*thread_l, 0.02, 0.02, 0.0, 0.9), (0.37, -0.55, 0.02, 0.02, 0.0, 0.1)],
        [(*needle_r, 0.02, 0.02, 0.0, 0.6), (*thread_r, 0.02, 0.02, 0.0, 0.4)],
    ]
    out = _mdn_output(params)
    per_eye = losses.mdn_point(out, 2)
    assert torch.allclose(per_eye, torch.tensor([[*thread_l, *needle_r]], dtype=torch.float64))
    recorded = torch.tensor([[0.0, 0.0, -0.32, 0.0], [0.2, 0.1, -0.12, 0.1]]).numpy()
    prior = losses.stereo_prior(recorded)
    assert prior[:2] == pytest.approx([0.32, 0.0])
    assert prior[2:] == [1e-3, 1e-3]  # no spread in the recorded disparity: the floor
    stereo = losses.mdn_point(out, 2, [0.32, 0.0, 0.03, 0.01])
    assert torch.allclose(stereo, torch.tensor([[*thread_l, *thread_r]], dtype=torch.float64))


def test_action_loss_is_weighted_l1_plus_l2() -> None:
    pred, target = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 2.0]])
    assert float(losses.action_loss(pred, target, 1.0, 0.0)) == 1.5
    assert float(losses.action_loss(pred, target, 0.0, 1.0)) == 2.5
    assert float(losses.action_loss(pred, target, 2.0, 0.5)) == 3.0 + 1.25


def test_recovery_steps_round_trip_and_floor() -> None:
    steps = torch.tensor([7, 12])
    pred = steps.float() / 10.0
    assert float(losses.steps_loss(pred, steps, 10.0)) == 0.0
    assert losses.steps_from_output(pred, 10.0).tolist() == [7, 12]
    assert losses.steps_from_output(torch.tensor([-3.0]), 10.0).tolist() == [1]
