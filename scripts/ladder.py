"""Rungs R0 and R1 of the diagnostic ladder in docs/results.md (physics only, no rendering).

R0: the scripted operator in closed loop on held-out seeds, with its injected misses (the
    recorded failure rate) and without them (failure rate 0): the ceiling of what imitation
    can reach.
R1: the recorded actions of demonstrations replayed open loop in a fresh environment with the
    log's seed (pose deltas derived exactly as dualres-export derives the training targets).

    python scripts/ladder.py --trials 20 --logs 'data/logs_*/*.mcap' -o docs/results/ladder_r0_r1.json
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import sys
import time
from pathlib import Path

import numpy as np

from dualres.data.io.episode import load_episode
from dualres.data.labels.segmentation import pose_delta_actions
from dualres.sim.config import SimConfig, TeleopConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.teleop import ScriptedTeleoperator
from dualres.train.evaluate import held_out_seeds, wilson_interval


def scripted(seed: int, config: SimConfig) -> tuple[bool, bool, int]:
    """(picked, threaded, steps) of the scripted operator on ``seed``."""
    env = NeedleThreadingEnv(config)
    try:
        env.reset(seed)
        operator = ScriptedTeleoperator(env, np.random.default_rng([seed, 1]), config.teleop)
        while env.step_count < env.max_steps and not operator.done:
            command = operator.act()
            env.step(command.action, command.gripper)
        return bool(env.pick_success), bool(env.thread_success), env.step_count
    finally:
        env.close()


def replay(log: Path) -> tuple[bool, bool, int]:
    """(picked, threaded, steps) of a log's derived actions replayed open loop."""
    ep = load_episode(log)
    seed = ep.metadata.seed
    if seed is None:
        raise SystemExit(f"{log}: no simulator seed in the metadata; R1 needs dualres-sim logs")
    actions = pose_delta_actions(ep.ee_position, ep.ee_orientation)
    env = NeedleThreadingEnv(SimConfig(render=False, max_steps=len(ep) + 1))
    try:
        env.reset(int(seed))
        for step in range(len(ep) - 1):
            env.step(actions[step], ep.gripper_command[step])
        return bool(env.pick_success), bool(env.thread_success), env.step_count
    finally:
        env.close()


def rate(outcomes: list[bool]) -> dict[str, object]:
    n, k = len(outcomes), int(sum(outcomes))
    return {"successes": k, "trials": n, "rate": k / n if n else 0.0, "ci95": wilson_interval(k, n)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=20, metavar="N", help="trials per rung (20)")
    p.add_argument("--seed-offset", type=int, default=100_000, metavar="S", help="(100000)")
    p.add_argument("--logs", default=None, metavar="GLOB", help="demonstrations for R1")
    p.add_argument("-o", "--out", type=Path, default=None, metavar="FILE", help="JSON report")
    args = p.parse_args()
    seeds = held_out_seeds(args.trials, args.seed_offset, [])
    report: dict[str, object] = {"seeds": seeds}
    base = SimConfig(render=False)
    no_miss = dataclasses.replace(base, teleop=TeleopConfig(failure_rate=0.0))
    for rung, config in (("R0_with_misses", base), ("R0_without_misses", no_miss)):
        t0 = time.perf_counter()
        results = [scripted(s, config) for s in seeds]
        report[rung] = {
            "pick": rate([r[0] for r in results]),
            "thread": rate([r[1] for r in results]),
            "mean_steps": float(np.mean([r[2] for r in results])),
            "seconds": round(time.perf_counter() - t0, 1),
        }
        print(f"{rung}: {report[rung]}", file=sys.stderr)
    if args.logs:
        logs = sorted(Path(p) for p in glob.glob(args.logs))[: args.trials]
        results = [replay(log) for log in logs]
        report["R1_replay"] = {
            "logs": [str(log) for log in logs],
            "pick": rate([r[0] for r in results]),
            "thread": rate([r[1] for r in results]),
        }
        print(f"R1_replay: {report['R1_replay']}", file=sys.stderr)
    text = json.dumps(report, indent=2)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
