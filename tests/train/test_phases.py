"""The phase, close-onset and grasp-window rules of dualres.train.phases, and the offline metrics
built on them (dualres.train.offline_metrics)."""

from __future__ import annotations

import numpy as np
import pytest

from dualres.train import offline_metrics as om
from dualres.train.phases import close_onsets, grasp_window, missed_attempt_rows, phase_labels


def _episode() -> dict[str, np.ndarray]:
    """One demonstration, step by step: reach (fast, open), home (slow, open) onto (0, 0, 0),
    close, lift, transport (fast, closed), align (slow, closed)."""
    z = [0.05, 0.03, 0.009, 0.006, 0.0025, 0.0005, 0.0, 0.0, 0.003, 0.01, 0.02, 0.02, 0.02]
    gripper = [0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1]
    fast = [1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]
    n = len(z)
    position = np.zeros((n, 7))
    position[:, 2] = z
    return {
        "episode_index": np.zeros(n, np.int32),
        "step": np.arange(n, dtype=np.int32),
        "gripper": np.asarray(gripper, np.float32),
        "is_fast": np.asarray(fast, bool),
        "is_failure": np.zeros(n, bool),
        "is_recovery": np.zeros(n, bool),
        "proprio": position,
    }


def _phases(e: dict[str, np.ndarray]) -> list[str]:
    return phase_labels(
        e["episode_index"],
        e["step"],
        gripper=e["gripper"],
        is_fast=e["is_fast"],
        is_failure=e["is_failure"],
        is_recovery=e["is_recovery"],
        position_m=e["proprio"],
    ).tolist()


def test_phases_follow_the_demonstration() -> None:
    assert _phases(_episode()) == [
        *["reach"] * 2,
        *["home"] * 4,
        *["grasp"] * 2,
        *["lift"] * 2,
        "transport",
        *["align_insert"] * 2,
    ]


def test_phases_do_not_depend_on_row_order_and_windows_override() -> None:
    e = _episode()
    e["is_recovery"][12] = True
    e["is_failure"][11] = True
    perm = np.random.default_rng(0).permutation(len(e["step"]))
    shuffled = {k: v[perm] for k, v in e.items()}
    expected = np.asarray(_phases(e))[perm].tolist()
    assert _phases(shuffled) == expected
    assert expected[list(perm).index(11)] == "failure"
    assert expected[list(perm).index(12)] == "recovery"


def test_close_onsets_one_per_closed_stretch_and_episode() -> None:
    episode = np.array([0, 0, 0, 0, 0, 1, 1])
    step = np.array([0, 1, 2, 3, 4, 0, 1])
    gripper = np.array([0, 1, 0, 1, 1, 1, 1])  # a failed close, then a second try; ep 1 closed
    assert close_onsets(episode, step, gripper).tolist() == [1, 3, 5]


def test_grasp_window_takes_open_steps_near_where_the_hand_closed() -> None:
    e = _episode()
    window = grasp_window(e["episode_index"], e["step"], e["gripper"], e["proprio"], radius_m=0.003)
    assert np.flatnonzero(window).tolist() == [4, 5]  # 2.5 mm and 0.5 mm above the close point
    wider = grasp_window(e["episode_index"], e["step"], e["gripper"], e["proprio"], radius_m=0.01)
    assert np.flatnonzero(wider).tolist() == [2, 3, 4, 5]
    short = grasp_window(
        e["episode_index"], e["step"], e["gripper"], e["proprio"], radius_m=0.01, max_steps=2
    )
    assert np.flatnonzero(short).tolist() == [4, 5]


def test_per_phase_l1_averages_each_phase() -> None:
    err = np.array([[1.0] * 6, [3.0] * 6, [2.0] * 6])
    out = om.per_phase_l1(err, np.array(["home", "home", "lift"]))
    assert out["home"] == {"rows": 2, "l1": 2.0}
    assert out["lift"] == {"rows": 1, "l1": 2.0}
    assert out["all"]["rows"] == 3
    assert "reach" not in out


def _onset_rows(prob: list[float]) -> dict[str, np.ndarray]:
    e = _episode()
    return {
        "prob": np.asarray(prob),
        "episode_index": e["episode_index"],
        "step": e["step"],
        "gripper": e["gripper"],
    }


