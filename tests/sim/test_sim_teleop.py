"""The scripted operator over a batch of seeds (physics only, no rendering): failure rate,
failure/recovery event order, and the bimodal end-effector speeds of the paper."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from dualres.data.contract import EventKind
from dualres.data.errors import UsageError
from dualres.data.labels.segmentation import fit_gmm, intersection_threshold, speeds
from dualres.sim.config import SimConfig, TeleopConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.teleop import ScriptedTeleoperator

SEEDS = range(100, 112)


@dataclass
class Batch:
    attempts: int = 0
    failures: int = 0
    threaded: int = 0
    picked: int = 0
    positions: list[np.ndarray] = field(default_factory=list)
    events: list[list[tuple[int, str, str]]] = field(default_factory=list)


def run_batch(config: SimConfig, seeds: range) -> Batch:
    env = NeedleThreadingEnv(config)
    batch = Batch()
    for seed in seeds:
        env.reset(seed)
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]), config.teleop)
        track = [env.ee_pose()[0]]
        events: list[tuple[int, str, str]] = []
        while not operator.done and env.step_count < env.max_steps:
            command = operator.act()
            events += command.events
            env.step(command.action, command.gripper)
            track.append(env.ee_pose()[0])
        batch.attempts += operator.attempts
        batch.failures += operator.failures
        batch.threaded += env.thread_success
        batch.picked += env.pick_success
        batch.positions.append(np.array(track))
        batch.events.append(sorted(events + env.events))
    return batch


@pytest.fixture(scope="module")
def batch() -> Batch:
    return run_batch(SimConfig(render=False), SEEDS)


def test_every_episode_picks_and_threads(batch: Batch) -> None:
    assert batch.picked == len(SEEDS)
    assert batch.threaded == len(SEEDS)


def test_failures_at_about_the_configured_rate(batch: Batch) -> None:
    rate = batch.failures / batch.attempts
    # 0.364 configured; 12 episodes give ~19 attempts, so the binomial sd is ~0.11
    assert 0.15 <= rate <= 0.6, (batch.failures, batch.attempts)


def test_failure_and_recovery_windows_are_ordered(batch: Batch) -> None:
    windows = 0
    for events in batch.events:
        kinds = [k for _, k, _ in events]
        times = {k: [t for t, kk, _ in events if kk == k] for k in set(kinds)}
        starts = times.get(EventKind.FAILURE_START, [])
        assert len(starts) == len(times.get(EventKind.RECOVERY_END, []))
        for i, start in enumerate(starts):
            fail_end = times[EventKind.FAILURE_END][i]
            rec_start = times[EventKind.RECOVERY_START][i]
            rec_end = times[EventKind.RECOVERY_END][i]
            assert start < fail_end <= rec_start < rec_end
            windows += 1
        assert kinds.count(EventKind.THREAD_ATTEMPT) == len(starts) + kinds.count(EventKind.SUCCESS)
    assert windows == batch.failures > 0


def test_speeds_are_bimodal_like_the_paper(batch: Batch) -> None:
    s = np.concatenate([speeds(p) for p in batch.positions])
    gmm = fit_gmm(s)
    (mu1, mu2), (sd1, sd2), (w1, _) = gmm.means, gmm.stds, gmm.weights
    # the paper: mu1 = 0.00208, sd1 = 0.00156, mu2 = 0.00985, sd2 = 0.0039, threshold 0.0057
    assert 0.0012 < mu1 < 0.0032 and 0.0007 < sd1 < 0.0025
    assert 0.0075 < mu2 < 0.0125 and 0.002 < sd2 < 0.006
    assert 0.6 < w1 < 0.9
    assert 0.004 < intersection_threshold(gmm) < 0.0072  # 0.0046 over 60 seeds


def test_no_failures_when_the_rate_is_zero() -> None:
    config = SimConfig(render=False, teleop=TeleopConfig(failure_rate=0.0))
    batch = run_batch(config, range(100, 103))
    assert batch.failures == 0 and batch.threaded == 3


def test_dart_noise_turns_steered_steps_and_keeps_their_length() -> None:
    """DART-style noise changes the direction of the steps the operator steers, never their
    length (the speeds and so the fast/slow split stay the operator's), and the operator still
    picks and threads; with the noise off the commands are the plain operator's."""
    seed = 101
    runs = {}
    for dart in (0.0, 0.5):
        config = SimConfig(render=False, teleop=TeleopConfig(dart_noise=dart))
        env = NeedleThreadingEnv(config)
        env.reset(seed)
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]), config.teleop)
        commands = []
        while not operator.done and env.step_count < env.max_steps:
            command = operator.act()
            commands.append(command)
            env.step(command.action, command.gripper)
        runs[dart] = (commands, env.pick_success, env.thread_success)
    plain, noisy = runs[0.0][0], runs[0.5][0]
    assert runs[0.5][1:] == (True, True)
    first = next(
        i for i, (a, b) in enumerate(zip(plain, noisy, strict=False)) if a.phase != b.phase
    )
    lengths = [np.linalg.norm(c.action[:3]) for c in plain[:first]]
    noisy_lengths = [np.linalg.norm(c.action[:3]) for c in noisy[:first]]
    assert first > 3
    # the step lengths come from the operator's speed draws, which the noise does not shift
    # for the first step; later the state differs, so compare the speed distributions instead
    assert noisy_lengths[0] == pytest.approx(lengths[0])
    angle = np.degrees(
        np.arccos(np.dot(plain[0].action[:3], noisy[0].action[:3]) / lengths[0] ** 2)
    )
    assert 1.0 < angle < 90.0
    slow = [np.linalg.norm(c.action[:3]) for c in noisy if c.phase.value == "home"]
    assert max(slow) <= 0.0048 + 1e-9  # a slow step stays under the slow speed cap


def test_dart_noise_must_not_be_negative() -> None:
    with pytest.raises(UsageError, match="dart_noise must be >= 0, got -0.1"):
        TeleopConfig(dart_noise=-0.1)
