"""Source 3 of the failure/recovery windows: the automatic proposal from motion alone (a retreat
detector), and how a proposal scores against ground truth. Use it through
:mod:`dualres.data.labels.windows`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .annotation import FAILURE, RECOVERY, SOURCE_PROPOSAL, Window


@dataclass(frozen=True)
class RetreatDetector:
    """Finds recoveries as retreats along the threading axis in a slow phase (motion alone).

    A slow phase is a run of slow steps (short fast gaps merged), held with the gripper closed at
    its start when the gripper is known. Its axis is the dominant direction of motion in the
    phase (the first principal direction of the step displacements), pointing the way the phase
    goes overall: approaches and retries outweigh retreats. A recovery is a run of steps moving
    backwards along the axis (short pauses merged); the failure is the forward steps just before
    it that reach within ``failure_depth_m`` of the deepest point.
    """

    min_phase_steps: int = 8  # shortest slow phase searched, steps
    max_fast_gap: int = 2  # fast runs up to this long do not end a slow phase, steps
    retreat_speed_m: float = 0.0008  # backward speed along the axis that counts, m per step
    min_retreat_steps: int = 3  # shortest retreat, steps
    max_retreat_gap: int = 2  # pauses up to this long inside a retreat do not end it, steps
    min_retreat_m: float = 0.006  # least backward travel of a retreat, m
    failure_depth_m: float = 0.004  # failure = forward steps within this of the deepest point, m
    pause_in_recovery: bool = True  # a pause step just before a retreat starts the recovery
    max_failure_steps: int = 10  # longest failure window, steps

    def __post_init__(self) -> None:
        for name in ("min_phase_steps", "min_retreat_steps", "max_failure_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _merge_runs(runs: list[tuple[int, int]], max_gap: int) -> list[tuple[int, int]]:
    """Join runs separated by at most ``max_gap`` steps."""
    merged: list[tuple[int, int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] - 1 <= max_gap:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def propose_windows(
    positions_m: np.ndarray,
    is_fast: np.ndarray,
    gripper_command: np.ndarray | None = None,
    detector: RetreatDetector | None = None,
) -> list[Window]:
    """Failure/recovery windows proposed from the end-effector track (source ``proposal``)."""
    det = detector or RetreatDetector()
    p = np.asarray(positions_m, np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n < 3:
        return []
    velocity = np.zeros((n, 3))
    velocity[:-1] = np.nan_to_num(np.diff(p, axis=0))  # the action of step t moves p[t] -> p[t+1]
    slow = _slow_phases(np.asarray(is_fast, bool), det.max_fast_gap)
    grip = None if gripper_command is None else np.asarray(gripper_command, np.float64)
    windows: list[Window] = []
    for a, b in _runs(slow):
        if b - a + 1 < det.min_phase_steps:
            continue
        if grip is not None and np.isfinite(grip[a]) and grip[a] < 0.5:
            continue  # the gripper is open: homing onto the thread, not threading
        along = _along_axis(velocity[a : b + 1])
        if along is None:
            continue
        for f0, f1, r0, r1 in _retreats(along, det):
            windows.append(Window(FAILURE, a + f0, a + f1, SOURCE_PROPOSAL))
            windows.append(Window(RECOVERY, a + r0, a + r1, SOURCE_PROPOSAL))
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return windows


def _slow_phases(is_fast: np.ndarray, max_fast_gap: int) -> np.ndarray:
    """The slow steps, with fast runs of at most ``max_fast_gap`` steps inside a slow phase
    merged into it (a run at either end of the episode is kept fast)."""
    n = is_fast.size
    slow = ~is_fast
    for a, b in _runs(~slow):
        if a > 0 and b < n - 1 and b - a + 1 <= max_fast_gap:
            slow[a : b + 1] = True
    return slow


def _along_axis(step_v: np.ndarray) -> np.ndarray | None:
    """Each step's displacement along the phase's threading axis (None: the phase is still).

    The axis is the dominant direction of the back-and-forth motion in the phase, pointing the
    way the phase goes overall (approaches and retries outweigh retreats).
    """
    eigenvalues, eigenvectors = np.linalg.eigh(step_v.T @ step_v)
    if eigenvalues[-1] <= 1e-18:
        return None
    along: np.ndarray = step_v @ eigenvectors[:, -1]
    return -along if along.sum() < 0 else along


def _retreats(along: np.ndarray, det: RetreatDetector) -> list[tuple[int, int, int, int]]:
    """(failure start, failure end, recovery start, recovery end), phase-relative steps."""
    depth = np.concatenate([[0.0], np.cumsum(along)])  # depth[i] = position of phase step i
    found: list[tuple[int, int, int, int]] = []
    previous_end = -1  # phase-relative end of the last recovery found
    for r0, r1 in _merge_runs(_runs(along < -det.retreat_speed_m), det.max_retreat_gap):
        travel = depth[r0] - depth[r1 + 1]
        if r1 - r0 + 1 < det.min_retreat_steps or travel < det.min_retreat_m:
            continue
        if r0 - 1 <= previous_end:
            continue  # no forward motion before it: not a retreat after a failed attempt
        peak = float(np.max(depth[r0 - 1 : r0 + 1]))
        start = r0
        if (
            det.pause_in_recovery
            and r0 - 2 > previous_end
            and (abs(along[r0 - 1]) < det.retreat_speed_m)
        ):
            start = r0 - 1  # the operator stops on seeing the miss: the recovery has begun
        f1 = start - 1
        f0 = f1
        while (
            f0 - 1 > previous_end
            and f1 - (f0 - 1) + 1 <= det.max_failure_steps
            and depth[f0 - 1] >= peak - det.failure_depth_m
        ):
            f0 -= 1
        found.append((f0, f1, start, r1))
        previous_end = r1
    return found


# -- scoring a proposal against ground truth ------------------------------------------------------
@dataclass
class WindowScore:
    """Counts for window-level precision/recall and step-level F1 of one kind."""

    true_windows: int = 0
    proposed_windows: int = 0
    matched_windows: int = 0  # one-to-one matches with IoU >= the match threshold
    true_steps: int = 0
    proposed_steps: int = 0
    overlap_steps: int = 0

    def add(self, other: WindowScore) -> None:
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(self, name) + getattr(other, name))

    @property
    def precision(self) -> float:
        return self.matched_windows / self.proposed_windows if self.proposed_windows else 1.0

    @property
    def recall(self) -> float:
        return self.matched_windows / self.true_windows if self.true_windows else 1.0

    @property
    def step_f1(self) -> float:
        denominator = self.true_steps + self.proposed_steps
        return 2 * self.overlap_steps / denominator if denominator else 1.0


def score_windows(
    proposed: Sequence[Window],
    truth: Sequence[Window],
    n_steps: int,
    kind: str,
    min_iou: float = 0.2,
) -> WindowScore:
    """Score one kind of window of one episode (greedy one-to-one matching by IoU)."""
    prop = [w for w in proposed if w.kind == kind]
    true = [w for w in truth if w.kind == kind]
    score = WindowScore(true_windows=len(true), proposed_windows=len(prop))
    pairs = []
    for i, p in enumerate(prop):
        for j, t in enumerate(true):
            inter = min(p.end_step, t.end_step) - max(p.start_step, t.start_step) + 1
            if inter > 0:
                union = max(p.end_step, t.end_step) - min(p.start_step, t.start_step) + 1
                pairs.append((inter / union, i, j))
    used_p: set[int] = set()
    used_t: set[int] = set()
    for iou, i, j in sorted(pairs, reverse=True):
        if iou >= min_iou and i not in used_p and j not in used_t:
            used_p.add(i)
            used_t.add(j)
            score.matched_windows += 1
    mask_p = np.zeros(n_steps, bool)
    mask_t = np.zeros(n_steps, bool)
    for w in prop:
        mask_p[w.start_step : w.end_step + 1] = True
    for w in true:
        mask_t[w.start_step : w.end_step + 1] = True
    score.true_steps = int(mask_t.sum())
    score.proposed_steps = int(mask_p.sum())
    score.overlap_steps = int((mask_p & mask_t).sum())
    return score
