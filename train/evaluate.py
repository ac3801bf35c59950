"""Algorithm 1 in the simulator: a trained run drives NeedleThreadingEnv on held-out seeds.

Each control step: render both 1280x720 frames, make the periphery, predict the gaze (MDN),
crop the fovea at the predicted gaze, predict the gripper, ask the recovery classifier (and the
step predictor when it fires with no recovery running), choose fast or slow with the speed
classifier, execute. A trial stops at thread success or ``max_steps``. Every rollout is written as
a contract log plus ``/rollout/predicted_gaze`` and ``/rollout/branch`` channels.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from dualres.data.contract import ROLLOUT_BRANCH_TOPIC as BRANCH_TOPIC
from dualres.data.contract import ROLLOUT_GAZE_TOPIC as PREDICTED_GAZE_TOPIC
from dualres.data.contract import SCHEMA_GAZE, EpisodeMetadata, EventKind
from dualres.data.errors import ContractError, LogReadError
from dualres.data.io.writer import LogWriter
from dualres.data.shards.columns import (
    FOVEA_POSITION,
    FOVEA_SIZE,
    GRIPPER_STATE,
    HALF_SIZE,
    PROPRIO,
    SIM_STATE,
)
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import EYES, StereoGaze

from . import losses
from .checkpoint import load_network
from .config import (
    FAST,
    FOVEA,
    FULL,
    GAZE,
    GRIPPER,
    PERIPHERY,
    RECOVERY,
    RECOVERY_CLASSIFIER,
    RECOVERY_STEPS,
    SLOW,
    SPEED_CLASSIFIER,
    TrainConfig,
    network_specs,
)
from .gaze_refine import GAZE_REFINE, refine_gaze
from .networks import DualResNet
from .policy import Algorithm1Controller, Branch, Decision
from .run_config import load_run_config
from .sim_view import FrameSource, GazeSource, oracle_gaze, rendered_frames, state_of

if TYPE_CHECKING:
    from dualres.sim.env import NeedleThreadingEnv

SCHEMA_ROLLOUT_STEP = "dualres.RolloutStep"


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default); (0, 1) for no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def held_out_seeds(n: int, offset: int, training_seeds: list[int]) -> list[int]:
    """The first ``n`` seeds >= ``offset`` that no training episode used."""
    used, s = set(training_seeds), offset
    seeds: list[int] = []
    while len(seeds) < n:
        if s not in used:
            seeds.append(s)
        s += 1
    return seeds


@dataclass
class Policy:
    """A trained run's networks and what Algorithm 1 needs to drive them."""

    config: TrainConfig
    nets: dict[str, DualResNet]
    action_mean: Tensor  # (6,) de-normalisation of an action network without its own statistics
    action_std: Tensor
    in_channels: int
    fovea_size: tuple[int, int]  # (width, height) of each crop, pixels of the cropped frame
    action_stats: dict[str, tuple[Tensor, Tensor]] = field(default_factory=dict)  # net -> mean, std
    gripper_threshold: float = 0.5  # P(close) above which the gripper closes (its checkpoint's)
    gaze_prior: list[float] | None = None  # the stereo prior of the gaze decoding, or per eye
    recovery_threshold: float = 0.5  # P(failure) above which a recovery starts (its checkpoint's)

    def denormalise(self, name: str, norm: Tensor) -> np.ndarray:
        """Network ``name``'s normalised action -> m and rad, with that network's statistics."""
        mean, std = self.action_stats.get(name, (self.action_mean, self.action_std))
        return (norm * std + mean).numpy().astype(np.float64)

    @property
    def uses_gaze(self) -> bool:
        return GAZE in self.nets

    @property
    def uses_state(self) -> bool:
        """Some network reads the simulator's state (rung R2, ablation privileged_state)."""
        return any(SIM_STATE in net.trunks for net in self.nets.values())

    def controller(self) -> Algorithm1Controller:
        return Algorithm1Controller(use_step_predictor=RECOVERY_STEPS in self.nets)


