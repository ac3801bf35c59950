"""What DART-style noise does to the scripted operator (physics only, no rendering).

    python scripts/probe_dart.py [--levels 0,0.5,1.0] [--seeds 20]

For each noise level (``dualres-sim record --dart X``): how many episodes pick and thread, their
median length, how far beside the grasp point (horizontally) the hand is when it enters the slow
homing, and the share of homing steps faster than the fast/slow threshold of the clean
recordings (0.00458 m/step), which would move them into the fast component.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from dualres.sim.config import SimConfig, TeleopConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.teleop import Phase, ScriptedTeleoperator

CLEAN_THRESHOLD_M = 0.00458


def probe(dart: float, seeds: int) -> str:
    config = SimConfig(render=False, teleop=replace(TeleopConfig(), dart_noise=dart))
    env = NeedleThreadingEnv(config)
    picked = threaded = 0
    steps: list[int] = []
    entry: list[float] = []
    home_speeds: list[float] = []
    for seed in range(seeds):
        env.reset(seed)
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]), config.teleop)
        before = None
        while env.step_count < env.max_steps and not operator.done:
            was = operator.phase
            command = operator.act()
            if was is Phase.HOME and before is Phase.REACH:
                assert env.layout is not None
                offset = env.ee_pose()[0] - env.thread_vertex(env.layout.grasp_vertex)
                entry.append(float(np.linalg.norm(offset[:2])))
            if was is Phase.HOME:
                home_speeds.append(float(np.linalg.norm(command.action[:3])))
            before = was
            env.step(command.action, command.gripper)
        picked += env.pick_success
        threaded += env.thread_success
        steps.append(env.step_count)
    env.close()
    fast = 100 * float(np.mean(np.array(home_speeds) > CLEAN_THRESHOLD_M))
    return (
        f"dart {dart:g}: picked {picked}/{seeds}, threaded {threaded}/{seeds}, "
        f"{np.median(steps):.0f} steps (median); beside the grasp point entering home "
        f"{1e3 * np.median(entry):.1f} mm median, {1e3 * np.percentile(entry, 90):.1f} mm p90; "
        f"home steps over {1e3 * CLEAN_THRESHOLD_M:.2f} mm/step: {fast:.1f} %"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--levels", default="0,0.5,1.0", help="comma-separated noise levels")
    parser.add_argument("--seeds", type=int, default=20, help="episodes per level (seeds 0..N-1)")
    args = parser.parse_args()
    for level in args.levels.split(","):
        print(probe(float(level), args.seeds), flush=True)


if __name__ == "__main__":
    main()
