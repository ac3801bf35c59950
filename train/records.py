"""The records dualres-train and dualres-eval write, as types: one epoch of a network's history,
a network's metrics (``metrics.json``'s entry and its checkpoint's ``metrics``) with the offline
reports in them, ``metrics.json`` itself, and an evaluation's trials and ``report.json``.

The writers build these dicts (the trainer, dualres.train.offline_metrics, failure_windows,
offtarget, gaze_refine, macs, evaluate) and the readers take them (the tables, the figures, the
checkpoint loader). Types only: no torch, so the policy reads a checkpoint's ``metrics`` through
it. A record read back from a JSON file has null where the writer had NaN or infinity (the
writers' strict JSON), and a file older than a field lacks it; the readers allow for both.
"""

from __future__ import annotations

from typing import NotRequired, TypedDict

from dualres.data.jsontypes import JsonObject


class EpochRecord(TypedDict):
    """One finished epoch of a network (its ``history`` entry)."""

    epoch: int  # 1-based
    train_loss: float  # mean training loss of the epoch
    val_loss: float  # mean validation loss (NaN without validation rows)
    selection_loss: float  # what picks the kept epoch: val_loss, else train_loss
    samples: int  # training samples seen, every process together
    seconds: float  # wall clock of the epoch, s
    learning_rate: float  # the optimizer's rate during the epoch


class PhaseL1(TypedDict):
    """An action network's held-out normalised L1 on the rows of one phase."""

    rows: int
    l1: float


class OnsetReport(TypedDict):
    """The gripper network's decision at the close onsets (dualres.train.offline_metrics)."""

    threshold: float
    onsets: int
    detected_pct: float  # on time; NaN without onsets
    early_pct: float
    missed_pct: float
    timing_error_median_steps: float
    p_close_median: dict[str, float]  # "onset", "onset-1", ... -> median P(close)


class WindowReport(TypedDict):
    """The recovery classifier at the failure windows (dualres.train.failure_windows)."""

    threshold: float
    windows: int
    detected_pct: float  # NaN without windows
    delay_median_steps: float
    episodes: int
    false_start_episodes_pct: float
    false_start_rows: int


class OfftargetRows(TypedDict):
    """Closes on one kind of open row, with the row's own crop and an off-target one."""

    rows: int
    closes_own_pct: float | None  # None without rows
    closes_off_target_pct: float | None


class OfftargetReport(TypedDict):
    """The gripper network on off-target crops (dualres.train.offtarget)."""

    threshold: float
    min_px: float
    open: OfftargetRows  # target 0
    close: OfftargetRows  # target 1


class RefineErrors(TypedDict):
    """How far crops' centres are from the recorded gaze, full-resolution px."""

    median_abs_x_px: float
    median_abs_y_px: float
    median_px: float
    within_5px_pct: float


class RefineReport(TypedDict):
    """gaze_refine's validation crops before and after one refinement (dualres.train.gaze_refine)."""

    rows: int
    before: RefineErrors
    after: RefineErrors


# the offline metrics of a trained network; which keys it has depends on the network
# (dualres.train._offline.offline_metrics), two of them not Python names
OfflineMetrics = TypedDict(
    "OfflineMetrics",
    {
        "per_phase_l1": dict[str, PhaseL1],  # an action network: phase -> its L1
        "decision_threshold": float,  # the gripper network and the recovery classifier
        "onsets": OnsetReport,  # the gripper network at its threshold
        "onsets_at_0.5": OnsetReport,
        "offtarget": OfftargetReport,
        "failure_windows": WindowReport,  # the recovery classifier at its threshold
        "failure_windows_at_0.5": WindowReport,
        "refinement": RefineReport,  # gaze_refine
    },
    total=False,
)


class NetworkMetrics(OfflineMetrics):
    """One network's metrics: metrics.json's ``networks`` entry and its checkpoint's ``metrics``."""

    samples_train: int  # the rows it trained on
    samples_val: int
    best_epoch: int  # the kept epoch, 1-based (0: left untrained)
    val_loss: float  # the kept epoch's (NaN: none)
    history: list[EpochRecord]
    train: NotRequired[dict[str, float]]  # Table III/V figures on the training rows
    val: NotRequired[dict[str, float]]  # ... and on the validation rows


class MacsReport(TypedDict):
    """Multiply-accumulates per control step (dualres.train.macs), G."""

    pipeline_gmacs: float
    no_gaze_1280x720_gmacs: float
    ratio: float
    per_network_gmacs: dict[str, float]


class TrainMetrics(TypedDict):
    """``RUN/metrics.json``: what dualres-train trained and measured."""

    ablation: str
    source: str  # the shards
    samples: dict[str, int]  # split -> rows
    networks: dict[str, NetworkMetrics]  # every network of the run, in training order
    macs: MacsReport
    wall_clock_s: float
    processes: int
    device: str
    action_mean: list[float]
    action_std: list[float]
    fovea_jitter: JsonObject | None  # FoveaJitter.describe(); None: no fovea network trained


class TrialEvent(TypedDict):
    """An event of a trial's rollout."""

    t_ns: int
    kind: str
    detail: NotRequired[str]  # the simulator's events; a recovery start has none


class TrialRecord(TypedDict):
    """dualres.train.evaluate.TrialResult as ``trials/trial_NNN.json`` and ``report.json``'s
    ``per_trial`` hold it."""

    seed: int
    steps: int
    pick_success: bool
    thread_success: bool
    steps_per_branch: dict[str, int]
    recoveries_started: int
    recovery_ended_in_success: int
    control_seconds: float
    total_seconds: float
    rollout: str
    events: list[TrialEvent]


class Successes(TypedDict):
    """Successes of the trials, their rate and its 95 % Wilson interval."""

    successes: int
    rate: float
    ci95: list[float]  # [low, high]


class Recoveries(TypedDict):
    started: int
    ended_in_success: int


class AfterMiss(TypedDict):
    """What the trials did after a missed attempt, from their rollouts' ``miss`` events."""

    misses: int  # miss events, over all trials
    followed_by_recovery: int  # misses after which a recovery started before the next miss
    trials_missing_first_attempt: int  # trials whose first attempt at the eye was a miss
    of_which_threaded: int  # ... that threaded on a later attempt


class EvalReport(TypedDict):
    """``OUT/report.json``: an evaluation's outcome (dualres.train.evaluate.summarise, then the
    options dualres-eval ran with)."""

    run: str
    ablation: str
    trials: int
    seeds: list[int]
    training_seeds_known: bool
    max_steps: int
    pick: Successes
    thread: Successes
    steps_per_branch: dict[str, int]
    recoveries: Recoveries
    after_miss: NotRequired[AfterMiss]  # reports written before it was counted have none
    # seeds of the trials that ended where MuJoCo reset a diverged scene (physics_reset event)
    physics_resets: NotRequired[list[int]]
    control_steps_per_s: float
    steps_per_s_with_logging: float
    per_trial: list[TrialRecord]
    gaze: NotRequired[str]  # dualres-eval's options
    frames: NotRequired[str]
    gaze_refinement_steps: NotRequired[int]
    recovery_threshold: NotRequired[float]