@pytest.mark.parametrize(
    ("prob", "outcome", "timing"),
    [
        ([0, 0, 0, 0, 0, 0.2, 0.9, 1, 1, 1, 1, 1, 1], "detected_pct", 0),
        ([0, 0, 0, 0.7, 0, 0, 0.9, 1, 1, 1, 1, 1, 1], "detected_pct", -3),
        ([0.9, 0, 0, 0, 0, 0, 0.9, 1, 1, 1, 1, 1, 1], "early_pct", None),
        ([0, 0, 0, 0, 0, 0, 0.1, 0.2, 0.3, 1, 1, 1, 1], "missed_pct", None),
    ],
)
def test_onset_report_classifies_the_first_crossing(
    prob: list[float], outcome: str, timing: int | None
) -> None:
    r = _onset_rows(prob)
    report = om.onset_report(r["prob"], r["episode_index"], r["step"], r["gripper"], 0.5)
    assert report["onsets"] == 1
    assert report[outcome] == 100.0
    if timing is not None:
        assert report["timing_error_median_steps"] == timing
    assert report["p_close_median"]["onset"] == prob[6]
    assert report["p_close_median"]["onset-1"] == prob[5]


def test_choose_threshold_finds_the_onset_a_fixed_half_misses() -> None:
    r = _onset_rows([0, 0, 0, 0, 0, 0.1, 0.3, 0.35, 0.4, 0.4, 0.4, 0.4, 0.4])
    assert (
        om.onset_report(r["prob"], r["episode_index"], r["step"], r["gripper"])["missed_pct"]
        == 100.0
    )
    t = om.choose_threshold(r["prob"], r["episode_index"], r["step"], r["gripper"])
    assert 0.1 <= t < 0.3  # below P(close) at the onset
    assert (
        om.onset_report(r["prob"], r["episode_index"], r["step"], r["gripper"], t)["detected_pct"]
        == 100.0
    )


def test_missed_attempt_rows_are_the_slow_steps_before_each_failure_window() -> None:
    # transport, a missed attempt (3 slow), failure (2), recovery (2), a second attempt (3 slow)
    fast = np.array([1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], bool)
    failure = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0], bool)
    recovery = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0], bool)
    step = np.arange(12)
    expected = np.zeros(12, bool)
    expected[2:5] = True  # the aimed-past attempt's align and insert rows only
    order = np.random.default_rng(0).permutation(12)  # any row order
    got = missed_attempt_rows(
        np.zeros(12)[order], step[order], fast[order], failure[order], recovery[order]
    )
    np.testing.assert_array_equal(got, expected[order])
    # a failure at an episode's first rows: the walk stops at the episode's start
    two = missed_attempt_rows(
        np.r_[0, 0, 1, 1],
        np.r_[0, 1, 0, 1],
        np.zeros(4, bool),
        np.r_[0, 0, 1, 0].astype(bool),
        np.zeros(4, bool),
    )
    np.testing.assert_array_equal(two, [False, False, False, False])


def test_exclude_missed_attempts_takes_them_from_the_slow_policy_only() -> None:
    from dualres.data.shards import columns as S
    from dualres.train.config import TrainConfig, network_specs
    from dualres.train.data import policy_rows

    labels = {
        S.EPISODE_INDEX: np.zeros(6, np.int32),
        S.STEP: np.arange(6),
        S.IS_FAST: np.array([1, 0, 0, 0, 0, 0], bool),
        S.IS_FAILURE: np.array([0, 0, 0, 1, 0, 0], bool),
        S.IS_RECOVERY: np.array([0, 0, 0, 0, 1, 0], bool),
    }
    specs = network_specs(TrainConfig())
    on, off = TrainConfig(exclude_missed_attempts=True), TrainConfig()
    np.testing.assert_array_equal(policy_rows(off, specs["slow"], labels), [0, 1, 1, 0, 0, 1])
    np.testing.assert_array_equal(policy_rows(on, specs["slow"], labels), [0, 0, 0, 0, 0, 1])
    # the gripper and the classifiers keep every row they had
    for name in ("gripper", "recovery_classifier", "speed_classifier"):
        np.testing.assert_array_equal(
            policy_rows(on, specs[name], labels), policy_rows(off, specs[name], labels)
        )
