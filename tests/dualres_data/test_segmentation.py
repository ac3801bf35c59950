"""Segmentation maths: speeds, actions, the mixture fit, thresholds, labels and shifts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from dualres.data.labels.segmentation import (
    GmmParams,
    SpeedFitError,
    ThresholdChoice,
    count_shifts,
    fit_gmm,
    intersection_threshold,
    label_fast,
    parse_threshold,
    pose_delta_actions,
    shift_steps,
    speeds,
    threshold_value,
)

# the paper's needle-threading fit (Section IV-C): mu1, sigma1, mu2, sigma2 and its threshold
PAPER = dict(m1=0.00208, s1=0.00156, m2=0.00985, s2=0.0039)
PAPER_THRESHOLD = 0.005685


def paper_gmm(w1: float) -> GmmParams:
    return GmmParams((w1, 1.0 - w1), (PAPER["m1"], PAPER["m2"]), (PAPER["s1"], PAPER["s2"]))


def log_ratio(x: float, g: GmmParams) -> float:
    """log(w1 N(x|mu1,s1)) - log(w2 N(x|mu2,s2)), in logs so that far tails do not underflow."""

    def log_density(k: int) -> float:
        w, m, s = g.weights[k], g.means[k], g.stds[k]
        return math.log(w) - math.log(s * math.sqrt(2 * math.pi)) - 0.5 * ((x - m) / s) ** 2

    return log_density(0) - log_density(1)


def numeric_root(g: GmmParams) -> float:
    """The root of w1 N1 = w2 N2 in [mu1, mu2] by scipy's brentq."""
    return float(brentq(log_ratio, g.means[0], g.means[1], args=(g,), xtol=1e-15, rtol=1e-14))


# -- speeds and actions ---------------------------------------------------------------------------
def test_speeds_are_the_norm_of_the_next_position_difference() -> None:
    p = np.array([[0, 0, 0], [0.003, 0.004, 0], [0.003, 0.004, 0.001], [0.003, 0.004, 0.001]])
    s = speeds(p)
    np.testing.assert_allclose(s[:3], [0.005, 0.001, 0.0])
    assert math.isnan(s[3])  # the last step has no next pose


def test_speeds_of_short_and_missing_tracks() -> None:
    assert speeds(np.zeros((0, 3))).shape == (0,)
    assert np.isnan(speeds(np.zeros((1, 3)))).all()
    p = np.array([[0, 0, 0], [np.nan] * 3, [0, 0, 0.01], [0, 0, 0.02]])
    s = speeds(p)
    assert np.isnan(s[:2]).all() and s[2] == pytest.approx(0.01)


def test_pose_delta_actions_position_and_rotation_vector() -> None:
    r0 = Rotation.from_euler("xyz", [0.1, -0.2, 0.3])
    d = Rotation.from_rotvec([0.01, -0.02, 0.005])
    q = np.stack([r0.as_quat(), (d * r0).as_quat()])  # R1 = dR R0, base frame
    p = np.array([[0.1, 0.2, 0.3], [0.11, 0.19, 0.3]])
    a = pose_delta_actions(p, q)
    np.testing.assert_allclose(a[0, :3], [0.01, -0.01, 0.0], atol=1e-15)
    np.testing.assert_allclose(a[0, 3:], [0.01, -0.02, 0.005], atol=1e-12)
    assert np.isnan(a[1]).all()


def test_pose_delta_actions_takes_the_short_way_round() -> None:
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    q1 = -Rotation.from_rotvec([0.0, 0.0, 0.1]).as_quat()  # same rotation, other sign
    a = pose_delta_actions(np.zeros((2, 3)), np.stack([q0, q1]))
    np.testing.assert_allclose(a[0, 3:], [0.0, 0.0, 0.1], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=2, max_size=30))
def test_speed_is_the_norm_of_the_action_position(points: list[tuple[float, float, float]]) -> None:
    p = np.array(points)
    a = pose_delta_actions(p, np.tile([0.0, 0.0, 0.0, 1.0], (len(p), 1)))
    np.testing.assert_allclose(np.linalg.norm(a[:-1, :3], axis=1), speeds(p)[:-1])
    np.testing.assert_allclose(a[:-1, 3:], 0.0, atol=1e-12)


