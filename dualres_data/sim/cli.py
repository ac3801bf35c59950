"""``dualres-sim record -o DIR --episodes N --seed S``: record scripted episodes as contract logs.

Episode ``i`` uses seed ``S + i`` and is written to ``DIR/episode_<seed>.mcap``; the resolved
configuration goes to ``DIR/sim_config.json``. One line per finished episode on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from ..atomic import OutputLock, remove_stale_temps, write_error, write_text
from ..errors import DualresError, UsageError
from ..parallel import parallel_map
from .config import SimConfig, TeleopConfig
from .record import EpisodeSummary, episode_path, record_episode


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dualres-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="record scripted needle-threading episodes")
    defaults = SimConfig()
    rec.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    rec.add_argument("--episodes", type=int, default=1, help="number of episodes (default 1)")
    rec.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    rec.add_argument("--width", type=int, default=defaults.width, help="image width, px")
    rec.add_argument("--height", type=int, default=defaults.height, help="image height, px")
    rec.add_argument(
        "--clearance-mm",
        type=float,
        default=defaults.clearance_m * 1e3,
        help="eye opening minus thread diameter, mm (default %(default)s)",
    )
    rec.add_argument(
        "--failure-rate",
        type=float,
        default=defaults.teleop.failure_rate,
        help="probability that an attempt is aimed past the eye (default 0.364)",
    )
    rec.add_argument(
        "--jpeg-quality",
        type=int,
        default=defaults.jpeg_quality,
        help="JPEG quality of the frames (default %(default)s)",
    )
    rec.add_argument(
        "--max-steps",
        type=int,
        default=defaults.max_steps,
        help="step limit of an episode (default %(default)s)",
    )
    rec.add_argument(
        "--jobs", type=int, default=1, help="episodes recorded in parallel processes (default 1)"
    )
    rec.add_argument("--overwrite", action="store_true", help="replace existing episode files")
    rec.add_argument(
        "--wait", action="store_true", help="wait for another run writing the folder to finish"
    )
    return parser


def _config(args: argparse.Namespace) -> SimConfig:
    teleop = replace(TeleopConfig(), failure_rate=args.failure_rate)
    return SimConfig(
        width=args.width,
        height=args.height,
        clearance_m=args.clearance_mm / 1e3,
        jpeg_quality=args.jpeg_quality,
        max_steps=args.max_steps,
        teleop=teleop,
    )


def _record_one(job: tuple[str, int, SimConfig]) -> EpisodeSummary:
    path, seed, config = job
    return record_episode(path, seed, config)


def _line(done: int, total: int, s: EpisodeSummary) -> str:
    outcome = "threaded" if s.thread_success else ("picked" if s.pick_success else "no pick")
    return (
        f"[{done}/{total}] {s.path}: seed {s.seed}, {s.steps} steps, {outcome}, "
        f"{s.attempts} attempts ({s.failures} failed), {s.steps_per_s:.1f} steps/s"
    )


def record(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    config = _config(args)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"{args.out}: exists and is not a directory; -o takes a folder")
    try:
        with OutputLock(args.out, wait=args.wait):
            return _record_locked(args, config)
    except OSError as exc:
        raise write_error(
            exc, exc.filename or args.out, "the episodes finished are complete"
        ) from exc


def _record_locked(args: argparse.Namespace, config: SimConfig) -> int:
    seeds = list(range(args.seed, args.seed + args.episodes))
    paths = [episode_path(args.out, seed) for seed in seeds]
    existing = [p for p in paths if p.exists()]
    if existing and not args.overwrite:
        raise UsageError(
            f"{existing[0]}: already exists ({len(existing)} of {len(paths)} "
            "episodes); pass --overwrite or choose another -o/--seed"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(args.out)  # episodes a killed run was writing
    config_doc = {"seeds": seeds, "config": asdict(config)}
    write_text(args.out / "sim_config.json", json.dumps(config_doc, indent=2) + "\n")
    jobs = [(str(p), seed, config) for p, seed in zip(paths, seeds, strict=True)]
    started = time.perf_counter()
    summaries: list[EpisodeSummary] = []

    def report(_: int, result: EpisodeSummary | DualresError) -> None:
        if isinstance(result, DualresError):
            raise result
        summaries.append(result)
        print(_line(len(summaries), len(jobs), result), file=sys.stderr, flush=True)

    # forkserver workers make their own OpenGL context (the server never opened one)
    parallel_map(_record_one, jobs, jobs=args.jobs, on_result=report, label=lambda j: j[0])
    wall = time.perf_counter() - started
    steps = sum(s.steps for s in summaries)
    attempts = sum(s.attempts for s in summaries)
    failures = sum(s.failures for s in summaries)
    threaded = sum(s.thread_success for s in summaries)
    print(
        f"dualres-sim: {len(summaries)} episodes, {steps} steps in {wall:.1f} s "
        f"({steps / wall:.1f} steps/s), threaded {threaded}/{len(summaries)}, "
        f"{failures}/{attempts} attempts failed",
        file=sys.stderr,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return record(args)
    except DualresError as err:
        print(f"dualres-sim: error: {err}", file=sys.stderr)
        return err.exit_code


if __name__ == "__main__":
    sys.exit(main())
