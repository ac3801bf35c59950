"""What each exported row is doing, read from the row columns alone: task phases, the gripper's
close onsets, and the grasp window (a learnable definition of the close decision).

Pure functions over the shard's small columns (numpy arrays of one split, any row order):
``episode_index``, ``step``, ``gripper`` (the command, 0 open / 1 closed), ``is_fast``,
``is_failure``, ``is_recovery`` and ``proprio`` (end-effector position in m, then a quaternion).
Nothing here needs the simulator: the same rules hold for a real rig's logs.

The phases (a labelling rule of dualres, documented in docs/train.md):

- ``reach``: the gripper open, a fast step (transport to above the thread);
- ``home``: the gripper open, a slow step (homing onto the grasp point);
- ``grasp``: the gripper closed, before the first fast step after the close onset, the hand
  less than ``LIFT_START_M`` above where it closed;
- ``lift``: the same, once the hand is ``LIFT_START_M`` or more above that point;
- ``transport``: a fast step after the close onset;
- ``align_insert``: a slow standard step after the transport (aligning the tip in front of the eye
  and pushing it through; the shards carry no attempt events, so the two are one phase here);
- ``failure`` / ``recovery``: the annotated failure and recovery windows.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

LIFT_START_M = 0.002  # the hand this far above where it closed: the lift has begun, m
GRASP_WINDOW_M = 0.003  # grasp window: open steps this close to where the hand then closed, m
GRASP_WINDOW_STEPS = 5  # ... and at most this many steps before the close onset


class Phase(StrEnum):
    REACH = "reach"
    HOME = "home"
    GRASP = "grasp"
    LIFT = "lift"
    TRANSPORT = "transport"
    ALIGN_INSERT = "align_insert"
    FAILURE = "failure"
    RECOVERY = "recovery"


PHASES = tuple(Phase)


def episode_order(episode_index: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Row indices sorted by (episode, step)."""
    order: np.ndarray = np.lexsort((np.asarray(step), np.asarray(episode_index)))
    return order


def close_onsets(episode_index: np.ndarray, step: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """Rows where the gripper command turns from open to closed (the first closed step of each
    closed stretch of an episode), as row indices in ascending (episode, step) order."""
    order = episode_order(episode_index, step)
    closed = np.asarray(gripper)[order] > 0.5
    episodes = np.asarray(episode_index)[order]
    first_of_episode = np.r_[True, episodes[1:] != episodes[:-1]]
    before = np.r_[False, closed[:-1]] & ~first_of_episode
    onsets: np.ndarray = order[closed & ~before]
    return onsets


def grasp_window(
    episode_index: np.ndarray,
    step: np.ndarray,
    gripper: np.ndarray,
    position_m: np.ndarray,
    radius_m: float = GRASP_WINDOW_M,
    max_steps: int = GRASP_WINDOW_STEPS,
) -> np.ndarray:
    """Open rows that lie in the grasp window of a close onset: the same episode, at most
    ``max_steps`` steps before the onset (exclusive of it), with the hand within ``radius_m``
    (inclusive) of where it was when the operator closed. Returns a boolean mask over rows.

    The operator closes once the hand is within about a millimetre of the grasp point, but the
    fingers catch the thread from further away; these open steps are states in which closing
    would have caught it too, so counting them as "close" turns one decisive row per
    demonstration into a few (docs/train.md, "the grasp decision")."""
    episode_index = np.asarray(episode_index)
    step = np.asarray(step)
    position = np.asarray(position_m, np.float64)[:, :3]
    open_rows = np.asarray(gripper) <= 0.5
    mask = np.zeros(len(step), bool)
    order = episode_order(episode_index, step)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    for onset in close_onsets(episode_index, step, gripper):
        k = rank[onset] - 1
        while k >= 0:
            row = order[k]
            same = episode_index[row] == episode_index[onset]
            if not (same and open_rows[row] and step[onset] - step[row] <= max_steps):
                break
            if np.linalg.norm(position[row] - position[onset]) <= radius_m:
                mask[row] = True
            k -= 1
    return mask


def phase_labels(
    episode_index: np.ndarray,
    step: np.ndarray,
    *,
    gripper: np.ndarray,
    is_fast: np.ndarray,
    is_failure: np.ndarray,
    is_recovery: np.ndarray,
    position_m: np.ndarray,
) -> np.ndarray:
    """The :class:`Phase` of every row (an array of phase names, aligned with the rows)."""
    n = len(step)
    out = np.empty(n, dtype=object)
    order = episode_order(episode_index, step)
    episodes = np.asarray(episode_index)[order]
    closed = np.asarray(gripper)[order] > 0.5
    fast = np.asarray(is_fast)[order].astype(bool)
    z = np.asarray(position_m, np.float64)[order, 2]
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    ends = np.r_[starts[1:], n]
    for a, b in zip(starts, ends, strict=True):
        out[order[a:b]] = _episode_phases(closed[a:b], fast[a:b], z[a:b])
    failure = np.asarray(is_failure).astype(bool)
    out[np.asarray(is_recovery).astype(bool) & ~failure] = Phase.RECOVERY.value
    out[failure] = Phase.FAILURE.value
    return out.astype(str)


def _episode_phases(closed: np.ndarray, fast: np.ndarray, z: np.ndarray) -> list[str]:
    """Phases of one episode's rows in step order (before the failure/recovery overrides)."""
    phases: list[str] = []
    onset_z: float | None = None  # height where the hand last closed
    transported = False  # a fast step since the close
    for closed_k, fast_k, z_k in zip(closed, fast, z, strict=True):
        if not closed_k and not transported:
            onset_z = None
            phases.append(Phase.REACH if fast_k else Phase.HOME)
            continue
        if onset_z is None:
            onset_z = float(z_k)
        if fast_k:
            transported = True
            phases.append(Phase.TRANSPORT)
        elif transported:
            phases.append(Phase.ALIGN_INSERT)
        elif z_k - onset_z >= LIFT_START_M:
            phases.append(Phase.LIFT)
        else:
            phases.append(Phase.GRASP)
    return [str(p) for p in phases]


def missed_attempt_rows(
    episode_index: np.ndarray,
    step: np.ndarray,
    is_fast: np.ndarray,
    is_failure: np.ndarray,
    is_recovery: np.ndarray,
) -> np.ndarray:
    """(n,) bool: the slow standard rows of attempts that ended in a failure window — the
    align and insert steps of an attempt the operator aimed past the eye — found by walking back
    from each failure window's first row over the slow standard rows before it, to the previous
    fast or recovery row of the episode."""
    order = episode_order(episode_index, step)
    episodes = np.asarray(episode_index)[order]
    fast = np.asarray(is_fast, bool)[order]
    failure = np.asarray(is_failure, bool)[order]
    recovery = np.asarray(is_recovery, bool)[order] & ~failure
    slow_standard = ~fast & ~failure & ~recovery
    missed = np.zeros(len(order), bool)
    starts = np.flatnonzero(failure & ~np.r_[False, failure[:-1]])
    for start in starts:
        j = start - 1
        while j >= 0 and episodes[j] == episodes[start] and slow_standard[j]:
            missed[j] = True
            j -= 1
    out = np.zeros(len(order), bool)
    out[order] = missed
    return out