# -- the intersection -----------------------------------------------------------------------------
def test_paper_threshold_needs_the_weights() -> None:
    # the w1 for which the weighted intersection is the paper's 0.005685
    w1 = brentq(lambda w: intersection_threshold(paper_gmm(w)) - PAPER_THRESHOLD, 0.5, 0.95)
    assert w1 == pytest.approx(0.766, abs=0.001)
    assert intersection_threshold(paper_gmm(0.766)) == pytest.approx(PAPER_THRESHOLD, abs=2e-6)
    # the unweighted intersection is not the paper's threshold
    assert intersection_threshold(paper_gmm(0.5)) == pytest.approx(0.00496, abs=5e-6)


def test_paper_threshold_in_sigmas() -> None:
    # the paper: 0.005685 ~ mu1 + 2.315 sigma1 ~ mu2 - 1.069 sigma2
    assert (PAPER_THRESHOLD - PAPER["m1"]) / PAPER["s1"] == pytest.approx(2.315, abs=0.005)
    assert (PAPER["m2"] - PAPER_THRESHOLD) / PAPER["s2"] == pytest.approx(1.069, abs=0.005)


def test_paper_alternatives_by_name() -> None:
    g = paper_gmm(0.766)
    values = [threshold_value(name, g) for name in ("mu1", "mu1+sigma1", "mu2-sigma2/2", "mu2")]
    np.testing.assert_allclose(values, [0.00208, 0.00364, 0.00790, 0.00985], atol=1e-5)
    assert threshold_value("0.0057", g) == 0.0057
    assert threshold_value(ThresholdChoice("fixed", 0.004), None) == 0.004


def test_closed_form_matches_numeric_root_on_the_paper_fit() -> None:
    for w1 in (0.3, 0.5, 0.766, 0.9):
        g = paper_gmm(w1)
        assert intersection_threshold(g) == pytest.approx(numeric_root(g), rel=1e-10)


@settings(max_examples=200, deadline=None)
@given(
    m1=st.floats(1e-4, 0.02),
    gap=st.floats(1e-4, 0.02),
    s1=st.floats(1e-4, 0.01),
    s2=st.floats(1e-4, 0.01),
    w1=st.floats(0.02, 0.98),
)
def test_closed_form_matches_numeric_root(
    m1: float, gap: float, s1: float, s2: float, w1: float
) -> None:
    g = GmmParams((w1, 1 - w1), (m1, m1 + gap), (s1, s2))
    assume(log_ratio(m1, g) > 0 > log_ratio(m1 + gap, g))  # they cross between the means
    x = intersection_threshold(g)
    assert m1 <= x <= m1 + gap
    assert x == pytest.approx(numeric_root(g), abs=1e-9 * gap + 1e-15)
    # and the weighted densities really are equal there
    assert log_ratio(x, g) == pytest.approx(0.0, abs=1e-6)


def test_equal_variance_fallback() -> None:
    s = 0.002
    g = GmmParams((0.5, 0.5), (0.002, 0.010), (s, s))
    assert intersection_threshold(g) == pytest.approx(0.006, abs=1e-15)  # the midpoint
    g = GmmParams((0.7, 0.3), (0.002, 0.010), (s, s))
    expected = 0.006 + s**2 * math.log(0.7 / 0.3) / 0.008
    assert intersection_threshold(g) == pytest.approx(expected, rel=1e-12)
    assert intersection_threshold(g) == pytest.approx(numeric_root(g), rel=1e-10)
    # nearly equal variances go through the quadratic and agree with the linear case
    near = GmmParams((0.7, 0.3), (0.002, 0.010), (s, s * (1 + 1e-9)))
    assert intersection_threshold(near) == pytest.approx(expected, rel=1e-6)


def test_no_crossing_between_the_means_is_an_error() -> None:
    g = GmmParams((0.001, 0.999), (0.002, 0.003), (0.002, 0.002))
    with pytest.raises(ValueError, match="do not cross between mu1"):
        intersection_threshold(g)


