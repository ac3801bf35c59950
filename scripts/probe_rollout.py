"""Where a rollout breaks: per-phase outcome of dualres-eval rollouts against the simulator's truth.

    python scripts/probe_rollout.py RUN/eval/rollouts/*.mcap [--json]

For each rollout (a contract log with the seed in its metadata) the scene of that seed is rebuilt
(physics only) to find the thread's grasp point and the needle's eye, then the logged end-effector
track and gripper commands are read: the closest approach of the hand to the grasp point (reach),
the distance when the gripper first closed and how high above the thread the hand then was
(grasp: the hand's height less that of the thread vertex nearest to it), whether the pick
happened (lift), the closest approach to the eye afterwards (transport, align) and whether it
threaded (insert). Prints one
line per rollout and the share of rollouts that reached each phase.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dualres.data.contract import ROLLOUT_BRANCH_TOPIC
from dualres.data.io.episode import load_episode
from dualres.data.io.reader import LogReader
from dualres.sim.config import SimConfig
from dualres.sim.env import NeedleThreadingEnv
from dualres.sim.scene import THREAD_VERTICES

REACH_M = 0.004  # the grasp closes within 4 mm of a thread vertex (docs/simulator.md)


def probe(path: Path) -> dict[str, object]:
    ep = load_episode(path)
    seed = ep.metadata.seed
    env = NeedleThreadingEnv(SimConfig(render=False))
    try:
        env.reset(int(seed))
        grasp = env.thread_vertex(env.layout.grasp_vertex).copy()
        eye = env.eye_frame()[0].copy()
        thread = np.array([env.thread_vertex(i) for i in range(THREAD_VERTICES)])
    finally:
        env.close()
    with LogReader(path) as reader:
        kinds = [e.kind for e in reader.events()]
    hand = ep.ee_position
    to_grasp = np.linalg.norm(hand - grasp, axis=1)
    closed = np.flatnonzero(ep.gripper_command > 0.5)
    first_close = int(closed[0]) if closed.size else None
    picked = "pick_success" in kinds
    after = int(np.flatnonzero(np.asarray(kinds) == "pick_success")[0]) if picked else None
    to_eye = np.linalg.norm(hand - eye, axis=1)
    return {
        "rollout": path.name,
        "seed": int(seed),
        "steps": len(ep),
        "closest_to_grasp_mm": round(float(to_grasp.min()) * 1000, 1),
        "reached": bool(to_grasp.min() < REACH_M),
        "first_close_step": first_close,
        "grasp_distance_at_first_close_mm": (
            round(float(to_grasp[first_close]) * 1000, 1) if first_close is not None else None
        ),
        "height_above_thread_at_first_close_mm": (
            round(float(_height_above(hand[first_close], thread)) * 1000, 1)
            if first_close is not None
            else None
        ),
        "closed_steps": int(closed.size),
        "picked": picked,
        "closest_to_eye_mm": round(float(to_eye.min()) * 1000, 1),
        "threaded": "success" in kinds,
        "pick_event_index": after,
    }


def _height_above(hand: np.ndarray, thread: np.ndarray) -> float:
    """The hand's height (m) above the thread vertex nearest to it (the thread as laid out)."""
    nearest = thread[int(np.argmin(np.linalg.norm(thread - hand, axis=1)))]
    return float(hand[2] - nearest[2])


def plot(path: Path, out: Path) -> None:
    """Hand-to-grasp-point distance (mm) and P(close) (needs a rollout with gripper_prob)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = load_episode(path)
    env = NeedleThreadingEnv(SimConfig(render=False))
    try:
        env.reset(int(ep.metadata.seed))
        grasp = env.thread_vertex(env.layout.grasp_vertex).copy()
    finally:
        env.close()
    distance = np.linalg.norm(ep.ee_position - grasp, axis=1) * 1000
    with LogReader(path) as reader:
        steps = [m[-1] for m in reader.iter_decoded([ROLLOUT_BRANCH_TOPIC])]
    p_close = np.array([s.get("gripper_prob", np.nan) for s in steps])
    fast = np.array([s["branch"] == "fast" for s in steps])
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
    ax.plot(distance, color="tab:blue", label="hand to grasp point (mm)")
    ax.set_yscale("log")
    ax.set_xlabel("control step")
    ax.set_ylabel("mm", color="tab:blue")
    ax.axhline(REACH_M * 1000, color="tab:blue", ls=":", lw=1)
    ax.fill_between(np.arange(len(fast)), 0.1, 300, where=fast, color="0.9", label="fast branch")
    twin = ax.twinx()
    twin.plot(p_close, color="tab:red", label="P(close), gripper network")
    twin.axhline(0.5, color="tab:red", ls=":", lw=1)
    twin.set_ylim(0, 1)
    twin.set_ylabel("P(close)", color="tab:red")
    fig.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{path.name}: seed {ep.metadata.seed}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rollouts", nargs="+", type=Path, metavar="LOG")
    p.add_argument("--json", action="store_true", help="print the probe as JSON")
    p.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE",
        help="PNG of the first rollout: hand to grasp point and the gripper's P(close) per step",
    )
    args = p.parse_args()
    if args.plot:
        plot(args.rollouts[0], args.plot)
    rows = [probe(path) for path in args.rollouts]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for r in rows:
        print(
            f"{r['rollout']}: reach {r['closest_to_grasp_mm']} mm, first close at step "
            f"{r['first_close_step']} ({r['grasp_distance_at_first_close_mm']} mm from the grasp "
            f"point, {r['height_above_thread_at_first_close_mm']} mm above the thread), closed "
            f"{r['closed_steps']}/{r['steps']} steps, picked {r['picked']}, "
            f"closest to the eye {r['closest_to_eye_mm']} mm, threaded {r['threaded']}"
        )
    n = len(rows)
    for phase in ("reached", "picked", "threaded"):
        print(f"{phase}: {sum(bool(r[phase]) for r in rows)}/{n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