def load_policy(run_dir: Path) -> Policy:
    """The networks of a run directory written by dualres-train."""
    config = load_run_config(run_dir).train_config()
    nets: dict[str, DualResNet] = {}
    stats: dict[str, tuple[Tensor, Tensor]] = {}
    fovea_size = FOVEA_SIZE
    thresholds = {GRIPPER: 0.5, RECOVERY_CLASSIFIER: 0.5}
    gaze_prior = None
    # every network the ablation needs, even if the last dualres-train call (--networks, --resume)
    # trained only some of them
    for name in network_specs(replace(config, networks=())):
        path = run_dir / "checkpoints" / f"{name}.pt"
        if not path.is_file():
            raise LogReadError(
                f"{path}: missing, the run is unfinished; continue it with "
                "dualres-train SHARDS -o RUN --resume"
            )
        net, ckpt = load_network(path, config.to_dict())
        nets[name] = net
        stats[name] = (torch.tensor(ckpt["action_mean"]), torch.tensor(ckpt["action_std"]))
        if name in thresholds:
            thresholds[name] = float(ckpt.get("decision_threshold", 0.5))
        if name == GAZE and config.gaze_decoding == "stereo":
            gaze_prior = _stereo_prior(path, ckpt)
        if FOVEA in net.trunks:
            h, w = ckpt["model_args"]["image_shapes"][FOVEA]
            fovea_size = (int(w), int(h))
    if not nets:
        raise ContractError(f"{run_dir}: the run has no networks")
    in_channels = _in_channels(nets.values())
    mean, std = next(iter(stats.values()))
    return Policy(
        config,
        nets,
        mean,
        std,
        in_channels,
        fovea_size,
        stats,
        thresholds[GRIPPER],
        gaze_prior,
        thresholds[RECOVERY_CLASSIFIER],
    )


def _stereo_prior(path: Path, ckpt: dict[str, Any]) -> list[float]:
    prior = ckpt.get("stereo_prior")
    if prior is None:
        raise ContractError(
            f"{path}: gaze_decoding 'stereo' needs the gaze checkpoint's stereo_prior, which "
            "gaze networks trained before it lack; retrain the gaze network (delete it, then "
            "dualres-train --resume) or use gaze_decoding 'per_eye'"
        )
    return [float(v) for v in prior]


def _in_channels(nets: Iterable[DualResNet]) -> int:
    """The image channels the networks read (6: stereo; 3: mono); 6 for state networks."""
    for net in nets:
        for module in net.modules():
            if isinstance(module, torch.nn.Conv2d):
                return int(module.in_channels)
    return 6


def _batch(image: np.ndarray) -> Tensor:
    """(C, H, W) uint8 array -> (1, C, H, W) tensor."""
    return torch.from_numpy(image)[None]


@dataclass
class StepOutput:
    action: np.ndarray  # (6,) m and rad
    gripper: float  # 0 open / 1 closed
    decision: Decision
    gaze: StereoGaze | None  # where the fovea was cut, full-resolution pixels of each image
    recovery_prob: float
    fast_prob: float
    gripper_prob: float = math.nan  # the gripper network's P(close)


