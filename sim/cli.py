"""``dualres-sim record -o DIR --episodes N --seed S``: record scripted episodes as contract logs.

Episode ``i`` uses seed ``S + i`` and is written to ``DIR/episode_<seed>.mcap``; the resolved
configuration goes to ``DIR/sim_config.json``. One line per finished episode on stderr.

``dualres-sim replay LOG...``: replay recorded logs' derived actions open loop (:mod:`.replay`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from dualres.data.cli.args import (
    EXIT_EPILOG,
    HelpFormatter,
    add_alias,
    add_force,
    add_jobs,
    add_json,
    add_out,
    add_quiet,
    command_parser,
    print_wrote,
    resolve_jobs,
    with_examples,
)
from dualres.data.cli.inputs import find_logs
from dualres.data.cli.interrupt import interruptible
from dualres.data.cli.run_lock import RunLock
from dualres.data.cli.timing import time_left
from dualres.data.errors import DualresError, UsageError
from dualres.data.protocol.atomic import remove_stale_temps, temp_owner, write_error, write_text
from dualres.data.protocol.parallel import parallel_map
from dualres.data.stats import wilson_interval

from .config import SimConfig, TeleopConfig, config_dict
from .record import EpisodeSummary, episode_path, kept_episodes, record_episode
from .replay import ReplaySummary, replay_log

PROG = "dualres-sim"
RECORD_DESCRIPTION = """\
Record scripted needle-threading episodes as contract logs. Episode i uses seed --seed + i, is
written to DIR/episode_<seed>.mcap; the resolved configuration goes to DIR/sim_config.json. One
line per finished episode on stderr (none with --quiet), a summary on stdout."""
EXAMPLES = (
    "dualres-sim record -o logs/ --episodes 5 --seed 3",
    "dualres-sim record -o demos/ --episodes 240 --dart 0.3 -j 2",
)
REPLAY_DESCRIPTION = """\
Replay recorded logs open loop: the per-step actions dualres-export derives from each log (its
end-effector pose deltas) and its gripper commands, sent to a fresh simulator reset with the
log's seed and recorded configuration, physics only. One line per log on stderr, the pick and
thread counts of the replays on stdout; exit 1 if a replay's outcome differs from the log's."""
REPLAY_EXAMPLES = ("dualres-sim replay logs/", "dualres-sim replay 'demos/*.mcap' --json")


def _subcommand(
    sub: Any, name: str, about: str, description: str, examples: tuple[str, ...]
) -> argparse.ArgumentParser:
    """A subcommand's parser, with the exit statuses and its examples under its help."""
    parser: argparse.ArgumentParser = sub.add_parser(
        name,
        help=about,
        description=description,
        epilog=with_examples(EXIT_EPILOG, examples),
        formatter_class=HelpFormatter,
    )
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = command_parser(
        PROG,
        "Record scripted needle-threading episodes in the MuJoCo simulator as contract logs, "
        "and replay recorded logs in it (docs/simulator.md).",
        examples=EXAMPLES,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    rec = _subcommand(
        sub, "record", "record scripted needle-threading episodes", RECORD_DESCRIPTION, EXAMPLES
    )
    defaults = SimConfig()
    add_out(rec, "output folder", required=True)
    rec.add_argument("--episodes", type=int, default=1, metavar="N", help="number of episodes")
    rec.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the first episode")
    rec.add_argument(
        "--width", type=int, default=defaults.width, metavar="N", help="image width, px"
    )
    rec.add_argument(
        "--height", type=int, default=defaults.height, metavar="N", help="image height, px"
    )
    rec.add_argument(
        "--clearance-mm",
        type=float,
        default=round(defaults.clearance_m * 1e3, 6),
        metavar="X",
        help="eye opening minus thread diameter, mm",
    )
    rec.add_argument(
        "--failure-rate",
        type=float,
        default=defaults.teleop.failure_rate,
        metavar="X",
        help="probability that an attempt is aimed past the eye",
    )
    rec.add_argument(
        "--dart",
        type=float,
        default=defaults.teleop.dart_noise,
        metavar="X",
        help="DART-style noise (a departure from the paper): execute each steered step with "
        "Gaussian noise of X times its length per axis, so the demonstrations visit the states "
        "a learned policy drifts into (0: off)",
    )
    rec.add_argument(
        "--jpeg-quality",
        type=int,
        default=defaults.jpeg_quality,
        metavar="N",
        help="JPEG quality of the frames",
    )
    rec.add_argument(
        "--max-steps",
        type=int,
        default=defaults.max_steps,
        metavar="N",
        help="step limit of an episode",
    )
    rec.add_argument(
        "--state",
        action="store_true",
        help="also record the simulator's privileged state on /sim/state (for the state "
        "rung R2 and auxiliary losses; a robot's log has no such topic)",
    )
    add_jobs(rec, "record the episodes")
    mode = rec.add_mutually_exclusive_group()
    mode.add_argument(
        "--resume",
        action="store_true",
        help="keep the episodes already in DIR (recorded by a run with the same options that "
        "was stopped) and record the rest",
    )
    add_force(mode, "replace existing episode files")
    add_alias(rec, "--overwrite", "--force")
    add_json(rec, "one summary per episode")
    add_quiet(rec)
    rec.add_argument(
        "--wait", action="store_true", help="wait for another run writing the folder to finish"
    )
    rep = _subcommand(
        sub,
        "replay",
        "replay recorded logs' actions open loop (ladder rung R1)",
        REPLAY_DESCRIPTION,
        REPLAY_EXAMPLES,
    )
    rep.add_argument("logs", nargs="+", metavar="LOG|DIR|GLOB", help="logs recorded by dualres-sim")
    add_json(rep, "one summary per log and the counts")
    add_quiet(rep)
    return parser


def _config(args: argparse.Namespace) -> SimConfig:
    if args.dart < 0.0:  # the flag the user typed, not the config field (teleop.dart_noise)
        raise UsageError(f"--dart must be >= 0 (0: off), got {args.dart}")
    teleop = replace(TeleopConfig(), failure_rate=args.failure_rate, dart_noise=args.dart)
    return SimConfig(
        width=args.width,
        height=args.height,
        clearance_m=args.clearance_mm / 1e3,
        jpeg_quality=args.jpeg_quality,
        max_steps=args.max_steps,
        teleop=teleop,
    )


def _check_same_options(path: Path, config_doc: dict[str, object]) -> None:
    """--resume: the folder's episodes were recorded with this command's options (their seeds may
    be fewer or more), else the run would mix two kinds of episode."""
    if not path.is_file():
        return
    try:
        before = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: unreadable ({exc}); pass --force to record again") from None
    mine = json.loads(json.dumps({k: v for k, v in config_doc.items() if k != "seeds"}))
    theirs = {k: v for k, v in before.items() if k != "seeds"} if isinstance(before, dict) else {}
    if mine != theirs:
        old, new = theirs.get("config", {}), mine["config"]
        keys = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        detail = ", ".join(keys) if keys else "state_topic"
        raise UsageError(
            f"{path}: the episodes there were recorded with other options ({detail}); give the "
            "same options to --resume, or pass --force to replace them"
        )


def _record_one(job: tuple[str, int, SimConfig, bool]) -> EpisodeSummary:
    path, seed, config, state = job
    return record_episode(path, seed, config, state=state)


def _count(n: int, noun: str) -> str:
    """``1 attempt``, ``3 attempts``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _line(done: int, total: int, s: EpisodeSummary) -> str:
    outcome = "threaded" if s.thread_success else ("picked" if s.pick_success else "no pick")
    return (
        f"[{done}/{total}] {s.path}: seed {s.seed}, {s.steps} steps, {outcome}, "
        f"{_count(s.attempts, 'attempt')} ({s.failures} failed), {s.steps_per_s:.1f} steps/s"
    )


def record(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    config = _config(args)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"{args.out}: exists and is not a directory; -o takes a folder")
    try:
        with RunLock(args.out, wait=args.wait):
            return _record_locked(args, config)
    except OSError as exc:
        raise write_error(
            exc, exc.filename or args.out, "the episodes finished are complete"
        ) from exc


def _record_locked(args: argparse.Namespace, config: SimConfig) -> int:
    seeds = list(range(args.seed, args.seed + args.episodes))
    paths = [episode_path(args.out, seed) for seed in seeds]
    _check_out_dir(args.out)
    existing = [p for p in paths if p.exists()]
    if existing and not (args.force or args.resume):
        raise UsageError(
            f"{existing[0]}: already exists ({len(existing)} of {len(paths)} "
            "episodes); pass --resume to record the rest, --force to replace them, or choose "
            "another -o/--seed"
        )
    config_doc: dict[str, object] = {"seeds": seeds, "config": config_dict(config)}
    if args.state:
        config_doc["state_topic"] = True
    if args.resume:
        _check_same_options(args.out / "sim_config.json", config_doc)
    args.out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(args.out)  # episodes a killed run was writing
    write_text(args.out / "sim_config.json", json.dumps(config_doc, indent=2) + "\n")
    kept = kept_episodes(args.out, seeds) if args.resume else set()  # whole ones, checked
    if kept and not args.quiet:
        print(
            f"dualres-sim: kept {_count(len(kept), 'episode')} already in {args.out}/, "
            f"recording {len(paths) - len(kept)}",
            file=sys.stderr,
        )
    jobs = [
        (str(p), seed, config, args.state)
        for p, seed in zip(paths, seeds, strict=True)
        if p not in kept
    ]
    jobs_n = max(1, min(resolve_jobs(args.jobs), len(jobs)))
    started = time.perf_counter()
    summaries: list[EpisodeSummary] = []

    def report(_: int, result: EpisodeSummary | DualresError) -> None:
        if isinstance(result, DualresError):
            raise result
        summaries.append(result)
        if not args.quiet:
            left = time_left(time.perf_counter() - started, len(summaries), len(jobs))
            line = _line(len(summaries), len(jobs), result)
            print(f"{line}; {left}", file=sys.stderr, flush=True)

    # forkserver workers make their own OpenGL context (the server never opened one)
    parallel_map(_record_one, jobs, jobs=jobs_n, on_result=report, label=lambda j: j[0])
    wall = time.perf_counter() - started
    if args.json:
        print(json.dumps([asdict(s) for s in summaries], indent=1, default=str))
    else:
        steps = sum(s.steps for s in summaries)
        attempts = sum(s.attempts for s in summaries)
        failures = sum(s.failures for s in summaries)
        threaded = sum(s.thread_success for s in summaries)
        print(
            f"{_count(len(summaries), 'episode')}, {steps} steps in {wall:.1f} s "
            f"({steps / wall:.1f} steps/s), threaded {threaded}/{len(summaries)}, "
            f"{failures} of {_count(attempts, 'attempt')} failed"
        )
    names = paths[0].name if len(paths) == 1 else f"{paths[0].name} .. {paths[-1].name}"
    print_wrote(
        f"{len(paths)} episode log(s) in {args.out}/ ({names})",
        args.out / "sim_config.json",
        json=args.json,
    )
    return 0


def _rate(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)"


def replay(args: argparse.Namespace) -> int:
    logs, problems = find_logs(args.logs, utf8_names=False)
    if problems:
        raise UsageError("\n".join(problems))
    summaries: list[ReplaySummary] = []
    for i, path in enumerate(logs, 1):
        s = replay_log(path)
        summaries.append(s)
        if not args.quiet:
            outcome = (
                "threaded" if s.thread_success else ("picked" if s.pick_success else "no pick")
            )
            differs = "" if s.as_recorded else " (the log records otherwise)"
            print(
                f"[{i}/{len(logs)}] {path}: seed {s.seed}, {s.steps} steps, {outcome}"
                f"{differs}, end-effector within {s.max_position_error_mm:.3g} mm of the log",
                file=sys.stderr,
                flush=True,
            )
    n = len(summaries)
    picks = sum(s.pick_success for s in summaries)
    threads = sum(s.thread_success for s in summaries)
    differ = [s.path for s in summaries if not s.as_recorded]
    if args.json:
        doc = {
            "logs": [asdict(s) for s in summaries],
            "pick": {"successes": picks, "trials": n, "ci95": wilson_interval(picks, n)},
            "thread": {"successes": threads, "trials": n, "ci95": wilson_interval(threads, n)},
            "outcome_differs": differ,
        }
        print(json.dumps(doc, indent=1))
    else:
        print(
            f"replayed {_count(n, 'log')}: pick {_rate(picks, n)}, thread {_rate(threads, n)}, "
            f"{len(differ)} with another outcome than recorded"
        )
    return 1 if differ else 0


def _check_out_dir(out: Path) -> None:
    """-o is new, empty, or a folder dualres-sim recorded into (its sim_config.json or episode
    logs); any other folder is refused before an episode is written into it."""
    if not out.is_dir() or not any(out.iterdir()):
        return
    if any(
        p.name == "sim_config.json" or p.name.startswith("episode_") or temp_owner(p) is not None
        for p in out.iterdir()
    ):  # a killed run may have left only a temporary file
        return
    raise UsageError(
        f"{out}: is not empty and holds no dualres-sim recording (no sim_config.json or "
        "episode_*.mcap); choose an empty or new folder for -o"
    )


def _kept(args: argparse.Namespace | None) -> str:
    """What an interrupted run leaves: every finished episode, complete (a replay writes no
    file)."""
    if args is not None and args.command == "replay":
        return "the logs as they were (a replay writes nothing)"
    where = "the output folder" if args is None or args.out is None else f"{args.out}/"
    return f"the episodes finished so far, complete, in {where}"


@interruptible(PROG, build_parser, _kept)
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return replay(args) if args.command == "replay" else record(args)
    except DualresError as err:
        print(f"dualres-sim: error: {err}", file=sys.stderr)
        return err.exit_code


if __name__ == "__main__":
    sys.exit(main())
