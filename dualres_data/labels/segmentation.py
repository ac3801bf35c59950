"""Fast/slow action segmentation by speed (the paper, Section III-B and the appendix).

Pure functions over numpy arrays; no file is opened here.

- The action at step t is the end-effector pose difference between step t+1 and step t
  (:func:`pose_delta_actions`); its speed ``s_t`` is the Euclidean norm of the position difference,
  in m per step (:func:`speeds`). The last step has no next pose: its speed and action are NaN.
- A two-component Gaussian mixture is fitted to the speeds (:func:`fit_gmm`); component 1 is the
  slow one (``mu1 < mu2``).
- The threshold is the point between the means where the two *weighted* densities are equal,
  ``w1 N(x|mu1, sigma1) = w2 N(x|mu2, sigma2)`` (the posterior of either component is one half),
  in closed form (:func:`intersection_threshold`). The paper's alternatives are available by name
  (:data:`THRESHOLD_RULES`, :func:`threshold_value`).
- A step is fast when ``speed >= threshold`` (the boundary itself is fast), slow below it
  (:func:`label_fast`); an action shift is a change fast->slow or slow->fast between consecutive
  steps (:func:`count_shifts`, the paper's Fig. 11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class ThresholdRule(StrEnum):
    """The speed threshold's rules: the mixture's intersection and the paper's four alternatives
    (Table I(c)); the values are the names the CLI, the sidecars and the manifest spell."""

    INTERSECTION = "intersection"
    MU1 = "mu1"
    MU1_PLUS_SIGMA1 = "mu1+sigma1"
    MU2_MINUS_HALF_SIGMA2 = "mu2-sigma2/2"
    MU2 = "mu2"


INTERSECTION = ThresholdRule.INTERSECTION.value
FIXED = "fixed"  # the rule name recorded for a plain number
THRESHOLD_RULES: tuple[str, ...] = tuple(rule.value for rule in ThresholdRule)
"""Threshold rules by name, as :class:`ThresholdRule`'s values."""

MIN_FIT_SPEEDS = 10
"""Fewer finite speeds than this (over all logs) are too few to fit a two-component mixture."""


@dataclass(frozen=True)
class GmmParams:
    """Two-component 1-D Gaussian mixture on speed (m per step), component 1 = slow (mu1 < mu2)."""

    weights: tuple[float, float]
    means: tuple[float, float]
    stds: tuple[float, float]


class SpeedFitError(ValueError):
    """The speeds cannot be fitted (too few, or all identical). Callers add the file names."""