# -- the fit --------------------------------------------------------------------------------------
def test_fit_gmm_recovers_a_bimodal_mixture_slow_first() -> None:
    rng = np.random.default_rng(4)
    s = np.concatenate([rng.normal(0.00985, 0.0039, 2340), rng.normal(0.00208, 0.00156, 7660)])
    s = np.append(s, np.nan)  # the last step's NaN is ignored
    g = fit_gmm(s, seed=0)
    assert g.means[0] < g.means[1]
    np.testing.assert_allclose(g.means, (0.00208, 0.00985), rtol=0.1)
    np.testing.assert_allclose(g.stds, (0.00156, 0.0039), rtol=0.15)
    np.testing.assert_allclose(g.weights, (0.766, 0.234), atol=0.03)
    assert fit_gmm(s, seed=0) == g  # deterministic


def test_fit_gmm_identical_speeds() -> None:
    with pytest.raises(SpeedFitError, match=r"all 20 speeds are identical \(0.003 m per step\)"):
        fit_gmm(np.full(20, 0.003))


def test_fit_gmm_too_few_speeds() -> None:
    with pytest.raises(SpeedFitError, match="only 3 speeds"):
        fit_gmm(np.array([0.001, 0.002, 0.01, np.nan]))


# -- parsing threshold names ----------------------------------------------------------------------
@pytest.mark.parametrize("text", ["intersection", "mu1", "mu1+sigma1", "MU2 - sigma2/2", "mu2"])
def test_parse_threshold_names(text: str) -> None:
    assert parse_threshold(text).needs_fit


def test_parse_threshold_number_and_bad_names() -> None:
    assert parse_threshold("0.0057") == ThresholdChoice("fixed", 0.0057)
    with pytest.raises(ValueError, match=r"unknown threshold 'mu3': use one of intersection, mu1"):
        parse_threshold("mu3")
    with pytest.raises(ValueError, match="must be a positive speed"):
        parse_threshold("-1")
    with pytest.raises(ValueError, match="must be a positive speed"):
        parse_threshold("nan")


# -- labels and shifts ----------------------------------------------------------------------------
def test_label_fast_boundary_is_fast() -> None:
    np.testing.assert_array_equal(
        label_fast(np.array([0.004, 0.005, 0.006]), 0.005), [False, True, True]
    )


def test_label_fast_carries_the_label_over_missing_speeds() -> None:
    s = np.array([np.nan, 0.01, np.nan, 0.001, 0.01, np.nan])
    np.testing.assert_array_equal(label_fast(s, 0.005), [False, True, True, False, True, True])


@pytest.mark.parametrize(
    ("labels", "shifts"),
    [
        ("", 0),
        ("F", 0),
        ("SSSS", 0),
        ("SF", 1),
        ("FFSS", 1),
        ("SFS", 2),
        ("FSFSF", 4),
        ("SSFFFSSFS", 4),
    ],
)
def test_count_shifts_hand_made(labels: str, shifts: int) -> None:
    fast = np.array([c == "F" for c in labels], bool)
    assert count_shifts(fast) == shifts


def test_shift_steps_directions() -> None:
    steps, to_fast = shift_steps(np.array([0, 0, 1, 1, 0, 1], bool))
    np.testing.assert_array_equal(steps, [2, 4, 5])
    np.testing.assert_array_equal(to_fast, [True, False, True])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.booleans(), max_size=60))
def test_shifts_are_runs_minus_one(labels: list[bool]) -> None:
    fast = np.array(labels, bool)
    runs = sum(1 for i, v in enumerate(labels) if i == 0 or v != labels[i - 1])
    assert count_shifts(fast) == max(0, runs - 1)
    steps, to_fast = shift_steps(fast)
    assert len(steps) == count_shifts(fast)
    assert all(fast[s] == f and fast[s - 1] != f for s, f in zip(steps, to_fast, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0, 0.05), min_size=1, max_size=50), st.floats(1e-4, 0.05))
def test_label_fast_is_monotone_in_the_threshold(s: list[float], thr: float) -> None:
    speed = np.array(s)
    low, high = label_fast(speed, thr), label_fast(speed, thr * 1.5)
    assert not np.any(high & ~low)  # a higher threshold never makes a slow step fast
    np.testing.assert_array_equal(low, speed >= thr)
