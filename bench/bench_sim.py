"""Recording speed of dualres-sim against its parts, measured in one process.

    python bench/bench_sim.py [--width 1280 --height 720 --seed 0 --frames 30]
    python bench/bench_sim.py --teleop-stats 30 [--seed 100]

Prints stereo pairs/s of a bare render (the floor for recording), teleop steps/s of the physics
alone, and steps/s of record_episode (render + physics + JPEG + MCAP), with the ratios.
``--teleop-stats N`` instead runs N episodes physics-only and prints the operator's statistics:
failed attempts, steps per episode, and the GMM of the end-effector speeds (m per step).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.record import record_episode
from dualres.sim.teleop import ScriptedTeleoperator


def bare_render(config: SimConfig, seed: int, frames: int) -> float:
    env = NeedleThreadingEnv(config)
    env.reset(seed)
    env.render_stereo()  # warm up
    started = time.perf_counter()
    for _ in range(frames):
        env._frames = None  # force a fresh render of both cameras
        env.render_stereo()
    elapsed = time.perf_counter() - started
    env.close()
    return frames / elapsed


def physics_only(seed: int) -> float:
    env = NeedleThreadingEnv(SimConfig(render=False))
    env.reset(seed)
    operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]))
    started = time.perf_counter()
    while not operator.done and env.step_count < env.max_steps:
        command = operator.act()
        env.step(command.action, command.gripper)
    return env.step_count / (time.perf_counter() - started)


def teleop_stats(episodes: int, first_seed: int) -> None:
    from dualres.data.labels.segmentation import fit_gmm, intersection_threshold, speeds

    env = NeedleThreadingEnv(SimConfig(render=False))
    attempts = failures = threaded = 0
    lengths, all_speeds = [], []
    started = time.perf_counter()
    for seed in range(first_seed, first_seed + episodes):
        env.reset(seed)
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]))
        track = [env.ee_pose()[0]]
        while not operator.done and env.step_count < env.max_steps:
            command = operator.act()
            env.step(command.action, command.gripper)
            track.append(env.ee_pose()[0])
        attempts, failures = attempts + operator.attempts, failures + operator.failures
        threaded += env.thread_success
        lengths.append(env.step_count)
        all_speeds.append(speeds(np.array(track)))
    gmm = fit_gmm(np.concatenate(all_speeds))
    print(
        f"{episodes} episodes (seeds {first_seed}..{first_seed + episodes - 1}), "
        f"{time.perf_counter() - started:.1f} s"
    )
    print(
        f"threaded {threaded}/{episodes}; failed attempts {failures}/{attempts} "
        f"= {failures / attempts:.3f}; steps per episode mean {np.mean(lengths):.1f} "
        f"(min {min(lengths)}, max {max(lengths)})"
    )
    print(
        f"GMM slow: w={gmm.weights[0]:.3f} mu={gmm.means[0]:.5f} sd={gmm.stds[0]:.5f}; "
        f"fast: w={gmm.weights[1]:.3f} mu={gmm.means[1]:.5f} sd={gmm.stds[1]:.5f}; "
        f"intersection threshold {intersection_threshold(gmm):.5f} m/step"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--teleop-stats", type=int, default=0, metavar="N")
    args = parser.parse_args()
    if args.teleop_stats:
        teleop_stats(args.teleop_stats, args.seed)
        return
    config = SimConfig(width=args.width, height=args.height)
    render_hz = bare_render(config, args.seed, args.frames)
    physics_hz = physics_only(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "episode.mcap"
        cpu_started = time.process_time()
        summary = record_episode(path, args.seed, config)
        cpu_s = time.process_time() - cpu_started
        size_mb = path.stat().st_size / 1e6
    print(f"image size {args.width}x{args.height}, seed {args.seed}")
    print(f"bare stereo render:   {render_hz:7.1f} pairs/s  ({2 * render_hz:.1f} frames/s)")
    print(f"physics + teleop:     {physics_hz:7.1f} steps/s")
    print(
        f"record_episode:       {summary.steps_per_s:7.1f} steps/s  ({summary.steps} steps, "
        f"{size_mb:.2f} MB, {summary.wall_s:.1f} s wall, {cpu_s:.1f} s CPU = "
        f"{summary.steps / cpu_s:.1f} steps per CPU second)"
    )
    print(f"recording / bare render = {summary.steps_per_s / render_hz:.2f}")


if __name__ == "__main__":
    main()