# -- speeds and actions ---------------------------------------------------------------------------
def speeds(positions_m: np.ndarray) -> np.ndarray:
    """Speed per step, m per step: ``|p[t+1] - p[t]|``; shape (N,), the last entry NaN.

    A step whose own or next position is NaN (no pose sample) has NaN speed.
    """
    p = np.asarray(positions_m, np.float64).reshape(-1, 3)
    out = np.full(p.shape[0], math.nan, np.float64)
    if p.shape[0] >= 2:
        out[:-1] = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions in (x, y, z, w) order."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) to rotation vectors (rad), angle in [0, pi]."""
    q = np.where(q[..., 3:4] < 0, -q, q)  # the shorter way round
    xyz, w = q[..., :3], q[..., 3]
    sin_half = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(sin_half, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(sin_half > 1e-12, angle / sin_half, 2.0)  # small-angle limit: 2
    return xyz * scale[..., None]


def pose_delta_actions(positions_m: np.ndarray, orientations_xyzw: np.ndarray) -> np.ndarray:
    """The action of every step: ``[dx, dy, dz (m), drx, dry, drz (rotation vector, rad)]``.

    Both parts are in the robot base frame: ``dp = p[t+1] - p[t]`` and the rotation ``dR`` with
    ``R[t+1] = dR R[t]``. Shape (N, 6); the last row (no next pose) is NaN.
    """
    p = np.asarray(positions_m, np.float64).reshape(-1, 3)
    q = np.asarray(orientations_xyzw, np.float64).reshape(-1, 4)
    if p.shape[0] != q.shape[0]:
        raise ValueError(f"{p.shape[0]} positions but {q.shape[0]} orientations")
    out = np.full((p.shape[0], 6), math.nan, np.float64)
    if p.shape[0] < 2:
        return out
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q_inv = q * np.array([-1.0, -1.0, -1.0, 1.0])
    out[:-1, :3] = np.diff(p, axis=0)
    out[:-1, 3:] = _quat_to_rotvec(_quat_mul(q[1:], q_inv[:-1]))
    return out


# -- the mixture ----------------------------------------------------------------------------------
def fit_gmm(speeds_m_per_step: np.ndarray, seed: int = 0) -> GmmParams:
    """Fit a two-component 1-D Gaussian mixture (scikit-learn) to the finite speeds.

    The speeds are standardised before the fit (scikit-learn's ``reg_covar`` of 1e-6 would
    otherwise swamp variances of a few 1e-6 m^2 per step^2) and the parameters mapped back.
    Component 1 is the slow one. Deterministic for a given input and seed.
    Raises :class:`SpeedFitError` for fewer than :data:`MIN_FIT_SPEEDS` speeds or no spread.
    """
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    s = np.asarray(speeds_m_per_step, np.float64).ravel()
    s = s[np.isfinite(s)]
    if s.size < MIN_FIT_SPEEDS:
        raise SpeedFitError(
            f"only {s.size} speeds; fitting two Gaussians needs at least {MIN_FIT_SPEEDS}"
        )
    centre, spread = float(np.mean(s)), float(np.std(s))
    if spread <= 1e-12 * max(1.0, abs(centre)) or np.unique(s).size < 2:
        raise SpeedFitError(
            f"all {s.size} speeds are identical ({centre:.6g} m per step): there is no mixture "
            "to fit"
        )
    z = ((s - centre) / spread).reshape(-1, 1)
    # EM from the lower and upper quartiles: deterministic, and much cheaper than k-means starts
    start = np.percentile(z, [25.0, 75.0]).reshape(2, 1)
    if start[0, 0] == start[1, 0]:
        start = np.array([[float(z.min())], [float(z.max())]])
    gm = GaussianMixture(
        n_components=2,
        covariance_type="full",
        means_init=start,
        max_iter=300,
        tol=1e-4,
        random_state=seed,
    )
    with threadpool_limits(
        1
    ):  # one thread: 1-D EM gains nothing from more, and loses to contention
        gm.fit(z)
    means = gm.means_.ravel() * spread + centre
    stds = np.sqrt(gm.covariances_.ravel()) * spread
    weights = gm.weights_.ravel()
    order = np.argsort(means, kind="stable")
    if not np.all(np.isfinite(means)) or np.isclose(means[0], means[1], rtol=0, atol=1e-15):
        raise SpeedFitError(
            f"the two fitted components coincide (mean {means[0]:.6g} m per step): the speeds "
            "are not bimodal"
        )
    return GmmParams(
        weights=(float(weights[order[0]]), float(weights[order[1]])),
        means=(float(means[order[0]]), float(means[order[1]])),
        stds=(float(stds[order[0]]), float(stds[order[1]])),
    )


def weighted_density(x: np.ndarray | float, weight: float, mean: float, std: float) -> np.ndarray:
    """``weight * N(x | mean, std)``."""
    x = np.asarray(x, np.float64)
    return weight * np.exp(-0.5 * ((x - mean) / std) ** 2) / (std * math.sqrt(2.0 * math.pi))


def intersection_threshold(gmm: GmmParams) -> float:
    """The speed in ``[mu1, mu2]`` where ``w1 N(x|mu1,s1) = w2 N(x|mu2,s2)``, m per step.

    Taking logs gives ``a x^2 + b x + c = 0`` with ``a = 1/(2 s2^2) - 1/(2 s1^2)``,
    ``b = mu1/s1^2 - mu2/s2^2`` and ``c = mu2^2/(2 s2^2) - mu1^2/(2 s1^2) + ln(w1 s2 / (w2 s1))``;
    the roots are computed in the cancellation-free form. With equal variances (``a = 0``) the
    equation is linear: ``x = (mu1 + mu2)/2 + s^2 ln(w1/w2) / (mu2 - mu1)``.
    Raises ValueError when the weighted densities do not cross between the means (one component
    dominates everywhere there): pick another rule then.
    """
    (w1, w2), (m1, m2), (s1, s2) = gmm.weights, gmm.means, gmm.stds
    if not (w1 > 0 and w2 > 0 and s1 > 0 and s2 > 0 and m1 < m2):
        raise ValueError(f"need positive weights and stds and mu1 < mu2, got {gmm}")
    a = 0.5 / s2**2 - 0.5 / s1**2
    b = m1 / s1**2 - m2 / s2**2
    c = 0.5 * m2**2 / s2**2 - 0.5 * m1**2 / s1**2 + math.log(w1 * s2 / (w2 * s1))
    roots: list[float] = []
    if a == 0.0:
        roots.append(-c / b)  # b = (mu1 - mu2)/s^2 < 0, never zero
    else:
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
            roots.extend([q / a, c / q] if q != 0.0 else [-b / (2.0 * a)])
    # a tiny tolerance on the interval: a root at a mean may come out a rounding error outside it
    tol = 1e-12 * (m2 - m1)
    inside = [r for r in roots if m1 - tol <= r <= m2 + tol]
    if not inside:
        raise ValueError(
            f"the weighted densities do not cross between mu1={m1:.6g} and mu2={m2:.6g} "
            f"(weights {w1:.3g}, {w2:.3g}); use another threshold rule or a number"
        )
    return float(min(max(inside[0], m1), m2))


@dataclass(frozen=True)
class ThresholdChoice:
    """What ``--threshold`` asked for: a named rule, or a fixed number in m per step."""

    rule: str  # one of THRESHOLD_RULES, or FIXED
    value: float | None = None  # the number, for FIXED

    @property
    def needs_fit(self) -> bool:
        return self.rule != FIXED


def parse_threshold(text: str) -> ThresholdChoice:
    """``intersection``, ``mu1``, ``mu1+sigma1``, ``mu2-sigma2/2``, ``mu2`` or a number (m/step).

    Raises ValueError with the accepted names for anything else.
    """
    name = text.strip().replace(" ", "").lower()
    if name in THRESHOLD_RULES:
        return ThresholdChoice(name)
    try:
        value = float(name)
    except ValueError:
        valid = ", ".join(THRESHOLD_RULES)
        raise ValueError(
            f"unknown threshold {text!r}: use one of {valid}, or a speed in m per step "
            "(e.g. 0.0057)"
        ) from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"threshold {text!r} must be a positive speed in m per step (e.g. 0.0057)")
    return ThresholdChoice(FIXED, value)


