"""The recovery classifier's decision at the operator's failure windows (offline)."""

from __future__ import annotations

import numpy as np
import pytest

from dualres.train.failure_windows import choose_threshold, window_report

# two episodes of 10 steps; episode 0 fails at steps 3-4 and recovers at 5-6, episode 1 is clean
EPISODE = np.repeat([0, 1], 10)
STEP = np.tile(np.arange(10), 2)
FAILURE = np.zeros(20)
FAILURE[[3, 4]] = 1
RECOVERY = np.zeros(20)
RECOVERY[[5, 6]] = 1


def _prob(**at: float) -> np.ndarray:
    p = np.full(20, 0.01)
    for row, value in at.items():
        p[int(row[1:])] = value
    return p


def test_a_window_counts_as_detected_in_it_or_in_the_recovery_after_it() -> None:
    late = _prob(r6=0.4)  # fires in the recovery window, 3 steps after the failure started
    r = window_report(late, EPISODE, STEP, FAILURE, RECOVERY, 0.3)
    assert (r["windows"], r["detected_pct"], r["delay_median_steps"]) == (1, 100.0, 3.0)
    assert r["false_start_episodes_pct"] == 0.0 and r["false_start_rows"] == 0
    assert window_report(late, EPISODE, STEP, FAILURE, RECOVERY, 0.5)["detected_pct"] == 0.0
    too_late = _prob(r7=0.9)  # after the recovery: a standard row, a false start
    r = window_report(too_late, EPISODE, STEP, FAILURE, RECOVERY, 0.5)
    assert r["detected_pct"] == 0.0 and r["false_start_episodes_pct"] == 50.0


def test_rows_in_any_order_give_the_same_report() -> None:
    p = _prob(r4=0.6, r12=0.7)
    shuffled = np.random.default_rng(0).permutation(20)
    args = (EPISODE, STEP, FAILURE, RECOVERY, 0.5)
    a = window_report(p, *args)
    b = window_report(p[shuffled], *(x[shuffled] for x in args[:4]), 0.5)
    assert a == b and a["false_start_rows"] == 1


def test_the_chosen_threshold_detects_the_most_windows_for_the_fewest_false_starts() -> None:
    # the window peaks at 0.22; a false start in episode 1 at 0.12: 0.15 or 0.2 detect the window
    # without it, and 0.2 is nearer 0.5
    p = _prob(r4=0.22, r13=0.12)
    assert choose_threshold(p, EPISODE, STEP, FAILURE, RECOVERY) == pytest.approx(0.2)
    # a false start above the window's peak costs less (1 episode of 2) than missing the window
    p = _prob(r4=0.22, r13=0.6)
    assert choose_threshold(p, EPISODE, STEP, FAILURE, RECOVERY) == pytest.approx(0.2)
    # no failure windows: Algorithm 1's 0.5
    assert choose_threshold(p, EPISODE, STEP, np.zeros(20), RECOVERY) == 0.5