@torch.inference_mode()
def policy_step(
    policy: Policy,
    controller: Algorithm1Controller,
    left: np.ndarray,
    right: np.ndarray,
    gaze_norm: np.ndarray | None = None,
    *,
    proprio: np.ndarray | None = None,
    sim_state: np.ndarray | None = None,
    gripper_state: float = 0.0,
) -> StepOutput:
    """One pass through Algorithm 1 lines 5-25 on a stereo pair of full frames (HxWx3 RGB).

    ``gaze_norm`` (4,), normalised [-1, 1]: crop the fovea there instead of at the gaze
    predictor's output (the oracle-gaze rung of docs/results.md). ``proprio`` (7,): the
    end-effector position (m) and quaternion xyzw, for networks trained with it. ``sim_state``
    (SIM_STATE_DIM,): the simulator's state, for state networks (rung R2). ``gripper_state``:
    the gripper command in force (the previous step's), for networks trained with it."""
    cfg = policy.config
    frames = [left, right][: policy.in_channels // 3]  # mono: left only
    batch: dict[str, Tensor] = {PERIPHERY: _batch(ni.periphery_stack(frames))}
    if proprio is not None:
        batch[PROPRIO] = torch.as_tensor(np.asarray(proprio, np.float32))[None]
    if sim_state is not None:
        batch[SIM_STATE] = torch.as_tensor(np.asarray(sim_state, np.float32))[None]
    batch[GRIPPER_STATE] = torch.tensor([float(gripper_state)])
    gaze = None
    if policy.uses_gaze:
        g = (
            losses.mdn_point(policy.nets[GAZE](batch), cfg.mdn_components, policy.gaze_prior)[
                0
            ].numpy()
            if gaze_norm is None
            else np.asarray(gaze_norm, np.float64)
        )
        if gaze_norm is None and GAZE_REFINE in policy.nets:  # a departure: gaze_refine.py
            refiner, steps = policy.nets[GAZE_REFINE], cfg.gaze_refinement_steps
            g = refine_gaze(refiner, frames, g, policy.fovea_size, steps, batch)
        crop_size = HALF_SIZE if cfg.ablation == "half_resolution" else None
        batch[FOVEA] = _batch(ni.crop_frames(frames, g, policy.fovea_size, crop_size))
        full_h, full_w = left.shape[:2]
        if any(getattr(net, "fovea_position", False) for net in policy.nets.values()):
            crop_frame = crop_size or (full_w, full_h)
            at = ni.fovea_position(StereoGaze.from_normalised(g, crop_frame), policy.fovea_size)
            batch[FOVEA_POSITION] = torch.as_tensor(at)[None]
        gaze = StereoGaze.from_normalised(g, (full_w, full_h))
    if any(FULL in net.trunks for net in policy.nets.values()):
        batch["full"] = _batch(ni.chw(frames))

    def prob(name: str) -> float:
        return float(torch.sigmoid(policy.nets[name](batch)).reshape(-1)[0])

    gripper_prob = prob(GRIPPER)
    gripper = 1.0 if gripper_prob > policy.gripper_threshold else 0.0
    recovery_prob = prob(RECOVERY_CLASSIFIER) if RECOVERY_CLASSIFIER in policy.nets else 0.0
    fast_prob = prob(SPEED_CLASSIFIER) if SPEED_CLASSIFIER in policy.nets else 0.0

    def predict_steps() -> int:
        out = policy.nets[RECOVERY_STEPS](batch)
        return int(losses.steps_from_output(out, cfg.recovery_steps_scale)[0])

    decision = controller.step(
        recovery_prob > policy.recovery_threshold, fast_prob > 0.5, predict_steps
    )
    name = {Branch.FAST: FAST, Branch.SLOW: SLOW, Branch.RECOVERY: RECOVERY}[decision.branch]
    if name not in policy.nets:  # e.g. no fast network without action separation
        name = SLOW
    norm = policy.nets[name](batch)[0]
    action = policy.denormalise(name, norm)
    return StepOutput(action, gripper, decision, gaze, recovery_prob, fast_prob, gripper_prob)


@dataclass
class TrialResult:
    seed: int
    steps: int
    pick_success: bool
    thread_success: bool
    steps_per_branch: dict[str, int]
    recoveries_started: int
    recovery_ended_in_success: int  # 1 when the trial threaded after its last recovery
    control_seconds: float  # rendering + networks + physics
    total_seconds: float  # including the rollout log
    rollout: str
    events: list[dict[str, Any]] = field(default_factory=list)


def run_trial(
    policy: Policy,
    seed: int,
    rollout_path: Path,
    max_steps: int,
    env: NeedleThreadingEnv,
    *,
    gaze: GazeSource = GazeSource.PREDICTED,
    frames: FrameSource = FrameSource.JPEG,
) -> TrialResult:
    """One trial of Algorithm 1 on ``seed``; writes the rollout log.

    ``GazeSource.ORACLE`` crops the fovea at the operator's fixation target (``oracle_gaze``)
    instead of the gaze predictor's output. ``FrameSource.JPEG``: the networks see each rendered
    frame as dualres-sim record stores it (``as_recorded``), the domain they trained on."""
    gaze, frames = GazeSource(gaze), FrameSource(frames)  # a wrong string: ValueError here
    controller = policy.controller()
    obs = env.reset(seed)
    left_cal, right_cal = env.calibration
    meta = EpisodeMetadata(
        operator=f"dualres-eval ({policy.config.ablation})",
        seed=seed,
        tags={"source": "dualres-eval", "ablation": policy.config.ablation},
    )
    branches = {b.value: 0 for b in Branch}
    control_s = 0.0
    t_begin = time.perf_counter()
    events: list[dict[str, Any]] = []
    last_recovery_step: int | None = None
    log = LogWriter(rollout_path, meta, left_cal, right_cal)
    try:
        log.write_event(0, EventKind.EPISODE_START, f"seed {seed}")
        seen_events = 0
        while env.step_count < max_steps and not env.thread_success:
            t_ns = obs.t_ns
            t0 = time.perf_counter()
            left, right = rendered_frames(env, frames)
            oracle = gaze is GazeSource.ORACLE and policy.uses_gaze
            target = oracle_gaze(env).normalised() if oracle else None
            pos, quat = env.ee_pose()  # the state the action is chosen in
            state = state_of(env) if policy.uses_state else None
            out = policy_step(
                policy,
                controller,
                left,
                right,
                target,
                proprio=np.r_[pos, quat],
                sim_state=state,
                gripper_state=env.gripper_command,
            )
            names, fingers = env.finger_joints()
            opening = env.gripper_opening()
            obs = env.step(out.action, out.gripper)
            control_s += time.perf_counter() - t0
            # the rollout log: what the policy saw, predicted and did at t_ns
            branches[out.decision.branch.value] += 1
            log.write_frame("left", t_ns, left)
            log.write_frame("right", t_ns, right)
            log.write_ee_pose(t_ns, pos, quat)
            log.write_gripper(t_ns, out.gripper, opening)
            log.write_joints(t_ns, names, fingers)
            _write_policy_outputs(log, t_ns, out)
            if out.decision.started_recovery:
                last_recovery_step = env.step_count
                log.write_event(
                    t_ns,
                    EventKind.RECOVERY_START,
                    f"predicted {out.decision.predicted_steps} steps",
                )
                events.append({"t_ns": t_ns, "kind": "recovery_start"})
            for ev_t, kind, detail in env.events[seen_events:]:
                log.write_event(ev_t, kind, detail)
                events.append({"t_ns": ev_t, "kind": str(kind), "detail": detail})
            seen_events = len(env.events)
        end_t = env.time_ns
        if env.thread_success:
            log.write_event(end_t, EventKind.SUCCESS, "thread success")
        log.write_event(end_t, EventKind.EPISODE_END, f"{env.step_count} steps")
    except BaseException:
        log.abort()
        raise
    log.close()
    return TrialResult(
        seed=seed,
        steps=env.step_count,
        pick_success=bool(env.pick_success),
        thread_success=bool(env.thread_success),
        steps_per_branch=branches,
        recoveries_started=controller.recoveries_started,
        recovery_ended_in_success=int(bool(env.thread_success) and last_recovery_step is not None),
        control_seconds=control_s,
        total_seconds=time.perf_counter() - t_begin,
        rollout=str(rollout_path),
        events=events,
    )


def _write_policy_outputs(log: LogWriter, t_ns: int, out: StepOutput) -> None:
    """The rollout's extra topics at ``t_ns``: the predicted gaze and the branch taken."""
    if out.gaze is not None:
        message: dict[str, float | bool] = {}
        for name, (x, y) in zip(EYES, out.gaze.eyes, strict=True):
            message.update({f"{name}_x": float(x), f"{name}_y": float(y), f"{name}_valid": True})
        log.write_json(PREDICTED_GAZE_TOPIC, SCHEMA_GAZE, t_ns, message)
    log.write_json(
        BRANCH_TOPIC,
        SCHEMA_ROLLOUT_STEP,
        t_ns,
        {
            "branch": out.decision.branch.value,
            "recovery_count": out.decision.recovery_count,
            "recovery_prob": out.recovery_prob,
            "fast_prob": out.fast_prob,
            "gripper_prob": out.gripper_prob,
        },
    )


def summarise(
    policy: Policy,
    results: list[TrialResult],
    max_steps: int,
    run_dir: Path,
    training_seeds_known: bool,
) -> dict[str, Any]:
    n = len(results)
    picks = sum(r.pick_success for r in results)
    threads = sum(r.thread_success for r in results)
    steps = sum(r.steps for r in results)
    branch_totals = {b.value: sum(r.steps_per_branch[b.value] for r in results) for b in Branch}
    control_s = sum(r.control_seconds for r in results)
    total_s = sum(r.total_seconds for r in results)
    return {
        "run": str(run_dir),
        "ablation": policy.config.ablation,
        "trials": n,
        "seeds": [r.seed for r in results],
        "training_seeds_known": training_seeds_known,
        "max_steps": max_steps,
        "pick": {
            "successes": picks,
            "rate": picks / n if n else 0.0,
            "ci95": list(wilson_interval(picks, n)),
        },
        "thread": {
            "successes": threads,
            "rate": threads / n if n else 0.0,
            "ci95": list(wilson_interval(threads, n)),
        },
        "steps_per_branch": branch_totals,
        "recoveries": {
            "started": sum(r.recoveries_started for r in results),
            "ended_in_success": sum(r.recovery_ended_in_success for r in results),
        },
        "control_steps_per_s": steps / control_s if control_s else 0.0,
        "steps_per_s_with_logging": steps / total_s if total_s else 0.0,
        "per_trial": [r.__dict__ for r in results],
    }