def threshold_value(choice: ThresholdChoice | str, gmm: GmmParams | None) -> float:
    """The threshold in m per step for a rule (needs ``gmm``) or a fixed number."""
    if isinstance(choice, str):
        choice = parse_threshold(choice)
    if choice.rule == FIXED:
        assert choice.value is not None
        return choice.value
    if gmm is None:
        raise ValueError(f"threshold rule {choice.rule!r} needs a fitted mixture")
    (m1, m2), (s1, s2) = gmm.means, gmm.stds
    rules = {
        ThresholdRule.MU1.value: m1,
        ThresholdRule.MU1_PLUS_SIGMA1.value: m1 + s1,
        ThresholdRule.MU2_MINUS_HALF_SIGMA2.value: m2 - 0.5 * s2,
        ThresholdRule.MU2.value: m2,
    }
    if choice.rule == INTERSECTION:
        return intersection_threshold(gmm)
    return float(rules[choice.rule])


# -- labels and shifts ----------------------------------------------------------------------------
def label_fast(speed_m_per_step: np.ndarray, threshold: float) -> np.ndarray:
    """Fast/slow label per step: ``speed >= threshold`` is fast (the boundary is fast).

    A step without a speed (NaN: the last step, or a step without a pose) keeps the label of the
    step before it (slow if there is none), so that it adds no action shift.
    """
    s = np.asarray(speed_m_per_step, np.float64).ravel()
    finite = np.isfinite(s)
    fast = np.zeros(s.shape, bool)
    fast[finite] = s[finite] >= threshold
    if not finite.all():
        # forward-fill: index of the last finite step at or before each step
        idx = np.where(finite, np.arange(s.size), -1)
        np.maximum.accumulate(idx, out=idx)
        fast = np.where(idx >= 0, fast[np.maximum(idx, 0)], False)
    return fast


def shift_steps(is_fast: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the label changes: (steps whose label differs from the step before, new label).

    ``steps[i]`` is the first step of the new label; ``to_fast[i]`` is True for slow->fast.
    """
    f = np.asarray(is_fast, bool).ravel()
    steps = np.flatnonzero(f[1:] != f[:-1]) + 1
    return steps.astype(np.int64), f[steps]


def count_shifts(is_fast: np.ndarray) -> int:
    """Number of action shifts (fast->slow and slow->fast) over one episode."""
    return int(shift_steps(is_fast)[0].size)
